#!/usr/bin/env bash
# Debian packages, installed only when missing, so it is quick and harmless to run again:
# - headless rendering: Mesa's EGL (software llvmpipe) and OSMesa as the fall-back;
# - the interactive viewer (`tiltbot view`): Mesa's GLX, and Xvfb with xauth for its tests;
# - the HTML report's tests: Chromium, headless.
set -euo pipefail
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libgl1 libglx-mesa0 xvfb xauth chromium; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
fi

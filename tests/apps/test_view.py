"""`tiltbot view`: MuJoCo's interactive viewer on a virtual X screen (Xvfb).

Replay and live runs open a window that shows the robot and close with status 0 after
--exit-after or Ctrl-Q (also with MUJOCO_GL=egl or glfw in the environment); key events sent
to the window pause, restart, step and scrub; Ctrl-C ends it with 130. Without a display, with
an unreachable one or with bad input: status 2 and one line on stderr. The programs are real
(Xvfb, GLFW, MuJoCo's viewer), nothing is mocked.
"""

import ctypes
import ctypes.util
import math
import os
import pathlib
import re
import select
import shutil
import signal
import subprocess
import sys
import time

import mujoco
import numpy as np
import pytest
from cli_helpers import default_signals, run_cli

from tiltbot_mj.apps import cli, viewer
from tiltbot_mj.sim import render

REPO = pathlib.Path(__file__).resolve().parents[2]
XVFB, XVFB_RUN = shutil.which("Xvfb"), shutil.which("xvfb-run")
needs_xvfb = pytest.mark.skipif(
    XVFB is None or XVFB_RUN is None,
    reason="Xvfb / xvfb-run not installed (scripts/install-system-deps.sh installs them)",
)
SCREEN = "1024x768x24"
# X keysyms of the keys sent
XK = {"space": 0x20, "home": 0xFF50, "left": 0xFF51, "up": 0xFF52, "right": 0xFF53, "down": 0xFF54}
XK_CONTROL_L, XK_Q = 0xFFE3, 0x71
CLOSED_AT = re.compile(r"closed at t = (\d+\.\d+) s")


def view_cmd(*args):
    return [sys.executable, "-m", "tiltbot_mj", "view", *map(str, args)]


def env_with(**changes):
    """The test's environment with ``changes`` (None removes a variable)."""
    env = dict(os.environ)
    for k, v in changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return env


def assert_clean(p, rc=0):
    assert p.returncode == rc, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 1.5 s run of drop_flat (1501 rows), as `tiltbot run` writes it."""
    out = tmp_path_factory.mktemp("view") / "drop_flat"
    assert cli.main(["run", "drop_flat", "--duration", "1.5", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def display():
    """A virtual X screen of its own (Xvfb picks a free display number: -displayfd)."""
    if XVFB is None:
        pytest.skip("Xvfb not installed (scripts/install-system-deps.sh installs it)")
    r, w = os.pipe()
    proc = subprocess.Popen(
        # -noreset: no server reset (refusing connections for a moment) when a test's last
        # client, such as a screen grab, disconnects
        [XVFB, "-displayfd", str(w), "-screen", "0", SCREEN, "-nolisten", "tcp", "-noreset"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(w)
    number = b""
    deadline = time.monotonic() + 30
    while not number.endswith(b"\n") and time.monotonic() < deadline:
        if select.select([r], [], [], 0.5)[0]:
            chunk = os.read(r, 16)
            if not chunk:
                break
            number += chunk
    os.close(r)
    assert number.strip().isdigit(), "Xvfb did not report its display"
    yield ":" + number.decode().strip()
    proc.terminate()
    proc.wait(10)


def grab(display):
    from PIL import ImageGrab

    return np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB"))


def colours(img) -> int:
    """How many distinct colours ``img`` (H, W, 3) has."""
    packed = (img[..., 0].astype(np.int32) << 16) | (img[..., 1].astype(np.int32) << 8)
    return len(np.unique(packed | img[..., 2]))


def robot_pixels(img) -> int:
    """Pixels of the links' blue (material ``link``, rgba 0.20 0.40 0.75) and the bound posts:
    blue well above red and green; the sky and the floor are grey or pale."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(np.count_nonzero((b > r + 70) & (b > g + 30)))


def wait_for_window(display, proc, empty, timeout=60.0):
    """The first screen grab of which a tenth differs from ``empty`` (the viewer has drawn)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        img = grab(display)
        if np.any(img != empty, axis=2).mean() > 0.1:
            return img
        time.sleep(0.1)
    raise AssertionError("no window appeared")


class _XKeyEvent(ctypes.Structure):
    _fields_ = [
        ("type", ctypes.c_int), ("serial", ctypes.c_ulong), ("send_event", ctypes.c_int),
        ("display", ctypes.c_void_p), ("window", ctypes.c_ulong), ("root", ctypes.c_ulong),
        ("subwindow", ctypes.c_ulong), ("time", ctypes.c_ulong), ("x", ctypes.c_int),
        ("y", ctypes.c_int), ("x_root", ctypes.c_int), ("y_root", ctypes.c_int),
        ("state", ctypes.c_uint), ("keycode", ctypes.c_uint), ("same_screen", ctypes.c_int),
    ]  # fmt: skip


class _XEvent(ctypes.Union):
    _fields_ = [("xkey", _XKeyEvent), ("pad", ctypes.c_long * 24)]


class Keyboard:
    """Key presses sent as X events (``XSendEvent``, libX11 only) to every top-level window of
    a display: the viewer's window (GLFW takes such events like typed ones) and GLFW's hidden
    helper window, which ignores them."""

    KEY_PRESS, KEY_RELEASE, CONTROL_MASK = 2, 3, 4

    def __init__(self, display):
        x11 = self.x11 = ctypes.CDLL(ctypes.util.find_library("X11") or "libX11.so.6")
        vp, ul = ctypes.c_void_p, ctypes.c_ulong
        x11.XOpenDisplay.restype, x11.XOpenDisplay.argtypes = vp, [ctypes.c_char_p]
        x11.XDefaultRootWindow.restype, x11.XDefaultRootWindow.argtypes = ul, [vp]
        x11.XKeysymToKeycode.restype = ctypes.c_ubyte
        x11.XKeysymToKeycode.argtypes = [vp, ul]
        pul = ctypes.POINTER(ul)
        x11.XQueryTree.argtypes = [vp, ul, pul, pul, ctypes.POINTER(pul), ctypes.POINTER(ctypes.c_uint)]  # fmt: skip
        x11.XSendEvent.argtypes = [vp, ul, ctypes.c_int, ctypes.c_long, ctypes.POINTER(_XEvent)]
        x11.XFlush.argtypes = x11.XFree.argtypes = x11.XCloseDisplay.argtypes = [vp]
        self.dpy = x11.XOpenDisplay(display.encode())
        assert self.dpy, f"cannot open {display}"
        self.root = x11.XDefaultRootWindow(self.dpy)
        self.time = 1000  # event times, ms: GLFW takes a release and a press of one key less
        # than 20 ms apart for a key repeat, and the viewer ignores repeats

    def _windows(self) -> list[int]:
        ul = ctypes.c_ulong
        root, parent, children, n = ul(), ul(), ctypes.POINTER(ul)(), ctypes.c_uint()
        self.x11.XQueryTree(self.dpy, self.root, root, parent, children, n)
        out = [children[k] for k in range(n.value)]
        if n.value:
            self.x11.XFree(children)
        return out

    def _send(self, keysym: int, state: int = 0, kinds=(KEY_PRESS, KEY_RELEASE)) -> None:
        code = self.x11.XKeysymToKeycode(self.dpy, keysym)
        for window in self._windows():
            for kind in kinds:
                mask = 1 if kind == self.KEY_PRESS else 2  # KeyPressMask, KeyReleaseMask
                ev = _XEvent()
                k = ev.xkey
                k.type, k.display, k.window, k.root = kind, self.dpy, window, self.root
                k.keycode, k.state, k.same_screen, k.time = code, state, 1, self.time
                self.time += 50
                self.x11.XSendEvent(self.dpy, window, 1, mask, ctypes.byref(ev))
        self.x11.XFlush(self.dpy)

    def press(self, *names, pause=0.1):
        for name in names:
            self._send(XK[name])
            time.sleep(pause)

    def quit(self):
        """Ctrl-Q, the viewer's own Quit (it reads Ctrl from GLFW's key state: press it too)."""
        self._send(XK_CONTROL_L, kinds=(self.KEY_PRESS,))
        self._send(XK_Q, self.CONTROL_MASK)
        self._send(XK_CONTROL_L, self.CONTROL_MASK, kinds=(self.KEY_RELEASE,))

    def close(self):
        self.x11.XCloseDisplay(self.dpy)


def start_view(display, *args, **env):
    return subprocess.Popen(
        view_cmd(*args),
        cwd=REPO,
        env=env_with(DISPLAY=display, WAYLAND_DISPLAY=None, **env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_signals,
    )


def finish(proc, timeout=60):
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


# ----------------------------------------------------------------------------- with a display


@needs_xvfb
@pytest.mark.parametrize("gl", ["egl", "glfw"])
def test_replay_under_xvfb_run_exits_after(run_dir, gl):
    t0 = time.monotonic()
    p = subprocess.run(
        [XVFB_RUN, "-a", "-s", f"-screen 0 {SCREEN}", *view_cmd(run_dir, "--exit-after", 3)],
        cwd=REPO,
        env=env_with(MUJOCO_GL=gl, PYOPENGL_PLATFORM=None, DISPLAY=None, WAYLAND_DISPLAY=None),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_clean(p)
    assert p.stderr == ""
    assert CLOSED_AT.search(p.stdout) and p.stdout.startswith("drop_flat (replay)")
    assert time.monotonic() - t0 >= 3.0


@needs_xvfb
def test_replay_window_shows_the_robot_and_markers(display, run_dir, tmp_path):
    empty = grab(display)
    assert colours(empty) == 1
    shot = tmp_path / "shot.png"
    proc = start_view(display, run_dir, "--exit-after", 3, "--screenshot", shot, MUJOCO_GL="egl")
    try:
        wait_for_window(display, proc, empty)
        time.sleep(1.0)
        img = grab(display)
    finally:
        p = finish(proc)
    assert_clean(p)
    changed = np.any(img != empty, axis=2)
    assert changed.mean() > 0.2, changed.mean()  # the window covers a good part of the screen
    assert colours(img) > 500  # floor, sky, shading, text: not a blank or uniform window
    assert robot_pixels(img) > 500  # the links (and the blue bound posts)
    from PIL import Image

    saved = np.asarray(Image.open(shot).convert("RGB"))
    assert saved.shape[0] % 2 == saved.shape[1] % 2 == 0 and saved.shape[0] >= 100
    assert colours(saved) > 500 and robot_pixels(saved) > 500


@needs_xvfb
def test_keys_pause_restart_step_and_scrub_the_replay(display, run_dir):
    proc = start_view(display, run_dir, "--hold", "--exit-after", 60)  # ends by Ctrl-Q
    keys = Keyboard(display)
    try:
        wait_for_window(display, proc, grab(display) * 0)
        keys.press("space", "home")  # paused at the first row
        time.sleep(0.7)  # stays there (playing, it would be at about 0.7 s)
        keys.press("up", "right", "right")  # 1 s on, two rows on: t = 1.002
        keys.press("down", "left")  # 1 s back (t = 0.002), one row back
        keys.quit()
    finally:
        keys.close()
        p = finish(proc)
    assert_clean(p)
    assert float(CLOSED_AT.search(p.stdout).group(1)) == pytest.approx(0.001)


@needs_xvfb
def test_live_scenario_runs_its_controller_and_steps(display):
    proc = start_view(
        display, "drop_flat", "--no-correction", "--set", "sim.duration=1.0", "--hold",
        "--exit-after", 60,
    )  # fmt: skip
    keys = Keyboard(display)
    try:
        wait_for_window(display, proc, grab(display) * 0)
        keys.press("space", "home", "right", "right", "right")  # control rows 0, 1, 2
        keys.quit()
    finally:
        keys.close()
        p = finish(proc)
    assert_clean(p)
    assert p.stdout.startswith("drop_flat (live)")
    assert float(CLOSED_AT.search(p.stdout).group(1)) == pytest.approx(0.002)


@needs_xvfb
def test_a_diverging_live_run_is_shown_and_exits_3(display):
    proc = start_view(display, "stand", "--set", "control.kp=1e9", "--hold", "--exit-after", 1)
    p = finish(proc)
    assert_clean(p, 3)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "diverged at t = " in lines[0], p.stderr


@needs_xvfb
def test_ctrl_c_closes_the_viewer_with_130(display, run_dir):
    proc = start_view(display, run_dir)
    try:
        wait_for_window(display, proc, grab(display) * 0)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
    finally:
        p = finish(proc)
    assert_clean(p, 128 + signal.SIGINT)
    assert len(p.stderr.strip().splitlines()) == 1 and "interrupted" in p.stderr


# ----------------------------------------------------------------------------- without one


def test_without_a_display_one_line_and_status_2(run_dir):
    p = subprocess.run(
        view_cmd(run_dir, "--exit-after", 1),
        cwd=REPO,
        env=env_with(DISPLAY=None, WAYLAND_DISPLAY=None),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_clean(p, 2)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "needs a display" in lines[0] and "DISPLAY" in lines[0] and "xvfb-run" in lines[0]
    assert p.stdout == ""


def test_an_unreachable_display_one_line_and_status_2(run_dir):
    number = next(n for n in range(4242, 4300) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    p = subprocess.run(
        view_cmd(run_dir, "--exit-after", 1),
        cwd=REPO,
        env=env_with(DISPLAY=f":{number}", WAYLAND_DISPLAY=None),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_clean(p, 2)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert f"DISPLAY=:{number}" in lines[0] and "xvfb-run" in lines[0]


@pytest.mark.parametrize(
    "args,words",
    [
        (["{tmp}/missing"], "no run directory"),
        (["{tmp}"], "holds no log.npz"),
        (["{tmp}/log.npz"], "not a readable tiltbot log"),
        (["no_such_scenario"], "unknown scenario"),
        (["{run}", "--exit-after", "0"], "--exit-after must be positive"),
        (["{run}", "--exit-after", "-1"], "--exit-after must be positive"),
        (["{run}", "--exit-after", "soon"], "--exit-after must be a number"),
        (["{run}", "--exit-after", "nan"], "--exit-after must be finite"),
        (["{run}", "--speed", "0"], "--speed must be positive"),
        (["{run}", "--set", "control.kp=1"], "applies to a scenario"),
        (["{run}", "--screenshot", "{tmp}/shot.jpg"], "needs a .png"),
        (["{run}", "--screenshot", "{tmp}/no/shot.png"], "does not exist"),
        (["stand", "--set", "control.nokey=1"], "nokey"),
    ],
)
def test_bad_input_one_line_and_status_2(args, words, run_dir, tmp_path, capsys):
    (tmp_path / "sub").mkdir()
    (tmp_path / "log.npz").write_bytes(b"not a zip file")
    args = [a.format(tmp=tmp_path / "sub" if "log.npz" not in a else tmp_path, run=run_dir)
            for a in args]  # fmt: skip
    rc, out, err = run_cli(["view", *args], capsys)
    assert rc == 2
    assert out == "" and len(err.strip().splitlines()) == 1, err
    assert words in err and "Traceback" not in err


def test_help_lists_the_keys(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["view", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for word in ("DIR|SCENARIO", "--exit-after", "--speed", "--no-correction", "--set"):
        assert word in text
    for key, _ in viewer.KEYS:
        assert key in text


# ----------------------------------------------------------------------------- the pieces


def test_markers_are_the_videos(model):
    """The viewer's markers are the video's: two blue posts and a red sphere, NaN not drawn."""
    scn = mujoco.MjvScene(model, 10)
    assert render.add_markers(scn, 0.01, (-0.05, 0.07)) == 3
    types = [scn.geoms[i].type for i in range(3)]
    assert types == [mujoco.mjtGeom.mjGEOM_BOX] * 2 + [mujoco.mjtGeom.mjGEOM_SPHERE]
    assert np.allclose([scn.geoms[i].pos[0] for i in range(3)], [-0.05, 0.07, 0.01])
    assert np.allclose(scn.geoms[2].rgba, render.ZMP_RGBA)
    assert np.allclose(scn.geoms[0].rgba, render.BOUND_RGBA)
    assert render.add_markers(scn, math.nan, (math.nan, 0.02)) == 1 and scn.ngeom == 4
    full = mujoco.MjvScene(model, 1)
    full.ngeom = 1
    assert render.add_markers(full, 0.0, (0.0, 0.0)) == 0


def test_replay_cursor_and_keys(model, run_dir):
    """The keys' effect on a replay: the row shown is the last at or before the cursor."""
    from tiltbot_mj.sim import io

    log = io.log_from_npz(run_dir / "log.npz")
    src = viewer.Replay(log, model, mujoco.MjData(model))
    ctl = viewer.Controls()
    assert src.row == 0 and src.show().t == 0.0
    viewer.on_key(viewer.KEY_SPACE, src, ctl)
    assert ctl.paused
    viewer.on_key(viewer.KEY_RIGHT, src, ctl)
    assert src.row == 1 and src.show().t == pytest.approx(0.001)
    assert np.array_equal(src.d.qpos, log.q[1])
    viewer.on_key(viewer.KEY_UP, src, ctl)
    assert src.row == 1001
    viewer.on_key(viewer.KEY_END, src, ctl)
    assert src.at_end and src.row == len(log.t) - 1
    viewer.on_key(viewer.KEY_DOWN, src, ctl)
    viewer.on_key(viewer.KEY_LEFT, src, ctl)
    assert src.row == len(log.t) - 1002
    viewer.on_key(viewer.KEY_HOME, src, ctl)
    assert src.row == 0
    for _ in range(10):
        viewer.on_key(viewer.KEY_EQUAL, src, ctl)
    assert ctl.speed == viewer.SPEEDS[1]
    src.advance(0.0105)
    assert src.row == 10 and src.show().t == pytest.approx(0.010)

#!/usr/bin/env bash
# The robust tuning of the shipped stepover's legs after the landing and of its security margin
# (tiltbot_mj.motions.designs: STEPOVER_TIMES, STEPOVER_LEG_WEIGHTS, STEPOVER_MARGIN).
# Run from the design before it (git show 9387351:scenarios/stepover.toml > stepover_before.toml,
# then pass that path instead of "stepover"); about 8 minutes on two cores. The result's
# durations[4] (the descent, 0.173 s) was then set to 0.18 s: docs/motions.md says why.
set -euo pipefail
scenario="${1:-stepover}"
tiltbot tune "$scenario" --robust 8 --engine both --family target --seed 5 --budget 120 \
  --workers 2 --sigma 0.2 --out tuned_stepover.toml \
  --param "trajectory.durations[4]=0.1500:0.2500" \
  --param "trajectory.durations[5]=0.1203:0.2006" \
  --param "trajectory.durations[6]=0.1203:0.2006" \
  --param "trajectory.durations[7]=0.1111:0.1851" \
  --param "trajectory.durations[8]=0.1474:0.2457" \
  --param "trajectory.durations[9]=0.2679:0.4465" \
  --param "trajectory.durations[10]=0.5358:0.8930" \
  --param "trajectory.durations[11]=0.5358:0.8930" \
  --param "control.margin=0.017:0.024"

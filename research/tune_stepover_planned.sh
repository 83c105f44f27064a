#!/usr/bin/env bash
# The robust tuning of the stepover's legs after the landing with the plan constraint
# (tiltbot tune --min-load 0.2: no single-support leg asks a foot for less than 0.2 M g), from
# the shipped design; docs/motions.md ("The robust stepover") says what the two results do.
# "all" tunes the legs 4-11 and the margin (about 23 minutes on two cores), "slow-swing" the
# same with the swing's legs kept at 0.75-0.95 s (about 17 minutes), "landing" the legs 4-9
# and the margin with the old foot's swing kept (about 10 minutes).
set -euo pipefail
which="${1:-all}"
legs=(
  --param "trajectory.durations[4]=0.15:0.25" --param "trajectory.durations[5]=0.12:0.30"
  --param "trajectory.durations[6]=0.12:0.45" --param "trajectory.durations[7]=0.11:0.30"
  --param "trajectory.durations[8]=0.15:0.55" --param "trajectory.durations[9]=0.25:0.6"
)
case "$which" in
  all)
    tiltbot tune stepover_hopping --robust 8 --engine both --family target --seed 5 --budget 160 \
      --workers 2 --sigma 0.25 --min-load 0.2 --out tuned_stepover_planned.toml "${legs[@]}" \
      --param "trajectory.durations[10]=0.5:0.95" --param "trajectory.durations[11]=0.5:0.95" \
      --param "control.margin=0.015:0.025"
    ;;
  slow-swing)
    tiltbot tune stepover_hopping --robust 8 --engine both --family target --seed 5 --budget 160 \
      --workers 2 --sigma 0.25 --min-load 0.2 --out tuned_stepover_slow_swing.toml "${legs[@]}" \
      --param "trajectory.durations[10]=0.75:0.95" --param "trajectory.durations[11]=0.75:0.95" \
      --param "control.margin=0.015:0.025"
    ;;
  landing)
    tiltbot tune stepover_hopping --robust 8 --engine both --family target --seed 5 --budget 120 \
      --workers 2 --sigma 0.25 --min-load 0.2 --out tuned_stepover_landing.toml "${legs[@]}" \
      --param "control.margin=0.015:0.025"
    ;;
  *)
    echo "usage: $0 [all|slow-swing|landing]" >&2
    exit 2
    ;;
esac

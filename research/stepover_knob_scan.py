"""The hopping stepover with one knob turned at a time, over the robustness family in MuJoCo.

    python research/stepover_knob_scan.py [--only KNOB] [--out DIR]

Each knob value changes one setting of the hopping design shipped before
(``designs.stepover_dict(design=designs.STEPOVER_HOPPING)``): the duration of leg 6 (the second weight
shift) or leg 8 (the old foot's rise), both planned take-offs (``tiltbot plan stepover_hopping``); the
new foot's ankle (beta5) at key pose 8 or 9, turned by a change in rad, so that the foot lands
from the rise's hop differently; the filter's margin; the swing's amplitude (key poses 10 and
11 moved away from pose 9 by a factor, pose 12 following pose 10); the gains K_P and K_D. The file is written to
``DIR/KNOB_VALUE.toml`` and studied by ``tiltbot robustness FILE --engine mujoco --variants 30
--seed S`` for the seeds 11, 29, 41 and 53; prints the successes with and without correction
out of 120 per value (docs/motions.md). The shipped design gives 114 and 8. About 35 s per
value on two cores, 15 minutes in all.
"""

import argparse
import json
import pathlib

import numpy as np

from tiltbot_mj.apps import cli
from tiltbot_mj.motions import designs
from tiltbot_mj.motions import stepover as motions

SEEDS = (11, 29, 41, 53)
KNOBS = {
    "leg6": (0.105, 0.135, 0.15),
    "leg8": (0.14, 0.175, 0.19, 0.21, 0.24),
    "ankle8": (-0.1, -0.075, -0.05, -0.025),
    "ankle9": (-0.1, -0.025),
    "margin": (0.016, 0.018, 0.021, 0.024),
    "swing": (0.8, 0.9, 1.1, 1.2),
    "kp": (300.0, 500.0, 600.0),
    "kd": (30.0, 50.0, 60.0),
}


def turned(knob: str, value: float) -> dict:
    """The shipped design's dict with ``knob`` set to ``value`` (module docstring)."""
    d = designs.stepover_dict(design=designs.STEPOVER_HOPPING)
    tr = d["trajectory"]
    if knob in ("leg6", "leg8"):
        dur = list(tr["durations"])
        dur[int(knob[3:])] = value
        tr["durations"] = dur
    elif knob in ("ankle8", "ankle9"):
        poses = [list(r) for r in tr["poses"]]
        poses[int(knob[5:])][4] += value
        tr["poses"] = poses
    elif knob == "swing":
        poses = np.array(tr["poses"], float)
        for k in (10, 11):
            poses[k] = poses[9] + value * (poses[k] - poses[9])
        poses[12] = poses[10]
        tr["poses"] = poses.tolist()
    else:
        d.setdefault("control", {})[knob] = value
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=sorted(KNOBS), default=None, metavar="KNOB")
    ap.add_argument("--out", default="knob_scan", metavar="DIR")
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    out.mkdir(exist_ok=True)
    for knob, values in KNOBS.items():
        if a.only not in (None, knob):
            continue
        for value in values:
            f = out / f"{knob}_{value:g}.toml"
            f.write_text(motions.to_toml(turned(knob, value), comment=f"{knob} = {value:g}"))
            on = off = 0
            for seed in SEEDS:
                res = out / f"{f.stem}_{seed}"
                argv = ["robustness", str(f), "--engine", "mujoco", "--variants", "30"]
                argv += ["--seed", str(seed), "--out", str(res), "--force", "--quiet"]
                assert cli.main(argv) == 0
                for r in json.loads((res / "robustness.json").read_text())["rates"]:
                    on, off = (on + r["k"], off) if r["correction"] else (on, off + r["k"])
            n = 30 * len(SEEDS)
            print(f"{knob} {value:g}: with correction {on} / {n}, without {off} / {n}", flush=True)


if __name__ == "__main__":
    main()

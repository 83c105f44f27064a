"""The stepover with the new foot's ankle turned at the rise, over the robustness family.

    python research/stepover_ankle_scan.py [--out DIR]

For each pose k in (8, 9) and each change of its beta5 (the new stance foot's ankle) in
``DELTAS``, the shipped design (``tiltbot_mj.motions.designs.stepover_dict``) with that one key
pose changed is written to ``DIR/ankle_K_D.toml`` and studied by ``tiltbot robustness FILE
--engine mujoco --variants 30 --seed S`` for the seeds 11, 29, 41 and 53; prints per variant
the successes with and without correction out of 120 (docs/motions.md). About 2 minutes.
"""

import argparse
import json
import pathlib

from tiltbot_mj.apps import cli
from tiltbot_mj.motions import designs
from tiltbot_mj.motions import stepover as motions

CHANGES = {8: (-0.1, -0.075, -0.05, -0.025), 9: (-0.1, -0.025)}
SEEDS = (11, 29, 41, 53)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="ankle_scan", metavar="DIR")
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    out.mkdir(exist_ok=True)
    for k, deltas in CHANGES.items():
        for delta in deltas:
            d = designs.stepover_dict()
            poses = [list(r) for r in d["trajectory"]["poses"]]
            poses[k][4] += delta
            d["trajectory"]["poses"] = poses
            f = out / f"ankle_{k}_{delta:g}.toml"
            f.write_text(motions.to_toml(d, comment=f"key pose {k}: beta5 {delta:+g} rad"))
            on = off = 0
            for seed in SEEDS:
                res = out / f"{f.stem}_{seed}"
                argv = ["robustness", str(f), "--engine", "mujoco", "--variants", "30"]
                argv += ["--seed", str(seed), "--out", str(res), "--force", "--quiet"]
                assert cli.main(argv) == 0
                for r in json.loads((res / "robustness.json").read_text())["rates"]:
                    on, off = (on + r["k"], off) if r["correction"] else (on, off + r["k"])
            n = 30 * len(SEEDS)
            print(f"pose {k}, beta5 {delta:+g}: with correction {on} / {n}, without {off} / {n}")


if __name__ == "__main__":
    main()

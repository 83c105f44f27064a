"""The walk's robustness split by the floor's friction against the friction its plan needs.

    python research/walk_friction.py [--seeds 11,29,41,53,61] [--engine mujoco|hybrid] [--lift S]
        [--out DIR]

The plan's friction need is read first (``tiltbot plan walk --json``: the largest |f_x| / f_y of
the single-support legs, docs/motions.md). Then ``tiltbot robustness walk --engine ENGINE
--variants 30 --seed S`` runs for each seed into ``DIR/walk_ENGINE_S`` (resumed if there), and the
variants are counted, with and without correction, on either side of that need
(``robustness.split_summary``, as ``tiltbot robustness --split sim.mu=NEED``): a floor whose
``sim.mu`` is below it lets the stance foot slide where the plan pushes hardest. With ``--lift
S`` the walk's lift legs (5 and 11) last S seconds (the run's duration stretched with the
cycle) and the file is written to ``DIR/walk_lift_S.toml`` first. About 20 s per seed on two
cores in MuJoCo, 5 minutes in the hybrid engine.
"""

import argparse
import csv
import json
import pathlib
import re

from tiltbot_mj.apps import cli
from tiltbot_mj.model import paths
from tiltbot_mj.motions import feasibility
from tiltbot_mj.sim import scenario
from tiltbot_mj.studies import robustness

LIFT_LEGS = (5, 11)  # the walk's lift of the old foot (scripts/make_walk.py), in both steps


def lifted(text: str, seconds: float) -> str:
    """The walk's TOML ``text`` with its lift legs at ``seconds`` and its duration stretched by
    the cycle's (``t_start`` kept)."""
    dur = json.loads(re.search(r"^durations = (\[.*\])$", text, re.M).group(1))
    total = float(re.search(r"^duration = ([\d.]+)$", text, re.M).group(1))
    t0 = scenario.load("walk").trajectory.t_start
    old = sum(dur)
    for k in LIFT_LEGS:
        dur[k] = seconds
    text = re.sub(r"^durations = \[.*\]$", f"durations = {json.dumps(dur)}", text, flags=re.M)
    stretched = t0 + (total - t0) * sum(dur) / old
    return re.sub(r"^duration = [\d.]+$", f"duration = {stretched:.3f}", text, flags=re.M)


def friction_needed(path: str) -> float:
    """The largest friction coefficient the single-support legs of ``path``'s plan need."""
    from tiltbot_mj import load_model

    rows = feasibility.leg_table(load_model(), scenario.load(path).trajectory_obj())
    return max(r[r["stance"]]["friction"] for r in rows if r["stance"] != "both")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="11,29,41,53,61")
    ap.add_argument("--engine", choices=("mujoco", "hybrid"), default="mujoco")
    ap.add_argument("--lift", type=float, default=None, metavar="S")
    ap.add_argument("--out", default="walk_friction", metavar="DIR")
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    out.mkdir(exist_ok=True)
    path, tag = "walk", "walk"
    if a.lift is not None:
        tag = f"walk_lift_{a.lift:g}"
        path = str(out / f"{tag}.toml")
        src = (paths.scenarios_dir() / "walk.toml").read_text()
        pathlib.Path(path).write_text(lifted(src, a.lift))
    need = friction_needed(path)
    rows = []
    for seed in a.seeds.split(","):
        res = out / f"{tag}_{a.engine}_{seed}"
        argv = ["robustness", path, "--engine", a.engine, "--variants", "30", "--seed", seed]
        assert cli.main([*argv, "--out", str(res), "--quiet"]) == 0
        with open(res / "robustness.csv") as f:
            rows += list(csv.DictReader(f))
    print(f"{tag} ({a.engine}): the plan needs mu >= {need:.3f} in single support")
    for r in rows:  # the table's text cells as the summary reads them
        r["correction"], r["success"] = r["correction"] == "true", r["success"] == "true"
    split = robustness.split_summary(rows, "sim.mu", need)
    parts = ((f"mu < {need:.3f}", split["below"]), (f"mu >= {need:.3f}", split["above"]))
    for name, part in (*parts, ("all", robustness.summarize(rows))):
        for r in part["rates"]:
            k = r["k"] if r["correction"] else r["n"] - r["k"]  # failures without correction
            lo, hi = robustness.wilson(k, r["n"])
            what = "succeeds with correction" if r["correction"] else "fails without correction"
            print(
                f"  {name:13s} {what}: {k} / {r['n']} = {100 * k / max(r['n'], 1):.0f} % "
                f"[{100 * lo:.0f}, {100 * hi:.0f}]"
            )


if __name__ == "__main__":
    main()

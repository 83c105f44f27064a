"""Where the stepover's corrected runs fail: the hop of the old foot's rise, and its landing edge.

    python research/stepover_hop_landing.py DIR [DIR ...] [--every K] [--scenario FILE]

Each DIR is the output of ``tiltbot robustness stepover --engine both ...`` (its
``robustness.csv``). The MuJoCo runs with correction are run again (every failure, and every
K-th success, default 8) and read over the legs from the rise of the old foot to the start of
its swing (legs 8 and 9 of the plan, scaled by the variant's tempo): the flight there (the rise
plans a take-off, ``tiltbot plan stepover``) and the mode the robot lands in after it (4: the
new foot's right edge, 6: its left edge, 5: flat). Prints, for failures and successes, how many
hopped there and where they landed. About 15 s for 16 seeds on two cores.
"""

import argparse
import collections
import csv
import multiprocessing
import pathlib

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.sim import rollout, scenario

FLIGHT_S = 0.005  # s: a flight shorter than this is contact flicker
_MODEL = None


def _settings(row: dict) -> list[str]:
    keys = ("trajectory.time_scale", "trajectory.amplitude_scale", "sim.contact_timeconst")
    keys += ("sim.mu", "sim.timestep", "sim.duration")
    return [f"{k}={row[k]}" for k in keys] + ["sim.control_dt=0.001"]


def hop_landing(row: dict, scenario_file: str) -> tuple:
    """``(success, flight s, landing mode or None)`` of one corrected MuJoCo variant."""
    global _MODEL
    if _MODEL is None:
        _MODEL = load_model()
    sc = scenario.load(scenario_file, _settings(row))
    log = rollout.run(_MODEL, sc)
    tr = sc.trajectory
    times = tr.t_start + tr.time_scale * np.cumsum([0.0, *tr.durations])
    t, z = np.asarray(log.t), np.asarray(log.z)
    w = np.nonzero((t >= times[8]) & (t <= times[10]))[0]
    dt = float(t[1] - t[0])
    land, run = None, 0
    for i in w:
        if z[i] == 0:
            run += 1
        else:
            if run * dt > FLIGHT_S:
                land = int(z[i])
            run = 0
    return row["success"] == "true", float(np.sum(z[w] == 0) * dt), land


def _job(args):
    return hop_landing(*args)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", metavar="DIR")
    ap.add_argument("--every", type=int, default=8, metavar="K")
    ap.add_argument("--scenario", default="stepover_hopping", metavar="FILE")
    a = ap.parse_args(argv)
    rows = []
    for d in a.dirs:
        with open(pathlib.Path(d) / "robustness.csv") as f:
            rows += [
                r
                for r in csv.DictReader(f)
                if r["engine"] == "mujoco" and r["correction"] == "true"
            ]
    fails = [r for r in rows if r["success"] != "true"]
    succ = [r for r in rows if r["success"] == "true"][:: a.every]
    with multiprocessing.Pool(2) as pool:
        out = pool.map(_job, [(r, a.scenario) for r in fails + succ])
    print(f"{len(rows)} corrected MuJoCo runs, {len(fails)} failures")
    for label, ok in (("failures", False), (f"successes (every {a.every}th)", True)):
        sel = [o for o in out if o[0] == ok]
        hopped = sum(o[1] > FLIGHT_S for o in sel)
        lands = dict(collections.Counter(o[2] for o in sel))
        print(f"{label}: {len(sel)}, a flight in the rise: {hopped}, landed in mode {lands}")


if __name__ == "__main__":
    main()

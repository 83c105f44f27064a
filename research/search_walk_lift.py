"""Seeded search for a hopping walk with a quicker lift of the old foot and a smooth orbit.

    python research/search_walk_lift.py [--n 60] [--seed 1] [--rel 0.04] [--lift 0.207]
        [--workers 2]

Each design moves the six parameters ``KEYS`` of ``designs.WALK_SLOW_LIFT`` (the walk shipped
before, found by research/search_walk.py) by a uniform factor in ``1 +- rel``, then sets
``lift_time`` so that the lift of the old foot (legs 5 and 11) lasts ``--lift`` seconds (the
design before: 0.22 s; research/walk_friction.py measured that a quicker lift makes the
uncorrected walk fall on more floors). It runs the design's whole walk (``designs.walk_dict``, with the tilt recovery)
in MuJoCo and in the hybrid engine, with and without correction, and keeps it when:

- the corrected walk does not fall in either engine,
- the uncorrected one falls in both, and
- the corrected hybrid run is period-1: its alpha and beta1..5 one gait period apart agree to
  1e-9 rad over the last four periods (``tiltbot analyze walk`` and the Floquet test need a
  smooth periodic orbit; most quicker lifts wander by 0.01-0.3 rad).

One JSON line per design: its index (from 1), the parameters, and per engine ``[fell, steps,
drift, uncorrected fall time or null]``, with ``"kept"``. The kept designs are then judged
over the robustness family (``tiltbot robustness FILE --engine both --variants 30 --seed S``
after ``python scripts/make_walk.py --set NAME=VALUE ... --out FILE``); docs/motions.md gives
the figures of the one shipped. About 3 s per design on two cores.
"""

import argparse
import json
import multiprocessing

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs, gait
from tiltbot_mj.sim import rollout, scenario

KEYS = ("time_scale", "swing_time", "com_start", "back", "lift", "tilt_time")
BASE = {k: designs.WALK_SLOW_LIFT[k] for k in KEYS}  # the walk before (lift legs 0.22 s)
PERIODIC_RAD = 1e-9


def drift(log, period: float, cycles: int = 4) -> float:
    """The largest change of alpha and beta1..5 (rad) over one ``period`` (s) in the last
    ``cycles`` periods of ``log``."""
    k = int(round(period / (log.t[1] - log.t[0])))
    last = np.nonzero(log.t >= log.t[-1] - cycles * period)[0]
    return float(np.abs(log.q[last, 2:] - log.q[last - k, 2:]).max())


def evaluate(job) -> dict:
    """The four whole runs of one design ``(index, params)`` (module docstring)."""
    i, params = job
    m = load_model()
    row = dict(design=i, params=params, kept=False)
    try:
        d = designs.walk_dict(dict(params, start_guess=gait.KNEE_FORWARD))
    except ValueError as e:  # a key pose out of reach
        return dict(row, error=str(e))
    period = float(sum(d["trajectory"]["durations"]))
    off = dict(d, control=dict(d["control"], correction=False))
    for engine in ("mujoco", "hybrid"):
        log = rollout.run(m, scenario.from_dict(d), engine=engine)
        row[engine] = [bool(log.fell), gait.real_steps(log.t, log.z), drift(log, period)]
        if log.fell:
            return row
        un = rollout.run(m, scenario.from_dict(off), engine=engine)
        row[engine].append(round(float(un.fall_time), 3) if un.fell else None)
    row["kept"] = bool(
        row["mujoco"][3] is not None
        and row["hybrid"][3] is not None
        and row["hybrid"][2] < PERIODIC_RAD
    )
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="designs drawn")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rel", type=float, default=0.04, help="relative half-width around BASE")
    ap.add_argument("--lift", type=float, default=0.207, help="the lift legs' length, s")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    if a.n < 1 or a.workers < 1 or not 0 < a.rel < 1 or not a.lift > 0:
        ap.error("--n and --workers must be >= 1, --rel in (0, 1) and --lift > 0")
    rng = np.random.default_rng(a.seed)
    jobs = []
    for i in range(a.n):
        p = {k: round(v * (1 + rng.uniform(-a.rel, a.rel)), 4) for k, v in BASE.items()}
        p["lift_time"] = round(a.lift / p["time_scale"], 4)
        jobs.append((i + 1, p))
    with multiprocessing.Pool(a.workers) as pool:
        for row in pool.imap(evaluate, jobs):
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

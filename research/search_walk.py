"""Seeded random search over the walk design with both engines in the loop.

    python research/search_walk.py [--n 60] [--seed 0] [--workers 2] [--duration 12]
                                  [--branch knee-forward|default] [--perturb 4] [--scale S]

For each design (six ``tiltbot_mj.gait.WalkParams`` drawn uniformly from the box ``BOX``; with
``--scale S`` instead every numeric parameter of the design it found,
``tiltbot_mj.motions.designs.WALK_SLOW_LIFT`` (the walk shipped before the quicker lift),
moved by a uniform factor in ``1 +- S``), it
runs the walk in MuJoCo and in the hybrid engine, with and without correction, for
``--duration`` s. The paper's result is kept when:

- the corrected walk does not fall in either engine, and
- the uncorrected one falls in both within 8 s.

A kept design is then checked in two ways:

- ``--perturb`` designs with every parameter moved by 2 % (seeded): how many keep the same
  behaviour;
- the residual ``|P(x) - x|`` of the hybrid engine's stroboscopic map, in the second cycle at
  the middle of the longest flat stance of the reference foot (the Floquet test of
  ``tiltbot analyze walk`` needs it near 0).

Each kept design is printed as one JSON line: the parameters, the four outcomes (fell,
fall time, steps, distance), the count of perturbations that behaved the same, the section
phase and the residual. Leg durations are rounded to whole milliseconds, so that the period
is a whole number of control steps.

The designs are built on ``WALK_SLOW_LIFT`` (parameters not drawn come from it) without the
tilt recovery (``walk_dict(..., recovery=False)``), as
they were when the search was run.
"""

import argparse
import dataclasses
import json
import math
import multiprocessing
import sys

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs, gait
from tiltbot_mj.sim import scenario
from tiltbot_mj.studies import designs as evaluation
from tiltbot_mj.studies import floquet, stroboscopic

BOX = {
    "time_scale": (1.3, 1.7),
    "swing_time": (0.17, 0.26),
    "com_start": (-0.072, -0.05),
    "back": (0.16, 0.22),
    "lift": (0.02, 0.04),
    "tilt_time": (0.05, 0.25),
}
BRANCHES = {"knee-forward": gait.KNEE_FORWARD, "default": None}
MAX_FALL_S = evaluation.MAX_FALL_S
outcomes = evaluation.walk_outcomes
paper_result = evaluation.walk_paper_result


def design(params: dict, branch, duration=None) -> dict:
    """The walk scenario (a dict) of ``params`` on ``branch``, legs in whole milliseconds."""
    d = designs.walk_dict(dict(params, start_guess=branch), designs.WALK_SLOW_LIFT, recovery=False)
    if duration is not None:
        d["sim"]["duration"] = float(duration)
    return d


def residual(params: dict, branch) -> tuple:
    """``(phase, |P(x) - x|)`` of the hybrid stroboscopic map in the second cycle, at the
    middle of its longest flat stance of the reference foot (``stroboscopic.flat_stance_phase``)."""
    sc = scenario.from_dict(design(params, branch))
    m = load_model()
    try:
        phase, log = stroboscopic.flat_stance_phase(m, sc, 1)
    except (ValueError, floquet.GaitFell):
        return None, math.inf
    sm = stroboscopic.StroboscopicMap(m, sc, phase=phase, cycle=1)
    k = int(round(sm.t_s / sm.dt))
    x = np.concatenate([log.q[k, 3:], log.qd[k, 3:]])
    try:
        y, _ = sm.evaluate(x)
    except floquet.GaitFell:
        return phase, math.inf
    return phase, float(np.linalg.norm(y - x))


def _candidate(job):
    params, branch, duration, n_perturb = job
    try:
        out = outcomes(design(params, branch, duration))
    except ValueError:  # a key pose out of reach
        return None
    if not paper_result(out):
        return None
    same = 0
    for j in range(n_perturb):
        moved = evaluation.perturbed(params, j, 0.02, digits=None)
        try:
            same += paper_result(outcomes(design(moved, branch, duration)))
        except ValueError:
            pass
    phase, res = residual(params, branch)
    return {
        "params": params,
        "outcomes": {f"{e}/{'corr' if c else 'no-corr'}": v for (e, c), v in out.items()},
        "perturbations_same": f"{same}/{n_perturb}",
        "phase": phase,
        "residual": res,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="designs drawn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=12.0, help="s per run")
    ap.add_argument("--branch", choices=sorted(BRANCHES), default="knee-forward")
    ap.add_argument("--perturb", type=int, default=4, help="perturbed designs per kept one")
    ap.add_argument(
        "--scale",
        type=float,
        default=None,
        help="draw around the shipped design (relative half-width) instead of BOX",
    )
    a = ap.parse_args(argv)
    if (
        a.n < 1
        or a.workers < 1
        or not a.duration > 0
        or a.perturb < 0
        or not (a.scale is None or 0 < a.scale < 1)
    ):
        ap.error(
            "--n, --workers must be >= 1, --duration > 0, --perturb >= 0 and --scale in (0, 1)"
        )
    rng = np.random.default_rng(a.seed)
    if a.scale is None:
        draws = [
            {k: round(float(rng.uniform(lo, hi)), 4) for k, (lo, hi) in BOX.items()}
            for _ in range(a.n)
        ]
    else:
        base = {
            f.name: getattr(gait.WalkParams(**designs.WALK_SLOW_LIFT), f.name)
            for f in dataclasses.fields(gait.WalkParams)
            if f.name != "start_guess"
        }
        draws = [
            {k: round(float(v * rng.uniform(1 - a.scale, 1 + a.scale)), 4) for k, v in base.items()}
            for _ in range(a.n)
        ]
    jobs = [(p, BRANCHES[a.branch], a.duration, a.perturb) for p in draws]
    kept = 0
    with multiprocessing.Pool(a.workers) as pool:
        for row in pool.imap(_candidate, jobs):
            if row is not None:
                kept += 1
                print(json.dumps(row), flush=True)
    print(
        f"{kept} of {a.n} designs walk with correction and fall without it in both engines",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()

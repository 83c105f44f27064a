"""Seeded random search over the stepover design with both engines in the loop.

    python research/search_stepover.py [--n 200] [--seed 0] [--workers 2] [--scale 0.15]
                                      [--perturb 0] [--all]

Each design is the shipped design's ``STEPOVER_POSES`` and ``STEPOVER_TIMES``
(``tiltbot_mj.motions.designs``) with every parameter
moved by a uniform factor in ``1 +- scale`` (``n_shift`` and ``t_start`` kept). The stepover is
run in MuJoCo and in the hybrid engine, with and without correction. The paper's result
(Figs. 3-4) is kept when, in both engines:

- with correction the robot does not fall and stands on the new foot (z = 5) over the last
  second (MuJoCo's contact flicker filtered as in ``tiltbot validate``);
- without correction it tilts between the new foot's edges at least twice after the landing
  and falls.

For a kept design it also prints how well the corrected runs agree (the cross-validation
measures of ``tiltbot validate``, on the logged modes): the filtered mode sequences, whether
they are equal, the length of their common prefix, the largest transition gap in it and the
RMS of alpha; with ``--perturb K``, how many of K designs moved by 2 % (seeded) keep the
paper's result in both engines. One JSON line per kept design (``--all``: per design); the
count on standard error.
"""

import argparse
import functools
import json
import multiprocessing
import sys

import numpy as np

from tiltbot_mj.motions import designs
from tiltbot_mj.sim import rollout
from tiltbot_mj.studies import designs as evaluation

FIXED = {"n_shift", "t_start"}
POSES, TIMES = designs.STEPOVER_HOPPING["poses"], designs.STEPOVER_HOPPING["times"]
design = functools.partial(designs.stepover_dict, design=designs.STEPOVER_HOPPING)
outcomes = evaluation.stepover_outcomes
paper_result = evaluation.stepover_paper_result
agreement = evaluation.stepover_agreement


def _perturbed(poses, times, j, rel=0.02):
    """Design ``j`` of the seeded perturbations: every free parameter moved by ``rel``
    (relative, normal; one stream over the poses, then the times)."""
    r = np.random.default_rng(j)
    return tuple(evaluation.perturbed(d, r, rel, FIXED) for d in (poses, times))


def _same(poses, times) -> bool:
    try:
        return paper_result(outcomes(design(poses, times)))
    except (ValueError, rollout.SimulationDiverged):
        return False


def _candidate(job):
    poses, times, n_perturb = job
    try:
        out = outcomes(design(poses, times))
    except (ValueError, rollout.SimulationDiverged):
        return None
    row = {
        "poses": poses,
        "times": times,
        "outcomes": {
            f"{e}/{'corr' if c else 'no-corr'}": [
                v["fell"],
                v["fall_time"],
                v["alternations"],
                v["stands"],
            ]
            for (e, c), v in out.items()
        },
        "paper": paper_result(out),
    }
    row.update(agreement(out))
    if row["paper"] and n_perturb:
        same = sum(_same(*_perturbed(poses, times, j)) for j in range(n_perturb))
        row["perturbations_same"] = f"{same}/{n_perturb}"
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="designs drawn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scale", type=float, default=0.15, help="relative half-width of the box")
    ap.add_argument(
        "--perturb",
        type=int,
        default=0,
        help="for each kept design, this many designs moved by 2 %% (seeded): "
        "how many keep the paper's result",
    )
    ap.add_argument("--all", action="store_true", help="print every design, not only kept ones")
    a = ap.parse_args(argv)
    if a.n < 1 or a.workers < 1 or not 0 < a.scale < 1 or a.perturb < 0:
        ap.error("--n, --workers must be >= 1, --scale in (0, 1) and --perturb >= 0")
    rng = np.random.default_rng(a.seed)

    def draw(base):
        return {
            k: (v if k in FIXED else round(float(v * rng.uniform(1 - a.scale, 1 + a.scale)), 4))
            for k, v in base.items()
        }

    jobs = [(draw(POSES), draw(TIMES), a.perturb) for _ in range(a.n)]
    kept = 0
    with multiprocessing.Pool(a.workers) as pool:
        for row in pool.imap(_candidate, jobs):
            if row is not None and (row["paper"] or a.all):
                kept += row["paper"]
                print(json.dumps(row), flush=True)
    print(
        f"{kept} of {a.n} designs reproduce the paper's stepover in both engines", file=sys.stderr
    )


if __name__ == "__main__":
    main()

"""Seeded random search over the stepover design with both engines in the loop.

    python scripts/search_stepover.py [--n 200] [--seed 0] [--workers 2] [--scale 0.15]
                                      [--perturb 0] [--all]

Each design is ``scripts/make_motions.py``'s ``POSES`` and ``TIMES`` with every parameter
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
import json
import math
import multiprocessing
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import make_motions  # noqa: E402
import search_walk  # noqa: E402

from tiltbot_mj.motions import stepover as motions  # noqa: E402
from tiltbot_mj.sim import rollout
from tiltbot_mj.studies import validate

FIXED = {"n_shift", "t_start"}
STAND_S = 1.0  # s: the corrected run ends standing on the new foot (z = 5, contact flicker
#   filtered as in the cross-validation) for at least this long


def design(poses: dict, times: dict) -> dict:
    """The stepover scenario dict of the design (``make_motions.stepover_dict``)."""
    return make_motions.stepover_dict(poses, times)


def outcomes(d: dict) -> dict:
    """Per ``(engine, correction)``: the log's fell, fall time, alternations after the landing,
    final-second mode, and the filtered mode sequence."""
    out = {}
    for key, log in search_walk.four_runs(d):
        tl = motions.landing_time(log.t, log.z)
        alt = motions.tilt_alternations(log.z[log.t > tl]) if math.isfinite(tl) else 0
        seg = validate.segments(log.t, log.z)
        out[key] = dict(
            fell=bool(log.fell), fall_time=float(log.fall_time) if log.fell else None,
            alternations=alt, stands=bool(seg[-1][1] == 5 and seg[-1][0] <= log.t[-1] - STAND_S),
            segments=seg, alpha=log.q[:, 2].copy())
    return out


def paper_result(out: dict) -> bool:
    return all(not out[(e, True)]["fell"] and out[(e, True)]["stands"]
               and out[(e, False)]["fell"] and out[(e, False)]["alternations"] >= 2
               for e in ("mujoco", "hybrid"))


def agreement(out: dict) -> dict:
    a, b = out[("mujoco", True)], out[("hybrid", True)]
    sa, sb = a["segments"], b["segments"]
    ma, mb = [z for _, z in sa], [z for _, z in sb]
    n = 0
    while n < min(len(ma), len(mb)) and ma[n] == mb[n]:
        n += 1
    gap = max((abs(x[0] - y[0]) for x, y in zip(sa[1:n], sb[1:n])), default=0.0)
    k = min(len(a["alpha"]), len(b["alpha"]))
    return {"same_modes": ma == mb, "common_prefix": n, "modes_mujoco": ma, "modes_hybrid": mb,
            "prefix_gap_s": round(gap, 4),
            "alpha_rms": float(np.sqrt(np.mean((a["alpha"][:k] - b["alpha"][:k]) ** 2)))}


def _perturbed(poses, times, j, rel=0.02):
    """Design ``j`` of the seeded perturbations: every free parameter moved by ``rel``
    (relative, normal)."""
    r = np.random.default_rng(j)
    return tuple({k: (v if k in FIXED else round(v * (1 + rel * r.standard_normal()), 4))
                  for k, v in d.items()} for d in (poses, times))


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
    row = {"poses": poses, "times": times,
           "outcomes": {f"{e}/{'corr' if c else 'no-corr'}":
                        [v["fell"], v["fall_time"], v["alternations"], v["stands"]]
                        for (e, c), v in out.items()},
           "paper": paper_result(out)}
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
    ap.add_argument("--perturb", type=int, default=0,
                    help="for each kept design, this many designs moved by 2 %% (seeded): "
                    "how many keep the paper's result")
    ap.add_argument("--all", action="store_true", help="print every design, not only kept ones")
    a = ap.parse_args(argv)
    if a.n < 1 or a.workers < 1 or not 0 < a.scale < 1 or a.perturb < 0:
        ap.error("--n, --workers must be >= 1, --scale in (0, 1) and --perturb >= 0")
    rng = np.random.default_rng(a.seed)

    def draw(base):
        return {k: (v if k in FIXED else round(float(v * rng.uniform(1 - a.scale, 1 + a.scale)),
                                               4)) for k, v in base.items()}

    jobs = [(draw(make_motions.POSES), draw(make_motions.TIMES), a.perturb)
            for _ in range(a.n)]
    kept = 0
    with multiprocessing.Pool(a.workers) as pool:
        for row in pool.imap(_candidate, jobs):
            if row is not None and (row["paper"] or a.all):
                kept += row["paper"]
                print(json.dumps(row), flush=True)
    print(f"{kept} of {a.n} designs reproduce the paper's stepover in both engines",
          file=sys.stderr)


if __name__ == "__main__":
    main()

"""The search that found the shipped stepover: whole-run agreement of the two engines.

    python research/search_stepover_wholerun.py [--workers 2] [--stages N]

Issue 16 asks the stepover to go through the same modes in both engines over its whole run,
with and without correction, transitions within 10 ms. The design shipped before
(``designs.STEPOVER_HOPPING``) parts after 3.0 s; so do the designs of a slow weight shift
(``research/search_stepover_robust.py box``), for another reason: the new foot rests on the
floor with almost no load early in the shift, and MuJoCo's contact reading flickers between
single and double support there (edges within 0.015 mm of the floor) where the rigid foot
stays down (docs/motions.md). This script replays the search from that box's design 28
(:data:`START`, the 29th line of ``box --n 300 --seed 1``), with the landing foot pressed
6 mm into its plan (``press``) so that it carries load from the touchdown:

1. Five (1 + lambda) evolution stages (:data:`STAGES`) maximise the time up to which the
   filtered mode sequences (``validate.segments``) of the two engines agree (same mode, within
   10 ms; capped at 9 s), with and without correction, among designs that show the paper's
   result at the defaults in both engines (the corrected run flat on the new foot over the last
   0.5 s, the uncorrected one falls).
2. A sixth stage adds robustness: the best two of each generation are also scored by a
   ``tiltbot robustness`` study of 10 variants (``target`` family, seed 101, both engines).
3. By hand, measured one at a time: the tilt recovery's gain raised to 2400 1/s^2 (the last
   roll-down 11 ms apart at 1600, 3 ms at 2400) and the swing's amplitude (``a_hip``,
   ``a_knee``) scaled by 0.7 (MuJoCo read 4-6 ms tilts of the new foot, its ZMP held at the
   filter's bound, late in the swing of 5 of 150 variants); later the filter's least load
   ``min_load`` 0.5 with the gain at 2000 and 3.5 s after the swing (the take-off from an
   edge in both engines, shadowed over the design family; docs/motions.md).

Each stage prints its best design as one JSON line; the last line is the final design, and
the script says whether it is ``designs.STEPOVER`` (about 10 minutes on two cores).
"""

import argparse
import json
import multiprocessing
import sys

import numpy as np
from search_walk_flightless import study_successes

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import robustness, validate

START = {
    "step": 0.1244,
    "lift": 0.012,
    "press": 0.006,
    "lam_tall": 0.7771,
    "a_hip": 0.1479,
    "a_knee": -0.2899,
    "hover": 0.014,
    "shift_time": 0.7203,
    "lift_time": 0.3322,
    "rise_time": 0.2051,
    "osc_time": 0.7594,
    "descent_time": 0.1897,
    "hold_after": 3.0,
    "w1": 0.619335,
}
FREE = set(START) - {"hold_after"}
# (generations, lambda, seed, relative step, robustness variants or 0)
STAGES = ((12, 10, 3, 0.08, 0), (20, 10, 4, 0.05, 0), (20, 10, 5, 0.04, 0),
          (25, 12, 6, 0.12, 0), (25, 12, 8, 0.05, 0), (20, 10, 11, 0.05, 10))  # fmt: skip
BY_HAND = {"recovery_kp": 2000.0, "amplitude": 0.7, "min_load": 0.5, "hold_after": 3.5}
TOL_S = 0.01  # s, the whole-run target's transition tolerance
_MODEL = None


def design(p: dict, recovery_kp=None, min_load=None) -> dict:
    """The scenario dict of the flat parameter dict ``p`` (poses, times, ``w1`` the first
    weight-shift leg's share) on ``designs.STEPOVER_HOPPING``'s other parameters."""
    p = dict(p)
    w1 = p.pop("w1")
    pose = {k: v for k, v in p.items() if k in designs.STEPOVER_HOPPING["poses"]}
    time = {k: v for k, v in p.items() if k not in pose}
    time["shift_weights"] = (w1, 1 - w1)
    base = {**designs.STEPOVER_HOPPING, "recovery_kp": recovery_kp, "min_load": min_load}
    return designs.stepover_dict(pose, time, design=base)


def _agree_until(a, b) -> float:
    """Time of the first filtered transition where ``a`` and ``b`` part (inf: they agree)."""
    for x, y in zip(a, b):
        if x[1] != y[1] or abs(x[0] - y[0]) > TOL_S:
            return min(x[0], y[0])
    if len(a) != len(b):
        k = min(len(a), len(b))
        return min(a[k][0] if k < len(a) else np.inf, b[k][0] if k < len(b) else np.inf)
    return np.inf


def screen(p: dict):
    """``{"p", "c", "n"}`` with, with (c) and without (n) correction, ``t_div`` (s, where
    the engines' sequences part) and ``gap`` (ms, the largest transition gap of equal
    sequences, else None); None unless the design shows the paper's result in both engines."""
    global _MODEL
    if _MODEL is None:
        _MODEL = load_model()
    try:
        d = design(p)
        out = {"p": p}
        for corr in (True, False):
            d["control"]["correction"] = corr
            sc = scenario.from_dict(d)
            logs = [rollout.run(_MODEL, sc, engine=e) for e in ("mujoco", "hybrid")]
            if [robustness.success(x, "stand-new") for x in logs] != [corr, corr]:
                return None
            if not corr and not all(x.fell for x in logs):
                return None
            a, b = (validate.segments(x.t, x.z) for x in logs)
            same = [z for _, z in a] == [z for _, z in b]
            gap = max((abs(x[0] - y[0]) for x, y in zip(a, b)), default=0.0) if same else None
            out["c" if corr else "n"] = {
                "t_div": float(_agree_until(a, b)),
                "gap": None if gap is None else round(gap * 1e3, 1),
            }
        return out
    except (ValueError, rollout.SimulationDiverged):
        return None


def score(o) -> float:
    """The whole-run part of the objective: agreement up to (s, at most 9) with + without."""
    return -1.0 if o is None else min(o["c"]["t_div"], 9.0) + min(o["n"]["t_div"], 9.0)


def robust_part(p: dict, k: int) -> float:
    """10 x the share of a robustness study's runs (k variants, both engines) that show the
    paper's result: successes with correction, failures without."""
    s = study_successes(motions.to_toml(design(p)), k, 101)
    good = s.get("mujoco+", 0) + s.get("hybrid+", 0) + 2 * k - s.get("mujoco-", 0)
    return 10.0 * (good - s.get("hybrid-", 0)) / (4 * k)


def evolve(pool, base: dict, gens: int, lam: int, seed: int, rel: float, k: int) -> dict:
    """A (1 + lam) evolution of ``base`` (see the module docstring); the best parameters."""
    rng = np.random.default_rng(seed)
    best = pool.apply(screen, (base,))
    bs, bp = score(best) + (robust_part(base, k) if k else 0.0), base
    for _ in range(gens):
        pts = [
            {
                key: (round(float(v * (1 + rel * rng.uniform(-1, 1))), 4) if key in FREE else v)
                for key, v in bp.items()
            }
            for _ in range(lam)
        ]
        outs = pool.map(screen, pts)
        if not k:
            for p, o in zip(pts, outs):
                if score(o) > bs:
                    bs, bp = score(o), p
            continue
        for i in sorted(range(lam), key=lambda i: -score(outs[i]))[:2]:
            w = score(outs[i])
            if w + 10 <= bs or w < 0:
                continue
            r = robust_part(pts[i], k)
            if w + r > bs:
                bs, bp = w + r, pts[i]
    return bp


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stages", type=int, default=len(STAGES), help="run the first N stages")
    a = ap.parse_args(argv)
    p = START
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        for i, stage in enumerate(STAGES[: a.stages]):
            p = evolve(pool, p, *stage)
            print(json.dumps({"stage": i + 1, "p": p}), flush=True)
    if a.stages < len(STAGES):
        return
    f = BY_HAND["amplitude"]
    final = {**p, "a_hip": round(p["a_hip"] * f, 4), "a_knee": round(p["a_knee"] * f, 4)}
    final["hold_after"] = BY_HAND["hold_after"]
    d = design(final, BY_HAND["recovery_kp"], BY_HAND["min_load"])
    print(json.dumps({"final": final, **BY_HAND}))
    same = motions.to_toml(d) == motions.to_toml(designs.stepover_dict())
    print(f"the final design {'is' if same else 'is not'} designs.STEPOVER", file=sys.stderr)


if __name__ == "__main__":
    main()

"""Stepover designs around the one shipped before the filter's least load, scored by shadowing
over their design family.

    python research/search_stepover_shadow.py [--gens 12] [--lam 8] [--rel 0.04] [--seed 1]
        [--variants 8] [--workers 2] [--verbose]

The stepover before the filter's least load (:data:`BEFORE`: ``designs.STEPOVER`` without
``min_load``, with the recovery's gain at 2400 and 3 s after the swing) had 6 of 6 transitions
predicted within 5 ms in its own run but only 75 % over its design family (``tiltbot validate
--shadow --variants 30 --family design --seed 1``): in nearly every variant MuJoCo lifts the
new foot flat off the floor at the planned take-off (5 -> 0) where the rigid foot tilts onto
its left edge first (docs/validation.md). This (1 + lambda) search asks whether the design's
numbers can fix that: it moves the poses, times and filter margin by up to +-``rel`` and keeps
a candidate when

- it shows the paper's result at the defaults in both engines (with correction flat on the new
  foot over the last 0.5 s, without it a fall), and
- its score is higher: the mean of the shares within 5 and 2 ms, pooled over ``--variants``
  design-family variants (+-2 %, seed 11: the same variants for every candidate) of its
  corrected run.

Each generation prints one JSON line (``--verbose``: one per candidate); the last line is the
best design with its score. With the defaults (5 minutes on two cores; run before the
restart's first mode was counted from where it began, docs/validation.md) the best scored 0.80
over its 8 variants from 0.675; over a fresh family of 30 (seed 1) it has 78 % [70, 84] within
5 ms against the start's 75 % [67, 81], its take-off still missed in 28 of them. The shipped
stepover takes the filter's least load instead.
"""

import argparse
import json
import multiprocessing
import pathlib
import tempfile

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import robustness, shadow, shadow_family

INTEGER = {"n_shift"}
FIXED = {"t_start"}
# the design before the least load (docs/motions.md)
BEFORE = {**designs.STEPOVER, "min_load": None, "recovery_kp": 2400.0, "hold_after": 3.0}
START = {**BEFORE["poses"], **BEFORE["times"], "margin": BEFORE["margin"]}
FAMILY_SEED = 11
_MODEL = None


def design(p: dict) -> dict:
    """The scenario dict of the flat parameters ``p`` on :data:`BEFORE`."""
    p = dict(p)
    margin = p.pop("margin")
    pose = {k: v for k, v in p.items() if k in BEFORE["poses"]}
    time = {k: v for k, v in p.items() if k not in pose}
    return designs.stepover_dict(pose, time, design={**BEFORE, "margin": margin})


def paper_result(d: dict) -> bool:
    """With correction flat on the new foot at the end, without it a fall, in both engines."""
    for corr in (True, False):
        d["control"]["correction"] = corr
        sc = scenario.from_dict(d)
        logs = [rollout.run(_MODEL, sc, engine=e) for e in ("mujoco", "hybrid")]
        if [robustness.success(x, "stand-new") for x in logs] != [corr, corr]:
            return False
        if not corr and not all(x.fell for x in logs):
            return False
    d["control"]["correction"] = True
    return True


def evaluate(args) -> dict:
    """``{"p", "ok", "score", "s5", "s2", "n"}`` of one candidate (``score`` -1 unless ok)."""
    global _MODEL
    p, variants = args
    if _MODEL is None:
        _MODEL = load_model()
    out = {"p": p, "ok": False, "score": -1.0}
    try:
        d = design(p)
        if not paper_result(d):
            return out
        with tempfile.TemporaryDirectory() as tmp:
            f = pathlib.Path(tmp) / "candidate.toml"
            f.write_text(motions.to_toml(d))
            (r,) = shadow_family.shadow_family(
                [shadow.ShadowCase(str(f), True)],
                variants,
                FAMILY_SEED,
                family="design",
                model=_MODEL,
            )["scenarios"]
    except (ValueError, rollout.SimulationDiverged):
        return out
    s5, s2 = r["predicted_5ms"], r["predicted_2ms"]
    return dict(out, ok=True, score=(s5 + s2) / 2, s5=s5, s2=s2, n=len(r["transitions"]))


def perturb(p: dict, rng, rel: float) -> dict:
    q = {}
    for k, v in p.items():
        if k in FIXED:
            q[k] = v
        elif k in INTEGER:
            q[k] = v
        else:
            q[k] = round(float(v * (1 + rel * rng.uniform(-1, 1))), 4 if k != "margin" else 6)
    return q


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gens", type=int, default=12)
    ap.add_argument("--lam", type=int, default=8)
    ap.add_argument("--rel", type=float, default=0.04)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--variants", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        best = pool.apply(evaluate, ((START, a.variants),))
        print(json.dumps({"gen": 0, **best}), flush=True)
        for g in range(1, a.gens + 1):
            cands = [perturb(best["p"], rng, a.rel) for _ in range(a.lam)]
            outs = pool.map(evaluate, [(c, a.variants) for c in cands])
            for o in outs:
                if a.verbose:
                    print(json.dumps({"gen": g, "candidate": True, **o}), flush=True)
                if o["ok"] and o["score"] > best["score"]:
                    best = o
            print(json.dumps({"gen": g, **best}), flush=True)
    print(json.dumps({"best": best}))


if __name__ == "__main__":
    main()

"""Evaluation of a motion design against the paper's result, in both engines.

A design is a scenario dict (:mod:`tiltbot_mj.motions.designs`: ``stepover_dict``,
``walk_dict``). :func:`four_runs` runs it in MuJoCo and in the hybrid engine, each with and
without the ZMP correction; the outcomes of the four runs decide whether the design shows
what the paper reports (used by the design searches in ``research/``):

- stepover (Figs. 3-4, :func:`stepover_paper_result`): in both engines the corrected run does
  not fall and stands on the new foot (z = 5) over its last :data:`STAND_S` s (MuJoCo's
  contact flicker filtered as in ``tiltbot validate``); the uncorrected one tilts between the
  new foot's edges at least twice after the landing and falls;
- walk (:func:`walk_paper_result`): the corrected walk does not fall in either engine, the
  uncorrected one falls in both within :data:`MAX_FALL_S`.

:func:`stepover_agreement` measures how well the two corrected runs agree (the
cross-validation measures of ``tiltbot validate`` on the logged modes); :func:`perturbed`
moves a design's parameters by a seeded relative amount.
"""

from __future__ import annotations

import math

import numpy as np

STAND_S = 1.0  # s: the corrected stepover ends standing on the new foot for at least this long
MAX_FALL_S = 8.0  # s: the uncorrected walk must fall by then
ENGINES = ("mujoco", "hybrid")


def four_runs(d: dict, model=None):
    """``((engine, correction), log)`` of the scenario dict ``d`` in MuJoCo and in the hybrid
    engine, each with and without correction (``d`` is left with correction on)."""
    from tiltbot_mj.model.mjcf import load_model
    from tiltbot_mj.sim import rollout, scenario

    m = load_model() if model is None else model
    try:
        for engine in ENGINES:
            for corr in (True, False):
                d["control"]["correction"] = corr
                yield (engine, corr), rollout.run(m, scenario.from_dict(d), engine=engine)
    finally:
        d["control"]["correction"] = True


def stepover_outcomes(d: dict, model=None, stand_s: float = STAND_S) -> dict:
    """Per ``(engine, correction)``: ``fell``, ``fall_time``, ``alternations`` (tilt side
    changes after the landing), ``stands`` (on the new foot over the last ``stand_s``, s),
    ``segments`` (the filtered mode sequence) and ``alpha`` (N,) of the four runs."""
    from tiltbot_mj.motions import stepover as motions
    from tiltbot_mj.studies import validate

    out = {}
    for key, log in four_runs(d, model):
        tl = motions.landing_time(log.t, log.z)
        alt = motions.tilt_alternations(log.z[log.t > tl]) if math.isfinite(tl) else 0
        seg = validate.segments(log.t, log.z)
        out[key] = dict(
            fell=bool(log.fell),
            fall_time=float(log.fall_time) if log.fell else None,
            alternations=alt,
            stands=bool(seg[-1][1] == 5 and seg[-1][0] <= log.t[-1] - stand_s),
            segments=seg,
            alpha=log.q[:, 2].copy(),
        )
    return out


def stepover_paper_result(out: dict, alternations: int = 2) -> bool:
    """The stepover outcomes ``out`` (:func:`stepover_outcomes`) show the paper's result: in
    both engines the corrected run stands on the new foot, the uncorrected one falls after at
    least ``alternations`` changes of the tilted side (the paper's Fig. 4 rocks: 2)."""
    return all(
        not out[(e, True)]["fell"]
        and out[(e, True)]["stands"]
        and out[(e, False)]["fell"]
        and out[(e, False)]["alternations"] >= alternations
        for e in ENGINES
    )


def stepover_agreement(out: dict) -> dict:
    """Agreement of the corrected runs of :func:`stepover_outcomes`: ``same_modes``,
    ``common_prefix`` (leading segments with equal modes), ``modes_mujoco``, ``modes_hybrid``,
    ``prefix_gap_s`` (largest transition gap in the prefix, s) and ``alpha_rms`` (rad)."""
    a, b = out[("mujoco", True)], out[("hybrid", True)]
    sa, sb = a["segments"], b["segments"]
    ma, mb = [z for _, z in sa], [z for _, z in sb]
    n = 0
    while n < min(len(ma), len(mb)) and ma[n] == mb[n]:
        n += 1
    gap = max((abs(x[0] - y[0]) for x, y in zip(sa[1:n], sb[1:n])), default=0.0)
    k = min(len(a["alpha"]), len(b["alpha"]))
    return {
        "same_modes": ma == mb,
        "common_prefix": n,
        "modes_mujoco": ma,
        "modes_hybrid": mb,
        "prefix_gap_s": round(gap, 4),
        "alpha_rms": float(np.sqrt(np.mean((a["alpha"][:k] - b["alpha"][:k]) ** 2))),
    }


def walk_outcomes(d: dict, model=None) -> dict:
    """``{(engine, correction): (fell, fall_time, steps, distance)}`` of the four runs of the
    walk ``d`` (steps: :func:`tiltbot_mj.motions.gait.real_steps`; distance: ``xi`` travelled,
    m)."""
    from tiltbot_mj.motions import gait

    return {
        key: (
            bool(log.fell),
            float(log.fall_time) if log.fell else None,
            gait.real_steps(log.t, log.z),
            round(float(log.q[-1, 0] - log.q[0, 0]), 3),
        )
        for key, log in four_runs(d, model)
    }


def walk_paper_result(out: dict) -> bool:
    """Walks with correction and falls without it (within :data:`MAX_FALL_S`), in both
    engines (``out`` from :func:`walk_outcomes`)."""
    return all(
        not out[(e, True)][0] and out[(e, False)][0] and out[(e, False)][1] < MAX_FALL_S
        for e in ENGINES
    )


def perturbed(params: dict, rng, rel: float = 0.02, fixed=(), digits: int | None = 4) -> dict:
    """A seeded perturbation of ``params``: every parameter not in ``fixed`` multiplied by
    ``1 + rel * N(0, 1)``, drawn in the dict's order from ``rng`` (a
    ``numpy.random.Generator``, or a seed for ``numpy.random.default_rng``), rounded to
    ``digits`` decimals (None: not rounded)."""
    r = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    out = {}
    for k, v in params.items():
        if k in fixed:
            out[k] = v
            continue
        moved = v * (1 + rel * r.standard_normal())
        out[k] = moved if digits is None else round(moved, digits)
    return out

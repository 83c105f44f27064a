"""A (1 + lambda) search for a walk whose transitions the rigid model predicts (shadowing).

    python research/search_walk_shadow.py [--stages 6] [--lam 8] [--rel 0.03] [--periods 3]
        [--seed 1] [--workers 2] [--around JSON] [--verbose]
    python research/search_walk_shadow.py --sample N [--rel 0.04] [--seed 5] [--around JSON]

Issue 17 asks shadowing (``tiltbot validate --shadow``) to predict 95 % of the corrected walk's
transitions within 5 ms and 90 % within 2 ms; the shipped walk has 74 % and 63 %, its misses
repeating every step (docs/validation.md). The walk is a periodic orbit, so the first
``--periods`` gait periods of a design tell its whole run's rate; this search scores a design
by the mean of its two shares over them (``shadow.shadow_case`` on ``validate.load_case`` of
the design's scenario, cut to that duration), starting from ``designs.WALK`` (or ``--around``)
and moving the fifteen numbers of ``gait.WalkParams`` by uniform factors in ``1 +- rel``.

A candidate replaces the current design only when it scores higher and keeps what the shipped
walk has (:func:`acceptable`, checked only for the candidates that would be accepted): the
paper's result over the whole walk in both engines, a period-1 hybrid orbit and the horizon
comparison's agreement. One JSON line per stage: its best design, score and shares
(``--verbose``: also every candidate's score and each one rejected); the last line also has
the whole run's shadowing of the final design (both shares, its misses by cause). About 2 s
per candidate and period on one core, the candidates on ``--workers`` processes.

``--sample N`` draws N designs around the start instead and prints, per design, its score and
every criterion of :func:`criteria` separately (about 10 s per design on two cores), to see
which of them the designs that shadow better lose.
"""

import argparse
import json
import multiprocessing

import numpy as np
from search_walk_lift import PERIODIC_RAD, drift

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs, gait
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import shadow, validate

KEYS = (
    "step", "back", "com_start", "com_shift", "lift", "lift_pass", "lift_mid", "tilt",
    "com_land", "swing_time", "reach_time", "tilt_time", "shift_time", "lift_time", "time_scale",
)  # fmt: skip


def full_params(around: dict) -> dict:
    """The fifteen numbers of ``gait.WalkParams`` of the design ``around`` (its defaults where
    it does not set them)."""
    p = gait.WalkParams(**{**around, "start_guess": gait.KNEE_FORWARD})
    return {k: float(getattr(p, k)) for k in KEYS}


def score(job) -> dict:
    """Shadowing of the corrected walk ``params`` over its first ``periods`` gait periods:
    ``{"params", "score", "p5", "p2", "n"}`` (score = the mean of the two shares; 0 for a design
    out of reach of the inverse kinematics or one that falls in MuJoCo)."""
    params, periods = job
    m = load_model()
    try:
        d = designs.walk_dict(dict(params, start_guess=gait.KNEE_FORWARD))
    except ValueError as e:
        return dict(params=params, score=0.0, error=str(e))
    sc = scenario.from_dict(d)
    period = float(sum(d["trajectory"]["durations"]))
    duration = min(
        float(sc.sim.duration), float(d["trajectory"].get("t_start", 0.0)) + periods * period
    )
    case = validate.load_case(m, sc, duration=duration)
    r = shadow.shadow_case(m, case, control_dt=validate.control_step(m))
    if r["fell_mujoco"] or not r["transitions"]:
        return dict(params=params, score=0.0, fell=r["fell_mujoco"])
    p5, p2 = r["predicted_5ms"], r["predicted_2ms"]
    return dict(params=params, score=0.5 * (p5 + p2), p5=p5, p2=p2, n=len(r["transitions"]))


def criteria(params: dict) -> dict:
    """What the shipped walk has, for the design ``params``: per engine whether the corrected
    whole walk falls and the uncorrected one falls, the corrected hybrid orbit's drift (rad:
    alpha and beta one gait period apart over the last four periods; period-1 below
    ``PERIODIC_RAD``, as ``tiltbot analyze`` needs), and whether ``tiltbot validate`` agrees
    within MuJoCo's horizon."""
    m = load_model()
    d = designs.walk_dict(dict(params, start_guess=gait.KNEE_FORWARD))
    off = dict(d, control=dict(d["control"], correction=False))
    period = float(sum(d["trajectory"]["durations"]))
    out = {}
    for engine in ("mujoco", "hybrid"):
        log = rollout.run(m, scenario.from_dict(d), engine=engine)
        out[f"fell_{engine}"] = bool(log.fell)
        out[f"fell_uncorrected_{engine}"] = bool(
            rollout.run(m, scenario.from_dict(off), engine=engine).fell
        )
        if engine == "hybrid":
            out["drift"] = float(drift(log, period))
    out["agrees"] = bool(validate.validate(m, [scenario.from_dict(d)])["scenarios"][0]["agrees"])
    return out


def acceptable(params: dict) -> bool:
    """The design keeps what the shipped walk has (:func:`criteria`): the paper's result in
    both engines, a period-1 hybrid orbit and the horizon comparison's agreement."""
    c = criteria(params)
    return (
        not (c["fell_mujoco"] or c["fell_hybrid"])
        and c["fell_uncorrected_mujoco"]
        and c["fell_uncorrected_hybrid"]
        and c["drift"] < PERIODIC_RAD
        and c["agrees"]
    )


def sample(job) -> dict:
    """One design of ``--sample``: its score (:func:`score`) and its :func:`criteria`."""
    params, periods = job
    row = score(job)
    if row["score"] > 0:
        row.update(criteria(params))
    return row


def whole_run(params: dict) -> dict:
    """Shadowing of the design's whole corrected walk: shares and misses by cause."""
    m = load_model()
    case = validate.load_case(
        m, scenario.from_dict(designs.walk_dict(dict(params, start_guess=gait.KNEE_FORWARD)))
    )
    r = shadow.shadow_case(m, case, control_dt=validate.control_step(m))
    return dict(n=len(r["transitions"]), p5=r["predicted_5ms"], p2=r["predicted_2ms"],
                causes=r["causes"])  # fmt: skip


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", type=int, default=6)
    ap.add_argument("--lam", type=int, default=8, help="candidates per stage")
    ap.add_argument("--rel", type=float, default=0.03, help="relative half-width of a move")
    ap.add_argument("--periods", type=int, default=3, help="gait periods scored")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--sample",
        type=int,
        default=0,
        metavar="N",
        help="instead: N designs drawn around the start, each scored with its criteria",
    )
    ap.add_argument("--verbose", action="store_true", help="print every stage's scores too")
    ap.add_argument("--around", help="the start design as a JSON object (default designs.WALK)")
    a = ap.parse_args(argv)
    if min(a.stages, a.lam, a.periods, a.workers) < 1 or not 0 < a.rel < 1:
        ap.error("--stages, --lam, --periods and --workers must be >= 1 and --rel in (0, 1)")
    rng = np.random.default_rng(a.seed)
    best = full_params(json.loads(a.around) if a.around else designs.WALK)
    if a.sample:
        jobs = [
            (
                {k: round(v * (1 + rng.uniform(-a.rel, a.rel)), 4) for k, v in best.items()},
                a.periods,
            )
            for _ in range(a.sample)
        ]
        with multiprocessing.Pool(a.workers) as pool:
            for row in pool.imap(sample, jobs):
                print(json.dumps(row), flush=True)
        return
    with multiprocessing.Pool(a.workers) as pool:
        cur = pool.map(score, [(best, a.periods)])[0]
        print(json.dumps(dict(stage=0, **cur)), flush=True)
        for stage in range(1, a.stages + 1):
            cands = [
                {k: round(v * (1 + rng.uniform(-a.rel, a.rel)), 4) for k, v in best.items()}
                for _ in range(a.lam)
            ]
            rows = sorted(
                pool.map(score, [(c, a.periods) for c in cands]), key=lambda r: -r["score"]
            )
            if a.verbose:
                print(json.dumps(dict(stage=stage, scores=[round(r["score"], 3) for r in rows])))
            for row in rows:
                if row["score"] <= cur["score"]:
                    break
                if acceptable(row["params"]):
                    cur, best = row, row["params"]
                    break
                if a.verbose:
                    print(json.dumps(dict(stage=stage, rejected=round(row["score"], 3))))
            print(json.dumps(dict(stage=stage, **cur)), flush=True)
    print(json.dumps(dict(final=True, **cur, whole_run=whole_run(best))), flush=True)


if __name__ == "__main__":
    main()

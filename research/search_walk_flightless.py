"""Seeded search for a walk without flight that keeps the paper's result, both engines in the loop.

    python research/search_walk_flightless.py box [--n 120] [--seed 1] [--workers 2]
    python research/search_walk_flightless.py local --around JSON [--n 14] [--seed 3]
                                             [--rel 0.04] [--variants 10] [--family-seed 7]
                                             [--agree]
    python research/search_walk_flightless.py chatter SCENARIO [SCENARIO ...]
    python research/search_walk_flightless.py clean [--n 200] [--seed 23] [--workers 2]
    python research/search_walk_flightless.py planned [--n 300] [--seed 1] [--excess LO:HI]

``box``: every numeric ``tiltbot_mj.gait.WalkParams`` but ``lift_pass`` and ``reach_time``
drawn uniformly from ``BOX`` (the knee-forward branch of the shipped design). A design is kept
when, over its first 15 s, the corrected walk in MuJoCo has no flight (z = 0) longer than 5 ms
and does not fall, and the uncorrected one falls; each kept design is printed as one JSON line
with the four runs (MuJoCo and the hybrid engine, with and without correction: flights longer
than 5 ms, the longest flight in s, steps, fell, fall time).

``local``: ``--n`` designs around ``--around`` (a JSON object of parameters, e.g. a line of
``box``; each parameter times ``1 + rel * U(-1, 1)``; the first design is ``--around`` itself),
kept as above, then scored by a robustness study (``tiltbot_mj.studies.robustness``, the
``target`` family: tempo and joint amplitudes +-2 %, contact time constant 2-8 ms, mu 0.7-2, a
0.5 or 1 ms step) of ``--variants`` variants in both engines: successes (at least 20 steps, no
fall) with and without correction, printed per design.

``--agree`` (local): before the screening, ``tiltbot validate``'s comparison of the design's
first 1.6 s (:func:`window_agreement`); a design is screened only when the engines agree over a
window of at least ``AGREE_WINDOW_S`` (one that contains the first exchange of feet), the
property that ``WALK_FLIGHTLESS`` lacks and ``WALK`` has (docs/motions.md). Each agreeing
design's row also has ``defaults`` (:func:`default_runs`): its whole runs at the defaults in
both engines, with and without correction.

``chatter``: :func:`contact_quality` of the corrected runs of the given scenarios in both
engines: how often MuJoCo's raw mode changes, how many of its runs are shorter than 3 ms
(contact flicker, e.g. a swing foot bouncing on the floor), how long each engine is in double
support, per gait cycle over the last four.

``clean``: designs drawn from ``CLEAN_BOX`` (``BOX`` with a higher swing foot: ``lift`` and
``lift_mid``), each run for 15 s: kept when the corrected walk has no flight longer than 5 ms
and does not fall in MuJoCo and does not fall in the hybrid engine; a kept row has both
engines' :func:`contact_quality` over its last two cycles and whether MuJoCo's uncorrected run
falls; a kept design that falls without correction also gets :func:`window_agreement`,
:func:`default_runs` and its hybrid run with sticking friction (``stick``: fell, steps).

``planned``: designs drawn from ``PLANNED_BOX`` (longer steps and slower legs than ``BOX``)
read by their plan first (:func:`plan_row`, no simulation): kept for simulation only when the
swing foot's heel is at least ``PLANNED_HEEL`` above the floor in the reach shape with the
stance foot flat (so the intended roll can come before the touchdown), no single-support leg
asks for less than ``PLANNED_LOAD`` of the weight (no planned take-off), and the ZMP of the
stable single-support legs passes a sole edge by an amount in ``--excess`` (m; default
``-1:0.04``); each kept design's four 12 s runs as in ``box``.

``tiltbot_mj.motions.designs.WALK_FLIGHTLESS`` (``scenarios/walk_flightless.toml``) is design 5
of ``local --seed 3`` around the one design that ``box --seed 1`` kept (about 25 minutes in all
on 2 cores); fresh studies with other seeds (``tiltbot robustness walk_flightless --engine both
--variants 30 --seed 11``) measure it (docs/motions.md).

The designs are built on ``designs.WALK_SLOW_LIFT`` (the walk shipped when the searches ran;
parameters not drawn come from it) without the tilt recovery (``walk_dict(..., recovery=False)``), as
they were when the search was run.
"""

import argparse
import json
import multiprocessing
import os
import sys
import tempfile

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.motions import designs, gait
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import robustness, validate

BOX = {
    "step": (0.17, 0.215),
    "swing_time": (0.15, 0.26),
    "com_start": (-0.075, -0.045),
    "back": (0.15, 0.22),
    "lift": (0.02, 0.045),
    "tilt_time": (0.12, 0.25),
    "time_scale": (1.2, 1.6),
    "com_land": (0.12, 0.16),
    "tilt": (-0.3, -0.18),
    "lift_mid": (0.04, 0.06),
    "shift_time": (0.12, 0.2),
    "lift_time": (0.12, 0.2),
    "com_shift": (-0.05, -0.03),
}
CLEAN_BOX = {**BOX, "lift": (0.025, 0.05), "lift_mid": (0.045, 0.07)}
PLANNED_BOX = {
    **CLEAN_BOX,
    "step": (0.19, 0.26),
    "swing_time": (0.15, 0.3),
    "com_start": (-0.075, -0.03),
    "back": (0.12, 0.22),
    "tilt_time": (0.12, 0.3),
    "time_scale": (1.2, 1.7),
    "com_land": (0.11, 0.17),
    "tilt": (-0.35, -0.18),
    "shift_time": (0.12, 0.35),
    "lift_time": (0.15, 0.4),
    "com_shift": (-0.06, -0.02),
    "reach_time": (0.15, 0.35),
}
PLANNED_HEEL = 0.008  # m: the swing heel's least clearance in the reach shape
PLANNED_LOAD = 0.2  # the least single-support load, in units of the weight
PLANNED_S = 12.0  # s of each run of a kept design
SCREEN_S = 15.0  # s of each screening run
AGREE_WINDOW_S = 0.8  # s: a validation window that contains the first exchange of feet
FLIGHT_S = 0.005  # flights up to this long are contact flicker, not a hop

_MODEL = None


def _model():
    """The packaged model, loaded once per process."""
    global _MODEL
    if _MODEL is None:
        _MODEL = load_model()
    return _MODEL


def flights(t, z) -> tuple[int, float]:
    """``(number of flights longer than FLIGHT_S, the longest flight in s)`` of a log's modes."""
    dt = float(t[1] - t[0])
    edges = np.diff(np.concatenate([[0], (np.asarray(z) == 0).astype(int), [0]]))
    lengths = (np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]) * dt
    return int(np.sum(lengths > FLIGHT_S)), float(lengths.max()) if len(lengths) else 0.0


def outcome(params: dict, engine: str, correction: bool, duration: float) -> tuple:
    """``(flights, longest flight, steps, fell, fall time)`` of one run of the design."""
    d = designs.walk_dict(params, designs.WALK_SLOW_LIFT, recovery=False)
    d["sim"]["duration"] = float(duration)
    d["control"]["correction"] = bool(correction)
    log = rollout.run(_model(), scenario.from_dict(d), engine=engine)
    n, longest = flights(log.t, log.z)
    fall = float(log.fall_time) if log.fell else None
    return n, longest, gait.real_steps(log.t, log.z), bool(log.fell), fall


def window_agreement(params: dict) -> dict:
    """``tiltbot validate``'s comparison of the walk design ``params`` over its first 1.6 s
    (up to MuJoCo's horizon): ``agrees``, ``window`` (s), both engines' modes, ``gap_ms``."""
    d = designs.walk_dict(params, designs.WALK_SLOW_LIFT, recovery=False)
    d["sim"]["duration"] = 1.6
    try:
        r = validate.validate(_model(), [scenario.from_dict(d)])["scenarios"][0]
    except ValueError as e:  # a key pose out of reach
        return {"agrees": False, "error": str(e)[:80]}
    gap = r["max_transition_gap_s"]
    return {
        "agrees": bool(r["agrees"]),
        "window": round(r["window_s"], 3),
        "mujoco": r["modes_mujoco"],
        "hybrid": r["modes_hybrid"],
        "gap_ms": None if not np.isfinite(gap) else round(gap * 1e3, 1),
    }


def contact_quality(log, period: float, cycles: int = 4) -> dict:
    """Over the last ``cycles`` gait periods (``period`` s) of a log: mode changes, runs shorter
    than 3 ms, and seconds of double support (z = -1), each per cycle."""
    t, z = np.asarray(log.t), np.asarray(log.z)
    zz = z[t >= t[-1] - cycles * period]
    dt = float(t[1] - t[0])
    ch = np.nonzero(np.diff(zz))[0]
    runs = np.diff(np.concatenate([[0], ch + 1, [len(zz)]])) * dt
    return {
        "changes": round(len(ch) / cycles, 1),
        "short": round(float(np.sum(runs < validate.FLICKER_S - 1e-9)) / cycles, 1),
        "double_s": round(float(np.sum(zz == DOUBLE_SUPPORT)) * dt / cycles, 3),
    }


def default_runs(params: dict) -> dict:
    """The design's whole runs at the defaults, per engine: with correction ``fell``,
    ``steps``, the longest flight (s), :func:`contact_quality` and, in MuJoCo, ``drift`` (the
    largest change of alpha and beta1..5 over one period in the last four, rad); without
    correction the fall time (``None``: no fall)."""
    d = designs.walk_dict(params, designs.WALK_SLOW_LIFT, recovery=False)
    period = float(sum(d["trajectory"]["durations"]))
    out = {}
    for engine in ("mujoco", "hybrid"):
        log = rollout.run(_model(), scenario.from_dict(d), engine=engine)
        r = {
            "fell": bool(log.fell),
            "steps": gait.real_steps(log.t, log.z),
            "longest_flight": flights(log.t, log.z)[1],
            **contact_quality(log, period),
        }
        if engine == "mujoco":
            k = int(round(period / float(log.t[1] - log.t[0])))
            last = np.nonzero(log.t >= log.t[-1] - 4 * period)[0]
            r["drift"] = float(np.abs(log.q[last, 2:] - log.q[last - k, 2:]).max())
        off = dict(d, control=dict(d["control"], correction=False))
        un = rollout.run(_model(), scenario.from_dict(off), engine=engine)
        r["uncorrected_fall"] = round(float(un.fall_time), 3) if un.fell else None
        out[engine] = r
    return out


def screen(params: dict):
    """The four runs of a kept design (module docstring), or None."""
    try:
        mc = outcome(params, "mujoco", True, SCREEN_S)
        if mc[3] or mc[0] > 0:
            return None
        mu = outcome(params, "mujoco", False, SCREEN_S)
        if not mu[3]:
            return None
        hc = outcome(params, "hybrid", True, SCREEN_S)
        hu = outcome(params, "hybrid", False, SCREEN_S)
    except ValueError:  # a key pose out of reach
        return None
    return {"mujoco/corr": mc, "mujoco/no-corr": mu, "hybrid/corr": hc, "hybrid/no-corr": hu}


def clean_row(params: dict) -> dict:
    """The ``clean`` stage's row of one design (module docstring)."""
    try:
        d = designs.walk_dict(params, designs.WALK_SLOW_LIFT, recovery=False)
    except ValueError:  # a key pose out of reach
        return {"kept": False, "why": "pose"}
    period = float(sum(d["trajectory"]["durations"]))

    def run(engine, correction):
        dd = dict(d, sim=dict(d["sim"], duration=SCREEN_S))
        dd["control"] = dict(d["control"], correction=correction)
        return rollout.run(_model(), scenario.from_dict(dd), engine=engine)

    mc = run("mujoco", True)
    if mc.fell or flights(mc.t, mc.z)[0] > 0:
        return {"kept": False, "why": "mujoco"}
    hc = run("hybrid", True)
    if hc.fell:
        return {"kept": False, "why": "hybrid"}
    row = {
        "kept": True,
        "mujoco": contact_quality(mc, period, cycles=2),
        "hybrid": contact_quality(hc, period, cycles=2),
        "uncorrected_falls": bool(run("mujoco", False).fell),
    }
    if row["uncorrected_falls"]:
        row["validate"] = window_agreement(params)
        row["defaults"] = default_runs(params)
        try:
            st = rollout.run(
                _model(),
                scenario.from_dict(dict(d, sim=dict(d["sim"], friction="stick"))),
                engine="hybrid",
            )
            row["stick"] = [bool(st.fell), gait.real_steps(st.t, st.z)]
        except rollout.SimulationDiverged as e:
            row["stick"] = str(e)[:60]
    return row


def plan_row(params: dict) -> dict:
    """What the design's plan asks of the ground over one step (legs 0-5;
    :mod:`tiltbot_mj.motions.feasibility`): ``heel`` (m, :func:`gait.reach_heel_clearance`),
    ``min_load`` (the least single-support load / (M g)) and ``excess`` (m: how far the ZMP of
    the stable single-support legs 0, 1 and 5 passes a sole edge at most; < 0 inside)."""
    from tiltbot_mj.motions import feasibility

    d = designs.walk_dict(params, designs.WALK_SLOW_LIFT, recovery=False)
    sc = scenario.from_dict(d)
    rows = feasibility.leg_table(_model(), sc.trajectory_obj(), samples=15)[: gait.LEGS_PER_STEP]
    single = [r for r in rows if r["stance"] != "both"]
    excess = [
        max(-r[r["stance"]]["zmp_min"], r[r["stance"]]["zmp_max"]) - gait.L_FOOT / 2
        for r in single
        if r["leg"] in (0, 1, 5)
    ]
    p = gait.WalkParams(**{**designs.WALK_SLOW_LIFT, **params})
    return {
        "heel": round(gait.reach_heel_clearance(p), 4),
        "min_load": round(feasibility.least_load(rows), 3),
        "excess": round(max(excess), 3) if excess else None,
    }


def _planned_job(job):
    params, lo, hi = job
    try:
        plan = plan_row(params)
    except ValueError:  # a key pose out of reach
        return params, {"error": "pose"}, None
    ok = plan["heel"] >= PLANNED_HEEL and plan["min_load"] >= PLANNED_LOAD
    if not (ok and plan["excess"] is not None and lo <= plan["excess"] <= hi):
        return params, plan, None
    runs = {
        f"{engine}/{'corr' if corr else 'no-corr'}": outcome(params, engine, corr, PLANNED_S)
        for engine in ("mujoco", "hybrid")
        for corr in (True, False)
    }
    return params, plan, runs


def _clean_job(params):
    return params, clean_row(params)


def _screen_job(params):
    return params, screen(params)


def study_successes(toml_text: str, variants: int, seed: int) -> dict:
    """Successes with (+) and without (-) correction per engine (``"mujoco+"``, ...) of a
    robustness study (``target`` family) of the scenario ``toml_text`` over ``variants``."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "design.toml")
        with open(path, "w") as f:
            f.write(toml_text)
        res = robustness.run_study(
            path,
            os.path.join(tmp, "study"),
            variants=variants,
            seed=seed,
            engines=("mujoco", "hybrid"),
            workers=2,
        )
    out: dict = {}
    for r in res.rows:
        key = f"{r['engine']}{'+' if r['correction'] else '-'}"
        out[key] = out.get(key, 0) + bool(r["success"])
    return out


def score(params: dict, variants: int, seed: int) -> dict:
    """:func:`study_successes` of the walk design ``params``."""
    return study_successes(
        gait.to_toml(designs.walk_dict(params, designs.WALK_SLOW_LIFT, recovery=False)),
        variants,
        seed,
    )


# the order in which ``local`` draws the parameters
LOCAL_ORDER = ("time_scale", "swing_time", "com_start", "back", "lift", "tilt_time")


def local_designs(base: dict, n: int, rng, rel: float) -> list[dict]:
    """``base`` and ``n - 1`` designs around it, each parameter drawn in ``LOCAL_ORDER``, then
    the others in ``base``'s order."""
    keys = [k for k in LOCAL_ORDER if k in base] + [k for k in base if k not in LOCAL_ORDER]
    out = [dict(base)]
    for _ in range(n - 1):
        out.append({k: round(base[k] * (1 + rel * rng.uniform(-1, 1)), 4) for k in keys})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("box", "local", "chatter", "clean", "planned"))
    ap.add_argument("scenarios", nargs="*", help="chatter: scenario names or .toml paths")
    ap.add_argument("--n", type=int, default=None, help="designs (box 120, local 14)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the draws (box 1, local 3)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--around", default=None, help="local: the design, a JSON object")
    ap.add_argument("--rel", type=float, default=0.04)
    ap.add_argument("--variants", type=int, default=10)
    ap.add_argument("--family-seed", type=int, default=7)
    ap.add_argument(
        "--agree",
        action="store_true",
        help="local: screen only designs whose first exchange of feet agrees in tiltbot validate",
    )
    ap.add_argument("--excess", default="-1:0.04", help="planned: LO:HI, m")
    a = ap.parse_args(argv)
    if a.stage == "planned":
        lo, hi = map(float, a.excess.split(":"))
        rng = np.random.default_rng(1 if a.seed is None else a.seed)
        n = 300 if a.n is None else a.n
        draws = [
            {k: round(float(rng.uniform(*v)), 4) for k, v in PLANNED_BOX.items()} for _ in range(n)
        ]
        with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
            for params, plan, runs in pool.imap(_planned_job, [(d, lo, hi) for d in draws]):
                print(json.dumps({"params": params, "plan": plan, "runs": runs}), flush=True)
        return
    if a.stage == "chatter":
        m = _model()
        for name in a.scenarios:
            sc = scenario.load(name)
            for engine in ("mujoco", "hybrid"):
                log = rollout.run(m, sc, engine=engine)
                q = contact_quality(log, sc.trajectory_obj().period())
                print(json.dumps({"scenario": name, "engine": engine, **q}), flush=True)
        return
    if a.stage == "clean":
        rng = np.random.default_rng(23 if a.seed is None else a.seed)
        n = 200 if a.n is None else a.n
        draws = [
            {k: round(float(rng.uniform(*CLEAN_BOX[k])), 4) for k in CLEAN_BOX} for _ in range(n)
        ]
        with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
            for i, (params, row) in enumerate(pool.imap(_clean_job, draws)):
                print(json.dumps({"design": i, "params": params, **row}), flush=True)
        return
    box = a.stage == "box"
    n = a.n if a.n is not None else (120 if box else 14)
    rng = np.random.default_rng(a.seed if a.seed is not None else (1 if box else 3))
    if box:
        draws = [{k: round(float(rng.uniform(*BOX[k])), 4) for k in BOX} for _ in range(n)]
        kept = 0
        with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
            for params, runs in pool.imap(_screen_job, draws):
                if runs is not None:
                    kept += 1
                    print(json.dumps({"params": params, "runs": runs}), flush=True)
        print(f"{kept} of {n} designs kept", file=sys.stderr)
        return
    if a.around is None:
        ap.error("local needs --around JSON (a design, e.g. the params of a box line)")
    for i, params in enumerate(local_designs(json.loads(a.around), n, rng, a.rel)):
        row = {"design": i, "params": params}
        if a.agree:
            row["validate"] = window_agreement(params)
            v = row["validate"]
            if not (v["agrees"] and v.get("window", 0) >= AGREE_WINDOW_S):
                print(json.dumps({**row, "kept": False}), flush=True)
                continue
            row["defaults"] = default_runs(params)
        runs = screen(params)
        row["kept"] = runs is not None
        if runs is not None:
            row["successes"] = score(params, a.variants, a.family_seed)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

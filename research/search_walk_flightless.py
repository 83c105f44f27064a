"""Seeded search for a walk without flight that keeps the paper's result, both engines in the loop.

    python research/search_walk_flightless.py box [--n 120] [--seed 1] [--workers 2]
    python research/search_walk_flightless.py local --around JSON [--n 14] [--seed 3]
                                             [--rel 0.04] [--variants 10] [--family-seed 7]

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

``tiltbot_mj.motions.designs.WALK_FLIGHTLESS`` (``scenarios/walk_flightless.toml``) is design 5
of ``local --seed 3`` around the one design that ``box --seed 1`` kept (about 25 minutes in all
on 2 cores); fresh studies with other seeds (``tiltbot robustness walk_flightless --engine both
--variants 30 --seed 11``) measure it (docs/motions.md).
"""

import argparse
import json
import multiprocessing
import os
import sys
import tempfile

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs, gait
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import robustness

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
SCREEN_S = 15.0  # s of each screening run
FLIGHT_S = 0.005  # flights up to this long are contact flicker, not a hop

_MODEL = None


def flights(t, z) -> tuple[int, float]:
    """``(number of flights longer than FLIGHT_S, the longest flight in s)`` of a log's modes."""
    dt = float(t[1] - t[0])
    edges = np.diff(np.concatenate([[0], (np.asarray(z) == 0).astype(int), [0]]))
    lengths = (np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]) * dt
    return int(np.sum(lengths > FLIGHT_S)), float(lengths.max()) if len(lengths) else 0.0


def outcome(params: dict, engine: str, correction: bool, duration: float) -> tuple:
    """``(flights, longest flight, steps, fell, fall time)`` of one run of the design."""
    global _MODEL
    if _MODEL is None:
        _MODEL = load_model()
    d = designs.walk_dict(params)
    d["sim"]["duration"] = float(duration)
    d["control"]["correction"] = bool(correction)
    log = rollout.run(_MODEL, scenario.from_dict(d), engine=engine)
    n, longest = flights(log.t, log.z)
    fall = float(log.fall_time) if log.fell else None
    return n, longest, gait.real_steps(log.t, log.z), bool(log.fell), fall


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
    return study_successes(gait.to_toml(designs.walk_dict(params)), variants, seed)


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
    ap.add_argument("stage", choices=("box", "local"))
    ap.add_argument("--n", type=int, default=None, help="designs (box 120, local 14)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the draws (box 1, local 3)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--around", default=None, help="local: the design, a JSON object")
    ap.add_argument("--rel", type=float, default=0.04)
    ap.add_argument("--variants", type=int, default=10)
    ap.add_argument("--family-seed", type=int, default=7)
    a = ap.parse_args(argv)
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
        runs = screen(params)
        row = {"design": i, "params": params, "kept": runs is not None}
        if runs is not None:
            row["successes"] = score(params, a.variants, a.family_seed)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

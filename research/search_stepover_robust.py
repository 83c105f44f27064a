"""Seeded search for a stepover that shows the paper's result over the robustness family.

    python research/search_stepover_robust.py box [--n 300] [--seed 1] [--agree MS]
    python research/search_stepover_robust.py local --around JSON [--n 14] [--seed 3]
                                           [--rel 0.04] [--variants 10] [--family-seed 7]

Both stages build on ``tiltbot_mj.motions.designs.STEPOVER_HOPPING`` (the design shipped before
the one found from this box by ``research/search_stepover_wholerun.py``).
``box``: the parameters of its poses and times drawn uniformly from ``BOX`` (``hold_after``, the
time simulated after the descent, set to 3 s there: the slower shift leaves less of the default 2.4 s), the others
(``n_shift``, ``t_start``, ``swing_time``, ``swing_lam``) kept. The box is the family of a slow
weight shift (0.7-1.3 s in double support, where the shipped design shifts in 0.32 s and hops
onto the new foot) and a slower lift and rise of the old foot.
A design is kept when at the model's defaults, in both engines, the corrected
stepover succeeds by ``tiltbot robustness``'s rule (``stand-new``: flat on the new foot over the
last 0.5 s, no fall) and the uncorrected one does not. Each kept design is one JSON line
``{"pose": ..., "time": ..., "flights": [MuJoCo, hybrid], "same_modes": [with, without],
"gap_ms": [with, without], "fall": [MuJoCo, hybrid]}``: the corrected runs' flights longer than
5 ms after the landing, whether the filtered mode sequences (``validate.segments``) are equal in
the two engines and the largest transition gap between them (ms, ``null`` when the sequences
differ), and the uncorrected runs' fall times (s, ``null``: no fall). ``--agree MS`` keeps only
the designs whose uncorrected runs fall in both engines and whose sequences are equal with
and without correction, every transition within MS ms (issue 16's whole-run target is 10).

``local``: ``--n`` designs around ``--around`` (a JSON object ``{"pose": ..., "time": ...}``,
e.g. a line of ``box``; each parameter times ``1 + rel * U(-1, 1)``; the first design is
``--around`` itself), screened as above, then scored by a robustness study
(``tiltbot_mj.studies.robustness``, ``target`` family) of ``--variants`` variants in both
engines: successes with (+) and without (-) correction.
"""

import argparse
import json
import multiprocessing
import sys

import numpy as np
from search_walk_flightless import flights, study_successes

from tiltbot_mj import load_model
from tiltbot_mj.motions import designs
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import robustness, validate

FIXED = {"n_shift", "t_start"}
BOX = {
    "step": (0.105, 0.125),
    "lift": (0.010, 0.016),
    "press": (0.0, 0.003),
    "lam_tall": (0.65, 0.9),
    "a_hip": (0.05, 0.15),
    "a_knee": (-0.42, -0.2),
    "hover": (0.010, 0.020),
    "shift_time": (0.7, 1.3),
    "lift_time": (0.15, 0.4),
    "rise_time": (0.2, 0.6),
    "osc_time": (0.5, 0.9),
    "descent_time": (0.15, 0.3),
    "hold_after": (3.0, 3.0),
}
_MODEL = None


def _run(d: dict, engine: str, correction: bool):
    global _MODEL
    if _MODEL is None:
        _MODEL = load_model()
    d["control"]["correction"] = bool(correction)
    return rollout.run(_MODEL, scenario.from_dict(d), engine=engine)


def _gap_ms(a, b):
    """Largest transition gap (ms) of two equal filtered sequences, else None."""
    if [z for _, z in a] != [z for _, z in b]:
        return None
    return round(max((abs(x[0] - y[0]) for x, y in zip(a, b)), default=0.0) * 1e3, 1)


def screen(pose: dict, time: dict):
    """The kept design's JSON row (module docstring), or None."""
    try:
        d = designs.stepover_dict(pose, time, design=designs.STEPOVER_HOPPING)
        logs = {}
        for engine, corr in (
            ("mujoco", True),
            ("mujoco", False),
            ("hybrid", True),
            ("hybrid", False),
        ):
            log = logs[engine, corr] = _run(d, engine, corr)
            if robustness.success(log, "stand-new") != corr:
                return None
    except (ValueError, rollout.SimulationDiverged):
        return None
    fl, same, gaps = [], [], []
    for engine in ("mujoco", "hybrid"):
        log = logs[engine, True]
        after = log.t > motions.landing_time(log.t, log.z)
        fl.append(flights(log.t[after], log.z[after])[0])
    for corr in (True, False):
        a, b = (validate.segments(logs[e, corr].t, logs[e, corr].z) for e in ("mujoco", "hybrid"))
        g = _gap_ms(a, b)
        same.append(g is not None)
        gaps.append(g)
    falls = [
        float(logs[e, False].fall_time) if logs[e, False].fell else None
        for e in ("mujoco", "hybrid")
    ]
    return {
        "pose": pose,
        "time": time,
        "flights": fl,
        "same_modes": same,
        "gap_ms": gaps,
        "fall": falls,
    }


def agrees(row: dict, ms: float) -> bool:
    """The uncorrected runs fall in both engines and the sequences agree within ``ms``."""
    return None not in row["fall"] and all(g is not None and g <= ms for g in row["gap_ms"])


def _screen_job(pt):
    return screen(*pt)


def score(pose: dict, time: dict, variants: int, seed: int) -> dict:
    """Successes with (+) and without (-) correction per engine over ``variants`` variants."""
    d = designs.stepover_dict(pose, time, design=designs.STEPOVER_HOPPING)
    return study_successes(motions.to_toml(d), variants, seed)


def _moved(base: dict, rng, rel: float) -> dict:
    return {
        k: (v if k in FIXED else round(float(v * (1 + rel * rng.uniform(-1, 1))), 4))
        for k, v in base.items()
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("box", "local"))
    ap.add_argument("--n", type=int, default=None, help="designs (box 300, local 14)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the draws (box 1, local 3)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--around", default=None, help='local: {"pose": {...}, "time": {...}}')
    ap.add_argument("--rel", type=float, default=0.04)
    ap.add_argument("--variants", type=int, default=10)
    ap.add_argument("--family-seed", type=int, default=7)
    ap.add_argument(
        "--agree", type=float, default=None, metavar="MS", help="box: keep whole-run agreement"
    )
    a = ap.parse_args(argv)
    box = a.stage == "box"
    n = a.n if a.n is not None else (300 if box else 14)
    rng = np.random.default_rng(a.seed if a.seed is not None else (1 if box else 3))
    if box:
        draws = []
        for _ in range(n):
            x = {k: round(float(rng.uniform(*BOX[k])), 4) for k in BOX}
            pose = {k: v for k, v in x.items() if k in designs.STEPOVER_HOPPING["poses"]}
            draws.append((pose, {k: v for k, v in x.items() if k not in pose}))
        kept = 0
        with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
            for row in pool.imap(_screen_job, draws):
                if row is not None and (a.agree is None or agrees(row, a.agree)):
                    kept += 1
                    print(json.dumps(row), flush=True)
        print(f"{kept} of {n} designs kept", file=sys.stderr)
        return
    if a.around is None:
        ap.error('local needs --around JSON ({"pose": {...}, "time": {...}}, e.g. a box line)')
    base = json.loads(a.around)
    pose0 = {**designs.STEPOVER_HOPPING["poses"], **base.get("pose", {})}
    time0 = {
        "hold_after": designs.STEPOVER_HOPPING["hold_after"],
        **designs.STEPOVER_HOPPING["times"],
        **base.get("time", {}),
    }
    for i in range(n):
        pose, time = (
            (pose0, time0) if i == 0 else (_moved(pose0, rng, a.rel), _moved(time0, rng, a.rel))
        )
        row = screen(pose, time)
        out = {"design": i, "kept": row is not None, **(row or {"pose": pose, "time": time})}
        if row is not None:
            out["successes"] = score(pose, time, a.variants, a.family_seed)
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()

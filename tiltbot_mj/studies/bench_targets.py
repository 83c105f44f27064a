"""The speed targets of ``tiltbot bench``: each cost measured beside its baseline in one run.

Rows (keys of the ``targets`` section; every time the best of ``repeats`` runs after a warm-up,
the two sides of a ratio run alternately so that load on the machine hits both alike):

``hybrid_walk``
    The hybrid engine over the whole walk (30.8 s) ÷ a bare loop of plain ``mj_step`` calls on
    the same model replaying the torques that MuJoCo's closed loop logged over the same walk
    (``d.ctrl[:] = tau`` per control step, then the physics steps of the step): the floor of any
    MuJoCo-driven loop. Target <= 10x, goal <= 5x.
``analyze_walk``
    ``tiltbot analyze walk`` (the hybrid engine's fixed point and Floquet multipliers, its
    perturbed runs on its default 2 worker processes) ÷ the same bare walk, one run.
    Target <= 90x (about 25 s), goal <= 45x (about 10 s).
``analytic``
    ``AnalyticModel.mass_matrix(q) + bias(q, qd)`` per call ÷ Pinocchio's ``crba`` + ``rnea``
    (qdd = 0) on the same robot (:mod:`tiltbot_mj.model.pinocchio`) and states, both from
    Python (measured in the ``analytic`` section, its ``pinocchio`` part).
    Target <= 1.5x, goal <= 1x. ``{"available": false}`` without Pinocchio
    (``pip install "tiltbot_mj[bench]"``).
``closed_loop``
    The closed-loop stepover per physics step ÷ bare (from the ``closed_loop`` section).
    Target <= 2x, goal <= 1.5x.
``env_overhead``
    dm_control's ``tiltbot walk`` task: microseconds per ``env.step`` minus its physics steps at
    bare cost (the same actions replayed through ``mj_step``), beside the same for dm_control's
    own ``walker walk`` (measured in :mod:`tiltbot_mj.apps.bench`, the environments' layer).
    Target: no more than the walker's; goal: half of it.
``sweep``
    A sweep of full-length walks on 2 workers ÷ on 1 (the jobs' phase). Target >= 1.9x, goal
    >= 1.95x. Beside it ``machine_ratio``: the same for plain arithmetic in the same pool
    (:func:`machine_scaling`), measured in the same rounds: what the machine's two cores give
    at best; ``of_machine``: the sweep's share of it.
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

ROWS = ("hybrid_walk", "analyze_walk", "analytic", "closed_loop", "env_overhead", "sweep")
# (kind, target, goal): "max" = at most, "min" = at least
TARGETS = {
    "hybrid_walk": ("max", 10.0, 5.0),
    "analyze_walk": ("max", 90.0, 45.0),
    "analytic": ("max", 1.5, 1.0),
    "closed_loop": ("max", 2.0, 1.5),
    "env_overhead": ("max", 1.0, 0.5),
    "sweep": ("min", 1.9, 1.95),
}


def best_pair(fa, fb, repeats: int) -> tuple[float, float]:
    """Smallest wall times (s) of ``fa()`` and ``fb()`` (``fb`` may be None), called
    alternately ``repeats`` times each, so that a burst of load on the machine hits both alike."""
    ta = tb = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fa()
        ta = min(ta, time.perf_counter() - t0)
        if fb is not None:
            t0 = time.perf_counter()
            fb()
            tb = min(tb, time.perf_counter() - t0)
    return ta, tb


def bare_replay(m, log, nstep: int):
    """A function that replays ``log``'s torques (rows (N, 5)) through plain ``mj_step`` calls
    on ``m`` from the log's first state: ``nstep`` physics steps per row, ``log.steps`` in all."""
    import mujoco

    d = mujoco.MjData(m)
    q0, qd0 = np.array(log.q[0]), np.array(log.qd[0])
    taus, steps = np.asarray(log.tau), int(log.steps)

    def bare():
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = q0, qd0
        done = 0
        for tau in taus:
            if done >= steps:
                break
            d.ctrl[:] = tau
            n = min(nstep, steps - done)
            mujoco.mj_step(m, d, n)
            done += n

    return bare


def _bare_walk(model, quick: bool):
    """(scenario, bare-loop function) of the walk (1 s of it with ``quick``)."""
    from tiltbot_mj.sim import rollout, scenario

    sc = scenario.load("walk", ["sim.duration=1.0"] if quick else [])
    log = rollout.run(model, sc)
    m, _, nstep = rollout.prepare_model(model, sc)
    return sc, bare_replay(m, log, nstep)


def row_hybrid_walk(model, sc, bare, repeats: int) -> dict:
    """The hybrid engine over ``sc`` beside the bare replay of MuJoCo's walk."""
    from tiltbot_mj.sim import rollout

    walls = []

    def hybrid():
        log = rollout.run(model, sc, engine="hybrid")
        walls.append(float(log.sim_wall_s))

    from tiltbot_mj.sim import scenario

    rollout.run(model, scenario.load("walk", ["sim.duration=0.2"]), engine="hybrid")  # warm-up
    t_end_to_end, t_bare = best_pair(hybrid, bare, repeats)
    t_h = min(walls)
    return {
        "simulated_s": float(sc.sim.duration),
        "hybrid_s": t_h,
        "hybrid_end_to_end_s": t_end_to_end,
        "bare_s": t_bare,
        "ratio": t_h / t_bare,
        "realtime_factor": float(sc.sim.duration) / t_h,
    }


def row_analyze_walk(model, sc, bare, repeats: int) -> dict:
    """``analyze`` of the walk (the CLI's defaults) beside the same bare walk."""
    from tiltbot_mj.studies import analyze

    res = {}

    def run():
        res.update(analyze.analyze(model, sc))

    t_a, t_bare = best_pair(run, bare, repeats)
    mult = np.asarray(res.get("floquet_multipliers", []), float).reshape(-1, 2)
    return {
        "analyze_s": t_a,
        "bare_s": t_bare,
        "ratio": t_a / t_bare,
        "largest_multiplier": float(np.max(np.hypot(mult[:, 0], mult[:, 1])))
        if len(mult)
        else None,
    }


def _spin(units: int) -> int:
    """``units`` fixed amounts of plain integer arithmetic (no memory traffic, no imports): a
    job that any machine runs on two cores at twice the rate of one, unless the cores share."""
    s = 0
    for _ in range(units):
        for i in range(1_000_000):
            s += i * i % 7
    return s


def _no_warm_up() -> None:
    pass


def machine_scaling(units: int = 4) -> tuple[float, float]:
    """``(one, two)``: wall times (s) of ``2 * units`` of :func:`_spin` on one worker of a
    started pool and of ``units`` on each of two at once; ``one / two`` is what this machine's
    two cores give a job with no overhead at all."""
    from tiltbot_mj.studies import sweep

    with sweep.local_pool(2, _no_warm_up) as (pool, _):
        t0 = time.perf_counter()
        pool.submit(_spin, 2 * units).result()
        one = time.perf_counter() - t0
        t0 = time.perf_counter()
        for f in [pool.submit(_spin, units) for _ in range(2)]:
            f.result()
        return one, time.perf_counter() - t0


def row_sweep(quick: bool) -> dict:
    """The same sweep of full-length walks on 1 and 2 workers: the jobs' phase, best of
    ``repeats``; beside it, in the same rounds, the machine's own scaling
    (:func:`machine_scaling`), the ceiling of any sweep here."""
    from tiltbot_mj.studies import sweep

    n = 4 if quick else 12
    params = [sweep.parse_param(f"control.kp=300:600:{n}")]
    overrides = ["sim.duration=0.3"] if quick else []
    repeats = 1 if quick else 5  # this machine's speed drifts by up to 1.8x within seconds
    best = {1: float("inf"), 2: float("inf"), "one": float("inf"), "two": float("inf")}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repeats):  # alternately, so that load on the machine hits both alike
            for w in (1, 2):
                res = sweep.run_sweep(
                    "walk", params, os.path.join(tmp, f"w{w}-{rep}"), overrides=overrides, workers=w
                )
                best[w] = min(best[w], res.elapsed_s)
            one, two = machine_scaling(1 if quick else 4)
            best["one"], best["two"] = min(best["one"], one), min(best["two"], two)
    ratio, machine = best[1] / best[2], best["one"] / best["two"]
    return {
        "jobs": n,
        "elapsed_s_1": best[1],
        "elapsed_s_2": best[2],
        "ratio": ratio,
        "machine_ratio": machine,
        "of_machine": ratio / machine,
        "full_length": not quick,
        "cpus": os.cpu_count(),
    }


def bench_targets(model, sections: dict, quick: bool = False, env_row=None) -> dict:
    """Every row of the module docstring (a row that raises is ``{"error": ...}``), each with
    its ``target`` and ``goal`` verdicts; ``sections``: the other sections of ``tiltbot bench``
    (the ``closed_loop`` row and the ``analytic`` one, its ``pinocchio`` part, come from them).
    ``env_row(quick) -> dict``: the ``env_overhead`` row,
    measured by the layer that owns the environments (``tiltbot_mj.apps.bench``); without it
    the row is not measured."""
    repeats = 1 if quick else 3
    out: dict = {}
    try:
        sc, bare = _bare_walk(model, quick)
    except Exception as exc:  # reported in the walk rows
        sc = bare = None
        walk_error = f"{type(exc).__name__}: {exc}"
    rows = {
        "hybrid_walk": lambda: row_hybrid_walk(model, sc, bare, repeats),
        "analyze_walk": lambda: row_analyze_walk(model, sc, bare, 1),
        "analytic": lambda: dict(
            sections["analytic"].get("pinocchio", {"error": "the analytic section did not run"})
        ),
        "closed_loop": lambda: {"ratio": sections["closed_loop"]["ratio"]},
        "env_overhead": lambda: (
            env_row(quick) if env_row else {"error": "measured by tiltbot bench only"}
        ),
        "sweep": lambda: row_sweep(quick),
    }
    for name in ROWS:
        if name in ("hybrid_walk", "analyze_walk") and sc is None:
            out[name] = {"error": walk_error}
            continue
        if quick and name == "analyze_walk":
            out[name] = {"available": False, "error": "not run with --quick"}
            continue
        try:
            row = rows[name]()
        except Exception as exc:  # keep the other rows
            row = {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
        kind, target, goal = TARGETS[name]
        value = row.get("ratio")
        if value is not None and np.isfinite(value):
            row["target"] = bool(value <= target if kind == "max" else value >= target)
            row["goal"] = bool(value <= goal if kind == "max" else value >= goal)
        out[name] = row
    return out

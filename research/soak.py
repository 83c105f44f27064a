#!/usr/bin/env python
"""Soak test: many short closed-loop rollouts with random parameters, counted by outcome.

    python research/soak.py [--n 300] [--seed 0] [--workers 4] [--hybrid 0.1] [--cli]

Rollout i draws its settings from ``numpy.random.default_rng([seed, i])`` (so any single
rollout can be repeated with ``--only i``): a shipped scenario, the engine (hybrid with
probability ``--hybrid``), and within sane ranges: kp (log-uniform 50..2e5 1/s^2: the top is stiff enough to
diverge at a 1 ms step), kd
(0..120 1/s), margin (0..0.06 m), correction on/off, filter variant, initial noise of beta
(0..0.05 rad) and beta_dot (0..0.5 rad/s) with a random ``--seed``, timestep (0.25, 0.5 or
1 ms; control step 1 ms) and duration (0.1..1.5 s; 0.05..0.3 s for the hybrid engine).

Outcomes: ``finished`` (ran to the end standing), ``fell``, ``diverged`` (the run stopped
with ``SimulationDiverged``; with ``--cli``: exit status 3). Anything else is a failure: an
unexpected exception, bad input rejected for settings drawn from these ranges (exit 2), or a
log with non-finite numbers reported as a result. Failures are printed with their settings
and the script exits with status 1; otherwise it prints the counts and exits 0.

By default each rollout calls ``tiltbot_mj.rollout.run`` (the code path of ``tiltbot run``
without writing files); ``--cli`` runs ``tiltbot run`` itself in-process per rollout
(``tiltbot_mj.apps.cli.main``, outputs into a temporary directory; slower: it draws the plots).
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import json
import math
import multiprocessing
import sys
import tempfile
import time
import traceback

import numpy as np

SCENARIOS = ("stand", "drop_flat", "drop_edge", "flight", "tilt_push", "stepover", "walk")


def draw(seed: int, i: int, hybrid_fraction: float) -> dict:
    """Settings of rollout ``i``: scenario, engine, seed and ``--set`` overrides."""
    rng = np.random.default_rng([seed, i])
    engine = "hybrid" if rng.random() < hybrid_fraction else "mujoco"
    name = SCENARIOS[rng.integers(len(SCENARIOS))]
    duration = rng.uniform(0.05, 0.3) if engine == "hybrid" else rng.uniform(0.1, 1.5)
    timestep = [0.00025, 0.0005, 0.001][rng.integers(3)]
    sets = [
        f"sim.duration={duration!r}",
        f"sim.timestep={timestep!r}",
        "sim.control_dt=0.001",
        f"control.kp={float(np.exp(rng.uniform(np.log(50.0), np.log(2e5))))!r}",
        f"control.kd={float(rng.uniform(0.0, 120.0))!r}",
        f"control.margin={float(rng.uniform(0.0, 0.06))!r}",
        f"control.correction={'true' if rng.random() < 0.8 else 'false'}",
        f'control.variant="{["all", "ankle"][rng.integers(2)]}"',
        f"initial.noise={float(rng.uniform(0.0, 0.05))!r}",
        f"initial.noise_qd={float(rng.uniform(0.0, 0.5))!r}",
    ]
    return {
        "i": i,
        "scenario": name,
        "engine": engine,
        "seed": int(rng.integers(2**31)),
        "sets": sets,
    }


def _finite_log(log) -> bool:
    return all(
        np.all(np.isfinite(np.asarray(getattr(log, k), float))) for k in ("t", "q", "qd", "tau")
    )


def run_one(job: dict) -> dict:
    """Run one rollout; returns ``job`` with ``outcome``, ``t_end``, ``wall_s``, ``error``."""
    t0 = time.perf_counter()
    res = dict(job, outcome="failure", t_end=math.nan, error="")
    try:
        if job.get("cli"):
            _run_cli(job, res)
        else:
            _run_library(job, res)
    except Exception:  # anything unexpected is a failure, reported with its traceback
        res["outcome"] = "failure"
        res["error"] = traceback.format_exc()
    res["wall_s"] = time.perf_counter() - t0
    return res


def _run_library(job, res):
    from tiltbot_mj.model.mjcf import load_model
    from tiltbot_mj.sim import rollout, scenario

    model = _model()
    sc = scenario.load(job["scenario"], job["sets"])
    try:
        log = rollout.run(
            model if model is not None else load_model(), sc, engine=job["engine"], seed=job["seed"]
        )
    except rollout.SimulationDiverged as exc:
        if not _finite_log(exc.log):
            res["error"] = f"diverged log holds non-finite numbers: {exc}"
            return
        res.update(
            outcome="diverged",
            error=str(exc),
            t_end=float(exc.log.t[-1]) if len(exc.log.t) else 0.0,
        )
        return
    if not _finite_log(log):
        res["error"] = "log with non-finite numbers reported as a result"
        return
    res.update(outcome="fell" if log.fell else "finished", t_end=float(log.t[-1]))


def _run_cli(job, res):
    import contextlib
    import io as _io
    import pathlib

    from tiltbot_mj.apps import cli

    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "run"
        argv = [
            "run",
            job["scenario"],
            "--engine",
            job["engine"],
            "--seed",
            str(job["seed"]),
            "--out",
            str(out),
            "--quiet",
        ]
        for s in job["sets"]:
            argv += ["--set", s]
        err = _io.StringIO()
        with contextlib.redirect_stderr(err):
            rc = cli.main(argv)
        lines = err.getvalue().strip().splitlines()
        if rc not in (0, 3):
            res["error"] = f"exit status {rc}: {err.getvalue().strip()}"
            return
        summary = json.loads((out / "summary.json").read_text())
        from tiltbot_mj.sim import io

        log = io.log_from_npz(out / "log.npz")
        if not _finite_log(log):
            res["error"] = "log with non-finite numbers written"
            return
        if rc == 3:
            if len(lines) != 1 or not summary["incomplete"]:
                res["error"] = f"exit 3 without one error line / incomplete summary: {lines}"
                return
            res.update(outcome="diverged", error=lines[0], t_end=summary["simulated_time"])
            return
        if lines:
            res["error"] = f"exit 0 with stderr output: {lines}"
            return
        res.update(
            outcome="fell" if summary["fell"] else "finished", t_end=summary["simulated_time"]
        )


_MODEL = None


def _model():
    return _MODEL


def _init_worker():
    global _MODEL
    from tiltbot_mj.model.mjcf import load_model

    _MODEL = load_model()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=300, help="number of rollouts (default 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of the settings (default 0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument(
        "--hybrid",
        type=float,
        default=0.1,
        help="probability of the hybrid engine per rollout (default 0.1)",
    )
    p.add_argument("--cli", action="store_true", help="run `tiltbot run` in-process per rollout")
    p.add_argument(
        "--only",
        type=int,
        action="append",
        metavar="I",
        help="run only rollout I (repeatable; to repeat a failure)",
    )
    p.add_argument("--json", metavar="PATH", help="also write every result to PATH as JSON")
    a = p.parse_args(argv)
    if a.n < 1 or a.workers < 1 or not 0.0 <= a.hybrid <= 1.0:
        p.error("--n and --workers must be positive and --hybrid in [0, 1]")
    indices = a.only if a.only else range(a.n)
    jobs = [dict(draw(a.seed, i, a.hybrid), cli=a.cli) for i in indices]
    t0 = time.perf_counter()
    if a.workers == 1:
        _init_worker()
        results = [run_one(j) for j in jobs]
    else:
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(
            a.workers, mp_context=ctx, initializer=_init_worker
        ) as pool:
            results = list(pool.map(run_one, jobs))
    wall = time.perf_counter() - t0
    counts = collections.Counter(r["outcome"] for r in results)
    by_engine = collections.Counter((r["engine"], r["outcome"]) for r in results)
    failures = [r for r in results if r["outcome"] == "failure"]
    for r in failures:
        print(
            f"FAILURE rollout {r['i']}: {r['scenario']} ({r['engine']}, seed {r['seed']}) "
            f"--set {' --set '.join(r['sets'])}\n{r['error']}",
            file=sys.stderr,
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1, default=str)
    print(
        f"soak: {len(results)} rollouts in {wall:.1f} s ({a.workers} workers): "
        f"{counts['finished']} finished, {counts['fell']} fell, {counts['diverged']} diverged, "
        f"{counts['failure']} failures"
    )
    for engine in ("mujoco", "hybrid"):
        n = sum(v for (e, _), v in by_engine.items() if e == engine)
        if n:
            parts = ", ".join(
                f"{by_engine[(engine, o)]} {o}" for o in ("finished", "fell", "diverged", "failure")
            )
            print(f"  {engine}: {n} rollouts: {parts}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

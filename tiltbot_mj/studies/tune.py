"""``tiltbot tune``: automatic tuning of a scenario's trajectory parameters (the paper's future
work, sec. 4) by CMA-ES (the ``cma`` package).

The paper tunes the amplitudes and frequencies of its cosine trajectories "by inspection in
simulation experiments". Here the same parameters are searched by CMA-ES: each candidate is
one closed-loop MuJoCo rollout (:func:`tiltbot_mj.sim.rollout.run`) of the scenario with the
candidate's values written into it, scored by :func:`objective` (lower is better).

Parameters are scenario keys in the dotted form of ``--set`` with list indices, e.g.
``trajectory.durations[2]``, ``trajectory.poses[4][2]`` or ``trajectory.amplitude[0]``, each
with a search interval ``[lo, hi]``. CMA-ES works in the unit cube (each parameter mapped
linearly onto [0, 1], box-bounded), starting from the scenario's own values with step size
``sigma0`` (a fraction of the interval). Without an interval a parameter gets
``[v / 2, 3 v / 2]`` around its value ``v`` (``[-0.1, 0.1]`` for ``v = 0``). Without any
``--param`` the key-pose durations are searched (``trajectory.durations[*]``), or for a cosine
trajectory its amplitudes and frequency.

Objective (:func:`objective`, dimensionless, each term in [0, 1] times its weight; the intended
mode sequence of a stepover is z = 2 on the reference foot, touchdown of the opposite foot on
the other side, then z = 5 on it to the end)::

    J = 10 fell  + 4 (1 - landed on the other side)  + 4 (final z not stable)
        + 4 (fraction of the rows after the landing + settle time not in the final stable mode)
        + 1 (1 - ZMP margin)  + 0.1 (mean tau^2 / tau_ref^2)

``ZMP margin``: over the rows in stable contact, the mean distance of the measured ZMP from
the nearer edge of the support, divided by half the foot length (1: at the centre, 0: at an
edge), clipped to [0, 1]; ``tau_ref = 1 N m``. With ``goal = "stand"`` the landing terms are
dropped and the final stable mode is the start's. A diverged rollout scores ``J = 30``
(the search goes on); when no rollout completes (every one diverged or was infeasible) the
command writes nothing and exits with status 3.

Robust objective (``--robust K``): each candidate is scored over K variants of a family of
``tiltbot robustness`` (``--family``, ``--percent``; drawn once with ``--seed``, the same for
every candidate: common random numbers), each run with and without correction in each engine
of ``--engine``: the mean of ``J`` over the corrected runs plus ``CONTRAST_WEIGHT`` (4) times the
share of uncorrected runs that succeed (the stepover's ``stand-new`` rule, else ``upright``).
It is low when the motion works with the filter over the family and fails without it, the
paper's contrast. ``--budget`` counts candidates.

Plan constraint (``--min-load F``): a candidate whose joint plan asks a single-support foot for
less than ``F`` times the robot's weight somewhere (:mod:`tiltbot_mj.motions.feasibility`, a
take-off planned for ``F = 0``) costs ``PLAN_WEIGHT`` (10) more per unit of the shortfall, so the
search moves towards plans that the ground can carry (docs/motions.md: the stepover's hops after
its landing are planned take-offs, and which edge they land on decides its failures).

Reproducible: CMA-ES is seeded (``cma`` option ``seed = S + 1``; ``cma`` reads 0 as "from the
clock") and a rollout is deterministic, and results are gathered in candidate order whatever
the number of workers, so the same seed gives the same result file.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import sys
import typing

import numpy as np

from tiltbot_mj.studies.cmdline import deferred_signals
from tiltbot_mj.studies.tune_params import Param, _get, _set, default_params, parse_param

HELP = "tune a scenario's trajectory parameters by CMA-ES and write the result as a scenario"
GOALS = ("stepover", "stand")
DIVERGED_COST = 30.0
CONTRAST_WEIGHT = 4.0  # robust cost per unit share of uncorrected runs that succeed
SETTLE_TIME = 0.5  # s after the landing before the final stable mode is required
TAU_REF = 1.0  # N m, torque scale of the effort term
PLAN_WEIGHT = 10.0  # cost per unit of M g by which a single-support load falls short of --min-load
PLAN_SAMPLES = 15  # times per leg at which --min-load reads the plan


# ----------------------------------------------------------------------------- objective


def landed_other_side(log) -> bool:
    """The opposite foot stood (z = 5) with its sole centre on the far side of where the
    reference foot stood at the start: the sign of (x_opp - xi_0) at its first stable row is
    opposite to the sign at t = 0. ``log``: a :class:`~tiltbot_mj.sim.log.RolloutLog`."""
    from tiltbot_mj.motions.stepover import pose

    z = np.asarray(log.z)
    idx = np.flatnonzero(z == 5)
    if idx.size == 0 or len(z) == 0:
        return False
    x0 = log.q[0, 0]
    s0 = pose(log.q[0]).opp_sole[0] - x0
    s1 = pose(log.q[idx[0]]).opp_sole[0] - x0
    return bool(s0 * s1 < 0)


def objective(
    log, goal: str = "stepover", half_foot: float = 0.1, duration: float | None = None
) -> tuple[float, dict]:
    """Cost ``J`` of a rollout log and its terms (module docstring); lower is better.

    Args:
      log: :class:`~tiltbot_mj.sim.log.RolloutLog` (arrays (N,) / (N, k)).
      goal: ``"stepover"`` (land on the other side, end in z = 5) or ``"stand"`` (end in the
        start's stable mode).
      half_foot: half the foot length, m (normalises the ZMP margin).
      duration: the planned simulated time, s; rows a fall cut off count as off the mode.
    """
    from tiltbot_mj.motions.stepover import landing_time

    if goal not in GOALS:
        raise ValueError(f"goal must be one of {', '.join(GOALS)}, got {goal!r}")
    if log.incomplete or len(log.t) == 0:
        return DIVERGED_COST, {"diverged": 1.0}
    t, z = np.asarray(log.t), np.asarray(log.z)
    terms = {"fell": float(log.fell)}
    if goal == "stepover":
        target = 5
        t_land = landing_time(t, z)
        terms["not_landed"] = 0.0 if (math.isfinite(t_land) and landed_other_side(log)) else 1.0
        t_from = (t_land if math.isfinite(t_land) else t[-1]) + SETTLE_TIME
    else:
        target = int(z[0])
        terms["not_landed"] = 0.0
        t_from = t[0] + SETTLE_TIME
    terms["final_unstable"] = float(log.fell or z[-1] != target)
    # a fall ends the log: count the missing rows up to the planned end as not stable
    sel = t >= t_from
    n_missing = 0
    if log.fell and len(t) > 1 and duration is not None:
        n_missing = max(0, int(round((duration - t[-1]) / (t[1] - t[0]))))
    n_sel = int(sel.sum()) + n_missing
    terms["off_mode"] = (
        float((np.count_nonzero(z[sel] != target) + n_missing) / n_sel) if n_sel else 1.0
    )
    stable = (z == 2) | (z == 5)
    zmp = np.asarray(log.zmp)
    b = np.asarray(log.zmp_bounds)
    ok = stable & np.isfinite(zmp) & np.all(np.isfinite(b), axis=1)
    if ok.any():
        # edges = bounds moved back out by the margin: the bounds' centre +- half the foot
        c = 0.5 * (b[ok, 0] + b[ok, 1])
        dist = half_foot - np.abs(zmp[ok] - c)
        terms["zmp_margin"] = float(np.clip(np.mean(dist) / half_foot, 0.0, 1.0))
    else:
        terms["zmp_margin"] = 0.0
    terms["effort"] = float(np.mean(np.sum(np.asarray(log.tau) ** 2, axis=1)) / TAU_REF**2)
    J = (
        10.0 * terms["fell"]
        + 4.0 * terms["not_landed"]
        + 4.0 * terms["final_unstable"]
        + 4.0 * terms["off_mode"]
        + 1.0 * (1.0 - terms["zmp_margin"])
        + 0.1 * terms["effort"]
    )
    return float(J), terms


# ----------------------------------------------------------------------------- search


def least_load(model, sc) -> float:
    """The least vertical load (in units of the robot's weight) that the scenario's key-pose
    plan asks of a foot in single support (:func:`tiltbot_mj.motions.feasibility.leg_table`;
    legs in double support left out)."""
    from tiltbot_mj.motions import feasibility

    return feasibility.least_load(
        feasibility.leg_table(model, sc.trajectory_obj(), samples=PLAN_SAMPLES)
    )


def plan_penalty(model, sc, min_load: float | None) -> float:
    """``PLAN_WEIGHT`` times the shortfall of :func:`least_load` below ``min_load`` (0 for
    None)."""
    if min_load is None:
        return 0.0
    return PLAN_WEIGHT * max(0.0, float(min_load) - least_load(model, sc))


def _evaluate(job) -> float:
    """One candidate: ``(data, [(path, value), ...], goal, robust, min_load)`` -> J
    (module-level: picklable); ``robust`` is None or ``(variants, engines)``
    (:func:`robust_objective`), ``min_load`` None or the plan constraint's load."""
    data, values, goal, robust, min_load = job
    import copy

    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn

    d = copy.deepcopy(data)
    for path, v in values:
        _set(d, path, v)
    try:
        sc = scn.from_dict(d)
    except ValueError:
        return DIVERGED_COST  # e.g. a loop that no longer closes: an infeasible candidate
    model = _model_cache(sc.sim.model)
    penalty = plan_penalty(model, sc, min_load)
    if robust is not None:
        return robust_objective(data, values, goal, *robust) + penalty
    try:
        log = rollout.run(model, sc)
    except rollout.SimulationDiverged:
        return DIVERGED_COST
    return objective(log, goal, duration=sc.sim.duration)[0] + penalty


def robust_objective(data, values, goal, variants, engines) -> float:
    """The robust cost of one candidate: over every variant (``(assignments, seed)``, the same
    for every candidate: common random numbers) and engine, the mean of :func:`objective` of
    the corrected run plus ``CONTRAST_WEIGHT`` times the share of uncorrected runs that
    succeed (``robustness.success`` with the goal's rule): low when the motion works with
    the filter and fails without it, the paper's contrast."""
    import copy

    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.studies.robustness import success

    rule = "stand-new" if goal == "stepover" else "upright"
    on, off = [], []
    for assignments, seed in variants:
        for engine in engines:
            for corr in (True, False):
                d = copy.deepcopy(data)
                for path, v in values:
                    _set(d, path, v)
                try:
                    for a in [*assignments, f"control.correction={'true' if corr else 'false'}"]:
                        scn.apply_override(d, a)
                    sc = scn.from_dict(d)
                except ValueError:
                    return DIVERGED_COST
                model = _model_cache(sc.sim.model)
                try:
                    log = rollout.run(model, sc, engine=engine, seed=seed)
                except rollout.SimulationDiverged as exc:
                    log = exc.log
                    log.incomplete = True
                if corr:
                    on.append(objective(log, goal, duration=sc.sim.duration)[0])
                else:
                    off.append(float(success(log, rule)))
    return float(np.mean(on) + CONTRAST_WEIGHT * np.mean(off))


_MODELS: dict = {}


def _model_cache(path):
    from tiltbot_mj.model.mjcf import load_model

    if path not in _MODELS:
        _MODELS[path] = load_model(path)
    return _MODELS[path]


@dataclasses.dataclass
class TuneResult:
    """Outcome of :func:`tune`: the best values (one per parameter), their cost, the start's
    cost, the number of rollouts, and the tuned scenario dict."""

    params: list
    x_best: np.ndarray
    f_best: float
    f_start: float
    evaluations: int
    data: dict


def tune(
    data: dict,
    params: list[Param],
    budget: int,
    seed: int = 0,
    goal: str = "stepover",
    workers: int = 1,
    sigma0: float = 0.25,
    progress: typing.Callable[[int, int], None] | None = None,
    robust: tuple | None = None,
    min_load: float | None = None,
) -> TuneResult:
    """CMA-ES over ``params`` of the scenario dict ``data``; at most ``budget`` candidates.

    The start (the scenario's own values) is evaluated first and counts against the budget;
    the result is never worse than it. A candidate is one rollout scored by
    :func:`objective`, or with ``robust = (variants, engines)`` the rollouts of
    :func:`robust_objective` (each variant with and without correction in each engine); with
    ``min_load`` plus :func:`plan_penalty`. Returns a :class:`TuneResult`.
    """
    import copy

    import cma

    if budget < 1:
        raise ValueError(f"budget must be a positive number of rollouts, got {budget}")
    if not params:
        raise ValueError("no parameters to tune; give --param KEY[=LO:HI]")
    lo = np.array([p.lo for p in params])
    hi = np.array([p.hi for p in params])
    x0 = np.array([_get(data, p.path, p.key) for p in params])
    u0 = (x0 - lo) / (hi - lo)

    pool = None
    if workers > 1:
        import multiprocessing

        pool = multiprocessing.get_context("spawn").Pool(workers)
    mapper = pool.map if pool is not None else map

    def evaluate(U):
        X = [lo + np.clip(u, 0.0, 1.0) * (hi - lo) for u in U]
        jobs = [
            (data, [(p.path, float(v)) for p, v in zip(params, x)], goal, robust, min_load)
            for x in X
        ]
        return X, list(mapper(_evaluate, jobs))

    done = 0
    try:
        _, (f0,) = evaluate([u0])
        done = 1
        if progress:
            progress(done, budget)
        best_x, best_f = x0.copy(), f0
        n = len(params)
        popsize = 4 + int(3 * math.log(n))
        opts = {
            "seed": int(seed) + 1,
            "bounds": [0.0, 1.0],
            "verbose": -9,
            "popsize": popsize,
            "tolfun": 1e-9,
            "tolx": 1e-6,
        }
        if n == 1:  # cma needs two dimensions; a dummy coordinate that nothing reads
            u0_c = np.r_[u0, 0.5]
        else:
            u0_c = u0
        # cma's bare ``except:`` clauses would swallow the KeyboardInterrupt of a SIGINT: a
        # signal waits until each call into it has returned (cmdline.deferred_signals)
        with deferred_signals():
            es = cma.CMAEvolutionStrategy(u0_c.tolist(), sigma0, opts)
        while True:
            with deferred_signals():
                if not (done < budget and not es.stop()):
                    break
                U = es.ask()
            U = U[: budget - done]
            X, F = evaluate([u[:n] for u in U])
            done += len(U)
            if len(U) == popsize:  # a cut last generation is scored but not told
                with deferred_signals():
                    es.tell(U, F)
            for x, f in zip(X, F):
                if f < best_f:
                    best_x, best_f = np.array(x), f
            if progress:
                progress(done, budget)
    finally:
        if pool is not None:
            pool.close()
            pool.join()

    out = copy.deepcopy(data)
    for p, v in zip(params, best_x):
        _set(out, p.path, float(v))
    return TuneResult(params, best_x, float(best_f), float(f0), done, out)


# ----------------------------------------------------------------------------- command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``tiltbot tune``."""
    from tiltbot_mj.studies.cmdline import integer as _int

    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        help="scenario name (see `tiltbot scenarios`) or path to a .toml file",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=60,
        metavar="N",
        help="number of candidates, the start included (default 60); a candidate is one "
        "rollout, with --robust K 2 K per engine",
    )
    p.add_argument(
        "--seed",
        type=_int("--seed", positive=False),
        default=0,
        metavar="S",
        help="seed of CMA-ES (default 0); the same seed gives the same result",
    )
    p.add_argument(
        "--out", metavar="FILE", help="scenario file to write (default tuned_SCENARIO.toml)"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.add_argument(
        "--param",
        action="append",
        metavar="KEY[=LO:HI]",
        help="a tuned number, e.g. trajectory.durations[2]=0.1:0.4 (repeatable; "
        "default range [v/2, 3v/2]; default keys: the key-pose durations)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario key before tuning (as in `tiltbot run`)",
    )
    p.add_argument(
        "--goal",
        choices=GOALS,
        default=None,
        help="intended mode sequence (default: stepover for a scenario named "
        "stepover*, else stand)",
    )
    p.add_argument(
        "--sigma",
        type=float,
        default=0.25,
        metavar="F",
        help="initial CMA-ES step, a fraction of each range (default 0.25)",
    )
    p.add_argument(
        "--workers",
        type=_int("--workers"),
        default=1,
        metavar="N",
        help="parallel rollout processes (default 1)",
    )
    p.add_argument(
        "--robust",
        type=_int("--robust"),
        metavar="K",
        help="score each candidate over K variants of --family (the same K for every "
        "candidate), with and without correction: the robust objective",
    )
    p.add_argument(
        "--family",
        default="target",
        choices=("target", "design", "contact"),
        help="with --robust: the variants' keys (as in `tiltbot robustness`; default target)",
    )
    p.add_argument(
        "--percent",
        type=float,
        default=2.0,
        metavar="P",
        help="with --robust: design perturbations of +-P %% (default 2)",
    )
    p.add_argument(
        "--engine",
        default="mujoco",
        choices=("mujoco", "hybrid", "both"),
        help="with --robust: the engines each variant runs in (default mujoco)",
    )
    p.add_argument(
        "--min-load",
        type=float,
        default=None,
        metavar="F",
        help="plan constraint: cost a candidate more where its key-pose plan asks a foot in "
        "single support for less than F times the robot's weight (0: no planned take-off; "
        "see `tiltbot plan`)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar or result line")


def _robust_variants(args, sc, params) -> tuple | None:
    """``(variants, engines)`` of ``--robust K`` (ValueError for bad input), or None."""
    if args.robust is None:
        if args.engine != "mujoco" or args.family != "target" or args.percent != 2.0:
            raise ValueError("--engine, --family and --percent apply only with --robust K")
        return None
    from tiltbot_mj.studies import robustness

    fam = robustness.family(args.family, args.percent)
    clash = sorted({p.key.split("[")[0] for p in params} & set(fam.keys))
    if clash:
        raise ValueError(
            f"--param {clash[0]} is also drawn by the family {args.family}; "
            "tune another key or choose another --family"
        )
    variants = robustness.variant_assignments(fam, args.robust, args.seed, sc.sim.duration)
    engines = ("mujoco", "hybrid") if args.engine == "both" else (args.engine,)
    return variants, engines


def main(args) -> int:
    """Run ``tiltbot tune``; returns the exit status."""
    from tiltbot_mj.motions import stepover as motions
    from tiltbot_mj.sim import io
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.studies import cmdline

    if args.budget <= 0:
        raise cmdline.BadInput(f"--budget must be a positive number of rollouts, got {args.budget}")
    if not (math.isfinite(args.sigma) and 0 < args.sigma <= 1):
        raise cmdline.BadInput(f"--sigma must be in (0, 1], got {args.sigma}")
    try:
        path = scn.find(args.scenario)
        data = scn.read_toml(path)
        for a in args.set or []:
            scn.apply_override(data, a)
        data.setdefault("name", path.stem)
        sc = scn.from_dict(data, source=str(path))
        data = sc.to_dict()
        keys = args.param or default_params(data)
        params = [parse_param(k, data) for k in keys]
    except ValueError as exc:
        raise cmdline.BadInput(str(exc)) from None
    if len({p.key for p in params}) != len(params):
        raise cmdline.BadInput("--param lists a key twice; give each key once")
    try:
        robust = _robust_variants(args, sc, params)
    except ValueError as exc:
        raise cmdline.BadInput(str(exc)) from None
    if args.min_load is not None:
        if not (math.isfinite(args.min_load) and -1.0 <= args.min_load <= 1.0):
            raise cmdline.BadInput(
                f"--min-load must be a share of the weight in [-1, 1], got {args.min_load}"
            )
        if sc.trajectory.poses is None:
            raise cmdline.BadInput(
                "--min-load reads a key-pose plan; the scenario has a cosine trajectory"
            )
    goal = args.goal or ("stepover" if sc.name.startswith("stepover") else "stand")
    out = pathlib.Path(args.out) if args.out else pathlib.Path(f"tuned_{sc.name}.toml")
    if out.exists() and not args.force:
        raise cmdline.BadInput(
            f"{out} exists; pass --force to overwrite it or choose another --out"
        )
    if not out.parent.is_dir():
        raise cmdline.BadInput(
            f"directory {out.parent} does not exist; create it or choose another --out"
        )

    bar = cmdline.Progress(f"tune {sc.name}", args.quiet, "candidate")
    try:
        res = tune(
            data,
            params,
            args.budget,
            seed=args.seed,
            goal=goal,
            workers=args.workers,
            sigma0=args.sigma,
            progress=bar,
            robust=robust,
            min_load=args.min_load,
        )
    finally:
        bar.close()
    if res.f_best >= DIVERGED_COST:
        cmdline.err(
            f"no rollout of the {res.evaluations} completed (each diverged or was "
            f"infeasible, cost {DIVERGED_COST:g}); nothing written to {out}"
        )
        return cmdline.EXIT_DIVERGED
    values = ", ".join(f"{p.key} = {v:.6g}" for p, v in zip(res.params, res.x_best))
    how = f", robust over {args.robust} variants ({args.family})" if robust else ""
    if args.min_load is not None:
        how += f", least single-support load {args.min_load:g} M g"
    comment = (
        f"Tuned by `tiltbot tune {sc.name}` (CMA-ES, goal {goal}{how}, seed {args.seed}, "
        f"{res.evaluations} candidates)\nfrom {path.name}: objective {res.f_start:.6g} -> "
        f"{res.f_best:.6g}\n{values}"
    )
    text = motions.to_toml(res.data, comment=comment)
    scn.from_dict(scn.tomllib.loads(text))  # what is written must load back
    io.write_bytes(out, text.encode())
    if not args.quiet:
        print(
            f"tune {sc.name}: objective {res.f_start:.4f} -> {res.f_best:.4f} after "
            f"{res.evaluations} candidates (goal {goal}{how}, seed {args.seed}); wrote {out}"
        )
    sys.stdout.flush()
    return 0

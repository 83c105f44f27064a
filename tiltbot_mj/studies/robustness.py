"""``tiltbot robustness``: how often a motion succeeds over a family of variants, with and
without the ZMP correction, in one engine or both.

Command line::

    tiltbot robustness stepover --variants 30 --seed 1 --engine both
    tiltbot robustness walk --family design --percent 5 --workers 2
    tiltbot robustness stepover --param "trajectory.durations[5]=0.15:0.17" --noise 0.01

A **family** is a set of scenario keys, each drawn per variant (seeded,
``numpy.random.default_rng(SEED)``) uniformly from a range or from a list of choices:

- ``design``: the tempo ``trajectory.time_scale`` and the joint amplitudes
  ``trajectory.amplitude_scale``, each within +-P % (``--percent``, default 2);
- ``contact``: MuJoCo's contact time constant ``sim.contact_timeconst`` 2..8 ms, the friction
  coefficient ``sim.mu`` 0.7..2 (both engines), the physics step ``sim.timestep`` 0.5 or
  1 ms with the controller at 1 kHz (``sim.control_dt = 0.001``);
- ``target`` (default): both.

``--param KEY=LO:HI`` adds a range (or replaces the family's range of that key), e.g. one
key pose or duration; ``--noise STD`` perturbs the initial joint angles (``initial.noise``)
with a seed of its own per variant. When the tempo is drawn, ``sim.duration`` is scaled with
it, so that a slower walk is given its whole length.

Each variant runs with the correction on and off (``--correction``) in each engine
(``--engine mujoco|hybrid|both``). Its **success** (``--success``, default by scenario):

- ``stand-new`` (stepover): no fall, and flat on the other foot than the one it starts on
  over the last 0.5 s (contact flicker under 3 ms ignored);
- ``steps:N`` (the walks: ``steps:20``): no fall and at least N stance changes;
- ``upright`` (every other scenario): no fall.

A diverged run is a failure, not an error. The rates are stated with 95 % Wilson score
intervals, and with both engines the share of variants on whose outcome they agree.
``--split KEY=VALUE`` states them also for the variants whose drawn KEY is below VALUE and for
the others (:func:`split_summary`; e.g. ``--split sim.mu=1.27``: floors that let the walk's
lift slide, and those that do not).

Outputs in ``--out`` (default ``runs/robustness-SCENARIO``): ``journal.jsonl`` (resumable
like a sweep's: rerunning the same study skips the runs found there), ``robustness.csv`` and,
with pyarrow, ``robustness.parquet`` (one row per run: variant, engine, correction, the drawn
values, outcome and the sweep's metrics), ``robustness.json`` (the rates and the family) and
``robustness.png`` (the rates with their intervals). Runs go through the sweep's machinery: a
local pool of ``--workers`` processes or ``--dask-scheduler``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import pathlib
import time
import typing

import numpy as np

from tiltbot_mj.studies import sweep
from tiltbot_mj.studies.sweep_plan import Param, parse_param

HELP = "success rates with and without correction over seeded variants of a scenario"
FAMILIES = ("target", "design", "contact")
ENGINES = ("mujoco", "hybrid", "both")
CORRECTIONS = {"both": (True, False), "on": (True,), "off": (False,)}
Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile
FLICKER = 0.003  # s: a run of another mode shorter than this is contact flicker
STAND_TIME = 0.5  # s: "stand-new" holds over the last STAND_TIME of the run
DEFAULT_RULES = {
    "stepover": "stand-new",
    "stepover_hopping": "stand-new",
    "walk": "steps:20",
    "walk_flightless": "steps:20",
}
OUTPUTS = ("robustness.csv", "robustness.json", "robustness.png")


# ----------------------------------------------------------------------------- the family


@dataclasses.dataclass(frozen=True)
class Family:
    """Scenario keys drawn per variant.

    Attributes:
      ranges: ``((key, lo, hi), ...)``: each drawn uniformly from [lo, hi].
      choices: ``((key, (v1, v2, ...)), ...)``: each drawn uniformly from the values.
      fixed: ``--set`` assignments of every variant (e.g. ``sim.control_dt=0.001``).
      scale_duration: ``sim.duration`` multiplied by the drawn ``trajectory.time_scale``.
    """

    ranges: tuple = ()
    choices: tuple = ()
    fixed: tuple = ()
    scale_duration: bool = True

    @property
    def keys(self) -> list[str]:
        return [k for k, *_ in self.ranges] + [k for k, _ in self.choices]

    def draw(self, n: int, seed: int) -> tuple[list[dict[str, float]], list[int]]:
        """``n`` variants: their values ``[{key: value}]`` and a seed each for the initial
        noise, all from ``numpy.random.default_rng(seed)`` (ranges, then choices, variant by
        variant, then the n noise seeds)."""
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ValueError(f"--variants must be a positive integer, got {n!r}")
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"--seed must be a non-negative integer, got {seed!r}")
        rng = np.random.default_rng(seed)
        sets = []
        for _ in range(n):
            v = {k: float(lo + (hi - lo) * rng.random()) for k, lo, hi in self.ranges}
            v.update({k: float(vals[int(rng.integers(len(vals)))]) for k, vals in self.choices})
            sets.append(v)
        seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=n)]
        return sets, seeds


def family(name: str = "target", percent: float = 2.0) -> Family:
    """The named family (``FAMILIES``; see the module docstring) with design perturbations of
    +-``percent`` %."""
    if name not in FAMILIES:
        raise ValueError(f"unknown family {name!r}; choose one of {', '.join(FAMILIES)}")
    if not (isinstance(percent, (int, float)) and math.isfinite(percent) and 0 < percent < 100):
        raise ValueError(f"--percent must be in (0, 100), got {percent!r}")
    p = float(percent) / 100
    design = (("trajectory.time_scale", 1 - p, 1 + p), ("trajectory.amplitude_scale", 1 - p, 1 + p))
    contact = (("sim.contact_timeconst", 0.002, 0.008), ("sim.mu", 0.7, 2.0))
    ranges = {"target": design + contact, "design": design, "contact": contact}[name]
    choices = () if name == "design" else (("sim.timestep", (0.0005, 0.001)),)
    fixed = () if name == "design" else ("sim.control_dt=0.001",)
    return Family(ranges=ranges, choices=choices, fixed=fixed)


def with_params(fam: Family, texts: typing.Sequence[str]) -> Family:
    """``fam`` with the ranges ``KEY=LO:HI`` added (a key of the family is replaced)."""
    extra = []
    for t in texts:
        prm = parse_param(t)
        if prm.n is not None:
            raise ValueError(f"--param {t!r}: give KEY=LO:HI (a range, drawn), without N")
        extra.append((prm.key, prm.lo, prm.hi))
    keys = {k for k, *_ in extra}
    if len(keys) != len(extra):
        raise ValueError("--param keys repeat; give each key once")
    ranges = tuple(r for r in fam.ranges if r[0] not in keys) + tuple(extra)
    choices = tuple(c for c in fam.choices if c[0] not in keys)
    return dataclasses.replace(fam, ranges=ranges, choices=choices)


# ----------------------------------------------------------------------------- success


def check_rule(rule: str) -> str:
    """``rule`` if it is ``stand-new``, ``upright`` or ``steps:N`` (N >= 1), else ValueError."""
    if rule in ("stand-new", "upright"):
        return rule
    if rule.startswith("steps:"):
        try:
            n = int(rule[6:])
        except ValueError:
            n = 0
        if n >= 1:
            return rule
    raise ValueError(f"--success {rule!r} is not stand-new, upright or steps:N (N >= 1)")


def default_rule(scenario_name: str) -> str:
    """The success rule of a scenario by its name: ``DEFAULT_RULES``, else ``upright``."""
    return DEFAULT_RULES.get(scenario_name, "upright")


def _without_flicker(t: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``z`` (N,) with every run shorter than ``FLICKER`` replaced by the run before it."""
    z = np.array(z, dtype=np.int64)
    if z.size < 2:
        return z
    dt = (t[-1] - t[0]) / (t.size - 1)
    start = np.flatnonzero(np.concatenate([[True], np.diff(z) != 0]))
    end = np.concatenate([start[1:], [z.size]])
    for a, b in zip(start[1:], end[1:]):
        if (b - a) * dt < FLICKER - 1e-12:
            z[a:b] = z[a - 1]
    return z


def success(log, rule: str) -> bool:
    """Whether the run in ``log`` (a ``RolloutLog``) meets ``rule`` (see the module
    docstring); a fall or a diverged run never does. Pure."""
    rule = check_rule(rule)
    if log.fell or log.incomplete or len(log.t) == 0:
        return False
    if rule == "upright":
        return True
    if rule.startswith("steps:"):
        return int(log.stance_changes()) >= int(rule[6:])
    t = np.asarray(log.t, float)
    z = _without_flicker(t, np.asarray(log.z))
    start = next((int(v) for v in z if 1 <= v <= 6), None)
    if start is None:
        return False
    target = 5 if start <= 3 else 2  # flat on the other foot
    last = t >= t[-1] - STAND_TIME + 1e-9
    return bool(t[-1] - t[0] >= STAND_TIME and np.all(z[last] == target))


# ----------------------------------------------------------------------------- statistics


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval ``(lo, hi)`` of a proportion with ``k`` successes in ``n``
    trials (95 % by default); ``(nan, nan)`` for ``n = 0``."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson(k, n)
    return {"n": n, "k": k, "rate": k / n if n else math.nan, "ci95": [lo, hi]}


def summarize(rows: list[dict]) -> dict:
    """Success rates by engine and correction, and the engines' agreement on the outcome by
    correction (variants run in both engines): ``{"rates": [...], "agreement": [...]}``, each
    entry with ``n``, ``k``, ``rate`` and its Wilson ``ci95``. Pure."""
    rates, agreement = [], []
    engines = sorted({r["engine"] for r in rows})
    corrections = sorted({bool(r["correction"]) for r in rows}, reverse=True)
    for e in engines:
        for c in corrections:
            sel = [r for r in rows if r["engine"] == e and bool(r["correction"]) == c]
            k = sum(bool(r["success"]) for r in sel)
            rates.append({"engine": e, "correction": c, **_rate(k, len(sel))})
    if len(engines) == 2:
        for c in corrections:
            by = {}
            for r in rows:
                if bool(r["correction"]) == c:
                    by.setdefault(r["variant"], {})[r["engine"]] = bool(r["success"])
            pairs = [v for v in by.values() if len(v) == 2]
            k = sum(len(set(v.values())) == 1 for v in pairs)
            agreement.append({"correction": c, **_rate(k, len(pairs))})
    return {"rates": rates, "agreement": agreement}


def split_summary(rows: list[dict], key: str, at: float) -> dict:
    """:func:`summarize` of the variants whose drawn ``key`` is below ``at`` and of those at or
    above it: ``{"key", "at", "below": {...}, "above": {...}}``, each part with its number of
    ``variants``. Pure; ``key`` must be a column of ``rows`` (a key of the family)."""
    parts = {}
    for name, keep in (("below", lambda v: v < at), ("above", lambda v: v >= at)):
        sel = [r for r in rows if keep(float(r[key]))]
        parts[name] = {"variants": len({r["variant"] for r in sel}), **summarize(sel)}
    return {"key": key, "at": float(at), **parts}


def parse_split(text: str, fam: Family) -> tuple[str, float]:
    """``--split KEY=VALUE`` as ``(key, value)``: a key the family draws and a finite number;
    ValueError naming the fix otherwise."""
    key, sep, value = (text or "").partition("=")
    try:
        at = float(value)
    except ValueError:
        at = math.nan
    if not sep or key not in fam.keys or not math.isfinite(at):
        raise ValueError(
            f"--split {text!r}: give KEY=VALUE with KEY a drawn key of the family "
            f"({', '.join(fam.keys)}) and VALUE a number, e.g. sim.mu=1.0"
        )
    return key, at


# ----------------------------------------------------------------------------- runs


def make_runs(
    scenario: str,
    fam: Family,
    variants: int,
    seed: int = 0,
    *,
    engines: typing.Sequence[str] = ("mujoco",),
    corrections: typing.Sequence[bool] = (True, False),
    rule: str | None = None,
    overrides: typing.Sequence[str] = (),
) -> tuple[list[dict], str]:
    """The jobs of a study (one per variant, engine and correction, in that order) and the
    success rule; each job checked by building its scenario (ValueError naming the job, or an
    override of a key the family draws, which the draw would replace)."""
    from tiltbot_mj.sim import scenario as scn

    by = f"the family (drawing {', '.join(fam.keys)})"
    sweep.check_overrides(overrides, fam.keys, by, "drop --set or choose a --family without it")
    base = scn.load(scenario, list(overrides) + list(fam.fixed))
    rule = check_rule(rule if rule is not None else default_rule(base.name))
    sets, seeds = fam.draw(variants, seed)
    params = [_param(k) for k in fam.keys]
    if fam.scale_duration and "trajectory.time_scale" in fam.keys:
        params.append(_param("sim.duration"))
        for v in sets:
            v["sim.duration"] = base.sim.duration * v["trajectory.time_scale"]
    combos = [(e, c) for e in engines for c in corrections]
    by_combo = {}
    for e, c in combos:
        extra = list(fam.fixed) + [f"control.correction={'true' if c else 'false'}"]
        by_combo[e, c] = sweep.make_jobs(scenario, params, sets, list(overrides) + extra, e)
    jobs = []
    for i in range(variants):
        for e, c in combos:
            job = by_combo[e, c][i]
            job.update(index=len(jobs), variant=i, correction=c, seed=seeds[i], rule=rule)
            job["hash"] = sweep._digest(
                {k: job[k] for k in ("values", "data", "engine", "seed", "rule")}
            )
            jobs.append(job)
    return jobs, rule


def variant_assignments(
    fam: Family, variants: int, seed: int, base_duration: float
) -> list[tuple[list[str], int]]:
    """The ``--set`` assignments of each drawn variant (the family's fixed ones, the drawn
    values, ``sim.duration`` scaled with the tempo) and its noise seed; the same draws as
    :func:`make_runs` (for common random numbers across the candidates of a tuning)."""
    sets, seeds = fam.draw(variants, seed)
    out = []
    for v, s in zip(sets, seeds):
        a = list(fam.fixed) + [f"{k}={x!r}" for k, x in v.items()]
        if fam.scale_duration and "trajectory.time_scale" in v:
            a.append(f"sim.duration={base_duration * v['trajectory.time_scale']!r}")
        out.append((a, s))
    return out


def _param(key: str) -> Param:
    return parse_param(f"{key}=0:0")


def run_variant(job: dict) -> dict:
    """Run one job of :func:`make_runs` in a worker and return its row (a diverged run is a
    row with ``incomplete`` and no success)."""
    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn

    t0 = time.perf_counter()
    sc = scn.from_dict(job["data"])
    model = sweep._model(sc.sim.model)
    try:
        log = rollout.run(model, sc, engine=job["engine"], seed=job["seed"])
    except rollout.SimulationDiverged as exc:
        log = exc.log
        log.incomplete = True
    row = {
        "run": job["index"],
        "variant": job["variant"],
        "engine": job["engine"],
        "correction": bool(job["correction"]),
        **job["values"],
        "success": success(log, job["rule"]),
        "final_z": int(log.z[-1]) if len(log.t) else 0,
        **sweep.metrics(model, log),
    }
    row["wall_s"] = time.perf_counter() - t0
    return row


@dataclasses.dataclass
class RobustnessResult:
    """Rows sorted by run, the column names, the summary, and the timing."""

    rows: list[dict]
    columns: list[str]
    summary: dict
    rule: str
    workers: int
    elapsed_s: float
    resumed: int


def run_study(
    scenario: str,
    out: str | os.PathLike,
    *,
    fam: Family | None = None,
    variants: int = 30,
    seed: int = 0,
    engines: typing.Sequence[str] = ("mujoco",),
    corrections: typing.Sequence[bool] = (True, False),
    rule: str | None = None,
    overrides: typing.Sequence[str] = (),
    workers: int = 1,
    dask_scheduler: str | None = None,
    force: bool = False,
    progress: typing.Callable[[int, int], None] | None = None,
) -> RobustnessResult:
    """Run (or resume) a robustness study and write its outputs into ``out``.

    ValueError for bad input (nothing written) or a directory that holds another study
    (unless ``force``)."""
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"--workers must be a positive integer, got {workers!r}")
    fam = family() if fam is None else fam
    jobs, rule = make_runs(
        scenario,
        fam,
        variants,
        seed,
        engines=engines,
        corrections=corrections,
        rule=rule,
        overrides=overrides,
    )
    study_id = sweep._digest([j["hash"] for j in jobs])
    out = pathlib.Path(out)
    created = [d for d in (out, *out.parents) if not d.exists()]
    out.mkdir(parents=True, exist_ok=True)
    try:
        rows, n_workers, elapsed, resumed = sweep.execute(
            out, jobs, study_id, workers, dask_scheduler, force, progress, run_variant
        )
    except BaseException:
        for d in created:  # nothing written: leave no directory
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    ordered = [rows[i] for i in sorted(rows)]
    columns = ["run", "variant", "engine", "correction", *jobs[0]["values"], "success", "final_z"]
    columns += list(sweep.METRICS)
    res = RobustnessResult(
        rows=ordered,
        columns=columns,
        summary=summarize(ordered),
        rule=rule,
        workers=n_workers,
        elapsed_s=elapsed,
        resumed=resumed,
    )
    meta = {
        "scenario": scenario,
        "variants": variants,
        "seed": seed,
        "rule": rule,
        "family": dataclasses.asdict(fam),
        "overrides": list(overrides),
        "study_id": study_id,
    }
    from tiltbot_mj.studies.robustness_outputs import write_outputs

    write_outputs(out, res, meta)
    return res


# ----------------------------------------------------------------------------- command line


def add_arguments(p) -> None:
    """Options of ``tiltbot robustness``."""
    from tiltbot_mj.studies import cmdline

    p.add_argument("scenario", metavar="SCENARIO", help="scenario name or path to a .toml file")
    p.add_argument(
        "--variants",
        type=cmdline.integer("--variants"),
        default=30,
        metavar="N",
        help="variants drawn (default 30)",
    )
    p.add_argument(
        "--seed",
        type=cmdline.integer("--seed", positive=False),
        default=0,
        metavar="S",
        help="seed of the draws (default 0)",
    )
    p.add_argument(
        "--family", default="target", choices=FAMILIES, help="the keys drawn (default target)"
    )
    p.add_argument(
        "--percent",
        type=cmdline.positive_float("--percent"),
        default=2.0,
        metavar="P",
        help="design perturbations of +-P %% (default 2)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=LO:HI",
        help="one more key drawn from [LO, HI] (replaces the family's range of KEY; repeatable)",
    )
    p.add_argument(
        "--noise",
        type=cmdline.positive_float("--noise"),
        metavar="STD",
        help="initial joint-angle noise, rad, seeded per variant (initial.noise)",
    )
    p.add_argument(
        "--engine", default="mujoco", choices=ENGINES, help="engine(s) to run (default mujoco)"
    )
    p.add_argument(
        "--correction",
        default="both",
        choices=tuple(CORRECTIONS),
        help="ZMP correction on, off or both (default both)",
    )
    p.add_argument(
        "--success",
        metavar="RULE",
        help="stand-new, upright or steps:N (default: stand-new for the stepover, steps:20 "
        "for the walks, upright otherwise)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of every variant, not one the family draws (repeatable)",
    )
    p.add_argument(
        "--workers",
        type=cmdline.integer("--workers"),
        default=os.cpu_count() or 1,
        metavar="N",
        help="local worker processes (default: the number of CPUs)",
    )
    p.add_argument(
        "--dask-scheduler", metavar="ADDRESS", help="run on the dask.distributed cluster there"
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/robustness-NAME)")
    p.add_argument(
        "--force", action="store_true", help="discard the journal of a different study in DIR"
    )
    p.add_argument(
        "--report",
        action="store_true",
        help="also write DIR/report.html: the outcome and the table as one page that opens "
        "offline in a browser",
    )
    p.add_argument(
        "--split",
        metavar="KEY=VALUE",
        help="also give the rates of the variants whose drawn KEY is below VALUE and of the "
        "others, e.g. --split sim.mu=1.0",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def main(args) -> int:
    """Run ``tiltbot robustness``; 0, or 2 for bad input (via ``BadInput``)."""
    import json

    from tiltbot_mj.sim import io
    from tiltbot_mj.studies import cmdline

    try:
        fam = with_params(family(args.family, args.percent), args.param)
        overrides = list(args.set)
        if args.noise is not None:
            overrides.append(f"initial.noise={args.noise!r}")
        if args.success is not None:
            check_rule(args.success)
        split = None if args.split is None else parse_split(args.split, fam)
        if args.dask_scheduler:
            sweep.require_dask()
        name = pathlib.Path(args.scenario).stem
        out = pathlib.Path(args.out or f"runs/robustness-{name}")
        io.check_writable_dir(out, force=True)  # an existing study is resumed
        engines = ("mujoco", "hybrid") if args.engine == "both" else (args.engine,)
        bar = cmdline.Progress(f"robustness {name}", args.quiet, "run")
        try:
            res = run_study(
                args.scenario,
                out,
                fam=fam,
                variants=args.variants,
                seed=args.seed,
                engines=engines,
                corrections=CORRECTIONS[args.correction],
                rule=args.success,
                overrides=overrides,
                workers=args.workers,
                dask_scheduler=args.dask_scheduler,
                force=args.force,
                progress=bar,
            )
        finally:
            bar.close()
    except (ValueError, TypeError) as exc:
        raise cmdline.BadInput(str(exc)) from None
    except OSError as exc:
        raise cmdline.BadInput(
            f"cannot connect or write ({exc}); check --dask-scheduler and --out"
        ) from None
    if args.report:
        from tiltbot_mj.studies import report as page

        page.write_report(out, force=True)
    from tiltbot_mj.studies.robustness_outputs import report

    summary = dict(res.summary)
    if split is not None:
        summary["split"] = split_summary(res.rows, *split)
    if args.json:
        print(json.dumps(io.json_safe({"scenario": args.scenario, **summary}), indent=1))
    elif not args.quiet:
        print(report(res, args.scenario, out, summary.get("split")))
    return cmdline.EXIT_OK

"""Parameter sweeps: one closed-loop rollout per parameter set, locally or on a dask cluster.

Command line::

    tiltbot sweep walk --param trajectory.time_scale=0.9:1.1:5 \\
                       --param "trajectory.durations[2]=0.3:0.45:4" --workers 4 --out runs/sw
    tiltbot sweep walk --param control.kp=200:800 --random 32 --seed 1
    tiltbot sweep walk --param control.margin=0:0.04:5 --dask-scheduler tcp://10.0.0.5:8786

Parameters: ``KEY=LO:HI:N`` takes N evenly spaced values from LO to HI (both included); the
grid is the Cartesian product, the first ``--param`` varying slowest. With ``--random K`` each
of the K sets draws every parameter uniformly from [LO, HI] (N may be left out) with
``numpy.random.default_rng(S)`` (``--seed S``). ``KEY`` is any numeric scenario key
(``tiltbot run --help`` lists them) or one element of an array key, ``KEY[i]`` or
``KEY[i,k]`` (e.g. ``trajectory.amplitude[2]``): the rest of the array keeps the scenario's
values. ``--set KEY=VALUE`` changes the base scenario of every job. Every rollout uses seed 0
for the scenario's initial perturbation.

Execution: a ``concurrent.futures.ProcessPoolExecutor`` of ``--workers`` processes (spawned,
each imports the package once), or the workers of an existing ``dask.distributed`` cluster with
``--dask-scheduler ADDRESS`` (the workers need ``tiltbot_mj`` installed; each job carries its
scenario as data, so no file needs to be shared).

Outputs in ``--out`` (default ``runs/sweep-SCENARIO``):

- ``journal.jsonl``: one JSON line per finished job, appended as it finishes (a single
  ``write`` of one line to a file opened with ``O_APPEND``, then ``fsync``). Rerunning the same
  sweep into the same directory skips the jobs found there; a different sweep is refused
  unless ``--force``.
- ``results.csv`` and ``results.parquet``: one row per job, sorted by job index, so that one
  worker, two or a cluster give the same table (``wall_s`` excepted). Columns: ``job``, one
  per ``--param`` named by its key, then :data:`METRICS`.
- ``sweep.json``: ``jobs``, ``workers``, ``elapsed_s`` (wall time of the jobs phase: from the
  first submission to the last result, after the workers have started; jobs found in the
  journal are not rerun and not counted), ``resumed`` (jobs taken from the journal), the
  parameters and the base scenario.
- ``summary.png``: the outcome over the first two parameters (or over the one).

Exit status 3 when a job diverged (its row says ``incomplete``; every output is written).

Metrics of a rollout (:func:`metrics`):

- ``fell``, ``fall_time`` (s, NaN when it did not fall), ``incomplete`` (the run diverged);
- ``stance_changes``: ``RolloutLog.stance_changes()``;
- ``distance``: world x of the hip (the joint beta3, origin of ``link3``) at the end minus at
  the start, m; it moves with the body whichever foot stands (as ``tiltbot run``'s summary);
- ``zmp_margin``: the smallest distance of the ZMP inside the security interval
  [b_lower, b_upper] over the rows where both are defined, m; negative when the ZMP left it,
  NaN when there was no stable contact;
- ``filter_active_fraction``: share of control steps in which the correction acted (the ZMP
  filter, or the tilt recovery where the scenario has one);
- ``wall_s``: wall-clock seconds of the rollout in its worker.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import multiprocessing
import os
import pathlib
import time
import typing

import numpy as np

from tiltbot_mj.studies.sweep_outputs import plot_summary, write_outputs  # noqa: F401
from tiltbot_mj.studies.sweep_plan import Param, check_overrides, job_overrides, parse_param, plan  # noqa: F401

METRICS = (
    "fell",
    "fall_time",
    "stance_changes",
    "distance",
    "zmp_margin",
    "filter_active_fraction",
    "incomplete",
    "wall_s",
)
JOURNAL = "journal.jsonl"
OUTPUTS = ("results.csv", "results.parquet", "sweep.json", "summary.png")


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def make_jobs(
    scenario: str,
    params: typing.Sequence[Param],
    sets: list[dict[str, float]],
    overrides: typing.Sequence[str] = (),
    engine: str = "mujoco",
) -> list[dict]:
    """One job dict per parameter set, each checked by building its scenario.

    A job carries its scenario as the TOML data with all overrides applied (``data``), so a
    worker on another machine needs no file. Raises ``ValueError`` for a bad key or value.
    """
    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn

    path = scn.find(scenario)
    base = scn.load(str(path), list(overrides))
    model = base.sim.model
    if model and not pathlib.Path(model).is_absolute():  # relative to the scenario file
        model = str((path.parent / model).resolve())
    jobs = []
    for i, values in enumerate(sets):
        data = scn.read_toml(path)
        if "name" not in data:
            data["name"] = path.stem
        sets_i = list(overrides) + job_overrides(base, values, params)
        for a in sets_i:
            scn.apply_override(data, a)
        if model:
            data.setdefault("sim", {})["model"] = model
        try:
            sc = scn.from_dict(data, source=str(path))
            # The model and the timing are checked here too, before any output or worker
            # exists (a worker would only find them at its first job).
            rollout.prepare_model(_model(sc.sim.model), sc)
        except ValueError as exc:
            raise ValueError(
                f"job {i} ({', '.join(f'{k}={v:g}' for k, v in values.items())}): {exc}"
            ) from None
        job = {"index": i, "values": values, "data": data, "engine": engine, "seed": 0}
        job["hash"] = _digest({k: job[k] for k in ("values", "data", "engine", "seed")})
        jobs.append(job)
    return jobs


@functools.lru_cache(maxsize=4)
def _model(path: str | None):
    from tiltbot_mj.model.mjcf import load_model

    return load_model(path)


_READY = None  # in a local pool's worker: the pool's barrier (see ``_ping``)


def _init_worker() -> None:
    """Import the simulation stack, compile the default model and load the compiled control
    kernels once per worker process (a two-step rollout), so that no job pays for it."""
    from tiltbot_mj.sim import rollout, scenario

    rollout.run(_model(None), scenario.load("stand", ["sim.duration=0.002"]))


def _start_worker(ready, warm) -> None:
    global _READY
    _READY = ready
    warm()


def _ping(_: int) -> int:
    """Wait at the pool's barrier: a worker held there takes no second ping, so each worker
    takes one, and the jobs' clock starts once all have started and warmed up. (A sleep
    instead let the worker that was ready first take two pings while another still imported,
    and that start-up was timed as the jobs'.)"""
    if _READY is not None:
        _READY.wait(timeout=600)
    return os.getpid()


@contextlib.contextmanager
def local_pool(workers: int, warm=_init_worker):
    """``(pool, pids)``: a pool of ``workers`` spawned processes, each warmed up by ``warm()``
    (a picklable callable) before this yields; ``pids``, one per worker, all distinct."""
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_start_worker,
        initargs=(ctx.Barrier(workers), warm),
    ) as pool:
        yield pool, list(pool.map(_ping, range(workers)))


def metrics(model, log) -> dict:
    """The sweep metrics of one rollout log (see the module docstring); pure."""
    import mujoco

    n = len(log.t)
    distance = 0.0
    if n:
        d = mujoco.MjData(model)
        link3 = model.body("link3").id
        hip = []
        for q in (log.q[0], log.q[-1]):
            d.qpos[:] = q
            mujoco.mj_kinematics(model, d)
            hip.append(float(d.xpos[link3, 0]))
        distance = hip[1] - hip[0]
    zmp = np.asarray(log.zmp, float)
    b = np.asarray(log.zmp_bounds, float).reshape(-1, 2)
    ok = np.isfinite(zmp) & np.all(np.isfinite(b), axis=1) if n else np.zeros(0, bool)
    margin = (
        float(np.min(np.minimum(zmp[ok] - b[ok, 0], b[ok, 1] - zmp[ok]))) if ok.any() else math.nan
    )
    return {
        "fell": bool(log.fell),
        "fall_time": float(log.fall_time) if log.fell else math.nan,
        "stance_changes": int(log.stance_changes()),
        "distance": float(distance),
        "zmp_margin": margin,
        "filter_active_fraction": float(np.mean(log.filter_active)) if n else 0.0,
        "incomplete": bool(log.incomplete),
    }


def run_job(job: dict) -> dict:
    """Run one job (a dict from :func:`make_jobs`) and return its result row."""
    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn

    t0 = time.perf_counter()
    sc = scn.from_dict(job["data"])
    model = _model(sc.sim.model)
    try:
        log = rollout.run(model, sc, engine=job["engine"], seed=job["seed"])
    except rollout.SimulationDiverged as exc:
        log = exc.log
        log.incomplete = True
    row = {"job": job["index"], **job["values"], **metrics(model, log)}
    row["wall_s"] = time.perf_counter() - t0
    return row


# ----------------------------------------------------------------------------- journal


class Journal:
    """Append-only JSON-lines record of finished jobs of one sweep (``sweep_id``)."""

    def __init__(self, path: pathlib.Path, sweep_id: str):
        self.path = pathlib.Path(path)
        self.sweep_id = sweep_id

    def read(self) -> tuple[dict[str, dict], set[str]]:
        """``({job hash: row}, {sweep ids found})``; a torn last line is ignored."""
        rows, ids = {}, set()
        if not self.path.exists():
            return rows, ids
        for line in self.path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by a crash: that job is simply rerun
            ids.add(rec.get("sweep"))
            if rec.get("sweep") == self.sweep_id:
                rows[rec["hash"]] = rec["row"]
        return rows, ids

    def append(self, job_hash: str, row: dict) -> None:
        """Append one finished row as a single line (one ``write``, then ``fsync``)."""
        line = (
            json.dumps(
                {"sweep": self.sweep_id, "hash": job_hash, "row": _json_row(row)}, allow_nan=False
            )
            + "\n"
        )
        fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            size = os.fstat(fd).st_size
            if size and os.pread(fd, 1, size - 1) != b"\n":
                line = "\n" + line  # end a line torn by a crash, so this one stays whole
            os.write(fd, line.encode())
            os.fsync(fd)
        finally:
            os.close(fd)


def _json_row(row: dict) -> dict:
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()
    }


def _from_json_row(row: dict) -> dict:
    return {k: (math.nan if v is None else v) for k, v in row.items()}


# ----------------------------------------------------------------------------- execution


@dataclasses.dataclass
class SweepResult:
    """Rows sorted by job index, the column names, and the timing of the jobs phase."""

    rows: list[dict]
    columns: list[str]
    workers: int
    elapsed_s: float
    resumed: int


def _execute_local(todo, workers, on_row, fn=None):
    fn = run_job if fn is None else fn
    with local_pool(workers) as (pool, _):
        t0 = time.perf_counter()
        futures = {pool.submit(fn, job): job for job in todo}
        try:
            for fut in concurrent.futures.as_completed(futures):
                on_row(futures[fut], fut.result())
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return time.perf_counter() - t0


def require_dask() -> None:
    """ValueError naming the extra to install unless ``dask.distributed`` imports (checked
    before any output exists when ``--dask-scheduler`` is given)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError(
            "--dask-scheduler needs dask.distributed; install the extra: "
            "pip install 'tiltbot_mj[cluster]'"
        ) from None


def _execute_dask(todo, address, on_row, fn=None):
    fn = run_job if fn is None else fn
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout="10s")
    except ValueError as exc:  # not an address dask can parse
        raise ValueError(
            f"--dask-scheduler {address!r}: {exc}; give e.g. tcp://HOST:8786"
        ) from None
    with client:
        workers = sum(client.nthreads().values())
        if workers == 0:
            raise ValueError(
                f"the dask cluster at {address} has no workers; start some with "
                "`dask worker ADDRESS`"
            )
        client.run(_init_worker)
        t0 = time.perf_counter()
        futures = [client.submit(fn, job, pure=False, key=f"tiltbot-{job['hash']}") for job in todo]
        by_key = {f.key: job for f, job in zip(futures, todo)}
        try:
            for fut in as_completed(futures):
                on_row(by_key[fut.key], fut.result())
        except BaseException:
            client.cancel(futures)
            raise
        return workers, time.perf_counter() - t0


def run_sweep(
    scenario: str,
    params: typing.Sequence[Param],
    out: str | os.PathLike,
    *,
    overrides: typing.Sequence[str] = (),
    random: int | None = None,
    seed: int = 0,
    workers: int = 1,
    dask_scheduler: str | None = None,
    engine: str = "mujoco",
    force: bool = False,
    progress: typing.Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Run (or resume) a sweep and write its outputs into ``out``; see the module docstring.

    Raises ``ValueError`` for bad parameters, a bad scenario, or a directory that holds a
    different sweep (unless ``force``, which discards that journal).
    """
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"--workers must be a positive integer, got {workers!r}")
    try:
        import pyarrow  # noqa: F401  (results.parquet; checked before any job runs)
    except ImportError:
        raise ValueError(
            "results.parquet needs pyarrow; install the extra: pip install 'tiltbot_mj[cluster]'"
        ) from None
    check_overrides(overrides, [p.key for p in params], "--param", "drop one of the two")
    sets = plan(params, random, seed)
    jobs = make_jobs(scenario, params, sets, overrides, engine)
    sweep_id = _digest([j["hash"] for j in jobs])
    out = pathlib.Path(out)
    created = [d for d in (out, *out.parents) if not d.exists()]  # innermost first
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _run_jobs(
            out,
            jobs,
            sweep_id,
            params,
            workers,
            dask_scheduler,
            force,
            progress,
            {
                "scenario": scenario,
                "overrides": list(overrides),
                "random": random,
                "seed": seed,
                "engine": engine,
                "dask_scheduler": dask_scheduler,
                "sweep_id": sweep_id,
                "base": jobs[0]["data"] if jobs else None,
            },
        )
    except BaseException:
        for d in created:  # nothing written (e.g. no scheduler there): leave no directory
            with contextlib.suppress(OSError):
                d.rmdir()  # only if empty
        raise


def execute(
    out, jobs, sweep_id, workers, dask_scheduler, force, progress, fn=None
) -> tuple[dict[int, dict], int, float, int]:
    """Run the jobs not yet in ``out``'s journal, appending each finished row to it.

    ``fn(job) -> row`` runs one job in a worker (default :func:`run_job`; a module-level
    function, so that it pickles). Returns ``(rows by job index, workers, elapsed_s,
    resumed)``. ValueError when the journal belongs to another sweep (unless ``force``,
    which discards it)."""
    journal = Journal(out / JOURNAL, sweep_id)
    done, ids = journal.read()
    if ids - {sweep_id}:
        if not force:
            raise ValueError(
                f"{out} holds the journal of a different sweep; choose another "
                "--out or pass --force to discard it"
            )
        journal.path.unlink()
        done = {}
    rows = {j["index"]: _from_json_row(done[j["hash"]]) for j in jobs if j["hash"] in done}
    resumed = len(rows)
    todo = [j for j in jobs if j["index"] not in rows]
    total = len(jobs)

    def on_row(job, row):
        journal.append(job["hash"], row)
        rows[job["index"]] = row
        if progress:
            progress(len(rows), total)

    if progress:
        progress(len(rows), total)
    elapsed = 0.0
    n_workers = workers
    if todo:
        if dask_scheduler:
            n_workers, elapsed = _execute_dask(todo, dask_scheduler, on_row, fn)
        else:
            elapsed = _execute_local(todo, workers, on_row, fn)
    return rows, n_workers, elapsed, resumed


def _run_jobs(
    out, jobs, sweep_id, params, workers, dask_scheduler, force, progress, meta
) -> SweepResult:
    """The jobs phase of :func:`run_sweep` in the existing directory ``out``."""
    rows, n_workers, elapsed, resumed = execute(
        out, jobs, sweep_id, workers, dask_scheduler, force, progress
    )
    columns = ["job"] + [p.key for p in params] + list(METRICS)
    ordered = [rows[i] for i in sorted(rows)]
    result = SweepResult(
        rows=ordered, columns=columns, workers=n_workers, elapsed_s=elapsed, resumed=resumed
    )
    write_outputs(out, result, params, meta)
    return result


def add_arguments(p) -> None:
    """Options of ``tiltbot sweep``."""
    p.add_argument("scenario", metavar="SCENARIO", help="scenario name or path to a .toml file")
    p.add_argument(
        "--param",
        action="append",
        required=True,
        metavar="KEY=LO:HI:N",
        help="a swept scenario key: N values from LO to HI (grid), or LO:HI with "
        "--random; KEY[i] sweeps one array element (repeatable)",
    )
    p.add_argument(
        "--random", type=int, metavar="K", help="K random parameter sets instead of the grid"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="S",
        help="seed of the random parameter sets (default 0)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="local worker processes (default: the number of CPUs)",
    )
    p.add_argument(
        "--dask-scheduler",
        metavar="ADDRESS",
        help="run the jobs on the dask.distributed cluster at ADDRESS instead "
        "(e.g. tcp://10.0.0.5:8786; needs the extra 'cluster')",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a key of the base scenario of every job, not a swept one (repeatable)",
    )
    p.add_argument(
        "--engine",
        default="mujoco",
        choices=("mujoco", "hybrid"),
        help="simulator (default mujoco)",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/sweep-SCENARIO)")
    p.add_argument(
        "--force", action="store_true", help="discard the journal of a different sweep in DIR"
    )
    p.add_argument(
        "--report",
        action="store_true",
        help="also write DIR/report.html: the outcome and the table as one page that opens "
        "offline in a browser",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar or result line")


HELP = "run one rollout per parameter set (grid or random), locally or on a dask cluster"


def main(args) -> int:
    """Run ``tiltbot sweep``; returns the exit status: 0, 3 when a job diverged (its row has
    ``incomplete = true``; all outputs written), 2 for bad input (via ``BadInput``)."""
    import sys

    from tiltbot_mj.studies import cmdline

    try:
        params = [parse_param(t) for t in args.param]
        if args.dask_scheduler:
            require_dask()
        out = pathlib.Path(args.out or f"runs/sweep-{pathlib.Path(args.scenario).stem}")
        from tiltbot_mj.sim import io

        io.check_writable_dir(out, force=True)  # an existing directory is resumed, not refused
        bar = None
        if not args.quiet and sys.stderr.isatty():
            from tqdm import tqdm

            bar = tqdm(total=1, desc=f"sweep {args.scenario}", unit="job", leave=False)

        def progress(done, total):
            if bar is not None:
                bar.total = total
                bar.n = done
                bar.refresh()

        try:
            res = run_sweep(
                args.scenario,
                params,
                out,
                overrides=args.set or [],
                random=args.random,
                seed=args.seed,
                workers=args.workers,
                dask_scheduler=args.dask_scheduler,
                engine=args.engine,
                force=args.force,
                progress=progress,
            )
        finally:
            if bar is not None:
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
    if not args.quiet:
        ups = sum(not r["fell"] for r in res.rows)
        print(
            f"sweep {args.scenario}: {len(res.rows)} jobs ({res.resumed} from the journal), "
            f"{ups} stayed up; {res.workers} workers, {res.elapsed_s:.2f} s; outputs in {out}"
        )
    diverged = [r["job"] for r in res.rows if r["incomplete"]]
    if diverged:
        cmdline.err(
            f"{len(diverged)} of {len(res.rows)} jobs diverged (job "
            f"{', '.join(map(str, diverged))}; incomplete = true in results.csv); "
            f"outputs in {out}"
        )
        return cmdline.EXIT_DIVERGED
    return cmdline.EXIT_OK

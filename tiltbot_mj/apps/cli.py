"""The ``tiltbot`` command line (also ``python -m tiltbot_mj``).

The commands of this module (``scenarios``, ``run``, ``show``...) are registered with
:func:`command`: one function that adds its arguments to a subparser and one that runs it and
returns the exit status. The studies' commands (``validate``, ``analyze``, ``tune``, ``sweep``, ``robustness``,
``bench``) are listed in :data:`STUDIES`: each module there has ``HELP``,
``add_arguments(parser)`` and ``main(args) -> int``. The command line imports its commands,
never the reverse.

Exit status: 0 success (a fall is a result, not an error), 2 bad input (one line on stderr, no
traceback, nothing written), 3 the simulation diverged (log kept, ``summary.json`` says
``"incomplete": true``), 130/143 interrupted by SIGINT/SIGTERM (complete files or none).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pathlib
import signal
import sys
import typing

from tiltbot_mj.studies.cmdline import (
    EXIT_BAD_INPUT,
    EXIT_DIVERGED,
    EXIT_OK,
    BadInput,
    Interrupted,
    Parser,
    Progress,
    err,
    integer,
    note,
    positive_float,
    signals_raise,
)

OUTPUT_FILES = (
    "log.npz",
    "log.csv",
    "summary.json",
    "plot.png",
    "snapshots.png",
    "video.mp4",
    "report.html",
)
# The commands of the studies: name -> module with HELP, add_arguments(parser), main(args).
STUDIES = {
    "validate": "tiltbot_mj.studies.validate_cli",
    "analyze": "tiltbot_mj.studies.analyze",
    "plan": "tiltbot_mj.studies.plan",
    "tune": "tiltbot_mj.studies.tune",
    "sweep": "tiltbot_mj.studies.sweep",
    "robustness": "tiltbot_mj.studies.robustness",
    "bench": "tiltbot_mj.apps.bench",
    "report": "tiltbot_mj.studies.report",
    "view": "tiltbot_mj.apps.viewer",
}

_COMMANDS: dict[str, tuple[typing.Callable, typing.Callable, str]] = {}


def command(name: str, help: str, arguments: typing.Callable[[argparse.ArgumentParser], None]):
    """Register the decorated ``run(args) -> exit status`` as command ``name``.

    ``arguments(parser)`` adds the command's options to its subparser.
    """

    def deco(run):
        _COMMANDS[name] = (arguments, run, help)
        return run

    return deco


# ----------------------------------------------------------------------------- scenarios


def _scenarios_args(p):
    pass


@command("scenarios", help="list the scenario files, one line each", arguments=_scenarios_args)
def cmd_scenarios(args) -> int:
    from tiltbot_mj.sim import scenario

    files = scenario.available()
    if not files:
        raise BadInput("no scenario files found; reinstall the package")
    width = max(len(p.stem) for p in files)
    for p in files:
        try:
            desc = scenario.read_toml(p).get("description", "")
        except ValueError as exc:
            desc = f"(unreadable: {exc})"
        print(f"{p.stem:<{width}}  {desc}")
    return EXIT_OK


# ----------------------------------------------------------------------------- run


def _set_help() -> str:
    from tiltbot_mj.sim import scenario

    rows = scenario.describe_fields()
    return "settable keys: " + ", ".join(k for k, _, _ in rows)


def _run_args(p):
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        help="scenario name (see `tiltbot scenarios`) or path to a .toml file",
    )
    p.add_argument(
        "--engine",
        default="mujoco",
        metavar="{mujoco,hybrid}",
        help="simulator: MuJoCo (default) or the analytic hybrid model",
    )
    p.add_argument(
        "--no-correction",
        action="store_true",
        help="switch the ZMP-correcting filter off (same as --set control.correction=false)",
    )
    p.add_argument(
        "--duration",
        type=positive_float("--duration"),
        metavar="S",
        help="simulated time in s (overrides sim.duration)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set control.kp=400 --set sim.timestep=0.0005 "
        "(values in TOML syntax, checked against the schema; repeatable). " + _set_help(),
    )
    p.add_argument(
        "--seed",
        type=integer("--seed", positive=False),
        default=0,
        metavar="N",
        help="seed of the initial perturbation (initial.noise, initial.noise_qd); default 0",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/SCENARIO)")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing non-empty output directory, replacing its files",
    )
    p.add_argument("--render", action="store_true", help="also write video.mp4 (H.264, offscreen)")
    p.add_argument(
        "--report",
        action="store_true",
        help="also write report.html: the run as one page that opens offline in a browser "
        "(same as `tiltbot report DIR` afterwards)",
    )
    p.add_argument(
        "--fps",
        type=integer("--fps"),
        default=30,
        metavar="N",
        help="video frame rate (default 30)",
    )
    p.add_argument(
        "--width",
        type=integer("--width"),
        default=640,
        metavar="W",
        help="video width in pixels, even, at most 3840 (default 640)",
    )
    p.add_argument(
        "--height",
        type=integer("--height"),
        default=480,
        metavar="H",
        help="video height in pixels, even, at most 2160 (default 480)",
    )
    p.add_argument(
        "--model",
        metavar="PATH",
        help="MJCF of the robot (default: sim.model of the scenario, else the packaged "
        "models/tiltbot.xml)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars, notes or result line")


@command(
    "run",
    help="simulate a scenario and write log, summary, plots (and a video)",
    arguments=_run_args,
)
def cmd_run(args) -> int:
    from tiltbot_mj.sim import scenario as scn

    quiet = args.quiet

    # ---- check every input before simulating or writing anything
    overrides = list(args.set or [])
    if args.duration is not None:
        overrides.append(f"sim.duration={args.duration!r}")
    if args.no_correction:
        overrides.append("control.correction=false")
    try:
        sc = scn.load(args.scenario, overrides)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    from tiltbot_mj.model.mjcf import load_model
    from tiltbot_mj.sim import io, rollout

    if args.engine not in rollout.ENGINES:
        raise BadInput(f"unknown engine {args.engine!r}; choose mujoco or hybrid")
    model_path = args.model or sc.sim.model
    if model_path and sc.sim.model and not args.model and sc.source:
        mp = pathlib.Path(model_path)
        if not mp.is_absolute():  # relative to the scenario file
            model_path = str(pathlib.Path(sc.source).parent / mp)
    try:
        model = load_model(model_path)
        rollout.prepare_model(model, sc)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    try:
        rollout.make_controller(model, sc)
    except ImportError as exc:
        raise BadInput(f"the controller cannot be loaded ({exc}); reinstall the package") from None
    except (ValueError, TypeError) as exc:
        raise BadInput(f"control settings rejected: {exc}") from None
    out = pathlib.Path(args.out) if args.out else pathlib.Path("runs") / sc.name
    try:
        io.check_writable_dir(out, args.force)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    _check_video_args(args, model)
    if args.render and os.environ.get("TILTBOT_GL_FALLBACK"):
        note("EGL could not render here; using OSMesa (set MUJOCO_GL to choose)", quiet)
    for w in scn.warnings(sc):
        note(w, quiet)

    # ---- simulate
    bar = Progress(f"{sc.name} ({args.engine})", quiet, "step")
    diverged = None
    try:
        log = rollout.run(model, sc, engine=args.engine, seed=args.seed, progress=bar)
    except rollout.SimulationDiverged as exc:
        log, diverged = exc.log, str(exc)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    finally:
        bar.close()

    _write_run(out, model, sc, log, args, diverged)
    if diverged:
        err(diverged)
        return EXIT_DIVERGED
    if not quiet:
        s = f"fell at t = {log.fall_time:.3f} s" if log.fell else "did not fall"
        print(
            f"{sc.name}: {len(log.t)} rows, {log.steps} physics steps in {log.sim_wall_s:.2f} s "
            f"wall, {s}; outputs in {out}"
        )
    return EXIT_OK


def _check_video_args(args, model) -> None:
    """Check --render's size and frame rate and that a video can be made here (EGL, else a
    re-run under OSMesa when the user did not choose the backend); BadInput otherwise."""
    if args.render:
        from tiltbot_mj.sim import render

        try:
            render.check_size(args.width, args.height, args.fps)
            render.ffmpeg_exe()
            render.probe(model)
        except render.RenderUnavailable as exc:
            if (
                render.backend() == "egl"
                and not render.user_chose_backend()
                and not os.environ.get("TILTBOT_GL_FALLBACK")
            ):
                _reexec_osmesa()
            raise BadInput(str(exc)) from None
        except (ValueError, TypeError) as exc:
            raise BadInput(str(exc)) from None
        except Exception as exc:  # ffmpeg binary missing
            raise BadInput(f"video writer unavailable ({exc}); reinstall imageio-ffmpeg") from None
    else:
        for name, v in (("--width", args.width), ("--height", args.height), ("--fps", args.fps)):
            if v <= 0:
                raise BadInput(f"{name} must be positive, got {v}")


def _write_run(out: pathlib.Path, model, sc, log, args, diverged) -> None:
    """Write the run's outputs, each file atomically; the directory is made only now and
    removed again (if still empty) when writing fails or is interrupted."""
    from tiltbot_mj.sim import io

    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = _write_outputs(out, model, sc, log, args, diverged)
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                for p in out.iterdir():
                    if p.name.startswith(io.TMP_PREFIX):
                        p.unlink()
                out.rmdir()  # only if empty: finished files are kept
        raise
    _remove_stale(out, written)


def _remove_stale(out: pathlib.Path, keep: set[str]) -> None:
    """With --force: remove the outputs of an earlier run that are not remade now."""
    for stale in OUTPUT_FILES:
        if stale not in keep:
            with contextlib.suppress(FileNotFoundError):
                (out / stale).unlink()


def _summary(sc, log, args, model, diverged) -> dict:
    from tiltbot_mj.sim import rollout

    ts, cdt, nstep = rollout.resolve_timing(sc, model.opt.timestep)
    q = log.q
    final_z = int(log.z[-1]) if len(log.z) else None
    return {
        "scenario": sc.name,
        "scenario_file": sc.source,
        "description": sc.description,
        "engine": args.engine,
        "correction": sc.control.correction,
        "duration": sc.sim.duration,
        "simulated_time": float(log.t[-1]) if len(log.t) else 0.0,
        "timestep": ts,
        "control_dt": cdt,
        "steps": int(log.steps),
        "rows": int(len(log.t)),
        "sim_wall_s": float(log.sim_wall_s),
        "fell": bool(log.fell),
        "fall_time": float(log.fall_time) if log.fell else None,
        "modes": log.modes(),
        "stance_changes": log.stance_changes(),
        "final_z": final_z,
        # Forward progress: world x of the robot's middle joint (the hip P_3) at the end minus
        # at the start; it moves with the body whichever foot stands.
        "distance": _hip_progress(q),
        "filter_active_fraction": float(log.filter_active.mean()) if len(log.t) else 0.0,
        "seed": args.seed,
        "incomplete": bool(diverged),
        "error": diverged or "",
        "settings": sc.to_dict(),
        "events": log.events,
    }


def _hip_progress(q) -> float:
    import numpy as np

    from tiltbot_mj.sim.plots import pose_points

    if len(q) == 0:
        return 0.0
    hip = pose_points(np.asarray(q)[[0, -1]])["joints"][:, 2, 0]
    return float(hip[1] - hip[0])


def _write_outputs(out, model, sc, log, args, diverged) -> set[str]:
    from tiltbot_mj.sim import io, plots

    written = set()
    io.write_npz(out / "log.npz", log.arrays())
    written.add("log.npz")
    io.write_csv(out / "log.csv", log)
    written.add("log.csv")
    title = f"{sc.name} ({args.engine}, correction {'on' if sc.control.correction else 'off'})"
    if diverged:
        title += " — diverged, incomplete"
    with io.atomic_path(out / "plot.png") as tmp:
        plots.save(plots.plot_rollout(log, sc.trajectory_obj(), title), tmp)
    written.add("plot.png")
    with io.atomic_path(out / "snapshots.png") as tmp:
        plots.save(plots.plot_snapshots(log, title=title), tmp)
    written.add("snapshots.png")
    if args.render and len(log.t):
        from tiltbot_mj.sim import render

        bar = Progress("video", args.quiet, "frame")
        try:
            with io.atomic_path(out / "video.mp4") as tmp:
                render.write_video(
                    model,
                    log,
                    tmp,
                    fps=args.fps,
                    width=args.width,
                    height=args.height,
                    progress=bar,
                )
        finally:
            bar.close()
        written.add("video.mp4")
    io.write_json(out / "summary.json", _summary(sc, log, args, model, diverged))
    written.add("summary.json")
    if args.report:
        from tiltbot_mj.studies import report

        _remove_stale(out, written | {"report.html"})  # the page shows what is there
        report.write_report(out, force=True)
        written.add("report.html")
    return written


def _reexec_osmesa() -> typing.NoReturn:
    """Restart this command with MUJOCO_GL=osmesa (nothing has been written yet)."""
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa", TILTBOT_GL_FALLBACK="1")
    argv = [sys.executable, "-m", "tiltbot_mj"] + sys.argv[1:]
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, argv, env)


# ----------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tiltbot",
        description=(
            "Simulate and control the planar five-joint tilting robot (IFAC 2005 paper). "
            "Exit status: 0 ok (a fall is a result), 2 bad input, 3 diverged."
        ),
    )
    from tiltbot_mj import __version__

    parser.add_argument("--version", action="version", version=f"tiltbot {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    commands = dict(_COMMANDS)
    for name, module in STUDIES.items():
        mod = importlib.import_module(module)
        commands[name] = (mod.add_arguments, mod.main, mod.HELP)
    for name, (add, run, help_) in commands.items():
        p = sub.add_parser(name, help=help_, description=help_)
        add(p)
        p.set_defaults(_run=run)
    return parser


def main(argv: typing.Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    try:
        with signals_raise():
            try:
                args = build_parser().parse_args(argv)
                return args._run(args)
            except BadInput as exc:
                err(exc)
                return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        err("interrupted (SIGINT); finished files are complete, unfinished ones were removed")
        return 128 + signal.SIGINT
    except Interrupted as exc:
        err("terminated (SIGTERM); finished files are complete, unfinished ones were removed")
        return 128 + exc.signum
    except BrokenPipeError:
        # the reader of stdout left (e.g. `| head`): no traceback, and none at exit either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE

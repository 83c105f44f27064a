"""``tiltbot view DIR|SCENARIO``: MuJoCo's interactive viewer on a run's log or a live scenario.

A run directory (``log.npz``; the model of ``summary.json``) is replayed by the wall clock: the
pose of the row at or before the shown time, that row's ZMP (red sphere) and security bounds
(blue posts) as in the video (:func:`tiltbot_mj.sim.render.add_markers` into ``user_scn``), its
time, mode z and the speed top left. A scenario (name or ``.toml``; ``--no-correction``,
``--set``, ``--seed`` as for ``tiltbot run``) runs live in
:func:`~tiltbot_mj.sim.rollout.closed_loop`, each frame the rows due. At the end (last row,
``sim.duration``, a fall) the last frame stays ``LOOP_PAUSE`` s, then the run restarts
(``--hold``: it stays). The camera tracks the centre of mass, from the side as in the video.

Keys (:data:`KEYS`, by ``key_callback``; the passive viewer ignores them): Space pause / resume;
Right / Left one row forward / back (live: one control step, Right only), pausing; Up / Down
1 s forward / back and End the last row (replay); Home restart; ``=`` / ``-`` twice / half the
speed. The viewer's own keys stay (Tab panels, F1 help, ``[`` ``]`` cameras, Esc free camera,
Ctrl-Q quit, letters and digits its flags, the mouse); Page Up (it selects the parent body) and
Backspace (it resets to the model's default pose) are left to it.

Backends: GLFW makes the window and context (X11 if DISPLAY is set, else Wayland:
``PYGLFW_LIBRARY_VARIANT`` unless set). ``MUJOCO_GL`` (``egl`` by default here) only selects the
offscreen context ``import mujoco`` loads; ``mujoco.viewer`` and ``glfw`` ignore it (MuJoCo's GL
loader, finding EGL loaded, resolves GLX's functions by ``eglGetProcAddress``: right under
libglvnd; ``MUJOCO_GL=glfw`` keeps EGL out). Handled here: the viewer's threads are joined before
returning (with EGL loaded, their teardown racing the interpreter's exit ended in SIGSEGV), and
the display is probed first (``glfw.init``, a hidden window), as ``launch_passive`` waits forever
when its thread fails. ``--screenshot`` renders the last frame offscreen (``FrameRenderer``: the
viewer's camera and size, without its panels).

Exit status: 0 closed (window, Ctrl-Q, ``--exit-after``; the last time shown is printed), 2 bad
input, no display or no window (one line on stderr), 3 the live simulation diverged, 130/143
SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import pathlib
import queue
import sys
import threading
import time
import zipfile

import mujoco
import numpy as np

from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.sim import io, render, rollout
from tiltbot_mj.sim import scenario as scn
from tiltbot_mj.studies.cmdline import (
    EXIT_DIVERGED,
    EXIT_OK,
    BadInput,
    deferred_signals,
    err,
    integer,
    note,
    positive_float,
)

HELP = "watch a run's log or a live scenario in MuJoCo's interactive viewer (needs a display)"
# GLFW key codes, as mujoco.viewer passes them to key_callback
KEY_SPACE, KEY_MINUS, KEY_EQUAL = 32, 45, 61
KEY_RIGHT, KEY_LEFT, KEY_DOWN, KEY_UP, KEY_HOME, KEY_END = 262, 263, 264, 265, 268, 269
KEYS = (
    ("Space", "pause / resume"),
    ("Right / Left", "one log row forward / back (live: one control step, Right only); pauses"),
    ("Up / Down", "1 s forward / back (replay)"),
    ("Home", "restart from the first row (live: the scenario's start, a new controller)"),
    ("End", "the last row (replay)"),
    ("= / -", "twice / half the speed"),
)
FPS = 60.0  # frames handed to the viewer per wall second
LOOP_PAUSE = 1.0  # wall seconds the last frame stays before a run restarts
MAX_ROWS_PER_FRAME = 200  # live: when the physics falls behind, the clock waits for it
SPEEDS = (1 / 64, 64.0)
_START = object()  # Live.z before the first row: closed_loop classifies the start itself
_OPTIONS = (
    ("--speed", dict(type=positive_float("--speed"), default=1.0, metavar="X",
                     help="simulated seconds per wall second (default 1: real time)")),
    ("--hold", dict(action="store_true", help="stay at the end instead of restarting")),
    ("--exit-after", dict(type=positive_float("--exit-after"), metavar="S",
                          help="close the viewer and exit 0 after S wall seconds")),
    ("--screenshot", dict(metavar="FILE.png", help="at exit, save the last frame as a PNG "
                          "(rendered offscreen with the viewer's camera, without its panels)")),
    ("--no-correction", dict(action="store_true",
                             help="live: switch the ZMP-correcting filter off")),
    ("--set", dict(action="append", metavar="KEY=VALUE",
                   help="live: override a scenario key as in `tiltbot run` (repeatable)")),
    ("--seed", dict(type=integer("--seed", positive=False), default=0, metavar="N",
                    help="live: seed of the initial perturbation (default 0)")),
    ("--model", dict(metavar="PATH", help="MJCF of the robot (default: the run's or the "
                     "scenario's sim.model, else the packaged models/tiltbot.xml)")),
)  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    keys = "\n".join(f"  {k:<13} {what}" for k, what in KEYS)
    p.epilog = (
        f"keys:\n{keys}\n  (the viewer's own: Tab panels, F1 help, [ ] cameras, Esc free camera, "
        "Ctrl-Q quit, mouse)\n\nexit status: 0 closed, 2 bad input or no display, 3 the live "
        "simulation diverged, 130 Ctrl-C"
    )
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument(
        "target",
        metavar="DIR|SCENARIO",
        help="a run directory holding log.npz (from `tiltbot run --out DIR`) to replay, or a "
        "scenario name (see `tiltbot scenarios`) or .toml path to run live",
    )
    for flag, kw in _OPTIONS:
        p.add_argument(flag, **kw)


# ----------------------------------------------------------------------------- sources


@dataclasses.dataclass
class Frame:
    """What is shown besides the pose: time t (s), mode z, ZMP and bounds (world x, m)."""

    t: float
    z: int
    zmp: float = math.nan
    bounds: tuple = (math.nan, math.nan)


class Replay:
    """A logged run (``RolloutLog``: t (N,), q, qd (N, 8), z, zmp (N,), zmp_bounds (N, 2)) at
    cursor ``pos`` (s after its first row); :meth:`show` writes the row's state into ``d``."""

    live = False

    def __init__(self, log, m: mujoco.MjModel, d: mujoco.MjData):
        self.log, self.m, self.d = log, m, d
        self.duration, self.pos = float(log.t[-1] - log.t[0]), 0.0

    @property
    def row(self) -> int:
        r = np.searchsorted(self.log.t, self.log.t[0] + self.pos + 1e-9, side="right") - 1
        return int(np.clip(r, 0, len(self.log.t) - 1))

    @property
    def at_end(self) -> bool:
        return self.pos >= self.duration

    def step(self, n: int) -> None:
        r = int(np.clip(self.row + n, 0, len(self.log.t) - 1))
        self.pos = float(self.log.t[r] - self.log.t[0])

    def seek(self, ds: float) -> None:
        self.pos = min(max(self.pos + ds, 0.0), self.duration)

    advance = seek  # by dt of simulated time

    def restart(self) -> None:
        self.pos = 0.0

    def show(self) -> Frame:
        r, log, d = self.row, self.log, self.d
        d.qpos[:], d.qvel[:], d.time = log.q[r], log.qd[r], float(log.t[r])
        mujoco.mj_forward(self.m, d)
        return Frame(float(log.t[r]), int(log.z[r]), float(log.zmp[r]), tuple(log.zmp_bounds[r]))


class Live:
    """A scenario ``sc`` in closed loop on ``m`` (``rollout.prepare_model``: ``cdt`` s a row,
    ``nstep`` physics steps a row) and ``d``; :meth:`advance` runs the rows due. ``stop`` says
    why it ended early (fall, divergence), ``diverged`` the session's first divergence."""

    live = True

    def __init__(self, m, d, sc, cdt: float, nstep: int, seed: int):
        self.m, self.d, self.sc, self.cdt, self.nstep, self.seed = m, d, sc, cdt, nstep, seed
        self.n_rows = int(round(sc.sim.duration / cdt)) + 1
        self.duration = (self.n_rows - 1) * cdt
        self.classifier, self.diverged = ContactClassifier(m), ""
        self.restart()

    def restart(self) -> None:
        sc, m, d = self.sc, self.m, self.d
        q0, qd0 = rollout.initial_state(m, sc, self.seed)
        if sc.initial.place == "ref_flat" and sc.initial.clearance == 0.0:
            q0[1] -= rollout.STAND_SINK  # the start of rollout.run
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = q0, qd0
        mujoco.mj_forward(m, d)
        self.ctrl = rollout.make_controller(m, sc)
        self.k, self.pos, self.z, self.stop, self.last_q = 0, 0.0, _START, "", q0
        z = self.classifier.classify(d).z
        self.frame = Frame(0.0, DOUBLE_SUPPORT if z is None else int(z))

    @property
    def at_end(self) -> bool:
        return bool(self.stop) or self.k >= self.n_rows

    def advance(self, dt: float) -> None:
        self.pos = min(self.pos + dt, self.duration)
        due = min(int(self.pos / self.cdt + 1e-9) + 1, self.n_rows) - self.k
        if due > MAX_ROWS_PER_FRAME:
            due = MAX_ROWS_PER_FRAME
            self.pos = (self.k + due - 1) * self.cdt
        if due > 0:
            self._rows(due)

    def step(self, n: int) -> None:
        if n > 0 and not self.at_end:
            self._rows(1)
            self.pos = self.frame.t

    def seek(self, ds: float) -> None:
        """Not possible live: the physics only runs forward."""

    def show(self) -> Frame:
        return self.frame

    def _rows(self, n: int) -> None:
        if self.at_end:
            return
        t = (self.k + np.arange(n)) * self.cdt
        start = {} if self.z is _START else {"z0": self.z}
        last = self.k + n >= self.n_rows
        run = rollout.closed_loop(
            self.m, self.d, self.ctrl, t, nstep=self.nstep, forward_last=last,
            classifier=self.classifier, **start,
        )  # fmt: skip
        log, self.z = run.log, run.z
        self.k += len(log.t)
        if len(log.t):
            self.last_q = log.q[-1].copy()
            r = len(log.t) - 1
            self.frame = Frame(log.t[r], int(log.z[r]), log.zmp[r], tuple(log.zmp_bounds[r]))
        if log.fell:
            self.stop = f"fell at t = {log.fall_time:.3f} s"
        elif log.error:
            self.stop, self.diverged = "diverged", self.diverged or log.error
            self.d.qpos[:], self.d.qvel[:] = self.last_q, 0.0  # show the last sound pose
            mujoco.mj_forward(self.m, self.d)


# ----------------------------------------------------------------------------- inputs


def _model(settings: dict, scenario_file, override) -> mujoco.MjModel:
    """The model of a scenario's settings (``sim.model``, relative to its file) or ``override``."""
    from tiltbot_mj.model.mjcf import load_model

    path = override or (settings.get("sim") or {}).get("model")
    if path and not override and scenario_file and not pathlib.Path(path).is_absolute():
        path = str(pathlib.Path(scenario_file).parent / path)
    try:
        return load_model(path)
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def _replay(target: pathlib.Path, args) -> tuple[Replay, str]:
    """The :class:`Replay` of a run directory (or a ``log.npz``) and its name."""
    for opt, given in (("--set", args.set), ("--no-correction", args.no_correction)):
        if given:
            raise BadInput(f"{opt} applies to a scenario run live, not to the replay of {target}")
    npz = target / "log.npz" if target.is_dir() else target
    if not npz.is_file():
        raise BadInput(
            f"{target} holds no log.npz; give a directory written by `tiltbot run --out DIR` "
            "or a scenario name from `tiltbot scenarios`"
        )
    try:
        log = io.log_from_npz(npz)
        ok = log.q.ndim == 2 and log.q.shape[1] == 8 and len(log.t) == len(log.q) > 0
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise BadInput(
            f"{npz} is not a readable tiltbot log ({exc}); rerun `tiltbot run`"
        ) from None
    if not ok:
        raise BadInput(f"{npz} holds no rows of q (N, 8); rerun `tiltbot run`")
    summary, name = {}, target.name
    if target.is_dir() and (target / "summary.json").is_file():
        try:
            summary = json.loads((target / "summary.json").read_text())
            name = str(summary.get("scenario") or name)
        except (OSError, ValueError) as exc:
            note(f"{target / 'summary.json'} unreadable ({exc}); using the packaged model", False)
    settings = summary.get("settings") if isinstance(summary.get("settings"), dict) else {}
    model = _model(settings, summary.get("scenario_file"), args.model)
    return Replay(log, model, mujoco.MjData(model)), f"{name} (replay)"


def _live(args) -> tuple[Live, str]:
    """The :class:`Live` run of a scenario, checked as ``tiltbot run`` checks it, and its name."""
    overrides = list(args.set or []) + (["control.correction=false"] if args.no_correction else [])
    try:
        sc = scn.load(args.target, overrides)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    model = _model(sc.to_dict(), sc.source, args.model)
    try:
        m, cdt, nstep = rollout.prepare_model(model, sc)
        rollout.make_controller(m, sc)
    except ImportError as exc:
        raise BadInput(f"the controller cannot be loaded ({exc}); reinstall the package") from None
    except (ValueError, TypeError) as exc:
        raise BadInput(f"scenario settings rejected: {exc}") from None
    return Live(m, mujoco.MjData(m), sc, cdt, nstep, args.seed), f"{sc.name} (live)"


def _source(args):
    """:class:`Replay` for a directory or ``.npz``, else :class:`Live`; and the name shown."""
    target = pathlib.Path(args.target)
    if target.is_dir() or target.suffix == ".npz":
        return _replay(target, args)
    if target.suffix != ".toml" and target.parent != pathlib.Path("."):
        raise BadInput(
            f"no run directory {target}; give a directory written by `tiltbot run --out DIR`, "
            "a scenario name from `tiltbot scenarios` or a .toml file"
        )
    return _live(args)


def _check_screenshot(path: str | None) -> None:
    if path is not None:
        parent = pathlib.Path(path).parent
        if pathlib.Path(path).suffix.lower() != ".png":
            raise BadInput(f"--screenshot needs a .png file name, got {path!r}")
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise BadInput(f"--screenshot: directory {parent} does not exist or is not writable")


# ----------------------------------------------------------------------------- the viewer


def check_display() -> None:
    """``BadInput`` (one line: the problem and the fix) unless GLFW can open a window here."""
    disp, wayland = os.environ.get("DISPLAY"), os.environ.get("WAYLAND_DISPLAY")
    if not disp and not wayland:
        raise BadInput(
            "tiltbot view needs a display: none found (DISPLAY and WAYLAND_DISPLAY are unset); "
            "run it on a desktop, over `ssh -X`, or under `xvfb-run -a tiltbot view ...`"
        )
    if "PYGLFW_LIBRARY_VARIANT" not in os.environ and "glfw" not in sys.modules:
        os.environ["PYGLFW_LIBRARY_VARIANT"] = "x11" if disp else "wayland"
    where = f"DISPLAY={disp}" if disp else f"WAYLAND_DISPLAY={wayland}"
    try:
        import glfw
        import mujoco.viewer  # noqa: F401  (hands GLFW's library to MuJoCo)
    except (ImportError, RuntimeError, OSError) as exc:
        raise BadInput(
            f"MuJoCo's viewer cannot be loaded ({_one_line(exc)}); reinstall glfw"
        ) from None
    errors: list[str] = ["GLFW gave no reason"]
    glfw.set_error_callback(lambda code, text: errors.append(_one_line(text)))
    if not glfw.init():
        raise BadInput(
            f"tiltbot view cannot open the display {where} ({errors[-1]}); check that "
            "variable, or run it under `xvfb-run -a tiltbot view ...`"
        )
    glfw.window_hint(glfw.VISIBLE, glfw.FALSE)
    window = glfw.create_window(64, 64, "tiltbot", None, None)
    glfw.default_window_hints()
    if not window:
        raise BadInput(
            f"tiltbot view cannot create an OpenGL window on {where} ({errors[-1]}); install "
            "Mesa's GLX (scripts/install-system-deps.sh) or run it under `xvfb-run -a`"
        )
    glfw.destroy_window(window)


def _one_line(msg) -> str:
    msg = msg.decode(errors="replace") if isinstance(msg, bytes) else msg
    return " ".join(str(msg).split())[:200]


@contextlib.contextmanager
def open_viewer(m, d, on_key, timeout: float = 60.0):
    """``mujoco.viewer.launch_passive`` (panels hidden) as a context: yields the handle and a
    list collecting the exceptions of the viewer's threads (none is printed); on leaving, the
    viewer is closed and its threads are joined. ``BadInput`` if it does not start.

    The start is awaited on an Event, not with ``Thread.join``: in Python 3.11 a join that
    Ctrl-C interrupts marks the still running thread as ended, and the viewer would outlive
    the interpreter's exit."""
    import mujoco.viewer

    failures, box, before, done = [], [], set(threading.enumerate()), threading.Event()
    old_hook, threading.excepthook = threading.excepthook, lambda a: failures.append(a.exc_value)

    def launch():
        try:
            box.append(mujoco.viewer.launch_passive(
                m, d, key_callback=on_key, show_left_ui=False, show_right_ui=False))  # fmt: skip
        finally:
            done.set()

    try:
        threading.Thread(target=launch, name="tiltbot-view-start", daemon=True).start()
        deadline = time.monotonic() + timeout
        while not done.wait(0.05) and not failures and time.monotonic() < deadline:
            pass
        if not box:
            why = _one_line(failures[0]) if failures else f"no window within {timeout:g} s"
            raise BadInput(f"MuJoCo's viewer did not start ({why}); run it on a desktop")
        yield box[0], failures
    finally:
        if not failures:  # interrupted while starting: let the window come up, then close it
            done.wait(timeout)
        if box:
            box[0].close()
        for t in set(threading.enumerate()) - before - {threading.current_thread()}:
            with contextlib.suppress(RuntimeError):  # a thread not started: nothing to wait for
                t.join(10.0)
        threading.excepthook = old_hook


@dataclasses.dataclass
class Controls:
    """The state the keys change: paused, speed (simulated s per wall s)."""

    paused: bool = False
    speed: float = 1.0


def on_key(key: int, src, ctl: Controls) -> None:
    """Apply one key (:data:`KEYS`) to ``src`` (:class:`Replay` or :class:`Live`) and ``ctl``."""
    if key == KEY_SPACE:
        ctl.paused = not ctl.paused
    elif key in (KEY_RIGHT, KEY_LEFT):
        ctl.paused = True
        src.step(1 if key == KEY_RIGHT else -1)
    elif key in (KEY_UP, KEY_DOWN):
        src.seek(1.0 if key == KEY_UP else -1.0)
    elif key == KEY_HOME:
        src.restart()
    elif key == KEY_END:
        src.seek(math.inf)
    elif key in (KEY_EQUAL, KEY_MINUS):
        f = 2.0 if key == KEY_EQUAL else 0.5
        ctl.speed = min(max(ctl.speed * f, SPEEDS[0]), SPEEDS[1])


def _texts(name: str, frame: Frame, src, ctl: Controls) -> list:
    """The viewer's overlays: the state top left, the keys bottom left."""
    state = "paused" if ctl.paused else ("at the end" if src.at_end else "playing")
    lines = [name, render.overlay_text(frame.t, frame.z)]
    if math.isfinite(frame.zmp):
        lines.append(f"ZMP x = {frame.zmp:+.4f} m")
    lines += [f"speed {ctl.speed:g}x, {state}"] + ([src.stop] if src.live and src.stop else [])
    keys = "Space pause   Right/Left step   Up/Down 1 s   Home restart   = - speed   Tab panels"
    font, grid = mujoco.mjtFontScale, mujoco.mjtGridPos
    return [
        (font.mjFONTSCALE_150, grid.mjGRID_TOPLEFT, "\n".join(lines), ""),
        (font.mjFONTSCALE_100, grid.mjGRID_BOTTOMLEFT, keys, ""),
    ]


def _loop(viewer, failures: list, src, name: str, args, keys: queue.SimpleQueue) -> tuple:
    """Show ``src`` until the window closes or ``--exit-after`` passes; returns the last
    :class:`Frame` and the viewport's (width, height) in pixels (None if never known)."""
    with deferred_signals(), viewer.lock():  # a signal must not leave it locked
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        viewer.cam.trackbodyid = src.m.body("foot_ref").id  # its subtree: the whole robot
        viewer.cam.azimuth, viewer.cam.elevation = 90.0, render.FOLLOW_ELEVATION
        viewer.cam.distance = render.FOLLOW_DISTANCE
    ctl = Controls(speed=args.speed)
    start = last = time.perf_counter()
    end_since, frame, size = None, src.show(), None
    while viewer.is_running():
        now = time.perf_counter()
        if args.exit_after is not None and now - start >= args.exit_after:
            break
        if failures:
            raise BadInput(f"MuJoCo's viewer failed ({_one_line(failures[0])})")
        while not keys.empty():
            on_key(keys.get(), src, ctl)
        if not ctl.paused and not src.at_end:
            src.advance((now - last) * ctl.speed)
        if src.at_end and not ctl.paused:
            end_since = now if end_since is None else end_since
            if not args.hold and now - end_since >= LOOP_PAUSE:
                src.restart()
                end_since = None
        else:
            end_since = None
        last, frame = now, src.show()
        with deferred_signals(), viewer.lock():
            viewer.user_scn.ngeom = 0
            render.add_markers(viewer.user_scn, frame.zmp, frame.bounds)
        viewer.set_texts(_texts(name, frame, src, ctl))
        viewer.sync()
        vp = viewer.viewport
        size = (vp.width, vp.height) if vp is not None else size
        time.sleep(max(0.0, 1.0 / FPS - (time.perf_counter() - now)))
    while not keys.empty():  # the keys pressed during the last frame count too
        on_key(keys.get(), src, ctl)
    return src.show(), size


def _save_screenshot(path: str, src, cam: mujoco.MjvCamera, frame: Frame, size) -> None:
    """The last frame rendered offscreen with the viewer's camera at its size (even sides)."""
    from PIL import Image

    w, h = size or (render.DEFAULT_WIDTH, render.DEFAULT_HEIGHT)
    w, h = max(2, min(w - w % 2, render.MAX_WIDTH)), max(2, min(h - h % 2, render.MAX_HEIGHT))
    text = render.overlay_text(frame.t, frame.z)
    try:
        with render.FrameRenderer(src.m, w, h, camera=cam) as fr:
            img = fr.render(src.d.qpos.copy(), frame.zmp, frame.bounds, text)
    except Exception as exc:  # any backend failure: no EGL, no context, bad driver
        raise BadInput(f"--screenshot: offscreen rendering failed ({_one_line(exc)})") from None
    with io.atomic_path(path) as tmp:
        Image.fromarray(img).save(tmp)


def main(args) -> int:
    """Run ``tiltbot view``; returns the exit status (module docstring)."""
    _check_screenshot(args.screenshot)
    src, name = _source(args)
    check_display()
    keys: queue.SimpleQueue = queue.SimpleQueue()
    with open_viewer(src.m, src.d, keys.put) as (viewer, failures):
        frame, size = _loop(viewer, failures, src, name, args, keys)
        cam = viewer.cam
    if args.screenshot:
        _save_screenshot(args.screenshot, src, cam, frame, size)
    print(f"{name}: closed at t = {frame.t:.3f} s")
    if src.live and src.diverged:
        err(src.diverged)
        return EXIT_DIVERGED
    return EXIT_OK

"""``tiltbot bench``: what the simulation costs, each figure beside a bare baseline of the same run.

    tiltbot bench            # a table
    tiltbot bench --json     # the same numbers as one JSON object on stdout
    tiltbot bench --quick    # shorter runs and fewer repeats (a smoke test, noisy numbers)

Sections (keys of the JSON object):

``closed_loop``
    The default stepover scenario with correction through :func:`tiltbot_mj.rollout.run`: the
    full loop (computed torque, ZMP filter, mode classification, measured ZMP, logging), timed
    by the rollout itself (``RolloutLog.sim_wall_s``). Beside it a bare loop of the same model
    and timestep from the same initial state: ``d.ctrl[:] = tau``; ``mj_step`` with the logged
    torques replayed, as many physics steps. ``ratio`` = closed-loop time per physics step /
    bare time per physics step (goal <= 3); ``realtime_factor`` = simulated time / loop wall
    time (goal >= 20); ``realtime_factor_end_to_end`` includes the rollout's set-up;
    ``loop_us_per_step`` (``loop_ratio``) the same loop with a controller that returns zeros
    (the loop's own cost; the robot falls early, so fewer steps).
``analytic``
    ``AnalyticModel.mass_matrix(q) + bias(q, qd)`` (M and N + G) in microseconds per call on
    random states, beside MuJoCo's cheapest sequence for the dense M and ``qfrc_bias``
    (``mj_kinematics, mj_comPos, mj_crb, mj_fullM, mj_comVel, mj_rne``), and
    ``mujoco_fwd_pos_vel_us`` (``mj_fwdPosition, mj_fwdVelocity, mj_fullM``: with collision
    detection and the constraint set-up a step needs) and ``mujoco_forward_us``
    (``mj_forward, mj_fullM``); absent module: ``{"available": false}``.
``hybrid``
    Real-time factor of the hybrid simulator (``engine="hybrid"``) on the same stepover.
``control``
    ``parts_us``: microseconds per call of the pieces of a control step (trajectory,
    ``Controller.step``, classification, ``mj_rnePostConstraint``, measured ZMP) on a robot
    standing and swaying; ``every``: the closed loop per physics step beside bare ``mj_step``
    when the controller runs every 1, 2, 5 or 10 physics steps.
``engines``
    Real-time factor of both engines on the same scenarios (the stepover run for 5 s), with the
    hybrid's integrator steps and events.
``render``
    Milliseconds per frame of :class:`tiltbot_mj.render.FrameRenderer` (markers and text)
    beside a bare ``mujoco.Renderer`` (``update_scene`` + ``render``) on the same poses;
    ``video_ms``: per frame of ``render.write_video`` (with the H.264 encoding).
``sweep``
    ``elapsed_s`` of the same sweep of 16 walks of 10 s on 1 and on 2 worker processes;
    ``speedup`` = elapsed(1) / elapsed(2) (goal >= 1.8 for 16 walks).
``targets``
    The speed targets, one row each with its ratio and verdicts (``target``, ``goal``): the
    hybrid engine and ``analyze`` over the whole walk against a bare replay of it, the analytic
    model against Pinocchio, the closed loop, the dm_control task's overhead against dm_control's
    walker, a sweep of full-length walks (:mod:`tiltbot_mj.studies.bench_targets`).

Every time is the best of several repeats (the least disturbed one). Other load on the machine
makes the numbers worse, never better; ``machine`` records the CPU count and versions.
"""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

from tiltbot_mj.studies.bench_report import finite, format_table, goal
from tiltbot_mj.studies.bench_targets import bare_replay, bench_targets
from tiltbot_mj.studies.bench_targets import best_pair as _best_pair

HELP = "measure simulation, control, rendering and sweep costs beside bare baselines"
GOALS = {
    "closed_loop_ratio_max": 3.0,
    "stepover_realtime_factor_min": 20.0,
    "sweep_speedup_min": 1.8,
}


class _ZeroTorque:
    """A controller that applies no torque: the rollout loop's own cost (MuJoCo, the mode
    classification, the measured ZMP, logging) without the control law's."""

    def __init__(self):
        import types

        self.last = types.SimpleNamespace(
            filter_active=False, saturated=False, bounds=np.full(2, np.nan)
        )
        self._tau = np.zeros(5)

    def step(self, t, data, z):
        return self._tau


def bench_closed_loop(model, quick: bool = False) -> dict:
    """Closed-loop stepover beside a bare ``mj_step`` loop (see the module docstring)."""
    from tiltbot_mj.sim import rollout, scenario

    overrides = ["control.correction=true"] + (["sim.duration=0.5"] if quick else [])
    sc = scenario.load("stepover", overrides)
    repeats = 2 if quick else 5
    log = rollout.run(model, sc)  # the torques the bare loop replays
    m, cdt, nstep = rollout.prepare_model(model, sc)
    steps = int(log.steps)
    rows = len(log.tau)
    bare = bare_replay(m, log, nstep)

    loop_walls, zero_runs = [], []

    def closed():
        loop_walls.append(rollout.run(model, sc).sim_wall_s)

    def zero():
        z = rollout.run(model, sc, controller=_ZeroTorque())
        zero_runs.append(z.sim_wall_s / max(z.steps, 1))

    t_end_to_end, t_bare = _best_pair(closed, bare, repeats)
    _best_pair(zero, None, repeats)
    t_loop = min(loop_walls)
    sim_time = float(log.t[-1]) if rows else 0.0
    per_closed = t_loop / max(steps, 1)
    per_bare = t_bare / max(steps, 1)
    return {
        "scenario": sc.name,
        "correction": sc.control.correction,
        "simulated_s": sim_time,
        "fell": bool(log.fell),
        "physics_steps": steps,
        "timestep": float(m.opt.timestep),
        "control_dt": cdt,
        "closed_us_per_step": per_closed * 1e6,
        "bare_us_per_step": per_bare * 1e6,
        "steps_per_s": 1.0 / per_closed,
        "bare_steps_per_s": 1.0 / per_bare,
        "ratio": per_closed / per_bare,
        "loop_us_per_step": min(zero_runs) * 1e6,
        "loop_ratio": min(zero_runs) / per_bare,
        "realtime_factor": sim_time / t_loop if t_loop else float("nan"),
        "realtime_factor_end_to_end": sim_time / t_end_to_end,
        "bare_realtime_factor": sim_time / t_bare if t_bare else float("nan"),
        "repeats": repeats,
    }


def bench_analytic(model, quick: bool = False) -> dict:
    """Analytic M + N + G per call beside MuJoCo's minimal sequence, microseconds."""
    if importlib.util.find_spec("tiltbot_mj.analytic") is None:
        return {"available": False}
    import mujoco

    from tiltbot_mj.model.analytic import AnalyticModel

    am = AnalyticModel.from_mjmodel(model)
    d = mujoco.MjData(model)
    calls = 500 if quick else 5000
    repeats = 2 if quick else 5
    rng = np.random.default_rng(0)
    qs = rng.uniform(-np.pi, np.pi, (calls, 8))
    qds = rng.uniform(-10, 10, (calls, 8))
    full, bias = np.zeros((8, 8)), np.zeros(8)

    def analytic():
        for q, qd in zip(qs, qds):
            am.mass_matrix(q)
            am.bias(q, qd)

    def mj():
        for q, qd in zip(qs, qds):
            d.qpos[:], d.qvel[:] = q, qd
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            mujoco.mj_crb(model, d)
            mujoco.mj_fullM(model, d, full)
            mujoco.mj_comVel(model, d)
            mujoco.mj_rne(model, d, 0, bias)

    # The two compute the same thing (a benchmark of different numbers would mean nothing).
    mj_q, mj_qd = qs[0], qds[0]
    d.qpos[:], d.qvel[:] = mj_q, mj_qd
    mujoco.mj_forward(model, d)
    mujoco.mj_fullM(model, d, full)
    agree = bool(
        np.allclose(am.mass_matrix(mj_q), full, atol=1e-10)
        and np.allclose(am.bias(mj_q, mj_qd), d.qfrc_bias, atol=1e-8)
    )

    def mj_fwd_pos_vel():
        for q, qd in zip(qs, qds):
            d.qpos[:], d.qvel[:] = q, qd
            mujoco.mj_fwdPosition(model, d)
            mujoco.mj_fwdVelocity(model, d)
            mujoco.mj_fullM(model, d, full)

    def mj_forward():
        for q, qd in zip(qs, qds):
            d.qpos[:], d.qvel[:] = q, qd
            mujoco.mj_forward(model, d)
            mujoco.mj_fullM(model, d, full)

    t_a, t_m = (t / calls * 1e6 for t in _best_pair(analytic, mj, repeats))
    t_pv, t_fw = (t / calls * 1e6 for t in _best_pair(mj_fwd_pos_vel, mj_forward, repeats))
    return {
        "available": True,
        "analytic_us": t_a,
        "mujoco_us": t_m,
        "ratio": t_a / t_m,
        "mujoco_fwd_pos_vel_us": t_pv,
        "mujoco_forward_us": t_fw,
        "calls": calls,
        "agree": agree,
        "pinocchio": _beside_pinocchio(model, am, analytic, qs, qds, repeats),
    }


def _beside_pinocchio(model, am, analytic, qs, qds, repeats: int) -> dict:
    """``analytic()`` (M + N + G on the states ``qs``, ``qds``) beside Pinocchio's ``crba`` +
    ``rnea`` (qdd = 0) on the same robot and states, microseconds per call;
    ``{"available": false}`` without Pinocchio (the ``bench`` extra)."""
    from tiltbot_mj.model import pinocchio as pinmodel

    if not pinmodel.available():
        return {"available": False, "error": 'Pinocchio missing: pip install "tiltbot_mj[bench]"'}
    import pinocchio as pin

    pm, pd = pinmodel.from_mjmodel(model)
    zero = np.zeros(8)

    def pinocchio():
        for q, qd in zip(qs, qds):
            pin.crba(pm, pd, q)
            pin.rnea(pm, pd, q, qd, zero)

    M = pin.crba(pm, pd, qs[0])
    M = np.triu(M) + np.triu(M, 1).T
    agree = bool(
        np.allclose(am.mass_matrix(qs[0]), M, atol=1e-12)
        and np.allclose(am.bias(qs[0], qds[0]), pin.rnea(pm, pd, qs[0], qds[0], zero), atol=1e-10)
    )
    t_a, t_p = (t / len(qs) * 1e6 for t in _best_pair(analytic, pinocchio, repeats))
    return {
        "available": True,
        "analytic_us": t_a,
        "pinocchio_us": t_p,
        "ratio": t_a / t_p,
        "version": pin.__version__,
        "agree": agree,
    }


def bench_hybrid(model, quick: bool = False) -> dict:
    """Real-time factor of the hybrid simulator on the stepover."""
    from tiltbot_mj.sim import rollout, scenario

    sc = scenario.load("stepover", ["sim.duration=0.2"] if quick else [])
    t0 = time.perf_counter()
    error = ""
    try:
        log = rollout.run(model, sc, engine="hybrid")
    except rollout.SimulationDiverged as exc:
        log, error = exc.log, str(exc)
    wall = time.perf_counter() - t0
    sim_time = float(log.t[-1]) if len(log.t) else 0.0
    return {
        "available": True,
        "simulated_s": sim_time,
        "wall_s": wall,
        "realtime_factor": sim_time / wall if wall else float("nan"),
        "fell": bool(log.fell),
        "events": len(log.events),
        "error": error,
    }


SWAY_OFFSET = np.array([0.0, 0.2, -0.4, 0.2, 0.0])  # rad: the standing pose of ``control``
SWAY_AMPLITUDE = np.array([0.0, 0.0, 0.08, 0.0, 0.0])  # rad: its hip sway (filter active at times)
CONTROL_EVERY = (1, 2, 5, 10)  # physics steps per control step in ``control``


def bench_control(model, quick: bool = False) -> dict:
    """The pieces of one control step (us per call) on a robot standing on the reference foot
    and swaying, and the closed loop (:func:`tiltbot_mj.sim.rollout.closed_loop`) per physics
    step beside a bare ``mj_step`` loop when the controller runs every 1, 2, 5 or 10 physics
    steps (torque held in between)."""
    import mujoco

    from tiltbot_mj.contact.classifier import ContactClassifier
    from tiltbot_mj.contact.zmp import ZmpMeter
    from tiltbot_mj.control.controller import Controller
    from tiltbot_mj.control.trajectories import CosineTrajectory
    from tiltbot_mj.sim import rollout

    calls, steps, repeats = (200, 1000, 1) if quick else (5000, 20000, 3)
    d = mujoco.MjData(model)

    def start():
        mujoco.mj_resetData(model, d)
        d.qpos[3:] = SWAY_OFFSET + SWAY_AMPLITUDE
        d.qpos[1] = -2.5e-4  # about the static sink of the soft contact
        mujoco.mj_forward(model, d)

    start()
    mujoco.mj_step(model, d, 200)
    traj = CosineTrajectory(SWAY_OFFSET, SWAY_AMPLITUDE, 2.0, 0.0)
    ctrl, cls = Controller(model, traj), ContactClassifier(model)
    meter, state = ZmpMeter(model, cls), cls.classify(d)
    items = {
        "trajectory": lambda: traj(0.3),
        "controller_step": lambda: ctrl.step(0.3, d, 2),
        "classify": lambda: cls.classify(d),
        "rne_post_constraint": lambda: mujoco.mj_rnePostConstraint(model, d),
        "zmp_measure": lambda: meter.measure(d, state),
    }
    parts = {
        name: _best_pair(lambda fn=fn: [fn() for _ in range(calls)], None, repeats)[0] / calls * 1e6
        for name, fn in items.items()
    }
    per_bare = (
        _best_pair(lambda: (start(), mujoco.mj_step(model, d, steps)), None, repeats)[0] / steps
    )
    every = {}
    for n in CONTROL_EVERY:
        runs = []

        def closed(n=n):
            start()
            c = Controller(
                model, CosineTrajectory(SWAY_OFFSET, SWAY_AMPLITUDE, 2.0, 0.0, t_start=0.1)
            )
            log = rollout.closed_loop(
                model,
                d,
                c,
                np.arange(steps // n) * n * model.opt.timestep,
                nstep=n,
                forward_last=False,
            ).log
            runs.append((log.sim_wall_s / max(log.steps, 1), float(log.filter_active.mean())))

        _best_pair(closed, None, repeats)
        per, active = min(runs)
        every[str(n)] = {"us_per_step": per * 1e6, "ratio": per / per_bare, "filter_active": active}
    return {
        "parts_us": parts,
        "bare_us_per_step": per_bare * 1e6,
        "every": every,
        "physics_steps": steps,
        "timestep": float(model.opt.timestep),
        "repeats": repeats,
    }


ENGINE_SCENARIOS = ("drop_edge", "tilt_push", "stand", "stepover", "walk")
ENGINE_DURATIONS = {"stepover": 5.0}  # s: a 5 s stepover faster than real time


def bench_engines(model, quick: bool = False) -> dict:
    """Real-time factor (simulated time / wall time, the rollout's set-up included) of both
    engines on the same scenarios (``ENGINE_SCENARIOS``), with the hybrid's integrator steps
    and events and how each run ended."""
    from tiltbot_mj.sim import rollout, scenario

    names = ("drop_edge",) if quick else ENGINE_SCENARIOS
    out = {}
    for name in names:
        dur = 0.1 if quick else ENGINE_DURATIONS.get(name)
        sc = scenario.load(name, [] if dur is None else [f"sim.duration={dur}"])
        row = {"duration_s": float(sc.sim.duration)}
        for engine in ("hybrid", "mujoco"):
            t0 = time.perf_counter()
            try:
                log, error = rollout.run(model, sc, engine=engine), ""
            except rollout.SimulationDiverged as exc:
                log, error = exc.log, str(exc)
            wall = time.perf_counter() - t0
            sim_time = float(log.t[-1]) if len(log.t) else 0.0
            row[engine] = {
                "simulated_s": sim_time,
                "wall_s": wall,
                "realtime_factor": sim_time / wall if wall else float("nan"),
                "steps": int(log.steps),
                "events": len(log.events or []),
                "fell": bool(log.fell),
                "z_end": int(log.z[-1]) if len(log.z) else None,
                "error": error,
            }
        out[name] = row
    return out


def bench_render(model, quick: bool = False, width: int = 640, height: int = 480) -> dict:
    """Per-frame cost of FrameRenderer beside a bare mujoco.Renderer on the same poses, ms."""
    import mujoco

    from tiltbot_mj.sim import render, rollout, scenario

    sc = scenario.load("stepover", ["sim.duration=0.5"] if quick else [])
    log = rollout.run(model, sc)
    rows = render.frame_rows(log.t, 30)
    repeats = 2 if quick else 3
    if quick:  # a few small frames: software OpenGL takes tens of ms per frame
        rows, width, height = rows[:6], 320, 240
    try:
        bare_r = mujoco.Renderer(model, height, width)
        # The model's camera for both, so the ratio is the cost of markers and text alone.
        fr = render.FrameRenderer(model, width, height, camera=render.CAMERA)
    except Exception as exc:  # no OpenGL backend here: report it, do not fail the bench
        return {
            "available": False,
            "error": " ".join(str(exc).split())[:200],
            "backend": render.backend(),
        }
    d = mujoco.MjData(model)

    def bare():
        for k in rows:
            d.qpos[:] = log.q[k]
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            mujoco.mj_camlight(model, d)
            bare_r.update_scene(d, render.CAMERA)
            bare_r.render()

    def full():
        for k in rows:
            fr.render(
                log.q[k],
                float(log.zmp[k]),
                tuple(log.zmp_bounds[k]),
                text=f"t = {log.t[k]:.2f} s  z = {int(log.z[k])}",
            )

    try:
        bare()  # warm-up of both (first frames compile shaders)
        full()
        t_b, t_f = (t / max(len(rows), 1) * 1e3 for t in _best_pair(bare, full, repeats))
    finally:
        bare_r.close()
        fr.close()
    out = {
        "available": True,
        "backend": render.backend(),
        "frames": int(len(rows)),
        "width": width,
        "height": height,
        "frame_ms": t_f,
        "bare_ms": t_b,
        "ratio": t_f / t_b,
    }
    out.update(_bench_video(model, log, width, height, repeats, t_b))
    return out


def _bench_video(model, log, width: int, height: int, repeats: int, bare_ms: float) -> dict:
    """``video_ms``: per frame of :func:`tiltbot_mj.sim.render.write_video` (markers, overlay
    and H.264 encoding) of the whole log at 30 fps, and ``video_ratio`` to the bare frame;
    ``video_error`` instead when the video cannot be written here."""
    from tiltbot_mj.sim import render

    frames = len(render.frame_rows(log.t, 30))
    with tempfile.TemporaryDirectory() as tmp:
        try:
            t_v = (
                _best_pair(
                    lambda: render.write_video(
                        model, log, os.path.join(tmp, "v.mp4"), fps=30, width=width, height=height
                    ),
                    None,
                    repeats,
                )[0]
                / max(frames, 1)
                * 1e3
            )
        except Exception as exc:  # no ffmpeg or no OpenGL: report it, do not fail the bench
            return {"video_error": " ".join(str(exc).split())[:200]}
    return {"video_frames": frames, "video_ms": t_v, "video_ratio": t_v / bare_ms}


def bench_sweep(quick: bool = False) -> dict:
    """The same sweep of 16 walks of 10 s on 1 and 2 workers: elapsed_s of the jobs phase."""
    from tiltbot_mj.studies import sweep

    n = 4 if quick else 16
    params = [sweep.parse_param(f"control.kp=300:600:{n}")]
    # long enough (about 0.2 s of wall time per job) that the jobs, not the process pool's
    # messages, are what is measured
    overrides = ["sim.duration=0.3"] if quick else ["sim.duration=10.0"]
    repeats = 1 if quick else 3
    out = {
        "elapsed_s_1": float("inf"),
        "elapsed_s_2": float("inf"),
        "all_elapsed_s_1": [],
        "all_elapsed_s_2": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repeats):  # alternately, so that load on the machine hits both alike
            for w in (1, 2):
                res = sweep.run_sweep(
                    "walk", params, os.path.join(tmp, f"w{w}-{rep}"), overrides=overrides, workers=w
                )
                out[f"elapsed_s_{w}"] = min(out[f"elapsed_s_{w}"], res.elapsed_s)
                out[f"all_elapsed_s_{w}"].append(res.elapsed_s)
    out.update(
        {
            "jobs": n,
            "scenario": "walk",
            "overrides": overrides,
            "repeats": repeats,
            "speedup": out["elapsed_s_1"] / out["elapsed_s_2"],
            "cpus": os.cpu_count(),
        }
    )
    return out


def run_all(quick: bool = False, env_row=None) -> dict:
    """Every section; a section that raises is reported as ``{"error": ...}``; ``env_row``:
    see :func:`tiltbot_mj.studies.bench_targets.bench_targets`."""
    import mujoco

    from tiltbot_mj.model.mjcf import load_model

    model = load_model()
    result = {
        "machine": {
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "quick": quick,
        }
    }
    sections = (
        ("closed_loop", lambda: bench_closed_loop(model, quick)),
        ("analytic", lambda: bench_analytic(model, quick)),
        ("hybrid", lambda: bench_hybrid(model, quick)),
        ("control", lambda: bench_control(model, quick)),
        ("engines", lambda: bench_engines(model, quick)),
        ("render", lambda: bench_render(model, quick)),
        ("sweep", lambda: bench_sweep(quick)),
    )
    for name, fn in sections:
        try:
            result[name] = fn()
        except Exception as exc:  # keep the other measurements
            result[name] = {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
    result["targets"] = bench_targets(model, result, quick, env_row)
    cl, sw = result["closed_loop"], result["sweep"]
    result["goals"] = {
        "closed_loop_ratio": goal(cl.get("ratio"), GOALS["closed_loop_ratio_max"], "max"),
        "stepover_realtime_factor": goal(
            cl.get("realtime_factor"), GOALS["stepover_realtime_factor_min"], "min"
        ),
        "sweep_speedup": goal(sw.get("speedup"), GOALS["sweep_speedup_min"], "min"),
    }
    return result


# ----------------------------------------------------------------------------- command line


def add_arguments(p) -> None:
    """Options of ``tiltbot bench``."""
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--quick",
        action="store_true",
        help="short runs, few repeats (seconds; for smoke tests, numbers are noisy)",
    )


def main(args, env_row=None) -> int:
    """Run ``tiltbot bench``; prints the table or the JSON object; returns 0."""
    r = run_all(quick=args.quick, env_row=env_row)
    if args.json:
        print(json.dumps(finite(r), indent=2, allow_nan=False))
    else:
        print(format_table(r))
    sys.stdout.flush()
    return 0

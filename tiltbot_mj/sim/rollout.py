"""Closed-loop rollouts of a scenario: the MuJoCo loop, and the hand-off to the hybrid engine.

MuJoCo loop, per control step k (time t_k = k * control_dt)::

    mj_step1                       positions, velocities, M, qfrc_bias at t_k
    tau = ctrl.step(t_k, d, z)     z: the mode classified at the previous step (None: double support)
    d.ctrl[:] = tau ; mj_step2     forward dynamics at t_k (contacts, forces), then integrate
    mj_rnePostConstraint           cfrc_ext of the forces at t_k (for the measured ZMP)
    classify, measure ZMP          mode z_k and zmp_k of the state at t_k under tau_k
    (nstep - 1) x mj_step          only when control_dt > timestep, ctrl held

For a plain ``Controller`` (and no ``watch`` or ``probes``), a row up to its classification
(``mj_step1`` to ``mj_rnePostConstraint``, with the log's state, torque and filter flags and
the divergence test) is one compiled call, :func:`tiltbot_mj.sim._kernels.control_row`, which
calls MuJoCo's C functions itself (:mod:`tiltbot_mj._mjlib`): the same calls in the same order,
so the same log bit for bit. The classification and the ZMP stay in Python, as they read
MuJoCo's contacts, whose arrays move with every step.

``mj_step2`` integrates ``qpos``/``qvel`` but leaves the kinematics and contact data of t_k in
``d``; therefore row k of the log holds one consistent instant: (t_k, q_k, qd_k, tau_k, z_k,
zmp_k). The last row (t = duration) is computed with ``mj_forward`` and not integrated.

:func:`closed_loop` is this loop, the only one of the package: :func:`run` gives it the
scenario's start and rows; the studies (``validate``, ``analyze``, ``bench``) give it their own
start, rows, per-row probes or a ``watch`` that ends it early.

Ends of a run:
- a fall (a link's capsule, a knee's or the hip's disc or a foot's top face on the floor,
  ``ContactState.ground_contact``, the shapes of the hybrid engine's fall events,
  ``tiltbot_mj.model.FallGeometry``) ends the run at that row, ``fell``, ``fall_time``; no error;
- divergence ends it with ``incomplete=True`` and ``error`` naming the time and the mode: a
  MuJoCo warning (bad qacc/qpos/qvel; MuJoCo resets the state after these, so they are checked
  every step), a non-finite state or torque, or a speed ``|qd|`` (Euclidean norm) above
  ``MAX_SPEED`` (an assumption: no motion of this 1 kg robot is physical beyond it). Rows
  before it are kept.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
import typing

import mujoco
import numpy as np

from tiltbot_mj import hybrid
from tiltbot_mj._compile import preload
from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.contact.zmp import ZmpMeter
from tiltbot_mj.control._kernels import OUT_SIZE
from tiltbot_mj.control.controller import compiled_call, compiled_done, compiled_mode
from tiltbot_mj.model.mjcf import EDGE_SITES, check_model, set_contact
from tiltbot_mj.sim import _kernels
from tiltbot_mj.sim.log import RolloutLog, from_hybrid
from tiltbot_mj.sim.scenario import Scenario
from tiltbot_mj.sim.timing import resolve_timing

ENGINES = ("mujoco", "hybrid")
MAX_SPEED = 1e3  # |qd| in m/s or rad/s above which the run counts as diverged
_MAX_SPEED2 = MAX_SPEED**2
# MuJoCo's contact is soft: a sole exactly at z = 0 carries no force until it sinks in. A
# "standing" start (place = "ref_flat", clearance 0) is therefore sunk by this much, about the
# static penetration of the default contact (6e-6 m measured), so the first row is already in
# stable contact. An assumption of the MuJoCo engine only; the hybrid engine gets eta = 0.
STAND_SINK = 1e-5
_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
_WATCHED = np.array([int(w) for w in _WARNINGS], np.int64)
_WARNING_TEXT = {
    mujoco.mjtWarning.mjWARN_BADQACC: "bad qacc (unstable accelerations)",
    mujoco.mjtWarning.mjWARN_BADQPOS: "bad qpos",
    mujoco.mjtWarning.mjWARN_BADQVEL: "bad qvel",
    mujoco.mjtWarning.mjWARN_BADCTRL: "bad ctrl",
}


class SimulationDiverged(RuntimeError):
    """The rollout stopped on a divergence; ``log`` holds the rows up to it."""

    def __init__(self, message: str, log: RolloutLog):
        super().__init__(message)
        self.log = log


def prepare_model(model: mujoco.MjModel, scenario: Scenario) -> tuple[mujoco.MjModel, float, int]:
    """A copy of ``model`` with the scenario's timestep and contact settings (``sim.timestep``,
    ``sim.contact_timeconst``, ``sim.contact_dampratio``, ``sim.mu``: :func:`set_contact`);
    returns ``(model, control_dt, nstep)``. ValueError for bad timing."""
    check_model(model)
    ts, cdt, nstep = resolve_timing(scenario, model.opt.timestep)
    s = scenario.sim
    m = set_contact(
        model, timestep=ts, timeconst=s.contact_timeconst, dampratio=s.contact_dampratio, mu=s.mu
    )
    return m, cdt, nstep


def initial_state(
    model: mujoco.MjModel, scenario: Scenario, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Initial ``(q0, qd0)``, each (8,), from ``[initial]`` and the seed.

    Noise: ``beta += noise * N(0, 1)`` and ``beta_dot += noise_qd * N(0, 1)`` (five draws each,
    always drawn so the stream does not depend on the settings) from
    ``numpy.random.default_rng(seed)``; then the placement (module ``scenario``) is applied
    (``ref_flat``: the reference foot flat at height ``clearance``, raised further if the other
    foot would start below the ground).
    ``lowest_edge`` uses the four sole edge sites only (assumption: the feet are the lowest
    points of the robot, true unless a link hangs below a foot).
    """
    ini = scenario.initial
    q = np.array(ini.q0, dtype=float)
    qd = np.array(ini.qd0, dtype=float)
    rng = np.random.default_rng(seed)
    dq, dqd = rng.standard_normal(5), rng.standard_normal(5)
    q[3:] += ini.noise * dq
    qd[3:] += ini.noise_qd * dqd
    if ini.place == "ref_flat":
        q[2] = 0.0
        q[1] = ini.clearance
        # The other foot must not start below the ground (noise on beta can put it there):
        # if it would, the whole robot is raised until its lowest edge is on the ground.
        low = _lowest_edge(model, q)
        if low < 0.0:
            q[1] -= low
    elif ini.place == "lowest_edge":
        q[1] += ini.clearance - _lowest_edge(model, q)
    return q, qd


def _lowest_edge(model: mujoco.MjModel, q) -> float:
    """World z (m) of the lowest of the four sole edge sites at ``q`` (8,)."""
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    return float(min(d.site(n).xpos[2] for n in EDGE_SITES))


def make_controller(model: mujoco.MjModel, scenario: Scenario):
    """The scenario's ``tiltbot_mj.control.Controller``."""
    from tiltbot_mj.control.controller import (
        Controller,  # imported late: the module may still be missing
    )

    return Controller(model, scenario.trajectory_obj(), **scenario.controller_kwargs())


def run(
    model: mujoco.MjModel,
    scenario: Scenario,
    engine: str = "mujoco",
    seed: int = 0,
    progress: typing.Callable[[int, int], None] | None = None,
    controller=None,
) -> RolloutLog:
    """Simulate ``scenario`` in closed loop and return the log.

    Args:
      model: a compiled tiltbot model (not modified; a copy gets the scenario's timestep).
      scenario: the checked scenario.
      engine: ``"mujoco"`` or ``"hybrid"`` (:mod:`tiltbot_mj.hybrid`).
      seed: seed of the initial perturbation (``[initial] noise``).
      progress: called as ``progress(rows_done, rows_total)`` about a hundred times.
      controller: a controller with ``step(t, data, z) -> tau (5,)`` and ``last``; default: the
        scenario's ``tiltbot_mj.control.Controller``.

    Returns:
      :class:`RolloutLog` with one row per control step (N = duration / control_dt + 1 rows
      unless the robot fell or the run diverged).

    Raises:
      ValueError: unknown engine, hybrid engine missing, bad timing.
      SimulationDiverged: with ``.log`` (incomplete) when the simulation diverged.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise TypeError(f"seed must be an integer, got {seed!r}")
    m, cdt, nstep = prepare_model(model, scenario)
    # A diverging run is detected and reported below (SimulationDiverged); numpy's overflow
    # warnings and MuJoCo's printed warning (plus its MUJOCO_LOG.TXT in the working directory)
    # would only add stray lines to stderr and a stray file, so both are silenced here.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"), _quiet_mujoco_warnings():
        if engine == "hybrid":
            return _run_hybrid(m, scenario, seed, controller)
        return _run_mujoco(m, scenario, cdt, nstep, seed, progress, controller)


def _swallow_warning(text: str) -> None:
    """MuJoCo warning handler of a rollout: the loop reads ``d.warning`` counters instead."""


@contextlib.contextmanager
def _quiet_mujoco_warnings():
    """Route MuJoCo's warnings to :func:`_swallow_warning` for the duration of a rollout.

    MuJoCo's handler is process-global; the previous one is restored afterwards (if two
    threads overlap, the handler may stay installed, which only keeps warnings quiet).
    """
    old = mujoco.get_mju_user_warning()
    if old is _swallow_warning:
        yield
        return
    mujoco.set_mju_user_warning(_swallow_warning)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(old)


def _run_hybrid(m, scenario, seed, controller, **options) -> RolloutLog:
    """The scenario in the hybrid engine: the resolved start (placement and noise applied),
    ``sim.duration``, the control period of :func:`resolve_timing`, the model's friction
    coefficient and ``sim.friction`` (``"coulomb"``: sliding contacts, ``"stick"``:
    ``slip=False``); ``options`` go to :class:`tiltbot_mj.hybrid.HybridSimulator`."""
    q0, qd0 = initial_state(m, scenario, seed)
    _, cdt, _ = resolve_timing(scenario, m.opt.timestep)
    ctrl = controller if controller is not None else make_controller(m, scenario)
    options.setdefault("mu", hybrid.friction_of(m))
    options.setdefault("slip", scenario.sim.friction == "coulomb")
    traj = hybrid.simulate(
        hybrid.analytic_model(m), q0, qd0, ctrl, scenario.sim.duration, control_dt=cdt, **options
    )
    log = from_hybrid(traj)
    if log.incomplete:
        raise SimulationDiverged(log.error or "hybrid simulation failed", log)
    return log


def _mode_text(z) -> str:
    return "double support" if z is None or z == DOUBLE_SUPPORT else f"z = {int(z)}"


def _run_mujoco(m, scenario, cdt, nstep, seed, progress, controller) -> RolloutLog:
    d = mujoco.MjData(m)
    q0, qd0 = initial_state(m, scenario, seed)
    if scenario.initial.place == "ref_flat" and scenario.initial.clearance == 0.0:
        q0[1] -= STAND_SINK
    d.qpos[:] = q0
    d.qvel[:] = qd0
    ctrl = controller if controller is not None else make_controller(m, scenario)
    n_rows = int(round(scenario.sim.duration / cdt)) + 1
    log = closed_loop(m, d, ctrl, np.arange(n_rows) * cdt, nstep=nstep, progress=progress).log
    if log.error:
        raise SimulationDiverged(log.error, log)
    return log


_FROM_STATE = object()  # closed_loop's z0 default: classify the starting state


@dataclasses.dataclass
class LoopRun:
    """What :func:`closed_loop` returns.

    Attributes:
      log: the rows run (``fell``, ``incomplete`` and ``error`` as in :func:`run`; a
        divergence is reported here, not raised).
      probes: ``{name: (rows, ...) array}``, one value per logged row (``probes`` argument).
      z: the mode classified at the last row run (the controller's ``z`` of a next row).
      stopped: ``watch`` ended the loop (at row ``len(log.t)``, which was not controlled).
    """

    log: RolloutLog
    probes: dict
    z: typing.Any
    stopped: bool = False


def closed_loop(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    ctrl,
    t: np.ndarray,
    *,
    nstep: int = 1,
    z0=_FROM_STATE,
    forward_last: bool = True,
    classifier=None,
    watch: typing.Callable | None = None,
    probes: dict | None = None,
    progress: typing.Callable[[int, int], None] | None = None,
) -> LoopRun:
    """The MuJoCo closed loop (module docstring) from the state in ``d`` over the rows ``t``.

    Args:
      m, d: the model (its timestep is the physics step) and the data holding the start
        (``qpos``, ``qvel``); ``d`` is advanced in place.
      ctrl: controller with ``step(t, data, z) -> tau (5,)`` and ``last`` (``filter_active``,
        ``bounds``, ``saturated``).
      t: (N,) row times, s, ``nstep`` physics steps apart (``d.time`` is set to each).
      nstep: physics steps per row (the torque is held over the ``nstep - 1`` extra ones).
      z0: the controller's mode for the first row; default: ``mj_forward`` and the mode of
        the starting state.
      forward_last: the last row is computed with ``mj_forward`` and not integrated (a log
        ending at ``t[-1]``); ``False`` integrates every row (``d`` ends one row after it).
      classifier: a ``ContactClassifier`` of ``m`` (default: a new one).
      watch: ``watch(k, t_k, d) -> bool`` after ``mj_step1`` of row k; True ends the loop
        before row k is controlled or logged.
      probes: ``{name: (shape, fn)}``; ``fn(d)`` after ``mj_step1`` of each row (state and
        kinematics at t_k) gives that row's value of shape ``shape``.
      progress: ``progress(rows_done, rows_total)`` about a hundred times.

    Returns:
      :class:`LoopRun`. A fall ends the rows at the fall's row; a divergence before the
      diverged row (``log.incomplete``).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"), _quiet_mujoco_warnings():
        return _closed_loop(
            m,
            d,
            ctrl,
            np.asarray(t, dtype=float),
            nstep,
            z0,
            forward_last,
            ContactClassifier(m) if classifier is None else classifier,
            watch,
            probes or {},
            progress,
        )


def _closed_loop(
    m, d, ctrl, t, nstep, z0, forward_last, classifier, watch, probes, progress
) -> LoopRun:
    """:func:`closed_loop` with its arguments resolved."""
    measure = ZmpMeter(m, classifier).measure
    nan = np.nan
    n_rows = len(t)
    q, qd, tau, z, zmp, filt, bounds, sat = rows_out = _row_buffers(n_rows)
    probe_fns = [(np.zeros((n_rows,) + tuple(shape)), fn) for shape, fn in probes.values()]

    if z0 is _FROM_STATE:  # mode of the initial state, for the controller's first call
        mujoco.mj_forward(m, d)
        z0 = classifier.classify(d).z
    z_prev = z0
    for w in _WARNINGS:
        d.warning[w].number = 0
    step1, step2, step = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_step
    post, forward = mujoco.mj_rnePostConstraint, mujoco.mj_forward
    classify = classifier.classify
    warn = [d.warning[w] for w in _WARNINGS]
    warnings = d.warning.number  # MuJoCo's warning counters (a view of mjData)
    state_ok = _state_check(warnings)  # no warning, |qd|^2 < max_speed2 and q, tau finite
    max_speed2 = MAX_SPEED**2
    ctrl_step = ctrl.step
    qpos, qvel, dctrl = d.qpos, d.qvel, d.ctrl
    every = max(1, n_rows // 100)
    fell, fall_time, error, stopped = False, float("nan"), "", False
    rows, steps = n_rows, 0
    # a plain Controller and no callbacks between MuJoCo's steps: the row up to the
    # classification is one compiled call (_CompiledRow)
    fast = (
        None if (watch is not None or probe_fns) else _CompiledRow.of(m, d, ctrl, z_prev, rows_out)
    )
    wall0 = time.perf_counter()
    for k in range(n_rows):
        tk = t[k]
        d.time = tk
        last = forward_last and k == n_rows - 1
        if fast is not None:
            ok = fast(k, tk, z_prev, last)
        else:
            step1(m, d)
            if watch is not None and watch(k, tk, d):
                rows, stopped = k, True
                break
            q[k] = qpos
            qd[k] = qvel
            for arr, fn in probe_fns:
                arr[k] = fn(d)
            u = ctrl_step(tk, d, z_prev)
            if type(u) is not np.ndarray:  # a controller may return any (5,) sequence
                u = np.asarray(u, dtype=float)
            tau[k] = u
            dctrl[:] = u
            (forward if last else step2)(m, d)
            post(m, d)
        steps += not last
        cs = classify(d)
        zk = cs.z
        z[k] = DOUBLE_SUPPORT if zk is None else zk
        p = measure(d, cs)
        zmp[k] = nan if p is None else p
        if fast is None:
            info = ctrl.last
            filt[k] = info.filter_active
            bounds[k] = info.bounds
            sat[k] = info.saturated
            ok = state_ok(qpos, qvel, u, max_speed2, warnings, _WATCHED)
        if not ok:
            rows = k  # row k is not trustworthy
            error = (
                f"simulation diverged at t = {tk:.4f} s in mode {_mode_text(z_prev)} "
                f"({_divergence(warn, qpos, qvel, tau[k])}); lower sim.timestep or the control gains"
            )
            break
        z_prev = zk
        if cs.ground_contact:
            fell, fall_time = True, float(tk)
            rows = k + 1
            break
        if nstep > 1 and not last:
            for _ in range(nstep - 1):
                step(m, d)
            steps += nstep - 1
        if progress is not None and k % every == 0:
            progress(k + 1, n_rows)
    wall = time.perf_counter() - wall0
    if fast is not None:
        fast.done()
    if progress is not None:
        progress(rows, n_rows)

    log = _rows_log(t, rows_out, rows, fell, fall_time, error, steps, wall)
    return LoopRun(
        log, {name: arr[:rows] for name, (arr, _) in zip(probes, probe_fns)}, z_prev, stopped
    )


class _CompiledRow:
    """Row k of the loop up to its classification as one compiled call,
    :func:`tiltbot_mj.sim._kernels.control_row` (``mj_step1``, the log's state, the controller,
    ``mj_step2`` or ``mj_forward``, ``mj_rnePostConstraint``, the filter's flags, the divergence
    test), for a plain ``Controller``: the same calls in the same order as the Python row, so
    the same log bit for bit (the tests compare them). :meth:`done` leaves the controller as
    its ``step`` calls would (``last``, saturation count, held foot). The controller's settings
    and trajectory are read as they are when the loop starts (``Controller.step`` would repack
    them if they changed during the loop, e.g. from a ``progress`` callback)."""

    @classmethod
    def of(cls, m, d, ctrl, z, rows_out):
        """The compiled row of ``ctrl`` on ``d``, or None where it does not apply (another
        controller; see ``control.controller.compiled_call``)."""
        got = compiled_call(ctrl, z, data=d)
        return None if got is None else cls(m, d, got, rows_out)

    def __init__(self, m, d, got, rows_out):
        k = _kernels
        self.ctrl, _, _, _, _, (mptr, dptr, M, cfg, traj, tbuf, views) = got
        q, qd, tau, _, _, filt, bounds, sat = rows_out
        warnings = d.warning.number  # (a strided view: int32 at a stride of 2)
        assert warnings.strides == (8,) and warnings.dtype == np.int32
        self.out, self.info, self.sat, self.d = np.empty(OUT_SIZE), np.zeros(1), sat, d
        arrays = {
            k.A_MASS: M, k.A_CFG: cfg, k.A_TRAJ: traj, k.A_TBUF: tbuf, k.A_BIAS: views[0],
            k.A_QPOS: views[1], k.A_QVEL: views[2], k.A_XANCHOR: views[3], k.A_SITE: views[4],
            k.A_SUBTREE: views[5], k.A_Q: q, k.A_QD: qd, k.A_TAU: tau, k.A_FILT: filt,
            k.A_BOUNDS: bounds, k.A_SAT: sat, k.A_CTRL: d.ctrl, k.A_WARN: warnings,
            k.A_WATCHED: _WATCHED, k.A_OUT: self.out,
        }  # fmt: skip
        for i, a in arrays.items():
            assert a.flags.c_contiguous or i == k.A_WARN, i  # (views by address)
        self.keep = arrays  # alive while the kernel reads them by address
        adr = np.zeros(k.N_ADR, np.int64)
        adr[k.A_LOOP_M], adr[k.A_CTRL_M], adr[k.A_DATA] = m._address, mptr, dptr
        for i, a in arrays.items():
            adr[i] = a.ctypes.data
        dims = np.zeros(k.N_DIMS, np.int64)
        dims[k.D_NQ], dims[k.D_NV], dims[k.D_NU], dims[k.D_ROWS] = m.nq, m.nv, m.nu, len(q)
        dims[k.D_NJNT], dims[k.D_NSITE], dims[k.D_NBODY] = m.njnt, m.nsite, m.nbody
        dims[k.D_NCFG], dims[k.D_NTRAJ] = len(cfg), len(traj)
        dims[k.D_NWARN], dims[k.D_NWATCHED] = len(warnings), len(_WATCHED)
        self.adr, self.dims = adr, dims
        self.n_sat, self.used, self.t, self.z = 0, 0, None, None
        # compiled (or loaded from the cache) before the loop's clock starts
        preload(k.control_row, 0, 0.0, 0, 0, 0, False, 1.0, adr, dims, self.info)

    def __call__(self, k, tk, z, last) -> bool:
        """Row k at ``tk`` with the controller in mode ``z``; True if the state test passed."""
        kind, foot, stable = compiled_mode(self.ctrl, z)
        self.used = _kernels.control_row(k, tk, kind, foot, stable, last, _MAX_SPEED2, self.adr,
                                         self.dims, self.info)  # fmt: skip
        self.n_sat += self.sat[k]
        self.t, self.z = tk, z
        return self.info[0] != 0.0

    def done(self) -> None:
        if self.t is not None:
            compiled_done(self.ctrl, self.t, self.z, self.out, self.used, self.n_sat, data=self.d)


def _divergence(warn, qpos, qvel, u) -> str:
    """Why the step failed the compiled state test: MuJoCo's warnings first (it resets the
    state after them), then the numbers."""
    for wi, wst in enumerate(warn):
        if wst.number:
            return _WARNING_TEXT[_WARNINGS[wi]]
    if not (np.isfinite(u).all() and np.isfinite(qpos).all() and np.isfinite(qvel).all()):
        return "non-finite state or torque"
    return f"speed above {MAX_SPEED:g} (m or rad)/s"


def _rows_log(t, rows_out, rows, fell, fall_time, error, steps, wall) -> RolloutLog:
    """The :class:`RolloutLog` of the first ``rows`` rows of the loop's buffers."""
    q, qd, tau, z, zmp, filt, bounds, sat = (a[:rows] for a in rows_out)
    return RolloutLog(
        t=t[:rows],
        q=q,
        qd=qd,
        tau=tau,
        z=z,
        zmp=zmp,
        filter_active=filt,
        zmp_bounds=bounds,
        fell=fell,
        fall_time=fall_time,
        incomplete=bool(error),
        error=error,
        steps=steps,
        sim_wall_s=wall,
        saturated=sat,
    )


def _row_buffers(n_rows: int) -> tuple:
    """Empty rows of a log: q, qd (N, 8), tau (N, 5), z (N,) int8, zmp (N,) NaN,
    filter_active (N,), zmp_bounds (N, 2) NaN, saturated (N,)."""
    return (
        np.zeros((n_rows, 8)),
        np.zeros((n_rows, 8)),
        np.zeros((n_rows, 5)),
        np.zeros(n_rows, dtype=np.int8),
        np.full(n_rows, np.nan),
        np.zeros(n_rows, dtype=bool),
        np.full((n_rows, 2), np.nan),
        np.zeros(n_rows, dtype=bool),
    )


def _state_check(warnings):
    """The compiled ``state_ok(qpos, qvel, tau, max_speed2, warnings, watched)`` for the warning
    counters ``warnings`` (``data.warning.number``), compiled (or loaded from the cache, or
    compiled in memory when the cache fails) before the loop uses it."""
    try:
        _kernels.state_ok(np.zeros(8), np.zeros(8), np.zeros(5), 1.0, warnings, _WATCHED)
    except _kernels.CACHE_ERRORS:
        _kernels.disable_cache()
    return _kernels.state_ok

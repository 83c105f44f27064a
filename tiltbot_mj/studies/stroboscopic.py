"""The stroboscopic return map of a periodic gait in the hybrid engine (``tiltbot analyze``).

The closed loop (computed torque and ZMP filter, :class:`tiltbot_mj.control.Controller`,
following a periodic key-pose trajectory of period ``T``) is cut once per period at the fixed
clock times ``t_k = t_loop + phase + k T`` (``phase`` default :data:`PHASE`: the middle of the
longest flat stance of the reference foot, z = 2, in that cycle, :func:`flat_stance_phase`; a
whole number of control steps). The return map ``P`` takes the state at ``t_k`` to the state at
``t_(k+1)``; why this section, and what its multipliers mean: :mod:`tiltbot_mj.studies.analyze`.

Reduced state at the section: the reference foot stands flat (z = 2, checked), so its three
constraints fix ``eta = alpha = 0`` and ``xi_dot = eta_dot = alpha_dot = 0``; ``xi`` is left out
(translation along the flat ground is neutral: the dynamics, the controller and the ZMP bounds
are invariant under it). Every state near the orbit at ``t_k`` is in z = 2 as well (the stance
is an open condition: its normal forces are positive), so ``x = (beta_1..5, beta_dot_1..5)``
(10,) is a full set of coordinates of the section, nothing is fixed by assumption.

The map is smooth as long as a perturbation keeps the base run's event structure
(:func:`_structure`); its Jacobian is taken by :func:`tiltbot_mj.studies.floquet.structured_jacobian`.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from tiltbot_mj.control import ShiftedClock
from tiltbot_mj.studies import floquet
from tiltbot_mj.studies.floquet import GaitFell

EPS = 1e-6  # default finite-difference step, rad and rad/s
# s after the start of the cycle: the stroboscopic section. None: the middle of the longest flat
# stance (z = 2) of the reference foot in the section's cycle of the scenario's hybrid rollout
# (:func:`flat_stance_phase`).
PHASE = None
# cycles simulated from the standing start before the hybrid section (walk.toml: the section
# state settles to ~1e-6 by the fifth cycle, measured; docs/motions.md)
HYBRID_CYCLES = 6
STROBE_NAMES = [f"beta{i}" for i in range(1, 6)] + [f"beta{i}_dot" for i in range(1, 6)]


def _structure(tr) -> tuple:
    """Event structure of a hybrid run: the mode at every control instant and the sequence of
    events (kind, z_from, z_to). Two runs with equal structure apply the same control law at
    every control step and pass the same transitions, so the state at the end is a smooth
    function of the start between them (module docstring)."""
    return (tr.z.tobytes(), tuple((e["kind"], e["z_from"], e["z_to"]) for e in tr.events))


class StroboscopicMap:
    """The stroboscopic return map of a periodic key-pose scenario in the hybrid engine.

    Args:
      model: a compiled tiltbot model (the analytic model is built from it).
      scenario: a scenario whose trajectory is periodic (``trajectory.loop_from`` set).
      phase: section time after the start of a cycle, s (rounded to the control grid); the
        reference foot must stand flat (z = 2) there. None: :func:`flat_stance_phase` (runs
        the scenario's hybrid rollout up to the end of the section's cycle, kept as
        ``approach``).
      cycle: which cycle's section ``t_s = t_loop + phase + cycle T`` the map starts from (the
        map is the same for every cycle; the index only fixes the clock).

    ``P(x)`` (10,) -> (10,) with ``x = (beta, beta_dot)`` at ``t_s`` and the result at
    ``t_s + T`` (module docstring). :meth:`run` gives the whole run (a
    :class:`tiltbot_mj.hybrid.HybridTrajectory`, clock shifted by ``t_s``).
    """

    def __init__(self, model: mujoco.MjModel, scenario, phase: float = PHASE, cycle: int = 0):
        from tiltbot_mj.hybrid import simulator as hybrid
        from tiltbot_mj.sim import rollout

        self.scenario = scenario
        self.model = model
        self.m, self.dt, _ = rollout.prepare_model(model, scenario)
        self.traj = scenario.trajectory_obj()
        period = self.traj.period() if hasattr(self.traj, "period") else math.inf
        if not math.isfinite(period):
            raise ValueError(
                "the scenario's trajectory is not periodic; set trajectory.loop_from for a gait"
            )
        self.period = float(period)
        self.t_loop = loop_start(self.traj)
        self.approach = None
        if phase is None:
            phase, self.approach = flat_stance_phase(model, scenario, int(cycle))
        if not (isinstance(phase, (int, float)) and 0 <= phase < period):
            raise ValueError(f"phase must be in [0, {period:g}) s (the period), got {phase!r}")
        n_per = self.period / self.dt
        if abs(n_per - round(n_per)) > 1e-6:
            raise ValueError(
                f"the period {self.period} s is not a whole number of control "
                f"steps ({self.dt} s); the stroboscopic map needs one"
            )
        self.n_period = int(round(n_per))
        k0 = round((self.t_loop + phase) / self.dt)
        self.phase = k0 * self.dt - self.t_loop
        self.cycle = int(cycle)
        self.t_s = (k0 + self.cycle * self.n_period) * self.dt
        self.sim = hybrid.HybridSimulator(
            hybrid.analytic_model(self.m), mu=hybrid.friction_of(self.m)
        )
        self.base_structure = None

    @staticmethod
    def state(x) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qd)`` (8,), (8,) of the section coordinates ``x`` (10,): the reference foot flat
        at the origin (``xi = eta = alpha = 0``, at rest), ``beta, beta_dot = x``."""
        x = np.asarray(x, float)
        if x.shape != (10,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x must be 10 finite numbers (beta, beta_dot), got shape {x.shape}")
        z3 = np.zeros(3)
        return np.concatenate([z3, x[:5]]), np.concatenate([z3, x[5:]])

    def run(self, x, periods: int = 1):
        """The hybrid run from ``x`` at ``t_s`` over ``periods`` periods (z0 = 2)."""
        from tiltbot_mj.sim import rollout

        q, qd = self.state(x)
        ctrl = rollout.make_controller(self.m, self.scenario)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return self.sim.simulate(
                q, qd, periods * self.period, ShiftedClock(ctrl, self.t_s), self.dt, 2
            )

    def evaluate(self, x) -> tuple[np.ndarray, tuple]:
        """``(P(x), structure)``; raises :class:`GaitFell` if the run fails, falls or does not
        end in z = 2."""
        tr = self.run(x)
        if tr.error:
            raise GaitFell(f"hybrid simulation failed: {tr.error}")
        if tr.fell or len(tr.t) != self.n_period + 1:
            raise GaitFell(
                f"the robot fell at t = {self.t_s + tr.fall_time:.3f} s within one "
                "period of the section; no periodic orbit here (try a smaller --eps)"
            )
        if tr.z[-1] != 2:
            raise GaitFell(
                f"the reference foot is in mode z = {int(tr.z[-1])} at the next "
                "section, not standing flat (z = 2); choose another --phase"
            )
        return np.concatenate([tr.q[-1, 3:], tr.qd[-1, 3:]]), _structure(tr)

    def __call__(self, x) -> np.ndarray:
        return self.evaluate(x)[0]


def loop_start(traj) -> float:
    """Start (s) of the repeated part of a periodic trajectory: the ``loop_from`` key pose of
    a key-pose trajectory, ``t_start`` of a cosine one."""
    times = getattr(traj, "_times", None)
    if times is not None and getattr(traj, "loop_from", None) is not None:
        return float(times[traj.loop_from])
    return float(traj.t_start)


def with_duration(scenario, duration):
    return dataclasses.replace(
        scenario, sim=dataclasses.replace(scenario.sim, duration=float(duration))
    )


def _approach_run(model, scenario, duration: float):
    """The scenario's hybrid rollout over ``duration`` s; :class:`GaitFell` if it stops or
    falls (no periodic orbit to cut then)."""
    from tiltbot_mj.sim import rollout

    try:
        log = rollout.run(model, with_duration(scenario, duration), engine="hybrid")
    except rollout.SimulationDiverged as exc:
        raise GaitFell(
            f"the hybrid approach run stopped before the section ({exc}); choose fewer --cycles"
        ) from None
    if log.fell:
        raise GaitFell(
            f"the gait fell at t = {log.fall_time:.3f} s in the hybrid engine before "
            "the section; it has no periodic orbit with these settings"
        )
    return log


def flat_stance_phase(model, scenario, cycle: int):
    """``(phase, log)``: the section phase (s after the cycle's start, on the control grid) in
    the middle of the longest flat stance (z = 2) of the reference foot in cycle ``cycle`` of
    the scenario's hybrid rollout, and that rollout (a :class:`tiltbot_mj.log.RolloutLog` up
    to the end of the cycle after it). Raises :class:`GaitFell` if the rollout falls or stops
    before, ValueError if the reference foot never stands flat in that cycle."""
    traj = scenario.trajectory_obj()
    period = float(traj.period())
    t0 = loop_start(traj) + cycle * period
    log = _approach_run(model, scenario, t0 + 2 * period)
    idx = np.flatnonzero((log.t >= t0 - 1e-9) & (log.t < t0 + period - 1e-9) & (log.z == 2))
    if idx.size == 0:
        raise ValueError(
            f"the reference foot never stands flat (z = 2) in cycle {cycle}; the "
            "stroboscopic section is cut in a flat stance, so this gait has none"
        )
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    best = max(runs, key=len)
    dt = float(log.t[1] - log.t[0])
    k = best[len(best) // 2]
    return round(round((float(log.t[k]) - t0) / dt) * dt, 9), log


def analyze_hybrid(
    model,
    scenario,
    eps: float = EPS,
    cycles: int = HYBRID_CYCLES,
    newton: int = 2,
    phase: float | None = PHASE,
    workers=None,
) -> dict:
    """Fixed point and Floquet multipliers of the stroboscopic map in the hybrid engine.

    ``cycles``: periods simulated from the scenario's start (``tiltbot run --engine hybrid``)
    before the section state is taken; ``phase``: the section's time in the cycle, s (None:
    :func:`flat_stance_phase`); ``newton``: Newton steps on ``P(x) - x``; ``eps``:
    finite-difference step (rad, rad/s); the convergence check repeats the Jacobian at
    ``eps / 4``. ``workers``: processes for the perturbed runs (default: up to 2).

    Returns a dict: ``engine``, ``section``, ``coordinates``, ``fixed_point`` (10,)
    ``(beta, beta_dot)`` at the section, ``floquet_multipliers`` [[re, im], ...] (10, by
    decreasing modulus), ``moduli``, ``moduli_eps4`` (at ``eps / 4``), ``converged``,
    ``stable`` (all |lambda| < 1 and converged), ``eigenvectors`` (per multiplier, (10,)
    [[re, im], ...] over ``coordinates``), ``differences`` (per column: central / one-sided /
    reduced step), ``residual`` ``|P(x) - x|``, ``newton`` ([step fraction, residual] per
    accepted Newton step), ``approach`` (``|P(x) - x|`` of the simulated
    approach's last periods), ``period``, ``phase``, ``eps``, ``cycles``.
    """
    workers = floquet.workers_of(workers)
    if not (isinstance(cycles, int) and cycles >= 0):
        raise ValueError(f"cycles must be a non-negative integer, got {cycles!r}")
    sm = StroboscopicMap(model, scenario, phase, cycle=cycles)
    x, approach = _section_start(model, scenario, sm, cycles)
    fx, sm.base_structure = sm.evaluate(x)
    base = {"x": x, "f": fx, "s": sm.base_structure}

    def jac(x0, h):
        if not np.array_equal(x0, base["x"]):
            f, s0 = sm.evaluate(x0)
            base.update(x=x0, f=f, s=s0)
        return floquet.structured_jacobian(sm.evaluate, x0, h, base["s"], workers, f0=base["f"])

    x, fx, res, (J, kinds), newton_log = floquet.newton(
        lambda v: sm.evaluate(v)[0], lambda v: jac(v, eps), x, fx, jac(x, eps), newton
    )
    J4, kinds4 = jac(x, eps / 4)
    if not np.all(np.isfinite(J)):
        raise GaitFell(
            "no column of the Jacobian kept the event structure even at eps / "
            f"{4**floquet.MAX_HALVINGS}; try a smaller --eps"
        )
    lam, vecs = np.linalg.eig(J)
    order = np.argsort(-np.abs(lam), kind="stable")
    lam, vecs = lam[order], vecs[:, order]
    lam4 = floquet.floquet_multipliers(J4) if np.all(np.isfinite(J4)) else np.full(x.size, np.nan)
    converged = floquet.moduli_agree(lam, lam4)
    return {
        "scenario": scenario.name,
        "engine": "hybrid",
        "section": f"stroboscopic: t = t_loop + {sm.phase:.3f} s + k T (reference foot flat, "
        "z = 2)",
        "coordinates": list(STROBE_NAMES),
        "fixed_point": [float(v) for v in x],
        "floquet_multipliers": [[float(v.real), float(v.imag)] for v in lam],
        "moduli": [float(abs(v)) for v in lam],
        "moduli_eps4": [float(abs(v)) for v in lam4],
        "converged": converged,
        "stable": bool(converged and np.all(np.abs(lam) < 1.0)),
        "eigenvectors": floquet.eigen_modes(vecs, lam),
        "differences": kinds,
        "differences_eps4": kinds4,
        "residual": res,
        "approach": approach,
        "newton": newton_log,
        "period": sm.period,
        "phase": sm.phase,
        "eps": eps,
        "cycles": cycles,
    }


def _section_start(model, scenario, sm: StroboscopicMap, cycles: int):
    """``(x, approach)``: the section state (10,) of cycle ``cycles`` of the scenario's own
    hybrid rollout and ``|P(x) - x|`` of the approach's last periods. ValueError if the
    reference foot is not flat there."""
    # the approach: the scenario's own hybrid rollout up to the section of cycle `cycles`
    # (and one period beyond, for the approach residual); the phase search ran it already
    log = sm.approach
    if log is None or log.t[-1] < sm.t_s + sm.period - 1e-9:
        log = _approach_run(model, scenario, sm.t_s + sm.period)
    ks = [int(round((sm.t_s - c * sm.period) / sm.dt)) for c in range(min(cycles, 3), -2, -1)]
    ks = [k for k in ks if 0 <= k < len(log.t)]
    if log.z[ks[-2]] != 2:
        raise ValueError(
            f"the reference foot is in mode z = {int(log.z[ks[-2]])} at the "
            f"section (phase {sm.phase:.3f} s), not flat (z = 2); choose --phase "
            "in a flat stance of the reference foot"
        )
    X = np.hstack([log.q[ks, 3:], log.qd[ks, 3:]])
    approach = [float(np.linalg.norm(b - a)) for a, b in zip(X[:-1], X[1:])]
    return X[-2], approach

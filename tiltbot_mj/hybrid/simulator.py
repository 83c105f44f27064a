"""Event-driven simulator of the paper's hybrid model (sections 2.1-2.3), free of MuJoCo.

The hybrid state is zeta = (q, qd, z): ``q = (xi, eta, alpha, beta1..beta5)`` (8,), its
velocity ``qd`` (8,) and the contact mode ``z`` in 0..6 (docs/conventions.md), or -1 for double
support (both feet in contact, an extension outside the paper's seven modes; the torque
callable gets ``z = None`` there, as in the MuJoCo rollout). Points are world ``(x, z)``;
edges are ordered ``ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos``.

The pieces, one module each: :mod:`~tiltbot_mj.hybrid.modes` (contact modes),
:mod:`~tiltbot_mj.hybrid.dynamics` (eq. 4 as a KKT system, the plastic impact map),
:mod:`~tiltbot_mj.hybrid.events` (the transition surfaces), :mod:`~tiltbot_mj.hybrid.integrator`
(Runge-Kutta with event location), :mod:`~tiltbot_mj.hybrid.switching` (smooth switches where
the forces are inconsistent), :mod:`~tiltbot_mj.hybrid.friction` (Coulomb friction),
:mod:`~tiltbot_mj.hybrid.impact` (touchdowns, Zeno rule), :mod:`~tiltbot_mj.hybrid.options`.

Double support is entered only at impacts and left like any contact (a contact edge whose
normal force reaches 0 leaves the ground). Its constraint Jacobian's rank is checked when it is
entered and at every control step in it; a loss of rank (the closed chain between the feet is
singular) ends the run with an error naming the time.

Constraint drift: after every control interval and every event, ``q`` is projected back onto
the mode's position constraints (Newton steps in the metric of M) and ``qd`` onto
``J_c qd = 0`` (the M-orthogonal projection, i.e. a plastic impact of the drift). The drift
is thus reset each millisecond and stays at the integrator's tolerance (tested).

Integration: per control interval (the torque is held, so the dynamics are smooth inside it),
an explicit Runge-Kutta method (``method``, default DOP853); one KKT solve per state serves the
right-hand side and all event functions. With 1 ms control intervals a DOP853 step spans the
whole interval at rtol 1e-10 (its error estimate there is far below 1), so the tolerances only
matter for longer intervals. More than ``max_events`` events end the run with an error; so does
a step-size collapse of the integrator (the error names the time and the mode).

Output: every control step (``control_dt``), like the MuJoCo rollout's log; the torque is
computed at the start of each control interval and held over it (zero-order hold).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.hybrid._rows import ROW_LOGGED, ROWS_DONE
from tiltbot_mj.hybrid.dynamics import (
    NQ,
    NU,
    ContactDynamics,
    FlatFunctions,
    ForceCache,
    ModeFlow,
    edge_forces,
    generalized_torque,
    zmp,
)
from tiltbot_mj.hybrid.events import EventSurfaces
from tiltbot_mj.hybrid.friction import Coulomb
from tiltbot_mj.hybrid.impact import Touchdown
from tiltbot_mj.hybrid.integrator import METHODS, integrate, integrate_solve_ivp, tableau
from tiltbot_mj.hybrid.modes import (
    DOUBLE,
    EDGE_NAMES,
    FLIGHT,
    Mode,
    mode_from_edges,
    mode_of_number,
    release,
)
from tiltbot_mj.hybrid.options import HybridOptions
from tiltbot_mj.hybrid.quiet import EventLocator, QuietInterval, QuietRows
from tiltbot_mj.hybrid.record import HybridTrajectory, RunRecord, SimulationStop
from tiltbot_mj.hybrid.switching import SmoothSwitch
from tiltbot_mj.model.analytic import AnalyticModel

MAX_SEGMENTS = 2000  # event segments in one control interval before the run is stopped


def _vec(name: str, v, n: int) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of {n} numbers, got {type(v).__name__}") from None
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}; pass {n} numbers")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}; replace nan/inf")
    return a.copy()


def _attr(obj, name, default):
    if obj is None:
        return default
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _model_params(am):
    """``(foot height m, total mass kg, gravity m/s^2)`` of the rigid-body model ``am``;
    ValueError if it has no ``params`` with them."""
    params = getattr(am, "params", None)
    missing = [n for n in ("foot_height", "total_mass", "gravity") if not hasattr(params, n)]
    if missing:
        what = "no params" if params is None else "params without " + ", ".join(missing)
        raise ValueError(
            f"the rigid-body model {type(am).__name__} has {what} (the hybrid simulator needs "
            "the foot height, total mass and gravity); build it with "
            "AnalyticModel.from_mjmodel(m) or AnalyticModel()"
        )
    return float(params.foot_height), float(params.total_mass), float(params.gravity)


class HybridSimulator:
    """The hybrid model of one robot.

    Args:
      am: the rigid-body model; needs ``mass_matrix(q) (8, 8)``, ``bias(q, qd) (8,)``,
        ``edge_positions(q) (4, 2)``, ``edge_jacobians(q) (4, 2, 8)``, ``edge_bias(q, qd)
        (4, 2)``, ``foot_angles(q) (2,)``, ``foot_angle_jacobians() (2, 8)``,
        ``joint_positions(q) (5, 2)``, ``kinetic_energy``, ``potential_energy`` and ``params``
        with ``foot_height``, ``total_mass`` and ``gravity`` (the interface of
        :class:`tiltbot_mj.analytic.AnalyticModel`).
      **options: the fields of :class:`HybridOptions` (integrator, tolerances, Zeno threshold,
        mu, ...); TypeError for an unknown one.

    Attributes:
      options: the :class:`HybridOptions` (``settle_force`` resolved: 1e-3 of the weight
        unless given); dynamics: the :class:`ContactDynamics` of the modes.
    """

    def __init__(self, am, **options):
        opt = HybridOptions.from_kwargs(**options)
        self.am = am
        self.foot_height, m_total, g = _model_params(am)
        self.weight = m_total * g
        if opt.settle_force is None:
            opt = dataclasses.replace(opt, settle_force=1e-3 * self.weight)
        self.options = opt
        self.functions = FlatFunctions(am, self.foot_height)
        self.dynamics = ContactDynamics(self.functions, am.foot_angle_jacobians(), opt.friction)
        # any other solve_ivp method (implicit ones, LSODA): through solve_ivp
        self.tableau = tableau(opt.method) if opt.method in METHODS else None

    def constraint_rank(self, mode: Mode, q) -> tuple[int, float]:
        """``(rank, smallest singular value)`` of the mode's constraint Jacobian J_c (k, 8).

        The KKT matrix [[M, -J^T], [J, 0]] is nonsingular exactly when J_c has full row rank
        (M is positive definite). Single-foot modes always have it (their rows are the
        coordinates xi, eta, alpha up to a change of variables); double support (5 or 6 rows
        on 8 coordinates) loses it where the closed chain between the feet is singular.
        Rank tolerance: singular values below ``1e-8`` times the largest (J is in m per rad
        and 1 per rad, O(1) entries).
        """
        return self.dynamics.constraint_rank(mode, q)

    def accelerations(self, mode: Mode, q, qd, tau):
        """KKT solve of eq. (4) with ``J qdd + Jdot qd = 0``: returns ``(qdd (8,), lam)``
        (``lam`` in the full layout of ``Mode.nforce``)."""
        return self.dynamics.solve(
            mode,
            np.asarray(q, float).tolist(),
            np.asarray(qd, float).tolist(),
            generalized_torque(tau),
        )

    def edge_forces(self, mode: Mode, q, lam) -> np.ndarray:
        """Ground force on each edge, world (f_x, f_z), (4, 2), from the multipliers ``lam``."""
        return edge_forces(mode, self.functions.edge_positions(np.asarray(q, float).tolist()), lam)

    def zmp(self, mode: Mode, q, lam) -> float:
        """World x of the ZMP for the multipliers ``lam`` (NaN in flight or without load).

        In double support: the centre of the normal edge forces of both feet,
        ``sum(x_k n_k) / sum(n_k)`` (all contact edges are at z = 0), as MuJoCo's measured ZMP.
        """
        if mode.kind == FLIGHT:
            return math.nan
        return zmp(mode, self.am.edge_positions(q), lam)

    def impact(self, q, qd_minus, z_plus) -> np.ndarray:
        """Plastic impact onto mode ``z_plus``'s constraints at ``q``: ``qd_plus`` (8,).

        No guard or sign checks (the simulator does those). For a tilted mode the edge
        (left/right of ``z_plus``) is picked by the world x order of the foot's edges at ``q``.
        """
        q = _vec("q", q, NQ)
        qd_minus = _vec("qd_minus", qd_minus, NQ)
        mode = self.mode_of_z(q, z_plus)
        return self.dynamics.impact(mode, q, qd_minus)[0]

    def project(self, mode: Mode, q, qd):
        """Project ``(q, qd)`` onto the mode's position and velocity constraints (M metric)."""
        return self.dynamics.project(mode, q, qd)

    def mode_of_z(self, q, z) -> Mode:
        """The :class:`Mode` of number ``z`` (0..6, or -1 for double support) at configuration
        ``q``, anchored there. For z = -1 the feet's contacts come from the geometry: edges
        within ``start_tol`` of the ground (both edges of a foot: flat; one: tilted)."""
        if z == DOUBLE_SUPPORT:
            mode = mode_from_edges(
                self._edges_on_ground(q), self.am.edge_positions(q), self.am.foot_angles(q)
            )
            if mode.kind != DOUBLE:
                raise ValueError(
                    "z = -1 (double support) needs both feet within start_tol of "
                    "the ground in q; lower the raised foot or pick a mode 0..6"
                )
            return mode
        if z not in range(7):
            raise ValueError(f"z must be a mode number 0..6 or -1 (double support), got {z!r}")
        return mode_of_number(z, self.am.edge_positions(q), self.am.foot_angles(q))

    def _edges_on_ground(self, q, qd=None) -> np.ndarray:
        """(4,) bool: edges within ``start_tol`` of the ground (and not moving up if ``qd``)."""
        e = self.am.edge_positions(q)
        on = e[:, 1] <= self.options.start_tol
        if qd is not None:
            vz = np.einsum("kij,j->ki", self.am.edge_jacobians(q), qd)[:, 1]
            on &= vz <= 1e-9
        return on

    def fall_heights(self, q) -> np.ndarray:
        """Heights (m) of knee1, hip, knee2 and the four top corners of the feet, (7,)."""
        return np.array(self.functions.fall_heights(np.asarray(q, float).tolist()))

    def infer_mode(self, q, qd=None) -> Mode:
        """Mode of ``q``: edges within ``start_tol`` of the ground (and, if ``qd`` is given, not
        moving up) are in contact; both edges of a foot mean flat, one means tilted; both feet
        in contact mean double support (z = -1, an extension of the paper's seven modes).

        Raises ValueError if an edge is below the ground.
        """
        tol = self.options.start_tol
        e = self.am.edge_positions(q)
        if np.min(e[:, 1]) < -tol:
            k = int(np.argmin(e[:, 1]))
            raise ValueError(
                f"{EDGE_NAMES[k]} is {-e[k, 1]:.3g} m below the ground in q0; "
                "raise eta so that no edge penetrates"
            )
        return mode_from_edges(
            self._edges_on_ground(q, qd), self.am.edge_positions(q), self.am.foot_angles(q)
        )

    def simulate(
        self, q0, qd0, t_end, torque=None, control_dt=0.001, z0=None, t0=0.0
    ) -> HybridTrajectory:
        """Simulate from ``(q0, qd0)`` at time ``t0`` for ``t_end`` seconds.

        Args:
          q0, qd0: (8,) initial state.
          t_end: duration, s (> 0).
          torque: ``torque(t, q, qd, z) -> (5,)`` joint torques (N m), called once per control
            interval at its start and held (zero-order hold); ``None``: zero torque. If it has
            an attribute ``last`` (``filter_active``, ``bounds``, ``saturated``) it is logged.
          control_dt: control period and output spacing, s.
          z0: initial mode 0..6 or -1 (double support); ``None``: inferred from the geometry
            of ``q0`` (edges within ``start_tol`` of the ground and not moving up are in
            contact, both feet: double support; see infer_mode).
          t0: the clock at the start, s: rows are at ``t0 + k * control_dt`` and the torque law
            is called with those times (a run taken over in the middle keeps its clock).
        Returns:
          :class:`HybridTrajectory`.
        """
        q0 = _vec("q0", q0, NQ)
        qd0 = _vec("qd0", qd0, NQ)
        if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > 0):
            raise ValueError(f"duration must be a positive finite number of seconds, got {t_end!r}")
        if not (
            isinstance(control_dt, (int, float))
            and math.isfinite(control_dt)
            and 0 < control_dt <= t_end
        ):
            raise ValueError(f"control_dt must be in (0, duration], got {control_dt!r}")
        if torque is not None and not callable(torque):
            raise TypeError(
                f"torque must be a callable torque(t, q, qd, z) or None, got "
                f"{type(torque).__name__}"
            )
        if not (isinstance(t0, (int, float)) and math.isfinite(t0)):
            raise ValueError(f"t0 must be a finite time in seconds, got {t0!r}")
        return _Run(self, torque).run(q0, qd0, float(t_end), float(control_dt), z0, float(t0))


def _rows(n: int) -> dict:
    """Empty log rows of a run with ``n`` control steps."""
    return dict(
        q=np.zeros((n, NQ)),
        qd=np.zeros((n, NQ)),
        tau=np.zeros((n, NU)),
        z=np.zeros(n, dtype=int),
        zmp=np.full(n, np.nan),
        lam=np.zeros((n, 4, 2)),
        energy=np.zeros(n),
        filter_active=np.zeros(n, bool),
        zmp_bounds=np.full((n, 2), np.nan),
        saturated=np.zeros(n, bool),
    )


class _Run:
    """One simulation run: the loop over control intervals and, in each, over event segments.

    Attributes: ``mode`` (the current mode, named in errors), ``fell`` / ``fall_time``,
    ``steps`` (accepted integrator steps) and the run's pieces (force cache, friction, smooth
    switches, touchdowns, record of events and warnings).
    """

    def __init__(self, sim: HybridSimulator, torque):
        self.sim, self.am, self.opt, self.dyn = sim, sim.am, sim.options, sim.dynamics
        self.torque = torque
        self.record = RunRecord(self.opt.max_events)
        self.forces = ForceCache(self.dyn)
        self.coulomb = Coulomb(self.am, self.dyn, self.forces, self.opt, self.record)
        self.switch = SmoothSwitch(
            self.am, self.dyn, self.forces, self.coulomb, self.opt, self.record
        )
        self.touchdown = Touchdown(self.am, self.dyn, self.coulomb, self.opt, self.record)
        self.quiet = QuietInterval(self.dyn, self.opt, self.coulomb, sim.tableau)
        self.quiet_rows = QuietRows(self.quiet, self.switch, self.record, torque)
        self.steps = 0
        self.mode = None
        self.fell, self.fall_time = False, math.nan

    def _tau(self, t, q, qd, z):
        if self.torque is None:
            return np.zeros(NU), None
        # double support: z = None, as the MuJoCo rollout passes it (the controller also
        # takes -1)
        u = self.torque(t, q.copy(), qd.copy(), None if z == DOUBLE_SUPPORT else int(z))
        try:
            u = np.asarray(u, dtype=float).reshape(NU)
        except (TypeError, ValueError):
            raise ValueError(f"torque(t, q, qd, z) must return 5 numbers, got {u!r}") from None
        if not (math.isfinite(u.dot(u)) or np.isfinite(u).all()):  # (the quick test first)
            raise SimulationStop(f"non-finite torque {u} at t = {t:.6f} s in mode z = {z}")
        return u, getattr(self.torque, "last", None)

    def _start(self, q, qd, z0, t0=0.0):
        """The initial ``(mode, q, qd)``, projected onto the mode's constraints; a contact
        edge that moves into the ground in ``qd`` is an impact at ``t0`` (z0 None)."""
        sim, dyn, am = self.sim, self.dyn, self.am
        if z0 is not None:
            mode = self.coulomb.sliding_start(sim.mode_of_z(q, z0), q, qd)
            q, qd = dyn.project(mode, q, qd)
            return mode, q, qd
        mode = self.coulomb.sliding_start(sim.infer_mode(q, qd), q, qd)
        J, _ = dyn.constraints(mode, q)
        q, _ = dyn.project(mode, q, qd)
        if J.shape[0] and np.max(np.abs(J @ qd)) > 1e-9:
            qd_plus, Lam = dyn.impact(mode, q, qd)
            self.record.event(
                t0,
                mode.z,
                mode.z,
                "initial_impact",
                impulse=Lam.tolist(),
                energy_lost=float(am.kinetic_energy(q, qd) - am.kinetic_energy(q, qd_plus)),
                consistent=True,
            )
        q, qd = dyn.project(mode, q, qd)
        return mode, q, qd

    def _log_row(self, rows, k, mode, q, qd, tau, last):
        """Fill row ``k`` of the log (the state after any switch at that instant)."""
        fn = self.dyn.fn
        _, lam, f = self.forces(mode, q, qd, tau)
        rows["q"][k], rows["qd"][k], rows["tau"][k] = q, qd, tau
        rows["z"][k] = mode.z
        rows["zmp"][k] = self.sim.zmp(mode, q, lam)
        rows["lam"][k] = f
        rows["energy"][k] = fn.energy(q, qd)
        rows["filter_active"][k] = bool(_attr(last, "filter_active", False))
        b = _attr(last, "bounds", None)
        if b is not None:
            rows["zmp_bounds"][k] = np.asarray(b, float).reshape(2)
        rows["saturated"][k] = bool(_attr(last, "saturated", False))

    def run(self, q0, qd0, duration, dt, z0, t0=0.0) -> HybridTrajectory:
        """The run from ``(q0, qd0)`` at ``t0`` over ``duration`` s with control period ``dt``."""
        wall0 = time.perf_counter()
        n = int(round(duration / dt)) + 1
        T = t0 + np.arange(n) * dt
        rows = _rows(n)
        error = ""
        self.mode, q, qd = self._start(q0.copy(), qd0.copy(), z0, t0)
        if np.min(self.sim.fall_heights(q)) <= self.opt.fall_height:
            self.fell, self.fall_time = True, t0
        rows_done = k = 0
        try:
            while True:
                # the common case, rows in one mode that nothing interrupts: compiled
                done = None if self.fell else self.quiet_rows(k, T, self.mode, q, qd, rows)
                logged = declined = False
                if done is not None:
                    k, stage, q, qd, tau, steps, declined = done
                    self.steps += steps
                    rows_done = k
                    if stage == ROWS_DONE:
                        rows_done = n
                        break
                    logged = stage == ROW_LOGGED
                tk = float(T[k])
                if not logged:
                    tau, last = self._tau(tk, q, qd, self.mode.z)
                    self.mode = self.switch.consistent(tk, self.mode, q, qd, tau)
                    if self.mode.kind == DOUBLE:
                        self.dyn.check_rank(tk, self.mode, q)
                    self._log_row(rows, k, self.mode, q, qd, tau, last)
                rows_done = k + 1
                if self.fell or k == n - 1:
                    break
                q, qd = self._interval(tk, float(T[k + 1]), q, qd, tau, declined)
                if self.fell:
                    # The row grid ends at the last control step before the fall.
                    break
                k += 1
        except SimulationStop as exc:
            error = str(exc)
        except np.linalg.LinAlgError as exc:
            error = (
                f"singular KKT matrix near t = {float(T[max(rows_done - 1, 0)]):.6f} s in "
                f"mode z = {self.mode.z} ({exc}): the simulation diverged or reached a "
                "singular configuration; lower the control gains or check the scenario"
            )
        m = rows_done
        return HybridTrajectory(
            t=T[:m],
            events=self.record.events,
            warnings=self.record.warnings,
            fell=self.fell,
            fall_time=self.fall_time,
            error=error,
            steps=self.steps,
            wall_s=time.perf_counter() - wall0,
            **{k: v[:m] for k, v in rows.items()},
        )

    def _interval(self, t, t1, q, qd, tau, declined=False):
        """One control interval [t, t1] under the held torque ``tau``: segments between events
        until t1 or a fall; returns ``(q, qd)`` (``self.mode`` follows the switches).
        ``declined``: the compiled rows' quiet interval declined it already (its first
        segment goes to ``_segment`` at once)."""
        self.coulomb.muted = set()
        segments = 0
        while t1 - t > 1e-12:
            segments += 1
            if segments > MAX_SEGMENTS:
                raise SimulationStop(
                    f"no progress at t = {t:.6f} s in mode z = {self.mode.z}: more than "
                    f"{MAX_SEGMENTS} event segments in one control interval; the contact state "
                    "cannot be resolved there"
                )
            mode = self.mode = self.switch.consistent(t, self.mode, q, qd, tau)
            # the common case, an interval (or the rest of one after an event) that no event
            # interrupts: compiled
            done = None if (declined and segments == 1) else self.quiet(t, t1, mode, q, qd, tau)
            if done is not None:
                q, qd, nsteps, cone = done
                self.steps += nsteps
                if cone is not None:
                    self.record.cone(t, cone)
                return self.dyn.project(mode, q, qd)
            t, q, qd, fired = self._segment(t, t1, mode, q, qd, tau)
            if not fired:
                q, qd = self.dyn.project(mode, q, qd)
                break
            kinds = {kind for kind, _ in fired}
            if "fall" in kinds:
                self.fell, self.fall_time = True, t
                self.record.event(
                    t,
                    mode.z,
                    mode.z,
                    "fall",
                    points=[int(i) for kind, i in fired if kind == "fall"],
                )
                break
            if "touchdown" in kinds:
                self.mode, q, qd = self._on_touchdown(t, mode, q, qd, fired, tau)
            elif "force" in kinds:  # a normal force reached zero: smooth switch
                self.mode, q, qd = self._on_force(t, mode, q, qd, fired, tau)
            else:  # friction: stick -> slip at the cone, slip -> stick at rest
                self.mode, q, qd = self._on_friction(t, mode, q, qd, fired, tau)
        return q, qd

    def _on_touchdown(self, t, mode, q, qd, fired, tau):
        """The impact of the landing edges (the other edge of the same foot lands with them
        if it is within ``touch_tol``): ``(mode, q, qd)`` after it."""
        touching = [i for kind, i in fired if kind == "touchdown"]
        h = self.am.edge_positions(q)[:, 1]
        for kk in range(4):
            if (
                kk not in touching
                and kk not in mode.edges
                and kk // 2 == touching[0] // 2
                and h[kk] <= self.opt.touch_tol + self.opt.touch_slack
            ):
                touching.append(kk)
        return self.touchdown(t, mode, q, qd, touching, tau)

    def _on_force(self, t, mode, q, qd, fired, tau):
        """Normal forces that reached 0: their edges leave the ground (smooth switch)."""
        _, lam, _ = self.forces(mode, q, qd, tau)
        ks = [i for kind, i in fired if kind == "force"]
        new, kind = release(mode, ks, self.am.edge_positions(q))
        self.record.event(
            t,
            mode.z,
            new.z,
            kind,
            zmp=self.sim.zmp(mode, q, lam),
            edges=[EDGE_NAMES[k] for k in ks],
        )
        q, qd = self.dyn.project(new, q, qd)
        return new, q, qd

    def _on_friction(self, t, mode, q, qd, fired, tau):
        """Friction events: each foot's Coulomb switch; a foot with nothing to switch (e.g.
        its normal force is gone too) gets no friction event for the rest of the interval."""
        for _, foot in fired:
            new = self.coulomb.step(t, mode, q, qd, tau, foot=foot)
            if new is mode:
                self.coulomb.muted.add(foot)
            mode = new
        q, qd = self.dyn.project(mode, q, qd)
        return mode, q, qd

    def _segment(self, t0, t1, mode, q, qd, tau):
        """Integrate in ``mode`` from t0 until t1 or the first terminal event.

        Returns ``(t, q, qd, fired)`` with fired the ``(kind, index)`` of the events that
        fired at t (empty at t1).
        """
        opt = self.opt
        y0 = np.concatenate([q, qd])
        flow = ModeFlow(self.dyn, mode, generalized_torque(tau))
        # The run loop has just solved the KKT system at (q, qd, tau) (cached): reuse it.
        qdd0, lam0, f0 = self.forces(mode, q, qd, tau)
        flow.prime(y0, qdd0, lam0)
        ev = EventSurfaces(flow, q, qd, f0, opt, self.coulomb)
        if ev.cone_on:
            self.record.cone(t0, ev.cone(t0, y0))
        first = min(t1 - t0, 1e-3)
        problem = (flow, ev.values, t0, t1, y0, ev.direction, ev.terminal)
        if self.sim.tableau is not None and len(ev):
            tab = self.sim.tableau
            step = flow.compiled_step(tab, opt.rtol, opt.atol)
            locate = None  # the events' roots compiled (the same as brentq's)
            if self.quiet.on and tab.dop and not self.coulomb.muted:
                locate = EventLocator(self.quiet, mode, q, qd, tau, ev)
            out = integrate(*problem, tab, opt.rtol, opt.atol, first, ev.value, step, locate)
        else:  # no events (cannot happen with fall events unless all points are down) or
            # an implicit method: scipy's solve_ivp
            out = integrate_solve_ivp(*problem, opt.method, opt.rtol, opt.atol, first)
        status, t, y, nsteps, t_events, y_events, message = out
        self.steps += nsteps
        if status == -1:
            raise SimulationStop(
                f"integration failed at t = {t:.6f} s in mode z = {mode.z} ({message}): the "
                "simulation diverged; lower the control gains or check the scenario's torques "
                "(or pass other rtol/atol to simulate)"
            )
        for kind, te, ye in zip(ev.kinds, t_events, y_events):
            if kind == "cone":
                for tt, yy in zip(te, ye):
                    self.record.cone(tt, ev.cone(tt, np.asarray(yy)), force_flip=True)
        t = float(t)
        fired = []
        if status == 1:
            for i, te in enumerate(t_events):
                if ev.terminal[i] and len(te) and abs(te[-1] - t) <= 1e-12 * max(1.0, abs(t)):
                    fired.append((ev.kinds[i], ev.index[i]))
        return t, y[:NQ].copy(), y[NQ:].copy(), fired


def simulate(
    am, q0, qd0, torque, duration, control_dt=0.001, z0=None, t0=0.0, **options
) -> HybridTrajectory:
    """Simulate the hybrid model ``am`` (see :class:`HybridSimulator`) for ``duration`` s from
    time ``t0``.

    ``torque(t, q, qd, z) -> (5,)`` or ``None``; ``options``: the fields of
    :class:`HybridOptions`.
    """
    return HybridSimulator(am, **options).simulate(q0, qd0, duration, torque, control_dt, z0, t0)


def friction_of(model) -> float:
    """Foot-floor friction coefficient of a MuJoCo model (MuJoCo takes the larger of the two
    geoms' sliding friction)."""
    f = [float(model.geom(n).friction[0]) for n in ("floor", "foot_ref", "foot_opp")]
    return max(f[0], min(f[1], f[2]))


def analytic_model(model):
    """The analytic rigid-body model of a compiled tiltbot MJCF."""
    return AnalyticModel.from_mjmodel(model)

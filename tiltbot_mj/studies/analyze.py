"""Periodic-orbit analysis of a gait: Poincare return map, fixed point, Floquet multipliers.

``tiltbot analyze walk [--engine hybrid|mujoco] [--json] [--eps E] [--cycles N] [--phase S]``

Default: the hybrid engine (:mod:`tiltbot_mj.hybrid`) with a stroboscopic section. The MuJoCo
engine with the touchdown section (below) is kept for comparison; its finite differences do
not converge (measured), so it is not the default.

Stroboscopic section (``engine="hybrid"``). The closed loop (computed torque and ZMP filter,
:class:`tiltbot_mj.control.Controller`, following a periodic key-pose trajectory of period
``T``) is cut once per period at the fixed clock times ``t_k = t_loop + phase + k T`` (``phase``
default :data:`PHASE`: the middle of the longest flat stance of the reference foot, z = 2, in
that cycle, :func:`flat_stance_phase`; a whole number of control steps). The return map ``P``
takes the state at ``t_k`` to the state at ``t_(k+1)``.

Why this section and not the touchdown the issue names. The controller is driven by the
clock (the reference ``beta_d(t)``, the filter's legs ``trajectory.leg_at(t)``) and samples the
state every ``control_dt`` (zero-order hold). Cutting at a fixed clock time on that grid is
therefore exact (no interpolation, no section condition to solve) and the map is as smooth as
the flow over one period: smooth as long as the perturbation keeps the same event structure,
i.e. the same sequence of events and the same mode at every control instant (an event
crossing a control instant changes the law the controller applies during that step: a jump
of the map, not a modelling error). A touchdown section would add the touchdown time as a
state and an interpolation between control steps; it contains the same information (the
touchdown time of the stroboscopic map's orbit is a smooth function of its state).

Reduced state at the section: the reference foot stands flat (z = 2, checked), so its three
constraints fix ``eta = alpha = 0`` and ``xi_dot = eta_dot = alpha_dot = 0``; ``xi`` is left out
(translation along the flat ground is neutral: the dynamics, the controller and the ZMP bounds
are invariant under it). Every state near the orbit at ``t_k`` is in z = 2 as well (the stance
is an open condition: its normal forces are positive), so ``x = (beta_1..5, beta_dot_1..5)``
(10,) is a full set of coordinates of the section, nothing is fixed by assumption.

Meaning of the multipliers for this clock-driven computed-torque gait. While a foot stands
flat and the filter is off, the computed-torque law makes every joint error ``e = beta -
beta_d(t)`` decay like a critically damped pair (``K_P = 400``, ``K_D = 40``: ``(1 + 20 t)
exp(-20 t)``) towards a reference fixed to the clock, whatever the state was. So most
multipliers are ~0 (the actuated coordinates contract through the PD gains over the flat
phases; numerically they come out at 1e-6 and below, at the level of the finite-difference
noise). A perturbation survives a period only through what the flat phases do not reset: the
unactuated tilt ``alpha`` in the tilting phases (a free rotation about a sole edge, whose
duration and end depend on the state), the timing of the contact transitions (touchdown,
tilt onset, lift-off), and the ZMP filter (while it holds the ZMP at a bound, one direction
of the joint accelerations follows the ZMP condition instead of the PD law). The non-zero
multipliers belong to these; their eigenvectors (in ``(beta, beta_dot)``) say which. All
``|lambda| < 1`` means the periodic walk is (locally) asymptotically stable; the multipliers
do not depend on the section's phase or coordinates (up to numerical error).

Finite differences and their convergence. The Jacobian is computed by central differences
with step ``eps`` (rad and rad/s); a column whose two perturbed runs do not both keep the base
run's event structure (the mode at every control instant and the sequence of events with
their kinds) uses the one-sided difference of the side that keeps it, and a column with
neither side keeping it is retried with ``eps / 4`` (up to :data:`MAX_HALVINGS` times) - a
difference across a jump measures the jump, not the derivative. ``converged``: the moduli of the
multipliers at ``eps`` and at ``eps / 4`` agree to ``CONVERGENCE_RTOL`` (relative) or
``CONVERGENCE_ATOL`` times the largest modulus (at least 1; absolute, for the ~0 ones, whose
finite-difference noise scales with the size of the Jacobian).

Measured (walk.toml, hybrid engine, ``tiltbot analyze walk --json``): the corrected walk
settles onto a period-1 orbit about five cycles after the standing start (section residuals
0.53, 0.013, 0.022, 0.021, 0.0068, 4e-5, 2.5e-7), so the default section is that of the
seventh cycle (``cycles = HYBRID_CYCLES = 6``), its phase the middle of the longest flat
stance of the reference foot (0.485 s). There the residual is 2.5e-7 before and 1.4e-14 after
two Newton steps; one multiplier is 6.0e-3 (mostly the stance ankle rate beta1_dot), the other
nine are below 1.1e-8 (below 3.2e-8 at ``eps / 4``): stable. They are ~0 because the orbit
resets each period: the joints contract through the PD gains and the flat stance at the
section leaves no free tilt. (An earlier gait, with a 5 cm margin, had one converged
multiplier of 9.42, the ankle rate carried from step to step by unplanned heel tilts, and
never settled.)

Touchdown section (``engine="mujoco"``, :class:`ReturnMap`). The MuJoCo closed loop is cut
where the opposite foot comes down to land: the sole centre of the opposite foot (site
``opp_sole``) passing *downwards* through the height ``H`` (default 5 mm), only the first such
crossing of a cycle (a crossing at least half a period after the last one, the foot having
swung with both sole edges above :data:`ARM_HEIGHT` in between). The crossing is located
between two control steps by linear interpolation of the state in the sole height (both rows
are before the touchdown, so no contact force acts between them). Section coordinates (13
reported, 12 independent): ``(phase, alpha, alpha_dot, e_1..e_5, e_dot_1..e_dot_5)`` with
``phase`` the crossing time minus the start of its cycle, ``alpha``, ``alpha_dot`` the
stance foot's tilt and rate, ``e``, ``e_dot`` the joint tracking errors. Left out: ``xi``.
Fixed by constraints: the stance foot stands on its toe edge without slipping (fixes ``eta``,
``xi_dot``, ``eta_dot``); MuJoCo's soft contact leaves a small penetration and edge velocity,
kept at their fixed-point values (assumption: fast contact states). The section condition
fixes ``alpha`` given the other coordinates, so the differences run over the 12 coordinates
:data:`FREE` and :meth:`ReturnMap.lift` solves the section condition for ``alpha``.
Measured (walk.toml): the multipliers do not converge as ``eps`` shrinks (max ``|lambda|``
~6e2 at eps 1e-4, ~4e1 at 3e-3, ~7 at 1e-2, ~6 at 3e-2): MuJoCo's return map is not smooth at
these scales (contact onset, the controller's mode switches and the filter's switching fall
on the 1 ms grid, and the soft contact bounces), so it establishes nothing about stability;
``converged`` reports that.

Fixed point: simulate ``cycles`` periods from the scenario's start (as ``tiltbot run``), take
the section state there, then Newton steps on ``P(x) - x`` with the finite-difference Jacobian
(kept only if they shrink the residual); the multipliers are those of the Jacobian at the last
point, whose residual ``|P(x) - x|`` is reported.
"""

from __future__ import annotations

import copy
import json
import math
import multiprocessing
import os
import typing

import mujoco
import numpy as np

HELP = "Poincare map of a periodic gait: fixed point and Floquet multipliers"
SECTION_HEIGHT = 0.005  # m: height of the opposite sole centre that defines the section
# m: both edges of the opposite sole must have been this high (the foot swinging, not tilted
# on an edge as a stance foot) since the last crossing before a downward crossing counts
ARM_HEIGHT = 0.02
NAMES = (["phase", "alpha", "alpha_dot"] + [f"e{i}" for i in range(1, 6)]
         + [f"e{i}_dot" for i in range(1, 6)])
FREE = np.array([0, 2] + list(range(3, 13)))  # the 12 perturbed coordinates (alpha left out)
HALF_FOOT = 0.1  # l_f / 2, m
ENGINES = ("hybrid", "mujoco")
# s after the start of the cycle: the stroboscopic section. None: the middle of the longest flat
# stance (z = 2) of the reference foot in the section's cycle of the scenario's hybrid rollout
# (:func:`flat_stance_phase`).
PHASE = None
# cycles simulated from the standing start before the hybrid section (walk.toml: the section
# state settles to ~1e-6 by the fifth cycle, measured; README)
HYBRID_CYCLES = 6
STROBE_NAMES = [f"beta{i}" for i in range(1, 6)] + [f"beta{i}_dot" for i in range(1, 6)]
DEFAULT_EPS = {"hybrid": 1e-6, "mujoco": 1e-2}
MAX_HALVINGS = 3
CONVERGENCE_RTOL = 0.05
CONVERGENCE_ATOL = 1e-3
NEWTON_FRACTIONS = (1.0, 0.5, 0.25, 0.125, 0.0625)


def fd_jacobian(f: typing.Callable[[np.ndarray], np.ndarray], x, eps: float = 1e-5
                ) -> np.ndarray:
    """Jacobian ``(m, n)`` of ``f: (n,) -> (m,)`` at ``x`` (n,) by central differences
    ``(f(x + eps_i e_i) - f(x - eps_i e_i)) / (2 eps_i)``; exact for affine ``f``, error
    O(eps^2). ``eps``: a positive scalar or (n,) per-coordinate steps."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError(f"x must be a finite 1-d array, got shape {x.shape}; pass the state")
    e_arr = np.broadcast_to(np.asarray(eps, dtype=float), x.shape) if not isinstance(
        eps, (str, bytes)) else None
    if e_arr is None or not (np.all(np.isfinite(e_arr)) and np.all(e_arr > 0)):
        raise ValueError(f"eps must be a positive finite number (or one per coordinate), "
                         f"got {eps!r}")
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = e_arr[i]
        cols.append((np.asarray(f(x + e), float) - np.asarray(f(x - e), float))
                    / (2 * e_arr[i]))
    return np.stack(cols, axis=1)


def floquet_multipliers(J: np.ndarray) -> np.ndarray:
    """Eigenvalues (n,) complex of the return map's Jacobian ``J`` (n, n), by decreasing
    modulus."""
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != J.shape[1] or not np.all(np.isfinite(J)):
        raise ValueError(f"J must be a finite square matrix, got shape {J.shape}")
    lam = np.linalg.eigvals(J)
    return lam[np.argsort(-np.abs(lam), kind="stable")]


class GaitFell(ValueError):
    """The robot fell (or never reached the section) while the return map was evaluated."""


class ReturnMap:
    """The touchdown Poincare map of a periodic key-pose scenario in MuJoCo (module docstring).

    Args:
      model: a compiled tiltbot model.
      scenario: a scenario whose trajectory is periodic (``trajectory.loop_from`` set).
      height: section height ``H`` of the opposite sole centre, m.

    Attributes:
      period: T, s; t_loop: time at which the periodic cycle starts (``t_start`` plus the legs
      before ``loop_from``), s; dt: control step, s; base: the fixed point's contact data used
      by :meth:`lift` (set by :func:`analyze`).
    """

    def __init__(self, model: mujoco.MjModel, scenario, height: float = SECTION_HEIGHT):
        from tiltbot_mj.sim import rollout
        from tiltbot_mj.contact.classifier import ContactClassifier
        self.scenario = scenario
        self.m, self.dt, self.nstep = rollout.prepare_model(model, scenario)
        self.traj = scenario.trajectory_obj()
        period = self.traj.period() if hasattr(self.traj, "period") else math.inf
        if not math.isfinite(period):
            raise ValueError("the scenario's trajectory is not periodic; set "
                             "trajectory.loop_from for a gait")
        if not (isinstance(height, (int, float)) and 0 < height < 0.05):
            raise ValueError(f"height must be in (0, 0.05) m, got {height!r}")
        self.height = float(height)
        self.period = float(period)
        self.t_loop = _loop_start(self.traj)
        self.t0 = self.t_loop  # kept for callers of the stroboscopic version
        self.cls = ContactClassifier(self.m)
        self._sole = self.m.site("opp_sole").id
        self._opp_edges = [self.m.site("opp_edge_neg").id, self.m.site("opp_edge_pos").id]
        self._toe = self.m.site("ref_edge_pos").id
        self._frac = copy.copy(self.m)
        self.base = None
        self.t_ref = None

    # ------------------------------------------------------------------ closed-loop stepping

    def _loop(self, q, qd, t_begin: float, n_steps: int, watch=None):
        """Closed loop from ``(q, qd)`` at ``t_begin``: an optional fractional first step to
        the control grid (``k dt``), then ``n_steps`` control steps as in
        :mod:`tiltbot_mj.rollout`. ``watch(k, t, d)`` is called on every row (after
        ``mj_step1``, state at ``t``) and stops the loop by returning True.
        Returns ``(d, t, fell)``."""
        from tiltbot_mj.sim import rollout
        m = self.m
        d = mujoco.MjData(m)
        d.qpos[:] = q
        d.qvel[:] = qd
        ctrl = rollout.make_controller(m, self.scenario)
        d.time = t_begin
        mujoco.mj_forward(m, d)
        z_prev = self.cls.classify(d).z
        t = float(t_begin)
        g = math.ceil(t / self.dt - 1e-9) * self.dt
        with np.errstate(over="ignore", invalid="ignore"):
            if g - t > 1e-12:                      # fractional step to the control grid
                self._frac.opt.timestep = g - t
                mujoco.mj_step1(self._frac, d)
                if watch is not None and watch(-1, t, d):
                    return d, t, False
                d.ctrl[:] = ctrl.step(t, d, z_prev)
                mujoco.mj_step2(self._frac, d)
                mujoco.mj_rnePostConstraint(self._frac, d)
                cs = self.cls.classify(d)
                z_prev = cs.z
                t = g
            k0 = int(round(t / self.dt))  # t is on the grid: t = k0 dt
            for k in range(n_steps):
                t = (k0 + k) * self.dt       # as rollout.py's times (no accumulated rounding)
                d.time = t
                mujoco.mj_step1(m, d)
                if watch is not None and watch(k, t, d):
                    return d, t, False
                d.ctrl[:] = ctrl.step(t, d, z_prev)
                mujoco.mj_step2(m, d)
                mujoco.mj_rnePostConstraint(m, d)  # as rollout.py (same numbers)
                cs = self.cls.classify(d)
                if cs.ground_contact or not np.all(np.isfinite(d.qpos)):
                    return d, t, True
                z_prev = cs.z
                for _ in range(self.nstep - 1):
                    mujoco.mj_step(m, d)
            t = (k0 + n_steps) * self.dt
        return d, t, False

    def simulate(self, q, qd, t_begin: float, n_steps: int):
        """Deterministic closed loop from ``(q, qd)`` (each (8,)) at time ``t_begin`` for
        ``n_steps`` control steps. Returns ``(q, qd, z, fell)`` at the end (``t_begin + n dt``
        when ``t_begin`` is on the control grid)."""
        d, t, fell = self._loop(q, qd, t_begin, n_steps)
        if not fell:
            d.time = t
            mujoco.mj_forward(self.m, d)
        return d.qpos.copy(), d.qvel.copy(), self.cls.classify(d).z, fell

    def next_crossing(self, q, qd, t_begin: float, t_min: float, t_max: float):
        """The first downward crossing of the section after ``t_min`` (the opposite sole
        both edges having been above :data:`ARM_HEIGHT` after ``t_min`` first), from ``(q, qd)`` at ``t_begin``.

        Returns ``(t, q, qd, z)``: the interpolated crossing time (s), state (8,), (8,) and the
        mode of the row before it. Raises :class:`GaitFell` on a fall or no crossing by
        ``t_max``."""
        H = self.height
        st = {"prev": None, "armed": False, "hit": None}

        def watch(k, t, d):
            h = d.site_xpos[self._sole, 2]
            row = (t, d.qpos.copy(), d.qvel.copy(), h)
            prev = st["prev"]
            st["prev"] = row
            if t < t_min:
                return False
            if d.site_xpos[self._opp_edges, 2].min() > ARM_HEIGHT:
                st["armed"] = True
            if st["armed"] and prev is not None and prev[3] > H >= h:
                st["hit"] = (prev, row)
                return True
            return False

        n = int(math.ceil((t_max - t_begin) / self.dt)) + 2
        d, t, fell = self._loop(q, qd, t_begin, n, watch)
        if fell:
            raise GaitFell(f"the robot fell at t = {t:.3f} s before the next touchdown; the "
                           "gait has no periodic orbit here (try a smaller --eps)")
        if st["hit"] is None:
            raise GaitFell(f"no touchdown of the opposite foot between t = {t_min:.3f} and "
                           f"{t_max:.3f} s; the scenario is not a walk with alternating feet")
        (t0, q0, qd0, h0), (t1, q1, qd1, h1) = st["hit"]
        s = (h0 - H) / (h0 - h1)
        dd = mujoco.MjData(self.m)
        dd.qpos[:] = q0
        mujoco.mj_kinematics(self.m, dd)
        z = None
        return (t0 + s * (t1 - t0), q0 + s * (q1 - q0), qd0 + s * (qd1 - qd0), z)

    # ------------------------------------------------------------------ coordinates

    def section_state(self, t: float, q, qd) -> np.ndarray:
        """Section coordinates (13,) ``(phase, alpha, alpha_dot, e, e_dot)`` of the state
        ``(q, qd)`` (8,), (8,) at time ``t`` (module docstring); ``phase`` relative to the
        cycle start nearest below ``t`` (or to ``t_ref`` once set)."""
        bd, bdd, _ = self.traj(t)
        ref = self.t_ref if self.t_ref is not None else self.t_loop + self.period * math.floor(
            (t - self.t_loop) / self.period)
        return np.concatenate([[t - ref, q[2], qd[2]], q[3:] - bd, qd[3:] - bdd])

    def _toe_point(self, q):
        a = q[2]
        return np.array([q[0] + HALF_FOOT * math.cos(a), q[1] + HALF_FOOT * math.sin(a)])

    def set_base(self, t: float, q, qd) -> None:
        """Fix the contact data of :meth:`lift` (toe penetration and toe velocity) and the
        phase origin from a section state ``(t, q, qd)`` (the fixed point's)."""
        a, ad = q[2], qd[2]
        toe = self._toe_point(q)
        v = np.array([qd[0] - HALF_FOOT * math.sin(a) * ad, qd[1] + HALF_FOOT * math.cos(a) * ad])
        self.base = {"toe": toe, "toe_vel": v, "alpha": float(a)}
        self.t_ref = self.t_loop + self.period * math.floor((t - self.t_loop) / self.period)

    def lift(self, x) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t, q, qd)`` of the section coordinates ``x`` (12,) ``(phase, alpha_dot, e,
        e_dot)``: ``alpha`` solved from the section condition with the toe edge at the fixed
        point's place (module docstring)."""
        from scipy.optimize import brentq
        x = np.asarray(x, float)
        if x.shape != (FREE.size,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x must be {FREE.size} finite numbers (phase, alpha_dot, e, "
                             f"e_dot), got shape {x.shape}")
        if self.base is None:
            raise ValueError("ReturnMap.set_base must be called first (a fixed-point guess)")
        t = self.t_ref + x[0]
        bd, bdd, _ = self.traj(t)
        beta, beta_dot = bd + x[2:7], bdd + x[7:12]
        toe = self.base["toe"]
        d = mujoco.MjData(self.m)

        def q_of(a):
            return np.concatenate([[toe[0] - HALF_FOOT * math.cos(a),
                                    toe[1] - HALF_FOOT * math.sin(a), a], beta])

        def h(a):
            d.qpos[:] = q_of(a)
            mujoco.mj_kinematics(self.m, d)
            return d.site_xpos[self._sole, 2] - self.height

        a0 = self.base["alpha"]
        lo, hi = a0 - 0.2, a0 + 0.2
        if h(lo) * h(hi) > 0:
            raise GaitFell("the section condition has no tilt alpha near the fixed point's "
                           "for this state (perturbation too large; try a smaller --eps)")
        a = brentq(h, lo, hi, xtol=1e-14, rtol=1e-14)
        ad = x[1]
        v = self.base["toe_vel"]
        qd = np.concatenate([[v[0] + HALF_FOOT * math.sin(a) * ad,
                              v[1] - HALF_FOOT * math.cos(a) * ad, ad], beta_dot])
        return t, q_of(a), qd

    def __call__(self, x) -> np.ndarray:
        """``P(x)`` (12,): the free section coordinates at the next touchdown of the same
        foot, one cycle after the section state ``x`` (12,); the phase is taken relative to
        the next cycle's start (so a fixed point has ``P(x) = x``)."""
        t, q, qd = self.lift(x)
        tc, qc, qdc, _ = self.next_crossing(q, qd, t, t + 0.5 * self.period,
                                            t + 1.5 * self.period)
        full = self.section_state(tc, qc, qdc)
        full[0] -= self.period
        return full[FREE]


def find_fixed_point(rm: ReturnMap, cycles: int = 6, seed: int = 0):
    """Simulate ``cycles`` cycles from the scenario's initial state in one closed loop (as
    ``tiltbot run``) and collect the section crossings. Returns ``(t, q, qd, history)``: the
    last crossing (time, state (8,), (8,)) and the section coordinates (cycles, 13) of every
    crossing (phase relative to its own cycle)."""
    from tiltbot_mj.sim import rollout
    q, qd = rollout.initial_state(rm.m, rm.scenario, seed)
    if rm.scenario.initial.place == "ref_flat" and rm.scenario.initial.clearance == 0.0:
        q[1] -= rollout.STAND_SINK
    H = rm.height
    st = {"prev": None, "armed": False, "hits": [], "t_min": rm.t_loop}

    def watch(k, t, d):
        h = d.site_xpos[rm._sole, 2]
        row = (t, d.qpos.copy(), d.qvel.copy(), h)
        prev, st["prev"] = st["prev"], row
        if t < st["t_min"]:
            return False
        if d.site_xpos[rm._opp_edges, 2].min() > ARM_HEIGHT:
            st["armed"] = True
        if st["armed"] and prev is not None and prev[3] > H >= h:
            s = (prev[3] - H) / (prev[3] - h)
            st["hits"].append((prev[0] + s * (t - prev[0]), prev[1] + s * (row[1] - prev[1]),
                               prev[2] + s * (row[2] - prev[2])))
            st["armed"] = False
            st["t_min"] = st["hits"][-1][0] + 0.5 * rm.period  # the first touchdown a cycle
            return len(st["hits"]) >= cycles
        return False

    n = int(math.ceil((rm.t_loop + (cycles + 1.5) * rm.period) / rm.dt))
    d, t_end, fell = rm._loop(q, qd, 0.0, n, watch)
    if fell or len(st["hits"]) < cycles:
        raise GaitFell(f"the gait {'fell' if fell else 'stopped landing'} at t = {t_end:.3f} s "
                       f"after {len(st['hits'])} touchdowns; it has no stable periodic orbit "
                       "with these settings")
    hist = np.array([rm.section_state(*h) for h in st["hits"]])
    t, q, qd = st["hits"][-1]
    return t, q, qd, hist


def analyze_mujoco(model, scenario, eps: float = DEFAULT_EPS["mujoco"], cycles: int = 6,
                   newton: int = 2, height: float = SECTION_HEIGHT) -> dict:
    """Fixed point and Floquet multipliers of the touchdown map in MuJoCo (module docstring).

    ``eps`` is the finite-difference step in the joint errors (rad, rad/s); the phase (s)
    and ``alpha_dot`` (rad/s) get the same number.

    ``converged``: the moduli at ``eps`` and ``eps / 4`` agree (as for the hybrid engine);
    ``stable`` needs it.

    Returns a dict: ``engine``, ``section``, ``fixed_point`` (13,) ``(phase, alpha, alpha_dot, e, e_dot)``,
    ``coordinates`` (their names), ``free`` (the 12 perturbed ones), ``floquet_multipliers``
    [[re, im], ...] (12), ``moduli``, ``stable`` (all |lambda| < 1), ``residual``
    (``|P(x*) - x*|``), ``period``, ``section_height``, ``eps``, ``cycles``, ``convergence``
    (the distance of consecutive section states of the approach).
    """
    rm = ReturnMap(model, scenario, height)
    t, q, qd, hist = find_fixed_point(rm, cycles)
    rm.set_base(t, q, qd)
    full = rm.section_state(t, q, qd)
    x = full[FREE]
    fx = rm(x)
    res = float(np.linalg.norm(fx - x))
    J = fd_jacobian(rm, x, eps)
    n = FREE.size
    for _ in range(newton):
        try:
            x_new = x - np.linalg.solve(J - np.eye(n), fx - x)
            f_new = rm(x_new)
        except (np.linalg.LinAlgError, ValueError):
            break
        r_new = float(np.linalg.norm(f_new - x_new))
        if not r_new < res:
            break
        x, fx, res = x_new, f_new, r_new
        J = fd_jacobian(rm, x, eps)
    lam = floquet_multipliers(J)
    try:
        lam4 = floquet_multipliers(fd_jacobian(rm, x, eps / 4))
    except GaitFell:
        lam4 = np.full(lam.size, np.nan)
    converged = _moduli_agree(lam, lam4)
    tl, ql, qdl = rm.lift(x)
    fixed = rm.section_state(tl, ql, qdl)
    return {
        "scenario": scenario.name,
        "engine": "mujoco",
        "section": f"touchdown: opposite sole centre descending through {rm.height * 1e3:.1f} mm",
        "coordinates": list(NAMES),
        "free": [NAMES[i] for i in FREE],
        "fixed_point": [float(v) for v in fixed],
        "floquet_multipliers": [[float(v.real), float(v.imag)] for v in lam],
        "moduli": [float(abs(v)) for v in lam],
        "moduli_eps4": [float(abs(v)) for v in lam4],
        "converged": converged,
        "stable": bool(converged and np.all(np.abs(lam) < 1.0)),
        "residual": res,
        "period": rm.period,
        "section_height": rm.height,
        "eps": eps,
        "cycles": cycles,
        "convergence": [float(np.linalg.norm(h1[FREE] - h0[FREE]))
                        for h0, h1 in zip(hist[:-1], hist[1:])],
    }


# ----------------------------------------------------------------------------- hybrid engine

class _ShiftedClock:
    """``torque(t, q, qd, z)`` of a controller whose clock starts at ``t0`` (the hybrid
    simulator starts every run at t = 0); ``last`` passed through for the log."""

    def __init__(self, ctrl, t0: float):
        self.ctrl, self.t0 = ctrl, float(t0)

    def __call__(self, t, q, qd, z):
        return self.ctrl(t + self.t0, q, qd, z)

    @property
    def last(self):
        return self.ctrl.last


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
            raise ValueError("the scenario's trajectory is not periodic; set "
                             "trajectory.loop_from for a gait")
        self.period = float(period)
        self.t_loop = _loop_start(self.traj)
        self.approach = None
        if phase is None:
            phase, self.approach = flat_stance_phase(model, scenario, int(cycle))
        if not (isinstance(phase, (int, float)) and 0 <= phase < period):
            raise ValueError(f"phase must be in [0, {period:g}) s (the period), got {phase!r}")
        n_per = self.period / self.dt
        if abs(n_per - round(n_per)) > 1e-6:
            raise ValueError(f"the period {self.period} s is not a whole number of control "
                             f"steps ({self.dt} s); the stroboscopic map needs one")
        self.n_period = int(round(n_per))
        k0 = round((self.t_loop + phase) / self.dt)
        self.phase = k0 * self.dt - self.t_loop
        self.cycle = int(cycle)
        self.t_s = (k0 + self.cycle * self.n_period) * self.dt
        self.sim = hybrid.HybridSimulator(hybrid.analytic_model(self.m),
                                          mu=hybrid.friction_of(self.m))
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
            return self.sim.simulate(q, qd, periods * self.period, _ShiftedClock(ctrl, self.t_s),
                                     self.dt, 2)

    def evaluate(self, x) -> tuple[np.ndarray, tuple]:
        """``(P(x), structure)``; raises :class:`GaitFell` if the run fails, falls or does not
        end in z = 2."""
        tr = self.run(x)
        if tr.error:
            raise GaitFell(f"hybrid simulation failed: {tr.error}")
        if tr.fell or len(tr.t) != self.n_period + 1:
            raise GaitFell(f"the robot fell at t = {self.t_s + tr.fall_time:.3f} s within one "
                           "period of the section; no periodic orbit here (try a smaller --eps)")
        if tr.z[-1] != 2:
            raise GaitFell(f"the reference foot is in mode z = {int(tr.z[-1])} at the next "
                           "section, not standing flat (z = 2); choose another --phase")
        return np.concatenate([tr.q[-1, 3:], tr.qd[-1, 3:]]), _structure(tr)

    def __call__(self, x) -> np.ndarray:
        return self.evaluate(x)[0]


def _loop_start(traj) -> float:
    """Start (s) of the repeated part of a periodic trajectory: the ``loop_from`` key pose of
    a key-pose trajectory, ``t_start`` of a cosine one."""
    times = getattr(traj, "_times", None)
    if times is not None and getattr(traj, "loop_from", None) is not None:
        return float(times[traj.loop_from])
    return float(traj.t_start)


def _approach_run(model, scenario, duration: float):
    """The scenario's hybrid rollout over ``duration`` s; :class:`GaitFell` if it stops or
    falls (no periodic orbit to cut then)."""
    from tiltbot_mj.sim import rollout
    try:
        log = rollout.run(model, _with_duration(scenario, duration), engine="hybrid")
    except rollout.SimulationDiverged as exc:
        raise GaitFell(f"the hybrid approach run stopped before the section ({exc}); choose "
                       "fewer --cycles") from None
    if log.fell:
        raise GaitFell(f"the gait fell at t = {log.fall_time:.3f} s in the hybrid engine before "
                       "the section; it has no periodic orbit with these settings")
    return log


def flat_stance_phase(model, scenario, cycle: int):
    """``(phase, log)``: the section phase (s after the cycle's start, on the control grid) in
    the middle of the longest flat stance (z = 2) of the reference foot in cycle ``cycle`` of
    the scenario's hybrid rollout, and that rollout (a :class:`tiltbot_mj.log.RolloutLog` up
    to the end of the cycle after it). Raises :class:`GaitFell` if the rollout falls or stops
    before, ValueError if the reference foot never stands flat in that cycle."""
    traj = scenario.trajectory_obj()
    period = float(traj.period())
    t0 = _loop_start(traj) + cycle * period
    log = _approach_run(model, scenario, t0 + 2 * period)
    idx = np.flatnonzero((log.t >= t0 - 1e-9) & (log.t < t0 + period - 1e-9) & (log.z == 2))
    if idx.size == 0:
        raise ValueError(f"the reference foot never stands flat (z = 2) in cycle {cycle}; the "
                         "stroboscopic section is cut in a flat stance, so this gait has none")
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    best = max(runs, key=len)
    dt = float(log.t[1] - log.t[0])
    k = best[len(best) // 2]
    return round(round((float(log.t[k]) - t0) / dt) * dt, 9), log


_POOL_FN = None  # the function evaluated by forked workers (set before the fork)


def _pool_call(x):
    try:
        return _POOL_FN(x)
    except GaitFell as exc:
        return exc


def _worker_signals() -> None:
    """Workers take the default signal handling (the parent handles Ctrl-C and SIGTERM)."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _map(fn, xs, workers: int):
    """``[fn(x) for x in xs]`` (GaitFell results returned, not raised), in ``workers`` forked
    processes when ``workers > 1`` (each run is independent and deterministic)."""
    global _POOL_FN
    _POOL_FN = fn
    try:
        if workers > 1 and len(xs) > 1 and "fork" in multiprocessing.get_all_start_methods():
            pool = multiprocessing.get_context("fork").Pool(min(workers, len(xs)),
                                                            initializer=_worker_signals)
            try:
                return pool.map(_pool_call, list(xs))
            finally:
                pool.close()
                pool.join()
        return [_pool_call(x) for x in xs]
    finally:
        _POOL_FN = None


def structured_jacobian(evaluate, x, eps: float, base_structure, workers: int = 1, f0=None
                        ) -> tuple[np.ndarray, list[str]]:
    """Jacobian ``(m, n)`` of a piecewise smooth map at ``x`` (n,) by differences that stay in
    the base point's smooth piece (module docstring).

    ``evaluate(x) -> (f(x) (m,), structure)``; ``base_structure``: the structure at ``x``.
    Per column: central difference if both ``x +- eps e_i`` keep the structure, else the
    one-sided difference of the side that keeps it (needs ``f(x)``: ``f0`` if given, else
    ``evaluate(x)`` when first needed), else retried with ``eps / 4`` (up to :data:`MAX_HALVINGS` times), else
    NaN. Returns ``(J, kinds)`` with ``kinds[i]`` in ``"central"``, ``"forward"``,
    ``"backward"``, ``"none"`` (with ``"/4"``, ``"/16"``, ... when the step was reduced)."""
    x = np.asarray(x, float)
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise ValueError(f"eps must be a positive finite number, got {eps!r}")
    n = x.size
    f0 = None if f0 is None else np.asarray(f0, float)
    J = [None] * n
    kinds = ["none"] * n
    todo = list(range(n))
    h = float(eps)
    for level in range(MAX_HALVINGS + 1):
        pts = []
        for i in todo:
            e = np.zeros(n)
            e[i] = h
            pts += [x + e, x - e]
        out = _map(evaluate, pts, workers)
        left = []
        for j, i in enumerate(todo):
            p, m_ = out[2 * j], out[2 * j + 1]
            ok_p = not isinstance(p, Exception) and p[1] == base_structure
            ok_m = not isinstance(m_, Exception) and m_[1] == base_structure
            suffix = "" if level == 0 else "/" + str(4 ** level)
            if ok_p and ok_m:
                J[i], kinds[i] = (p[0] - m_[0]) / (2 * h), "central" + suffix
            elif ok_p or ok_m:
                if f0 is None:
                    f0 = np.asarray(evaluate(x)[0], float)
                if ok_p:
                    J[i], kinds[i] = (p[0] - f0) / h, "forward" + suffix
                else:
                    J[i], kinds[i] = (f0 - m_[0]) / h, "backward" + suffix
            else:
                left.append(i)
        todo = left
        if not todo:
            break
        h /= 4
    size = next((c.size for c in J if c is not None), None)
    if size is None:
        size = np.asarray(evaluate(x)[0]).size
    for i in todo:
        J[i] = np.full(size, np.nan)
    return np.stack(J, axis=1), kinds


def _moduli_agree(a, b) -> bool:
    """The moduli of two sets of multipliers agree: sorted, each pair within
    ``CONVERGENCE_RTOL`` relative or ``CONVERGENCE_ATOL * max(1, largest modulus)`` absolute (the
    finite-difference noise of a Jacobian scales with its size)."""
    a, b = np.sort(np.abs(a))[::-1], np.sort(np.abs(b))[::-1]
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return False
    atol = CONVERGENCE_ATOL * max(1.0, float(a[0]), float(b[0]))
    return bool(np.all(np.abs(a - b) <= atol + CONVERGENCE_RTOL * np.maximum(a, b)))


def _workers(workers):
    if workers is None:
        return max(1, min(2, os.cpu_count() or 1))
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return workers


def _modes(vecs, lam) -> list[dict]:
    """Eigenvectors (n, k) in a readable form: for each multiplier its vector's largest
    components (normalised to unit norm, phase of the largest entry removed)."""
    out = []
    for j in range(vecs.shape[1]):
        v = vecs[:, j]
        v = v / v[np.argmax(np.abs(v))]
        v = v / np.linalg.norm(v)
        out.append([[float(c.real), float(c.imag)] for c in v])
    return out


def analyze_hybrid(model, scenario, eps: float = DEFAULT_EPS["hybrid"],
                   cycles: int = HYBRID_CYCLES, newton: int = 2, phase: float | None = PHASE,
                   workers=None) -> dict:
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
    workers = _workers(workers)
    if not (isinstance(cycles, int) and cycles >= 0):
        raise ValueError(f"cycles must be a non-negative integer, got {cycles!r}")
    sm = StroboscopicMap(model, scenario, phase, cycle=cycles)
    # the approach: the scenario's own hybrid rollout up to the section of cycle `cycles`
    # (and one period beyond, for the approach residual); the phase search ran it already
    log = sm.approach
    if log is None or log.t[-1] < sm.t_s + sm.period - 1e-9:
        log = _approach_run(model, scenario, sm.t_s + sm.period)
    ks = [int(round((sm.t_s - c * sm.period) / sm.dt)) for c in range(min(cycles, 3), -2, -1)]
    ks = [k for k in ks if 0 <= k < len(log.t)]
    if log.z[ks[-2]] != 2:
        raise ValueError(f"the reference foot is in mode z = {int(log.z[ks[-2]])} at the "
                         f"section (phase {sm.phase:.3f} s), not flat (z = 2); choose --phase "
                         "in a flat stance of the reference foot")
    X = np.hstack([log.q[ks, 3:], log.qd[ks, 3:]])
    approach = [float(np.linalg.norm(b - a)) for a, b in zip(X[:-1], X[1:])]
    x = X[-2]
    fx, sm.base_structure = sm.evaluate(x)
    res = float(np.linalg.norm(fx - x))

    base = {"x": x, "f": fx, "s": sm.base_structure}

    def jac(x0, h):
        if not np.array_equal(x0, base["x"]):
            f, s0 = sm.evaluate(x0)
            base.update(x=x0, f=f, s=s0)
        return structured_jacobian(sm.evaluate, x0, h, base["s"], workers, f0=base["f"])

    J, kinds = jac(x, eps)
    n = x.size
    newton_log = []
    for _ in range(newton):
        if not np.all(np.isfinite(J)):
            break
        try:
            dx = -np.linalg.solve(J - np.eye(n), fx - x)
        except np.linalg.LinAlgError:
            break
        # damped: the map jumps where an event crosses a control instant, so a full step
        # may land where the linearisation does not hold; halve it until the residual shrinks
        for frac in NEWTON_FRACTIONS:
            try:
                x_new = x + frac * dx
                f_new, _ = sm.evaluate(x_new)
            except ValueError:
                continue
            r_new = float(np.linalg.norm(f_new - x_new))
            if r_new < res:
                break
        else:
            break
        newton_log.append([frac, r_new])
        x, fx, res = x_new, f_new, r_new
        J, kinds = jac(x, eps)
    J4, kinds4 = jac(x, eps / 4)
    if not np.all(np.isfinite(J)):
        raise GaitFell("no column of the Jacobian kept the event structure even at eps / "
                       f"{4 ** MAX_HALVINGS}; try a smaller --eps")
    lam, vecs = np.linalg.eig(J)
    order = np.argsort(-np.abs(lam), kind="stable")
    lam, vecs = lam[order], vecs[:, order]
    lam4 = floquet_multipliers(J4) if np.all(np.isfinite(J4)) else np.full(n, np.nan)
    converged = _moduli_agree(lam, lam4)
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
        "eigenvectors": _modes(vecs, lam),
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


def _with_duration(scenario, duration):
    import dataclasses
    return dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim,
                                                                 duration=float(duration)))


def analyze(model, scenario, engine: str = "hybrid", eps: float | None = None,
            cycles: int | None = None, **options) -> dict:
    """Fixed point and Floquet multipliers of the scenario's gait (module docstring):
    :func:`analyze_hybrid` (default; stroboscopic section) or :func:`analyze_mujoco`
    (touchdown section). ``eps`` and ``cycles`` default per engine (:data:`DEFAULT_EPS`;
    :data:`HYBRID_CYCLES` and 6 cycles)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    if eps is None:
        eps = DEFAULT_EPS[engine]
    if engine == "hybrid":
        return analyze_hybrid(model, scenario, eps=eps,
                              cycles=HYBRID_CYCLES if cycles is None else cycles,
                              **options)
    return analyze_mujoco(model, scenario, eps=eps, cycles=6 if cycles is None else cycles,
                          **options)


# ----------------------------------------------------------------------------- command line

def add_arguments(p) -> None:
    from tiltbot_mj.studies.cmdline import integer as _int, positive_float as _positive_float
    p.add_argument("scenario", metavar="SCENARIO", help="a periodic gait scenario, e.g. walk")
    p.add_argument("--engine", choices=ENGINES, default="hybrid",
                   help="hybrid (default: stroboscopic section, converging differences) or "
                   "mujoco (touchdown section; its differences do not converge)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--eps", type=_positive_float("--eps"), default=None, metavar="E",
                   help="finite-difference step in the section coordinates (default "
                   + ", ".join(f"{k} {v:g}" for k, v in DEFAULT_EPS.items()) + ")")
    p.add_argument("--cycles", type=_int("--cycles", positive=False), default=None, metavar="N",
                   help="cycles simulated towards the fixed point before refining (default "
                   f"hybrid {HYBRID_CYCLES}, mujoco 6)")
    p.add_argument("--newton", type=_int("--newton", positive=False), default=2, metavar="N",
                   help="Newton steps on P(x) - x, each kept only if it lowers the residual "
                   "(default 2)")
    p.add_argument("--phase", type=_positive_float("--phase"), default=PHASE, metavar="S",
                   help="hybrid: section time after the cycle start, s (default: the middle "
                   "of the longest flat stance of the reference foot in that cycle)")
    p.add_argument("--height", type=_positive_float("--height"), default=SECTION_HEIGHT,
                   metavar="H", help="mujoco: section at the opposite sole centre at this "
                   f"height, m (default {SECTION_HEIGHT})")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario key (as for `tiltbot run`)")


def main(args) -> int:
    from tiltbot_mj.studies import cmdline
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.model.mjcf import load_model
    try:
        sc = scn.load(args.scenario, list(args.set or []))
        model = load_model(sc.sim.model)
        opts = dict(newton=args.newton)
        if args.engine == "hybrid":
            opts["phase"] = args.phase
        else:
            opts["height"] = args.height
        out = analyze(model, sc, engine=args.engine, eps=args.eps, cycles=args.cycles, **opts)
    except ValueError as exc:
        raise cmdline.BadInput(str(exc)) from None
    if args.json:
        print(json.dumps(out))
        return cmdline.EXIT_OK
    print(f"{sc.name} ({out['engine']}): period {out['period']:.3f} s, section: "
          f"{out['section']}, residual |P(x*) - x*| = {out['residual']:.2e}")
    print("fixed point:")
    for k, v in zip(out["coordinates"], out["fixed_point"]):
        print(f"  {k:10s} {v:+.5f}")
    print(f"Floquet multipliers (eps {out['eps']:g}; |lambda| at eps/4 beside):")
    for (re, im), mod, m4 in zip(out["floquet_multipliers"], out["moduli"],
                                 out["moduli_eps4"]):
        print(f"  {re:+.3e} {im:+.3e}j   |{mod:.3e}|   |{m4:.3e}|")
    print("converged (eps and eps/4 agree)" if out["converged"] else
          "NOT converged: the multipliers at eps and eps/4 differ; stability not shown")
    print("stable" if out["stable"] else "not stable (some |lambda| >= 1, or not converged)")
    return cmdline.EXIT_OK


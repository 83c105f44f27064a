"""The touchdown return map of a periodic gait in MuJoCo (``tiltbot analyze --engine mujoco``).

The MuJoCo closed loop (:func:`tiltbot_mj.sim.rollout.closed_loop`) is cut where the opposite
foot comes down to land: the sole centre of the opposite foot (site ``opp_sole``) passing
*downwards* through the height ``H`` (default 5 mm), only the first such crossing of a cycle
(a crossing at least half a period after the last one, the foot having swung with both sole
edges above :data:`ARM_HEIGHT` in between). The crossing is located between two control steps
by linear interpolation of the state in the sole height (both rows are before the touchdown,
so no contact force acts between them). Section coordinates (13 reported, 12 independent):
``(phase, alpha, alpha_dot, e_1..e_5, e_dot_1..e_dot_5)`` with ``phase`` the crossing time
minus the start of its cycle, ``alpha``, ``alpha_dot`` the stance foot's tilt and rate, ``e``,
``e_dot`` the joint tracking errors. Left out: ``xi``. Fixed by constraints: the stance foot
stands on its toe edge without slipping (fixes ``eta``, ``xi_dot``, ``eta_dot``); MuJoCo's
soft contact leaves a small penetration and edge velocity, kept at their fixed-point values
(assumption: fast contact states). The section condition fixes ``alpha`` given the other
coordinates, so the differences run over the 12 coordinates :data:`FREE` and
:meth:`ReturnMap.lift` solves the section condition for ``alpha``.

Measured (walk.toml): the multipliers do not converge as ``eps`` shrinks (max ``|lambda|``
~6e2 at eps 1e-4, ~4e1 at 3e-3, ~7 at 1e-2, ~6 at 3e-2): MuJoCo's return map is not smooth at
these scales (contact onset, the controller's mode switches and the filter's switching fall
on the 1 ms grid, and the soft contact bounces), so it establishes nothing about stability;
``converged`` reports that.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from tiltbot_mj.studies import floquet
from tiltbot_mj.studies.floquet import GaitFell, fd_jacobian, floquet_multipliers
from tiltbot_mj.studies.stroboscopic import loop_start

EPS = 1e-2  # default finite-difference step in the joint errors, rad and rad/s
SECTION_HEIGHT = 0.005  # m: height of the opposite sole centre that defines the section
# m: both edges of the opposite sole must have been this high (the foot swinging, not tilted
# on an edge as a stance foot) since the last crossing before a downward crossing counts
ARM_HEIGHT = 0.02
NAMES = (
    ["phase", "alpha", "alpha_dot"]
    + [f"e{i}" for i in range(1, 6)]
    + [f"e{i}_dot" for i in range(1, 6)]
)
FREE = np.array([0, 2] + list(range(3, 13)))  # the 12 perturbed coordinates (alpha left out)
HALF_FOOT = 0.1  # l_f / 2, m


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
        from tiltbot_mj.contact.classifier import ContactClassifier
        from tiltbot_mj.sim import rollout

        self.scenario = scenario
        self.m, self.dt, self.nstep = rollout.prepare_model(model, scenario)
        self.traj = scenario.trajectory_obj()
        period = self.traj.period() if hasattr(self.traj, "period") else math.inf
        if not math.isfinite(period):
            raise ValueError(
                "the scenario's trajectory is not periodic; set trajectory.loop_from for a gait"
            )
        if not (isinstance(height, (int, float)) and 0 < height < 0.05):
            raise ValueError(f"height must be in (0, 0.05) m, got {height!r}")
        self.height = float(height)
        self.period = float(period)
        self.t_loop = loop_start(self.traj)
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
        the control grid (``k dt``), then ``n_steps`` control steps of
        :func:`tiltbot_mj.sim.rollout.closed_loop`, every one integrated. ``watch(k, t, d)`` is
        called on every row (after ``mj_step1``, state at ``t``) and stops the loop by
        returning True. Returns ``(d, t, fell)`` (a divergence counts as a fall)."""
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
        if g - t > 1e-12:  # fractional step to the control grid
            self._frac.opt.timestep = g - t
            run = rollout.closed_loop(
                self._frac,
                d,
                ctrl,
                np.array([t]),
                z0=z_prev,
                forward_last=False,
                classifier=self.cls,
                watch=watch,
            )
            if run.stopped or run.log.fell or run.log.incomplete:
                return d, t, not run.stopped
            z_prev = run.z
            t = g
        k0 = int(round(t / self.dt))  # t is on the grid: t = k0 dt
        times = (k0 + np.arange(n_steps)) * self.dt  # as rollout.py's (no accumulated rounding)
        run = rollout.closed_loop(
            m,
            d,
            ctrl,
            times,
            nstep=self.nstep,
            z0=z_prev,
            forward_last=False,
            classifier=self.cls,
            watch=watch,
        )
        rows = len(run.log.t)
        if run.stopped or run.log.incomplete:
            return d, float(times[rows]), run.log.incomplete
        if run.log.fell:
            return d, float(times[rows - 1]), True
        return d, (k0 + n_steps) * self.dt, False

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
            raise GaitFell(
                f"the robot fell at t = {t:.3f} s before the next touchdown; the "
                "gait has no periodic orbit here (try a smaller --eps)"
            )
        if st["hit"] is None:
            raise GaitFell(
                f"no touchdown of the opposite foot between t = {t_min:.3f} and "
                f"{t_max:.3f} s; the scenario is not a walk with alternating feet"
            )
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
        ref = (
            self.t_ref
            if self.t_ref is not None
            else self.t_loop + self.period * math.floor((t - self.t_loop) / self.period)
        )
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
            raise ValueError(
                f"x must be {FREE.size} finite numbers (phase, alpha_dot, e, "
                f"e_dot), got shape {x.shape}"
            )
        if self.base is None:
            raise ValueError("ReturnMap.set_base must be called first (a fixed-point guess)")
        t = self.t_ref + x[0]
        bd, bdd, _ = self.traj(t)
        beta, beta_dot = bd + x[2:7], bdd + x[7:12]
        toe = self.base["toe"]
        d = mujoco.MjData(self.m)

        def q_of(a):
            return np.concatenate(
                [[toe[0] - HALF_FOOT * math.cos(a), toe[1] - HALF_FOOT * math.sin(a), a], beta]
            )

        def h(a):
            d.qpos[:] = q_of(a)
            mujoco.mj_kinematics(self.m, d)
            return d.site_xpos[self._sole, 2] - self.height

        a0 = self.base["alpha"]
        lo, hi = a0 - 0.2, a0 + 0.2
        if h(lo) * h(hi) > 0:
            raise GaitFell(
                "the section condition has no tilt alpha near the fixed point's "
                "for this state (perturbation too large; try a smaller --eps)"
            )
        a = brentq(h, lo, hi, xtol=1e-14, rtol=1e-14)
        ad = x[1]
        v = self.base["toe_vel"]
        qd = np.concatenate(
            [
                [v[0] + HALF_FOOT * math.sin(a) * ad, v[1] - HALF_FOOT * math.cos(a) * ad, ad],
                beta_dot,
            ]
        )
        return t, q_of(a), qd

    def __call__(self, x) -> np.ndarray:
        """``P(x)`` (12,): the free section coordinates at the next touchdown of the same
        foot, one cycle after the section state ``x`` (12,); the phase is taken relative to
        the next cycle's start (so a fixed point has ``P(x) = x``)."""
        t, q, qd = self.lift(x)
        tc, qc, qdc, _ = self.next_crossing(q, qd, t, t + 0.5 * self.period, t + 1.5 * self.period)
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
            st["hits"].append(
                (
                    prev[0] + s * (t - prev[0]),
                    prev[1] + s * (row[1] - prev[1]),
                    prev[2] + s * (row[2] - prev[2]),
                )
            )
            st["armed"] = False
            st["t_min"] = st["hits"][-1][0] + 0.5 * rm.period  # the first touchdown a cycle
            return len(st["hits"]) >= cycles
        return False

    n = int(math.ceil((rm.t_loop + (cycles + 1.5) * rm.period) / rm.dt))
    d, t_end, fell = rm._loop(q, qd, 0.0, n, watch)
    if fell or len(st["hits"]) < cycles:
        raise GaitFell(
            f"the gait {'fell' if fell else 'stopped landing'} at t = {t_end:.3f} s "
            f"after {len(st['hits'])} touchdowns; it has no stable periodic orbit "
            "with these settings"
        )
    hist = np.array([rm.section_state(*h) for h in st["hits"]])
    t, q, qd = st["hits"][-1]
    return t, q, qd, hist


def analyze_mujoco(
    model,
    scenario,
    eps: float = EPS,
    cycles: int = 6,
    newton: int = 2,
    height: float = SECTION_HEIGHT,
) -> dict:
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
    x, fx, res, (J, _), _ = floquet.newton(
        rm,
        lambda v: (fd_jacobian(rm, v, eps), None),
        x,
        fx,
        (fd_jacobian(rm, x, eps), None),
        newton,
        fractions=(1.0,),
    )
    lam = floquet_multipliers(J)
    try:
        lam4 = floquet_multipliers(fd_jacobian(rm, x, eps / 4))
    except GaitFell:
        lam4 = np.full(lam.size, np.nan)
    converged = floquet.moduli_agree(lam, lam4)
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
        "convergence": [
            float(np.linalg.norm(h1[FREE] - h0[FREE])) for h0, h1 in zip(hist[:-1], hist[1:])
        ],
    }

"""Event-driven simulator of the paper's hybrid model (sections 2.1-2.3), free of MuJoCo.

The hybrid state is zeta = (q, qd, z): ``q = (xi, eta, alpha, beta1..beta5)`` (8,), its
velocity ``qd`` (8,) and the contact mode ``z`` in 0..6 (CONVENTIONS.md), or -1 for double
support (see below). Points are world
``(x, z)``; edges are ordered ``ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos``
(indices 0..3; foot ``f`` owns edges ``2f`` and ``2f + 1``).

Continuous dynamics (eq. 4), per mode
    M(q) qdd + bias(q, qd) = S^T tau + J_c^T lam,      J_c qdd + Jdot_c qd = 0,
solved together as one KKT system for ``qdd`` and ``lam``. The constraints of a mode are
"this point does not move": a tilted foot constrains its tilting edge (2 rows, ``lam`` = the
edge force (f_x, f_z)); a flat foot constrains its neg edge (2 rows) and its angle (1 row,
``lam[2]`` = a couple on the foot, CCW positive); flight has none.
Friction (Coulomb, coefficient ``mu``; option ``slip``, default on when ``mu`` is given): a
contact sticks while its force is inside the cone |f_x| <= mu f_z; when the sticking force
reaches the cone the contact slides (its tangential row is dropped and f_x = -s mu f_z acts
against the slip direction s = +-1, so the KKT matrix is no longer symmetric), and it sticks
again when its slip velocity returns to 0 with a sticking force inside the cone (events
``slip`` / ``stick``, located like the others: mu f_z - |f_x| and s v_x as event functions;
the mode number z does not change). The paper assumes friction always holds; that is
``slip=False`` (or ``mu=None``), with exits of the cone only reported in ``traj.warnings``.
Why sliding is the default: every lift-off with a tangential force leaves the cone just
before its normal force reaches 0 (f_z -> 0 while f_x does not), and with both feet down the
sticking closed chain can need a pulling normal force where no sticking solution exists (the
friction paradox); MuJoCo's feet slide there, and a sticking model chattered without end.
When the simple active-set step below would release an edge that then accelerates into the
ground, the contact state is chosen by enumeration instead (``_Run._lcp``: the contact LCP
with Coulomb friction: kept edges first, then fewest sliding contacts).

Double support (an extension outside the paper's seven modes, which have at most one foot in
contact): both feet in contact, each flat (3 rows) or on one edge (2 rows), their constraints
stacked (4 to 6 rows on 8 coordinates), logged as z = -1 (``tiltbot_mj.log.DOUBLE_SUPPORT``, as
MuJoCo's contact classifier reports it); the torque callable gets ``z = None`` there, as in the
MuJoCo rollout. The KKT matrix is nonsingular iff J_c has full row rank; the rank is checked
(singular values, ``HybridSimulator.constraint_rank``) when double support is entered and at
every control step in it, and a loss of rank (the closed chain between the feet is singular)
ends the run with an error naming the time. It is entered only at impacts (see the impact
map) and left like any contact: a contact edge whose normal force reaches 0 leaves the ground
(a flat foot tilts about its other edge, a foot on one edge lifts off, leaving the other foot's
single-foot mode).

Constraint drift: after every control interval and every event, ``q`` is projected back onto
the mode's position constraints (Newton steps in the metric of M) and ``qd`` onto
``J_c qd = 0`` (the M-orthogonal projection, i.e. a plastic impact of the drift). The drift
is thus reset each millisecond and stays at the integrator's tolerance (tested).

Integration: per control interval (the torque is held, so the dynamics are smooth inside it),
an explicit Runge-Kutta method (``method``, default DOP853) with the step-size control, error
norm and dense output of ``scipy.integrate.solve_ivp``, run by a loop of this module
(:func:`_integrate`) instead of one solve_ivp call per interval: the same steps and roots, less
overhead. One KKT solve per state serves the right-hand side and all event functions (cached on
y); the event values are computed together in one pass; a root is refined on its event alone.
With 1 ms control intervals a DOP853 step spans the whole interval at rtol 1e-10 (its error
estimate there is far below 1), so the tolerances only matter for longer intervals. Other
solve_ivp methods (Radau, BDF, LSODA) go through solve_ivp itself.

Transitions (eq. s_ij = 0), located as solve_ivp's events (``brentq`` root finding on the
dense output, to 4 machine epsilons of time):
- flat -> tilted (smooth, only z changes): the ZMP reaches an edge of the sole. For a flat foot
  the wrench (f_x, f_z, couple) is equivalent to two normal forces at the edges,
  ``n_pos = couple / (x_pos - x_neg)``, ``n_neg = f_z - n_pos`` (the foot is flat, so both edges
  are at z = 0), and ``zmp = (n_neg x_neg + n_pos x_pos) / f_z``. Hence "the ZMP reaches the
  pos edge" is exactly "n_neg reaches 0"; the event functions are n_neg and n_pos.
- contact -> flight (smooth): the normal force of a tilted foot's edge reaches 0 (a flat foot
  always passes through tilted first, except in the measure-zero case n_neg = n_pos = 0).
- touchdown (impact): the height of an edge that is not in contact reaches 0: a swing foot
  landing, a tilted foot rolling down flat, a landing from flight.
- fall (terminal, ``fell=True``): a knee, the hip, or a corner of a foot's top face reaches
  the ground (height <= ``fall_height``); links are straight segments between the joints, so a
  link reaches the ground first at one of its joints (or through its foot).
An edge or force that sits at 0 at the start of a segment (just after a smooth switch) would
trigger its own event again at once; such event functions are offset by a slack
(``touch_slack`` m, ``force_slack`` N), i.e. the transition surface is moved by 1e-9.

Impact map (Grizzle et al. 2001): plastic impact onto the new mode's constraints,
    [M  -J^T] [qd+]   [M qd-]
    [J    0 ] [Lam] = [  0  ],
with the new stance foot alone in contact first (a swing foot landing releases the old stance
foot, as in the paper). Choice of the new mode, first consistent candidate wins (consistent: no
normal impulse pulls on the ground, i.e. every normal impulse >= 0; with sliding friction also
every impulse inside the friction cone; each candidate is tried sticking first, then with its
contacts sliding, Lam_x = -s mu Lam_z, consistent if each slides the way it moves after the
impact and no kinetic energy is gained):
- a tilted foot whose free edge lands: flat on that foot; else (the old edge's impulse would
  pull) tilted about the landing edge (the foot rocks over);
- another foot (or any foot in flight) lands with both edges: flat; else tilted about the edge
  that approaches faster, then about the other; with one edge: tilted about it;
- only if the other foot is in contact (extension): after these single-foot candidates, double
  support of each of them with the other foot's contact, and, for a flat other foot, with each
  of its edges alone. A candidate that releases edges of the other foot is consistent only if
  those edges leave the ground (normal velocity after the impact >= -``release_vtol``; else
  they would penetrate at once: the paper's map applied where it is not consistent is what
  made the stepover chatter). These candidates are first tried with the force condition as
  well (just after the impact no contact force of the candidate below -``force_slack`` and no
  released edge at rest accelerating into the ground), then without it; so the paper's
  exchange of stance feet is kept wherever it is consistent;
- if no candidate is consistent (with friction assumed to hold the impact LCP need not have a
  solution; the real foot would slide) the first one is used, or, if the other foot is in
  contact, the first double support, settled (see Zeno); the impact is flagged
  ``consistent=False`` in its event and ``inconsistent_impact`` in ``traj.warnings``.
After an impact, and at the start of every control interval (the torque changes there), the
mode's forces are checked: the contact edge with the most negative normal force leaves the
ground (a flat foot tilts about its other edge, a tilted foot lifts off), and the forces are
solved again (smooth switches, one edge at a time, at most four times).

Zeno / chattering: two impacts of the same foot, or impacts of the two feet in turn, closer
than ``zeno_dt`` settle (a plastic impact onto the settled mode, event ``kind="zeno_settle"``):
in double support of the landing foot's first candidate and the other foot's contact if the
other foot is in contact (extension: feet that alternate every few microseconds, each impact
releasing the other foot, end in double support), else the landing foot alone (flat if both
of its edges are down). In a settled flat mode or settled double support the release of an
edge needs an edge force below ``-settle_force`` (default 1e-3 of the weight) instead of 0, so
that the chatter cannot restart at once. An edge that lifts off and lands again within
``zeno_dt`` (with friction holding, the edge would have to pull on the ground: the friction
paradox of a sticking edge; the real foot would slide) keeps its tilted contact, flagged
``pulling_contact`` in ``traj.warnings``, until its normal force is positive again. More than ``max_events`` events end the run with an error; so does a step-size
collapse of the integrator (the error names the time and the mode).

Output: every control step (``control_dt``), like the MuJoCo rollout's log; the torque is
computed at the start of each control interval and held over it (zero-order hold).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import typing

import numpy as np
from scipy.integrate import DOP853, RK23, RK45, solve_ivp
from scipy.linalg.lapack import dgesv as _dgesv, dposv as _dposv
from scipy.optimize import brentq

from tiltbot_mj.contact.classifier import mode_from_feet
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT

NQ = 8
NU = 5
MAX_SEGMENTS = 2000  # event segments in one control interval before the run is stopped
EDGE_NAMES = ("ref_edge_neg", "ref_edge_pos", "opp_edge_neg", "opp_edge_pos")
FLIGHT, TILTED, FLAT, DOUBLE = "flight", "tilted", "flat", "double"

DEFAULT_OPTIONS = dict(
    method="DOP853",      # explicit Runge-Kutta of order 8 with dense output (RK45: ~1.4x faster,
                          # differs by up to ~1e-11 rad in smooth runs, ~1e-9 in chatter)
    rtol=1e-10,
    atol=1e-11,
    touch_slack=1e-9,     # m: offset of a touchdown surface for an edge that starts on the ground
    force_slack=1e-9,     # N: offset of a force surface for a force that starts at 0
    touch_tol=1e-8,       # m: edges this close to the ground at a touchdown land together
    start_tol=1e-6,       # m: edges this close to the ground in q0 are in contact (z0=None)
    zeno_dt=2e-4,         # s: impacts of one foot closer than this settle it flat; impacts
                          # of the two feet closer than this settle in double support
    release_vtol=1e-9,    # m/s: a released edge of the other foot may move down this fast
                          # after an impact and still count as leaving the ground
    settle_force=None,    # N: tilt threshold of a settled flat foot (None: 1e-3 of the weight)
    max_events=5000,
    fall_height=0.0,      # m: a knee, the hip or a foot's top corner at or below this is a fall
    mu=None,              # Coulomb friction coefficient (None: infinite, contacts never slide)
    slip=True,            # contacts slide when their sticking force reaches the cone
                          # (False: friction always holds, as in the paper; exits of the cone
                          # are then only reported in traj.warnings)
    stick_vtol=1e-7,      # m/s: a sliding contact this slow is tested for sticking
)


# ============================================================================ modes

@dataclasses.dataclass(frozen=True)
class Mode:
    """A contact mode with its anchor.

    Attributes:
      kind: ``"flight"``, ``"tilted"``, ``"flat"`` (one foot in contact: the paper's seven
        modes) or ``"double"`` (both feet in contact: double support, an extension).
      foot: 0 (reference), 1 (opposite), -1 in flight and double support.
      point: index 0..3 of the constrained edge (the tilting edge; the neg edge when flat).
      anchor: (2,) world (x, z) where that edge is held (z = 0: on the ground).
      angle: the flat foot's angle target (a multiple of 2 pi); NaN otherwise.
      z: the paper's mode number 0..6; -1 (``DOUBLE_SUPPORT``) in double support.
      settled: entered by the Zeno rule (force thresholds ``settle_force``, see the module).
      parts: in double support the two single-foot modes (reference foot first), each
        ``"tilted"`` or ``"flat"``; their constraints are stacked in this order (4 to 6
        rows); empty otherwise.
      slip: friction state of a single-foot contact: 0 sticking (the contact point is held:
        x and z rows), +1 / -1 sliding towards world +x / -x (only the z row; the tangential
        force is ``-slip * mu * f_z``, Coulomb). The mode number z does not depend on it.
    """

    kind: str
    foot: int = -1
    point: int = -1
    anchor: tuple = (math.nan, math.nan)
    angle: float = math.nan
    z: int = 0
    settled: bool = False
    parts: tuple = ()
    slip: int = 0

    @property
    def sliding(self) -> bool:
        """Some contact of this mode slides (``slip`` != 0 here or in a part)."""
        if self.kind == DOUBLE:
            return any(p.slip for p in self.parts)
        return self.slip != 0

    @property
    def edges(self) -> tuple[int, ...]:
        """Edge indices in contact."""
        if self.kind == FLAT:
            return (2 * self.foot, 2 * self.foot + 1)
        if self.kind == TILTED:
            return (self.point,)
        if self.kind == DOUBLE:
            return self.parts[0].edges + self.parts[1].edges
        return ()

    @property
    def ncon(self) -> int:
        """Number of constraint rows (a sliding contact has no tangential row)."""
        if self.kind == DOUBLE:
            return self.parts[0].ncon + self.parts[1].ncon
        return _NCON[self.kind] - (self.slip != 0)

    @property
    def nforce(self) -> int:
        """Length of the force vector ``lam`` in the full layout (tilted (f_x, f_z), flat
        (f_x, f_z, couple), stacked in double support), sliding or not."""
        if self.kind == DOUBLE:
            return _NCON[self.parts[0].kind] + _NCON[self.parts[1].kind]
        return _NCON[self.kind]

    def part(self, foot: int):
        """The single-foot mode of ``foot`` within this mode (None if it is not in contact)."""
        if self.kind == DOUBLE:
            return self.parts[foot]
        if self.kind in (TILTED, FLAT) and self.foot == foot:
            return self
        return None


FLIGHT_MODE = Mode(FLIGHT)


def _parts(mode: Mode) -> tuple:
    """The single-foot modes of ``mode``: () in flight, (mode,) for one foot, its parts in
    double support."""
    if mode.kind == DOUBLE:
        return mode.parts
    if mode.kind == FLIGHT:
        return ()
    return (mode,)


def _with_part(mode: Mode, part: Mode) -> Mode:
    """``mode`` with its single-foot mode of ``part.foot`` replaced by ``part``."""
    if mode.kind != DOUBLE:
        return part
    a, b = mode.parts
    parts = (part, b) if part.foot == a.foot else (a, part)
    return dataclasses.replace(mode, parts=parts)


def _stick(part: Mode, edge_xz) -> Mode:
    """A sticking copy of the single-foot mode ``part``, held where its edge is now."""
    if part.slip == 0:
        return part
    return dataclasses.replace(part, slip=0, anchor=(float(edge_xz[part.point][0]), 0.0))


_NCON = {FLIGHT: 0, TILTED: 2, FLAT: 3}


def _make_double(a: Mode, b: Mode, settled=False) -> Mode:
    """Double support from two single-foot modes of different feet (any order).

    Extension of the paper's seven modes (which have at most one foot in contact): both
    feet's constraints hold together (flat: 3 rows, tilted: 2 rows), z = -1 as in
    :mod:`tiltbot_mj.log` and MuJoCo's contact classifier.
    """
    if a.foot == b.foot or a.kind not in (TILTED, FLAT) or b.kind not in (TILTED, FLAT):
        raise ValueError("double support needs one tilted or flat mode of each foot")
    a, b = (a, b) if a.foot == 0 else (b, a)
    a, b = dataclasses.replace(a, settled=False), dataclasses.replace(b, settled=False)
    return Mode(DOUBLE, z=DOUBLE_SUPPORT, settled=settled, parts=(a, b))


def _combine(parts, settled=False) -> Mode:
    """The mode of a list of 0, 1 or 2 single-foot modes (of different feet)."""
    if not parts:
        return FLIGHT_MODE
    if len(parts) == 1:
        return dataclasses.replace(parts[0], settled=False)
    return _make_double(parts[0], parts[1], settled)


def _foot_name(f):
    return "ref" if f == 0 else "opp"


def _make_tilted(edge: int, edge_xz: np.ndarray) -> Mode:
    """Tilted about ``edge``; left/right from the world x order of the foot's two edges now."""
    foot = edge // 2
    other = edge ^ 1
    side = "left" if edge_xz[edge, 0] < edge_xz[other, 0] else "right"
    feet = (side, "none") if foot == 0 else ("none", side)
    return Mode(TILTED, foot, edge, (float(edge_xz[edge, 0]), 0.0), math.nan,
                mode_from_feet(*feet))


def _make_flat(foot: int, edge_xz: np.ndarray, foot_angle: float, settled=False) -> Mode:
    """Flat on ``foot``, held at its neg edge's current x and the nearest multiple of 2 pi."""
    feet = ("flat", "none") if foot == 0 else ("none", "flat")
    target = 2 * math.pi * round(foot_angle / (2 * math.pi))
    return Mode(FLAT, foot, 2 * foot, (float(edge_xz[2 * foot, 0]), 0.0), target,
                mode_from_feet(*feet), settled)


# ============================================================================ results

@dataclasses.dataclass
class HybridTrajectory:
    """Result of :func:`simulate`, one row per control step (N rows).

    Attributes:
      t: (N,) s. q, qd: (N, 8). tau: (N, 5) N m, applied from the row to the next.
      z: (N,) mode 0..6 at the row (after any event at that instant); -1 in double support.
      zmp: (N,) world x of the ZMP, m, from the contact forces (NaN in flight).
      lam: (N, 4, 2) force of the ground on each edge, world (f_x, f_z), N; for a flat foot the
        tangential force (statically indeterminate) is split in proportion to the normal forces.
      energy: (N,) kinetic + potential energy, J.
      filter_active: (N,) bool, zmp_bounds: (N, 2): from ``torque.last`` when it has them.
      saturated: (N,) bool from ``torque.last`` (False otherwise).
      events: mode transitions at their exact times: dicts with ``t``, ``z_from``, ``z_to``,
        ``kind`` (``tilt``, ``lift_off``, ``touchdown``, ``zeno_settle``, ``initial_impact``,
        ``fall``; ``slip`` and ``stick`` for friction switches, z unchanged, with ``foot``) and
        for impacts ``impulse`` (Lam), ``energy_lost`` (J, >= 0), ``consistent``.
      warnings: dicts (``t``, ``kind``, ``detail``): friction-cone exits, inconsistent impacts.
      fell, fall_time: the run ended in a fall at ``fall_time`` (NaN otherwise).
      error: non-empty if the run stopped early on a numerical failure.
      steps: accepted integrator steps.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    z: np.ndarray
    zmp: np.ndarray
    lam: np.ndarray
    energy: np.ndarray
    filter_active: np.ndarray
    zmp_bounds: np.ndarray
    saturated: np.ndarray
    events: list
    warnings: list
    fell: bool = False
    fall_time: float = math.nan
    error: str = ""
    steps: int = 0
    wall_s: float = 0.0

    def modes(self) -> list[list[float]]:
        """Mode sequence ``[[t_start, z], ...]`` with exact event times."""
        out = [[float(self.t[0]), int(self.z[0])]] if len(self.t) else []
        for e in self.events:
            if e["z_to"] != e["z_from"] and e["kind"] != "fall":
                out.append([float(e["t"]), int(e["z_to"])])
        return out


# ============================================================================ helpers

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


_F64 = np.dtype(np.float64)
_fromiter = np.fromiter
_EMPTY = np.zeros(0)
_EPS = np.finfo(float).eps


def _raw_functions(am) -> dict:
    """The rigid-body functions of ``am`` on plain lists of floats, returning flat sequences.

    For :class:`tiltbot_mj.analytic.AnalyticModel` these are its generated straight-line
    functions (no input checks: the simulator checks q0, qd0 and the torque once, and the
    integrator rejects a step with a non-finite state). Any other model with the same public
    interface (e.g. :class:`tiltbot_mj.mjdynamics.MujocoDynamics`) is wrapped.
    Keys: mm (64,) row-major M, bias (8,), ep (8,) edges (4, 2) flat, ej (64,) edge Jacobians
    (4, 2, 8) flat, eb (8,) edge Jdot qd, fa (2,) foot angles, jp (10,) joints (5, 2) flat,
    ke, pe (floats).
    """
    try:
        from tiltbot_mj.model.analytic import AnalyticModel
    except ImportError:  # pragma: no cover - the analytic model is part of the package
        AnalyticModel = None
    if AnalyticModel is not None and type(am) is AnalyticModel:
        return dict(mm=am._mass_matrix, bias=am._bias, ep=am._edge_positions,
                    ej=am._edge_jacobians, eb=am._edge_bias, fa=am._foot_angles,
                    jp=am._joint_positions, ke=am._kinetic_energy, pe=am._potential_energy)

    def flat(fn):
        return lambda *a: np.asarray(fn(*(np.asarray(x, float) for x in a)), float).ravel()

    return dict(mm=flat(am.mass_matrix), bias=flat(am.bias), ep=flat(am.edge_positions),
                ej=flat(am.edge_jacobians), eb=flat(am.edge_bias), fa=flat(am.foot_angles),
                jp=flat(am.joint_positions),
                ke=lambda q, qd: am.kinetic_energy(np.asarray(q, float), np.asarray(qd, float)),
                pe=lambda q: am.potential_energy(np.asarray(q, float)))


class _Tableau:
    """Butcher tableau, error estimator and dense output of one of scipy's explicit
    Runge-Kutta methods (``RK23``, ``RK45``, ``DOP853``), for :func:`_integrate`."""

    METHODS = {"RK23": RK23, "RK45": RK45, "DOP853": DOP853}

    def __init__(self, name):
        c = self.METHODS[name]
        self.name = name
        self.n = int(c.n_stages)
        self.A = [np.array(c.A[s, :s], float) for s in range(self.n)]
        self.B = np.array(c.B, float)
        self.C = np.array(c.C[:self.n], float)
        self.exponent = -1.0 / (c.error_estimator_order + 1)
        self.dop = name == "DOP853"
        if self.dop:
            self.E3, self.E5, self.D = (np.array(x, float) for x in (c.E3, c.E5, c.D))
            self.A_extra = [np.array(a, float) for a in c.A_EXTRA]
            self.C_extra = np.array(c.C_EXTRA, float)
        else:
            self.E, self.P = np.array(c.E, float), np.array(c.P, float)

    def error_norm(self, K, h, scale):
        """scipy's error norm of the step (accepted when < 1)."""
        if self.dop:
            e5 = (self.E5 @ K) / scale
            e3 = (self.E3 @ K) / scale
            n5, n3 = float(e5 @ e5), float(e3 @ e3)
            if n5 == 0.0 and n3 == 0.0:
                return 0.0
            return abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * len(scale))
        e = (self.E @ K) * h / scale
        return math.sqrt(float(e @ e) / len(scale))

    def dense(self, fun, t_old, t, y_old, y, f_old, f, K, h):
        """Dense output ``sol(t') -> y (16,)`` on [t_old, t] (DOP853: 3 extra stages)."""
        if self.dop:
            Kx = np.empty((self.n + 1 + len(self.A_extra), len(y)))
            Kx[:self.n + 1] = K
            for s, (a, c) in enumerate(zip(self.A_extra, self.C_extra), start=self.n + 1):
                Kx[s] = fun(t_old + c * h, y_old + (a[:s] @ Kx[:s]) * h)
            dy = y - y_old
            F = [dy, h * f_old - dy, 2 * dy - h * (f + f_old)] + list(h * (self.D @ Kx))
            F.reverse()

            def sol(tt):
                x = (tt - t_old) / h
                out = np.zeros_like(y_old)
                for i, fi in enumerate(F):
                    out += fi
                    out *= x if i % 2 == 0 else 1 - x
                return out + y_old
            return sol
        Q = K.T @ self.P

        def sol(tt):
            x = (tt - t_old) / h
            return y_old + h * (Q @ np.cumprod(np.full(Q.shape[1], x)))
        return sol


_TABLEAUS: dict = {}


def _tableau(name):
    if name not in _TABLEAUS:
        _TABLEAUS[name] = _Tableau(name)
    return _TABLEAUS[name]


def _integrate(fun, gfun, t0, t1, y0, direction, terminal, tab, rtol, atol, first_step,
               gone=None):
    """Integrate ``y' = fun(t, y)`` from t0 to t1, stopping at the first terminal event.

    The algorithm of ``scipy.integrate.solve_ivp`` with an explicit Runge-Kutta method (same
    step-size control, error norm, dense output and event location by ``brentq`` on the dense
    output to 4 eps), without its per-call overhead, and with all event functions evaluated
    together: ``gfun(t, y) -> (n_events,)``; ``gone(i, t, y)`` (optional) is event i alone,
    used by the root refinement (a touchdown root needs no contact forces). ``direction`` (n_events,) as solve_ivp's (-1:
    falling zero crossings only, 0: both), ``terminal`` (n_events,) bool.

    Returns ``(status, t, y, steps, t_events, y_events, message)``: status 0 (reached t1),
    1 (terminal event at t), -1 (step size collapsed); t_events / y_events per event.
    """
    t, y = t0, y0
    f = fun(t, y)
    h_abs = first_step
    g = gfun(t, y)
    nev = len(g)
    t_events = [[] for _ in range(nev)]
    y_events = [[] for _ in range(nev)]
    K = np.empty((tab.n + 1, len(y0)))
    A, B, C, n, expo = tab.A, tab.B, tab.C, tab.n, tab.exponent
    steps = 0
    snap = 1e-13 * max(1.0, abs(t1))
    while t < t1:
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        rejected = False
        while True:
            if h_abs < min_step:
                return (-1, t, y, steps, t_events, y_events,
                        "Required step size is less than spacing between numbers.")
            t_new = t + h_abs
            if t_new > t1 - snap:  # (also: do not leave a sliver of a few ulps to t1)
                t_new = t1
            h = t_new - t
            h_abs = abs(h)
            K[0] = f
            for s in range(1, n):
                K[s] = fun(t + C[s] * h, y + (A[s] @ K[:s]) * h)
            y_new = y + (B @ K[:n]) * h
            f_new = fun(t_new, y_new)
            K[n] = f_new
            scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
            err = tab.error_norm(K, h, scale)
            if err < 1:
                factor = 10.0 if err == 0 else min(10.0, 0.9 * err ** expo)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            # also a non-finite error (a state that blew up) rejects the step
            h_abs *= max(0.2, 0.9 * err ** expo) if math.isfinite(err) else 0.2
            rejected = True
        steps += 1
        g_new = gfun(t_new, y_new)
        active = np.nonzero(((g <= 0) & (g_new >= 0) & (direction >= 0))
                            | ((g >= 0) & (g_new <= 0) & (direction <= 0)))[0]
        if active.size:
            sol = tab.dense(fun, t, t_new, y, y_new, f, f_new, K, h)
            if gone is None:
                gone = lambda i, tt, yy: gfun(tt, yy)[i]  # noqa: E731
            roots = np.array([brentq(lambda tt, i=i: gone(i, tt, sol(tt)), t, t_new,
                                     xtol=4 * _EPS, rtol=4 * _EPS) for i in active])
            term = terminal[active]
            stop = math.inf
            if term.any():
                stop = float(np.min(roots[term]))
            for i, r in zip(active, roots):
                if r <= stop:
                    t_events[i].append(float(r))
                    y_events[i].append(sol(r))
            if stop < math.inf:
                return 1, stop, sol(stop), steps, t_events, y_events, "event"
        t, y, f, g = t_new, y_new, f_new, g_new
    return 0, t, y, steps, t_events, y_events, "reached t1"


class _Event:
    """An event function for solve_ivp, with its meaning."""

    def __init__(self, fn, kind, index, terminal=True, direction=-1.0):
        self.fn, self.kind, self.index = fn, kind, index
        self.terminal, self.direction = terminal, direction

    def __call__(self, t, y):
        return self.fn(t, y)


# ============================================================================ simulator

class HybridSimulator:
    """The hybrid model of one robot.

    Args:
      am: the rigid-body model; needs ``mass_matrix(q) (8, 8)``, ``bias(q, qd) (8,)``,
        ``edge_positions(q) (4, 2)``, ``edge_jacobians(q) (4, 2, 8)``, ``edge_bias(q, qd)
        (4, 2)``, ``foot_angles(q) (2,)``, ``foot_angle_jacobians() (2, 8)``,
        ``joint_positions(q) (5, 2)``, ``kinetic_energy``, ``potential_energy`` (the interface
        of :class:`tiltbot_mj.analytic.AnalyticModel`).
      **options: see ``DEFAULT_OPTIONS`` (integrator, tolerances, Zeno threshold, mu, ...).
    """

    def __init__(self, am, **options):
        unknown = set(options) - set(DEFAULT_OPTIONS)
        if unknown:
            raise TypeError(f"unknown option(s) {', '.join(sorted(unknown))}; known: "
                            f"{', '.join(DEFAULT_OPTIONS)}")
        self.am = am
        self.opt = {**DEFAULT_OPTIONS, **options}
        params = getattr(am, "params", None)
        self.foot_height = float(getattr(params, "foot_height", 0.00706))
        m_total = float(getattr(params, "total_mass", 1.026))
        g = float(getattr(params, "gravity", 9.81))
        self.weight = m_total * g
        if self.opt["settle_force"] is None:
            self.opt["settle_force"] = 1e-3 * self.weight
        self._ja = np.asarray(am.foot_angle_jacobians(), float)
        self._S = np.zeros((NQ, NU))
        self._S[3:, :] = np.eye(NU)
        self._fn = _raw_functions(am)
        if self.opt["method"] in _Tableau.METHODS:
            self._tab = _tableau(self.opt["method"])
        else:  # any other solve_ivp method (implicit ones, LSODA): through solve_ivp
            self._tab = None

    # ------------------------------------------------------------------ constraints
    def _jac(self, mode: Mode, q, qd=None):
        """(J_c (k, 8), Jdot_c qd (k,)) of ``mode`` (k = 0, 2 or 3; 4, 5 or 6 in double
        support: the parts' rows stacked, reference foot first)."""
        if mode.kind == FLIGHT:
            return np.zeros((0, NQ)), np.zeros(0)
        if mode.kind == DOUBLE:
            (Ja, ba), (Jb, bb) = (self._jac(m, q, qd) for m in mode.parts)
            return np.vstack([Ja, Jb]), (None if qd is None else np.concatenate([ba, bb]))
        ql = np.asarray(q, float).tolist()
        p = mode.point
        J = _fromiter(self._fn["ej"](ql), _F64, 64)[16 * p:16 * p + 16].reshape(2, NQ)
        b = None
        if qd is not None:
            eb = self._fn["eb"](ql, np.asarray(qd, float).tolist())
            b = np.array([eb[2 * p], eb[2 * p + 1]])
        if mode.slip:  # sliding: only the normal row
            J = J[1:]
            if b is not None:
                b = b[1:]
        if mode.kind == FLAT:
            J = np.vstack([J, self._ja[mode.foot]])
            if b is not None:
                b = np.append(b, 0.0)  # the foot angle is linear in q
        return J, b

    def _cval(self, mode: Mode, q):
        """Position constraint violation of ``mode``, (k,)."""
        if mode.kind == FLIGHT:
            return np.zeros(0)
        if mode.kind == DOUBLE:
            return np.concatenate([self._cval(m, q) for m in mode.parts])
        ql = np.asarray(q, float).tolist()
        e = self._fn["ep"](ql)
        p = mode.point
        c = [e[2 * p + 1] - mode.anchor[1]] if mode.slip else [e[2 * p] - mode.anchor[0],
                                                                  e[2 * p + 1] - mode.anchor[1]]
        if mode.kind == FLAT:
            c.append(self._fn["fa"](ql)[mode.foot] - mode.angle)
        return np.array(c)

    def constraint_rank(self, mode: Mode, q) -> tuple[int, float]:
        """``(rank, smallest singular value)`` of the mode's constraint Jacobian J_c (k, 8).

        The KKT matrix [[M, -J^T], [J, 0]] is nonsingular exactly when J_c has full row rank
        (M is positive definite). Single-foot modes always have it (their rows are the
        coordinates xi, eta, alpha up to a change of variables); double support (5 or 6 rows
        on 8 coordinates) loses it where the closed chain between the feet is singular.
        Rank tolerance: singular values below ``1e-8`` times the largest (J is in m per rad
        and 1 per rad, O(1) entries).
        """
        J, _ = self._jac(mode, q)
        if J.shape[0] == 0:
            return 0, math.inf
        s = np.linalg.svd(J, compute_uv=False)
        return int(np.sum(s > 1e-8 * s[0])), float(s[-1])

    def _mass(self, ql):
        M = _fromiter(self._fn["mm"](ql), _F64, 64)
        M.shape = (NQ, NQ)
        return M

    def _kkt_matrix(self, mode: Mode, ql, M, friction=True):
        """[[M, -W], [J, 0]] of ``mode`` at the list ``ql``, (8 + k, 8 + k) (a fresh array).

        J (k, 8) are the constraint rows; W (8, k) maps the multipliers to generalized forces:
        W = J^T for sticking contacts, and for a sliding one (slip s) its normal column is
        ``(J_z - s mu J_x)^T`` (Coulomb: f_x = -s mu f_z), so the matrix is not symmetric.
        ``friction=False``: W = J^T throughout (the frictionless M-orthogonal projection used
        against drift).
        """
        if mode.kind != DOUBLE and not mode.slip:
            # one sticking foot (the hot path): as few numpy calls as possible
            k = _NCON[mode.kind]
            K = np.zeros((NQ + k, NQ + k))
            K[:NQ, :NQ] = M
            p = mode.point
            J = _fromiter(self._fn["ej"](ql), _F64, 64)[16 * p:16 * p + 16]
            J.shape = (2, NQ)
            K[NQ:NQ + 2, :NQ] = J
            K[:NQ, NQ:NQ + 2] = -J.T
            if k == 3:
                ja = self._ja[mode.foot]
                K[NQ + 2, :NQ] = ja
                K[:NQ, NQ + 2] = -ja
            return K
        k = mode.ncon
        K = np.zeros((NQ + k, NQ + k))
        K[:NQ, :NQ] = M
        ej = _fromiter(self._fn["ej"](ql), _F64, 64)
        mu = self._mu()
        r = NQ
        for part in _parts(mode):
            p = part.point
            J = ej[16 * p:16 * p + 16]
            J.shape = (2, NQ)
            if part.slip:
                K[r, :NQ] = J[1]
                K[:NQ, r] = -(J[1] - part.slip * mu * J[0]) if friction else -J[1]
                r += 1
            else:
                K[r:r + 2, :NQ] = J
                K[:NQ, r:r + 2] = -J.T
                r += 2
            if part.kind == FLAT:
                ja = self._ja[part.foot]
                K[r, :NQ] = ja
                K[:NQ, r] = -ja
                r += 1
        return K

    def _mu(self) -> float:
        mu = self.opt["mu"]
        return math.inf if mu is None else float(mu)

    def _expand(self, mode: Mode, x, mu=None) -> np.ndarray:
        """Multipliers ``x`` (k,) of ``mode``'s rows in the full force layout (``nforce``,):
        a sliding contact's tangential force ``-slip * mu * f_z`` inserted before its f_z
        (``mu`` default: the simulator's)."""
        if not mode.sliding:
            return x
        mu = self._mu() if mu is None else mu
        out, r = [], 0
        for part in _parts(mode):
            if part.slip:
                out += [-part.slip * mu * x[r], x[r]]
                r += 1
            else:
                out += [x[r], x[r + 1]]
                r += 2
            if part.kind == FLAT:
                out.append(x[r])
                r += 1
        return np.array(out)

    def _kkt(self, mode: Mode, ql, qdl, tau_full):
        """KKT solve of eq. (4) on plain lists ``ql``, ``qdl`` (8 floats each) with the
        generalized torque ``tau_full`` = S tau (8,): ``(qdd (8,), lam (nforce,))``, ``lam``
        in the full layout (see ``Mode.nforce``; a sliding contact's f_x = -slip mu f_z).

        Flight: Cholesky solve of M qdd = S tau - bias. Contact: one LU solve of the
        (8 + k)-square KKT system (LAPACK gesv, the routine behind numpy.linalg.solve).
        Raises numpy.linalg.LinAlgError if the matrix is singular.
        """
        fn = self._fn
        M = _fromiter(fn["mm"](ql), _F64, 64)
        M.shape = (NQ, NQ)
        kind = mode.kind
        if kind == FLIGHT:
            r = tau_full - _fromiter(fn["bias"](ql, qdl), _F64, NQ)
            _, x, info = _dposv(M, r)
            if info:
                raise np.linalg.LinAlgError("mass matrix not positive definite")
            return x, _EMPTY
        K = self._kkt_matrix(mode, ql, M)
        eb = fn["eb"](ql, qdl)
        rhs = np.empty(NQ + mode.ncon)
        rhs[:NQ] = tau_full
        rhs[:NQ] -= _fromiter(fn["bias"](ql, qdl), _F64, NQ)
        if kind == DOUBLE or mode.slip:
            r = NQ
            for part in _parts(mode):
                p2 = 2 * part.point
                if not part.slip:
                    rhs[r] = -eb[p2]
                    r += 1
                rhs[r] = -eb[p2 + 1]
                r += 1
                if part.kind == FLAT:
                    rhs[r] = 0.0  # the foot angle is linear in q: its Jdot qd is 0
                    r += 1
        else:
            p2 = 2 * mode.point
            rhs[NQ] = -eb[p2]
            rhs[NQ + 1] = -eb[p2 + 1]
            if kind == FLAT:
                rhs[NQ + 2] = 0.0  # the foot angle is linear in q: its Jdot qd is 0
        _, _, x, info = _dgesv(K, rhs)
        if info:
            raise np.linalg.LinAlgError("singular KKT matrix")
        return x[:NQ], self._expand(mode, x[NQ:])

    def accelerations(self, mode: Mode, q, qd, tau):
        """KKT solve of eq. (4) with ``J qdd + Jdot qd = 0``: returns ``(qdd (8,), lam (k,))``."""
        tau_full = np.zeros(NQ)
        tau_full[3:] = tau
        return self._kkt(mode, np.asarray(q, float).tolist(), np.asarray(qd, float).tolist(),
                         tau_full)

    def edge_forces(self, mode: Mode, q, lam) -> np.ndarray:
        """Ground force on each edge, world (f_x, f_z), (4, 2), from the multipliers ``lam``."""
        return self._edge_forces(mode, self._fn["ep"](np.asarray(q, float).tolist()), lam)

    @staticmethod
    def _edge_forces(mode: Mode, e, lam, f=None) -> np.ndarray:
        """``edge_forces`` with the edge positions ``e`` given flat, (8,)."""
        if f is None:
            f = np.zeros((4, 2))
        if mode.kind == TILTED:
            f[mode.point] = lam
        elif mode.kind == FLAT:
            i, j = 2 * mode.foot, 2 * mode.foot + 1
            n_pos = lam[2] / (e[2 * j] - e[2 * i])
            n_neg = lam[1] - n_pos
            fz = lam[1]
            share = 0.5 if abs(fz) < 1e-300 else n_neg / fz
            f[i] = (lam[0] * share, n_neg)
            f[j] = (lam[0] * (1 - share), n_pos)
        elif mode.kind == DOUBLE:
            a, b = mode.parts
            k = a.nforce
            HybridSimulator._edge_forces(a, e, lam[:k], f)
            HybridSimulator._edge_forces(b, e, lam[k:], f)
        return f

    def zmp(self, mode: Mode, q, lam) -> float:
        """World x of the ZMP for the multipliers ``lam`` (NaN in flight or without load).

        In double support: the centre of the normal edge forces of both feet,
        ``sum(x_k n_k) / sum(n_k)`` (all contact edges are at z = 0), as MuJoCo's measured ZMP.
        """
        if mode.kind == FLIGHT:
            return math.nan
        e = self.am.edge_positions(q)
        if mode.kind == TILTED:
            return float(e[mode.point, 0])
        if mode.kind == DOUBLE:
            f = self._edge_forces(mode, e.ravel().tolist(), lam)
            n = f[:, 1]
            if n.sum() <= 0:
                return math.nan
            return float(n @ e[:, 0] / n.sum())
        if lam[1] <= 0:
            return math.nan
        return float(e[mode.point, 0] + lam[2] / lam[1])

    def impact(self, q, qd_minus, z_plus) -> np.ndarray:
        """Plastic impact onto mode ``z_plus``'s constraints at ``q``: ``qd_plus`` (8,).

        No guard or sign checks (the simulator does those). For a tilted mode the edge
        (left/right of ``z_plus``) is picked by the world x order of the foot's edges at ``q``.
        """
        q = _vec("q", q, NQ)
        qd_minus = _vec("qd_minus", qd_minus, NQ)
        mode = self.mode_of_z(q, z_plus)
        return self._impact(mode, q, qd_minus)[0]

    def mode_of_z(self, q, z) -> Mode:
        """The :class:`Mode` of number ``z`` (0..6, or -1 for double support) at configuration
        ``q``, anchored there. For z = -1 the feet's contacts come from the geometry: edges
        within ``start_tol`` of the ground (both edges of a foot: flat; one: tilted)."""
        if z == DOUBLE_SUPPORT:
            mode = self._mode_from_edges(q, self._edges_on_ground(q))
            if mode.kind != DOUBLE:
                raise ValueError("z = -1 (double support) needs both feet within start_tol of "
                                 "the ground in q; lower the raised foot or pick a mode 0..6")
            return mode
        if z not in range(7):
            raise ValueError(f"z must be a mode number 0..6 or -1 (double support), got {z!r}")
        if z == 0:
            return FLIGHT_MODE
        e = self.am.edge_positions(q)
        foot = 0 if z <= 3 else 1
        if z in (2, 5):
            return _make_flat(foot, e, float(self.am.foot_angles(q)[foot]))
        left = z in (3, 6)
        i, j = 2 * foot, 2 * foot + 1
        neg_is_left = e[i, 0] < e[j, 0]
        edge = i if neg_is_left == left else j
        return _make_tilted(edge, e)

    def _edges_on_ground(self, q, qd=None) -> np.ndarray:
        """(4,) bool: edges within ``start_tol`` of the ground (and not moving up if ``qd``)."""
        e = self.am.edge_positions(q)
        on = e[:, 1] <= self.opt["start_tol"]
        if qd is not None:
            vz = np.einsum("kij,j->ki", self.am.edge_jacobians(q), qd)[:, 1]
            on &= vz <= 1e-9
        return on

    def _mode_from_edges(self, q, on) -> Mode:
        """The mode whose contact edges are ``on`` (4,) bool, anchored at ``q``."""
        e = self.am.edge_positions(q)
        ang = self.am.foot_angles(q)
        parts = []
        for f in (0, 1):
            i, j = 2 * f, 2 * f + 1
            if on[i] and on[j]:
                parts.append(_make_flat(f, e, float(ang[f])))
            elif on[i] or on[j]:
                parts.append(_make_tilted(i if on[i] else j, e))
        return _combine(parts)

    def _impact(self, mode: Mode, q, qd_minus, friction=False):
        """(qd_plus, Lam) of the plastic impact onto ``mode`` (Lam in the full layout).

        Sticking contacts lose their whole velocity (the paper's plastic impact). A sliding
        contact loses its normal velocity only; with ``friction`` its tangential impulse is
        ``-slip * mu * Lam_z`` (Coulomb, used by the touchdown search when no sticking impact
        is consistent), else none (the frictionless M-orthogonal projection that
        :meth:`project` uses against drift)."""
        if mode.kind == FLIGHT:
            return qd_minus.copy(), np.zeros(0)
        ql = np.asarray(q, float).tolist()
        M = self._mass(ql)
        K = self._kkt_matrix(mode, ql, M, friction=friction)
        rhs = np.zeros(NQ + mode.ncon)
        rhs[:NQ] = M @ qd_minus
        _, _, sol, info = _dgesv(K, rhs)
        if info:
            raise np.linalg.LinAlgError("singular impact matrix")
        return sol[:NQ], self._expand(mode, sol[NQ:], mu=None if friction else 0.0)

    def _normal_values(self, mode: Mode, q, lam) -> np.ndarray:
        """Normal components of a force or impulse ``lam`` at the mode's contact edges."""
        if mode.kind == FLIGHT:
            return np.zeros(0)
        f = self.edge_forces(mode, q, lam)
        return f[list(mode.edges), 1]

    def project(self, mode: Mode, q, qd):
        """Project ``(q, qd)`` onto the mode's position and velocity constraints (M metric)."""
        if mode.kind == FLIGHT:
            return q, qd
        q = q.copy()
        for _ in range(6):
            c = self._cval(mode, q)
            if np.max(np.abs(c)) < 1e-14:
                break
            M = self._mass(q.tolist())
            J, _ = self._jac(mode, q)
            MiJt = np.linalg.solve(M, J.T)
            q = q - MiJt @ np.linalg.solve(J @ MiJt, c)
        qd_plus, _ = self._impact(mode, q, qd)
        return q, qd_plus

    # ------------------------------------------------------------------ geometry
    def fall_heights(self, q) -> np.ndarray:
        """Heights (m) of knee1, hip, knee2 and the four top corners of the feet, (7,)."""
        return np.array(self._fall_heights(np.asarray(q, float).tolist()))

    def _fall_heights(self, ql, e=None):
        """``fall_heights`` on a list ``ql`` (edge positions ``e`` flat if known): a list."""
        jp = self._fn["jp"](ql)
        if e is None:
            e = self._fn["ep"](ql)
        a0, a1 = self._fn["fa"](ql)
        h = self.foot_height
        # A top corner is the sole edge + R(foot angle) (0, h_f); its z is + h cos(angle).
        c0, c1 = h * math.cos(a0), h * math.cos(a1)
        return [jp[3], jp[5], jp[7], e[1] + c0, e[3] + c0, e[5] + c1, e[7] + c1]

    def infer_mode(self, q, qd=None) -> Mode:
        """Mode of ``q``: edges within ``start_tol`` of the ground (and, if ``qd`` is given, not
        moving up) are in contact; both edges of a foot mean flat, one means tilted; both feet
        in contact mean double support (z = -1, an extension of the paper's seven modes).

        Raises ValueError if an edge is below the ground.
        """
        tol = self.opt["start_tol"]
        e = self.am.edge_positions(q)
        if np.min(e[:, 1]) < -tol:
            k = int(np.argmin(e[:, 1]))
            raise ValueError(f"{EDGE_NAMES[k]} is {-e[k, 1]:.3g} m below the ground in q0; "
                             "raise eta so that no edge penetrates")
        return self._mode_from_edges(q, self._edges_on_ground(q, qd))

    # ------------------------------------------------------------------ simulation
    def simulate(self, q0, qd0, t_end, torque=None, control_dt=0.001, z0=None
                 ) -> HybridTrajectory:
        """Simulate from ``(q0, qd0)`` for ``t_end`` seconds.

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
        Returns:
          :class:`HybridTrajectory`.
        """
        q0 = _vec("q0", q0, NQ)
        qd0 = _vec("qd0", qd0, NQ)
        if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > 0):
            raise ValueError(f"duration must be a positive finite number of seconds, got {t_end!r}")
        if not (isinstance(control_dt, (int, float)) and math.isfinite(control_dt)
                and 0 < control_dt <= t_end):
            raise ValueError(f"control_dt must be in (0, duration], got {control_dt!r}")
        if torque is not None and not callable(torque):
            raise TypeError(f"torque must be a callable torque(t, q, qd, z) or None, got "
                            f"{type(torque).__name__}")
        return _Run(self, torque).run(q0, qd0, float(t_end), float(control_dt), z0)


class _Run:
    """One simulation run (mutable bookkeeping kept out of the simulator)."""

    def __init__(self, sim: HybridSimulator, torque):
        self.sim, self.am, self.opt = sim, sim.am, sim.opt
        self.torque = torque
        self.events: list = []
        self.warnings: list = []
        self.last_impact = {0: -math.inf, 1: -math.inf}
        self.steps = 0
        self.outside_cone = False
        self.slip_on = bool(self.opt["slip"]) and self.opt["mu"] is not None
        self._fric_mute: set = set()  # feet whose friction event fired without a switch
        self.mu = sim._mu()
        self._cache_key = None
        self._cache_val = None

    # ------------------------------------------------------------------ bookkeeping
    def _event(self, t, z_from, z_to, kind, **extra):
        self.events.append(dict(t=float(t), z_from=int(z_from), z_to=int(z_to), kind=kind,
                                **extra))
        if len(self.events) > self.opt["max_events"]:
            raise _Stop(f"more than {self.opt['max_events']} events by t = {t:.6f} s (mode "
                        f"z = {z_to}, last kind {kind}); chattering that the Zeno rule does not "
                        "catch: raise zeno_dt or max_events")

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
        if not np.all(np.isfinite(u)):
            raise _Stop(f"non-finite torque {u} at t = {t:.6f} s in mode z = {z}")
        return u, getattr(self.torque, "last", None)

    # ------------------------------------------------------------------ forces
    def _forces(self, mode, q, qd, tau):
        """(qdd, lam, edge forces (4, 2)) with a one-entry cache on the state and torque."""
        key = (mode, q.tobytes(), qd.tobytes(), tau.tobytes())
        if key == self._cache_key:
            return self._cache_val
        tau_full = np.zeros(NQ)
        tau_full[3:] = tau
        ql = q.tolist()
        qdd, lam = self.sim._kkt(mode, ql, qd.tolist(), tau_full)
        f = self.sim._edge_forces(mode, self.sim._fn["ep"](ql), lam)
        self._cache_key, self._cache_val = key, (qdd, lam, f)
        return self._cache_val

    def _consistent(self, t, mode, q, qd, tau):
        """Re-pick smoothly while the mode's forces are inconsistent: release the edge with
        the most negative normal force and solve again (an active-set step per edge; a flat
        foot tilts about its other edge, a tilted foot lifts off); with sliding friction, a
        sticking contact outside the cone starts to slide and a sliding contact at rest
        sticks again if it can (:meth:`_friction`). At most 8 steps."""
        for _ in range(8):
            if mode.kind == FLIGHT:
                return mode
            _, lam, f = self._forces(mode, q, qd, tau)
            thr = -self.opt["settle_force"] if mode.settled else -self.opt["force_slack"]
            if mode.kind == TILTED and mode.settled:
                # a kept pulling contact: released once it pushes again
                if f[mode.point, 1] > 0:
                    mode = dataclasses.replace(mode, settled=False)
                return mode
            edges = mode.edges
            worst = edges[0]
            for k in edges[1:]:
                if f[k, 1] <= f[worst, 1]:
                    worst = k
            if f[worst, 1] >= thr:
                new = self._friction(t, mode, q, qd, tau)
                if new is mode:
                    return mode
                mode = new
                continue
            if self.slip_on:
                new = self._lcp(mode, q, qd, tau, thr)
                if new is not None:
                    lost = [k for k in mode.edges if k not in new.edges]
                    kind = (("lift_off" if any(new.part(fo) is None for fo in (0, 1)
                                               if mode.part(fo) is not None) else "tilt")
                            if lost else "slip")
                    self._event(t, mode.z, new.z, kind, zmp=self.sim.zmp(mode, q, lam),
                                edges=[EDGE_NAMES[k] for k in lost],
                                slip=[p.slip for p in _parts(new)])
                    return new
            new, kind = self._release(mode, (worst,), q)
            self._event(t, mode.z, new.z, kind, zmp=self.sim.zmp(mode, q, lam),
                        edges=[EDGE_NAMES[worst]])
            mode = new
        return mode

    def _lcp(self, mode, q, qd, tau, thr):
        """The first force-consistent contact state reachable from ``mode`` at ``(q, qd)``,
        or None (the contact LCP with Coulomb friction, solved by enumeration).

        Candidates: the mode's contact edges kept, or released (a flat foot tilting about
        either edge, a foot lifting off), fewest released edges first; for each, the friction
        states of its contacts (a contact moving tangentially slides the way it moves; one at
        rest sticks or slides either way), fewest sliding contacts first. Consistent: normal
        forces >= ``thr``, sticking forces inside the cone, a sliding contact at rest
        accelerating the way it slides, and every released edge accelerating off the ground.
        Used when the simple active-set step (release the most negative normal force) would
        release an edge that then moves into the ground (with sticking friction such states
        need not have a solution: the friction paradox of the closed chain)."""
        sim, opt = self.sim, self.opt
        e = self.am.edge_positions(q)
        ql, qdl = q.tolist(), qd.tolist()
        ej = _fromiter(sim._fn["ej"](ql), _F64, 64).reshape(4, 2, NQ)
        eb = np.asarray(sim._fn["eb"](ql, qdl), float).reshape(4, 2)
        vtol = opt["stick_vtol"]
        tau_full = np.zeros(NQ)
        tau_full[3:] = tau
        options = []
        for part in _parts(mode):
            opts = [part]
            if part.kind == FLAT:
                i, j = 2 * part.foot, 2 * part.foot + 1
                opts += [dataclasses.replace(_make_tilted(k, e), slip=part.slip)
                         for k in (i, j)]
            opts.append(None)
            options.append(opts)
        combos = sorted(itertools.product(*options),
                        key=lambda c: sum(len(p.edges) for p in c if p is not None),
                        reverse=True)
        for combo in combos:
            kept = [p for p in combo if p is not None]
            if not kept:
                continue  # flight needs no forces; the event loop finds it by itself
            released = [k for k in mode.edges
                        if not any(k in p.edges for p in kept)]
            frics = []
            for p in kept:
                v = float(ej[p.point, 0] @ qd)
                frics.append([int(np.sign(v))] if abs(v) > vtol else [0, -1, 1])
            for slips in sorted(itertools.product(*frics),
                                key=lambda c: sum(1 for s in c if s)):
                parts = [dataclasses.replace(_stick(p, e) if s == 0 else p, slip=s)
                         for p, s in zip(kept, slips)]
                cand = _combine(parts, settled=mode.settled and mode.kind == DOUBLE
                                and len(parts) == 2)
                if cand.kind == DOUBLE and sim.constraint_rank(cand, q)[0] < cand.ncon:
                    continue
                try:
                    qdd, lam = sim._kkt(cand, ql, qdl, tau_full)
                except np.linalg.LinAlgError:
                    continue
                f = sim._edge_forces(cand, sim._fn["ep"](ql), lam)
                if any(f[k, 1] < thr for k in cand.edges):
                    continue
                ok = True
                for p in _parts(cand):
                    fx, fz = self._part_force(f, p)
                    if p.slip == 0:
                        ok = self.mu * fz - abs(fx) >= -opt["force_slack"]
                    elif abs(float(ej[p.point, 0] @ qd)) <= vtol:
                        ok = p.slip * (ej[p.point, 0] @ qdd + eb[p.point, 0]) >= 0
                    if not ok:
                        break
                if ok and released:
                    ok = min(ej[k, 1] @ qdd + eb[k, 1] for k in released) >= 0
                if ok:
                    return cand
        return None

    def _sliding_start(self, mode, q, qd):
        """The initial mode with sliding friction on: a contact whose point moves along the
        ground faster than ``stick_vtol`` in ``qd0`` slides that way (else sticks)."""
        if not self.slip_on:
            return mode
        for part in _parts(mode):
            v = self._slip_velocity(part, q, qd)
            if abs(v) > self.opt["stick_vtol"]:
                mode = _with_part(mode, dataclasses.replace(part, slip=1 if v > 0 else -1))
        return mode

    def _slip_velocity(self, part, q, qd) -> float:
        """World x velocity (m/s) of a single-foot mode's contact point (the same for both
        edges of a flat foot)."""
        p = part.point
        ej = _fromiter(self.sim._fn["ej"](q.tolist()), _F64, 64)
        return float(ej[16 * p:16 * p + 8] @ qd)

    @staticmethod
    def _part_force(f, part):
        """(f_x, f_z) of the ground on the single-foot mode ``part`` (its edges summed)."""
        ks = part.edges
        return sum(f[k, 0] for k in ks), sum(f[k, 1] for k in ks)

    def _cone_slip(self, fx, fz, forced=False) -> int:
        """Slip direction (+-1) a sticking contact with force (f_x, f_z) takes: against its
        force if that leaves the cone (``mu f_z - |f_x| < -force_slack``, or at once when
        ``forced``) while it is loaded; 0 if it keeps sticking."""
        if fz > 0 and (forced or self.mu * fz - abs(fx) < -self.opt["force_slack"]):
            return -1 if fx > 0 else 1
        return 0

    def _friction(self, t, mode, q, qd, tau, foot=None):
        """One Coulomb friction step: the new mode, or ``mode`` itself if nothing changes.

        A sticking contact whose force leaves the cone (``mu f_z - |f_x| < -force_slack``)
        starts to slide against its force (slip = -sign f_x, so f_x is continuous); a sliding
        contact at rest (slip velocity, signed, <= ``stick_vtol``) sticks if its sticking
        force is inside the cone, else slides the way that force cannot hold. ``foot``: the
        foot whose friction event fired; its switch is made without the thresholds (a sliding
        contact whose velocity reversed and cannot stick slides the other way, friction
        against the new velocity). Logged as events ``slip`` / ``stick`` (z unchanged).
        """
        if not self.slip_on:
            return mode
        mu, slack = self.mu, self.opt["force_slack"]
        _, _, f = self._forces(mode, q, qd, tau)
        for part in _parts(mode):
            if part.kind == TILTED and part.settled:
                continue  # a kept pulling contact (Zeno rule): released by its normal force
            fx, fz = self._part_force(f, part)
            forced = part.foot == foot
            if part.slip == 0:
                s = self._cone_slip(fx, fz, forced)
                if s:
                    self._event(t, mode.z, mode.z, "slip", foot=part.foot, slip=s,
                                ratio=float(abs(fx) / fz))
                    return _with_part(mode, dataclasses.replace(part, slip=s))
                continue
            v = self._slip_velocity(part, q, qd)
            if not forced and part.slip * v > self.opt["stick_vtol"]:
                continue
            stuck = _with_part(mode, _stick(part, self.am.edge_positions(q)))
            _, _, f2 = self._forces(stuck, q, qd, tau)
            fx2, fz2 = self._part_force(f2, part)
            if mu * fz2 - abs(fx2) >= -slack:
                self._event(t, mode.z, mode.z, "stick", foot=part.foot, v=v)
                return stuck
            # cannot stick: slide against the force that sticking would need; after a
            # reversal of the slip velocity (the event fired) against that velocity
            s = -part.slip if forced else (-1 if fx2 > 0 else 1)
            if s == part.slip:
                continue  # still sliding the same way (just after its start)
            self._event(t, mode.z, mode.z, "slip", foot=part.foot, slip=s,
                        ratio=float(abs(fx2) / fz2) if fz2 > 0 else math.inf)
            return _with_part(mode, dataclasses.replace(part, slip=s))
        return mode

    def _slip_variants(self, mode):
        """``mode`` sticking, then (sliding friction on) with its contacts sliding: each
        combination of slip directions, fewer sliding contacts first."""
        yield mode
        if not self.slip_on:
            return
        ps = _parts(mode)
        combos = sorted((c for c in itertools.product((0, -1, 1), repeat=len(ps)) if any(c)),
                        key=lambda c: sum(1 for s in c if s))
        for combo in combos:
            m = mode
            for part, s in zip(ps, combo):
                m = _with_part(m, dataclasses.replace(part, slip=s))
            yield m

    def _release(self, mode, ks, q):
        """``(new mode, kind)`` after the contact edges ``ks`` leave the ground (smoothly).

        A flat foot that keeps one edge tilts about it (``"tilt"``); a foot that keeps no edge
        leaves the contact (``"lift_off"``): double support becomes the other foot's
        single-foot mode, a single-foot mode becomes flight. A settled double support that
        stays double keeps its Zeno thresholds.
        """
        e = self.am.edge_positions(q)
        parts, lost = [], False
        for f in (0, 1):
            p = mode.part(f)
            if p is None:
                continue
            keep = [k for k in p.edges if k not in ks]
            if len(keep) == len(p.edges):
                parts.append(p)
            elif keep:  # a sliding flat foot tilts about its other edge, still sliding
                parts.append(dataclasses.replace(_make_tilted(keep[0], e), slip=p.slip))
            else:
                lost = True
        new = _combine(parts, settled=mode.settled and mode.kind == DOUBLE)
        return new, ("lift_off" if lost else "tilt")

    def _check_rank(self, t, mode, q):
        """Raise ``_Stop`` (naming the time) if a double support's J_c lacks full row rank."""
        if mode.kind != DOUBLE:
            return
        r, smin = self.sim.constraint_rank(mode, q)
        if r < mode.ncon:
            raise _Stop(f"double support constraints lose rank at t = {t:.6f} s ({r} of "
                        f"{mode.ncon} independent rows, smallest singular value {smin:.2e}): "
                        "the closed chain between the feet is singular; the KKT system has no "
                        "unique solution there")

    # ------------------------------------------------------------------ impacts
    def _touchdown(self, t, mode, q, qd, touching, tau):
        """Impact when the edges ``touching`` land; returns (mode, q, qd).

        Candidates, first consistent one wins (see the module docstring): the landing foot
        alone (the paper's exchange of stance feet; the old stance foot is released), then,
        if the other foot is in contact, double-support sets (each landing-foot candidate with
        the other foot's contact, and for a flat other foot also with each of its edges
        alone). Consistent: every normal impulse of the candidate >= 0 and every released
        edge of the other foot leaves the ground (normal velocity after the impact >= 0;
        otherwise it would penetrate at once: the impact LCP's complementarity).
        """
        sim = self.sim
        e = self.am.edge_positions(q)
        J4 = self.am.edge_jacobians(q)
        vz = np.einsum("kij,j->ki", J4, qd)[:, 1]
        foot = touching[0] // 2
        other = 1 - foot
        both = all(e[k, 1] <= self.opt["touch_tol"] + self.opt["touch_slack"]
                   for k in (2 * foot, 2 * foot + 1))
        ang = float(self.am.foot_angles(q)[foot])
        own, held = mode.part(foot), mode.part(other)
        if held is not None:
            # the impact is plastic and sticking at every contact (the paper's map); a sliding
            # contact of the other foot is held where it is, and may slide again after
            held = _stick(held, e)
        if own is not None and own.kind == TILTED:
            new_edge = own.point ^ 1
            cands = [_make_flat(foot, e, ang), _make_tilted(new_edge, e)]
        elif both:
            i, j = 2 * foot, 2 * foot + 1
            first, second = (i, j) if vz[i] <= vz[j] else (j, i)
            cands = [_make_flat(foot, e, ang), _make_tilted(first, e), _make_tilted(second, e)]
        else:
            cands = [_make_tilted(touching[0], e)]
        held_edges = held.edges if held is not None else ()
        if held is not None:
            others = [held]
            if held.kind == FLAT:
                others += [_make_tilted(2 * other, e), _make_tilted(2 * other + 1, e)]
            cands = cands + [_make_double(c, o) for c in cands for o in others]
        zeno = t - self.last_impact[foot] < self.opt["zeno_dt"]
        # Zeno rule for alternating feet: the other foot, still in contact, had its own
        # impact less than zeno_dt ago -> settle into double support with both.
        zeno_alt = held is not None and t - self.last_impact[other] < self.opt["zeno_dt"]
        self.last_impact[foot] = t
        T_minus = self.am.kinetic_energy(q, qd)
        vtol = self.opt["release_vtol"]
        tau_full = np.zeros(NQ)
        tau_full[3:] = tau

        def consistent_with(c, qd_plus, Lam, forces=False):
            """Impulse LCP: no pulling impulse, no released edge of the other foot moving
            down. With ``forces`` also the force LCP just after the impact: no contact force
            of ``c`` below -force_slack, no released edge at rest accelerating down."""
            if np.any(sim._normal_values(c, q, Lam) < 0):
                return False
            if self.slip_on:
                # Coulomb at the impulse level: sticking impulses inside the cone, sliding
                # contacts moving the way they slide, no kinetic energy gained
                F = sim._edge_forces(c, sim._fn["ep"](q.tolist()), Lam)
                for part in _parts(c):
                    lx, lz = self._part_force(F, part)
                    if part.slip == 0:
                        if abs(lx) > self.mu * lz + 1e-12 * (1.0 + abs(lz)):
                            return False
                    elif part.slip * self._slip_velocity(part, q, qd_plus) < -vtol:
                        return False
                if c.sliding and self.am.kinetic_energy(q, qd_plus) > T_minus * (1 + 1e-12):
                    return False
            released = [k for k in held_edges if k not in c.edges]
            v = np.einsum("kj,j->k", J4[released, 1, :], qd_plus) if released else _EMPTY
            if np.any(v < -vtol):
                return False
            if forces:
                ql, qdl = q.tolist(), qd_plus.tolist()
                qdd, lam = sim._kkt(c, ql, qdl, tau_full)
                f = sim._edge_forces(c, sim._fn["ep"](ql), lam)
                for _ in range(2 if self.slip_on else 0):
                    # sticking contacts outside the cone slide (force level, Coulomb)
                    slid = c
                    for part in _parts(c):
                        s = self._cone_slip(*self._part_force(f, part))
                        if s:
                            slid = _with_part(slid, dataclasses.replace(part, slip=s))
                    if slid is c:
                        break
                    c = slid
                    qdd, lam = sim._kkt(c, ql, qdl, tau_full)
                    f = sim._edge_forces(c, sim._fn["ep"](ql), lam)
                if np.any(f[list(c.edges), 1] < -self.opt["force_slack"]):
                    return False
                rest = [k for k, vk in zip(released, v) if vk <= vtol]
                if rest:
                    eb = sim._fn["eb"](ql, qdl)
                    a = [J4[k, 1] @ qdd + eb[2 * k + 1] for k in rest]
                    if min(a) < 0:
                        return False
            return True

        if zeno_alt or zeno:
            if held is not None:  # the other foot is in contact: settle in double support
                chosen = _make_double(cands[0], held, settled=True)
                self._check_rank(t, chosen, q)
            else:
                chosen = dataclasses.replace(cands[0], settled=True)
            qd_plus, Lam = sim._impact(chosen, q, qd)
            consistent = consistent_with(chosen, qd_plus, Lam)
            kind = "zeno_settle"
            if chosen.kind == TILTED:
                self.warnings.append(dict(
                    t=float(t), kind="pulling_contact",
                    detail=f"{EDGE_NAMES[chosen.point]} lifts off and lands again within "
                           f"zeno_dt: with friction holding the edge would have to pull (the "
                           f"real foot would slide); contact kept until it pushes again"))
        else:
            chosen = None
            # With the other foot in contact, a candidate must also be consistent at the force
            # level (else it would switch again at once: chatter); failing that, the first
            # candidate consistent at the impulse level.
            passes = (True, False) if held is not None else (False,)
            for forces in passes:
                for c0 in cands:
                    if c0.kind == DOUBLE and sim.constraint_rank(c0, q)[0] < c0.ncon:
                        continue  # a singular closed chain: not a usable contact set
                    for c in self._slip_variants(c0):
                        try:
                            qd_plus, Lam = sim._impact(c, q, qd, friction=True)
                        except np.linalg.LinAlgError:
                            continue
                        if consistent_with(c, qd_plus, Lam, forces):
                            chosen, consistent = c, True
                            break
                    if chosen is not None:
                        break
                if chosen is not None:
                    break
            if chosen is None:
                # No consistent candidate (with friction holding, the impact LCP need not have
                # a solution: the real foot would slide). Single foot: the paper's candidate.
                # Other foot in contact: keep both feet down (settled double support, as a
                # kept pulling contact), since releasing a foot that moves into the ground
                # only starts a chatter of impacts.
                doubles = [c for c in cands if c.kind == DOUBLE
                           and sim.constraint_rank(c, q)[0] == c.ncon]
                chosen = dataclasses.replace(doubles[0], settled=True) if doubles else cands[0]
                consistent = False
                qd_plus, Lam = sim._impact(chosen, q, qd)
                self.warnings.append(dict(t=float(t), kind="inconsistent_impact",
                                          detail=f"no mode without a pulling impulse for "
                                                 f"edges {[EDGE_NAMES[k] for k in touching]}; "
                                                 f"used z = {chosen.z}"))
            kind = "touchdown"
        T_plus = self.am.kinetic_energy(q, qd_plus)
        self._event(t, mode.z, chosen.z, kind, impulse=Lam.tolist(),
                    energy_lost=float(T_minus - T_plus), consistent=consistent,
                    edges=[EDGE_NAMES[k] for k in touching])
        q, qd_plus = sim.project(chosen, q, qd_plus)
        return chosen, q, qd_plus

    # ------------------------------------------------------------------ segment
    def _segment(self, t0, t1, mode, q, qd, tau):
        """Integrate in ``mode`` from t0 until t1 or the first terminal event.

        Returns (t, q, qd, fired) with fired a list of (_Event) that fired at t (empty at t1).

        The right-hand side and all event functions share one evaluation per state y: the
        KKT solve (accelerations and contact forces) is cached on y, and the event values
        (edge heights, normal forces, fall heights, friction margin) are computed together in
        one pass; only the events that can fire in this mode are set up (no touchdown of an
        edge in contact, no force event in flight, no fall event of a point already down).
        """
        sim, opt = self.sim, self.opt
        fn = sim._fn
        ep = fn["ep"]
        y0 = np.concatenate([q, qd])
        tau_full = np.zeros(NQ)
        tau_full[3:] = tau
        kkt, edge_forces, fall = sim._kkt, sim._edge_forces, sim._fall_heights
        cache = [None, None]  # key, (dy, lam, f)

        def evaluate(y):
            key = y.tobytes()
            if key == cache[0]:
                return cache[1]
            yl = y.tolist()
            ql, qdl = yl[:NQ], yl[NQ:]
            qdd, lam = kkt(mode, ql, qdl, tau_full)
            dy = np.empty(2 * NQ)
            dy[:NQ] = y[NQ:]
            dy[NQ:] = qdd
            val = (dy, lam, ql)
            cache[0], cache[1] = key, val
            return val

        def rhs(t, y):
            return evaluate(y)[0]

        # The run loop has just solved the KKT system at (q, qd, tau) (cached): reuse it.
        qdd0, lam0, _ = self._forces(mode, q, qd, tau)
        dy0 = np.empty(2 * NQ)
        dy0[:NQ] = qd
        dy0[NQ:] = qdd0
        cache[0], cache[1] = y0.tobytes(), (dy0, lam0, y0[:NQ].tolist())

        events = []
        touch, force, falls = [], [], []   # (event position, index, offset)
        h0 = ep(q.tolist())
        slack_t = opt["touch_slack"]
        for k in range(4):
            if k in mode.edges:
                continue
            hk = h0[2 * k + 1]
            d = (slack_t - min(hk, 0.0)) if hk < slack_t else 0.0
            touch.append((k, d))
            events.append(_Event(None, "touchdown", k))
        if mode.kind != FLIGHT and not (mode.kind == TILTED and mode.settled):
            _, _, f0 = self._forces(mode, q, qd, tau)
            base = opt["settle_force"] if mode.settled else 0.0
            for k in mode.edges:
                n0 = f0[k, 1] + base
                d = base + ((opt["force_slack"] - min(n0, 0.0)) if n0 < opt["force_slack"]
                            else 0.0)
                force.append((k, d))
                events.append(_Event(None, "force", k))
        fh0 = fall(q.tolist(), h0)
        fh_min = opt["fall_height"]
        for k in range(7):
            if fh0[k] - fh_min > 0:
                falls.append(k)
                events.append(_Event(None, "fall", k))
        # Coulomb friction events (sliding on): a sticking contact reaching the cone
        # (mu f_z - |f_x| = 0) and a sliding one coming to rest (slip * v_x = 0), each
        # offset like the force events when it starts at 0.
        fric = []  # (part, offset)
        if self.slip_on and mode.kind != FLIGHT:
            _, _, f0 = self._forces(mode, q, qd, tau)
            for part in _parts(mode):
                if (part.kind == TILTED and part.settled) or part.foot in self._fric_mute:
                    continue
                if part.slip:
                    g0 = part.slip * self._slip_velocity(part, q, qd)
                    slack = opt["stick_vtol"] * 1e-2
                else:
                    fx, fz = self._part_force(f0, part)
                    g0 = self.mu * fz - abs(fx)
                    slack = opt["force_slack"]
                fric.append((part, (slack - min(g0, 0.0)) if g0 < slack else 0.0))
                events.append(_Event(None, "friction", part.foot))
        cone_on = opt["mu"] is not None and mode.kind != FLIGHT and not self.slip_on
        mu = float(opt["mu"]) if cone_on else 0.0
        if cone_on:
            events.append(_Event(None, "cone", -1, terminal=False, direction=0.0))
        need_forces = bool(force) or cone_on or bool(fric)
        need_vel = any(part.slip for part, _ in fric)
        mu_f = self.mu
        double = mode.kind == DOUBLE
        gcache = [None, None]

        def gfun(t, y):
            """All event values at y, (n_events,) (each falls through 0 at its surface)."""
            key = y.tobytes()
            if key == gcache[0]:
                return gcache[1]
            if need_forces:
                _, lam, ql = evaluate(y)
            else:
                ql = y[:NQ].tolist()
            e = ep(ql)
            g = [e[2 * k + 1] + d for k, d in touch]
            if need_forces:
                f = edge_forces(mode, e, lam)
                g += [f[k, 1] + d for k, d in force]
            if falls:
                fh = fall(ql, e)
                g += [fh[k] - fh_min for k in falls]
            if fric:
                if need_vel:
                    ej = _fromiter(fn["ej"](ql), _F64, 64)
                    qdv = y[NQ:]
                for part, d in fric:
                    if part.slip:
                        p16 = 16 * part.point
                        g.append(part.slip * float(ej[p16:p16 + 8] @ qdv) + d)
                    else:
                        ks = part.edges
                        fx = sum(f[k, 0] for k in ks)
                        fz = sum(f[k, 1] for k in ks)
                        g.append(mu_f * fz - abs(fx) + d)
            if cone_on:
                if double:  # each foot's force in its own cone
                    g.append(min(mu * (f[0, 1] + f[1, 1]) - abs(f[0, 0] + f[1, 0]),
                                 mu * (f[2, 1] + f[3, 1]) - abs(f[2, 0] + f[3, 0])))
                else:
                    fx, fz = f.sum(axis=0)
                    g.append(mu * fz - abs(fx))
            out = np.array(g)
            gcache[0], gcache[1] = key, out
            return out

        n_touch, n_force = len(touch), len(force)

        def gone(i, t, y):
            """Event i alone at y (the same value as ``gfun(t, y)[i]``)."""
            if i < n_touch:
                k, d = touch[i]
                return ep(y[:NQ].tolist())[2 * k + 1] + d
            j = i - n_touch
            if j >= n_force and j - n_force < len(falls):
                return fall(y[:NQ].tolist())[falls[j - n_force]] - fh_min
            return gfun(t, y)[i]

        def cone(t, y):
            return float(gfun(t, y)[-1])

        if cone_on:
            self._cone_check(t0, cone(t0, y0))

        first = min(t1 - t0, 1e-3)
        if sim._tab is not None and events:
            direction = np.array([ev.direction for ev in events])
            terminal = np.array([ev.terminal for ev in events], bool)
            status, t, y, nsteps, t_events, y_events, message = _integrate(
                rhs, gfun, t0, t1, y0, direction, terminal, sim._tab, opt["rtol"],
                opt["atol"], first, gone)
        else:  # no events (cannot happen with fall events unless all points are down) or
            # an implicit method: scipy's solve_ivp with one wrapper per event
            evs = []
            for i, ev in enumerate(events):
                w = (lambda t, y, i=i: gfun(t, y)[i])
                w.terminal, w.direction = ev.terminal, ev.direction
                evs.append(w)
            sol = solve_ivp(rhs, (t0, t1), y0, method=opt["method"], rtol=opt["rtol"],
                            atol=opt["atol"], events=evs or None, first_step=first)
            status, t, y, message = sol.status, float(sol.t[-1]), sol.y[:, -1], sol.message
            nsteps = max(len(sol.t) - 1, 0)
            t_events = sol.t_events if evs else []
            y_events = sol.y_events if evs else []
        self.steps += nsteps
        if status == -1:
            raise _Stop(f"integration failed at t = {t:.6f} s in mode z = {mode.z} "
                        f"({message}): the simulation diverged; lower the control gains or check the "
                        "scenario's torques (or pass other rtol/atol to simulate)")
        for ev, te, ye in zip(events, t_events, y_events):
            if ev.kind == "cone":
                for tt, yy in zip(te, ye):
                    self._cone_check(tt, cone(tt, np.asarray(yy)), force_flip=True)
        t = float(t)
        fired = []
        if status == 1:
            for ev, te in zip(events, t_events):
                if ev.terminal and len(te) and abs(te[-1] - t) <= 1e-12 * max(1.0, abs(t)):
                    fired.append(ev)
        return t, y[:NQ].copy(), y[NQ:].copy(), fired

    def _cone_check(self, t, g, force_flip=False):
        outside = g < 0 if not force_flip else not self.outside_cone
        if outside != self.outside_cone:
            self.outside_cone = outside
            self.warnings.append(dict(t=float(t), kind="friction_cone_exit" if outside
                                      else "friction_cone_enter",
                                      detail=f"mu f_z - |f_x| = {g:.3g} N"))

    # ------------------------------------------------------------------ run
    def run(self, q0, qd0, duration, dt, z0):
        sim, am = self.sim, self.am
        wall0 = time.perf_counter()
        n = int(round(duration / dt)) + 1
        T = np.arange(n) * dt
        rows = dict(q=np.zeros((n, NQ)), qd=np.zeros((n, NQ)), tau=np.zeros((n, NU)),
                    z=np.zeros(n, dtype=int), zmp=np.full(n, np.nan), lam=np.zeros((n, 4, 2)),
                    energy=np.zeros(n), filter_active=np.zeros(n, bool),
                    zmp_bounds=np.full((n, 2), np.nan), saturated=np.zeros(n, bool))
        fell, fall_time, error = False, math.nan, ""
        q, qd = q0.copy(), qd0.copy()
        if z0 is None:
            mode = self._sliding_start(sim.infer_mode(q, qd), q, qd)
            # Contact edges that move into the ground: project (an impact at t = 0).
            J, _ = sim._jac(mode, q)
            q, _ = sim.project(mode, q, qd)
            if J.shape[0] and np.max(np.abs(J @ qd)) > 1e-9:
                qd_plus, Lam = sim._impact(mode, q, qd)
                self._event(0.0, mode.z, mode.z, "initial_impact", impulse=Lam.tolist(),
                            energy_lost=float(am.kinetic_energy(q, qd)
                                              - am.kinetic_energy(q, qd_plus)),
                            consistent=True)
            q, qd = sim.project(mode, q, qd)
        else:
            mode = self._sliding_start(sim.mode_of_z(q, z0), q, qd)
            q, qd = sim.project(mode, q, qd)
        if np.min(sim.fall_heights(q)) <= self.opt["fall_height"]:
            fell, fall_time = True, 0.0
        rows_done = 0
        try:
            for k in range(n):
                tk = float(T[k])
                tau, last = self._tau(tk, q, qd, mode.z)
                mode = self._consistent(tk, mode, q, qd, tau)
                if mode.kind == DOUBLE:
                    self._check_rank(tk, mode, q)
                _, lam, f = self._forces(mode, q, qd, tau)
                rows["q"][k], rows["qd"][k], rows["tau"][k] = q, qd, tau
                rows["z"][k] = mode.z
                rows["zmp"][k] = sim.zmp(mode, q, lam)
                rows["lam"][k] = f
                ql = q.tolist()
                rows["energy"][k] = float(sim._fn["ke"](ql, qd.tolist())) + float(
                    sim._fn["pe"](ql))
                rows["filter_active"][k] = bool(_attr(last, "filter_active", False))
                b = _attr(last, "bounds", None)
                if b is not None:
                    rows["zmp_bounds"][k] = np.asarray(b, float).reshape(2)
                rows["saturated"][k] = bool(_attr(last, "saturated", False))
                rows_done = k + 1
                if fell or k == n - 1:
                    break
                t, t1 = tk, float(T[k + 1])
                self._fric_mute = set()
                segments = 0
                while t1 - t > 1e-12:
                    segments += 1
                    if segments > MAX_SEGMENTS:
                        raise _Stop(f"no progress at t = {t:.6f} s in mode z = {mode.z}: more "
                                    f"than {MAX_SEGMENTS} event segments in one control "
                                    "interval; the contact state cannot be resolved there")
                    mode = self._consistent(t, mode, q, qd, tau)
                    t, q, qd, fired = self._segment(t, t1, mode, q, qd, tau)
                    if not fired:
                        q, qd = sim.project(mode, q, qd)
                        break
                    kinds = {ev.kind for ev in fired}
                    if "fall" in kinds:
                        fell, fall_time = True, t
                        self._event(t, mode.z, mode.z, "fall",
                                    points=[int(ev.index) for ev in fired if ev.kind == "fall"])
                        break
                    if "touchdown" in kinds:
                        touching = [ev.index for ev in fired if ev.kind == "touchdown"]
                        # The other edge of the same foot lands with it if it is that close.
                        h = am.edge_positions(q)[:, 1]
                        for kk in range(4):
                            if (kk not in touching and kk not in mode.edges
                                    and kk // 2 == touching[0] // 2
                                    and h[kk] <= self.opt["touch_tol"] + self.opt["touch_slack"]):
                                touching.append(kk)
                        mode, q, qd = self._touchdown(t, mode, q, qd, touching, tau)
                    elif "force" in kinds:  # a normal force reached zero: smooth switch
                        _, lam, f = self._forces(mode, q, qd, tau)
                        ks = [ev.index for ev in fired if ev.kind == "force"]
                        new, kind = self._release(mode, ks, q)
                        self._event(t, mode.z, new.z, kind, zmp=sim.zmp(mode, q, lam),
                                    edges=[EDGE_NAMES[k] for k in ks])
                        mode = new
                        q, qd = sim.project(mode, q, qd)
                    else:  # friction: stick -> slip at the cone, slip -> stick at rest
                        for ev in fired:
                            new = self._friction(t, mode, q, qd, tau, foot=ev.index)
                            if new is mode:
                                # nothing to switch (e.g. the normal force is gone too): no
                                # friction event of this foot for the rest of the interval
                                self._fric_mute.add(ev.index)
                            mode = new
                        q, qd = sim.project(mode, q, qd)
                if fell:
                    # The row grid ends at the last control step before the fall.
                    break
        except _Stop as exc:
            error = str(exc)
        except np.linalg.LinAlgError as exc:
            error = (f"singular KKT matrix near t = {float(T[max(rows_done - 1, 0)]):.6f} s in "
                     f"mode z = {mode.z} ({exc}): the simulation diverged or reached a singular "
                     "configuration; lower the control gains or check the scenario")
        m = rows_done
        return HybridTrajectory(t=T[:m], events=self.events, warnings=self.warnings, fell=fell,
                                fall_time=fall_time, error=error, steps=self.steps,
                                wall_s=time.perf_counter() - wall0,
                                **{k: v[:m] for k, v in rows.items()})


class _Stop(Exception):
    """Ends a run with an error message (time and mode)."""


# ============================================================================ functions

def simulate(am, q0, qd0, torque, duration, control_dt=0.001, z0=None, **options
             ) -> HybridTrajectory:
    """Simulate the hybrid model ``am`` (see :class:`HybridSimulator`) for ``duration`` s.

    ``torque(t, q, qd, z) -> (5,)`` or ``None``; ``options`` as in ``DEFAULT_OPTIONS``.
    """
    return HybridSimulator(am, **options).simulate(q0, qd0, duration, torque, control_dt, z0)


def friction_of(model) -> float:
    """Foot-floor friction coefficient of a MuJoCo model (MuJoCo takes the larger of the two
    geoms' sliding friction)."""
    f = [float(model.geom(n).friction[0]) for n in ("floor", "foot_ref", "foot_opp")]
    return max(f[0], min(f[1], f[2]))


def analytic_model(model):
    """The analytic rigid-body model of a compiled tiltbot MJCF."""
    from tiltbot_mj.model.analytic import AnalyticModel
    return AnalyticModel.from_mjmodel(model)

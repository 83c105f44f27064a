"""Mode-aware computed-torque control and the ZMP filter of the paper (sections 3.1-3.2).

Equations of motion of the free robot, eq. (1), with the active contact constraints, eq. (4)::

    M(q) qdd + bias(q, qd) = S^T tau + Jc^T lam        bias = N + G  (MuJoCo's qfrc_bias)
    Jc qdd + Jcdot qd = 0                              (each constrained point does not move)

``q = (xi, eta, alpha, beta1..beta5)`` (8,), ``S = [0_(5x3) I_5]`` (only the joints are driven),
``Jc`` (k, 8) and ``lam`` (k,) the constraint forces. ``k`` follows the mode z
(docs/conventions.md):

====================  ===  ===============================================================
mode                  k    constraint rows
====================  ===  ===============================================================
z = 0, flight         0    none
z = 1, 3 / z = 4, 6   2    world x and z velocity of the touching edge of the ref / opp foot
z = 2 / z = 5         3    world x, z velocity of the ref / opp foot's sole centre and the
                           foot's angle rate (CCW), so ``lam = (f_x, f_y, mu)`` with ``mu``
                           the contact moment about the sole centre
double support        3    the last single-support stance foot held flat (see below)
====================  ===  ===============================================================

Computed torque. Given desired joint accelerations ``v`` (5,), the torques that make
``beta_dd = v`` hold *exactly under the active constraints* follow from the unactuated rows
0..2 and the constraint rows, a square system for the base accelerations ``a`` (3,) and ``lam``::

    [ M_aa   -Jc_a^T ] [ a   ]   [ -M_ab v - bias_a     ]
    [ Jc_a    0      ] [ lam ] = [ -Jcdot qd - Jc_b v   ]
    tau = M_ba a + M_bb v + bias_b - Jc_b^T lam

(subscript a: rows/columns 0..2, b: 3..7). With the reference foot flat (z = 2) ``Jc = [I_3 0]``
and ``Jcdot qd = 0``, so ``a = 0`` and ``tau = M_s v + N_s + G_s`` with ``M_s = M[3:, 3:]``,
``N_s + G_s = bias[3:]``: the paper's eq. (5)-(6), which the controller uses verbatim in
z = 2.

Why the fixed-base form diverges once the light foot tilts. In a tilted
mode the base is not held: the foot turns freely about its edge, and the joint-space inertia
the motors see is the Schur complement ``M_eff = M_bb - M_ba' (...)^-1 M_ab'`` of the reduced
system, which in the direction of the ankle is far smaller than ``M_bb`` (the foot's inertia
about its edge, ~4e-3 kg m^2, against the rest of the robot's about the ankle, ~0.3 kg m^2).
The fixed-base law then gives ``beta_dd = M_eff^-1 M_bb v + ...``: the PD gains are multiplied
by the eigenvalues of ``M_eff^-1 M_bb`` (up to ~10^2 here). The continuous loop stays stable
(the matrix is similar to a positive definite one), but the controller is sampled: it computes
``tau`` from the state at the start of each step and holds it, so the velocity feedback is an
explicit Euler term and becomes unstable once ``lambda_max K_D dt`` exceeds about 2 (at K_D = 40,
dt = 1 ms: lambda_max > ~50). A 0.2 ms step or rotor inertia (which adds to ``M_eff``) only move
this threshold. The mode-aware law removes the mismatch (``beta_dd = v`` exactly, gain 1), so
``K_D dt = 0.04`` whatever the mode. Conversely a model with *fewer* constraints than the
actual contact is safe (the gain factor then lies in (0, 1]); this decides double support.

Double support (z is ``None``): both feet touch, the chain is closed and the contact forces are
statically indeterminate, so no single-foot model is exact. The controller holds the last
single-support stance foot flat (3 constraints; the reference foot before any stance). That
model has fewer constraints than the true closed chain, so by the argument above it can only
lower the effective gains, never destabilise; the other foot's contact force acts as a
disturbance the PD rejects. The ZMP filter is off in double support (the ZMP is undefined).

The ZMP prediction (7) and the filter (8)-(10) used in z = 2 and 5 are those of
:mod:`tiltbot_mj.control.zmp_filter`.

The tilt recovery in tilted single-support modes (``recovery_legs``) is that of
:mod:`tiltbot_mj.control.recovery`.

Implementation. :meth:`Controller.step` (the per-step path of a MuJoCo loop) runs all of the
above in one compiled kernel (:func:`tiltbot_mj.control._kernels.controller_step`), the one
implementation of the law in the package; readable numpy references of each part live in the
tests (tests/reference_control.py), which hold the kernel to them in every mode.

Ground, frames: the ground is z = 0; all points are world (x, z); angles and moments are CCW in
the x-z plane (about world -y, the axis of every hinge).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from tiltbot_mj import _mjlib
from tiltbot_mj.control import _kernels
from tiltbot_mj.control.recovery import RECOVERY_KD, RECOVERY_KP, recovery_gain
from tiltbot_mj.control.trajectories import CosineBlendTrajectory, CosineTrajectory, _check_time
from tiltbot_mj.control.zmp_filter import (  # noqa: F401 (ZmpFilter et al.: names of this module)
    NQ,
    NU,
    VARIANTS,
    Correction,
    ZmpCoefficients,
    ZmpFilter,
    _array,
)
from tiltbot_mj.model.mjcf import check_model

STABLE_MODES = {2: 0, 5: 1}  # z -> stance foot index
DOUBLE_SUPPORT_RULES = ("last", "com")  # which foot the controller holds in double support
# Default threshold of the control error norm ||e||, e = K_P (beta_d - beta) + K_D (beta_d' -
# beta'), rad/s^2, above which the filter is kept off (after a collision). 50 rad/s^2 is e.g. a
# joint-velocity jump of 1.25 rad/s at K_D = 40: above what the filter's own corrections leave
# behind in smooth motion (tests/control/test_control.py measures it), below a landing's velocity jumps.
DEFAULT_ERROR_THRESHOLD = 50.0

_LABELS = ("ref_", "opp_")
# Mode z -> (stance foot 0 ref / 1 opp, kernel kind, stable, label). Kinds: flat (3 rows),
# edge_left / edge_right (2 rows, the touching edge has the smaller / larger world x).
_STEP_MODES = {0: (0, _kernels.FLIGHT, 0, "flight")}
for _z, (_foot, _kind, _name) in {
    1: (0, _kernels.EDGE_RIGHT, "edge_right"),
    2: (0, _kernels.FLAT, "flat"),
    3: (0, _kernels.EDGE_LEFT, "edge_left"),
    4: (1, _kernels.EDGE_RIGHT, "edge_right"),
    5: (1, _kernels.FLAT, "flat"),
    6: (1, _kernels.EDGE_LEFT, "edge_left"),
}.items():
    _STEP_MODES[_z] = (_foot, _kind, int(_z in STABLE_MODES), _LABELS[_foot] + _name)
del _z, _foot, _kind, _name


@dataclasses.dataclass(slots=True)
class ControlStep:
    """What the controller did in its last call (a new object per call).

    Attributes:
      t: time, s.
      tau: (5,) joint torques sent, N m (after saturation).
      beta_dd: (5,) commanded joint accelerations ``v``, rad/s^2 (after the filter).
      beta_dd_nominal: (5,) the nominal law (6), rad/s^2.
      filter_active: the corrective controller replaced the nominal accelerations: the ZMP
        filter in stable contact, or the tilt recovery in a tilted mode (``recovering``).
      saturated: a torque limit clipped at least one joint.
      zmp_predicted: ZMP the commanded accelerations give with the stance foot held (world x,
        m); NaN if not in stable contact or the foot is unloaded.
      bounds: (2,) [b_lower, b_upper], world x, m; NaN if not in stable contact.
      error_norm: ``||K_P (beta_d - beta) + K_D (beta_d' - beta')||``, rad/s^2.
      constraints: the constraint set used: ``"flight"``, ``"ref_flat"``, ``"ref_edge_left"``,
        ..., ``"opp_flat"``; in double support the held foot's ``"*_flat"``.
    """

    t: float
    tau: np.ndarray
    beta_dd: np.ndarray
    beta_dd_nominal: np.ndarray
    filter_active: bool
    saturated: bool
    zmp_predicted: float
    bounds: np.ndarray
    error_norm: float
    constraints: str
    recovering: bool = False


def _gain(name, value) -> np.ndarray | float:
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be a number or 5 numbers, got {type(value).__name__}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number or 5 numbers, got {value!r}") from None
    if a.shape not in ((), (NU,)) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be a non-negative finite scalar or (5,), got {value}")
    return float(a) if a.shape == () else a.copy()


def _torque_limit(value) -> np.ndarray | None:
    if value is None:
        return None
    lim = np.broadcast_to(np.asarray(value, dtype=float), (NU,)).copy()
    if not np.all(lim > 0) or not np.all(np.isfinite(lim)):
        raise ValueError(f"torque_limit must be positive and finite (N m) or None, got {value}")
    return lim


def _legs(name, value, trajectory) -> frozenset | None:
    """``correction_legs`` / ``recovery_legs`` as a set of leg indices (``None`` kept)."""
    if value is None:
        return None
    if not hasattr(trajectory, "leg_at"):
        raise TypeError(
            f"{name} needs a key-pose trajectory with leg_at(t) "
            f"(CosineBlendTrajectory); drop {name} or give poses"
        )
    try:
        legs = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a list of leg indices") from None
    if not np.all(np.isfinite(legs)) or np.any(legs != np.round(legs)) or np.any(legs < 0):
        raise ValueError(
            f"{name} must be non-negative integers, got {value}; give leg indices 0..K-1"
        )
    return frozenset(int(k) for k in legs)


def _error_threshold(value) -> float:
    try:
        thr = float(value)
    except (TypeError, ValueError):
        raise TypeError("error_threshold must be a number (rad/s^2)") from None
    if not thr > 0:
        raise ValueError(f"error_threshold must be positive (rad/s^2), got {value}")
    return thr


def _packed_trajectory(traj) -> tuple[np.ndarray, int | None]:
    """The kernel's constants of a known trajectory type (code 0: evaluated in Python) and its
    number of legs (``None`` unless a key-pose blend)."""
    if type(traj) is CosineBlendTrajectory:
        return traj.packed, len(traj.durations)
    if type(traj) is CosineTrajectory:
        return traj.packed, None
    return np.zeros(1), None


class Controller:
    """Mode-aware computed-torque controller with the ZMP filter (module docstring).

    Args:
      model: a compiled tiltbot model.
      trajectory: callable ``t -> (beta_d, beta_d_dot, beta_d_ddot)``, each (5,) (e.g.
        :class:`tiltbot_mj.trajectories.CosineTrajectory`).
      kp, kd: gains K_P (1/s^2) and K_D (1/s) of the nominal law (6), scalars or (5,).
      torque_limit: ``None`` (no limit), or a positive scalar / (5,) bound on ``|tau|``, N m;
        torques beyond it are clipped and ``last.saturated`` is set.
      correction: use the ZMP filter in stable contact (z = 2 or 5).
      margin, variant, min_load: of the :class:`ZmpFilter` (``ctrl.filter``; also settable as
        ``ctrl.margin``, ``ctrl.variant`` and ``ctrl.min_load``).
      error_threshold: the filter stays off while ``||e||`` exceeds this (rad/s^2), i.e. after
        a collision (paper, section 3.2); ``math.inf`` never switches it off.
      double_support: which foot is held in double support: ``"last"`` (the last
        single-support stance foot) or ``"com"`` (the foot nearer to the COM in world x).
      correction_legs: ``None`` (the filter may act at any time) or the indices of the legs
        of a key-pose trajectory (``trajectory.leg_at(t)``, e.g. a
        :class:`~tiltbot_mj.trajectories.CosineBlendTrajectory`) in which the filter may act;
        outside them it stays off, for gaits with intended tilting (paper, section 3.2: "activity
        of the tilting avoidance controller must be restricted to time ranges, where tilting is
        not wanted").
      recovery_legs: ``None`` (no tilt recovery) or the legs of a key-pose trajectory in which
        a tilt of the stance foot is undone (:mod:`tiltbot_mj.control.recovery`); like the
        filter, it acts only with ``correction`` on and ``||e||`` under the threshold.
      recovery_kp, recovery_kd: its gains on the foot's tilt, 1/s^2 and 1/s.

    Use ``ctrl(t, q, qd, z)`` from a state (it fills an internal scratch ``MjData``), or
    ``ctrl.step(t, data, z)`` inside a MuJoCo loop. ``z`` is the mode 0..6, or ``None`` (or -1)
    for double support. ``ctrl.last`` is the :class:`ControlStep` of the last call and
    ``ctrl.saturation_count`` counts the calls in which a limit clipped. Settings changed after
    construction (gains, limit, correction, threshold, legs, trajectory, the filter's margin,
    variant and min_load) are used from the next step on.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        trajectory,
        kp=400.0,
        kd=40.0,
        torque_limit=None,
        correction: bool = True,
        margin: float = 0.02,
        variant: str = "all",
        min_load: float = 0.0,
        error_threshold: float = DEFAULT_ERROR_THRESHOLD,
        double_support: str = "last",
        correction_legs=None,
        recovery_legs=None,
        recovery_kp: float = RECOVERY_KP,
        recovery_kd: float = RECOVERY_KD,
    ):
        check_model(model)
        if double_support not in DOUBLE_SUPPORT_RULES:
            raise ValueError(
                f"double_support must be one of {DOUBLE_SUPPORT_RULES}, got {double_support!r}"
            )
        # "last": hold the last single-support stance foot (module docstring); "com": hold the
        # foot whose sole centre is nearer (in world x) to the robot's COM, i.e. the foot that
        # carries most of the weight in a slow weight shift. Assumption of "com": the stance
        # of a closed chain is decided by where the COM is, not by the contact forces.
        self.double_support = double_support
        self._root = model.body("foot_ref").id
        if not callable(trajectory):
            raise TypeError(
                "trajectory must be callable as trajectory(t) -> (beta_d, "
                "beta_d_dot, beta_d_ddot); pass a CosineTrajectory"
            )
        self.model = model
        self.trajectory = trajectory
        self.kp = _gain("kp", kp)
        self.kd = _gain("kd", kd)
        self.torque_limit = _torque_limit(torque_limit)
        self.correction = bool(correction)
        self.correction_legs = _legs("correction_legs", correction_legs, trajectory)
        self.recovery_legs = _legs("recovery_legs", recovery_legs, trajectory)
        self.recovery_kp = recovery_gain("recovery_kp", recovery_kp)
        self.recovery_kd = recovery_gain("recovery_kd", recovery_kd)
        self.filter = ZmpFilter(model, margin=margin, variant=variant, min_load=min_load)
        self.error_threshold = _error_threshold(error_threshold)
        self._M = np.zeros((NQ, NQ))
        self._scratch = mujoco.MjData(model)
        self._held_foot = 0  # foot held in double support: the last single-support stance foot
        self._views = None  # (data, its arrays) of the last MjData stepped
        self._tbuf = np.zeros(_kernels.TBUF_SIZE)
        self._packed_for = None  # the trajectory packed for the kernel (None: repack)
        self._packed_revision = -1  # the filter's revision packed
        self.saturation_count = 0
        self.last: ControlStep | None = None

    # Settings the kernel reads from its packed constants: setting one repacks them.
    def _setting(name):  # noqa: N805 (a helper of the class body)
        attr = "_" + name

        def get(self):
            return getattr(self, attr)

        def set_(self, value):
            setattr(self, attr, value)
            self._packed_for = None

        return property(get, set_)

    kp = _setting("kp")
    kd = _setting("kd")
    torque_limit = _setting("torque_limit")
    correction = _setting("correction")
    correction_legs = _setting("correction_legs")
    recovery_legs = _setting("recovery_legs")
    recovery_kp = _setting("recovery_kp")
    recovery_kd = _setting("recovery_kd")
    error_threshold = _setting("error_threshold")
    del _setting

    @property
    def filter(self) -> ZmpFilter:
        """The :class:`ZmpFilter` whose margin and variant the controller uses."""
        return self._filter

    @filter.setter
    def filter(self, value: ZmpFilter) -> None:
        if not isinstance(value, ZmpFilter) or value.model is not self.model:
            raise TypeError("filter must be a ZmpFilter of the controller's model")
        self._filter = value
        self._packed_for = None

    def _filter_setting(name):  # noqa: N805 (a helper of the class body)
        def get(self):
            return getattr(self._filter, name)

        def set_(self, value):
            setattr(self._filter, name, value)

        return property(get, set_, doc=f"The filter's {name} (sets ``filter.{name}``).")

    margin = _filter_setting("margin")
    variant = _filter_setting("variant")
    min_load = _filter_setting("min_load")
    del _filter_setting

    @property
    def held_foot(self) -> int:
        """The foot held in double support under ``double_support="last"``: 0 reference,
        1 opposite (the last single-support stance foot seen; 0 before any). Settable, so that a
        fresh controller can take over a run in the middle (``validate --shadow``)."""
        return self._held_foot

    @held_foot.setter
    def held_foot(self, value: int) -> None:
        if value not in (0, 1):
            raise ValueError(f"held_foot must be 0 (reference) or 1 (opposite), got {value!r}")
        self._held_foot = int(value)

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray, z) -> np.ndarray:
        """Torques (5,) N m for the state ``(q, qd)`` (each (8,)) in mode ``z`` at time ``t``."""
        q = _array("q", q, (NQ,))
        qd = _array("qd", qd, (NQ,))
        d, m = self._scratch, self.model
        d.qpos[:] = q
        d.qvel[:] = qd
        d.time = t
        # what the step reads, and only that: kinematics (anchors, sites), the centre of mass,
        # M and the bias forces (the numbers of mj_fwdPosition + mj_fwdVelocity, bit for bit,
        # without their collision detection and constraints)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_makeM(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, d.qfrc_bias)
        return self.step(t, d, z)

    def _mode(self, z) -> tuple[int, int, int, str | None]:
        """(foot, kernel kind, stable, label) of mode ``z``; label ``None`` in double support
        (foot -1: the kernel picks the foot nearer to the COM)."""
        if z is None or z == -1:
            foot = -1 if self.double_support == "com" else self._held_foot
            return foot, _kernels.FLAT, 0, None
        try:
            mode = _STEP_MODES[z]
        except (KeyError, TypeError):
            raise ValueError(
                f"z must be a mode 0..6, or None / -1 for double support, got {z!r}"
            ) from None
        if mode[1] != _kernels.FLIGHT:
            self._held_foot = mode[0]
        return mode

    def step(self, t: float, data: mujoco.MjData, z) -> np.ndarray:
        """Torques (5,) N m from ``data`` after ``mj_step1`` (or ``mj_forward``) in mode ``z``,
        computed by the compiled kernel :func:`tiltbot_mj.control._kernels.controller_step`."""
        foot, kind, stable, label = self._mode(z)
        views = self._views
        if views is None or views[0] is not data:
            views = self._bind(data)
        traj = self.trajectory
        if traj is not self._packed_for or self._filter.revision != self._packed_revision:
            self._pack(traj)
        try:
            finite = math.isfinite(t)
        except TypeError:
            finite = False
        if not finite:
            _check_time(t)  # raises the trajectory's one-line TypeError / ValueError
        if self._traj[0] == 0.0:  # a trajectory the kernel does not know: evaluate it here
            tb = self._tbuf
            tb[0:5], tb[5:10], tb[10:15] = traj(t)
            listed = self.correction_legs is not None or self.recovery_legs is not None
            leg = traj.leg_at(t)[0] if listed else None
            tb[15] = float(self.correction_legs is None or leg in self.correction_legs)
            tb[16] = float(self.recovery_legs is not None and leg in self.recovery_legs)
        M = self._M
        mujoco.mj_fullM(self.model, data, M)
        out = np.empty(_kernels.OUT_SIZE)
        args = (
            float(t),
            kind,
            foot,
            stable,
            M,
            views[1],
            views[2],
            views[3],
            views[4],
            views[5],
            views[6],
            self._cfg,
            self._traj,
            self._tbuf,
            out,
        )
        try:
            foot = _kernels.controller_step(*args)
        except _kernels.CACHE_ERRORS:  # the compiled-code cache failed: compile in memory
            _kernels.disable_cache()
            foot = _kernels.controller_step(*args)
        if label is None:  # double support: the held foot's flat rows
            self._held_foot = foot
            label = _LABELS[foot] + "flat"
        self.last = _control_step(t, out, label)
        if self.last.saturated:
            self.saturation_count += 1
        return self.last.tau

    def _bind(self, data):
        """Cache the views of ``data``'s arrays the kernel reads (MjData buffers are fixed)."""
        if not isinstance(data, mujoco.MjData):
            raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")
        self._views = (
            data,
            data.qfrc_bias,
            data.qpos,
            data.qvel,
            data.xanchor,
            data.site_xpos,
            data.subtree_com,
        )
        return self._views

    def _pack(self, traj) -> None:
        """The kernel's constants ``cfg`` and ``traj`` (see :mod:`tiltbot_mj.control._kernels`)."""
        k = _kernels
        packed, n_legs = _packed_trajectory(traj)
        flt = self._filter
        cfg = np.zeros(k.MASK)
        cfg[k.KP : k.KP + NU] = self.kp
        cfg[k.KD : k.KD + NU] = self.kd
        cfg[k.MARGIN] = flt.margin
        cfg[k.F_MIN] = flt.f_min
        cfg[k.THRESH] = self.error_threshold
        cfg[k.CORR] = float(self.correction)
        cfg[k.FREE] = -1.0 if flt.variant == "all" else 1.0  # all / the stance ankle
        cfg[k.HAS_LIM] = float(self.torque_limit is not None)
        if self.torque_limit is not None:
            cfg[k.LIM : k.LIM + NU] = self.torque_limit
        sites = flt.sites
        cfg[k.SITES : k.SITES + 6] = (*sites.sole, *sites.edges[0], *sites.edges[1])
        cfg[k.ROOT] = self._root
        if self.recovery_legs is not None:
            cfg[k.REC : k.REC + 2] = self.recovery_kp, self.recovery_kd
        masks = []  # the filter's, then the recovery's: entry j + 1 for leg j = -1 .. K
        if n_legs is not None:
            legs = range(-1, n_legs + 1)
            if self.correction_legs is not None:
                cfg[k.USE_LEGS] = 1.0
            masks.append([float(self.correction_legs is None or j in self.correction_legs)
                          for j in legs])  # fmt: skip
            if self.recovery_legs is not None:
                masks.append([float(j in self.recovery_legs) for j in legs])
        cfg[k.N_MASK] = n_legs + 2 if n_legs is not None else 0
        self._cfg = np.concatenate([cfg] + [np.asarray(m) for m in masks])
        self._traj = packed
        self._packed_for = traj
        self._packed_revision = flt.revision


def _control_step(t, out, label) -> ControlStep:
    """The :class:`ControlStep` of the kernel's output ``out`` (OUT_SIZE,) at t (views of it)."""
    k = _kernels
    return ControlStep(
        t,
        out[k.TAU : k.TAU + NU],
        out[k.V : k.V + NU],
        out[k.VN : k.VN + NU],
        float(out[k.ACTIVE]) != 0.0,
        float(out[k.SAT]) != 0.0,
        float(out[k.ZMP]),
        out[k.BOUNDS : k.BOUNDS + 2],
        float(out[k.ERR]),
        label,
        float(out[k.ACTIVE]) == 2.0,
    )


class ShiftedClock:
    """``torque(t, q, qd, z)`` of a controller whose clock reads ``t + t0`` (a run that
    starts at t = 0 in the middle of a motion, e.g. the stroboscopic map); ``last`` passed
    through for the log."""

    def __init__(self, ctrl: Controller, t0: float):
        self.ctrl, self.t0 = ctrl, float(t0)

    def __call__(self, t, q, qd, z):
        return self.ctrl(t + self.t0, q, qd, z)

    @property
    def last(self):
        return self.ctrl.last


def compiled_call(torque, z, data=None):
    """The compiled form of ``torque(t, q, qd, z)`` (:meth:`Controller.__call__`, or a
    :class:`ShiftedClock`'s) for a loop that calls it at many states in one mode ``z`` (the
    hybrid engine's quiet rows, :mod:`tiltbot_mj.hybrid.quiet`): ``(ctrl, t_offset, kind,
    foot, stable, args)``: the controller, the offset of its clock, and the arguments of
    :func:`tiltbot_mj.control._kernels.state_torque` (at time ``t + t_offset``; ``args`` those
    after ``q, qd`` and before ``out``). The loop reports back through :func:`compiled_done`.
    With ``data`` (an MjData of the controller's model), the arguments are those of
    :meth:`Controller.step` on ``data`` (its address and arrays) instead of the scratch data's
    (the MuJoCo loop, ``sim._kernels.control_row``).

    None where the compiled form does not apply: not a plain :class:`Controller` (a subclass
    may change the call), a trajectory that the kernel does not know (evaluated in Python), or
    MuJoCo's library not loadable from compiled code (:mod:`tiltbot_mj._mjlib`)."""
    t_offset = 0.0
    if type(torque) is ShiftedClock:
        torque, t_offset = torque.ctrl, torque.t0
    ctrl = torque
    if type(ctrl) is not Controller or not _mjlib.AVAILABLE:
        return None
    traj = ctrl.trajectory
    if traj is not ctrl._packed_for or ctrl._filter.revision != ctrl._packed_revision:
        ctrl._pack(traj)
    if ctrl._traj[0] == 0.0:
        return None
    foot, kind, stable, _ = ctrl._mode(z)
    d = ctrl._scratch if data is None else data
    views = ctrl._views
    if views is None or views[0] is not d:
        views = ctrl._bind(d)
    args = (ctrl.model._address, d._address, ctrl._M, ctrl._cfg, ctrl._traj, ctrl._tbuf,
            tuple(views[1:]))  # fmt: skip
    return ctrl, t_offset, kind, foot, stable, args


def compiled_mode(ctrl: Controller, z) -> tuple[int, int, int]:
    """``(kind, foot, stable)`` of mode ``z`` for the compiled step (``foot`` -1 in double
    support with the "com" rule); also keeps the foot of a single-support mode as the one to
    hold in double support, as a call in mode ``z`` does."""
    foot, kind, stable, _ = ctrl._mode(z)
    return kind, foot, stable


def compiled_done(ctrl, t, z, out, foot, n_saturated, data=None) -> None:
    """After ``n`` compiled calls of :func:`compiled_call`'s form in mode ``z``, the last at
    time t (the controller's clock) with output ``out`` (OUT_SIZE,) and foot ``foot``,
    ``n_saturated`` of them saturated: the controller's state as ``n`` calls of
    :meth:`Controller.__call__` (with ``data``: of :meth:`Controller.step` on it) leave it
    (``last``, the saturation count, the foot held in double support; without ``data``, the
    scratch data's time)."""
    _, _, _, label = ctrl._mode(z)
    if label is None:
        ctrl._held_foot = int(foot)
        label = _LABELS[int(foot)] + "flat"
    if data is None:
        ctrl._scratch.time = t
    ctrl.saturation_count += int(n_saturated)
    ctrl.last = _control_step(t, out, label)


__all__ = [
    "Controller",
    "ShiftedClock",
    "ControlStep",
    "ZmpFilter",
    "ZmpCoefficients",
    "Correction",
    "STABLE_MODES",
    "DEFAULT_ERROR_THRESHOLD",
    "DOUBLE_SUPPORT_RULES",
    "VARIANTS",
]

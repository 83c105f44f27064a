"""Mode-aware computed-torque control and the ZMP filter of the paper (sections 3.1-3.2).

Equations of motion of the free robot, eq. (1), with the active contact constraints, eq. (4)::

    M(q) qdd + bias(q, qd) = S^T tau + Jc^T lam        bias = N + G  (MuJoCo's qfrc_bias)
    Jc qdd + Jcdot qd = 0                              (each constrained point does not move)

``q = (xi, eta, alpha, beta1..beta5)`` (8,), ``S = [0_(5x3) I_5]`` (only the joints are driven),
``Jc`` (k, 8) and ``lam`` (k,) the constraint forces. ``k`` follows the mode z (docs/conventions.md):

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
``N_s + G_s = bias[3:]``: the paper's eq. (5)-(6), which :func:`fixed_base_torque` computes and
the controller uses verbatim in z = 2.

Why the fixed-base form diverges once the light foot tilts (the issue's report). In a tilted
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

ZMP prediction, eq. (7). With the stance foot held (its 3 flat-foot constraints), the unactuated
rows give ``lam`` affine in ``beta_dd``, independent of ``tau``::

    a   = -Jc_a^-1 (Jc_b beta_dd + Jcdot qd)
    lam = Jc_a^-T (M_aa a + M_ab beta_dd + bias_a) = L beta_dd + l_0

``f_y = lam[1]`` is the vertical force and ``mu_z = lam[2] + s_x lam[1] - s_z lam[0]`` the CCW
moment of the contact wrench about the world origin (``s`` the sole centre), so that the ZMP on
the ground z = 0 is ``p_zmp = mu_z / f_y`` as in (7) (:func:`zmp_coefficients`).

ZMP filter, eqs. (8)-(10), with the typo of (9) fixed (docs/conventions.md): on the violated bound
``b`` (``b_lower`` = b_* or ``b_upper`` = b^*), ``A beta_dd = rhs`` with
``A_i = mu_z,i - b f_y,i`` and ``rhs = b f_y,0 - mu_z,0``; the correction closest to the nominal
``beta_dd_n`` is ``beta_dd_c = A^# rhs + (I - A^# A) beta_dd_n``, ``A^# = A^T / (A A^T)``.
The "ankle" variant solves the same equation with only the stance ankle's acceleration free.

Unloading (decided here; the paper is silent). If the nominal accelerations give a predicted
normal force ``f_y <= 0`` the ZMP is undefined and (8)-(9) lose their meaning: ``mu_z = b f_y``
with ``f_y <= 0`` puts a formal ZMP on the bound while the foot still leaves the ground. Such a
command is a take-off, a transition the paper governs by ``f_y`` alone (section 2.3; its stepover
has a ballistic phase). The filter therefore passes the nominal accelerations unchanged
(``active`` False, predicted ZMP NaN) and leaves the take-off to happen. The same applies when
a correction would itself unload the foot, or when the free joints cannot move the ZMP
(``A`` restricted to them is zero).

Implementation. :meth:`Controller.step` (the per-step path of a MuJoCo loop) runs all of the
above in one compiled kernel (``tiltbot_mj._kernels.controller_step``); the functions of this
module and :meth:`Controller.step_reference` are the readable reference it is tested against
(tests/test_kernels.py: equal up to rounding in every mode).

Ground, frames: the ground is z = 0; all points are world (x, z); angles and moments are CCW in
the x-z plane (about world -y, the axis of every hinge).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import mujoco
import numpy as np

from tiltbot_mj.control import _kernels
from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.model.mjcf import check_model
from tiltbot_mj.control.trajectories import CosineBlendTrajectory, CosineTrajectory, _check_time

NQ = 8
NU = 5
NBASE = 3

# Mode z -> (stance foot index 0 = ref / 1 = opp, kind). Kinds: "flat" (3 rows), "edge_left",
# "edge_right" (2 rows, the touching edge has the smaller / larger world x).
_MODE_CONSTRAINTS = {
    1: (0, "edge_right"),
    2: (0, "flat"),
    3: (0, "edge_left"),
    4: (1, "edge_right"),
    5: (1, "flat"),
    6: (1, "edge_left"),
}
STABLE_MODES = {2: 0, 5: 1}  # z -> stance foot index
VARIANTS = ("all", "ankle")
DOUBLE_SUPPORT_RULES = ("last", "com")  # which foot the controller holds in double support
# Default threshold of the control error norm ||e||, e = K_P (beta_d - beta) + K_D (beta_d' -
# beta'), rad/s^2, above which the filter is kept off (after a collision). 50 rad/s^2 is e.g. a
# joint-velocity jump of 1.25 rad/s at K_D = 40: above what the filter's own corrections leave
# behind in smooth motion (tests/test_control.py measures it), below a landing's velocity jumps.
DEFAULT_ERROR_THRESHOLD = 50.0

# Rows of the flat-foot angle constraint: ref foot angle alpha, opp foot angle
# phi = alpha + beta1 + ... + beta5 + pi (CCW), both constant in q.
_ANGLE_ROWS = (
    np.array([0, 0, 1, 0, 0, 0, 0, 0], dtype=float),
    np.array([0, 0, 1, 1, 1, 1, 1, 1], dtype=float),
)
# Hinges between the base and each foot: alpha only (ref); alpha, beta1..beta5 (opp).
_N_HINGES = (1, 6)


# --------------------------------------------------------------------------------------------
# validation helpers


def _array(name: str, value, shape: tuple) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of numbers of shape {shape}, "
                        f"got {type(value).__name__}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}; pass {name} for the "
                         "8 coordinates (xi, eta, alpha, beta1..beta5) or 5 joints as documented")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN or inf; check the state or the model")
    return a


def _constraint_arrays(Jc, jdot_qdot) -> tuple[np.ndarray, np.ndarray]:
    if Jc is None:
        Jc = np.zeros((0, NQ))
    Jc = np.asarray(Jc, dtype=float)
    if Jc.ndim != 2 or Jc.shape[1] != NQ or Jc.shape[0] > NBASE:
        raise ValueError(f"Jc must have shape (k, 8) with k = 0..3 active constraints, got "
                         f"{Jc.shape}; pass the stance foot's constraint rows only")
    k = Jc.shape[0]
    if jdot_qdot is None:
        jdot_qdot = np.zeros(k)
    jd = _array("jdot_qdot", jdot_qdot, (k,))
    if not np.all(np.isfinite(Jc)):
        raise ValueError("Jc must be finite, got NaN or inf; check the state")
    return Jc, jd


def _check_mass(M, bias) -> tuple[np.ndarray, np.ndarray]:
    return _array("M", M, (NQ, NQ)), _array("bias", bias, (NQ,))


# --------------------------------------------------------------------------------------------
# pure core: arrays in, arrays out


def fixed_base_torque(M: np.ndarray, bias: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The paper's stable-contact computed torque, eq. (5)-(6): ``tau = M_s v + N_s + G_s``.

    Args:
      M: (8, 8) mass matrix of the free robot; ``M_s = M[3:, 3:]``.
      bias: (8,) ``N + G`` (MuJoCo's ``qfrc_bias``); ``N_s + G_s = bias[3:]``.
      v: (5,) desired joint accelerations, rad/s^2.

    Returns:
      (5,) joint torques, N m. Exact only when the base (xi, eta, alpha) is held (z = 2).
    """
    M, bias = _check_mass(M, bias)
    v = _array("v", v, (NU,))
    return M[3:, 3:] @ v + bias[3:]


def inverse_dynamics(M: np.ndarray, bias: np.ndarray, Jc: np.ndarray | None,
                     jdot_qdot: np.ndarray | None, v: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Torques for ``beta_dd = v`` under the active constraints (module docstring, KKT system).

    Args:
      M: (8, 8) mass matrix of the free robot (``mj_fullM``).
      bias: (8,) ``N + G`` (``qfrc_bias``), generalized forces.
      Jc: (k, 8) active constraint Jacobian, k = 0 (flight, ``None`` allowed), 2 (tilted: the
        edge point's world x, z velocity) or 3 (flat: sole centre x, z and the foot angle rate);
        the rows restricted to (xi, eta, alpha) must have full rank k.
      jdot_qdot: (k,) ``Jcdot qd``, the constrained points' acceleration at ``qdd = 0``.
      v: (5,) desired joint accelerations, rad/s^2.

    Returns:
      ``(tau, qdd, lam)``: (5,) joint torques N m; (8,) the resulting accelerations, whose
      ``qdd[3:]`` equals ``v``; (k,) constraint forces (forces N in world x, z at the constrained
      point, and for k = 3 the CCW moment N m about the sole centre).
    """
    M, bias = _check_mass(M, bias)
    v = _array("v", v, (NU,))
    Jc, jd = _constraint_arrays(Jc, jdot_qdot)
    return _inverse_dynamics(M, bias, Jc, jd, v)


def _inverse_dynamics(M, bias, Jc, jd, v):
    k = Jc.shape[0]
    rhs_a = -(M[:3, 3:] @ v) - bias[:3]
    if k == 0:
        a = np.linalg.solve(M[:3, :3], rhs_a)
        lam = np.zeros(0)
        tau = M[3:, :3] @ a + M[3:, 3:] @ v + bias[3:]
        return tau, np.concatenate((a, v)), lam
    Ja = Jc[:, :3]
    Jb = Jc[:, 3:]
    K = np.zeros((3 + k, 3 + k))
    K[:3, :3] = M[:3, :3]
    K[:3, 3:] = -Ja.T
    K[3:, :3] = Ja
    rhs = np.concatenate((rhs_a, -jd - Jb @ v))
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        raise ValueError("the constraint rows on (xi, eta, alpha) are rank deficient; pass at "
                         "most 3 independent constraints of one foot") from None
    a = sol[:3]
    lam = sol[3:]
    tau = M[3:, :3] @ a + M[3:, 3:] @ v + bias[3:] - Jb.T @ lam
    return tau, np.concatenate((a, v)), lam


def _inverse_dynamics_fast(M, bias, Jc, jd, v) -> np.ndarray:
    """Torques of :func:`_inverse_dynamics` for the controller's own constraint rows.

    Uses their structure instead of a general solve: the slide columns of a point's rows are
    the identity, ``Jc_a = [[1, 0, u], [0, 1, w]]``, and a flat foot adds the angle row
    ``[0, 0, 1]`` (module docstring, table). k = 3: the rows fix ``a`` directly and
    ``Jc_a^T lam = g`` is triangular. k = 2: ``a = a_p + n s`` with ``n = (-u, -w, 1)`` spanning
    the free tilt, and ``s`` from the projection ``n^T g = 0`` of the unactuated rows.
    """
    k = Jc.shape[0]
    r = -jd - Jc[:, 3:] @ v
    u = Jc[0, 2]
    w = Jc[1, 2]
    if k == 3:
        a2 = r[2]
        a = np.array((r[0] - u * a2, r[1] - w * a2, a2))
        g = M[:3, :3] @ a + M[:3, 3:] @ v + bias[:3]
        lam = np.array((g[0], g[1], g[2] - u * g[0] - w * g[1]))
    else:
        n = np.array((-u, -w, 1.0))
        ap = np.array((r[0], r[1], 0.0))
        Mn = M[:3, :3] @ n
        g_p = M[:3, :3] @ ap + M[:3, 3:] @ v + bias[:3]
        a = ap - (n @ g_p) / (n @ Mn) * n
        g = M[:3, :3] @ a + M[:3, 3:] @ v + bias[:3]
        lam = g[:2]
    return M[3:, :3] @ a + M[3:, 3:] @ v + bias[3:] - Jc[:, 3:].T @ lam


def computed_torque(M: np.ndarray, bias: np.ndarray, Jc: np.ndarray | None,
                    jdot_qdot: np.ndarray | None, v: np.ndarray) -> np.ndarray:
    """Joint torques (5,) N m with ``beta_dd = v`` exactly under the constraints ``Jc``.

    Same arguments as :func:`inverse_dynamics`. For the reference foot flat
    (``Jc = [I_3 0]``, ``jdot_qdot = 0``) this returns the paper's form
    :func:`fixed_base_torque` computed as such.
    """
    M, bias = _check_mass(M, bias)
    v = _array("v", v, (NU,))
    Jc, jd = _constraint_arrays(Jc, jdot_qdot)
    if (Jc.shape[0] == 3 and np.array_equal(Jc[:, :3], np.eye(3)) and not np.any(Jc[:, 3:])
            and not np.any(jd)):
        return M[3:, 3:] @ v + bias[3:]
    return _inverse_dynamics(M, bias, Jc, jd, v)[0]


def point_jacobian(anchors: np.ndarray, point: np.ndarray, qd: np.ndarray, n_hinges: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian of a world point fixed to a foot, and its ``Jdot qd`` term.

    The chain is planar: the base slides along world x (xi) and z (eta) and the hinges alpha,
    beta1..beta5 turn CCW about world -y at the anchors. A point ``p`` on the body after the
    first ``n_hinges`` hinges has ``dp/dxi = (1, 0)``, ``dp/deta = (0, 1)`` and for hinge j
    ``dp/dq_j = perp(p - a_j)``, ``perp(x, z) = (-z, x)``; with the body angles
    ``theta_k = q_2 + ... + q_(2+k)`` the acceleration at ``qdd = 0`` is
    ``-sum_k theta_k'^2 (a_(k+1) - a_k)`` (``a_n = p``), the centripetal terms.

    Args:
      anchors: (6, 2) world (x, z) of the hinge axes alpha, beta1..beta5 (``xanchor``).
      point: (2,) world (x, z) of the point.
      qd: (8,) generalized velocities.
      n_hinges: 1 for a point on the reference foot, 6 for one on the opposite foot.

    Returns:
      ``(J, jdot_qdot)``: (2, 8) and (2,).
    """
    n = int(n_hinges)
    if n not in (1, 6):
        raise ValueError(f"n_hinges must be 1 (reference foot) or 6 (opposite foot), got {n}")
    anchors = _array("anchors", anchors, (6, 2))
    point = _array("point", point, (2,))
    qd = _array("qd", qd, (NQ,))
    J = np.zeros((2, NQ))
    J[0, 0] = 1.0
    J[1, 1] = 1.0
    r = point - anchors[:n]
    J[0, 2:2 + n] = -r[:, 1]
    J[1, 2:2 + n] = r[:, 0]
    omega = np.cumsum(qd[2:2 + n])
    seg = np.empty((n, 2))
    seg[:-1] = anchors[1:n] - anchors[:n - 1]
    seg[-1] = point - anchors[n - 1]
    return J, -(omega * omega) @ seg


class ZmpCoefficients(NamedTuple):
    """Eq. (7): ``p_zmp = (mu_z0 + mu_zi . beta_dd) / (f_y0 + f_yi . beta_dd)``.

    Attributes:
      f_y0: vertical ground force at ``beta_dd = 0``, N.
      f_yi: (5,) its sensitivities to the joint accelerations, N s^2/rad.
      mu_z0: CCW moment of the ground reaction about the world origin at ``beta_dd = 0``, N m.
      mu_zi: (5,) its sensitivities, N m s^2/rad.
    """

    f_y0: float
    f_yi: np.ndarray
    mu_z0: float
    mu_zi: np.ndarray

    def normal_force(self, beta_dd: np.ndarray) -> float:
        """Predicted vertical force on the stance foot, N, for joint accelerations (5,)."""
        return float(self.f_y0 + self.f_yi @ beta_dd)

    def zmp(self, beta_dd: np.ndarray) -> float:
        """Predicted ZMP (world x, m) for (5,) joint accelerations; NaN if ``f_y <= 0``."""
        f = self.f_y0 + self.f_yi @ beta_dd
        if not f > 0.0:
            return math.nan
        return float((self.mu_z0 + self.mu_zi @ beta_dd) / f)


def zmp_coefficients(M: np.ndarray, bias: np.ndarray, Jc: np.ndarray, jdot_qdot: np.ndarray,
                     sole: np.ndarray) -> ZmpCoefficients:
    """Coefficients of eq. (7) with the stance foot held (module docstring).

    Args:
      M: (8, 8) mass matrix; bias: (8,) ``N + G``.
      Jc: (3, 8) the stance foot's flat constraint rows: world x and z velocity of its sole
        centre and its CCW angle rate (for the reference foot ``[I_3 0]``).
      jdot_qdot: (3,) their ``Jcdot qd``.
      sole: (2,) world (x, z) of the stance foot's sole centre, m.

    Returns:
      :class:`ZmpCoefficients` (the ground is z = 0).
    """
    M, bias = _check_mass(M, bias)
    Jc = _array("Jc", Jc, (3, NQ))
    jd = _array("jdot_qdot", jdot_qdot, (3,))
    sole = _array("sole", sole, (2,))
    return _zmp_coefficients(M, bias, Jc, jd, sole[0], sole[1])


def _zmp_coefficients(M, bias, Jc, jd, s_x, s_z) -> ZmpCoefficients:
    Ja = Jc[:, :3]
    if Ja[2, 0] == 0.0 and Ja[2, 1] == 0.0 and Ja[2, 2] == 1.0 and Ja[0, 1] == 0.0 \
            and Ja[1, 0] == 0.0 and Ja[0, 0] == 1.0 and Ja[1, 1] == 1.0:
        # the controller's rows: Ja = [[1, 0, u], [0, 1, w], [0, 0, 1]], inverted in closed form
        u = Ja[0, 2]
        w = Ja[1, 2]
        B = np.column_stack((Jc[:, 3:], jd))
        X = B.copy()
        X[0] -= u * B[2]
        X[1] -= w * B[2]
        Y = np.column_stack((M[:3, 3:], bias[:3])) - M[:3, :3] @ X
        Y[2] -= u * Y[0] + w * Y[1]
        return _coefficients_from_lam(Y[:, :5], Y[:, 5], s_x, s_z)
    try:
        # X = Ja^-1 [Jb | jd]: base accelerations a = -X[:, :5] beta_dd - X[:, 5]
        X = np.linalg.solve(Ja, np.column_stack((Jc[:, 3:], jd)))
        # lam = Ja^-T (M_aa a + M_ab beta_dd + bias_a)
        Y = np.column_stack((M[:3, 3:], bias[:3])) - M[:3, :3] @ X
        Y = np.linalg.solve(Ja.T, Y)
    except np.linalg.LinAlgError:
        raise ValueError("the stance foot's constraint rows on (xi, eta, alpha) are singular; "
                         "pass its sole-centre x, z and angle rows") from None
    return _coefficients_from_lam(Y[:, :5], Y[:, 5], s_x, s_z)


def _coefficients_from_lam(L, l0, s_x, s_z) -> ZmpCoefficients:
    # lam = (f_x, f_y, mu about the sole centre); moment about the origin: mu + s_x f_y - s_z f_x
    mu_i = L[2] + s_x * L[1] - s_z * L[0]
    mu_0 = l0[2] + s_x * l0[1] - s_z * l0[0]
    return ZmpCoefficients(float(l0[1]), L[1].copy(), float(mu_0), mu_i)


@dataclasses.dataclass(frozen=True)
class Correction:
    """Outcome of :func:`correct_zmp`.

    Attributes:
      beta_dd: (5,) the accelerations to command, rad/s^2.
      active: the nominal accelerations were replaced.
      bound: the bound the ZMP was put on (world x, m), NaN if not active.
      zmp_nominal: predicted ZMP of the nominal accelerations, NaN if undefined.
      unloading: the nominal (or corrected) accelerations give ``f_y <= 0``.
    """

    beta_dd: np.ndarray
    active: bool
    bound: float
    zmp_nominal: float
    unloading: bool


def correct_zmp(coef: ZmpCoefficients, beta_dd_nominal: np.ndarray, b_lower: float,
                b_upper: float, free_joints=None) -> Correction:
    """The ZMP filter, eqs. (8)-(10) with (9) corrected: minimum-norm change onto the bound.

    Args:
      coef: eq. (7) coefficients (:func:`zmp_coefficients`).
      beta_dd_nominal: (5,) nominal joint accelerations ``beta_dd_n``, rad/s^2.
      b_lower, b_upper: the security interval [b_*, b^*], world x, m (``b_lower < b_upper``).
      free_joints: indices (0..4) of the joints the correction may change; ``None`` = all five
        (the paper's (10)); ``[0]`` or ``[4]`` = the stance ankle only (Hirai-style variant).

    Returns:
      :class:`Correction`. Inside the bounds, or when the ZMP is undefined (module docstring,
      "Unloading"), ``beta_dd`` is ``beta_dd_nominal`` and ``active`` is False.
    """
    bn = _array("beta_dd_nominal", beta_dd_nominal, (NU,))
    if not (math.isfinite(b_lower) and math.isfinite(b_upper) and b_lower < b_upper):
        raise ValueError(f"need finite bounds b_lower < b_upper, got {b_lower}, {b_upper}; "
                         "reduce the margin")
    sel = None if free_joints is None else np.asarray(free_joints, dtype=int)
    return Correction(*_correct(coef, bn, b_lower, b_upper, sel))


def _correct(coef, bn, b_lower, b_upper, sel) -> tuple:
    """(beta_dd, active, bound, zmp_nominal, unloading): the fields of :class:`Correction`."""
    f_yi = coef.f_yi
    mu_zi = coef.mu_zi
    f_n = coef.f_y0 + f_yi @ bn
    if not f_n > 0.0:
        return bn, False, math.nan, math.nan, True
    p_n = (coef.mu_z0 + mu_zi @ bn) / f_n
    if b_lower <= p_n <= b_upper:
        return bn, False, math.nan, p_n, False
    b = b_lower if p_n < b_lower else b_upper
    A = mu_zi - b * f_yi                    # eq. (9), typo fixed
    rhs = b * coef.f_y0 - coef.mu_z0
    if sel is None:
        # beta_c = A^# rhs + (I - A^# A) beta_n with A^# = A^T / (A A^T), eq. (10)
        aa = A @ A
        if not aa > 1e-300:
            return bn, False, math.nan, p_n, False
        pinv = A / aa
        bc = pinv * rhs + bn - pinv * (A @ bn)
    else:
        As = A[sel]
        aa = As @ As
        if not aa > 1e-12 * (A @ A):
            return bn, False, math.nan, p_n, False
        bc = bn.copy()
        bc[sel] += As * ((rhs - A @ bn) / aa)
    if not coef.f_y0 + f_yi @ bc > 0.0:
        return bn, False, math.nan, p_n, True
    return bc, True, b, p_n, False


# --------------------------------------------------------------------------------------------
# MuJoCo side: constraint rows of a foot, the filter, the controller


class _Kinematics:
    """Constraint rows of either foot from a ``MjData`` whose kinematics are current.

    The lean per-step twin of :func:`point_jacobian` (same formulas, with the identity
    ``sum_k w_k^2 (a_(k+1) - a_k) = -sum_k (w_k^2 - w_(k-1)^2) (p - a_k)``); it writes into
    preallocated rows, so the arrays it returns are overwritten by its next call.
    Relies on the joint order of ``check_model``: joints 2..7 are alpha, beta1..beta5.
    """

    def __init__(self, model: mujoco.MjModel):
        check_model(model)
        self.sole_sites = (model.site("ref_sole").id, model.site("opp_sole").id)
        self.edge_sites = (
            (model.site("ref_edge_neg").id, model.site("ref_edge_pos").id),
            (model.site("opp_edge_neg").id, model.site("opp_edge_pos").id),
        )
        self._ref_flat = np.zeros((3, NQ))
        self._ref_flat[0, 0] = self._ref_flat[1, 1] = self._ref_flat[2, 2] = 1.0
        self._ref_flat.flags.writeable = False
        self._zero3 = np.zeros(3)
        self._zero3.flags.writeable = False
        self._opp_flat = np.zeros((3, NQ))
        self._opp_flat[0, 0] = self._opp_flat[1, 1] = 1.0
        self._opp_flat[2] = _ANGLE_ROWS[1]
        self._edge = (np.zeros((2, NQ)), np.zeros((2, NQ)))
        for J in self._edge:
            J[0, 0] = J[1, 1] = 1.0

    def _point(self, data, p_x: float, p_z: float, n: int, J: np.ndarray) -> np.ndarray:
        a = data.xanchor[2:2 + n]
        r_x = p_x - a[:, 0]
        r_z = p_z - a[:, 2]
        J[0, 2:2 + n] = -r_z
        J[1, 2:2 + n] = r_x
        w2 = np.cumsum(data.qvel[2:2 + n])
        w2 *= w2
        c = w2.copy()
        c[1:] -= w2[:-1]
        return np.array((-(c @ r_x), -(c @ r_z)))

    def edges_x(self, data, foot: int) -> tuple[float, float]:
        """World x of the foot's (left, right) edge."""
        i, j = self.edge_sites[foot]
        x0 = data.site_xpos[i, 0]
        x1 = data.site_xpos[j, 0]
        return (x0, x1) if x0 <= x1 else (x1, x0)

    def flat_rows(self, data, foot: int) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(Jc (3, 8), jdot_qdot (3,), sole x, sole z) of the foot held flat."""
        p = data.site_xpos[self.sole_sites[foot]]
        s_x = p[0]
        s_z = p[2]
        if foot == 0:  # sole centre = (xi, eta): constant rows, no centripetal term
            return self._ref_flat, self._zero3, s_x, s_z
        jd2 = self._point(data, s_x, s_z, _N_HINGES[1], self._opp_flat)
        return self._opp_flat, np.array((jd2[0], jd2[1], 0.0)), s_x, s_z

    def edge_rows(self, data, foot: int, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(Jc (2, 8), jdot_qdot (2,)) of the foot's touching edge ("edge_left"/"edge_right")."""
        i, j = self.edge_sites[foot]
        x = data.site_xpos
        left_is_i = x[i, 0] <= x[j, 0]
        k = i if left_is_i == (side == "edge_left") else j
        return self._edge[foot], self._point(data, x[k, 0], x[k, 2], _N_HINGES[foot],
                                             self._edge[foot])


def _stance_index(stance) -> int:
    if stance in ("ref", 0):
        return 0
    if stance in ("opp", 1):
        return 1
    raise ValueError(f"stance must be 'ref', 'opp' or None, got {stance!r}")


class ZmpFilter:
    """The paper's corrective controller, eqs. (7)-(10), for either foot standing.

    Args:
      model: a compiled tiltbot model.
      margin: distance (m) of the security interval [b_*, b^*] inside the stance foot's edges,
        ``0 <= margin < foot length / 2``.
      variant: ``"all"`` (minimum-norm change of all five joint accelerations, eq. (10)) or
        ``"ankle"`` (only the stance ankle: beta1 when the reference foot stands, beta5 when the
        opposite one does).

    Every method reads ``data`` as left by ``mj_forward`` or ``mj_step1`` (kinematics, the mass
    matrix and ``qfrc_bias`` current). ``stance`` is ``"ref"``, ``"opp"`` or ``None``: with
    ``None`` the contacts of ``data`` are classified (this needs the constraint forces, i.e.
    ``mj_forward`` or ``mj_step``, not ``mj_step1``) and in flight or double support there is no
    stance foot: ``bounds`` gives NaNs, ``predict`` NaN and ``correct`` passes the nominal
    accelerations through.
    """

    def __init__(self, model: mujoco.MjModel, margin: float = 0.02, variant: str = "all"):
        check_model(model)
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        try:
            margin = float(margin)
        except (TypeError, ValueError):
            raise TypeError(f"margin must be a number (m), got {type(margin).__name__}") from None
        self.model = model
        self.kin = _Kinematics(model)
        half = 0.5 * float(np.linalg.norm(model.site("ref_edge_pos").pos
                                          - model.site("ref_edge_neg").pos))
        if not (math.isfinite(margin) and 0.0 <= margin < half):
            raise ValueError(f"margin must be in [0, {half:g}) m (half the foot), got {margin}")
        self.margin = margin
        self.variant = variant
        self._free = (None, None) if variant == "all" else (np.array([0]), np.array([4]))
        self._classifier = None
        self._M = np.zeros((NQ, NQ))

    # -- internal fast paths (no validation; M given) --

    def _coefficients(self, data, foot: int, M: np.ndarray) -> ZmpCoefficients:
        Jc, jd, s_x, s_z = self.kin.flat_rows(data, foot)
        if foot == 0:  # Jc = [I 0], jdot = 0: lam = M[:3, 3:] beta_dd + bias[:3] directly
            return _coefficients_from_lam(M[:3, 3:], data.qfrc_bias[:3], s_x, s_z)
        return _zmp_coefficients(M, data.qfrc_bias, Jc, jd, s_x, s_z)

    def _bounds(self, data, foot: int) -> tuple[float, float]:
        left, right = self.kin.edges_x(data, foot)
        return float(left + self.margin), float(right - self.margin)

    def _foot(self, data, stance) -> int | None:
        if stance is not None:
            return _stance_index(stance)
        if self._classifier is None:
            self._classifier = ContactClassifier(self.model)
        s = self._classifier.classify(data).stance
        return None if s is None else _stance_index(s)

    def _prepare(self, data):
        if not isinstance(data, mujoco.MjData):
            raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")
        mujoco.mj_fullM(self.model, data, self._M)
        return self._M

    # -- public API --

    def bounds(self, data: mujoco.MjData, stance=None) -> tuple[float, float]:
        """``(b_lower, b_upper)``: world x of the stance foot's edges moved ``margin`` inwards."""
        if not isinstance(data, mujoco.MjData):
            raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")
        foot = self._foot(data, stance)
        if foot is None:
            return math.nan, math.nan
        return self._bounds(data, foot)

    def coefficients(self, data: mujoco.MjData, stance=None) -> ZmpCoefficients | None:
        """Eq. (7) coefficients with the stance foot held; ``None`` without a stance foot."""
        M = self._prepare(data)
        foot = self._foot(data, stance)
        if foot is None:
            return None
        return self._coefficients(data, foot, M)

    def predict(self, data: mujoco.MjData, beta_dd: np.ndarray, stance=None) -> float:
        """ZMP (world x, m) that joint accelerations (5,) would give with the stance foot held.

        NaN if they unload the foot (predicted ``f_y <= 0``) or without a stance foot.
        """
        bdd = _array("beta_dd", beta_dd, (NU,))
        coef = self.coefficients(data, stance)
        return math.nan if coef is None else coef.zmp(bdd)

    def correct_full(self, data: mujoco.MjData, beta_dd_nominal: np.ndarray, stance=None
                     ) -> Correction:
        """Like :meth:`correct`, returning the whole :class:`Correction`."""
        bn = _array("beta_dd_nominal", beta_dd_nominal, (NU,))
        M = self._prepare(data)
        foot = self._foot(data, stance)
        if foot is None:
            return Correction(bn, False, math.nan, math.nan, False)
        coef = self._coefficients(data, foot, M)
        b_lower, b_upper = self._bounds(data, foot)
        return Correction(*_correct(coef, bn, b_lower, b_upper, self._free[foot]))

    def correct(self, data: mujoco.MjData, beta_dd_nominal: np.ndarray, stance=None
                ) -> tuple[np.ndarray, bool]:
        """``(beta_dd, active)``: the nominal accelerations (5,), or if their ZMP leaves
        [b_*, b^*] the minimum-norm ones that put it on the violated bound (eq. (10))."""
        c = self.correct_full(data, beta_dd_nominal, stance)
        return c.beta_dd, c.active


@dataclasses.dataclass(slots=True)
class ControlStep:
    """What the controller did in its last call (a new object per call).

    Attributes:
      t: time, s.
      tau: (5,) joint torques sent, N m (after saturation).
      beta_dd: (5,) commanded joint accelerations ``v``, rad/s^2 (after the filter).
      beta_dd_nominal: (5,) the nominal law (6), rad/s^2.
      filter_active: the ZMP filter replaced the nominal accelerations.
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


_NAN2 = np.array([math.nan, math.nan])
_NAN2.flags.writeable = False
_NO_ROWS = np.zeros((0, NQ))
_NO_JD = np.zeros(0)
_LABELS = ("ref_", "opp_")
# z -> (foot, kernel kind, stable, label) of Controller.step
_STEP_MODES = {0: (0, _kernels.FLIGHT, 0, "flight")}
for _z, (_foot, _kind) in _MODE_CONSTRAINTS.items():
    _STEP_MODES[_z] = (_foot, {"flat": _kernels.FLAT, "edge_left": _kernels.EDGE_LEFT,
                               "edge_right": _kernels.EDGE_RIGHT}[_kind],
                       int(_z in STABLE_MODES), _LABELS[_foot] + _kind)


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
      margin, variant: of the :class:`ZmpFilter`.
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

    Use ``ctrl(t, q, qd, z)`` from a state (it fills an internal scratch ``MjData``), or
    ``ctrl.step(t, data, z)`` inside a MuJoCo loop. ``z`` is the mode 0..6, or ``None`` (or -1)
    for double support. ``ctrl.last`` is the :class:`ControlStep` of the last call and
    ``ctrl.saturation_count`` counts the calls in which a limit clipped.
    """

    def __init__(self, model: mujoco.MjModel, trajectory, kp=400.0, kd=40.0,
                 torque_limit=None, correction: bool = True, margin: float = 0.02,
                 variant: str = "all", error_threshold: float = DEFAULT_ERROR_THRESHOLD,
                 double_support: str = "last", correction_legs=None):
        check_model(model)
        if double_support not in DOUBLE_SUPPORT_RULES:
            raise ValueError(f"double_support must be one of {DOUBLE_SUPPORT_RULES}, got "
                             f"{double_support!r}")
        # "last": hold the last single-support stance foot (module docstring); "com": hold the
        # foot whose sole centre is nearer (in world x) to the robot's COM, i.e. the foot that
        # carries most of the weight in a slow weight shift. Assumption of "com": the stance
        # of a closed chain is decided by where the COM is, not by the contact forces.
        self.double_support = double_support
        self._root = model.body("foot_ref").id
        if not callable(trajectory):
            raise TypeError("trajectory must be callable as trajectory(t) -> (beta_d, "
                            "beta_d_dot, beta_d_ddot); pass a CosineTrajectory")
        self.model = model
        self.trajectory = trajectory
        self.kp = self._gain("kp", kp)
        self.kd = self._gain("kd", kd)
        if torque_limit is None:
            self.torque_limit = None
        else:
            lim = np.broadcast_to(np.asarray(torque_limit, dtype=float), (NU,)).copy()
            if not np.all(lim > 0) or not np.all(np.isfinite(lim)):
                raise ValueError(f"torque_limit must be positive and finite (N m) or None, "
                                 f"got {torque_limit}")
            self.torque_limit = lim
        self.correction = bool(correction)
        self.correction_legs = None
        if correction_legs is not None:
            if not hasattr(trajectory, "leg_at"):
                raise TypeError("correction_legs needs a key-pose trajectory with leg_at(t) "
                                "(CosineBlendTrajectory); drop correction_legs or give poses")
            try:
                legs = np.asarray(correction_legs, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise TypeError("correction_legs must be a list of leg indices") from None
            if not np.all(np.isfinite(legs)) or np.any(legs != np.round(legs)) or np.any(legs < 0):
                raise ValueError(f"correction_legs must be non-negative integers, got "
                                 f"{correction_legs}; give leg indices 0..K-1")
            self.correction_legs = frozenset(int(k) for k in legs)
        self.filter = ZmpFilter(model, margin=margin, variant=variant)
        try:
            self.error_threshold = float(error_threshold)
        except (TypeError, ValueError):
            raise TypeError("error_threshold must be a number (rad/s^2)") from None
        if not self.error_threshold > 0:
            raise ValueError(f"error_threshold must be positive (rad/s^2), got "
                             f"{error_threshold}")
        self.kin = self.filter.kin
        self._M = np.zeros((NQ, NQ))
        self._scratch = mujoco.MjData(model)
        self._held_foot = 0  # foot held in double support: the last single-support stance foot
        self._views = None  # (data, its arrays) of the last MjData stepped
        self._tbuf = np.zeros(16)
        self._packed_for = None  # the trajectory (and settings) packed for the kernel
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
    error_threshold = _setting("error_threshold")
    del _setting

    @staticmethod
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

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray, z) -> np.ndarray:
        """Torques (5,) N m for the state ``(q, qd)`` (each (8,)) in mode ``z`` at time ``t``."""
        q = _array("q", q, (NQ,))
        qd = _array("qd", qd, (NQ,))
        d = self._scratch
        d.qpos[:] = q
        d.qvel[:] = qd
        d.time = t
        mujoco.mj_fwdPosition(self.model, d)
        mujoco.mj_fwdVelocity(self.model, d)
        return self.step(t, d, z)

    def step(self, t: float, data: mujoco.MjData, z) -> np.ndarray:
        """Torques (5,) N m from ``data`` after ``mj_step1`` (or ``mj_forward``) in mode ``z``.

        Computed by the compiled kernel :func:`tiltbot_mj._kernels.controller_step`, which
        evaluates the same formulas as :meth:`step_reference` (the readable numpy path; the
        tests compare the two) without per-step temporaries.
        """
        if z is None or z == -1:
            # "com": the kernel picks the foot nearer to the COM (foot -1), see step_reference
            foot = -1 if self.double_support == "com" else self._held_foot
            kind, stable, label = _kernels.FLAT, 0, None
        else:
            try:
                foot, kind, stable, label = _STEP_MODES[z]
            except (KeyError, TypeError):
                raise ValueError(f"z must be a mode 0..6, or None / -1 for double support, "
                                 f"got {z!r}") from None
            if kind != _kernels.FLIGHT:
                self._held_foot = foot
        views = self._views
        if views is None or views[0] is not data:
            views = self._bind(data)
        traj = self.trajectory
        if traj is not self._packed_for:
            self._pack_trajectory(traj)
        try:
            finite = math.isfinite(t)
        except TypeError:
            finite = False
        if not finite:
            _check_time(t)  # raises the trajectory's one-line TypeError / ValueError
        tf = float(t)
        if self._traj[0] == 0.0:  # a trajectory the kernel does not know: evaluate it here
            tb = self._tbuf
            tb[0:5], tb[5:10], tb[10:15] = traj(t)
            tb[15] = 1.0 if (self.correction_legs is None
                             or traj.leg_at(t)[0] in self.correction_legs) else 0.0
        M = self._M
        mujoco.mj_fullM(self.model, data, M)
        out = np.empty(_kernels.OUT_SIZE)
        args = (tf, kind, foot, stable, M, views[1], views[2], views[3], views[4], views[5],
                views[6], self._cfg, self._traj, self._tbuf, out)
        try:
            foot = _kernels.controller_step(*args)
        except _kernels.CACHE_ERRORS:  # the compiled-code cache failed: compile in memory
            _kernels.disable_cache()
            foot = _kernels.controller_step(*args)
        if label is None:  # double support: the held foot's flat rows
            self._held_foot = foot
            label = _LABELS[foot] + "flat"
        tau = out[0:5]
        saturated = float(out[16]) != 0.0
        if saturated:
            self.saturation_count += 1
        self.last = ControlStep(t, tau, out[5:10], out[10:15], float(out[15]) != 0.0,
                                saturated, float(out[17]), out[18:20], float(out[20]), label)
        return tau

    def step_reference(self, t: float, data: mujoco.MjData, z) -> np.ndarray:
        """:meth:`step` written with the numpy reference functions of this module (same
        arguments, same result up to rounding, same ``last``); the readable form of the law."""
        if z is None or z == -1:
            if self.double_support == "com":
                sole = self.kin.sole_sites
                cx = data.subtree_com[self._root, 0]
                self._held_foot = int(abs(data.site_xpos[sole[1], 0] - cx)
                                      < abs(data.site_xpos[sole[0], 0] - cx))
            foot, kind = self._held_foot, "flat"
        else:
            try:
                foot, kind = _MODE_CONSTRAINTS[z] if z != 0 else (None, "flight")
            except (KeyError, TypeError):
                raise ValueError(f"z must be a mode 0..6, or None / -1 for double support, "
                                 f"got {z!r}") from None
            if foot is not None:
                self._held_foot = foot

        beta_d, beta_d_dot, beta_d_ddot = self.trajectory(t)
        qpos = data.qpos
        qvel = data.qvel
        e = self.kp * (beta_d - qpos[3:]) + self.kd * (beta_d_dot - qvel[3:])
        v_n = beta_d_ddot + e                                   # eq. (6)
        error_norm = math.sqrt(e @ e)
        M = self._M
        mujoco.mj_fullM(self.model, data, M)
        bias = data.qfrc_bias
        kin = self.kin
        if kind == "flat":
            Jc, jd, s_x, s_z = kin.flat_rows(data, foot)
        elif kind != "flight":
            Jc, jd = kin.edge_rows(data, foot, kind)

        v = v_n
        active = False
        zmp_pred = math.nan
        bounds = _NAN2
        if kind == "flat" and z is not None and z != -1:     # stable contact, z = 2 or 5
            if foot == 0:  # Jc = [I 0], jdot = 0: lam = M[:3, 3:] beta_dd + bias[:3]
                coef = _coefficients_from_lam(M[:3, 3:], bias[:3], s_x, s_z)
            else:
                coef = _zmp_coefficients(M, bias, Jc, jd, s_x, s_z)
            b_lower, b_upper = self.filter._bounds(data, foot)
            bounds = np.array((b_lower, b_upper))
            if (self.correction and error_norm <= self.error_threshold
                    and (self.correction_legs is None
                         or self.trajectory.leg_at(t)[0] in self.correction_legs)):
                v, active, bound, p_n, _ = _correct(coef, v_n, b_lower, b_upper,
                                                    self.filter._free[foot])
                # the ZMP of the commanded accelerations: on the bound when corrected, the
                # nominal one otherwise (NaN when they would unload the foot)
                zmp_pred = bound if active else p_n
            else:
                zmp_pred = coef.zmp(v)

        if kind == "flight":
            tau = _inverse_dynamics(M, bias, _NO_ROWS, _NO_JD, v)[0]
            label = "flight"
        elif foot == 0 and kind == "flat":
            tau = M[3:, 3:] @ v + bias[3:]                    # the paper's (5)-(6), exact here
            label = "ref_flat"
        else:
            tau = _inverse_dynamics_fast(M, bias, Jc, jd, v)
            label = _LABELS[foot] + kind

        saturated = False
        if self.torque_limit is not None:
            lim = self.torque_limit
            if np.any(np.abs(tau) > lim):
                saturated = True
                self.saturation_count += 1
                tau = np.clip(tau, -lim, lim)
        self.last = ControlStep(t, tau, v, v_n, active, saturated, zmp_pred, bounds,
                                error_norm, label)
        return tau

    def _bind(self, data):
        """Cache the views of ``data``'s arrays the kernel reads (MjData buffers are fixed)."""
        if not isinstance(data, mujoco.MjData):
            raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")
        self._views = (data, data.qfrc_bias, data.qpos, data.qvel, data.xanchor,
                       data.site_xpos, data.subtree_com)
        return self._views

    def _pack_trajectory(self, traj) -> None:
        """Constants of a known trajectory type for the kernel (code 0: evaluated in Python)."""
        if type(traj) is CosineBlendTrajectory:
            packed = _kernels.pack_blend(traj._times, traj.durations, traj.poses, traj._half,
                                         traj.loop_from)
            n_legs = len(traj.durations)
        elif type(traj) is CosineTrajectory:
            packed = _kernels.pack_cosine(traj.offset, traj.amplitude,
                                          2.0 * np.pi * traj.frequency, traj.phase,
                                          traj.t_start, traj.t_end)
            n_legs = None
        else:
            packed = np.zeros(1)
            n_legs = None
        cfg = np.zeros(_kernels.MASK)
        cfg[_kernels.KP:_kernels.KP + NU] = self.kp
        cfg[_kernels.KD:_kernels.KD + NU] = self.kd
        cfg[_kernels.MARGIN] = self.filter.margin
        cfg[_kernels.THRESH] = self.error_threshold
        cfg[_kernels.CORR] = float(self.correction)
        free = self.filter._free
        cfg[_kernels.FREE] = -1.0 if free[0] is None else 1.0  # all / the stance ankle
        cfg[_kernels.HAS_LIM] = float(self.torque_limit is not None)
        if self.torque_limit is not None:
            cfg[_kernels.LIM:_kernels.LIM + NU] = self.torque_limit
        kin = self.kin
        cfg[_kernels.SITES:_kernels.SITES + 6] = (*kin.sole_sites, *kin.edge_sites[0],
                                                  *kin.edge_sites[1])
        cfg[_kernels.ROOT] = self._root
        mask = np.zeros(0)
        if self.correction_legs is not None and n_legs is not None:
            cfg[_kernels.USE_LEGS] = 1.0
            mask = np.array([float(k in self.correction_legs) for k in range(-1, n_legs + 1)])
        cfg[_kernels.N_MASK] = len(mask)
        self._cfg = np.concatenate((cfg, mask))
        self._traj = packed
        self._packed_for = traj


__all__ = [
    "Controller", "ControlStep", "ZmpFilter", "ZmpCoefficients", "Correction",
    "computed_torque", "inverse_dynamics", "fixed_base_torque", "zmp_coefficients",
    "correct_zmp", "point_jacobian", "STABLE_MODES", "DEFAULT_ERROR_THRESHOLD",
]

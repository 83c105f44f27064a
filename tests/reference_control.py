"""Readable numpy reference of the control law that tiltbot_mj.control compiles.

The package has one implementation of the law, the numba kernel ``controller_step`` and its
parts (tiltbot_mj/control/_kernels.py). This module writes the same law plainly, with general
linear solves where the kernel uses the structure of its constraint rows, so that the tests can
hold the kernel to it (tests/control/test_kernels.py, tests/control/test_control.py). It is test code: it does
not validate its arguments.

Frames and names as in tiltbot_mj.control.controller: q = (xi, eta, alpha, beta1..beta5) (8,),
points world (x, z), angles and moments CCW about world -y, the ground z = 0.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from tiltbot_mj.control.controller import Controller, ControlStep
from tiltbot_mj.control.zmp_filter import Correction, ZmpCoefficients

NQ = 8
WEIGHT = 1.026 * 9.81  # N: the paper's total mass under the model's gravity (min_load's unit)
# mode z -> (stance foot 0 ref / 1 opp, kind)
MODE_CONSTRAINTS = {
    1: (0, "edge_right"),
    2: (0, "flat"),
    3: (0, "edge_left"),
    4: (1, "edge_right"),
    5: (1, "flat"),
    6: (1, "edge_left"),
}
N_HINGES = (1, 6)  # hinges between the base and the ref / opp foot
ANGLE_ROWS = (
    np.array([0, 0, 1, 0, 0, 0, 0, 0], dtype=float),  # ref foot: alpha
    np.array([0, 0, 1, 1, 1, 1, 1, 1], dtype=float),
)  # opp: alpha + sum(beta) + pi


def point_jacobian(anchors, point, qd, n_hinges):
    """(J (2, 8), jdot_qdot (2,)) of a world point fixed to the body after ``n_hinges`` hinges.

    ``dp/dxi = (1, 0)``, ``dp/deta = (0, 1)``, ``dp/dq_j = perp(p - a_j)`` with
    ``perp(x, z) = (-z, x)``; at ``qdd = 0`` the point accelerates by
    ``-sum_k theta_k'^2 (a_(k+1) - a_k)`` (``a_n = p``, ``theta_k`` the body angles).
    ``anchors`` (6, 2) world (x, z) of the hinges alpha, beta1..beta5.
    """
    n = n_hinges
    J = np.zeros((2, NQ))
    J[0, 0] = J[1, 1] = 1.0
    r = point - anchors[:n]
    J[0, 2 : 2 + n] = -r[:, 1]
    J[1, 2 : 2 + n] = r[:, 0]
    omega = np.cumsum(qd[2 : 2 + n])
    seg = np.empty((n, 2))
    seg[:-1] = anchors[1:n] - anchors[: n - 1]
    seg[-1] = point - anchors[n - 1]
    return J, -(omega * omega) @ seg


def _anchors(data):
    return data.xanchor[2:8][:, ::2]


def flat_rows(data, sites, foot):
    """(Jc (3, 8), jd (3,), sole (2,)) of ``foot`` held flat: sole centre x, z and foot angle."""
    sole = data.site_xpos[sites.sole[foot]][::2].copy()
    J, jd = point_jacobian(_anchors(data), sole, data.qvel, N_HINGES[foot])
    return np.vstack((J, ANGLE_ROWS[foot])), np.append(jd, 0.0), sole


def edge_rows(data, sites, foot, kind):
    """(Jc (2, 8), jd (2,)) of the foot's touching edge, ``kind`` "edge_left" / "edge_right"."""
    ids = sites.edges[foot]
    x = data.site_xpos[list(ids), 0]
    site = ids[int(np.argmin(x))] if kind == "edge_left" else ids[int(np.argmax(x))]
    return point_jacobian(_anchors(data), data.site_xpos[site][::2], data.qvel, N_HINGES[foot])


def inverse_dynamics(M, bias, Jc, jd, v):
    """(tau (5,), qdd (8,), lam (k,)) with ``qdd[3:] = v`` under the k rows ``Jc``: the KKT
    system of the unactuated rows and the constraints, solved in general."""
    k = Jc.shape[0]
    K = np.zeros((3 + k, 3 + k))
    K[:3, :3] = M[:3, :3]
    K[:3, 3:] = -Jc[:, :3].T
    K[3:, :3] = Jc[:, :3]
    rhs = np.concatenate((-(M[:3, 3:] @ v) - bias[:3], -jd - Jc[:, 3:] @ v))
    sol = np.linalg.solve(K, rhs)
    a, lam = sol[:3], sol[3:]
    tau = M[3:, :3] @ a + M[3:, 3:] @ v + bias[3:] - Jc[:, 3:].T @ lam
    return tau, np.concatenate((a, v)), lam


def zmp_coefficients(M, bias, Jc, jd, sole):
    """Eq. (7) with the stance foot held by its flat rows: ``lam = L beta_dd + l0`` from
    ``a = -Ja^-1 (Jb beta_dd + jd)``, ``lam = Ja^-T (M_aa a + M_ab beta_dd + bias_a)``."""
    Ja = Jc[:, :3]
    X = np.linalg.solve(Ja, np.column_stack((Jc[:, 3:], jd)))
    Y = np.linalg.solve(Ja.T, np.column_stack((M[:3, 3:], bias[:3])) - M[:3, :3] @ X)
    L, l0 = Y[:, :5], Y[:, 5]
    s_x, s_z = sole
    return ZmpCoefficients(
        float(l0[1]),
        L[1].copy(),
        float(l0[2] + s_x * l0[1] - s_z * l0[0]),
        L[2] + s_x * L[1] - s_z * L[0],
    )


def correct_zmp(coef, bn, b_lower, b_upper, free_joints=None, f_min=0.0):
    """The filter (8)-(10), (9) corrected, as a :class:`Correction`; ``free_joints`` the
    joints it may change (``None``: all five, the pseudoinverse form (10)); it acts only while
    the predicted normal force, nominal and corrected, exceeds ``f_min`` (N)."""
    f_n = coef.f_y0 + coef.f_yi @ bn
    if not f_n > f_min:
        return Correction(bn, False, math.nan, math.nan, True)
    p_n = (coef.mu_z0 + coef.mu_zi @ bn) / f_n
    if b_lower <= p_n <= b_upper:
        return Correction(bn, False, math.nan, p_n, False)
    b = b_lower if p_n < b_lower else b_upper
    A = coef.mu_zi - b * coef.f_yi
    rhs = b * coef.f_y0 - coef.mu_z0
    if free_joints is None:
        if not A @ A > 1e-300:
            return Correction(bn, False, math.nan, p_n, False)
        pinv = A / (A @ A)
        bc = pinv * rhs + (np.eye(5) - np.outer(pinv, A)) @ bn
    else:
        sel = np.asarray(free_joints)
        As = A[sel]
        if not As @ As > 1e-12 * (A @ A):
            return Correction(bn, False, math.nan, p_n, False)
        bc = bn.copy()
        bc[sel] += As * ((rhs - A @ bn) / (As @ As))
    if not coef.f_y0 + coef.f_yi @ bc > f_min:
        return Correction(bn, False, math.nan, p_n, True)
    return Correction(bc, True, b, p_n, False)


RECOVERY_OVERSHOOT = 0.02  # rad past flat (the kernel's constants, restated)
RECOVERY_UNLOAD = 0.5  # the share of the edge's nominal load the recovery may take away


def foot_tilt(data, sites, foot):
    """(phi, phi') of ``foot``: the world angle of the line from its left to its right edge
    (0 flat, CCW) and the foot's angular rate."""
    pts = data.site_xpos[list(sites.edges[foot])][:, ::2]
    left, right = pts[np.argsort(pts[:, 0])]
    return math.atan2(right[1] - left[1], right[0] - left[0]), ANGLE_ROWS[foot] @ data.qvel


def recover_tilt(M, bias, Jc, jd, foot, kind, phi, rate, kp, kd, v_n):
    """(v (5,), active) of the tilt recovery: the foot's angular acceleration under the edge
    rows, ``ANGLE_ROWS[foot] @ qdd``, from the general KKT solve at v = 0 and at each unit
    vector (it is affine), then the least change of ``v_n`` that makes it
    ``-kp (phi - phi_t) - kd phi'``, scaled back where it would take more than RECOVERY_UNLOAD
    of the edge's vertical force away; passed unchanged if the nominal unloads the edge."""

    def accel(v):
        _, qdd, lam = inverse_dynamics(M, bias, Jc, jd, v)
        return ANGLE_ROWS[foot] @ qdd, lam[1]

    th0, _ = accel(np.zeros(5))
    th = np.array([accel(e)[0] - th0 for e in np.eye(5)])
    phi_t = RECOVERY_OVERSHOOT if kind == "edge_right" else -RECOVERY_OVERSHOOT
    target = -kp * (phi - phi_t) - kd * rate
    f_n = accel(v_n)[1]
    if not (th @ th > 0.0 and f_n > 0.0):
        return v_n, False
    dv = th * (target - th0 - th @ v_n) / (th @ th)
    f_c = accel(v_n + dv)[1]  # f_y is affine in v: dv scaled back to take RECOVERY_UNLOAD of f_n
    if f_c < (1.0 - RECOVERY_UNLOAD) * f_n:
        dv *= RECOVERY_UNLOAD * f_n / (f_n - f_c)
    return v_n + dv, True


class ReferenceController(Controller):
    """:class:`Controller` whose ``step`` is the numpy reference (same arguments, settings and
    ``last``; equal to the compiled step up to rounding)."""

    def _held(self, data, z):
        """(foot, kind) of mode ``z``, updating the foot held in double support."""
        if z is None or z == -1:
            if self.double_support == "com":
                sole = self.filter.sites.sole
                cx = data.subtree_com[self.model.body("foot_ref").id, 0]
                self._held_foot = int(
                    abs(data.site_xpos[sole[1], 0] - cx) < abs(data.site_xpos[sole[0], 0] - cx)
                )
            return self._held_foot, "flat"
        if z == 0:
            return None, "flight"
        foot, kind = MODE_CONSTRAINTS[z]
        self._held_foot = foot
        return foot, kind

    def _filtered(self, t, data, M, foot, Jc, jd, sole, v_n, error_norm):
        """(v, active, zmp_predicted, bounds) in stable contact."""
        coef = zmp_coefficients(M, data.qfrc_bias, Jc, jd, sole)
        x = data.site_xpos[list(self.filter.sites.edges[foot]), 0]
        bounds = np.array((x.min() + self.filter.margin, x.max() - self.filter.margin))
        legs_ok = (
            self.correction_legs is None or self.trajectory.leg_at(t)[0] in self.correction_legs
        )
        if self.correction and error_norm <= self.error_threshold and legs_ok:
            free = None if self.filter.variant == "all" else [(0, 4)[foot]]
            f_min = self.filter.min_load * WEIGHT
            c = correct_zmp(coef, v_n, bounds[0], bounds[1], free, f_min)
            return c.beta_dd, c.active, c.bound if c.active else c.zmp_nominal, bounds
        f = coef.f_y0 + coef.f_yi @ v_n
        zmp = (coef.mu_z0 + coef.mu_zi @ v_n) / f if f > 0.0 else math.nan
        return v_n, False, zmp, bounds

    def step(self, t, data, z):
        foot, kind = self._held(data, z)
        beta_d, beta_d_dot, beta_d_ddot = self.trajectory(t)
        e = self.kp * (beta_d - data.qpos[3:]) + self.kd * (beta_d_dot - data.qvel[3:])
        v_n = beta_d_ddot + e  # eq. (6)
        error_norm = math.sqrt(e @ e)
        M = np.zeros((NQ, NQ))
        mujoco.mj_fullM(self.model, data, M)
        bias = data.qfrc_bias
        v, active, zmp, bounds = v_n, False, math.nan, np.full(2, math.nan)
        recovering = False
        if kind == "flight":
            Jc, jd = np.zeros((0, NQ)), np.zeros(0)
        elif kind == "flat":
            Jc, jd, sole = flat_rows(data, self.filter.sites, foot)
            if z in (2, 5):
                v, active, zmp, bounds = self._filtered(
                    t, data, M, foot, Jc, jd, sole, v_n, error_norm
                )
        else:
            Jc, jd = edge_rows(data, self.filter.sites, foot, kind)
            leg = self.trajectory.leg_at(t)[0] if self.recovery_legs is not None else None
            if (self.correction and error_norm <= self.error_threshold
                    and leg in (self.recovery_legs or ())):  # fmt: skip
                phi, rate = foot_tilt(data, self.filter.sites, foot)
                v, active = recover_tilt(M, bias, Jc, jd, foot, kind, phi, rate,
                                         self.recovery_kp, self.recovery_kd, v_n)  # fmt: skip
                recovering = active
        if foot == 0 and kind == "flat":
            tau = M[3:, 3:] @ v + bias[3:]  # the paper's (5)-(6)
        else:
            tau = inverse_dynamics(M, bias, Jc, jd, v)[0]
        saturated = False
        if self.torque_limit is not None and np.any(np.abs(tau) > self.torque_limit):
            saturated = True
            self.saturation_count += 1
            tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        label = "flight" if kind == "flight" else ("ref_", "opp_")[foot] + kind
        self.last = ControlStep(
            t, tau, v, v_n, active, saturated, zmp, bounds, error_norm, label, recovering
        )
        return tau

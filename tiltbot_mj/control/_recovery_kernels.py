"""Compiled tilt recovery of :class:`tiltbot_mj.control.Controller` (numba), called by
:func:`tiltbot_mj.control._kernels.controller_step`; the law, its gains and its limits are
documented in :mod:`tiltbot_mj.control.recovery`, and the tests hold it to a numpy reference
(tests/reference_control.py) that solves the general KKT system.

Frames: world (x, z), angles CCW about world -y, the ground z = 0; ``q = (xi, eta, alpha,
beta1..beta5)`` (8,).
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj._compile import jit as _jit

# The tilt recovery aims this far past flat (rad), so that the foot lands on its other edge
# at a small rate instead of creeping towards it (:func:`recover`).
RECOVERY_OVERSHOOT = 0.02
# The most of the edge's load (as the nominal accelerations give it) that the recovery may take
# away: a larger demand is scaled back, so the foot stays on its edge instead of taking off.
RECOVERY_UNLOAD = 0.5


@_jit
def edge_coefficients(foot, M, bias, Jc, jd, th_i, fy_i):
    """The tilted stance foot's CCW angular acceleration and the ground's vertical force on its
    touching edge, affine in the joint accelerations: ``th_i``, ``fy_i`` (5,) written,
    ``(th_0, fy_0)`` returned, so that ``alpha_f'' = th_0 + th_i . beta_dd`` (rad/s^2, the
    foot's world angle: ref ``alpha``, opp ``alpha + beta1 + ... + beta5``) and
    ``f_y = fy_0 + fy_i . beta_dd`` (N), under the edge rows ``Jc, jd`` (k = 2).

    The k = 2 solve of :func:`tiltbot_mj.control._kernels._constrained_torque`, term by term: ``a = a_p - f n`` with
    ``a_p = (-jd - Jc_b beta_dd, 0)``, ``n = (-u, -w, 1)`` spanning the free tilt and
    ``f = n^T (M_aa a_p + M_ab beta_dd + bias_a) / n^T M_aa n``; ``f_y`` is the unactuated
    row 1 at ``a``."""
    u = Jc[0, 2]
    w = Jc[1, 2]
    nv = np.array((-u, -w, 1.0))
    nMn = 0.0
    for r in range(3):
        nMn += nv[r] * (M[r, 0] * nv[0] + M[r, 1] * nv[1] + M[r, 2] * nv[2])
    p = np.zeros(3)  # a_p and its column j, the constant first
    th_0 = 0.0
    fy_0 = 0.0
    for j in range(-1, 5):
        if j < 0:
            p[0] = -jd[0]
            p[1] = -jd[1]
        else:
            p[0] = -Jc[0, 3 + j]
            p[1] = -Jc[1, 3 + j]
        g = 0.0
        for r in range(3):
            s = M[r, 0] * p[0] + M[r, 1] * p[1]
            if j < 0:
                s += bias[r]
            else:
                s += M[r, 3 + j]
            g += nv[r] * s
        f = g / nMn
        fy = M[1, 0] * (p[0] - f * nv[0]) + M[1, 1] * (p[1] - f * nv[1]) - M[1, 2] * f
        if j < 0:
            th_0 = -f
            fy_0 = fy + bias[1]
        else:
            th_i[j] = -f + (1.0 if foot == 1 else 0.0)
            fy_i[j] = fy + M[1, 3 + j]
    return th_0, fy_0


@_jit
def foot_tilt(foot, qvel, site_xpos, i0, i1):
    """The stance foot's tilt ``phi`` (rad, CCW, 0 flat: the world angle of the line from its
    left edge to its right edge, in (-pi/2, pi/2)) and its rate (rad/s)."""
    xl = site_xpos[i0, 0]
    zl = site_xpos[i0, 2]
    xr = site_xpos[i1, 0]
    zr = site_xpos[i1, 2]
    if xr < xl:
        xl, xr = xr, xl
        zl, zr = zr, zl
    rate = qvel[2]
    if foot == 1:
        for j in range(5):
            rate += qvel[3 + j]
    return math.atan2(zr - zl, xr - xl), rate


@_jit
def recover(foot, right, M, bias, Jc, jd, qvel, site_xpos, i0, i1, kp, kd, vn, v):
    """The tilt recovery into ``v`` (5,): the joint accelerations closest to ``vn`` (5,) that
    give the foot tilted on its edge (``right``: the one with the larger world x; rows
    ``Jc, jd``) the angular acceleration ``-kp (phi - phi_t) - kd phi'`` back to flat,
    ``phi_t`` the flat pose passed by RECOVERY_OVERSHOOT, so that the foot lands (:func:`foot_tilt`,
    :func:`edge_coefficients`; the pseudoinverse of one row, as the filter's (10)). A
    correction that would take more than RECOVERY_UNLOAD of the edge's vertical force ``f_y``
    away is scaled back to that. Returns whether it acted: not when the nominal accelerations
    already unload the edge (``f_y <= 0``: a take-off), nor when the joints cannot turn the
    foot."""
    phi, rate = foot_tilt(foot, qvel, site_xpos, i0, i1)
    phi_t = RECOVERY_OVERSHOOT if right else -RECOVERY_OVERSHOOT
    th_i = np.empty(5)
    fy_i = np.empty(5)
    th_0, fy_0 = edge_coefficients(foot, M, bias, Jc, jd, th_i, fy_i)
    cc = 0.0
    for j in range(5):
        cc += th_i[j] * th_i[j]
    if not cc > 0.0:
        return False
    f_n = fy_0  # the edge's load and the foot's acceleration at the nominal accelerations
    th_n = th_0
    for j in range(5):
        f_n += fy_i[j] * vn[j]
        th_n += th_i[j] * vn[j]
    if not f_n > 0.0:  # the nominal unloads the edge: a take-off, left to happen
        return False
    lam = (-kp * (phi - phi_t) - kd * rate - th_n) / cc
    df = 0.0  # the change of f_y along the correction
    for j in range(5):
        df += fy_i[j] * th_i[j]
    df *= lam
    if df < -RECOVERY_UNLOAD * f_n:  # scaled back to take only that share of the load away
        lam *= RECOVERY_UNLOAD * f_n / -df
    for j in range(5):
        v[j] = vn[j] + lam * th_i[j]
    return True

"""Compiled control law of :class:`tiltbot_mj.control.Controller` and :class:`ZmpFilter` (numba).

This module is the one implementation of the control law in the package. The per-step kernel
:func:`controller_step` evaluates, in one call: the desired trajectory (a packed
:class:`~tiltbot_mj.control.trajectories.CosineBlendTrajectory` or
:class:`~tiltbot_mj.control.trajectories.CosineTrajectory`, or values given by the caller), the
nominal law (6) (:func:`nominal`), the stance foot's constraint rows (:func:`flat_rows`,
:func:`edge_rows`), the ZMP coefficients (7) (:func:`zmp_coefficients`), the security interval
(:func:`foot_bounds`), the filter (8)-(10) (:func:`correct`), the mode-aware computed torque
(:func:`computed_torque`) and the torque limit (:func:`saturate`). The parts are compiled
functions of their own, which :class:`~tiltbot_mj.control.zmp_filter.ZmpFilter` calls from
Python (:func:`call` retries after a cache error); the formulas and frames are documented in
:mod:`tiltbot_mj.control.controller` and :mod:`tiltbot_mj.control.zmp_filter`. The tests hold
them to readable numpy references (tests/reference_control.py) in every mode.

Packed inputs of :func:`controller_step` (built by ``Controller``; offsets below):

- ``cfg`` float64: ``kp (5), kd (5), margin, error_threshold, correction (0/1), free joint
  (-1 all, 1 the stance ankle: beta1 / beta5), has_limit (0/1), torque_limit (5), site ids:
  ref_sole, opp_sole, ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos, the root body
  (foot_ref) id, the tilt recovery's gains (2: K_P, K_D; K_P = 0: off), use_legs (0/1),
  n_mask, the filter's least normal force f_min (N), the filter's leg mask (n_mask: entry
  k + 1 for leg k = -1 .. K), the recovery's leg mask (n_mask entries when the recovery is
  on)``.
- ``traj`` float64: ``[0]`` code 0 (caller's values in ``tbuf``), 1 (key-pose blend), 2 (sum
  of cosines), then the trajectory's constants (``_trajectory_kernels.pack_blend``,
  ``pack_cosine``).
- ``tbuf`` (TBUF_SIZE,): with code 0, ``beta_d, beta_d_dot, beta_d_ddot``, ``legs_ok`` and
  ``recovery_ok`` (0/1: the filter / the recovery may act now).
- ``out`` (OUT_SIZE,): ``tau (5), beta_dd (5), beta_dd_nominal (5), active (0 none, 1 the
  filter, 2 the tilt recovery), saturated,
  zmp_predicted, bounds (2: b_lower, b_upper), error_norm``.

Kinds: 0 flight, 1 flat (the stance foot held), 2 edge_left, 3 edge_right; ``stable`` 1 in
z = 2 or 5 (the filter's modes), 0 otherwise (double support holds a foot flat with stable 0).
Constraint rows ``Jc`` (3, 8) and ``jd`` (3,) hold k = 2 (edge) or 3 (flat) used rows; their
slide columns are the identity (:func:`new_rows`).
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj import _mjlib
from tiltbot_mj._compile import CACHE_ERRORS, call, disable_cache  # noqa: F401 (used by the callers)
from tiltbot_mj._compile import jit as _jit
from tiltbot_mj.control._recovery_kernels import recover
from tiltbot_mj.control._trajectory_kernels import eval_blend, eval_cosine

# cfg offsets
KP, KD, MARGIN, THRESH, CORR, FREE, HAS_LIM, LIM, SITES, ROOT, REC, USE_LEGS, N_MASK, F_MIN = (
    0,
    5,
    10,
    11,
    12,
    13,
    14,
    15,
    20,
    26,
    27,
    29,
    30,
    31,
)
MASK = 32
TBUF_SIZE = 17
# out offsets (BOUNDS: two entries)
TAU, V, VN, ACTIVE, SAT, ZMP, BOUNDS, ERR = 0, 5, 10, 15, 16, 17, 18, 20
OUT_SIZE = 21
FLIGHT, FLAT, EDGE_LEFT, EDGE_RIGHT = 0, 1, 2, 3
NO_SELECTION = -1  # correct(): all five joints free


@_jit
def _solve3(A, b):
    """x = A^-1 b for a (3, 3) A by Gaussian elimination with partial pivoting."""
    a = A.copy()
    x = b.copy()
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if p != c:
            for j in range(3):
                tmp = a[c, j]
                a[c, j] = a[p, j]
                a[p, j] = tmp
            tmp = x[c]
            x[c] = x[p]
            x[p] = tmp
        for r in range(c + 1, 3):
            f = a[r, c] / a[c, c]
            for j in range(c, 3):
                a[r, j] -= f * a[c, j]
            x[r] -= f * x[c]
    for c in range(2, -1, -1):
        s = x[c]
        for j in range(c + 1, 3):
            s -= a[c, j] * x[j]
        x[c] = s / a[c, c]
    return x


@_jit
def desired(t, traj, tbuf, cfg, bd, bdd, bddd):
    """``beta_d, beta_d', beta_d''`` (5,) each at ``t`` into ``bd, bdd, bddd``; returns whether
    the filter may act in the current leg (``correction_legs``) and whether the tilt recovery
    may (``recovery_legs``; never without legs or with its gain 0)."""
    code = int(traj[0])
    legs_ok = True
    recovery_ok = False
    if code == 1:
        leg = eval_blend(t, traj, bd, bdd, bddd)
        if cfg[USE_LEGS] != 0.0:
            legs_ok = cfg[MASK + leg + 1] != 0.0
        if cfg[REC] > 0.0:
            recovery_ok = cfg[MASK + int(cfg[N_MASK]) + leg + 1] != 0.0
    elif code == 2:
        eval_cosine(t, traj, bd, bdd, bddd)
    else:
        for i in range(5):
            bd[i] = tbuf[i]
            bdd[i] = tbuf[5 + i]
            bddd[i] = tbuf[10 + i]
        legs_ok = tbuf[15] != 0.0
        recovery_ok = cfg[REC] > 0.0 and tbuf[16] != 0.0
    return legs_ok, recovery_ok


@_jit
def nominal(cfg, bd, bdd, bddd, qpos, qvel, vn):
    """The nominal law (6), ``vn = beta_d'' + e`` with ``e = K_P (beta_d - beta) + K_D (beta_d'
    - beta')``, into ``vn`` (5,); returns ``||e||``, rad/s^2."""
    ee = 0.0
    for i in range(5):
        e = cfg[KP + i] * (bd[i] - qpos[3 + i]) + cfg[KD + i] * (bdd[i] - qvel[3 + i])
        vn[i] = bddd[i] + e
        ee += e * e
    return math.sqrt(ee)


@_jit
def foot_nearer_com(cfg, site_xpos, subtree_com):
    """0 / 1: the foot whose sole centre is nearer in world x to the robot's COM."""
    cx = subtree_com[int(cfg[ROOT]), 0]
    x0 = site_xpos[int(cfg[SITES]), 0]
    x1 = site_xpos[int(cfg[SITES + 1]), 0]
    return 1 if abs(x1 - cx) < abs(x0 - cx) else 0


@_jit
def new_rows():
    """Zeroed constraint rows ``Jc`` (3, 8) and ``jd`` (3,) with the slides' identity columns."""
    Jc = np.zeros((3, 8))
    jd = np.zeros(3)
    Jc[0, 0] = 1.0
    Jc[1, 1] = 1.0
    return Jc, jd


@_jit
def point_rows(qvel, xanchor, p_x, p_z, n, J, jd):
    """Rows ``J[0:2, 2:2+n]`` and ``jd[0:2]`` of the world point ``(p_x, p_z)`` after ``n``
    hinges (1: on the reference foot, 6: on the opposite foot).

    The chain is planar: hinge j (alpha, beta1..beta5, joints 2..7) turns CCW about world -y at
    its anchor ``a_j`` (``xanchor``), so ``dp/dq_j = perp(p - a_j)``, ``perp(x, z) = (-z, x)``;
    with the body rates ``w_k = q_2' + ... + q_(2+k)'`` the acceleration at ``qdd = 0`` is
    ``-sum_k (w_k^2 - w_(k-1)^2) (p - a_k)`` (the centripetal terms).
    """
    w = 0.0
    w2_prev = 0.0
    cx = 0.0
    cz = 0.0
    for j in range(n):
        r_x = p_x - xanchor[2 + j, 0]
        r_z = p_z - xanchor[2 + j, 2]
        J[0, 2 + j] = -r_z
        J[1, 2 + j] = r_x
        w += qvel[2 + j]
        w2 = w * w
        c = w2 - w2_prev
        w2_prev = w2
        cx += c * r_x
        cz += c * r_z
    jd[0] = -cx
    jd[1] = -cz


@_jit
def flat_rows(foot, sole_site, qvel, xanchor, site_xpos, Jc, jd):
    """The foot held flat into rows from :func:`new_rows`: world x, z velocity of its sole
    centre and its CCW angle rate (ref: alpha; opp: alpha + beta1 + ... + beta5). Returns the
    sole centre's world (x, z)."""
    s_x = site_xpos[sole_site, 0]
    s_z = site_xpos[sole_site, 2]
    if foot == 0:  # sole centre = (xi, eta): constant rows, no centripetal term
        Jc[2, 2] = 1.0
    else:
        for j in range(2, 8):
            Jc[2, j] = 1.0
        point_rows(qvel, xanchor, s_x, s_z, 6, Jc, jd)
    return s_x, s_z


@_jit
def edge_rows(foot, i0, i1, left, qvel, xanchor, site_xpos, Jc, jd):
    """The touching edge's world x, z velocity into rows from :func:`new_rows`; ``i0, i1`` the
    foot's edge sites, ``left`` the edge with the smaller world x (else the larger)."""
    left_is_i = site_xpos[i0, 0] <= site_xpos[i1, 0]
    k = i0 if left_is_i == left else i1
    point_rows(qvel, xanchor, site_xpos[k, 0], site_xpos[k, 2], 1 if foot == 0 else 6, Jc, jd)


@_jit
def wrench_coefficients(foot, M, bias, Jc, jd, L, l0):
    """The held foot's contact wrench, affine in the joint accelerations, into ``L`` (3, 5) and
    ``l0`` (3,): ``lam = L beta_dd + l0`` with ``lam = (f_x, f_y, mu)``, the ground's force on
    the foot (world x and z, N) and its CCW moment about the sole centre (N m), the foot held by
    its flat rows ``Jc, jd``. ``Ja = [[1, 0, u], [0, 1, w], [0, 0, 1]]`` is inverted in closed
    form (ref foot: ``Ja = I``, ``Jb = 0``, ``jd = 0``)."""
    if foot == 0:  # lam = M[:3, 3:] beta_dd + bias[:3]
        for r in range(3):
            for j in range(5):
                L[r, j] = M[r, 3 + j]
            l0[r] = bias[r]
    else:
        u = Jc[0, 2]
        w = Jc[1, 2]
        X = np.empty((3, 6))  # Ja^-1 [Jb | jd]
        for j in range(5):
            X[2, j] = Jc[2, 3 + j]
            X[0, j] = Jc[0, 3 + j] - u * Jc[2, 3 + j]
            X[1, j] = Jc[1, 3 + j] - w * Jc[2, 3 + j]
        X[2, 5] = jd[2]
        X[0, 5] = jd[0] - u * jd[2]
        X[1, 5] = jd[1] - w * jd[2]
        for r in range(3):  # [M_ab | bias_a] - M_aa X, then Ja^-T
            for j in range(6):
                s = M[r, 0] * X[0, j] + M[r, 1] * X[1, j] + M[r, 2] * X[2, j]
                if j < 5:
                    L[r, j] = M[r, 3 + j] - s
                else:
                    l0[r] = bias[r] - s
        for j in range(5):
            L[2, j] -= u * L[0, j] + w * L[1, j]
        l0[2] -= u * l0[0] + w * l0[1]


@_jit
def zmp_coefficients(foot, M, bias, Jc, jd, s_x, s_z, f_yi, mu_zi):
    """Eq. (7) with the stance foot held by its flat rows ``Jc, jd``: ``f_yi``, ``mu_zi`` (5,)
    written, ``(f_y0, mu_z0)`` returned (:class:`~tiltbot_mj.control.zmp_filter.ZmpCoefficients`),
    from :func:`wrench_coefficients`; ``(s_x, s_z)`` the sole centre."""
    L = np.empty((3, 5))
    l0 = np.empty(3)
    wrench_coefficients(foot, M, bias, Jc, jd, L, l0)
    # lam = (f_x, f_y, mu about the sole centre); moment about the origin: mu + s_x f_y - s_z f_x
    for j in range(5):
        f_yi[j] = L[1, j]
        mu_zi[j] = L[2, j] + s_x * L[1, j] - s_z * L[0, j]
    return l0[1], l0[2] + s_x * l0[1] - s_z * l0[0]


@_jit
def stance_wrench(foot, sole_site, M, bias, qvel, xanchor, site_xpos, L, l0):
    """:func:`wrench_coefficients` of ``foot`` held flat, its rows built here."""
    Jc, jd = new_rows()
    flat_rows(foot, sole_site, qvel, xanchor, site_xpos, Jc, jd)
    wrench_coefficients(foot, M, bias, Jc, jd, L, l0)


@_jit
def stance_coefficients(foot, sole_site, M, bias, qvel, xanchor, site_xpos, f_yi, mu_zi):
    """:func:`zmp_coefficients` of ``foot`` held flat, its rows built here."""
    Jc, jd = new_rows()
    s_x, s_z = flat_rows(foot, sole_site, qvel, xanchor, site_xpos, Jc, jd)
    return zmp_coefficients(foot, M, bias, Jc, jd, s_x, s_z, f_yi, mu_zi)


@_jit
def affine(c0, ci, v):
    """``c0 + ci . v`` over 5 entries (the predicted force or moment of eq. (7))."""
    s = c0
    for j in range(5):
        s += ci[j] * v[j]
    return s


@_jit
def predicted_zmp(f_y0, f_yi, mu_z0, mu_zi, v):
    """Eq. (7): the ZMP (world x, m) of joint accelerations ``v`` (5,); NaN if ``f_y <= 0``."""
    f = affine(f_y0, f_yi, v)
    if not f > 0.0:
        return np.nan
    return affine(mu_z0, mu_zi, v) / f


@_jit
def foot_bounds(site_xpos, i0, i1, margin):
    """``(b_lower, b_upper)``: world x of the edges ``i0, i1`` moved ``margin`` inwards."""
    x0 = site_xpos[i0, 0]
    x1 = site_xpos[i1, 0]
    left = x0 if x0 <= x1 else x1
    right = x1 if x0 <= x1 else x0
    return left + margin, right - margin


@_jit
def correct(f_y0, f_yi, mu_z0, mu_zi, vn, b_lower, b_upper, sel, f_min, v):
    """The filter (8)-(10), (9) corrected: the accelerations to command into ``v`` (5,).

    ``sel`` the one joint the correction may change (0 / 4: the stance ankle) or
    ``NO_SELECTION`` (all five, the minimum-norm change ``A^# rhs + (I - A^# A) vn``);
    ``f_min`` (N, >= 0) the least predicted normal force at which the filter acts (below it,
    nominal or corrected, the foot is unloading). Returns ``(active, bound, zmp_nominal,
    unloading)`` (:class:`~tiltbot_mj.control.zmp_filter.Correction`); ``v = vn`` unless active.
    """
    for j in range(5):
        v[j] = vn[j]
    f_n = affine(f_y0, f_yi, vn)
    if not f_n > f_min:
        return False, np.nan, np.nan, True
    p_n = affine(mu_z0, mu_zi, vn) / f_n
    if b_lower <= p_n <= b_upper:
        return False, np.nan, p_n, False
    b = b_lower if p_n < b_lower else b_upper
    A = np.empty(5)
    aa = 0.0
    abn = 0.0
    for j in range(5):
        A[j] = mu_zi[j] - b * f_yi[j]  # eq. (9), typo fixed
        aa += A[j] * A[j]
        abn += A[j] * vn[j]
    rhs = b * f_y0 - mu_z0
    bc = vn.copy()
    if sel < 0:
        if not aa > 1e-300:
            return False, np.nan, p_n, False
        for j in range(5):
            pinv = A[j] / aa
            bc[j] = pinv * rhs + vn[j] - pinv * abn
    else:
        As = A[sel]
        aas = As * As
        if not aas > 1e-12 * aa:
            return False, np.nan, p_n, False
        bc[sel] += As * ((rhs - abn) / aas)
    if not affine(f_y0, f_yi, bc) > f_min:
        return False, np.nan, p_n, True
    for j in range(5):
        v[j] = bc[j]
    return True, b, p_n, False


@_jit
def _mv(M, r, a, v):
    """Row ``r`` of ``M [a; v]``: ``M[r, :3] a + M[r, 3:] v``."""
    s = M[r, 0] * a[0] + M[r, 1] * a[1] + M[r, 2] * a[2]
    for j in range(5):
        s += M[r, 3 + j] * v[j]
    return s


@_jit
def _flight_torque(M, bias, v, tau):
    """k = 0: ``a = M_aa^-1 (-M_ab v - bias_a)``, ``tau = M_ba a + M_bb v + bias_b``."""
    rhs_a = np.empty(3)
    for r in range(3):
        s = 0.0
        for j in range(5):
            s += M[r, 3 + j] * v[j]
        rhs_a[r] = -s - bias[r]
    a = _solve3(M[:3, :3], rhs_a)
    for i in range(5):
        tau[i] = _mv(M, 3 + i, a, v) + bias[3 + i]


@_jit
def _fixed_base_torque(M, bias, v, tau):
    """The paper's (5)-(6), exact with the reference foot flat: ``tau = M_s v + N_s + G_s``."""
    for i in range(5):
        s = 0.0
        for j in range(5):
            s += M[3 + i, 3 + j] * v[j]
        tau[i] = s + bias[3 + i]


@_jit
def _constrained_torque(k, M, bias, Jc, jd, v, tau):
    """k = 2 / 3 rows with ``Jc_a = [[1, 0, u], [0, 1, w](, [0, 0, 1])]``. k = 3: the rows fix
    ``a`` and ``Jc_a^T lam = g`` is triangular. k = 2: ``a = a_p + s n``, ``n = (-u, -w, 1)``
    spanning the free tilt, ``s`` from the projection ``n^T g = 0`` of the unactuated rows."""
    r3 = np.empty(3)
    for r in range(k):
        s = 0.0
        for j in range(5):
            s += Jc[r, 3 + j] * v[j]
        r3[r] = -jd[r] - s
    u = Jc[0, 2]
    w = Jc[1, 2]
    a = np.empty(3)
    lam = np.zeros(3)
    if k == 3:
        a[2] = r3[2]
        a[0] = r3[0] - u * a[2]
        a[1] = r3[1] - w * a[2]
        g = np.empty(3)
        for r in range(3):
            g[r] = _mv(M, r, a, v) + bias[r]
        lam[0] = g[0]
        lam[1] = g[1]
        lam[2] = g[2] - u * g[0] - w * g[1]
    else:
        nv = np.array((-u, -w, 1.0))
        ap = np.array((r3[0], r3[1], 0.0))
        ngp = 0.0
        nMn = 0.0
        for r in range(3):
            mn = M[r, 0] * nv[0] + M[r, 1] * nv[1] + M[r, 2] * nv[2]
            ngp += nv[r] * (_mv(M, r, ap, v) + bias[r])
            nMn += nv[r] * mn
        f = ngp / nMn
        for r in range(3):
            a[r] = ap[r] - f * nv[r]
        for r in range(2):
            lam[r] = _mv(M, r, a, v) + bias[r]
    for i in range(5):
        jl = 0.0
        for r in range(k):
            jl += Jc[r, 3 + i] * lam[r]
        tau[i] = _mv(M, 3 + i, a, v) + bias[3 + i] - jl


@_jit
def computed_torque(kind, foot, M, bias, Jc, jd, v, tau):
    """Torques ``tau`` (5,) with ``beta_dd = v`` exactly under the mode's constraints: the
    unactuated rows 0..2 and the constraint rows solved for the base accelerations ``a`` and
    ``lam``, then ``tau = M_ba a + M_bb v + bias_b - Jc_b^T lam``
    (:mod:`tiltbot_mj.control.controller`)."""
    if kind == FLIGHT:
        _flight_torque(M, bias, v, tau)
    elif foot == 0 and kind == FLAT:
        _fixed_base_torque(M, bias, v, tau)
    else:
        _constrained_torque(3 if kind == FLAT else 2, M, bias, Jc, jd, v, tau)


@_jit
def saturate(cfg, tau):
    """Clip ``tau`` to the packed limit (if any); returns whether a limit clipped."""
    saturated = False
    if cfg[HAS_LIM] != 0.0:
        for i in range(5):
            if abs(tau[i]) > cfg[LIM + i]:
                saturated = True
        if saturated:
            for i in range(5):
                lim = cfg[LIM + i]
                if tau[i] > lim:
                    tau[i] = lim
                elif tau[i] < -lim:
                    tau[i] = -lim
    return saturated


@_jit
def controller_step(
    t,
    kind,
    foot,
    stable,
    M,
    bias,
    qpos,
    qvel,
    xanchor,
    site_xpos,
    subtree_com,
    cfg,
    traj,
    tbuf,
    out,
):
    """One control step into ``out`` (module docstring for the packed arguments).

    Args:
      t: time, s; kind: 0..3; foot: 0 ref / 1 opp (ignored in flight), or -1: the foot whose
        sole centre is nearer in world x to the robot's COM (double support, rule "com");
      stable: 0/1.
      M: (8, 8) mass matrix (``mj_fullM``); bias: (8,) ``qfrc_bias``; qpos, qvel: (8,);
      xanchor: (njnt, 3), site_xpos: (nsite, 3), subtree_com: (nbody, 3), world frame, as
      after ``mj_step1``.

    Returns:
      The foot used (0 / 1).
    """
    if foot < 0:
        foot = foot_nearer_com(cfg, site_xpos, subtree_com)
    bd = np.empty(5)
    bdd = np.empty(5)
    bddd = np.empty(5)
    legs_ok, recovery_ok = desired(t, traj, tbuf, cfg, bd, bdd, bddd)
    vn = np.empty(5)
    error_norm = nominal(cfg, bd, bdd, bddd, qpos, qvel, vn)

    Jc, jd = new_rows()
    i0 = int(cfg[SITES + 2 + 2 * foot])  # the foot's edge sites
    i1 = int(cfg[SITES + 3 + 2 * foot])
    s_x = 0.0
    s_z = 0.0
    if kind == FLAT:
        s_x, s_z = flat_rows(foot, int(cfg[SITES + foot]), qvel, xanchor, site_xpos, Jc, jd)
    elif kind != FLIGHT:
        edge_rows(foot, i0, i1, kind == EDGE_LEFT, qvel, xanchor, site_xpos, Jc, jd)

    v = vn.copy()
    active = False
    recovering = False
    zmp_pred = np.nan
    b_lower = np.nan
    b_upper = np.nan
    if kind == FLAT and stable != 0:
        f_yi = np.empty(5)
        mu_zi = np.empty(5)
        f_y0, mu_z0 = zmp_coefficients(foot, M, bias, Jc, jd, s_x, s_z, f_yi, mu_zi)
        b_lower, b_upper = foot_bounds(site_xpos, i0, i1, cfg[MARGIN])
        if cfg[CORR] != 0.0 and error_norm <= cfg[THRESH] and legs_ok:
            sel = NO_SELECTION if cfg[FREE] < 0.0 else (0 if foot == 0 else 4)
            active, bound, p_n, _ = correct(
                f_y0, f_yi, mu_z0, mu_zi, vn, b_lower, b_upper, sel, cfg[F_MIN], v
            )
            zmp_pred = bound if active else p_n
        else:
            zmp_pred = predicted_zmp(f_y0, f_yi, mu_z0, mu_zi, v)
    elif kind >= EDGE_LEFT and recovery_ok and cfg[CORR] != 0.0 and error_norm <= cfg[THRESH]:
        if recover(foot, kind == EDGE_RIGHT, M, bias, Jc, jd, qvel, site_xpos, i0, i1, cfg[REC],
                   cfg[REC + 1], vn, v):  # fmt: skip
            active = True
            recovering = True

    tau = np.empty(5)
    computed_torque(kind, foot, M, bias, Jc, jd, v, tau)
    saturated = saturate(cfg, tau)

    for i in range(5):
        out[TAU + i] = tau[i]
        out[V + i] = v[i]
        out[VN + i] = vn[i]
    out[ACTIVE] = (2.0 if recovering else 1.0) if active else 0.0
    out[SAT] = 1.0 if saturated else 0.0
    out[ZMP] = zmp_pred
    out[BOUNDS] = b_lower
    out[BOUNDS + 1] = b_upper
    out[ERR] = error_norm
    return foot


@_jit
def state_torque(t, kind, foot, stable, q, qd, mptr, dptr, M, cfg, traj, tbuf, views, out):
    """:meth:`Controller.__call__ <tiltbot_mj.control.Controller.__call__>` in one call: the
    state ``q``, ``qd`` (8,) written into the MjData at ``dptr`` (of the model at ``mptr``),
    the parts of MuJoCo's forward pass the step reads (``mj_kinematics``, ``mj_comPos``,
    ``mj_makeM``, ``mj_comVel``, ``mj_rne`` into ``qfrc_bias``, then ``mj_fullM`` into ``M``
    (8, 8)), called through :mod:`tiltbot_mj._mjlib`, then :func:`controller_step`.

    ``views`` is the tuple ``(qfrc_bias, qpos, qvel, xanchor, site_xpos, subtree_com)`` of that
    MjData's arrays. Returns the foot used, as :func:`controller_step`."""
    bias, qpos, qvel, xanchor, site_xpos, subtree_com = views
    for i in range(qpos.shape[0]):
        qpos[i] = q[i]
        qvel[i] = qd[i]
    _mjlib.mj_kinematics(mptr, dptr)
    _mjlib.mj_comPos(mptr, dptr)
    _mjlib.mj_makeM(mptr, dptr)
    _mjlib.mj_comVel(mptr, dptr)
    _mjlib.mj_rne(mptr, dptr, 0, bias.ctypes.data)
    _mjlib.mj_fullM(mptr, dptr, M.ctypes.data)
    return controller_step(
        t, kind, foot, stable, M, bias, qpos, qvel, xanchor, site_xpos, subtree_com, cfg, traj,
        tbuf, out,
    )  # fmt: skip

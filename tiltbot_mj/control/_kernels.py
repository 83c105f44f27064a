"""Compiled per-step path of :class:`tiltbot_mj.control.Controller` (one numba kernel).

The kernel evaluates, in one call and without temporaries, exactly what the readable numpy
reference of ``tiltbot_mj.control`` computes per control step: the desired trajectory (a packed
:class:`~tiltbot_mj.trajectories.CosineBlendTrajectory` or
:class:`~tiltbot_mj.trajectories.CosineTrajectory`, or values given by the caller), the nominal
law (6), the stance foot's constraint rows (``_Kinematics``), the ZMP coefficients (7), the
filter (8)-(10) (``_correct``), the mode-aware computed torque (``_inverse_dynamics`` /
``_inverse_dynamics_fast`` / the paper's fixed-base form) and the torque limit. The formulas,
frames and assumptions are those of the reference functions named in each block; the tests
(tests/test_kernels.py) compare the two over random states and every mode.

Packed inputs (built once by ``Controller``; offsets below):

- ``cfg`` float64: ``kp (5), kd (5), margin, error_threshold, correction (0/1), free joint
  (-1 all, 1 the stance ankle: beta1 / beta5), has_limit (0/1), torque_limit (5), site ids: ref_sole,
  opp_sole, ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos, the root body (foot_ref)
  id, use_legs (0/1), n_mask,
  leg mask (n_mask: entry k + 1 for leg k = -1 .. K)``.
- ``traj`` float64: ``[0]`` code 0 (caller's values in ``tbuf``), 1 (key-pose blend), 2 (sum
  of cosines), then the trajectory's constants (:func:`pack_blend`, :func:`pack_cosine`).
- ``tbuf`` (16,): with code 0, ``beta_d, beta_d_dot, beta_d_ddot`` and ``legs_ok`` (0/1).
- ``out`` (21,): ``tau (5), beta_dd (5), beta_dd_nominal (5), filter_active, saturated,
  zmp_predicted, b_lower, b_upper, error_norm``.

Kinds: 0 flight, 1 flat (the stance foot held), 2 edge_left, 3 edge_right; ``stable`` 1 in
z = 2 or 5 (the filter's modes), 0 otherwise (double support holds a foot flat with stable 0).
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj._compile import CACHE_ERRORS, disable_cache  # noqa: F401 (callers retry after a cache error)
from tiltbot_mj._compile import jit as _jit

# cfg offsets
KP, KD, MARGIN, THRESH, CORR, FREE, HAS_LIM, LIM, SITES, ROOT, USE_LEGS, N_MASK, MASK = (
    0, 5, 10, 11, 12, 13, 14, 15, 20, 26, 27, 28, 29)
# out offsets
TAU, V, VN, ACTIVE, SAT, ZMP, BL, BU, ERR = 0, 5, 10, 15, 16, 17, 18, 19, 20
OUT_SIZE = 21
FLIGHT, FLAT, EDGE_LEFT, EDGE_RIGHT = 0, 1, 2, 3


def pack_blend(times, durations, poses, half, loop_from) -> np.ndarray:
    """``[1, K, loop_from (-1 none), times (K+1), durations (K), poses (K+1, 5), half (K, 5)]``."""
    k = len(durations)
    lf = -1.0 if loop_from is None else float(loop_from)
    return np.concatenate(([1.0, float(k), lf], np.asarray(times, float),
                           np.asarray(durations, float), np.asarray(poses, float).ravel(),
                           np.asarray(half, float).ravel()))


def pack_cosine(offset, amp, w, phase, t_start, t_end) -> np.ndarray:
    """``[2, K, t_start, t_end, offset (5), amp (5, K), w (5, K), phase (5, K)]``."""
    amp = np.asarray(amp, float).reshape(5, -1)
    k = amp.shape[1]
    return np.concatenate(([2.0, float(k), float(t_start), float(t_end)],
                           np.asarray(offset, float), amp.ravel(),
                           np.asarray(w, float).reshape(5, k).ravel(),
                           np.asarray(phase, float).reshape(5, k).ravel()))


@_jit
def _blend(t, tp, bd, bdd, bddd):
    """CosineBlendTrajectory.__call__ and leg_at; returns the leg index k (-1 .. K)."""
    K = int(tp[1])
    lf = int(tp[2])
    o_t = 3
    o_d = o_t + K + 1
    o_p = o_d + K
    o_h = o_p + 5 * (K + 1)
    t0 = tp[o_t]
    t_last = tp[o_t + K]
    if t < t0:
        for i in range(5):
            bd[i] = tp[o_p + i]
            bdd[i] = 0.0
            bddd[i] = 0.0
        return -1
    if t >= t_last:
        if lf < 0:
            for i in range(5):
                bd[i] = tp[o_p + 5 * K + i]
                bdd[i] = 0.0
                bddd[i] = 0.0
            return K
        tl = tp[o_t + lf]
        t = tl + (t - tl) % (t_last - tl)
    # bisect_right(times, t) - 1, capped at K - 1
    k = 0
    while k + 1 <= K and tp[o_t + k + 1] <= t:
        k += 1
    if k > K - 1:
        k = K - 1
    dur = tp[o_d + k]
    s = (t - tp[o_t + k]) / dur
    w = math.pi / dur
    c = math.cos(math.pi * s)
    sn = w * math.sin(math.pi * s)
    ww = w * w * c
    for i in range(5):
        h = tp[o_h + 5 * k + i]
        bd[i] = tp[o_p + 5 * k + i] + (1.0 - c) * h
        bdd[i] = sn * h
        bddd[i] = ww * h
    return k


@_jit
def _cosine(t, tp, bd, bdd, bddd):
    """CosineTrajectory.__call__."""
    K = int(tp[1])
    t_start = tp[2]
    t_end = tp[3]
    moving = t_start <= t <= t_end
    tau = min(max(t, t_start), t_end) - t_start
    o_off = 4
    o_a = o_off + 5
    o_w = o_a + 5 * K
    o_ph = o_w + 5 * K
    for i in range(5):
        pos = 0.0
        vel = 0.0
        acc = 0.0
        for j in range(K):
            a = tp[o_a + K * i + j]
            w = tp[o_w + K * i + j]
            arg = w * tau + tp[o_ph + K * i + j]
            ac = a * math.cos(arg)
            pos += ac
            vel += a * w * math.sin(arg)
            acc += w * w * ac
        bd[i] = tp[o_off + i] + pos
        if moving:
            bdd[i] = -vel
            bddd[i] = -acc
        else:
            bdd[i] = 0.0
            bddd[i] = 0.0
    return 0


@_jit
def _point_rows(qvel, xanchor, p_x, p_z, n, J, jd):
    """_Kinematics._point: rows J[0:2, 2:2+n] and jd[0:2] of a point after n hinges."""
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
def controller_step(t, kind, foot, stable, M, bias, qpos, qvel, xanchor, site_xpos,
                    subtree_com, cfg, traj, tbuf, out):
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
        cx = subtree_com[int(cfg[ROOT]), 0]
        x0 = site_xpos[int(cfg[SITES]), 0]
        x1 = site_xpos[int(cfg[SITES + 1]), 0]
        foot = 1 if abs(x1 - cx) < abs(x0 - cx) else 0
    bd = np.empty(5)
    bdd = np.empty(5)
    bddd = np.empty(5)
    code = int(traj[0])
    legs_ok = True
    if code == 1:
        leg = _blend(t, traj, bd, bdd, bddd)
        if cfg[USE_LEGS] != 0.0:
            legs_ok = cfg[MASK + leg + 1] != 0.0
    elif code == 2:
        _cosine(t, traj, bd, bdd, bddd)
    else:
        for i in range(5):
            bd[i] = tbuf[i]
            bdd[i] = tbuf[5 + i]
            bddd[i] = tbuf[10 + i]
        legs_ok = tbuf[15] != 0.0

    # nominal law (6)
    vn = np.empty(5)
    ee = 0.0
    for i in range(5):
        e = cfg[KP + i] * (bd[i] - qpos[3 + i]) + cfg[KD + i] * (bdd[i] - qvel[3 + i])
        vn[i] = bddd[i] + e
        ee += e * e
    error_norm = math.sqrt(ee)

    # constraint rows (_Kinematics.flat_rows / edge_rows), Jc (k, 8) and jd (k,)
    Jc = np.zeros((3, 8))
    jd = np.zeros(3)
    Jc[0, 0] = 1.0
    Jc[1, 1] = 1.0
    s_x = 0.0
    s_z = 0.0
    n = 1 if foot == 0 else 6
    if kind == FLAT:
        sid = int(cfg[SITES + foot])
        s_x = site_xpos[sid, 0]
        s_z = site_xpos[sid, 2]
        if foot == 0:
            Jc[2, 2] = 1.0
        else:
            for j in range(2, 8):
                Jc[2, j] = 1.0
            _point_rows(qvel, xanchor, s_x, s_z, 6, Jc, jd)
    elif kind != FLIGHT:
        i0 = int(cfg[SITES + 2 + 2 * foot])
        i1 = int(cfg[SITES + 3 + 2 * foot])
        left_is_i = site_xpos[i0, 0] <= site_xpos[i1, 0]
        kk = i0 if left_is_i == (kind == EDGE_LEFT) else i1
        _point_rows(qvel, xanchor, site_xpos[kk, 0], site_xpos[kk, 2], n, Jc, jd)

    v = vn.copy()
    active = False
    zmp_pred = np.nan
    b_lower = np.nan
    b_upper = np.nan
    if kind == FLAT and stable != 0:
        # ZMP coefficients, eq. (7): lam = L beta_dd + l0 (_coefficients_from_lam,
        # _zmp_coefficients with Ja = [[1, 0, u], [0, 1, w], [0, 0, 1]])
        L = np.empty((3, 5))
        l0 = np.empty(3)
        if foot == 0:
            for r in range(3):
                for j in range(5):
                    L[r, j] = M[r, 3 + j]
                l0[r] = bias[r]
        else:
            u = Jc[0, 2]
            w = Jc[1, 2]
            X = np.empty((3, 6))
            for j in range(5):
                X[2, j] = Jc[2, 3 + j]
                X[0, j] = Jc[0, 3 + j] - u * Jc[2, 3 + j]
                X[1, j] = Jc[1, 3 + j] - w * Jc[2, 3 + j]
            X[2, 5] = jd[2]
            X[0, 5] = jd[0] - u * jd[2]
            X[1, 5] = jd[1] - w * jd[2]
            for r in range(3):
                for j in range(6):
                    s = M[r, 0] * X[0, j] + M[r, 1] * X[1, j] + M[r, 2] * X[2, j]
                    if j < 5:
                        L[r, j] = M[r, 3 + j] - s
                    else:
                        l0[r] = bias[r] - s
            for j in range(5):
                L[2, j] -= u * L[0, j] + w * L[1, j]
            l0[2] -= u * l0[0] + w * l0[1]
        f_yi = np.empty(5)
        mu_zi = np.empty(5)
        for j in range(5):
            f_yi[j] = L[1, j]
            mu_zi[j] = L[2, j] + s_x * L[1, j] - s_z * L[0, j]
        f_y0 = l0[1]
        mu_z0 = l0[2] + s_x * l0[1] - s_z * l0[0]

        # bounds (ZmpFilter._bounds)
        x0 = site_xpos[int(cfg[SITES + 2 + 2 * foot]), 0]
        x1 = site_xpos[int(cfg[SITES + 3 + 2 * foot]), 0]
        left = x0 if x0 <= x1 else x1
        right = x1 if x0 <= x1 else x0
        b_lower = left + cfg[MARGIN]
        b_upper = right - cfg[MARGIN]

        if cfg[CORR] != 0.0 and error_norm <= cfg[THRESH] and legs_ok:
            # _correct
            f_n = f_y0
            m_n = mu_z0
            for j in range(5):
                f_n += f_yi[j] * vn[j]
            if f_n > 0.0:
                for j in range(5):
                    m_n += mu_zi[j] * vn[j]
                p_n = m_n / f_n
                zmp_pred = p_n
                if not (b_lower <= p_n <= b_upper):
                    b = b_lower if p_n < b_lower else b_upper
                    A = np.empty(5)
                    aa = 0.0
                    abn = 0.0
                    for j in range(5):
                        A[j] = mu_zi[j] - b * f_yi[j]
                        aa += A[j] * A[j]
                        abn += A[j] * vn[j]
                    rhs = b * f_y0 - mu_z0
                    bc = vn.copy()
                    ok = False
                    sel = -1 if cfg[FREE] < 0.0 else (0 if foot == 0 else 4)
                    if sel < 0:
                        if aa > 1e-300:
                            ok = True
                            for j in range(5):
                                pinv = A[j] / aa
                                bc[j] = pinv * rhs + vn[j] - pinv * abn
                    else:
                        As = A[sel]
                        aas = As * As
                        if aas > 1e-12 * aa:
                            ok = True
                            bc[sel] += As * ((rhs - abn) / aas)
                    if ok:
                        f_c = f_y0
                        for j in range(5):
                            f_c += f_yi[j] * bc[j]
                        if f_c > 0.0:
                            v = bc
                            active = True
                            zmp_pred = b
        else:
            # ZmpCoefficients.zmp of the nominal accelerations
            f = f_y0
            m = mu_z0
            for j in range(5):
                f += f_yi[j] * v[j]
                m += mu_zi[j] * v[j]
            if f > 0.0:
                zmp_pred = m / f

    # computed torque
    tau = np.empty(5)
    # g = M[:3, 3:] v + bias[:3] (the unactuated rows at a = 0)
    if kind == FLIGHT:
        # _inverse_dynamics with k = 0: a = M_aa^-1 (-M_ab v - bias_a)
        rhs_a = np.empty(3)
        for r in range(3):
            s = 0.0
            for j in range(5):
                s += M[r, 3 + j] * v[j]
            rhs_a[r] = -s - bias[r]
        a = _solve3(M[:3, :3], rhs_a)
        for i in range(5):
            s = M[3 + i, 0] * a[0] + M[3 + i, 1] * a[1] + M[3 + i, 2] * a[2]
            for j in range(5):
                s += M[3 + i, 3 + j] * v[j]
            tau[i] = s + bias[3 + i]
    elif foot == 0 and kind == FLAT:
        # the paper's (5)-(6): tau = M_s v + N_s + G_s
        for i in range(5):
            s = 0.0
            for j in range(5):
                s += M[3 + i, 3 + j] * v[j]
            tau[i] = s + bias[3 + i]
    else:
        # _inverse_dynamics_fast
        k = 3 if kind == FLAT else 2
        r3 = np.empty(3)
        for r in range(k):
            s = 0.0
            for j in range(5):
                s += Jc[r, 3 + j] * v[j]
            r3[r] = -jd[r] - s
        u = Jc[0, 2]
        w = Jc[1, 2]
        a = np.empty(3)
        g = np.empty(3)
        lam = np.zeros(3)
        if k == 3:
            a[2] = r3[2]
            a[0] = r3[0] - u * a[2]
            a[1] = r3[1] - w * a[2]
            for r in range(3):
                s = M[r, 0] * a[0] + M[r, 1] * a[1] + M[r, 2] * a[2]
                for j in range(5):
                    s += M[r, 3 + j] * v[j]
                g[r] = s + bias[r]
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
                s = M[r, 0] * ap[0] + M[r, 1] * ap[1] + M[r, 2] * ap[2]
                for j in range(5):
                    s += M[r, 3 + j] * v[j]
                ngp += nv[r] * (s + bias[r])
                nMn += nv[r] * mn
            f = ngp / nMn
            for r in range(3):
                a[r] = ap[r] - f * nv[r]
            for r in range(2):
                s = M[r, 0] * a[0] + M[r, 1] * a[1] + M[r, 2] * a[2]
                for j in range(5):
                    s += M[r, 3 + j] * v[j]
                lam[r] = s + bias[r]
        for i in range(5):
            s = M[3 + i, 0] * a[0] + M[3 + i, 1] * a[1] + M[3 + i, 2] * a[2]
            for j in range(5):
                s += M[3 + i, 3 + j] * v[j]
            jl = 0.0
            for r in range(k):
                jl += Jc[r, 3 + i] * lam[r]
            tau[i] = s + bias[3 + i] - jl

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

    for i in range(5):
        out[TAU + i] = tau[i]
        out[V + i] = v[i]
        out[VN + i] = vn[i]
    out[ACTIVE] = 1.0 if active else 0.0
    out[SAT] = 1.0 if saturated else 0.0
    out[ZMP] = zmp_pred
    out[BL] = b_lower
    out[BU] = b_upper
    out[ERR] = error_norm
    return foot

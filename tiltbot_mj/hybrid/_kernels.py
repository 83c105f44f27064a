"""Compiled KKT system of the hybrid engine (numba): eq. (4) and the impact matrix, assembled
and solved in one call per integrator stage; the Runge-Kutta step of a contact mode; the
projection onto a mode's constraints in its common case; the double support's rank test. The
event functions and the quiet interval are in :mod:`tiltbot_mj.hybrid._event_kernels`.

The law is that of :mod:`tiltbot_mj.hybrid.dynamics` (its module docstring): per mode

    [[M, -W], [J, 0]] [qdd; lam] = [S tau - bias; -Jdot qd],

J the mode's constraint rows (a sticking edge: x and z; a sliding one: z only, its Coulomb
force ``-slip mu f_z`` in W; a flat foot: its angle), W = J^T for sticking rows. A readable
Python version lives in the tests (tests/reference_hybrid.py), which hold these kernels to it
in every mode.

Modes enter as ``parts`` int64 (n, 4), one row per single-foot part (n = 1 for one foot, 2 in
double support, reference foot first): ``(kind, point, foot, slip)``, kind 1 tilted, 2 flat.
Edge Jacobians ``ej`` are flat (64,): edge p's rows x, z at ``16 p`` and ``16 p + 8``; edge biases
``eb`` (8,) ``Jdot qd`` of edge p at ``2 p``, ``2 p + 1``.
"""

from __future__ import annotations

import numpy as np

from tiltbot_mj._compile import CACHE_ERRORS, disable_cache  # noqa: F401 (callers retry after a cache error)
from tiltbot_mj._compile import jit as _jit
from tiltbot_mj.model._generated import analytic_kernels as ak

TILTED_CODE, FLAT_CODE = 1, 2
NQ = 8


@_jit
def n_rows(parts):
    """Constraint rows of a mode: 2 per sticking edge, 1 per sliding one, 1 per flat foot."""
    n = 0
    for i in range(parts.shape[0]):
        n += (1 if parts[i, 3] != 0 else 2) + (1 if parts[i, 0] == FLAT_CODE else 0)
    return n


@_jit
def assemble(m, ej, parts, ja, mu, friction, K):
    """Fill ``K`` (8 + k, 8 + k), zeros on entry, with ``[[M, -W], [J, 0]]``: ``m`` the mass
    matrix flat row-major (64,), ``ja`` (2, 8) the foot angle Jacobians; ``friction`` False:
    W = J^T also for sliding rows (the frictionless projection)."""
    for i in range(NQ):
        for j in range(NQ):
            K[i, j] = m[NQ * i + j]
    r = NQ
    for i in range(parts.shape[0]):
        p = parts[i, 1]
        s = parts[i, 3]
        o = 16 * p
        if s != 0:
            for j in range(NQ):
                K[r, j] = ej[o + NQ + j]
                K[j, r] = -(ej[o + NQ + j] - s * mu * ej[o + j]) if friction else -ej[o + NQ + j]
            r += 1
        else:
            for j in range(NQ):
                K[r, j] = ej[o + j]
                K[r + 1, j] = ej[o + NQ + j]
                K[j, r] = -ej[o + j]
                K[j, r + 1] = -ej[o + NQ + j]
            r += 2
        if parts[i, 0] == FLAT_CODE:
            f = parts[i, 2]
            for j in range(NQ):
                K[r, j] = ja[f, j]
                K[j, r] = -ja[f, j]
            r += 1


@_jit
def lu_solve(K, rhs):
    """``K x = rhs`` for a small dense ``K`` (n, n) by Gaussian elimination with partial
    pivoting (row swaps, the largest pivot of each column, as LAPACK's getrf), in place:
    ``K`` is overwritten and ``rhs`` becomes ``x``. An exactly zero pivot raises
    numpy.linalg.LinAlgError (a singular matrix). Without allocation or a library call, so
    cheaper than numpy.linalg.solve at these sizes (8 to 14)."""
    n = K.shape[0]
    for c in range(n):
        p = c
        big = abs(K[c, c])
        for r in range(c + 1, n):
            v = abs(K[r, c])
            if v > big:
                big, p = v, r
        if big == 0.0:
            raise np.linalg.LinAlgError("singular matrix")
        if p != c:
            for j in range(c, n):
                K[c, j], K[p, j] = K[p, j], K[c, j]
            rhs[c], rhs[p] = rhs[p], rhs[c]
        inv = 1.0 / K[c, c]
        for r in range(c + 1, n):
            f = K[r, c] * inv
            if f != 0.0:
                for j in range(c + 1, n):
                    K[r, j] -= f * K[c, j]
                rhs[r] -= f * rhs[c]
    for c in range(n - 1, -1, -1):
        acc = rhs[c]
        for j in range(c + 1, n):
            acc -= K[c, j] * rhs[j]
        rhs[c] = acc / K[c, c]


@_jit
def kkt_solve(m, bias, ej, eb, tau_full, parts, ja, mu, out):
    """The KKT solve of eq. (4): ``out[8:16] = qdd`` and ``out[16:16 + k]`` the multipliers of
    the mode's rows (a sliding part: its normal force only); ``m`` (64,), ``bias`` (8,), ``ej``
    (64,), ``eb`` (8,) at the state, ``tau_full`` = S tau (8,). Returns k; raises
    numpy.linalg.LinAlgError for a singular matrix."""
    k = n_rows(parts)
    n = NQ + k
    K = np.zeros((n, n))
    assemble(m, ej, parts, ja, mu, True, K)
    rhs = np.empty(n)
    for i in range(NQ):
        rhs[i] = tau_full[i] - bias[i]
    r = NQ
    for i in range(parts.shape[0]):
        p = parts[i, 1]
        if parts[i, 3] == 0:
            rhs[r] = -eb[2 * p]
            r += 1
        rhs[r] = -eb[2 * p + 1]
        r += 1
        if parts[i, 0] == FLAT_CODE:
            rhs[r] = 0.0  # the foot angle is linear in q
            r += 1
    if not np.isfinite(np.sum(K) + np.sum(rhs)):
        # a state that blew up: NaN rates, as a LAPACK solve of non-finite numbers gives
        # (numba's refuses them); the integrator then rejects the step
        for i in range(NQ, NQ + n):
            out[i] = np.nan
        return k
    lu_solve(K, rhs)
    for i in range(NQ):
        out[NQ + i] = rhs[i]
    for i in range(k):
        out[2 * NQ + i] = rhs[NQ + i]
    return k


@_jit
def contact_rhs(q, qd, tau_full, coef, parts, ja, mu, out):
    """:func:`kkt_solve` with the analytic model's compiled functions at ``(q, qd)`` (each
    (8,)), ``coef`` its coefficients (``analytic_kernels.coefficients``); also ``out[:8] = qd``
    (``out[:16]`` is then the vector field y' of y = (q, qd)). Returns k."""
    for i in range(NQ):
        out[i] = qd[i]
    m, b, ej, eb = ak.dynamics_terms(q, qd, coef)  # (each sine and cosine once)
    return kkt_solve(m, b, ej, eb, tau_full, parts, ja, mu, out)


@_jit
def impact_solve(q, qd_minus, coef, parts, ja, mu, friction, out):
    """The plastic impact onto a mode, also the M-orthogonal velocity projection
    (``friction`` False): ``[[M, -W], [J, 0]] [qd+; Lam] = [M qd-; 0]`` with the analytic
    model's M and edge Jacobians at ``q`` (8,). ``out[:8] = qd+``, ``out[8:8 + k]`` the impulses
    of the mode's rows. Returns k, or -1 (out untouched) for non-finite numbers; raises
    numpy.linalg.LinAlgError for a singular matrix."""
    k = n_rows(parts)
    n = NQ + k
    m = ak.mass_matrix(q, coef)
    K = np.zeros((n, n))
    assemble(m, ak.edge_jacobians(q, coef), parts, ja, mu, friction, K)
    rhs = np.zeros(n)
    for i in range(NQ):
        acc = 0.0
        for j in range(NQ):
            acc += m[NQ * i + j] * qd_minus[j]
        rhs[i] = acc
    if not np.isfinite(np.sum(K) + np.sum(rhs)):
        return -1
    lu_solve(K, rhs)
    for i in range(n):
        out[i] = rhs[i]
    return k


@_jit
def _stage_state(y, K, a_row, s, h, ys):
    """``ys = y + (sum_i a_row[i] K[i] for i < s) * h``, summed in index order."""
    for j in range(y.shape[0]):
        acc = 0.0
        for i in range(s):
            acc += a_row[i] * K[i, j]
        ys[j] = y[j] + acc * h


@_jit
def _weighted(w, K, j):
    """``sum_i w[i] K[i, j]`` in index order."""
    acc = 0.0
    for i in range(w.shape[0]):
        acc += w[i] * K[i, j]
    return acc


@_jit
def rk_step(
    t, y, h_abs, t1, snap, K, A, B, C, n, expo, E, E3, E5, dop, rtol, atol,
    tau_full, coef, parts, ja, mu, y_new, out,
):  # fmt: skip
    """One accepted explicit Runge-Kutta step of a contact mode's vector field: the step of
    :func:`tiltbot_mj.hybrid.integrator.integrate` (scipy's step-size control and error norm,
    the stage loop of ``integrator._step``) with each stage one :func:`contact_rhs` call.

    ``K`` (n + 1, 16): ``K[0]`` = f(t, y) on entry; on return the stages, ``K[n]`` = f at
    ``y_new`` (16,), the new state. ``out`` (22,): the :func:`contact_rhs` output at ``y_new``
    (its multipliers). Tableau: ``A`` (n, n) (row s: stage s's coefficients), ``B``, ``C``
    (n,), ``expo`` the error exponent, ``E`` (n + 1,) the error weights of RK23 / RK45
    (``dop`` False) or ``E3``, ``E5`` those of DOP853. Returns ``(ok, t_new, h, h_abs of the
    next step)``; ``ok`` False when the step size collapses.
    """
    m = y.shape[0]
    ys = np.empty(m)
    min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
    if h_abs < min_step:
        h_abs = min_step
    rejected = False
    while True:
        if h_abs < min_step:
            return False, t, 0.0, h_abs
        t_new = t + h_abs
        if t_new > t1 - snap:
            t_new = t1
        h = t_new - t
        h_abs = abs(h)
        for s in range(1, n):
            _stage_state(y, K, A[s], s, h, ys)
            contact_rhs(ys[:NQ], ys[NQ:], tau_full, coef, parts, ja, mu, out)
            for j in range(m):
                K[s, j] = out[j]
        _stage_state(y, K, B, n, h, y_new)
        contact_rhs(y_new[:NQ], y_new[NQ:], tau_full, coef, parts, ja, mu, out)
        for j in range(m):
            K[n, j] = out[j]
        if dop:
            n5 = 0.0
            n3 = 0.0
            for j in range(m):
                sc = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                e5 = _weighted(E5, K, j) / sc
                e3 = _weighted(E3, K, j) / sc
                n5 += e5 * e5
                n3 += e3 * e3
            err = 0.0 if n5 == 0.0 and n3 == 0.0 else abs(h) * n5 / np.sqrt((n5 + 0.01 * n3) * m)
        else:
            acc = 0.0
            for j in range(m):
                sc = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                e = _weighted(E, K, j) * h / sc
                acc += e * e
            err = np.sqrt(acc / m)
        if err < 1:
            factor = 10.0 if err == 0 else min(10.0, 0.9 * err**expo)
            if rejected:
                factor = min(1.0, factor)
            return True, t_new, h, h_abs * factor
        # also a non-finite error (a state that blew up) rejects the step
        h_abs *= max(0.2, 0.9 * err**expo) if np.isfinite(err) else 0.2
        rejected = True


@_jit
def project_as_is(q, qd, coef, parts, anchors, ja, mu, out):
    """``dynamics.ContactDynamics.project`` when ``q`` (8,) already satisfies the mode's
    position constraints (violation below 1e-14, the Newton loop's stop): the velocity
    projection of :func:`impact_solve` (frictionless) of ``qd`` (8,). ``anchors`` (n, 3): each
    part's held point (x, z) and flat angle target.

    Returns -2 (out untouched) when a constraint is violated by 1e-14 or more (or is not a
    number): the caller's Newton steps are needed; else :func:`impact_solve`'s result."""
    e = ak.edge_positions(q, coef)
    a = ak.foot_angles(q, coef)
    worst = 0.0
    for i in range(parts.shape[0]):
        p = parts[i, 1]
        c = abs(e[2 * p + 1] - anchors[i, 1])
        if not (c <= worst):
            worst = c
        if parts[i, 3] == 0:
            c = abs(e[2 * p] - anchors[i, 0])
            if not (c <= worst):
                worst = c
        if parts[i, 0] == FLAT_CODE:
            c = abs(a[parts[i, 2]] - anchors[i, 2])
            if not (c <= worst):
                worst = c
    if not (worst < 1e-14):
        return -2
    return impact_solve(q, qd, coef, parts, ja, mu, False, out)


@_jit
def constraint_svals(q, coef, parts, ja):
    """The singular values (k,), decreasing, of the mode's constraint Jacobian J_c (k, 8) at
    ``q`` (8,), its rows as ``dynamics.ContactDynamics.constraints`` stacks them (a sticking
    edge: x and z; a sliding one: z; a flat foot: its angle)."""
    k = n_rows(parts)
    J = np.empty((k, NQ))
    ej = ak.edge_jacobians(q, coef)
    r = 0
    for i in range(parts.shape[0]):
        o = 16 * parts[i, 1]
        if parts[i, 3] == 0:
            for j in range(NQ):
                J[r, j] = ej[o + j]
            r += 1
        for j in range(NQ):
            J[r, j] = ej[o + NQ + j]
        r += 1
        if parts[i, 0] == FLAT_CODE:
            for j in range(NQ):
                J[r, j] = ja[parts[i, 2], j]
            r += 1
    return np.linalg.svd(J, full_matrices=False)[1]

"""Compiled KKT system of the hybrid engine (numba): eq. (4) and the impact matrix, assembled
and solved in one call per integrator stage.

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
    x = np.linalg.solve(K, rhs)
    for i in range(NQ):
        out[NQ + i] = x[i]
    for i in range(k):
        out[2 * NQ + i] = x[NQ + i]
    return k


@_jit
def contact_rhs(q, qd, tau_full, coef, parts, ja, mu, out):
    """:func:`kkt_solve` with the analytic model's compiled functions at ``(q, qd)`` (each
    (8,)), ``coef`` its coefficients (``analytic_kernels.coefficients``); also ``out[:8] = qd``
    (``out[:16]`` is then the vector field y' of y = (q, qd)). Returns k."""
    m = ak.mass_matrix(q, coef)
    b = ak.bias(q, qd, coef)
    ej = ak.edge_jacobians(q, coef)
    eb = ak.edge_bias(q, qd, coef)
    for i in range(NQ):
        out[i] = qd[i]
    return kkt_solve(m, b, ej, eb, tau_full, parts, ja, mu, out)

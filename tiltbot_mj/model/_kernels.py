"""Compiled entry points of the analytic model's dynamics (numba), for ``AnalyticModel``.

Each kernel fills a caller's float64 array with the compiled twin of a generated function
(``model/_generated/analytic_kernels.py``, the same operations as ``analytic_code``) and returns
whether its inputs were finite, so that :class:`tiltbot_mj.model.analytic.AnalyticModel` needs no
Python-side check on its fast path. ``q``, ``qd``: (8,) float64; ``k``: the coefficients.
"""

from __future__ import annotations

import math

from tiltbot_mj._compile import CACHE_ERRORS, disable_cache, jit  # noqa: F401 (callers retry)
from tiltbot_mj.model._generated import analytic_kernels as _ak


@jit
def _finite(x) -> bool:
    """All entries of the 1-d array ``x`` finite."""
    for v in x:
        if not math.isfinite(v):
            return False
    return True


@jit
def mass_matrix_into(q, k, out) -> bool:
    """M(q) into ``out`` (8, 8); False (out untouched) if q is not finite."""
    if not _finite(q):
        return False
    t = _ak.mass_matrix(q, k)
    for i in range(64):
        out[i // 8, i % 8] = t[i]
    return True


@jit
def bias_into(q, qd, k, out) -> bool:
    """N(q, qd) + G(q) into ``out`` (8,); False (out untouched) if q or qd is not finite."""
    if not (_finite(q) and _finite(qd)):
        return False
    t = _ak.bias(q, qd, k)
    for i in range(8):
        out[i] = t[i]
    return True


@jit
def gravity_into(q, k, out) -> bool:
    """G(q) into ``out`` (8,); False (out untouched) if q is not finite."""
    if not _finite(q):
        return False
    t = _ak.gravity(q, k)
    for i in range(8):
        out[i] = t[i]
    return True

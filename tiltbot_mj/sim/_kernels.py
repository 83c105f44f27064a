"""Compiled divergence test of the MuJoCo rollout loop (numba)."""

from __future__ import annotations

import math

from tiltbot_mj._compile import CACHE_ERRORS, disable_cache  # noqa: F401 (callers retry after a cache error)
from tiltbot_mj._compile import jit as _jit


@_jit
def state_ok(qpos, qvel, tau, max_speed2, warnings, watched):
    """No MuJoCo warning counter of ``watched`` (indices into ``warnings``, the counters
    ``data.warning.number``) above 0, ``|qvel|^2 < max_speed2`` and ``qpos``, ``tau`` finite (one
    test; NaN fails it)."""
    for i in range(watched.shape[0]):
        if warnings[watched[i]] != 0:
            return False
    ss = 0.0
    for i in range(qvel.shape[0]):
        ss += qvel[i] * qvel[i]
    s = 0.0
    for i in range(tau.shape[0]):
        s += tau[i] * tau[i]
    for i in range(qpos.shape[0]):
        s += qpos[i]
    return ss < max_speed2 and math.isfinite(s)

"""Compiled parts of the MuJoCo rollout loop (numba): the divergence test, and a whole control
row of a plain ``Controller`` (:func:`control_row`, MuJoCo's steps called from compiled code
through :mod:`tiltbot_mj._mjlib`)."""

from __future__ import annotations

import math

import numpy as np
from numba import carray

from tiltbot_mj import _mjlib
from tiltbot_mj._compile import CACHE_ERRORS, disable_cache  # noqa: F401 (callers retry after a cache error)
from tiltbot_mj._compile import jit as _jit
from tiltbot_mj.control import _kernels as ck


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


# control_row's addresses (adr) and sizes (dims)
(A_LOOP_M, A_CTRL_M, A_DATA, A_MASS, A_CFG, A_TRAJ, A_TBUF, A_BIAS, A_QPOS, A_QVEL, A_XANCHOR,
 A_SITE, A_SUBTREE, A_Q, A_QD, A_TAU, A_FILT, A_BOUNDS, A_SAT, A_CTRL, A_WARN, A_WATCHED,
 A_OUT) = range(23)  # fmt: skip
N_ADR = 23
D_NQ, D_NV, D_NU, D_ROWS, D_NJNT, D_NSITE, D_NBODY, D_NCFG, D_NTRAJ, D_NWARN, D_NWATCHED = range(11)
N_DIMS = 11


@_jit
def _f8(adr, i, shape):
    return carray(_mjlib.address_as_pointer(adr[i]), shape, np.float64)


@_jit
def control_row(k, tk, kind, foot, stable, last, max_speed2, adr, dims, info):
    """Row k of ``sim.rollout._closed_loop`` up to the classification, in one call: ``mj_step1``;
    ``qpos``, ``qvel`` into the log; the controller's step (``Controller.step``: ``mj_fullM``
    and ``control._kernels.controller_step``) and its torque into the log and ``d.ctrl``;
    ``mj_step2`` (``mj_forward`` if ``last``); ``mj_rnePostConstraint``; the filter's flags
    into the log; the divergence test (:func:`state_ok`, ``info[0]`` 1.0 if it passes).

    ``tk`` the data's time (set by the caller); ``(kind, foot, stable)`` the controller's
    mode. The arrays come by address (``adr`` int64 (N_ADR,), slots ``A_*``; sizes ``dims``
    int64 (N_DIMS,), slots ``D_*``), which keeps the call cheap: the loop's and the
    controller's models (MuJoCo's steps on the loop's, ``mj_fullM`` on the controller's, as
    ``Controller.step``), the MjData and its ``qfrc_bias``, ``qpos``, ``qvel``, ``xanchor``,
    ``site_xpos``, ``subtree_com``, ``ctrl`` and warning counters (``int32`` at a stride of 2),
    the controller's M, cfg, traj, tbuf and output (OUT_SIZE,), the log's q, qd, tau,
    filter_active (bool), zmp_bounds, saturated (bool), and the watched warnings (int64); the
    caller keeps them alive. Returns the foot the controller used."""
    nq, nv, nu, n = dims[D_NQ], dims[D_NV], dims[D_NU], dims[D_ROWS]
    M = _f8(adr, A_MASS, (nv, nv))
    cfg = _f8(adr, A_CFG, (dims[D_NCFG],))
    traj = _f8(adr, A_TRAJ, (dims[D_NTRAJ],))
    tbuf = _f8(adr, A_TBUF, (ck.TBUF_SIZE,))
    bias = _f8(adr, A_BIAS, (nv,))
    qpos = _f8(adr, A_QPOS, (nq,))
    qvel = _f8(adr, A_QVEL, (nv,))
    xanchor = _f8(adr, A_XANCHOR, (dims[D_NJNT], 3))
    site_xpos = _f8(adr, A_SITE, (dims[D_NSITE], 3))
    subtree_com = _f8(adr, A_SUBTREE, (dims[D_NBODY], 3))
    q = _f8(adr, A_Q, (n, nq))
    qd = _f8(adr, A_QD, (n, nv))
    tau = _f8(adr, A_TAU, (n, nu))
    bounds = _f8(adr, A_BOUNDS, (n, 2))
    filt = carray(_mjlib.address_as_pointer(adr[A_FILT]), (n,), np.bool_)
    sat = carray(_mjlib.address_as_pointer(adr[A_SAT]), (n,), np.bool_)
    dctrl = _f8(adr, A_CTRL, (nu,))
    out = _f8(adr, A_OUT, (ck.OUT_SIZE,))
    warn = carray(_mjlib.address_as_pointer(adr[A_WARN]), (2 * dims[D_NWARN] - 1,), np.int32)
    watched = carray(_mjlib.address_as_pointer(adr[A_WATCHED]), (dims[D_NWATCHED],), np.int64)
    lptr, mptr, dptr = adr[A_LOOP_M], adr[A_CTRL_M], adr[A_DATA]
    _mjlib.mj_step1(lptr, dptr)
    for i in range(nq):
        q[k, i] = qpos[i]
    for i in range(nv):
        qd[k, i] = qvel[i]
    _mjlib.mj_fullM(mptr, dptr, M.ctypes.data)
    used = ck.controller_step(
        tk, kind, foot, stable, M, bias, qpos, qvel, xanchor, site_xpos, subtree_com, cfg, traj,
        tbuf, out,
    )  # fmt: skip
    for i in range(nu):
        tau[k, i] = out[ck.TAU + i]
        dctrl[i] = out[ck.TAU + i]
    if last:
        _mjlib.mj_forward(lptr, dptr)
    else:
        _mjlib.mj_step2(lptr, dptr)
    _mjlib.mj_rnePostConstraint(lptr, dptr)
    filt[k] = out[ck.ACTIVE] != 0.0
    bounds[k, 0] = out[ck.BOUNDS]
    bounds[k, 1] = out[ck.BOUNDS + 1]
    sat[k] = out[ck.SAT] != 0.0
    ok = True
    for i in range(watched.shape[0]):
        if warn[2 * watched[i]] != 0:
            ok = False
    info[0] = 1.0 if ok and state_ok(qpos, qvel, tau[k], max_speed2, warn[:0], watched[:0]) else 0.0
    return used

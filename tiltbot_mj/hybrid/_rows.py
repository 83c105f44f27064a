"""Compiled rows of a hybrid run: consecutive control steps in one mode, in one call (numba).

:func:`quiet_rows` runs the run loop of ``hybrid.simulator`` (``_Run.run``) for as many rows
as it can without Python: at each control instant the controller's torque
(:func:`tiltbot_mj.control._kernels.state_torque`, MuJoCo's forward pass and the control law),
the force check (:func:`~tiltbot_mj.hybrid._event_kernels.consistent_as_is`), the log row, then the
control interval (:func:`~tiltbot_mj.hybrid._event_kernels.quiet_interval`) and the projection
after it (:func:`~tiltbot_mj.hybrid._kernels.project_as_is`). These are the kernels the Python
path calls at the same points, in the same order, so the rows are the Python path's, bit for
bit. It stops, handing the row back to Python, wherever the Python path would do anything
else: a mode switch, an event, a friction-cone warning, a projection that needs Newton steps,
a non-finite torque (stage ``ROW_START``: the row is to be done again from its start;
``ROW_LOGGED``: the row is logged, its interval is to be run). It is used by
``hybrid.quiet.QuietRows`` in every mode.
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj._compile import jit as _jit
from tiltbot_mj.control import _kernels as ck
from tiltbot_mj.hybrid import _event_kernels as hev
from tiltbot_mj.hybrid import _kernels as hk
from tiltbot_mj.model._generated import analytic_kernels as ak

ROW_START, ROW_LOGGED, ROWS_DONE = 0, 1, 2
# info (8,): row reached, its stage, accepted steps, saturated rows, rows done,
# whether `prev` holds a done row's controller output, the foot of `cout` and of `prev`, and
# (stage ROW_LOGGED) whether the quiet interval declined (an event or a failed step: its
# Python path would decline it too)
I_ROW, I_STAGE, I_STEPS, I_SAT, I_DONE, I_PREV, I_FOOT, I_PREV_FOOT, I_NOT_QUIET = range(9)
N_INFO = 9
NQ = 8
DOUBLE_CODE = 3  # the mode kinds: 0 flight, hk.TILTED_CODE, hk.FLAT_CODE, DOUBLE_CODE


@_jit
def _zmp(kind, point, r0, e, lam, f):
    """``dynamics.zmp``: x of the tilted edge; a flat foot's ``x_point + m / f_z`` (NaN
    without load); in double support the centre of the edges' normal forces ``f[:, 1]`` (NaN
    without load); NaN in flight. ``r0`` the index of f_z in the mode's multipliers ``lam``
    (0 sliding, 1 sticking); ``e`` (8,) the edge positions."""
    if kind == 0:
        return math.nan
    if kind == DOUBLE_CODE:
        num = 0.0
        den = 0.0
        for i in range(4):
            num += f[i, 1] * e[2 * i]
            den += f[i, 1]
        if den <= 0:
            return math.nan
        return num / den
    if kind == hk.TILTED_CODE:
        return e[2 * point]
    if lam[r0] <= 0:
        return math.nan
    return e[2 * point] + lam[r0 + 1] / lam[r0]


@_jit
def quiet_rows(k0, T, state, mode, t_offset, ctl, cons, quiet, anchors, rows, cout, prev, info):
    """Rows ``k0, k0 + 1, ...`` of a run in one mode, from ``state`` (16,) = (q, qd) at
    ``T[k0]`` (T (n,) the control instants).

    ``mode`` = (z, kind 0 flight / 1 tilted / 2 flat / 3 double support, point, r0 (:func:`_zmp`), parts (n, 4),
    coef, ja (2, 8), mu); ``ctl`` = (kind, foot, stable, args of ``state_torque``), the
    controller's clock ``t + t_offset``;
    ``cons`` = (settled, thr, cfg) of ``consistent_as_is``; ``quiet`` = (K, A, B, C, n, expo,
    E, E3, E5, dop, rtol, atol, touch, force, fric, fall_pts, cfg, cone_on, outside_cone) of
    ``quiet_interval`` and the record's cone side; ``anchors`` (n, 3); ``rows`` the log's
    arrays (q, qd, tau, z, zmp, lam, energy, filter_active, zmp_bounds, saturated); ``cout``
    and ``prev`` (OUT_SIZE,) the controller's output now and at the last done row.

    On return ``state`` holds the state at row ``info[I_ROW]`` and ``info`` its stage (module
    docstring; ``ROWS_DONE``: the last row is logged), the steps, the saturated rows and the
    rows done. ``info`` and ``state`` are kept current after every row done, so that after
    an exception (a singular matrix) they say where the Python path takes over."""
    z, kind, point, r0, parts, coef, ja, mu = mode
    ckind, cfoot, cstable, cargs = ctl
    mptr, dptr, M, ccfg, traj, tbuf, views = cargs
    settled, thr, scfg = cons
    (K, A, B, C, nst, expo, E, E3, E5, dop, rtol, atol, touch, force, fric, fpts, qcfg,
     cone_on, outside) = quiet  # fmt: skip
    rq, rqd, rtau, rz, rzmp, rlam, ren, ract, rbnd, rsat = rows
    n = T.shape[0]
    q = state[:NQ].copy()
    qd = state[NQ:].copy()
    tau_full = np.zeros(NQ)
    out = np.empty(2 * NQ + 6)
    f = np.zeros((4, 2))
    y0 = np.empty(2 * NQ)
    y = np.empty(2 * NQ)
    qinfo = np.zeros(2)
    pout = np.empty(NQ + 6)
    k = k0
    info[I_ROW], info[I_STAGE], info[I_STEPS], info[I_SAT], info[I_DONE] = k0, ROW_START, 0, 0, 0
    while True:
        t = T[k]
        info[I_FOOT] = ck.state_torque(t + t_offset, ckind, cfoot, cstable, q, qd, mptr, dptr,
                                       M, ccfg, traj, tbuf, views, cout)  # fmt: skip
        s = 0.0
        for i in range(5):
            s += cout[ck.TAU + i] * cout[ck.TAU + i]
            tau_full[3 + i] = cout[ck.TAU + i]
        if not math.isfinite(s):
            return
        if kind == 0:  # flight: no forces, and the vector field for the interval's first stage
            nk = hk.contact_rhs(q, qd, tau_full, coef, parts, ja, mu, out)
        else:
            if hev.consistent_as_is(q, qd, tau_full, coef, parts, settled, ja, mu, thr, scfg,
                                   out, f) == 0:  # fmt: skip
                return
            nk = hk.n_rows(parts)
            if kind == DOUBLE_CODE:  # dynamics.ContactDynamics.check_rank
                sv = hk.constraint_svals(q, coef, parts, ja)
                rank = 0
                for i in range(sv.shape[0]):
                    if sv[i] > 1e-8 * sv[0]:
                        rank += 1
                if rank < nk:
                    return
        e = ak.edge_positions(q, coef)
        for i in range(NQ):
            rq[k, i] = q[i]
            rqd[k, i] = qd[i]
        for i in range(5):
            rtau[k, i] = cout[ck.TAU + i]
        rz[k] = z
        rzmp[k] = _zmp(kind, point, r0, e, out[2 * NQ : 2 * NQ + nk], f)
        for i in range(4):
            rlam[k, i, 0] = f[i, 0]
            rlam[k, i, 1] = f[i, 1]
        ren[k] = float(ak.kinetic_energy(q, qd, coef)) + float(ak.potential_energy(q, coef))
        ract[k] = cout[ck.ACTIVE] != 0.0
        rbnd[k, 0] = cout[ck.BOUNDS]
        rbnd[k, 1] = cout[ck.BOUNDS + 1]
        sat = 1 if cout[ck.SAT] != 0.0 else 0
        rsat[k] = sat != 0
        if k == n - 1:
            info[I_ROW], info[I_STAGE] = k, ROWS_DONE
            info[I_SAT] += sat
            return
        for i in range(NQ):
            y0[i] = q[i]
            y0[NQ + i] = qd[i]
        # the interval's first stage is the force check's solve (the same call at y0)
        not_quiet = hev.quiet_from(t, T[k + 1], y0, K, A, B, C, nst, expo, E, E3, E5, dop, rtol,
                                   atol, tau_full, coef, parts, ja, mu, touch, force, fric, fpts,
                                   qcfg, y, qinfo, out, nk) != 0  # fmt: skip
        if not_quiet or (cone_on and (qinfo[1] < 0) != outside):
            info[I_ROW], info[I_STAGE] = k, ROW_LOGGED
            info[I_SAT] += sat
            info[I_NOT_QUIET] = 1.0 if not_quiet else 0.0
            return
        if kind != 0:
            if hk.project_as_is(y[:NQ], y[NQ:], coef, parts, anchors, ja, mu, pout) < 0:
                info[I_ROW], info[I_STAGE] = k, ROW_LOGGED
                info[I_SAT] += sat
                return
            for i in range(NQ):
                qd[i] = pout[i]
        else:
            for i in range(NQ):
                qd[i] = y[NQ + i]
        for i in range(NQ):
            q[i] = y[i]
        k += 1
        for i in range(NQ):
            state[i] = q[i]
            state[NQ + i] = qd[i]
        for i in range(cout.shape[0]):
            prev[i] = cout[i]
        info[I_ROW] = k
        info[I_STEPS] += qinfo[0]
        info[I_SAT] += sat
        info[I_DONE] += 1
        info[I_PREV] = 1
        info[I_PREV_FOOT] = info[I_FOOT]

"""Compiled event functions and force check of the hybrid engine (numba): the event values of
``tiltbot_mj.hybrid.events.EventSurfaces`` (:func:`event_raw`, :func:`event_offsets`), a whole
control interval that no event interrupts (:func:`quiet_interval`, used by
``tiltbot_mj.hybrid.quiet``) and the common case of the force check of
``tiltbot_mj.hybrid.switching.SmoothSwitch`` (:func:`consistent_as_is`).

The modes' ``parts`` and the KKT solve are those of :mod:`tiltbot_mj.hybrid._kernels`.
"""

from __future__ import annotations

import numpy as np

from tiltbot_mj._compile import jit as _jit
from tiltbot_mj.hybrid._kernels import NQ, TILTED_CODE, contact_rhs, n_rows, rk_step
from tiltbot_mj.model._generated import analytic_kernels as ak

# ---------------------------------------------------------------------- a quiet interval
# Event values of a segment (``tiltbot_mj.hybrid.events``), in the order of ``EventSurfaces``:
# the touchdowns, the normal forces, the fall clearances, the friction cones, the friction
# cone of ``slip=False``. cfg (10,): touch_slack, force_slack, force_base (the settle force of
# a settled mode, else 0), fall_height, the Coulomb mu, the cone's mu, cone on, double support,
# foot height, the slip velocity's slack (``stick_vtol / 100``).
TOUCH_SLACK, FORCE_SLACK, FORCE_BASE, FALL_HEIGHT, MU_F, MU_CONE, CONE_ON, DOUBLE, FOOT_H = range(9)
STICK_SLACK = 9
CFG_SIZE = 10


@_jit
def edge_forces(parts, e, lam, mu, f):
    """``dynamics.edge_forces`` of ``dynamics.ContactDynamics.expand``-ed multipliers: ``f``
    (4, 2) the ground force on each edge from the mode's multipliers ``lam`` (the kernel's row
    order; a sliding contact's tangential force ``-slip mu f_z``) at the edge positions ``e``
    (8,)."""
    for i in range(4):
        f[i, 0] = 0.0
        f[i, 1] = 0.0
    r = 0
    for i in range(parts.shape[0]):
        slip = parts[i, 3]
        if slip != 0:
            fx = -slip * mu * lam[r]
            fz = lam[r]
            r += 1
        else:
            fx = lam[r]
            fz = lam[r + 1]
            r += 2
        if parts[i, 0] == TILTED_CODE:
            p = parts[i, 1]
            f[p, 0] = fx
            f[p, 1] = fz
        else:
            a = 2 * parts[i, 2]
            b = a + 1
            n_pos = lam[r] / (e[2 * b] - e[2 * a])
            n_neg = fz - n_pos
            share = 0.5 if abs(fz) < 1e-300 else n_neg / fz
            f[a, 0] = fx * share
            f[a, 1] = n_neg
            f[b, 0] = fx * (1 - share)
            f[b, 1] = n_pos
            r += 1


@_jit
def part_edges(parts, i):
    """The edges ``(a, b)`` of part ``i`` of ``parts``: a tilted part's edge and -1, a flat
    foot's two edges."""
    if parts[i, 0] == TILTED_CODE:
        return parts[i, 1], -1
    return 2 * parts[i, 2], 2 * parts[i, 2] + 1


@_jit
def part_force(f, a, b):
    """``modes.part_force``: (f_x, f_z) of the edge forces ``f`` (4, 2) over a part's edges
    ``a`` and ``b`` (-1: a tilted part's one edge), summed in that order from 0."""
    fx = 0.0 + f[a, 0]
    fz = 0.0 + f[a, 1]
    if b >= 0:
        fx += f[b, 0]
        fz += f[b, 1]
    return fx, fz


@_jit
def slip_velocity(q, qd, coef, point):
    """``friction.Coulomb.slip_velocity``: world x velocity of edge ``point`` at ``(q, qd)``
    (its Jacobian row times qd, by BLAS ddot as numpy's ``@`` there)."""
    ej = ak.edge_jacobians(q, coef)
    row = np.empty(NQ)
    for j in range(NQ):
        row[j] = ej[16 * point + j]
    return np.dot(row, qd)


@_jit
def event_raw(q, qd, lam, coef, parts, mu, touch, force, fric, fall_pts, cfg, f, g):
    """The event functions of ``events.EventSurfaces`` at ``(q, qd)`` (8,) each with the
    mode's multipliers ``lam``, before their offsets, into ``g``: edge heights of ``touch``,
    normal forces of ``force``, the clearance of every fall point (``fall_pts`` (n, 3): link,
    s / link length, radius) and of the feet's top corners, one value per ``fric`` row
    ``(edge, edge or -1, point, slip)``: a sticking part's ``mu f_z - |f_x|``, a sliding one's
    ``slip`` times its point's x velocity, and the cone margin. ``f`` (4, 2) receives the edge
    forces."""
    e = ak.edge_positions(q, coef)
    edge_forces(parts, e, lam, mu, f)
    n = 0
    for i in range(touch.shape[0]):
        g[n] = e[2 * touch[i] + 1]
        n += 1
    for i in range(force.shape[0]):
        g[n] = f[force[i], 1]
        n += 1
    jp = ak.joint_positions(q, coef)
    for i in range(fall_pts.shape[0]):
        k = int(fall_pts[i, 0])
        z0 = jp[2 * k + 1]
        g[n] = z0 + fall_pts[i, 1] * (jp[2 * k + 3] - z0) - fall_pts[i, 2]
        n += 1
    a = ak.foot_angles(q, coef)
    c0 = cfg[FOOT_H] * np.cos(a[0])
    c1 = cfg[FOOT_H] * np.cos(a[1])
    g[n], g[n + 1], g[n + 2], g[n + 3] = e[1] + c0, e[3] + c0, e[5] + c1, e[7] + c1
    n += 4
    for i in range(fric.shape[0]):
        slip = fric[i, 3]
        if slip != 0:
            g[n] = slip * slip_velocity(q, qd, coef, fric[i, 2])
        else:
            fx, fz = part_force(f, fric[i, 0], fric[i, 1])
            g[n] = cfg[MU_F] * fz - abs(fx)
        n += 1
    if cfg[CONE_ON] != 0.0:
        mu = cfg[MU_CONE]
        if cfg[DOUBLE] != 0.0:
            g[n] = min(
                mu * (f[0, 1] + f[1, 1]) - abs(f[0, 0] + f[1, 0]),
                mu * (f[2, 1] + f[3, 1]) - abs(f[2, 0] + f[3, 0]),
            )
        else:
            fx = ((f[0, 0] + f[1, 0]) + f[2, 0]) + f[3, 0]
            fz = ((f[0, 1] + f[1, 1]) + f[2, 1]) + f[3, 1]
            g[n] = mu * fz - abs(fx)
        n += 1
    return n


@_jit
def n_events(touch, force, fall_pts, fric, cfg):
    """The number of :func:`event_raw` values of a mode's layout (every fall point and the
    four top corners of the feet counted, the cone if it is on)."""
    n = touch.shape[0] + force.shape[0] + fall_pts.shape[0] + 4 + fric.shape[0]
    return n + 1 if cfg[CONE_ON] != 0.0 else n


@_jit
def _offset(g0, slack):
    """``events._offset``."""
    return (slack - min(g0, 0.0)) if g0 < slack else 0.0


@_jit
def event_offsets(raw, nt, nf, nfall, fric, cfg, d, on):
    """The offsets ``d`` of the event functions of a segment that starts at ``raw`` (their
    :func:`event_raw` values; the event function is ``raw + d``) and ``on`` (bool), the ones
    that can fire, as ``events.EventSurfaces`` sets them up: ``nt`` touchdowns, ``nf`` forces
    (offset by the settle force in a settled mode), ``nfall`` fall clearances (only those above
    ``fall_height``), then the ``fric`` rows."""
    base = cfg[FORCE_BASE]
    for i in range(nt):
        d[i] = _offset(raw[i], cfg[TOUCH_SLACK])
    for i in range(nt, nt + nf):
        d[i] = base + _offset(raw[i] + base, cfg[FORCE_SLACK])
    for i in range(nt + nf, nt + nf + nfall):
        d[i] = -cfg[FALL_HEIGHT]
        on[i] = raw[i] - cfg[FALL_HEIGHT] > 0
    for i in range(fric.shape[0]):
        j = nt + nf + nfall + i
        d[j] = _offset(raw[j], cfg[STICK_SLACK] if fric[i, 3] != 0 else cfg[FORCE_SLACK])


@_jit
def quiet_interval(
    t0, t1, y0, K, A, B, C, n, expo, E, E3, E5, dop, rtol, atol,
    tau_full, coef, parts, ja, mu, touch, force, fric, fall_pts, cfg, y_out, info,
):  # fmt: skip
    """A control interval [t0, t1] in one mode (flight too: no contact rows) that no event
    interrupts, in one call: the steps of ``integrator.integrate`` (:func:`rk_step`, first
    step ``min(t1 - t0, 1 ms)``) with the event functions of ``events.EventSurfaces`` (their
    offsets and the fall points already down left out, as there) tested after each step.

    ``y0`` (16,) the start; ``K`` (n + 1, 16) work space; the tableau and the mode as for
    :func:`rk_step`; ``touch``, ``force`` (int64) the edges of the touchdown and force events,
    ``fric`` (int64 (n, 4)), ``fall_pts`` and ``cfg`` as for :func:`event_raw`.

    Returns 0 when the interval reached t1 with no event surface crossed (``y_out`` (16,) the
    state at t1, ``info[0]`` the accepted steps, ``info[1]`` the cone margin at t0 if the cone
    is on), else 1 and nothing usable: an event fired, the step size collapsed, or there is no
    event function (the caller integrates the interval itself).
    """
    out = np.empty(2 * NQ + 6)
    k = contact_rhs(y0[:NQ], y0[NQ:], tau_full, coef, parts, ja, mu, out)
    return quiet_from(
        t0, t1, y0, K, A, B, C, n, expo, E, E3, E5, dop, rtol, atol,
        tau_full, coef, parts, ja, mu, touch, force, fric, fall_pts, cfg, y_out, info, out, k,
    )  # fmt: skip


@_jit
def quiet_from(
    t0, t1, y0, K, A, B, C, n, expo, E, E3, E5, dop, rtol, atol,
    tau_full, coef, parts, ja, mu, touch, force, fric, fall_pts, cfg, y_out, info, out, k,
):  # fmt: skip
    """:func:`quiet_interval` given ``out`` (22,), :func:`contact_rhs`'s output at ``y0``
    (its k multipliers; used as work space after)."""
    m = 2 * NQ
    f = np.zeros((4, 2))
    for j in range(m):
        K[0, j] = out[j]
    ng = n_events(touch, force, fall_pts, fric, cfg)
    raw = np.empty(ng)
    event_raw(y0[:NQ], y0[NQ:], out[2 * NQ : 2 * NQ + k], coef, parts, mu, touch, force, fric,
              fall_pts, cfg, f, raw)  # fmt: skip
    d = np.zeros(ng)
    on = np.ones(ng, np.bool_)
    event_offsets(raw, touch.shape[0], force.shape[0], fall_pts.shape[0] + 4, fric, cfg, d, on)
    cone0 = raw[ng - 1] if cfg[CONE_ON] != 0.0 else 0.0
    n_on = 0
    for i in range(ng):
        if on[i]:
            n_on += 1
    if n_on == 0:
        return 1
    g = raw + d
    g_new = np.empty(ng)
    y = y0.copy()
    y_new = np.empty(m)
    h_abs = min(t1 - t0, 1e-3)
    snap = 1e-13 * max(1.0, abs(t1))
    t = t0
    steps = 0
    cone = cfg[CONE_ON] != 0.0
    while t < t1:
        ok, t_new, h, h_abs = rk_step(
            t, y, h_abs, t1, snap, K, A, B, C, n, expo, E, E3, E5, dop, rtol, atol,
            tau_full, coef, parts, ja, mu, y_new, out,
        )  # fmt: skip
        if not ok:
            return 1
        steps += 1
        event_raw(y_new[:NQ], y_new[NQ:], out[2 * NQ : 2 * NQ + k], coef, parts, mu, touch,
                  force, fric, fall_pts, cfg, f, raw)  # fmt: skip
        for i in range(ng):
            g_new[i] = raw[i] + d[i]
            if not on[i]:
                continue
            if g[i] >= 0 and g_new[i] <= 0:
                return 1
            if cone and i == ng - 1 and g[i] <= 0 and g_new[i] >= 0:
                return 1
        t = t_new
        for j in range(m):
            y[j] = y_new[j]
            K[0, j] = K[n, j]
        for i in range(ng):
            g[i] = g_new[i]
    for j in range(m):
        y_out[j] = y[j]
    info[0] = steps
    info[1] = cone0
    return 0


@_jit
def consistent_as_is(q, qd, tau_full, coef, parts, settled, ja, mu, thr, cfg, out, f):
    """The force check of ``switching.SmoothSwitch.consistent`` in its common case: is the
    mode consistent as it is, at ``(q, qd)`` (8,) each under ``tau_full`` = S tau (8,)?

    ``parts`` as for :func:`kkt_solve`, ``settled`` (int64 (n,)) each part's Zeno flag and
    ``settled[n]`` the mode's; ``thr`` the release threshold (``-settle_force`` in a settled
    mode, else ``-force_slack``); cfg (4,): sliding friction on, its mu, ``force_slack``,
    ``stick_vtol``. ``out`` (22,) receives :func:`contact_rhs`'s output, ``f`` (4, 2) the edge
    forces (``dynamics.edge_forces``).

    Returns 1 when the Python check would keep the mode unchanged: no normal force below
    ``thr`` (a settled tilted mode: its force not positive), no sticking contact loaded and
    outside the cone, every sliding contact moving faster than ``stick_vtol`` its way; else 0
    (a switch, or a sliding contact at rest whose stick test needs another solve: the caller
    runs the Python check). Raises numpy.linalg.LinAlgError for a singular matrix."""
    k = contact_rhs(q, qd, tau_full, coef, parts, ja, mu, out)
    e = ak.edge_positions(q, coef)
    edge_forces(parts, e, out[2 * NQ : 2 * NQ + k], mu, f)
    n = parts.shape[0]
    if n == 1 and parts[0, 0] == TILTED_CODE and settled[n] != 0:
        return 1 if not (f[parts[0, 1], 1] > 0) else 0
    worst = -1
    for i in range(n):  # the mode's edges in order, ties to the later one
        a, b = part_edges(parts, i)
        for kk in (a, b):
            if kk >= 0 and (worst < 0 or f[kk, 1] <= f[worst, 1]):
                worst = kk
    if not (f[worst, 1] >= thr):
        return 0
    if cfg[0] == 0.0:
        return 1
    for i in range(n):
        if parts[i, 0] == TILTED_CODE and settled[i] != 0:
            continue
        slip = parts[i, 3]
        if slip == 0:
            a, b = part_edges(parts, i)
            fx, fz = part_force(f, a, b)
            if fz > 0 and cfg[1] * fz - abs(fx) < -cfg[2]:
                return 0
        elif not (slip * slip_velocity(q, qd, coef, parts[i, 1]) > cfg[3]):
            return 0
    return 1


# ---------------------------------------------------------------------- locating an event
@_jit
def dense_state(tt, t_old, h, F, y_old, y):
    """DOP853's dense output at ``tt`` into ``y`` (16,), as ``integrator.Tableau.dense``'s:
    ``F`` (n, 16) its coefficients in evaluation order, on the step [t_old, t_old + h] from
    ``y_old``; the same operations in the same order."""
    x = (tt - t_old) / h
    m = y_old.shape[0]
    for j in range(m):
        y[j] = 0.0
    for i in range(F.shape[0]):
        w = x if i % 2 == 0 else 1 - x
        for j in range(m):
            y[j] = (y[j] + F[i, j]) * w
    for j in range(m):
        y[j] = y[j] + y_old[j]


@_jit
def _event_at(tt, i, need_forces, t_old, h, F, y_old, tau_full, coef, parts, ja, mu, touch,
              force, fric, fall_pts, cfg, d, y, out, f, raw):  # fmt: skip
    """Event function i (the kernel's order, offset ``d``) on the dense output at ``tt``."""
    dense_state(tt, t_old, h, F, y_old, y)
    if need_forces:
        k = contact_rhs(y[:NQ], y[NQ:], tau_full, coef, parts, ja, mu, out)
    else:  # (no forces read)
        k = n_rows(parts)
        for j in range(out.shape[0]):
            out[j] = 0.0
    event_raw(y[:NQ], y[NQ:], out[2 * NQ : 2 * NQ + k], coef, parts, mu, touch, force, fric,
              fall_pts, cfg, f, raw)  # fmt: skip
    return raw[i] + d[i]


@_jit
def locate_roots(events, t_old, t_new, h, F, y_old, tau_full, coef, parts, ja, mu, touch, force,
                 fric, fall_pts, cfg, d, xtol, rtol, roots):  # fmt: skip
    """The roots in [t_old, t_new] of the event functions ``events`` (int64, the kernel's
    order: :func:`event_raw` plus the offsets ``d``) on DOP853's dense output (``F``, ``h``,
    ``y_old`` as :func:`dense_state`), into ``roots``, by Brent's method as
    ``scipy.optimize.brentq`` runs it (its C loop, the same steps; at most 100 iterations).
    Touchdowns and falls are evaluated without the KKT solve (``EventSurfaces.value``).

    Returns 0, or 1 where scipy's ``brentq`` would not return a root (no sign change, a NaN,
    no convergence): the caller then runs it and gets its error."""
    m = y_old.shape[0]
    y = np.empty(m)
    out = np.empty(2 * NQ + 6)
    f = np.zeros((4, 2))
    ng = n_events(touch, force, fall_pts, fric, cfg)
    raw = np.empty(ng)
    n_plain_lo = touch.shape[0]  # touchdowns: [0, nt); falls: [nt + nf, nt + nf + nfall)
    fall_lo = touch.shape[0] + force.shape[0]
    fall_hi = fall_lo + fall_pts.shape[0] + 4
    for r in range(events.shape[0]):
        i = events[r]
        nf = not (i < n_plain_lo or (fall_lo <= i < fall_hi))
        args = (i, nf, t_old, h, F, y_old, tau_full, coef, parts, ja, mu, touch, force, fric,
                fall_pts, cfg, d, y, out, f, raw)  # fmt: skip
        xpre, xcur = t_old, t_new
        xblk = 0.0
        fblk = 0.0
        spre = 0.0
        scur = 0.0
        fpre = _event_at(xpre, *args)
        fcur = _event_at(xcur, *args)
        if not (np.isfinite(fpre) and np.isfinite(fcur)) or fpre * fcur > 0:
            return 1
        if fpre == 0:
            roots[r] = xpre
            continue
        if fcur == 0:
            roots[r] = xcur
            continue
        done = False
        for _ in range(100):
            if fpre != 0 and fcur != 0 and (np.signbit(fpre) != np.signbit(fcur)):
                xblk = xpre
                fblk = fpre
                spre = scur = xcur - xpre
            if abs(fblk) < abs(fcur):
                xpre = xcur
                xcur = xblk
                xblk = xpre
                fpre = fcur
                fcur = fblk
                fblk = fpre
            delta = (xtol + rtol * abs(xcur)) / 2
            sbis = (xblk - xcur) / 2
            if fcur == 0 or abs(sbis) < delta:
                done = True
                break
            if abs(spre) > delta and abs(fcur) < abs(fpre):
                if xpre == xblk:  # interpolate
                    stry = -fcur * (xcur - xpre) / (fcur - fpre)
                else:  # extrapolate
                    dpre = (fpre - fcur) / (xpre - xcur)
                    dblk = (fblk - fcur) / (xblk - xcur)
                    stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
                if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):  # good short step
                    spre = scur
                    scur = stry
                else:  # bisect
                    spre = sbis
                    scur = sbis
            else:  # bisect
                spre = sbis
                scur = sbis
            xpre = xcur
            fpre = fcur
            if abs(scur) > delta:
                xcur += scur
            else:
                xcur += delta if sbis > 0 else -delta
            fcur = _event_at(xcur, *args)
            if not np.isfinite(fcur):
                return 1
        if not done:
            return 1
        roots[r] = xcur
    return 0

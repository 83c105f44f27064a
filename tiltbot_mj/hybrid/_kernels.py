"""Compiled KKT system of the hybrid engine (numba): eq. (4) and the impact matrix, assembled
and solved in one call per integrator stage; the Runge-Kutta step of a contact mode; and a
whole control interval that no event interrupts, with the event functions of
``tiltbot_mj.hybrid.events`` (:func:`quiet_interval`, used by ``tiltbot_mj.hybrid.quiet``).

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
    m = ak.mass_matrix(q, coef)
    b = ak.bias(q, qd, coef)
    ej = ak.edge_jacobians(q, coef)
    eb = ak.edge_bias(q, qd, coef)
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
    m = 2 * NQ
    out = np.empty(2 * NQ + 6)
    f = np.zeros((4, 2))
    k = contact_rhs(y0[:NQ], y0[NQ:], tau_full, coef, parts, ja, mu, out)
    for j in range(m):
        K[0, j] = out[j]
    ng = touch.shape[0] + force.shape[0] + fall_pts.shape[0] + 4 + fric.shape[0]
    if cfg[CONE_ON] != 0.0:
        ng += 1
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

"""Compiled contact classification of :class:`tiltbot_mj.contact.ContactClassifier` (numba)."""

from __future__ import annotations

from tiltbot_mj._compile import CACHE_ERRORS, disable_cache  # noqa: F401 (callers retry after a cache error)
from tiltbot_mj._compile import jit as _jit


@_jit
def classify_code(geom, efc_address, efc_force, pos, xpos, xmat, site_xpos, cls, thr, tol):
    """``(state_ref * 4 + state_opp) * 2 + ground`` (states 0 none, 1 flat, 2 left, 3 right).

    The rules of :mod:`tiltbot_mj.contact.classifier`, for
    :meth:`~tiltbot_mj.contact.ContactClassifier.classify`. ``geom`` (ncon, 2), ``efc_address``
    (ncon,), ``pos`` (ncon, 3) of the contacts; ``efc_force``: contact i's normal force is
    ``efc_force[efc_address[i]]`` (0 where the address is negative); ``xpos`` (nbody, 3),
    ``xmat`` (nbody, 9), ``site_xpos`` (nsite, 3) world frame; ``cls`` int64 ``[floor, ref
    body, opp body, ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos, kind of each geom
    (0 ref foot, 1 opp foot, 2 link, -1 other)]``;
    ``thr`` the normal-force threshold, N; ``tol`` the sole tolerance, m.
    """
    floor = cls[0]
    ground = 0
    neg0 = False
    neg1 = False
    pos0 = False
    pos1 = False
    for i in range(geom.shape[0]):
        g0 = geom[i, 0]
        g1 = geom[i, 1]
        if g0 == floor:
            k = cls[7 + g1]
        elif g1 == floor:
            k = cls[7 + g0]
        else:
            continue
        a = efc_address[i]
        fn = efc_force[a] if a >= 0 else 0.0
        if k < 0 or fn <= thr:
            continue
        if k == 2:
            ground = 1
            continue
        body = cls[1 + k]
        dx = pos[i, 0] - xpos[body, 0]
        dy = pos[i, 1] - xpos[body, 1]
        dz = pos[i, 2] - xpos[body, 2]
        lz = xmat[body, 2] * dx + xmat[body, 5] * dy + xmat[body, 8] * dz
        if lz >= tol:
            ground = 1
            continue
        lx = xmat[body, 0] * dx + xmat[body, 3] * dy + xmat[body, 6] * dz
        if k == 0:
            if lx < 0:
                neg0 = True
            else:
                pos0 = True
        else:
            if lx < 0:
                neg1 = True
            else:
                pos1 = True
    code = 0
    for k in range(2):
        neg = neg0 if k == 0 else neg1
        pe = pos0 if k == 0 else pos1
        s = 0
        if neg and pe:
            s = 1
        elif neg or pe:
            x_neg = site_xpos[cls[3 + 2 * k], 0]
            x_pos = site_xpos[cls[4 + 2 * k], 0]
            if neg:
                s = 2 if x_neg < x_pos else 3
            else:
                s = 2 if x_pos < x_neg else 3
        code = code * 4 + s
    return code * 2 + ground

"""Readable Python reference of the contact rules that tiltbot_mj.contact compiles.

``ContactClassifier.classify`` decides by one numba kernel (tiltbot_mj/contact/_kernels.py);
:func:`classify` below writes the rules of tiltbot_mj.contact.classifier plainly, for any
friction cone, so that the tests can hold the kernel to them (tests/control/test_kernels.py).
"""

from __future__ import annotations

import mujoco
import numpy as np


def _foot_edge(classifier, data, k, i, pos):
    """ "top" for a contact on the foot's top face, else "neg" / "pos": the local -x / +x half
    of the sole contact ``i`` of foot ``k`` is on."""
    body = classifier.foot_bodies[k]
    d = pos[i] - data.xpos[body]
    R = data.xmat[body].reshape(3, 3)  # columns: the foot's local axes in the world
    if R[:, 2] @ d >= classifier.sole_tolerance:
        return "top"
    return "neg" if R[:, 0] @ d < 0 else "pos"


def _normal_forces(classifier, data):
    n = data.ncon
    if classifier.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
        adr = data.contact.efc_address[:n]
        return np.array([data.efc_force[a] if a >= 0 else 0.0 for a in adr])
    return classifier.normal_forces(data)


def classify(classifier, data):
    """The :class:`~tiltbot_mj.contact.ContactState` of ``data`` under ``classifier``'s ids and
    thresholds (the same object ``classifier.classify`` returns)."""
    con = data.contact
    fn = _normal_forces(classifier, data)
    ground = False
    halves = [set(), set()]  # per foot: the sole halves ("neg", "pos") with a loaded contact
    for i in range(data.ncon):
        g0, g1 = con.geom[i]
        if classifier.floor not in (g0, g1):
            continue
        other = g1 if g0 == classifier.floor else g0
        if fn[i] <= classifier.force_threshold:
            continue
        if other in classifier.link_geoms:
            ground = True
        elif other in classifier.foot_geoms:
            k = classifier.foot_geoms.index(other)
            side = _foot_edge(classifier, data, k, i, con.pos)
            if side == "top":
                ground = True  # the foot has turned over
            else:
                halves[k].add(side)
    states = []
    for k in (0, 1):
        if halves[k] == {"neg", "pos"}:
            states.append("flat")
        elif halves[k]:
            s_neg, s_pos = classifier.edge_sites[k]
            x_neg, x_pos = data.site_xpos[s_neg, 0], data.site_xpos[s_pos, 0]
            touch, free = (x_neg, x_pos) if halves[k] == {"neg"} else (x_pos, x_neg)
            states.append("left" if touch < free else "right")
        else:
            states.append("none")
    return classifier._states[(states[0], states[1], ground)]

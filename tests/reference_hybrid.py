"""Readable reference of the hybrid engine's compiled KKT system (tiltbot_mj.hybrid._kernels):
eq. (4) assembled row by row with numpy and solved with numpy.linalg.solve.

    [[M, -W], [J, 0]] [qdd; lam] = [S tau - bias; -Jdot qd]

J: per single-foot part of the mode (reference foot first in double support) its held edge's
rows (x and z; a sliding edge z only, with W's column ``(J_z - slip mu J_x)^T``, Coulomb), and a
flat foot's angle row; W = J^T otherwise.
"""

import numpy as np

from tiltbot_mj.hybrid.modes import FLAT, FLIGHT, parts_of

NQ = 8


def constraint_rows(am, mode, q, qd, mu, friction=True):
    """(J (k, 8), W (8, k), -Jdot qd (k,)) of ``mode`` with the analytic model ``am``."""
    EJ = am.edge_jacobians(q)  # (4, 2, 8)
    EB = am.edge_bias(q, qd)  # (4, 2)
    JA = am.foot_angle_jacobians()  # (2, 8)
    J, W, b = [], [], []
    for part in parts_of(mode):
        Jx, Jz = EJ[part.point]
        if part.slip:
            J.append(Jz)
            W.append(Jz - part.slip * mu * Jx if friction else Jz)
            b.append(-EB[part.point, 1])
        else:
            J += [Jx, Jz]
            W += [Jx, Jz]
            b += [-EB[part.point, 0], -EB[part.point, 1]]
        if part.kind == FLAT:
            J.append(JA[part.foot])
            W.append(JA[part.foot])
            b.append(0.0)
    return np.array(J).reshape(-1, NQ), np.array(W).reshape(-1, NQ).T, np.array(b)


def kkt_matrix(am, mode, q, mu, friction=True):
    """[[M, -W], [J, 0]], (8 + k, 8 + k)."""
    J, W, _ = constraint_rows(am, mode, q, np.zeros(NQ), mu, friction)
    k = J.shape[0]
    K = np.zeros((NQ + k, NQ + k))
    K[:NQ, :NQ] = am.mass_matrix(q)
    K[:NQ, NQ:] = -W
    K[NQ:, :NQ] = J
    return K


def solve(am, mode, q, qd, tau, mu):
    """(qdd (8,), multipliers of the mode's rows (k,)) under the joint torques ``tau`` (5,)."""
    rhs_q = -am.bias(q, qd)
    rhs_q[3:] += tau
    if mode.kind == FLIGHT:
        return np.linalg.solve(am.mass_matrix(q), rhs_q), np.zeros(0)
    _, _, b = constraint_rows(am, mode, q, qd, mu)
    x = np.linalg.solve(kkt_matrix(am, mode, q, mu), np.concatenate([rhs_q, b]))
    return x[:NQ], x[NQ:]

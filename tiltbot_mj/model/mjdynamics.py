"""Rigid-body terms of the tiltbot read from MuJoCo, with the ``AnalyticModel`` method names.

A cross-check, not the reference: :mod:`tiltbot_mj.hybrid` runs on the analytic model
(:mod:`tiltbot_mj.analytic`). This class gives the same quantities from MuJoCo's own
kinematics and composite-rigid-body algorithm on a scratch ``MjData`` (contacts disabled), so
that the hybrid simulator can be checked against an independent implementation of the flying
dynamics, eq. (1) of the paper.

Frames: world x (horizontal, the paper's xi) and z (up, the paper's eta); points are ``(x, z)``.
Generalized coordinates ``q = (xi, eta, alpha, beta1..beta5)``, shape ``(8,)``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tiltbot_mj.model.mjcf import EDGE_SITES, Params, check_model

_XZ = (0, 2)


class MujocoDynamics:
    """Mass matrix, bias forces and edge kinematics of the tiltbot from MuJoCo.

    Args:
      model: a compiled tiltbot model; a copy with contacts disabled is used.
    """

    def __init__(self, model: mujoco.MjModel):
        check_model(model)
        self.model = _copy_without_contacts(model)
        self.data = mujoco.MjData(self.model)
        self.params = Params.from_mjmodel(model)
        self._sites = [self.model.site(n).id for n in EDGE_SITES]
        self._site_body = [int(self.model.site_bodyid[s]) for s in self._sites]
        self._joints = [self.model.joint(f"beta{i}").id for i in range(1, 6)]
        self._key = None

    # --------------------------------------------------------------------------- state
    def _set(self, q, qd=None):
        q = np.asarray(q, float)
        qd = np.zeros(8) if qd is None else np.asarray(qd, float)
        key = (q.tobytes(), qd.tobytes())
        if key != self._key:
            self.data.qpos[:] = q
            self.data.qvel[:] = qd
            self.data.ctrl[:] = 0
            mujoco.mj_forward(self.model, self.data)
            self._key = key
        return self.data

    # --------------------------------------------------------------------------- dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """M(q), (8, 8)."""
        d = self._set(q)
        m = np.zeros((8, 8))
        mujoco.mj_fullM(self.model, d, m)
        return m

    def bias(self, q, qd) -> np.ndarray:
        """N(q, qd) + G(q) of eq. (1), (8,) (MuJoCo's ``qfrc_bias``)."""
        return self._set(q, qd).qfrc_bias.copy()

    def gravity(self, q) -> np.ndarray:
        """G(q), (8,)."""
        return self._set(q).qfrc_bias.copy()

    # --------------------------------------------------------------------------- kinematics
    def edge_positions(self, q) -> np.ndarray:
        """Sole edges (ref_neg, ref_pos, opp_neg, opp_pos), world (x, z), (4, 2)."""
        d = self._set(q)
        return d.site_xpos[self._sites][:, _XZ].copy()

    def edge_jacobians(self, q) -> np.ndarray:
        """d(edge x, z)/dq, (4, 2, 8)."""
        d = self._set(q)
        out = np.zeros((4, 2, 8))
        jp = np.zeros((3, 8))
        for k, s in enumerate(self._sites):
            mujoco.mj_jacSite(self.model, d, jp, None, s)
            out[k] = jp[_XZ, :]
        return out

    def edge_bias(self, q, qd) -> np.ndarray:
        """J_dot(q, qd) qd of each edge, world (x, z), (4, 2)."""
        d = self._set(q, qd)
        out = np.zeros((4, 2))
        jp = np.zeros((3, 8))
        for k, s in enumerate(self._sites):
            mujoco.mj_jacDot(self.model, d, jp, None, d.site_xpos[s], self._site_body[k])
            out[k] = (jp @ np.asarray(qd, float))[list(_XZ)]
        return out

    def foot_angles(self, q) -> np.ndarray:
        """(alpha, phi), phi = alpha + sum(beta) + pi, (2,)."""
        q = np.asarray(q, float)
        return np.array([q[2], q[2] + np.sum(q[3:8]) + np.pi])

    def foot_angle_jacobians(self) -> np.ndarray:
        """d(alpha, phi)/dq, (2, 8)."""
        j = np.zeros((2, 8))
        j[0, 2] = 1.0
        j[1, 2:] = 1.0
        return j

    def sole_centres(self, q) -> np.ndarray:
        """Sole centres of the reference and the opposite foot, world (x, z), (2, 2)."""
        e = self.edge_positions(q)
        return np.array([(e[0] + e[1]) / 2, (e[2] + e[3]) / 2])

    def joint_positions(self, q) -> np.ndarray:
        """Ankle A1, knee1, hip, knee2, ankle A2, world (x, z), (5, 2)."""
        d = self._set(q)
        return d.xanchor[self._joints][:, _XZ].copy()

    def com(self, q) -> np.ndarray:
        """Centre of mass of the robot, world (x, z), (2,)."""
        d = self._set(q)
        return d.subtree_com[1][list(_XZ)].copy()

    def kinetic_energy(self, q, qd) -> float:
        qd = np.asarray(qd, float)
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def potential_energy(self, q) -> float:
        d = self._set(q)
        return float(np.sum(self.model.body_mass * d.xipos[:, 2]) * self.params.gravity)


def _copy_without_contacts(model: mujoco.MjModel) -> mujoco.MjModel:
    m = copy_model(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


def copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """An independent copy of ``model`` (its options can be changed without side effects)."""
    import copy

    return copy.deepcopy(model)

"""The zero moment point (ZMP) of the stance foot, measured from MuJoCo's contact forces.

The ZMP is a world x coordinate on the ground (docs/conventions.md, "ZMP"): the point of the ground
line (world z = 0) about which the moment of the ground reaction on the stance foot vanishes.
For a flat foot it lies between the foot's edges; for a foot tilted about an edge it is that
edge's x. It is undefined in flight and in double support (both feet touch): there the
functions below return ``None``.

Planar moments are counter-clockwise positive in the x-z plane (x right, z up), i.e. about world
-y, the hinge axis of every joint. For a force ``F = (F_x, F_z)`` acting at ``r = (r_x, r_z)`` the
moment about a point ``P`` is ``(r_x - P_x) F_z - (r_z - P_z) F_x``.

Two independent computations are provided:

* :class:`ZmpMeter` / :func:`measured_zmp`: from ``cfrc_ext`` of the stance foot's body, filled
  by ``mj_rnePostConstraint``. ``cfrc_ext[b]`` is ``[torque(3), force(3)]``, world-aligned, with
  the torque taken about ``subtree_com[body_rootid[b]]``. Both feet have ``foot_ref`` as their
  root body, so for either foot the torque is about the whole robot's centre of mass ``c``.
  Moving it to the ground point ``P = (p, 0)`` and asking for a zero moment gives::

      tau_y(P) = tau_y + c_z F_x - (c_x - p) F_z = 0   =>   p = c_x - (tau_y + c_z F_x) / F_z

  (``tau_y`` about world +y; the CCW moment is ``-tau_y``).
* :func:`contact_cop`: the centre of pressure summed over the stance foot's floor contacts from
  ``mj_contactForce``; each contact's force is rotated from its contact frame to the world and
  the moments of all contacts about ``P`` are set to zero. It serves as the reference the
  ``cfrc_ext`` route is tested against.

Assumption (both routes): the ground is the plane z = 0 (docs/conventions.md) and the stance foot
receives no ``xfrc_applied``; ``cfrc_ext`` would include such a force, the contact sum would not.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tiltbot_mj.contact.classifier import ContactClassifier, ContactState
from tiltbot_mj.model.mjcf import check_model

FOOT_KEYS = ("ref", "opp")


def _check_data(model: mujoco.MjModel, data) -> None:
    if not isinstance(data, mujoco.MjData):
        raise TypeError(
            f"data must be a mujoco.MjData, got {type(data).__name__}; pass mujoco.MjData(model)"
        )
    if data.qpos.shape != (model.nq,):
        raise ValueError(
            f"data has nq = {data.qpos.shape[0]}, the model {model.nq}; "
            "build data with mujoco.MjData(model)"
        )


def _foot_index(foot) -> int:
    if foot in (0, "ref", "foot_ref"):
        return 0
    if foot in (1, "opp", "foot_opp"):
        return 1
    raise ValueError(f"foot must be 'ref' or 'opp', got {foot!r}")


class ZmpMeter:
    """Measured ZMP of the stance foot from ``cfrc_ext``; ids looked up once (use it in loops).

    Args:
      model: a compiled tiltbot model.
      classifier: the :class:`~tiltbot_mj.contact.ContactClassifier` used to find the stance
        foot when :meth:`measure` is not given a contact state (default: a new one).
      min_normal_force: below this vertical force (N) on the stance foot the ZMP is reported as
        undefined (``None``); default 1e-6 of the robot's weight.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        classifier: ContactClassifier | None = None,
        min_normal_force: float | None = None,
    ):
        check_model(model)
        self.model = model
        self.classifier = ContactClassifier(model) if classifier is None else classifier
        self.foot_bodies = (model.body("foot_ref").id, model.body("foot_opp").id)
        # The point cfrc_ext's torque is taken about: subtree COM of each foot's root body.
        self.root_bodies = tuple(int(model.body_rootid[b]) for b in self.foot_bodies)
        weight = float(np.sum(model.body_mass) * np.linalg.norm(model.opt.gravity))
        self.min_normal_force = (
            1e-6 * weight if min_normal_force is None else float(min_normal_force)
        )
        self._views = None  # (data, its cfrc_ext, its subtree_com)

    def foot_zmp(self, data: mujoco.MjData, foot: int) -> float | None:
        """ZMP (world x, m) of the contact wrench on foot ``foot`` (0 = ref, 1 = opp).

        Reads ``data.cfrc_ext``, which must be current (``mj_rnePostConstraint`` after the
        forces were computed). ``None`` if the foot's vertical force is below
        ``min_normal_force``.
        """
        views = self._views
        if views is None or views[0] is not data:  # MjData's arrays are fixed buffers
            views = self._views = (data, data.cfrc_ext, data.subtree_com)
        w = views[1][self.foot_bodies[foot]].tolist()
        f_x, f_z = w[3], w[5]
        if not f_z > self.min_normal_force:
            return None
        c = views[2][self.root_bodies[foot]].tolist()
        return c[0] - (w[1] + c[2] * f_x) / f_z

    def measure(self, data: mujoco.MjData, state: ContactState | None = None) -> float | None:
        """ZMP (world x, m) of the stance foot, ``None`` in flight or double support.

        Args:
          data: after ``mj_forward`` or ``mj_step`` followed by ``mj_rnePostConstraint`` (this
            method does not call it; :func:`measured_zmp` does).
          state: the contact state of ``data`` if already classified (saves a classification).
        """
        if state is None:
            state = self.classifier.classify(data)
        stance = state.stance
        if stance is None:
            return None
        return self.foot_zmp(data, 0 if stance == "ref" else 1)


def measured_zmp(model: mujoco.MjModel, data: mujoco.MjData) -> float | None:
    """Measured ZMP (world x, m) of the stance foot; ``None`` in flight or double support.

    Calls ``mj_rnePostConstraint(model, data)`` (it only writes ``cacc``, ``cfrc_ext``,
    ``cfrc_int``) and then reads ``cfrc_ext`` of the stance foot. ``data`` must hold the
    constraint forces of its current state (after ``mj_forward`` or ``mj_step``). In a loop build
    a :class:`ZmpMeter` once instead.
    """
    check_model(model)
    _check_data(model, data)
    mujoco.mj_rnePostConstraint(model, data)
    return ZmpMeter(model).measure(data)


def contact_cop(model: mujoco.MjModel, data: mujoco.MjData, foot) -> float | None:
    """Centre of pressure (world x, m) of one foot's floor contacts, from ``mj_contactForce``.

    For each active contact between the floor and the foot's geom, the 6D contact force is
    read in the contact frame and rotated to the world (the frame's rows are the normal, pointing
    from ``geom[0]`` to ``geom[1]``, and the two tangents); the force acts on ``geom[1]`` and
    opposite on ``geom[0]``. With the force ``f_i = (f_xi, f_zi)`` of contact i at
    ``r_i = (x_i, z_i)`` and its torque ``t_i`` (zero for condim 3), the moment about the ground
    point ``(p, 0)`` vanishes for::

        p = (sum_i x_i f_zi - z_i f_xi - t_yi) / sum_i f_zi

    Args:
      model, data: after ``mj_forward`` or ``mj_step`` (contacts and their forces current).
      foot: ``"ref"`` or ``"opp"``.

    Returns:
      ``p``, or ``None`` when the foot has no contact with a positive vertical force.
    """
    check_model(model)
    _check_data(model, data)
    k = _foot_index(foot)
    floor = model.geom("floor").id
    geom = model.geom(("foot_ref", "foot_opp")[k]).id
    f6 = np.zeros(6)
    sum_fz = 0.0
    sum_m = 0.0
    for i in range(data.ncon):
        con = data.contact[i]
        g0, g1 = int(con.geom[0]), int(con.geom[1])
        if {g0, g1} != {floor, geom} or con.efc_address < 0:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame = np.asarray(con.frame).reshape(3, 3)  # rows: normal, tangent1, tangent2
        sign = 1.0 if g1 == geom else -1.0
        force = sign * (frame.T @ f6[:3])
        torque = sign * (frame.T @ f6[3:])
        x, _, zc = con.pos
        sum_fz += force[2]
        sum_m += x * force[2] - zc * force[0] - torque[1]
    if not sum_fz > 0.0:
        return None
    return float(sum_m / sum_fz)


__all__ = ["ZmpMeter", "measured_zmp", "contact_cop", "FOOT_KEYS"]

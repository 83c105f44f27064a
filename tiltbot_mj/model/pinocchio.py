"""The MuJoCo model as a Pinocchio model: a second rigid-body library for the same robot.

Pinocchio (PyPI package ``pin``, extra ``bench``) is the reference that users compare rigid-body
dynamics against. :func:`from_mjmodel` builds its kinematic tree from a compiled
``mujoco.MjModel`` joint by joint, so that Pinocchio's ``crba`` (the mass matrix) and ``rnea``
with zero acceleration (N + G, the sign of MuJoCo's ``qfrc_bias``) describe the same robot as
``mj_fullM`` and :class:`tiltbot_mj.model.analytic.AnalyticModel`, with q (8,) = (xi, eta, alpha,
beta1..beta5) in MuJoCo's order. Used by ``tiltbot bench`` (the analytic model's cost beside
Pinocchio's) and by the tests (the analytic model's M and bias against Pinocchio's).

Assumptions (checked, else ``ValueError``): only slide and hinge joints, no armature (it would add
to MuJoCo's M but is not a body property in Pinocchio), and a tree in which each body's joints
come in the order of its degrees of freedom (the order MuJoCo compiles).
"""

from __future__ import annotations

import numpy as np

__all__ = ["from_mjmodel", "available"]


def available() -> bool:
    """True when Pinocchio (``pip install "tiltbot_mj[bench]"``, package ``pin``) imports."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return False
    return True


def _rotation(quat) -> np.ndarray:
    """(3, 3) rotation matrix of a MuJoCo quaternion (w, x, y, z)."""
    import mujoco

    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float))
    return mat.reshape(3, 3)


def from_mjmodel(model):
    """A ``pinocchio.Model`` of a compiled ``mujoco.MjModel`` (slide and hinge joints only).

    Each MuJoCo joint becomes a Pinocchio joint (prismatic or revolute about its axis, in the
    body frame) placed at its anchor; a body with several joints gets them chained at one frame
    with its inertia on the last one. Gravity is MuJoCo's ``opt.gravity``.

    Returns:
      ``(pin_model, pin_data)``; q and v of Pinocchio are MuJoCo's qpos and qvel (nq = nv).

    Raises:
      ImportError: Pinocchio is not installed (``pip install "tiltbot_mj[bench]"``).
      ValueError: a joint type other than slide or hinge, a body without a joint, or
        armature on a joint.
    """
    import mujoco
    import pinocchio as pin

    if np.any(model.dof_armature != 0):
        raise ValueError("armature is not modelled in Pinocchio's bodies; set it to 0")
    pm = pin.Model()
    pm.gravity = pin.Motion(np.asarray(model.opt.gravity, float), np.zeros(3))
    joint_of_body = {0: 0}  # MuJoCo body -> the Pinocchio joint its children hang on
    anchor_of_body = {0: np.zeros(3)}  # that joint's origin in the body's frame
    for b in range(1, model.nbody):
        parent = int(model.body_parentid[b])
        # the body's frame in the frame of its parent's last joint
        placement = pin.SE3(
            _rotation(model.body_quat[b]),
            np.asarray(model.body_pos[b], float) - anchor_of_body[parent],
        )
        if model.body_jntnum[b] == 0:
            raise ValueError(
                f"body {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)!r} has no joint; "
                "from_mjmodel converts trees in which every body has at least one"
            )
        jid, anchor = joint_of_body[parent], np.zeros(3)
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            axis = np.asarray(model.jnt_axis[j], float)
            pos = np.asarray(model.jnt_pos[j], float)
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                jm = pin.JointModelPrismaticUnaligned(axis)
            elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                jm = pin.JointModelRevoluteUnaligned(axis)
            else:
                raise ValueError(
                    f"joint {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)!r} is not a "
                    "slide or hinge joint; from_mjmodel converts only those"
                )
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
            jid = pm.addJoint(jid, jm, placement * pin.SE3(np.eye(3), pos - anchor), name)
            placement, anchor = pin.SE3.Identity(), pos
        inertia = pin.Inertia(
            float(model.body_mass[b]),
            np.asarray(model.body_ipos[b], float) - anchor,
            _rotation(model.body_iquat[b])
            @ np.diag(np.asarray(model.body_inertia[b], float))
            @ _rotation(model.body_iquat[b]).T,
        )
        pm.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        joint_of_body[b], anchor_of_body[b] = jid, anchor
    return pm, pm.createData()

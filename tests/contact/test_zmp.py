"""Measured ZMP (cfrc_ext route) against the centre of pressure summed from mj_contactForce."""

import mujoco
import numpy as np
import pytest

from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.contact.zmp import ZmpMeter, contact_cop, measured_zmp

PENETRATION = 2e-4  # m, enough for every corner contact of a placed foot to carry load


def place(model, data, foot, beta, tilt=0.0, edge="left", x=0.0):
    """Put ``foot`` ("ref"/"opp") on the ground: flat (tilt 0) or turned by ``tilt`` (rad, CCW)
    about its ``edge``; the touching point at world x = ``x``, ``PENETRATION`` below z = 0."""
    beta = np.asarray(beta, dtype=float)
    data.qpos[:] = 0.0
    data.qvel[:] = 0.0
    data.qpos[3:] = beta
    # foot angle: alpha (ref) or alpha + sum(beta) + pi (opp), CONVENTIONS.md
    data.qpos[2] = tilt if foot == "ref" else np.pi - beta.sum() + tilt
    mujoco.mj_kinematics(model, data)
    sites = [model.site(f"{foot}_edge_{s}").id for s in ("neg", "pos")]
    p = data.site_xpos[sites]
    if tilt == 0.0:
        target = model.site(f"{foot}_sole").id
        target = data.site_xpos[target]
    else:
        target = p[np.argmin(p[:, 0])] if edge == "left" else p[np.argmax(p[:, 0])]
    data.qpos[0] += x - target[0]
    data.qpos[1] -= target[2] + PENETRATION
    mujoco.mj_forward(model, data)


def set_joint_velocity(model, data, foot, beta_dot):
    """Joint velocities ``beta_dot`` (5,) with the base velocity that keeps ``foot``'s sole at
    rest (its sole centre's x, z velocity and its angle rate zero, from mj_jacSite)."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jacp = np.zeros((3, 8))
    jacr = np.zeros((3, 8))
    mujoco.mj_jacSite(model, data, jacp, jacr, model.site(f"{foot}_sole").id)
    J = np.vstack((jacp[0], jacp[2], -jacr[1]))  # CCW angle rate is about -y
    data.qvel[3:] = beta_dot
    data.qvel[:3] = np.linalg.solve(J[:, :3], -J[:, 3:] @ beta_dot)


def arch(a=0.3, b=0.6):
    """Joint angles of a symmetric arch: both feet flat on the ground (double support).
    Link angles a, b, pi - b, pi - a give a closed chain ending at the ankle's height."""
    return np.array([a, b - a, np.pi - 2 * b, b - a, a])


CASES = [
    ("ref", [0.1, -0.3, 0.4, -0.2, 0.1], 0.0, "left", 2),
    ("ref", [0.2, -0.4, 0.5, 0.1, -0.3], 0.06, "left", 3),
    ("ref", [-0.2, 0.3, -0.1, 0.2, 0.0], -0.05, "right", 1),
    ("opp", [0.2, -0.3, 0.1, 0.4, -0.1], 0.0, "left", 5),
    ("opp", [0.1, 0.3, -0.5, 0.2, 0.2], 0.05, "left", 6),
    ("opp", [-0.1, 0.2, 0.3, -0.4, 0.1], -0.07, "right", 4),
]


@pytest.mark.parametrize("foot,beta,tilt,edge,z", CASES)
def test_measured_zmp_equals_contact_centre_of_pressure(model, data, foot, beta, tilt, edge, z):
    rng = np.random.default_rng(z)
    place(model, data, foot, beta, tilt, edge, x=0.037)
    # torques and velocities give the contacts friction forces (the c_z F_x term matters)
    # joint torques near the static ones (qfrc_bias) plus noise: loaded contacts that slip
    data.ctrl[:] = data.qfrc_bias[3:] + rng.normal(scale=0.1, size=5)
    if tilt == 0.0:
        set_joint_velocity(model, data, foot, rng.normal(scale=0.3, size=5))
    mujoco.mj_forward(model, data)
    state = ContactClassifier(model).classify(data)
    assert state.z == z
    assert data.ncon >= 2
    p = measured_zmp(model, data)
    cop = contact_cop(model, data, foot)
    assert p is not None and cop is not None
    assert abs(p - cop) < 1e-6
    # the contact sum really has tangential forces, so the test sees the moment transfer
    fx = data.cfrc_ext[model.body(f"foot_{foot}").id][3]
    assert abs(fx) > 1e-3
    if tilt != 0.0:
        # tilted: the ZMP is the touching edge's x, up to the moment of the friction force at
        # the contact points, which sit up to PENETRATION below the ground line z = 0:
        # |dp| = |z_c F_x / F_z| <= PENETRATION * friction coefficient
        mu = model.geom_friction[model.geom(f"foot_{foot}").id, 0]
        assert abs(p - 0.037) <= PENETRATION * mu + 1e-6
    else:
        edges = data.site_xpos[[model.site(f"{foot}_edge_{s}").id for s in ("neg", "pos")], 0]
        assert edges.min() <= p <= edges.max()


def test_meter_class_matches_function_and_reuses_state(model, data):
    place(model, data, "opp", [0.2, -0.3, 0.1, 0.4, -0.1])
    data.ctrl[:] = [0.2, -0.1, 0.3, 0.0, 0.1]
    mujoco.mj_forward(model, data)
    p = measured_zmp(model, data)  # calls mj_rnePostConstraint
    meter = ZmpMeter(model)
    state = meter.classifier.classify(data)
    assert meter.measure(data, state) == p
    assert meter.measure(data) == p
    # one meter on another MjData (its arrays are bound anew), then the first again
    other = mujoco.MjData(model)
    place(model, other, "ref", [0.1, -0.2, 0.2, 0.3, 0.0])
    mujoco.mj_forward(model, other)
    p_other = measured_zmp(model, other)
    assert p_other is not None and p_other != p
    assert meter.measure(other) == p_other
    assert meter.measure(data) == p


def test_zmp_undefined_in_flight_and_double_support(model, data):
    data.qpos[:] = 0.0
    data.qpos[1] = 0.5
    mujoco.mj_forward(model, data)
    assert ContactClassifier(model).classify(data).z == 0
    assert measured_zmp(model, data) is None
    assert contact_cop(model, data, "ref") is None

    place(model, data, "ref", arch())
    state = ContactClassifier(model).classify(data)
    assert (state.ref, state.opp, state.z) == ("flat", "flat", None)
    assert measured_zmp(model, data) is None
    # each foot still has its own centre of pressure
    assert contact_cop(model, data, "ref") is not None
    assert contact_cop(model, data, "opp") is not None


def test_bad_input(model, data):
    with pytest.raises(TypeError):
        measured_zmp(model, "not data")
    with pytest.raises(ValueError):
        contact_cop(model, data, "left")

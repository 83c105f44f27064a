"""Contact modes from poses built from geometry (conventions' table of z)."""

import mujoco
import numpy as np
import pytest

from tiltbot_mj.contact.classifier import Z_FEET, ContactClassifier, classify, mode_from_feet

LF = 0.2
HF = 0.00706
PEN = 2e-4  # penetration that makes MuJoCo's soft contact carry load


def _place(model, data, beta, foot, angle, pivot, depth=PEN):
    """Set q so that ``foot`` ('ref'|'opp') has world angle ``angle`` with the given sole point
    ``pivot`` ('neg'|'pos'|'centre') ``depth`` below the ground at world x = 0."""
    q = np.zeros(8)
    q[3:] = beta
    if foot == "ref":
        q[2] = angle
    else:  # opposite foot angle = alpha + sum(beta) + pi
        q[2] = angle - np.sum(beta) - np.pi
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    site = {"neg": f"{foot}_edge_neg", "pos": f"{foot}_edge_pos", "centre": f"{foot}_sole"}[pivot]
    p = data.site(site).xpos.copy()
    data.qpos[0] -= p[0]
    data.qpos[1] -= p[2] + depth
    mujoco.mj_forward(model, data)
    return data


BETA_REF = np.array([0.1, -0.3, 0.4, 0.2, -0.1])  # opposite foot well clear of the ground
BETA_OPP = np.array([0.2, 0.3, -0.4, -0.2, 0.1])


@pytest.mark.parametrize("wrap", [0.0, 2 * np.pi, -2 * np.pi])
@pytest.mark.parametrize(
    "foot,angle,pivot,expect",
    [
        ("ref", 0.0, "centre", ("flat", "none", 2)),
        ("ref", 0.15, "neg", ("left", "none", 3)),  # alpha > 0: about the left edge
        ("ref", -0.15, "pos", ("right", "none", 1)),
        ("opp", 0.0, "centre", ("none", "flat", 5)),
        ("opp", 0.15, "neg", ("none", "left", 6)),
        ("opp", -0.15, "pos", ("none", "right", 4)),
    ],
)
def test_single_foot_modes(model, data, foot, angle, pivot, expect, wrap):
    beta = BETA_REF if foot == "ref" else BETA_OPP
    _place(model, data, beta, foot, angle, pivot)
    data.qpos[2] += wrap  # alpha wrapped by 2 pi: same pose, same mode
    mujoco.mj_forward(model, data)
    s = classify(model, data)
    assert (s.ref, s.opp, s.z) == expect
    assert not s.ground_contact
    assert s.stance == foot


def test_foot_turned_over_is_ground_contact(model, data):
    """A foot lying on its top face is not a foot state: it is the robot's body on the ground."""
    # reference foot upside down (angle pi) with the chain pointing up from it (beta1 = pi):
    # the top face presses PEN into the floor
    beta = np.array([np.pi, 0.1, -0.2, 0.1, 0.0])
    _place(model, data, beta, "ref", np.pi, "centre", depth=-HF + PEN)
    assert data.site("ref_sole").xpos[2] == pytest.approx(HF - PEN)
    s = classify(model, data)
    assert data.ncon > 0
    assert s.ground_contact and s.ref == "none"
    # lifted by 2 PEN it no longer touches at all
    _place(model, data, beta, "ref", np.pi, "centre", depth=-HF - PEN)
    assert not classify(model, data).ground_contact


def test_flight(model, data):
    _place(model, data, BETA_REF, "ref", 0.05, "centre", depth=-0.05)
    s = classify(model, data)
    assert (s.ref, s.opp, s.z, s.stance) == ("none", "none", 0, None)


def test_double_support_is_not_a_mode(model, data):
    # symmetric "A" pose: both feet flat on the ground
    a = 0.5
    beta = np.array([a, 0.0, np.pi - 2 * a, 0.0, a])
    _place(model, data, beta, "ref", 0.0, "centre")
    # lower the whole robot so the opposite foot penetrates slightly too
    mujoco.mj_kinematics(model, data)
    assert abs(data.site("opp_sole").xpos[2] - data.site("ref_sole").xpos[2]) < 1e-12
    s = classify(model, data)
    assert (s.ref, s.opp, s.z) == ("flat", "flat", None)
    assert mode_from_feet("flat", "flat") is None


def test_corner_contacts_per_edge_and_negligible_forces(model, data):
    _place(model, data, BETA_REF, "ref", 0.0, "centre")
    c = ContactClassifier(model)
    fn = c.normal_forces(data)
    assert data.ncon == 4 and np.all(fn > 0)  # two corners (+-y) on each edge
    # forces summed over the corners carry the whole weight in a static pose... roughly: the
    # solver's first step is not static, so check the per-edge grouping instead
    assert c.classify(data).ref == "flat"
    # a threshold above every contact's force: the contacts are negligible, the foot is free
    assert ContactClassifier(model, force_threshold=fn.max() * 1.01).classify(data).z == 0
    # a contact at zero penetration carries no force in MuJoCo and is ignored
    _place(model, data, BETA_REF, "ref", 0.0, "centre", depth=0.0)
    assert classify(model, data).z == 0


def test_link_on_floor_is_a_fall(model, data):
    """A link lying on the floor is reported as ground contact, apart from the foot states."""
    # reference foot flat, link1 leaning over past horizontal, links 2-3 lying on the floor,
    # link4 raised so that the opposite foot is in the air
    beta = np.array([np.pi / 2 + 0.04, -0.04, 0.0, -0.5, 0.0])
    _place(model, data, beta, "ref", 0.0, "centre")
    touching = {model.geom(g).name for pair in data.contact.geom[: data.ncon] for g in pair}
    assert "foot_opp" not in touching and {"link2", "link3"} <= touching
    s = classify(model, data)
    assert s.ground_contact and s.ref == "flat" and s.opp == "none"
    # the same pose with the chain raised clear of the floor: no ground contact
    _place(model, data, np.array([np.pi / 2 - 0.3, 0.3, 0.0, -0.5, 0.0]), "ref", 0.0, "centre")
    assert not classify(model, data).ground_contact


def test_z_table_round_trip():
    for z in range(7):
        assert mode_from_feet(*Z_FEET[z]) == z
    with pytest.raises(ValueError):
        mode_from_feet("tilted", "none")


def test_force_less_penetration_reads_as_a_tilt_about_the_loaded_edge(model, data):
    """The reading is by force (docs/validation.md, "Force-less penetration"): a flat foot 0.3 mm
    inside the floor whose one edge rises fast (2 rad/s about the sole centre) has that edge's
    contacts carry no force while the edge is still inside the floor; the classifier then reads
    the foot tilted about the other edge, as it reads a real tilt with that edge 2 mm up. At
    rest the same pose is flat."""
    clf = ContactClassifier(model)
    _place(model, data, BETA_REF, "ref", 0.0, "centre", depth=3e-4)
    assert clf.classify(data).ref == "flat"
    data.qvel[:] = 0.0
    data.qvel[2] = -2.0
    mujoco.mj_forward(model, data)
    v = np.zeros(6)
    rate = {}
    for e in ("neg", "pos"):
        mujoco.mj_objectVelocity(
            model, data, mujoco.mjtObj.mjOBJ_SITE, model.site(f"ref_edge_{e}").id, v, 0
        )
        rate[e] = v[5]  # world z velocity of the edge
    up, down = ("neg", "pos") if rate["neg"] > 0 else ("pos", "neg")
    assert rate[up] > 0.1 and rate[down] < -0.1  # 2 rad/s times half the 0.2 m sole
    assert data.site(f"ref_edge_{up}").xpos[2] < -2e-4  # still inside the floor
    f = clf.normal_forces(data)
    foot = model.body("foot_ref").id
    along = [
        (data.contact.pos[i] - data.xpos[foot]) @ data.xmat[foot].reshape(3, 3)[:, 0]
        for i in range(data.ncon)
    ]
    on_up = [i for i in range(data.ncon) if (along[i] < 0) == (up == "neg")]
    assert on_up and all(f[i] <= clf.force_threshold for i in on_up)
    assert all(f[i] > clf.force_threshold for i in range(data.ncon) if i not in on_up)
    x_down = data.site(f"ref_edge_{down}").xpos[0]
    x_up = data.site(f"ref_edge_{up}").xpos[0]
    tilted = "left" if x_down < x_up else "right"
    assert clf.classify(data).ref == tilted
    # the real tilt about the same edge: the other edge 2 mm clear of the floor
    angle = np.arcsin(2e-3 / LF) * (1 if up == "pos" else -1)
    _place(model, data, BETA_REF, "ref", angle, down)
    assert data.site(f"ref_edge_{up}").xpos[2] > 1.5e-3
    assert clf.classify(data).ref == tilted

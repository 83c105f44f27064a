"""dm_control tasks: dm_env conformance, and the Physics accessors against independent values."""

import math

import mujoco
import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

import tiltbot_mj  # noqa: F401  (selects the EGL backend before dm_control loads mujoco)
from tiltbot_mj.apps import env
from tiltbot_mj.contact.classifier import classify

L, LF, HF = 0.205, 0.2, 0.00706
M_LINK, M_FOOT = 0.107, 0.299

# ------------------------------------------------------------------ dm_env conformance

_SHORT = 0.05  # s: ten control steps per episode keeps the conformance tests fast


class _Conformance(test_utils.EnvironmentTestMixin):
    task = None

    def make_object_under_test(self):
        return env.load(self.task, task_kwargs={"time_limit": _SHORT, "random": 0})

    def make_action_sequence(self):
        # Long enough to pass the end of an episode twice (time limit or a fall).
        rng = np.random.default_rng(1)
        for _ in range(25):
            yield rng.uniform(-env.TORQUE_LIMIT, env.TORQUE_LIMIT, 5)


class StandConformance(_Conformance, absltest.TestCase):
    task = "stand"


class StepoverConformance(_Conformance, absltest.TestCase):
    task = "stepover"


class WalkConformance(_Conformance, absltest.TestCase):
    task = "walk"


# ------------------------------------------------------------------ helpers


def _rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _geometric_coms(q):
    """Body COMs (x, z) and masses from the geometry in CONVENTIONS.md, without MuJoCo."""
    xi, eta, alpha, *beta = q
    o = np.array([xi, eta])
    coms = [o + _rot(alpha) @ [0, HF / 2]]
    masses = [M_FOOT]
    p = o + _rot(alpha) @ [0, HF]
    theta = alpha
    for i in range(4):
        theta += beta[i]
        coms.append(p + _rot(theta) @ [0, L / 2])
        masses.append(M_LINK)
        p = p + _rot(theta) @ [0, L]
    coms.append(p + _rot(theta + beta[4]) @ [0, HF / 2])
    masses.append(M_FOOT)
    return np.array(coms), np.array(masses)


def _set(physics, q, ctrl=None):
    physics.data.qpos[:] = q
    physics.data.qvel[:] = 0
    physics.data.ctrl[:] = 0 if ctrl is None else ctrl
    physics.forward()


@pytest.fixture()
def physics():
    return env.Physics.from_xml_string(*env.get_model_and_assets())


# ------------------------------------------------------------------ accessors


def test_com_is_mass_weighted_sum_of_geometric_body_coms(physics):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi, 6)])
        _set(physics, q)
        coms, masses = _geometric_coms(q)
        np.testing.assert_allclose(physics.com(), masses @ coms / masses.sum(), atol=1e-12)


def test_foot_angle_is_alpha_and_opposite_foot_angle_matches_its_body_frame(physics):
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = np.concatenate([[0.0, 0.5], rng.uniform(-3, 3, 6)])
        _set(physics, q)
        assert physics.foot_angle("ref") == pytest.approx(env._wrap(q[2]), abs=1e-12)
        assert physics.foot_angle("ref") == pytest.approx(
            math.atan2(math.sin(physics.data.qpos[2]), math.cos(physics.data.qpos[2])), abs=1e-12
        )
        # Angle of the opposite foot's local x axis in the world x-z plane, read from MuJoCo.
        xmat = physics.named.data.xmat["foot_opp"].reshape(3, 3)
        phi = math.atan2(xmat[2, 0], xmat[0, 0])
        assert abs(env._wrap(physics.foot_angle("opp") - phi)) < 1e-9


def _standing_q(beta=(0, 0, 0, 0, 0), xi=0.0, sink=-env._INIT_ETA):
    return np.array([xi, -sink, 0.0, *beta])


@pytest.mark.parametrize(
    "name, q, z, feet",
    [
        ("flat on ref", _standing_q(), 2, ("flat", "none")),
        # alpha > 0 lowers the -x edge: tilted about the left edge, z = 3; the mirror is z = 1.
        (
            "left edge",
            np.array([0, 0.1 * math.sin(0.2) - 2e-5, 0.2, -0.2, 0, 0, 0, 0]),
            3,
            ("left", "none"),
        ),
        (
            "right edge",
            np.array([0, 0.1 * math.sin(0.2) - 2e-5, -0.2, 0.2, 0, 0, 0, 0]),
            1,
            ("right", "none"),
        ),
        # Upside down: alpha = pi hangs the chain below the reference foot, the opposite foot flat.
        (
            "flat on opp",
            np.array([0, 2 * HF + 4 * L - 2e-5, math.pi, 0, 0, 0, 0, 0]),
            5,
            ("none", "flat"),
        ),
        # An arch: up, across 2 l, down; both soles flat on the floor (double support).
        (
            "arch",
            np.array([0, -2e-5, 0, 0, -math.pi / 2, 0, -math.pi / 2, 0]),
            None,
            ("flat", "flat"),
        ),
    ],
)
def test_contact_mode_in_known_configurations(physics, name, q, z, feet):
    _set(physics, q)
    state = physics.contact_state()
    assert (state.z, state.ref, state.opp) == (z, *feet), name
    assert physics.contact_mode() == z
    assert physics.contact_mode() == classify(physics.model.ptr, physics.data.ptr).z
    assert not physics.fallen()


# The conventions' table of modes, by the two foot states (both feet touching: no z).
_Z_OF_FEET = {
    ("none", "none"): 0,
    ("right", "none"): 1,
    ("flat", "none"): 2,
    ("left", "none"): 3,
    ("none", "right"): 4,
    ("none", "flat"): 5,
    ("none", "left"): 6,
}
_NEAR_EDGE = 2e-3  # m: a contact point this close (x-z) to a sole edge site is on that edge


def _foot_state_from_edges_and_forces(m, d, foot):
    """A foot's state from the normal forces its sole edges bear (``mj_contactForce`` of each
    floor contact, given to the edge site it lies at) and the edges' world x; ``None`` where an
    edge's force is too near the classifier's threshold (1e-3 of the weight) to tell."""
    floor = m.geom("floor").id
    body = m.body(f"foot_{foot}").id
    sites = [d.site(f"{foot}_edge_{s}").xpos[[0, 2]].copy() for s in ("neg", "pos")]
    force = [0.0, 0.0]
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        pair = {int(c.geom1), int(c.geom2)}
        if floor not in pair or not any(m.geom_bodyid[g] == body for g in pair - {floor}):
            continue
        for k in (0, 1):
            if np.linalg.norm(c.pos[[0, 2]] - sites[k]) < _NEAR_EDGE:
                mujoco.mj_contactForce(m, d, i, f6)
                force[k] += f6[0]
    threshold = 1e-3 * float(np.sum(m.body_mass)) * 9.81
    if any(0.5 * threshold < f < 2 * threshold for f in force):
        return None
    loaded = [f >= 2 * threshold for f in force]
    for k in (0, 1):
        if loaded[k]:
            assert sites[k][1] < 1e-4, (foot, k, sites[k])  # a loaded edge is on the floor
    if all(loaded):
        return "flat"
    if not any(loaded):
        return "none"
    k = loaded.index(True)
    return "left" if sites[k][0] < sites[1 - k][0] else "right"


@pytest.mark.parametrize("ankle", [0.0, 1.5, -2.0])
def test_contact_mode_agrees_with_edge_forces_along_an_episode(ankle):
    """``contact_mode()`` against the mode read from the forces on each sole edge and the
    edges' positions (not through the classifier), wherever the forces are clear of the
    threshold. No torque: the walk's start stands flat until it falls; a constant ankle torque
    tips the stand onto one edge (z = 1 or 3) and throws it into flight (z = 0)."""
    task = "walk" if ankle == 0.0 else "stand"
    e = env.load(task, task_kwargs={"time_limit": 1.0, "random": 2})
    e.reset()
    seen, compared, rows = set(), 0, 0
    ts = None
    while ts is None or not ts.last():
        ts = e.step(np.array([ankle, 0, 0, 0, 0]))
        p = e.physics
        z = p.contact_mode()
        rows += 1
        assert ts.observation["contact_mode"].sum() == 1
        assert ts.observation["contact_mode"][7 if z is None else z] == 1
        m, d = p.model.ptr, p.data.ptr
        feet = tuple(_foot_state_from_edges_and_forces(m, d, f) for f in ("ref", "opp"))
        if None in feet:
            continue
        compared += 1
        assert z == _Z_OF_FEET.get(feet), (p.data.time, feet, z)
        seen.add(z)
    assert compared >= 0.9 * rows, (compared, rows)
    want = {0.0: {2}, 1.5: {1, 0}, -2.0: {3, 0}}[ankle]
    assert want <= seen, seen


def test_support_and_security_bounds_of_a_flat_foot(physics):
    _set(physics, _standing_q(xi=0.3))
    np.testing.assert_allclose(physics.support(), [0.3 - LF / 2, 0.3 + LF / 2], atol=1e-12)
    np.testing.assert_allclose(
        physics.security_bounds(0.02), [0.3 - LF / 2 + 0.02, 0.3 + LF / 2 - 0.02], atol=1e-12
    )
    with pytest.raises(ValueError, match="margin"):
        physics.security_bounds(0.2)
    _set(physics, np.array([0, 0.5, 0, 0, 0, 0, 0, 0]))  # in the air
    assert physics.support() is None and physics.zmp() is None


def test_zmp_is_under_the_com_in_static_balance(physics):
    """Joint torques = gravity torques at rest: static balance, so the ZMP lies under the COM."""
    beta = np.array([0.15, -0.2, 0.1, 0.05, -0.1])
    q = _standing_q(beta)
    _set(physics, q)
    tau = physics.data.qfrc_bias[3:8].copy()  # at qvel = 0 this is the gravity torque G
    _set(physics, q, tau)
    coms, masses = _geometric_coms(q)
    com_x = (masses @ coms / masses.sum())[0]
    assert abs(com_x) > 0.02  # the test means something only if the COM is off the centre
    # 0.5 mm: the soft contact lets the resting foot accelerate slightly (alpha_ddot ~ 0.5).
    assert physics.zmp() == pytest.approx(com_x, abs=5e-4)
    assert physics.center_of_pressure() == pytest.approx(com_x, abs=5e-4)


def test_measured_zmp_equals_the_centre_of_pressure_along_an_episode():
    """cfrc_ext route (zmp) against the sum over contact normal forces (center_of_pressure)."""
    e = env.load("stand", task_kwargs={"time_limit": 1.0, "random": 3})
    e.reset()
    rng = np.random.default_rng(0)
    compared = 0
    ts = None
    while ts is None or not ts.last():
        ts = e.step(rng.uniform(-0.3, 0.3, 5))
        zmp, cop = e.physics.zmp(), e.physics.center_of_pressure()
        assert (zmp is None) == (cop is None)
        if zmp is not None:
            assert zmp == pytest.approx(cop, abs=3e-4)  # moments of the sub-mm penetration
            compared += 1
    assert compared > 10


def test_accessors_follow_a_direct_write_of_the_state_and_return_copies(physics):
    """Each derived quantity is read once per forward pass: a write to qpos starts a new pass,
    and mutating what an accessor returned changes nothing."""
    d = physics.data
    getters = {
        "edges": lambda: physics.edges(),
        "com": lambda: physics.com(),
        "com_velocity": lambda: physics.com_velocity(),
        "sole_opp": lambda: physics.sole_centre("opp"),
    }
    before = {k: g() for k, g in getters.items()}
    for v in before.values():
        v += 1.0  # the caller's copy only
    d.qpos[3:8] += 0.1
    d.qvel[3] = 0.5
    after = {k: g() for k, g in getters.items()}
    fresh = mujoco.MjData(physics.model.ptr)
    fresh.qpos[:], fresh.qvel[:], fresh.ctrl[:] = d.qpos, d.qvel, d.ctrl
    mujoco.mj_forward(physics.model.ptr, fresh)
    mujoco.mj_subtreeVel(physics.model.ptr, fresh)
    sites = [physics.model.ptr.site(n).id for n in env.EDGE_SITES]
    root = physics.model.ptr.body("foot_ref").id
    np.testing.assert_array_equal(after["edges"], fresh.site_xpos[sites][:, [0, 2]])
    np.testing.assert_array_equal(after["com"], fresh.subtree_com[root][[0, 2]])
    np.testing.assert_array_equal(after["com_velocity"], fresh.subtree_linvel[root][[0, 2]])
    opp = physics.model.ptr.body("foot_opp").id
    np.testing.assert_array_equal(after["sole_opp"], fresh.xpos[opp][[0, 2]])
    expected = {k: v.copy() for k, v in after.items()}
    for v in after.values():
        v += 1.0  # the caller's copies, from the same forward pass as the next reads
    for k, g in getters.items():
        np.testing.assert_array_equal(g(), expected[k], err_msg=k)


def test_actions_are_bounded_and_checked():
    e = env.load("stand", task_kwargs={"time_limit": 0.1, "torque_limit": 2.0, "random": 0})
    spec = e.action_spec()
    np.testing.assert_array_equal(spec.minimum, -2.0)
    np.testing.assert_array_equal(spec.maximum, 2.0)
    e.reset()
    e.step(np.array([5.0, -5.0, 1.0, 0.0, -1.0]))
    np.testing.assert_array_equal(e.physics.data.ctrl, [2.0, -2.0, 1.0, 0.0, -1.0])
    with pytest.raises(ValueError, match="shape"):
        e.step(np.zeros(4))
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="finite"):
            e.step(np.array([0, 0, bad, 0, 0]))
    e.step(np.array([1e200, -1e200, 0.0, 0.0, 0.0]))  # finite, though its square overflows
    np.testing.assert_array_equal(e.physics.data.ctrl, [2.0, -2.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown task"):
        env.load("run")
    with pytest.raises(ValueError, match="torque_limit"):
        env.load("walk", task_kwargs={"torque_limit": -1})


def test_zero_torque_collapses_and_ends_the_episode_with_zero_reward():
    """An unactuated inverted chain cannot stand: it must fall before the time limit."""
    e = env.load("stand", task_kwargs={"time_limit": 3.0, "random": 0})
    ts = e.reset()
    n = 0
    while not ts.last():
        ts = e.step(np.zeros(5))
        n += 1
        assert 0.0 <= ts.reward <= 1.0
    assert e.physics.fallen()
    assert ts.discount == 0.0 and ts.reward == 0.0
    assert n * env.CONTROL_TIMESTEP < 3.0


def test_stand_reward_is_one_when_standing_straight_with_the_zmp_inside():
    e = env.load("stand", task_kwargs={"time_limit": 1.0, "random": 0, "init_noise": 0.0})
    e.reset()
    p = e.physics
    assert p.com()[1] > env._STAND_HEIGHT
    b = p.security_bounds()
    assert b[0] <= p.zmp() <= b[1]
    assert e.task.get_reward(p) == pytest.approx(1.0)


def test_a_second_reset_to_the_same_state_measures_the_zmp_again():
    """A reset zeroes cfrc_ext; the accessors must not reuse the previous forward pass."""
    e = env.load("stand", task_kwargs={"time_limit": 0.1, "random": 0, "init_noise": 0.0})
    a = e.reset().observation
    b = e.reset().observation
    assert a["zmp"][1] == 1.0  # standing flat: the ZMP is defined
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("sigmoid", ["gaussian", "linear"])
def test_the_scalar_tolerance_is_dm_controls(sigmoid):
    """The tasks' rewards use a scalar twin of ``dm_control.utils.rewards.tolerance``: the same
    numbers, inside, outside and at the margins, for finite and infinite bounds."""
    from dm_control.utils import rewards

    from tiltbot_mj.apps.env import _tolerance

    xs = np.concatenate([np.linspace(-3.0, 3.0, 241), [-1e9, 1e9, 0.5, 1.0, 1.5, np.nan]])
    for bounds in [(0.5, 1.0), (0.5, np.inf), (-np.inf, 0.5), (0.7, 0.7)]:
        for margin in (0.05, 0.4, 2.0):
            for vam in (0.1, 0.5, 0.0 if sigmoid == "linear" else 0.9):
                for x in xs:
                    want = rewards.tolerance(
                        x, bounds=bounds, margin=margin, sigmoid=sigmoid, value_at_margin=vam
                    )
                    got = _tolerance(float(x), bounds, margin, sigmoid=sigmoid, value_at_margin=vam)
                    assert got == pytest.approx(want, rel=1e-14, abs=1e-300, nan_ok=True), (
                        x,
                        bounds,
                        margin,
                        vam,
                    )

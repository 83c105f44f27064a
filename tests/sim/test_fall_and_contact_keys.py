"""One fall definition in both engines (the drawn discs and capsules, ``FallGeometry``) and the
contact settings as scenario keys (``sim.contact_timeconst``, ``sim.contact_dampratio``,
``sim.mu``).

Oracles: MuJoCo's own geom placement (``geom_xpos``/``geom_xmat``) for the fall points, MuJoCo's
own mixing of two geoms' contact parameters (``data.contact``), and free fall
``t = sqrt(2 c / g)`` for the time a knee held above the floor reaches it.
"""

import math

import mujoco
import numpy as np
import pytest
from cli_helpers import run_cli, snapshot

from tiltbot_mj import hybrid
from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.model import FALL_GEOMS, FallGeometry, paths, set_contact
from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.sim import rollout, scenario

# A pose found by a random search in which the first knee's disc is the robot's lowest point by
# more than 10 cm (the test checks this itself): (alpha, beta1..beta5), rad.
KNEEL = [-1.686, -1.459, -2.201, -1.865, -0.26, 0.265]


def test_fall_geometry_is_the_models_geoms(model):
    assert FallGeometry.from_mjmodel(model) == FallGeometry()
    for name in FALL_GEOMS:  # hidden collision geoms that collide with the floor only
        g = model.geom(name)
        assert g.contype[0] == 0 and g.conaffinity[0] == 1 and g.group[0] == 3


def test_clearances_match_mujocos_geoms(model):
    """Each point's height minus radius, from the analytic joint heights, equals the lowest
    point of MuJoCo's placed geom (a sphere's centre, a capsule's lower end) minus its
    radius, at random poses."""
    am = AnalyticModel.from_mjmodel(model)
    d = mujoco.MjData(model)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = np.r_[rng.normal(0, 0.1, 2), rng.uniform(-3, 3, 6)]
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        want = []
        for name in FALL_GEOMS:
            g = model.geom(name).id
            r = float(model.geom_size[g, 0])
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                want.append(d.geom_xpos[g, 2] - r)
            else:
                axis_z = d.geom_xmat[g].reshape(3, 3)[2, 2]
                half = float(model.geom_size[g, 1])
                want.append(d.geom_xpos[g, 2] - half * abs(axis_z) - r)
        got = am.fall.clearances(am.joint_positions(q)[:, 1], am.params.link_length)
        # a capsule's lowest point is one of the two points FallGeometry keeps for it; the
        # geoms and the points differ only in how the joints' points are shared
        assert min(got) == pytest.approx(min(want), abs=1e-12)


def test_check_model_names_a_missing_fall_geom():
    xml = paths.default_model_path().read_text()
    xml = xml.replace('<geom name="joint3" class="disc"/>', "")
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(ValueError, match="missing geoms joint3"):
        AnalyticModel.from_mjmodel(m)


def _kneel_scenario(model, clearance: float) -> scenario.Scenario:
    """The robot held in KNEEL, at rest, with the knee disc ``clearance`` above the floor."""
    am = AnalyticModel.from_mjmodel(model)
    q = np.r_[0.0, 0.0, KNEEL]
    cl = am.fall.clearances(am.joint_positions(q)[:, 1], am.params.link_length)
    edges = am.edge_positions(q)[:, 1]
    assert int(np.argmin(cl)) == 1  # the first knee's disc ...
    assert min(np.delete(cl, 1).min(), edges.min()) - cl[1] > 0.1  # ... by far the lowest
    q[1] = clearance - cl[1]
    return scenario.from_dict(
        {
            "name": "kneel",
            "sim": {"duration": 0.15},
            "initial": {"q0": q.tolist(), "place": "as_given"},
            "control": {"correction": False},
            "trajectory": {"offset": KNEEL[1:]},
        }
    )


@pytest.mark.parametrize("engine", ["mujoco", "hybrid"])
def test_a_knee_on_the_floor_is_a_fall_at_the_free_fall_time(model, engine):
    """Held rigid and dropped from rest, the robot falls freely: its knee disc reaches the
    floor at sqrt(2 c / g); both engines call that the fall (MuJoCo at its first control
    row with the contact, so within 2 ms after)."""
    c = 0.02
    log = rollout.run(model, _kneel_scenario(model, c), engine=engine)
    t_free = math.sqrt(2 * c / 9.81)
    assert log.fell
    assert t_free - 1e-6 <= log.fall_time <= t_free + (2.5e-3 if engine == "mujoco" else 1e-4)
    assert not np.any(np.asarray(log.z[:-1]) != 0)  # no foot touched before


def test_mujoco_reads_the_knee_contact_as_ground_contact(model):
    sc = _kneel_scenario(model, -0.001)  # the disc 1 mm into the floor
    m, _, _ = rollout.prepare_model(model, sc)
    d = mujoco.MjData(m)
    d.qpos[:] = sc.initial.q0
    mujoco.mj_forward(m, d)
    names = {m.geom(int(g)).name for c in d.contact[: d.ncon] for g in c.geom}
    assert names == {"floor", "joint2"}
    assert ContactClassifier(m, force_threshold=0.0).classify(d).ground_contact


# ----------------------------------------------------------------------------- contact keys


def test_contact_keys_reach_mujocos_contacts_and_the_hybrid_mu(model):
    """The keys set every geom; MuJoCo's own mixing of the floor's and the sole's values then
    gives the contact exactly them, and the hybrid engine reads the same mu."""
    sc = scenario.load(
        "stand", ["sim.contact_timeconst=0.006", "sim.contact_dampratio=1.5", "sim.mu=0.8"]
    )
    m, _, _ = rollout.prepare_model(model, sc)
    assert model.geom_solref[0, 0] != 0.006  # the given model is not changed
    d = mujoco.MjData(m)
    q0, qd0 = rollout.initial_state(m, sc)
    d.qpos[:], d.qvel[:] = q0, qd0
    d.qpos[1] -= 1e-4  # pressed into the floor, so that the soles touch
    mujoco.mj_forward(m, d)
    assert d.ncon >= 4
    for c in d.contact[: d.ncon]:
        assert tuple(c.solref) == pytest.approx((0.006, 1.5))
        assert c.friction[0] == pytest.approx(0.8)
    assert hybrid.friction_of(m) == pytest.approx(0.8)


def test_contact_timeconst_changes_a_standing_foots_penetration(model):
    """A softer contact (a longer time constant) lets the standing robot sink deeper: the
    stiffness of MuJoCo's reference acceleration goes as 1 / timeconst^2, so 8 ms against
    2 ms sinks it several times deeper."""
    sink = {}
    for tc in (0.002, 0.008):
        sc = scenario.load("stand", [f"sim.contact_timeconst={tc}", "sim.duration=0.5"])
        log = rollout.run(model, sc)
        sink[tc] = -float(np.mean(log.q[-100:, 1]))  # eta: the sole centre's height
    assert sink[0.002] > 0 and sink[0.008] > 4 * sink[0.002]


def test_set_contact_refuses_a_time_constant_below_two_steps(model):
    with pytest.raises(ValueError, match="below two physics steps"):
        set_contact(model, timestep=0.001, timeconst=0.0015)
    set_contact(model, timestep=0.0005, timeconst=0.001)  # two steps of 0.5 ms: allowed


@pytest.mark.parametrize(
    "assignment, words",
    [
        ("sim.contact_timeconst=0.0015", "below two physics steps"),
        ("sim.mu=-1", "sim.mu"),
        ("sim.contact_dampratio=0", "sim.contact_dampratio"),
    ],
)
def test_bad_contact_keys_exit_2_and_write_nothing(tmp_path, capsys, assignment, words):
    out = tmp_path / "out"
    rc, stdout, err = run_cli(["run", "stand", "--set", assignment, "--out", out], capsys)
    assert rc == 2 and stdout == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], err
    assert snapshot(out) is None

"""Scenario schema: TOML files, --set overrides, checks, initial placement, seeded noise."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tiltbot_mj.sim import plots, rollout, scenario

SHIPPED = ("stand", "drop_flat", "drop_edge", "flight", "tilt_push", "stepover", "walk")


def test_shipped_scenarios_load_with_one_line_description():
    names = {p.stem for p in scenario.available()}
    assert set(SHIPPED) <= names
    for name in names:
        sc = scenario.load(name)
        assert sc.name == name
        assert sc.description and "\n" not in sc.description
        # The trajectory object is a real CosineTrajectory evaluated at t = 0.
        beta, _, _ = sc.trajectory_obj()(0.0)
        assert beta.shape == (5,)


def test_overrides_are_typed():
    sc = scenario.load(
        "stand",
        [
            "control.kp=500",
            "control.correction=false",
            "trajectory.amplitude=[0.1, 0, 0, 0, 0.2]",
            "control.variant=ankle",
            'control.variant="all"',
            "sim.duration=1",
        ],
    )
    assert sc.control.kp == 500.0 and isinstance(sc.control.kp, float)
    assert sc.control.correction is False
    assert sc.trajectory.amplitude == [0.1, 0.0, 0.0, 0.0, 0.2]
    assert sc.control.variant == "all"  # the last assignment wins
    assert sc.sim.duration == 1.0
    # (5, K) harmonics and scalar frequency are accepted and reach the trajectory.
    sc = scenario.load(
        "stand",
        [
            "trajectory.amplitude=[[0.1,0.05],[0,0],[0,0],[0,0],[0,0]]",
            "trajectory.frequency=[[0.5,1.0],[0.5,1.0],[0.5,1.0],[0.5,1.0],[0.5,1.0]]",
            "trajectory.offset=[0,0,0,0,0]",
        ],
    )
    beta, _, _ = sc.trajectory_obj()(0.0)
    assert beta[0] == pytest.approx(0.15)


def test_indexed_overrides_replace_one_element():
    base = scenario.load("stepover")
    sc = scenario.load("stepover", ["trajectory.durations[7]=0.08", "trajectory.poses[2][0]=0.1"])
    want = list(base.trajectory.durations)
    want[7] = 0.08
    assert sc.trajectory.durations == want
    assert sc.trajectory.poses[2] == [0.1, *base.trajectory.poses[2][1:]]
    assert sc.trajectory.poses[3] == base.trajectory.poses[3]


def test_keys_of_the_other_trajectory_form_are_refused_not_ignored():
    # the walk is a key-pose trajectory: a cosine key would change nothing
    for key in ("trajectory.frequency=0.4", "trajectory.amplitude=[0.1, 0, 0, 0, 0]"):
        with pytest.raises(ValueError, match="has no effect on a key-pose trajectory"):
            scenario.load("walk", [key])
    assert scenario.load("walk", ["trajectory.time_scale=1.1"]).trajectory.time_scale == 1.1


BAD = [
    ("nosuch=1", "unknown --set key"),
    ("control.nosuch=1", "unknown --set key"),
    ("control=1", "names a section"),
    ("control.kp=abc", "control.kp must be a number"),
    ("control.kp=true", "control.kp must be a number"),
    ("control.kp=nan", "control.kp must be finite"),
    ("control.kp=inf", "control.kp must be finite"),
    ("control.kp=-1", "control.kp must be positive"),
    ("sim.duration=0", "sim.duration must be positive"),
    ("sim.duration=-2.5", "sim.duration must be positive"),
    ("sim.timestep=0", "sim.timestep must be positive"),
    ("sim.timestep=-0.001", "sim.timestep must be positive"),
    ("sim.control_dt=0.002", "exceeds 1 ms"),
    ("control.correction=1", "control.correction must be true or false"),
    ("control.variant=hip", "control.variant must be one of"),
    ("initial.q0=[0, 0, 0]", "initial.q0 must be (8,) numbers"),
    ("initial.q0=[0, 0, 0, 0, 0, 0, 0, nan]", "initial.q0 must be finite"),
    ("trajectory.amplitude=[1, 2]", "trajectory.amplitude must be"),
    ("initial.noise=-0.1", "initial.noise must not be negative"),
    ("initial.place=floating", "initial.place must be one of"),
    ("control.kp", "is not KEY=VALUE"),
    ("control.kp[1]=3", "holds no list of that depth"),
    ("trajectory.amplitude[9]=0.1", "index 9 is out of range"),
    ("trajectory.time_scale=2", "applies only to a key-pose trajectory"),
]


@pytest.mark.parametrize("assignment,words", BAD)
def test_bad_overrides_rejected_with_one_line(assignment, words):
    with pytest.raises(ValueError) as exc:
        scenario.load("stand", [assignment])
    msg = str(exc.value)
    assert words in msg
    assert "\n" not in msg


def test_control_dt_must_be_multiple_of_timestep():
    sc = scenario.load("stand", ["sim.timestep=0.0005", "sim.control_dt=0.001"])
    assert scenario.resolve_timing(sc, 0.001) == (0.0005, 0.001, 2)
    with pytest.raises(ValueError, match="not a multiple"):
        scenario.load("stand", ["sim.timestep=0.0004", "sim.control_dt=0.001"])
    # Default timestep comes from the model; a model step above 1 ms cannot be the log step.
    sc = scenario.load("stand")
    assert scenario.resolve_timing(sc, 0.001) == (0.001, 0.001, 1)
    with pytest.raises(ValueError, match="exceeds 1 ms"):
        scenario.resolve_timing(scenario.load("stand", ["sim.timestep=0.002"]), 0.001)


def test_unknown_scenario_and_malformed_toml(tmp_path):
    with pytest.raises(ValueError, match="unknown scenario 'nosuch'; choose one of"):
        scenario.load("nosuch")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[sim\nduration = 1\n')
    with pytest.raises(ValueError, match="not valid TOML") as exc:
        scenario.load(str(bad))
    assert "\n" not in str(exc.value)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[sim]\nlength = 1\n")
    with pytest.raises(ValueError, match="unknown key sim.length"):
        scenario.load(str(unknown))
    with pytest.raises(ValueError, match="does not exist"):
        scenario.load(str(tmp_path / "missing.toml"))


_FLOAT_KEYS = [
    "sim.duration",
    "sim.timestep",
    "control.kp",
    "control.kd",
    "control.margin",
    "initial.clearance",
    "control.torque_limit",
]


@settings(max_examples=60, deadline=None)
@given(
    key=st.sampled_from(_FLOAT_KEYS),
    value=st.one_of(
        st.just("nan"),
        st.just("inf"),
        st.just("-inf"),
        st.floats(max_value=-1e-9, allow_nan=False, allow_infinity=False).map(repr),
        st.text(alphabet="abcxyz", min_size=1, max_size=5),
        st.just("[1, 2]"),
        st.just("true"),
    ),
)
def test_random_bad_values_rejected(key, value):
    """Property: a NaN, infinite, negative, non-numeric or array value for a number key is
    rejected with a one-line message naming the key (kd and margin may be zero, not negative)."""
    with pytest.raises(ValueError) as exc:
        scenario.load("stand", [f"{key}={value}"])
    msg = str(exc.value)
    assert key in msg and "\n" not in msg


def _sole_points(q):
    """(8, 2) x-z corners of both feet's soles from the plotting geometry (independent of MuJoCo)."""
    pts = plots.pose_points(q)
    return np.concatenate([pts["ref_foot"][0, :2], pts["opp_foot"][0, :2]])


def test_placement_ref_flat_and_lowest_edge(model):
    sc = scenario.load("drop_flat", ["initial.q0=[0.3, 1.0, 0.4, 0.2, -0.4, 0.4, -0.4, 0.2]"])
    q, qd = rollout.initial_state(model, sc)
    assert q[2] == 0.0 and q[1] == pytest.approx(sc.initial.clearance)
    assert q[0] == 0.3 and np.all(qd == np.asarray(sc.initial.qd0))

    sc = scenario.load("drop_edge")
    q, _ = rollout.initial_state(model, sc)
    sole = _sole_points(q)
    assert sole[:, 1].min() == pytest.approx(sc.initial.clearance, abs=1e-9)
    assert q[2] == sc.initial.q0[2]  # alpha kept
    # The lower edge is the left (-x) one of the reference foot for alpha > 0.
    assert np.argmin(sole[:, 1]) == 0


def test_seeded_noise(model):
    sc = scenario.load("stand", ["initial.noise=0.01", "initial.noise_qd=0.1"])
    a, ad = rollout.initial_state(model, sc, seed=1)
    b, bd = rollout.initial_state(model, sc, seed=1)
    c, _ = rollout.initial_state(model, sc, seed=2)
    assert np.array_equal(a, b) and np.array_equal(ad, bd)
    assert not np.array_equal(a, c)
    # Only beta and beta_dot are perturbed, with the stated spread (|N(0,1)| < 6).
    base = np.asarray(sc.initial.q0)
    assert np.array_equal(a[:3], [0.0, 0.0, 0.0])
    assert 0 < np.abs(a[3:] - base[3:]).max() < 0.06
    plain = scenario.load("stand")
    for seed in (0, 5):
        q, _ = rollout.initial_state(model, plain, seed=seed)
        assert np.array_equal(q, np.asarray(plain.initial.q0))


def test_warning_when_trajectory_starts_elsewhere():
    assert scenario.warnings(scenario.load("stand")) == []
    w = scenario.warnings(scenario.load("stand", ["trajectory.offset=[0.7, -0.4, 0.4, -0.4, 0.2]"]))
    assert len(w) == 1 and "beta1" in w[0]


def test_to_dict_roundtrip():
    for name in ("stepover", "stand"):  # finite and infinite t_end
        sc = scenario.load(name, ["control.kp=321"])
        again = scenario.from_dict(sc.to_dict())
        assert again == sc

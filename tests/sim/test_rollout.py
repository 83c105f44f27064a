"""The MuJoCo rollout loop: the log's grid and contents, falls, divergence, determinism."""

import math

import numpy as np
import pytest

from tiltbot_mj.model.mjcf import Params
from tiltbot_mj.sim import plots, rollout, scenario
from tiltbot_mj.sim.log import ARRAY_FIELDS

G = 9.81


PAPER = Params()


def _com_xz(q, p=PAPER):
    """(N, 2) centre of mass from the paper's geometry (plots.pose_points), not from MuJoCo."""
    pts = plots.pose_points(q, p)
    j = pts["joints"]
    links = 0.5 * (j[:, :4] + j[:, 1:5])  # link COMs at mid-length between P_i and P_i+1
    # Foot COMs: half way between the sole centre and the ankle.
    ref = 0.5 * (q[:, None, :2] + j[:, 0:1]).reshape(-1, 2)
    opp = 0.5 * (j[:, 5] + j[:, 4])
    num = p.link_mass * links.sum(axis=1) + p.foot_mass * (ref + opp)
    return num / p.total_mass


def test_stand_log_grid_and_modes(model):
    sc = scenario.load("stand", ["sim.duration=0.5"])
    log = rollout.run(model, sc)
    n = 501
    assert len(log.t) == n and log.steps == n - 1
    assert np.allclose(np.diff(log.t), 1e-3, rtol=0, atol=1e-12)
    shapes = {
        "t": (n,),
        "q": (n, 8),
        "qd": (n, 8),
        "tau": (n, 5),
        "z": (n,),
        "zmp": (n,),
        "filter_active": (n,),
        "zmp_bounds": (n, 2),
    }
    for k in ARRAY_FIELDS:
        assert getattr(log, k).shape == shapes[k], k
    assert not log.fell and not log.incomplete
    assert np.all(log.z == 2)  # standing flat on the reference foot from the first row
    # The measured ZMP lies on the sole (edges at xi -+ l_f/2), the bounds a margin inside.
    xi = log.q[:, 0]
    assert np.all(np.abs(log.zmp - xi) <= 0.1 + 1e-6)
    assert np.allclose(log.zmp_bounds[:, 0], xi - 0.1 + sc.control.margin, atol=1e-4)
    # The logged q rows are the start state, then the integrated states.
    assert np.allclose(log.q[0, 3:], sc.initial.q0[3:])
    assert np.allclose(np.diff(log.q[:, 3:], axis=0) / 1e-3, log.qd[1:, 3:], atol=0.05)


def test_flight_com_is_a_parabola(model):
    """Conservation law: in free flight the centre of mass falls with g, whatever the joints do."""
    sc = scenario.load("flight")
    log = rollout.run(model, sc)
    assert np.all(log.z == 0)
    com = _com_xz(log.q)
    t = log.t
    cz = np.polyfit(t, com[:, 1], 2)
    cx = np.polyfit(t, com[:, 0], 2)
    assert 2 * cz[0] == pytest.approx(-G, rel=2e-3)
    assert abs(2 * cx[0]) < 2e-2
    # Semi-implicit Euler at 1 ms conserves the COM's motion only to O(dt) while the joints
    # swing (measured 2e-5 m); a wrong time base or g would leave metres, not microns.
    resid = com[:, 1] - np.polyval(cz, t)
    assert np.abs(resid).max() < 1e-4


def test_drop_touchdown_time_is_free_fall(model):
    sc = scenario.load("drop_flat")
    log = rollout.run(model, sc)
    h = sc.initial.clearance
    t_touch = math.sqrt(2 * h / G)  # the whole robot falls rigidly until the sole touches
    first = log.t[np.argmax(log.z != 0)]
    assert log.z[0] == 0
    assert first == pytest.approx(t_touch, abs=2.5e-3)
    assert log.z[-1] == 2 and not log.fell


def test_control_dt_multiple_of_timestep(model):
    sc = scenario.load("stand", ["sim.duration=0.1", "sim.timestep=0.0005", "sim.control_dt=0.001"])
    log = rollout.run(model, sc)
    assert len(log.t) == 101 and log.steps == 200
    assert np.allclose(np.diff(log.t), 1e-3)
    assert model.opt.timestep == 0.001  # the caller's model is not modified


def test_fall_ends_the_run(model):
    sc = scenario.load("tilt_push", ["sim.duration=3.0"])
    log = rollout.run(model, sc)
    assert log.fell and not log.incomplete
    assert log.fall_time == log.t[-1] < 3.0
    # At the fall a link's capsule (radius 6 mm) or a foot's top face reaches the floor:
    # check from the geometry of the last row.
    pts = plots.pose_points(log.q[-1])
    lowest_link = pts["joints"][0, :5, 1].min()
    lowest_top = min(pts["ref_foot"][0, 2:, 1].min(), pts["opp_foot"][0, 2:, 1].min())
    assert min(lowest_link - 0.006, lowest_top) < 2e-3
    # ... and not before: the row before, the feet's top faces were still off the floor.
    assert (
        rollout.run(model, scenario.load("tilt_push", [f"sim.duration={log.t[-2]}"])).fell is False
    )


def test_divergence_is_reported_not_logged_as_success(model):
    sc = scenario.load("stand", ["control.kp=1e9", "sim.duration=0.5"])
    with pytest.raises(rollout.SimulationDiverged) as exc:
        rollout.run(model, sc)
    msg = str(exc.value)
    assert "diverged at t = " in msg and "mode" in msg and "\n" not in msg
    log = exc.value.log
    assert log.incomplete and log.error == msg
    assert len(log.t) < 501
    for k in ("q", "qd", "tau"):
        assert np.all(np.isfinite(getattr(log, k)))


def test_same_run_twice_is_bit_identical(model):
    sc = scenario.load("drop_edge", ["sim.duration=0.3", "initial.noise=0.01"])
    a = rollout.run(model, sc, seed=3).arrays()
    b = rollout.run(model, sc, seed=3).arrays()
    c = rollout.run(model, sc, seed=4).arrays()
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
    assert a["q"].tobytes() != c["q"].tobytes()


def test_bad_arguments(model):
    sc = scenario.load("stand", ["sim.duration=0.01"])
    with pytest.raises(ValueError, match="unknown engine 'bullet'"):
        rollout.run(model, sc, engine="bullet")
    with pytest.raises(TypeError, match="seed must be an integer"):
        rollout.run(model, sc, seed=1.5)

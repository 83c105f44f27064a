"""The walking gait: key-pose design checked against the kinematics, and the walk's behaviour
read from its log (stance alternation, forward progress, periodicity, intended tilting)."""

import math

import numpy as np
import pytest

from tiltbot_mj import gait, load_model, motions, rollout, scenario


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def walk_log(model):
    return rollout.run(model, scenario.load("walk"))


def test_step_poses_meet_their_design_constraints():
    p = gait.WalkParams()
    s = gait.step_poses(p)
    P = motions.pose(np.concatenate([[0, 0, 0], s["start"]]))
    np.testing.assert_allclose(P.opp_sole, [-p.back, p.lift], atol=1e-5)
    assert abs(P.com[0] - p.com_start) < 1e-5
    # the landing shape: with the stance foot tilted by `tilt` about its toe edge, the swing
    # foot is flat on the ground `step` ahead
    ref = gait.toe_pivot_ref(p.tilt)
    L = motions.pose(np.concatenate([ref, s["reach"]]))
    np.testing.assert_allclose(L.opp_sole, [p.step, 0.0], atol=1e-5)
    assert abs(math.remainder(L.opp_angle, 2 * math.pi)) < 1e-4
    np.testing.assert_allclose(L.ref_edges[1], [motions.L_FOOT / 2, 0.0], atol=1e-12)
    # held with the stance foot flat, the landing shape has its COM beyond the toe edge
    assert gait.reach_com_margin(p) > 0


def test_cycle_is_closed_and_its_second_step_is_the_swapped_first():
    poses = gait.cycle_poses(gait.WalkParams())
    n = gait.LEGS_PER_STEP
    np.testing.assert_allclose(poses[-1], poses[0])
    for k in range(n):
        d = poses[n + k] - motions.swap(poses[k])
        np.testing.assert_allclose(np.remainder(d + math.pi, 2 * math.pi) - math.pi, 0,
                                   atol=1e-9)
    assert np.abs(np.diff(poses, axis=0)).max() < math.pi  # no joint turns a revolution


def test_walk_with_correction_walks_forward_for_twenty_steps(model, walk_log):
    log = walk_log
    assert not log.fell
    assert log.stance_changes() >= 20
    # forward progress of the hip (as the summary's distance)
    from tiltbot_mj.sweep import metrics
    r = metrics(model, log)
    assert r["distance"] > 20 * 0.03
    # both feet stand flat in turn (z = 2 and z = 5 each occur in many separate phases)
    z = log.z
    starts = np.flatnonzero(np.diff(z) != 0) + 1
    runs = [(z[i], np.searchsorted(starts, i)) for i in starts]
    assert sum(1 for zz, _ in runs if zz == 2) >= 10 and sum(1 for zz, _ in runs if zz == 5) >= 10
    # intended tilting about the stance foot's toe edge (z = 1) in every step of X
    assert np.count_nonzero(np.diff((z == 1).astype(int)) == 1) >= 10


def test_walk_is_periodic_in_the_joints(walk_log):
    sc = scenario.load("walk")
    T = sc.trajectory_obj().period()
    dt = 1e-3
    n = int(round(T / dt))
    q = walk_log.q
    # the joint trajectories after the first cycles repeat with the gait's period
    a, b = q[3 * n:4 * n, 3:], q[4 * n:5 * n, 3:]
    assert np.abs(a - b).max() < 0.03  # rad, against joint excursions of several rad
    # and the body advances by the same amount each period
    x = walk_log.q[:, 0]
    adv = [x[(k + 1) * n] - x[k * n] for k in range(2, 5)]
    assert np.ptp(adv) < 5e-3

"""Key-pose blends (the stepover's and the walk's trajectories) against a readable evaluation of
the formula in ``CosineBlendTrajectory``'s docstring; the class evaluates it compiled.

Between key pose P_k (at t_k) and P_(k+1) (at t_k + T_k):
beta_d = P_k + (P_(k+1) - P_k) (1 - cos(pi s)) / 2, s = (t - t_k) / T_k; the pose P_0 is held
before the start, the last pose after the end, or the legs loop_from..K-1 repeat.
"""

import math

import numpy as np
import pytest

from tiltbot_mj.control.trajectories import CosineBlendTrajectory


def blend_reference(poses, durations, t_start, loop_from, t):
    """(beta, beta_dot, beta_ddot) by the docstring's formula, one leg at a time."""
    poses = np.asarray(poses, float)
    times = t_start + np.concatenate([[0.0], np.cumsum(durations)])
    if t < times[0]:
        return poses[0], np.zeros(5), np.zeros(5)
    if t >= times[-1]:
        if loop_from is None:
            return poses[-1], np.zeros(5), np.zeros(5)
        t0 = times[loop_from]
        t = t0 + math.fmod(t - t0, times[-1] - t0)
    k = max(i for i in range(len(durations)) if times[i] <= t)
    T = durations[k]
    s = (t - times[k]) / T
    half = (poses[k + 1] - poses[k]) / 2
    pos = poses[k] + half * (1 - math.cos(math.pi * s))
    vel = half * math.pi / T * math.sin(math.pi * s)
    acc = half * (math.pi / T) ** 2 * math.cos(math.pi * s)
    return pos, vel, acc


@pytest.mark.parametrize("loop_from", [None, 1])
def test_blend_matches_the_formula(loop_from):
    rng = np.random.default_rng(7)
    poses = rng.normal(size=(4, 5))
    if loop_from is not None:
        poses[-1] = poses[loop_from]
    durations = rng.uniform(0.2, 0.7, 3)
    tr = CosineBlendTrajectory(poses, durations, t_start=0.3, loop_from=loop_from)
    times = np.concatenate([rng.uniform(-1.0, 6.0, 200), tr._times, [0.3 - 1e-9, 12.34]])
    for t in times:
        got = tr(float(t))
        want = blend_reference(poses, durations, 0.3, loop_from, float(t))
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-9)


def test_blend_is_smooth_at_the_key_poses():
    """Velocity is zero at every key pose and continuous; positions hit the poses exactly."""
    poses = np.arange(15.0).reshape(3, 5) / 10
    tr = CosineBlendTrajectory(poses, [0.4, 0.5], t_start=0.1)
    for t, pose in ((0.1, poses[0]), (0.5, poses[1]), (1.0, poses[2])):
        p, v, _ = tr(t)
        np.testing.assert_allclose(p, pose, atol=1e-12)
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
        _, v_before, _ = tr(t - 1e-7)
        np.testing.assert_allclose(v_before, 0.0, atol=1e-4)

"""Stepover motion: key-pose design, the key-pose trajectory and the behaviour in MuJoCo.

Every check compares against an independent computation: MuJoCo's kinematics for the pose
helper, finite differences for the trajectory, the geometry of the role swap, and, for the
behaviour, the rollout log read against the bounds the controller itself logged.
"""

import math

import mujoco
import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.control.trajectories import CosineBlendTrajectory
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.sim import scenario as S
from tiltbot_mj.sim.rollout import run

ZMP_TOL = 1e-3  # m: soft contact lets the measured ZMP sit this far past the bound it is held at


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_pose_matches_mujoco_kinematics(model):
    d = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.normal(size=8)
        d.qpos[:] = q
        mujoco.mj_fwdPosition(model, d)
        p = motions.pose(q)
        np.testing.assert_allclose(
            p.com, d.subtree_com[model.body("foot_ref").id][[0, 2]], atol=1e-12
        )
        np.testing.assert_allclose(p.opp_sole, d.site("opp_sole").xpos[[0, 2]], atol=1e-12)
        np.testing.assert_allclose(p.opp_edges[1], d.site("opp_edge_pos").xpos[[0, 2]], atol=1e-12)


def test_swap_describes_the_same_shape_from_the_other_foot():
    rng = np.random.default_rng(4)
    beta = rng.normal(size=5)
    p = motions.pose(np.r_[0.0, 0.0, 0.0, beta])
    # the opposite foot as the reference: its sole centre and angle
    q2 = np.r_[p.opp_sole, p.opp_angle, motions.swap(beta)]
    p2 = motions.pose(q2)
    np.testing.assert_allclose(p2.opp_sole, p.ref_sole, atol=1e-12)
    np.testing.assert_allclose(p2.joints, p.joints[::-1], atol=1e-12)
    np.testing.assert_allclose(p2.com, p.com, atol=1e-12)
    np.testing.assert_allclose(motions.swap(motions.swap(beta)), beta)


def test_stepover_poses_meet_their_constraints():
    P = motions.stepover_poses(step=0.09, lift=0.04, press=0.002)
    s = motions.pose(np.r_[0.0, 0.0, 0.0, P["start"]])
    assert s.opp_sole == pytest.approx([-0.09, 0.04], abs=1e-4)
    assert abs(s.com[0]) < 1e-4 and abs(s.opp_angle) < 1e-3
    assert np.all(P["swing"][len(P["swing"]) // 2] == 0.0)  # through the stretched pose
    sh = motions.pose(np.r_[0.0, 0.0, 0.0, P["shift"][-1]])
    assert sh.com[0] == pytest.approx(0.09, abs=1e-4)  # COM over the new stance foot
    assert sh.opp_sole == pytest.approx([0.09, -0.002], abs=1e-4)


def test_blend_trajectory_derivatives_and_poses():
    rng = np.random.default_rng(5)
    poses = rng.normal(size=(4, 5))
    poses[-1] = poses[1]
    tr = CosineBlendTrajectory(poses, [0.3, 0.5, 0.4], t_start=0.2, loop_from=1)
    for k, tk in enumerate([0.2, 0.5, 1.0]):
        np.testing.assert_allclose(tr(tk)[0], poses[k], atol=1e-12)
    h = 1e-6
    for t in (0.33, 0.71, 1.2, 2.9):
        pos, vel, acc = tr(t)
        np.testing.assert_allclose(vel, (tr(t + h)[0] - tr(t - h)[0]) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(acc, (tr(t + h)[1] - tr(t - h)[1]) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(tr(0.5 + 0.3)[0], tr(0.5 + 0.3 + tr.period())[0], atol=1e-12)
    with pytest.raises(ValueError):
        CosineBlendTrajectory(poses, [0.3, 0.5], t_start=0.0)


def test_tilt_alternations_counts_side_changes():
    z = np.array([2, -1, 4, 4, 5, 6, 6, -1, 4, 5, 5])
    assert motions.tilt_alternations(z) == 2
    assert motions.tilt_alternations(z, "ref") == 0
    assert motions.landing_time(np.arange(z.size) * 0.1, z) == pytest.approx(0.1)


def _stepover(model, correction: bool, engine: str = "mujoco"):
    sc = S.load("stepover", [f"control.correction={'true' if correction else 'false'}"])
    return sc, run(model, sc, engine=engine)


def test_dynamic_stepover_poses_meet_their_constraints():
    P = motions.dynamic_stepover_poses(step=0.12, lift=0.013)
    # seen from the new stance foot (swap), the old foot is lifted flat at -step, COM over it
    e = motions.pose(np.r_[0.0, 0.0, 0.0, motions.swap(P["end"])])
    assert e.opp_sole == pytest.approx([-0.12, 0.013], abs=1e-4)
    assert abs(e.com[0]) < 1e-4
    tall = motions.pose(np.r_[0.0, 0.0, 0.0, motions.swap(P["tall"])])
    assert abs(tall.com[0]) < 1e-9 and tall.com[1] > e.com[1]  # balanced and taller
    np.testing.assert_allclose(P["osc"][0] + P["osc"][1], 2 * P["tall"], atol=1e-12)
    # before the landing the swing foot hovers flat above its landing spot, the COM over the
    # stance foot, so the descent onto the landing pose is nearly vertical
    h = motions.pose(np.r_[0.0, 0.0, 0.0, P["hover"]])
    land = motions.pose(np.r_[0.0, 0.0, 0.0, P["land"]])
    assert h.opp_sole == pytest.approx([0.12, 0.015], abs=1e-4) and abs(h.opp_angle) < 1e-3
    assert abs(h.com[0]) < 1e-4 and land.opp_sole[0] == pytest.approx(0.12, abs=1e-4)
    assert "hover" not in motions.dynamic_stepover_poses(step=0.12, lift=0.013, hover=None)


# Soft contact: the filter holds the *predicted* ZMP on the bound, the measured one (from
# MuJoCo's contact forces) scatters around it; 99 % of the filter's rows lie within this of
# [b_*, b^*], and none beyond the foot's edges (the bounds widened by the margin).
ZMP_SOFT_TOL = 0.006  # m
# Soft contact: an edge contact can drop for a single step while the foot stands (z flickers
# 5 -> 4/6 -> 5); an excursion of at most this many rows (1 ms each) is not a tilt.
# Pins: the thresholds of the stepover tests below (flicker rows, shares of rows on the new
# foot and with the filter active, ZMP percentiles) are regression bounds around the shipped
# design's measured runs, with margin; the paper's result itself (lands, stays flat with the
# filter, rocks and falls without) is what they protect.
FLICKER_ROWS = 3


def test_stepover_with_correction_lands_on_the_other_side_and_stays_flat(model):
    sc, log = _stepover(model, True)
    t, z = log.t, log.z
    t_land = motions.landing_time(t, z)
    assert math.isfinite(t_land) and not log.fell and not log.incomplete
    assert t[-1] - t_land >= 1.5  # at least 1.5 s past the landing
    # the swing foot starts left of the stance foot and stands right of it: the other side
    i5 = np.flatnonzero(z == 5)[0]
    assert motions.pose(log.q[0]).opp_sole[0] < log.q[0, 0]
    assert motions.pose(log.q[i5]).opp_sole[0] > log.q[i5, 0] + 0.05
    # through the singular stretched pose (all beta = 0) before the landing
    assert np.abs(log.q[t < t_land, 3:]).max(axis=1).min() < 0.02
    # the last 0.5 s (the success rule of tiltbot robustness) on the new foot, flat: final
    # z = 5, every excursion a one-step flicker
    last = t > t[-1] - 0.5
    assert z[-1] == 5
    bad = np.flatnonzero(z[last] != 5)
    runs = np.split(bad, np.flatnonzero(np.diff(bad) > 1) + 1) if bad.size else []
    assert all(len(r) <= FLICKER_ROWS for r in runs)
    assert (z[last] == 5).mean() > 0.95
    # the correction acts after the landing: the filter in the rows the controller starts in
    # stable contact (it uses the mode of the row before), the tilt recovery in those it starts
    # tilted, and only in the recovery's legs. Where the filter acts the measured ZMP is held at
    # the bound (rows whose step ends tilted, a flicker or a tilt the filter did not prevent,
    # have the ZMP on the edge: few of them)
    z_ctrl = np.r_[z[0], z[:-1]]
    fa = log.filter_active & (t > t_land) & np.isin(z_ctrl, (2, 5))
    recovering = log.filter_active & ~np.isin(z_ctrl, (2, 5))
    legs = sc.trajectory_obj().leg_at
    assert all(legs(tk)[0] in sc.control.recovery_legs for tk in t[recovering])
    assert fa.sum() > 100  # rows of 1 ms: the filter holds the ZMP for more than 0.1 s
    tilted = ~np.isin(z[fa], (2, 5))
    assert tilted.mean() < 0.03
    fa &= np.isin(z, (2, 5))
    p, b = log.zmp[fa], log.zmp_bounds[fa]
    ok = np.isfinite(p)
    assert ok.mean() > 0.95
    over = np.maximum(b[ok, 0] - p[ok], p[ok] - b[ok, 1])
    assert np.percentile(over, 99) <= ZMP_SOFT_TOL
    assert over.max() <= sc.control.margin + 1e-3
    # ... and it is the bound it is held at: a good share of those rows sit near a bound
    assert np.mean(np.abs(over) < ZMP_SOFT_TOL) > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["mujoco", "hybrid"])
def test_stepover_without_correction_rocks_and_falls(model, engine):
    # the paper's result in both engines (docs/motions.md)
    sc, log = _stepover(model, False, engine)
    t_land = motions.landing_time(log.t, log.z)
    assert math.isfinite(t_land)
    assert not np.isin(log.z[log.t < t_land], (0, 1, 3)).any()  # the swing itself is clean
    after = log.t > t_land
    # tilted onto both edges of the new foot: left, then (after a take-off) right
    assert motions.tilt_alternations(log.z[after]) >= 1
    assert log.fell and log.fall_time > t_land
    assert not log.filter_active.any()


@pytest.mark.slow
def test_stepover_with_correction_ends_standing_on_the_new_foot_in_both_engines(model):
    # The hybrid engine (rigid contact, Coulomb friction) runs the same scenario and controller:
    # it lands on the other side and ends flat on the new foot as MuJoCo does, and the two
    # agree on the motion once the landing has settled. (Through the landing itself the two
    # contact models part: tiltbot_mj.validate.horizon.)
    sc = S.load("stepover")
    mj = run(model, sc)
    hy = run(model, sc, engine="hybrid")
    assert not hy.incomplete and not hy.fell and not mj.fell
    assert hy.z[-1] == mj.z[-1] == 5
    assert math.isfinite(motions.landing_time(hy.t, hy.z))
    last = hy.t > hy.t[-1] - 0.5  # the last 0.5 s: both standing on the new foot
    assert (hy.z[last] == 5).all()
    da = hy.q[last, 2] - mj.q[last, 2]  # the swinging old foot's angle
    assert np.sqrt(np.mean(da * da)) < 0.01


def test_stepover_table_leg_weights_share_the_leg_times():
    """``shift_weights`` split ``shift_time`` in their proportions, ``osc_weights`` scale
    ``osc_time`` per swing leg; the defaults are equal shift legs and a half leg into the swing;
    wrong lengths are refused with a message naming both."""
    poses = motions.dynamic_stepover_poses()
    equal = motions.dynamic_stepover_table(poses, shift_time=0.3, osc_time=0.8)["durations"]
    w = motions.dynamic_stepover_table(
        poses, shift_time=0.3, osc_time=0.8, shift_weights=(3, 1), osc_weights=(1.0, 0.5, 2.0)
    )["durations"]
    n = len(poses["shift"])
    i = len(equal) - 5 - n  # the shift legs come before lift, rise and the three swing legs
    assert equal[i : i + n] == pytest.approx([0.15, 0.15]) and equal[-3:] == pytest.approx(
        [0.4, 0.8, 0.8]
    )
    assert w[i : i + n] == pytest.approx([0.225, 0.075]) and w[-3:] == pytest.approx(
        [0.8, 0.4, 1.6]
    )
    assert w[:i] == equal[:i] and w[i + n : -3] == equal[i + n : -3]
    with pytest.raises(ValueError, match="shift_weights needs 2 numbers"):
        motions.dynamic_stepover_table(poses, shift_weights=(1.0,))
    with pytest.raises(ValueError, match="osc_weights 3"):
        motions.dynamic_stepover_table(poses, osc_weights=(1.0, 1.0))


def test_stepover_hold_after_sets_the_simulated_time_after_the_descent():
    """``hold_after`` (a time parameter of ``stepover_dict``, not of the key-pose table) is the
    time simulated after the descent's end, the end of the swing legs and the descent."""
    from tiltbot_mj.motions import designs

    times = designs.STEPOVER_TIMES
    d = designs.stepover_dict(None, {"hold_after": 1.25})
    tr = d["trajectory"]
    swing_end = tr["t_start"] + sum(tr["durations"][:5])  # four swing legs and the descent
    assert swing_end == pytest.approx(
        times["t_start"] + times["swing_time"] + times["descent_time"]
    )
    assert d["sim"]["duration"] == pytest.approx(swing_end + 1.25, abs=1e-3)
    assert tr == designs.stepover_dict()["trajectory"]  # the table itself is unchanged
    default = designs.stepover_dict()["sim"]["duration"]
    assert default == pytest.approx(swing_end + designs.STEPOVER_HOLD_AFTER, abs=1e-3)
    assert "hold_after" not in designs.STEPOVER_TIMES


def test_stepover_design_and_its_evaluation():
    from tiltbot_mj.motions import designs
    from tiltbot_mj.studies import designs as evaluation

    poses, times = designs.STEPOVER_POSES, designs.STEPOVER_TIMES
    before = dict(poses), dict(times)
    # the unmoved design is the shipped scenario; a moved one differs and leaves the
    # design's parameters as they were
    shipped = S.load("stepover")
    assert designs.stepover_dict()["trajectory"]["durations"] == pytest.approx(
        shipped.trajectory.durations, abs=1e-6
    )
    fixed = {"n_shift", "t_start"}

    def moved_by(j):
        r = np.random.default_rng(j)
        return tuple(evaluation.perturbed(d, r, 0.02, fixed) for d in (poses, times))

    moved = moved_by(0)
    assert moved[0]["n_shift"] == poses["n_shift"] and moved[1]["t_start"] == 0.2
    assert moved != (poses, times) and moved == moved_by(0) and moved != moved_by(1)
    assert all(k in fixed or abs(v / poses[k] - 1) < 0.2 for k, v in moved[0].items())
    d = designs.stepover_dict(*moved)
    assert d["trajectory"]["durations"] != designs.stepover_dict()["trajectory"]["durations"]
    assert (dict(poses), dict(times)) == before
    ok = {"fell": False, "stands": True, "alternations": 2}
    fall = {"fell": True, "stands": False, "alternations": 3}
    out = {
        ("mujoco", True): ok,
        ("hybrid", True): ok,
        ("mujoco", False): fall,
        ("hybrid", False): fall,
    }
    paper = evaluation.stepover_paper_result
    assert paper(out)
    assert not paper({**out, ("hybrid", False): {**fall, "fell": False}})
    assert not paper({**out, ("mujoco", False): {**fall, "alternations": 1}})
    assert not paper({**out, ("hybrid", True): {**ok, "stands": False}})
    a = {"segments": [(0.0, 2), (1.0, 3), (1.5, 0)], "alpha": np.zeros(4)}
    b = {"segments": [(0.0, 2), (1.002, 3), (1.6, 5)], "alpha": np.full(4, 0.1)}
    g = evaluation.stepover_agreement({("mujoco", True): a, ("hybrid", True): b})
    assert g["common_prefix"] == 2 and not g["same_modes"]
    assert g["prefix_gap_s"] == pytest.approx(0.002) and g["alpha_rms"] == pytest.approx(0.1)


@pytest.mark.slow
def test_shipped_stepover_shows_the_paper_result_in_both_engines(model):
    """``studies.designs.stepover_outcomes`` on the shipped design: with correction it stands
    on the new foot in both engines, without it falls; its runs are the scenario's own (the
    uncorrected MuJoCo run falls when and as a direct rollout of the scenario does)."""
    from tiltbot_mj.motions import designs
    from tiltbot_mj.studies import designs as evaluation

    # standing over the last 0.5 s (the robustness study's rule; the search of the hopping
    # design asked for 1 s, STAND_S)
    out = evaluation.stepover_outcomes(designs.stepover_dict(), model, stand_s=0.5)
    # its uncorrected runs tilt onto each edge of the new foot once (left, a take-off, right)
    # before they fall, where the hopping design's rocked between them (two alternations)
    assert evaluation.stepover_paper_result(out, alternations=1)
    assert not evaluation.stepover_paper_result(out)
    direct = run(model, S.load("stepover", ["control.correction=false"]))
    assert out[("mujoco", False)]["fell"] == direct.fell
    assert out[("mujoco", False)]["fall_time"] == pytest.approx(direct.fall_time, abs=1e-9)

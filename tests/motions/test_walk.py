"""The walking gait: key-pose design checked against the kinematics, and the walk's behaviour
read from its logs (the paper's Figs. 5-6: without correction unwanted tilting in the stable
phases makes the robot fall within a few steps; with correction it walks periodically).

Pins: the walk's thresholds (20 steps, progress per cycle within 25 %, 0.1 s flat stance per
foot and cycle) are regression bounds around the shipped design's runs, with margin.
"""

import math

import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.motions import gait
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.sim import rollout, scenario


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def walk():
    return scenario.load("walk")


@pytest.fixture(scope="module")
def walk_log(model, walk):
    return rollout.run(model, walk)


@pytest.fixture(scope="module", params=["mujoco", "hybrid"])
def open_loop_log(model, request):
    # the paper's result in both engines (docs/motions.md)
    return rollout.run(
        model, scenario.load("walk", ["control.correction=false"]), engine=request.param
    )


def _hip_x(model, q):
    import mujoco

    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    return float(d.xpos[model.body("link3").id, 0])


def _in_stable_legs(sc, t):
    traj = sc.trajectory_obj()
    legs = set(sc.control.correction_legs)
    return np.array([traj.leg_at(float(x))[0] in legs for x in t])


@pytest.mark.slow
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


@pytest.mark.parametrize("design", ["WALK", "WALK_FLIGHTLESS"])
def test_reach_heel_clearance_is_the_heel_turned_back_about_the_toe(model, design):
    """With X flat, the reach shape is the landing turned back by -tilt about X's toe edge:
    Y's heel, step - l_f ahead of the toe, is at (step - l_f) sin(-tilt); MuJoCo's sole edge
    sites at that pose say the same."""
    from tiltbot_mj.motions import designs, feasibility

    p = gait.WalkParams(**getattr(designs, design))
    h = gait.reach_heel_clearance(p)
    assert h == pytest.approx((p.step - motions.L_FOOT) * math.sin(-p.tilt), abs=2e-5)
    planner = feasibility.Planner(model)
    d = planner.set_state(gait.step_poses(p)["reach"], np.zeros(5), 0)
    sites = [d.site_xpos[i][2] for i in planner.filter.sites.edges[1]]
    assert min(sites) == pytest.approx(h, abs=1e-9)


@pytest.mark.slow
def test_cycle_is_closed_and_its_second_step_is_the_swapped_first():
    poses = gait.cycle_poses(gait.WalkParams())
    n = gait.LEGS_PER_STEP
    np.testing.assert_allclose(poses[-1], poses[0])
    for k in range(n):
        d = poses[n + k] - motions.swap(poses[k])
        np.testing.assert_allclose(np.remainder(d + math.pi, 2 * math.pi) - math.pi, 0, atol=1e-9)
    assert np.abs(np.diff(poses, axis=0)).max() < math.pi  # no joint turns a revolution


def test_real_steps_ignores_short_rocks():
    dt = 1e-3
    # ref stance 0.5 s, a 20 ms rock onto opp, ref again, then opp 0.5 s, ref 0.5 s
    z = np.concatenate(
        [
            np.full(500, 2),
            np.full(20, 5),
            np.full(300, 2),
            np.full(50, -1),
            np.full(500, 5),
            np.full(500, 1),
        ]
    )
    t = np.arange(z.size) * dt
    assert gait.real_steps(t, z) == 2
    np.testing.assert_allclose(gait.touchdown_times(t, z), [0.0, 0.87, 1.37], atol=1e-9)
    with pytest.raises(ValueError):
        gait.real_steps(t[:-1], z)


@pytest.mark.slow
def test_without_correction_unwanted_tilting_makes_it_fall_within_a_few_steps(
    model, walk, open_loop_log
):
    log = open_loop_log
    assert log.fell
    steps = gait.real_steps(log.t, log.z)
    step_time = walk.trajectory_obj().period() / 2
    # at least one step was made, and the fall comes within a few (< 6) step periods
    assert steps >= 1
    assert log.fall_time < walk.trajectory.t_start + 6 * step_time
    # unwanted tilting: in the stable legs (where the design stands flat and the filter
    # would act) the stance foot leaves flat contact onto an edge, with the measured ZMP
    # beyond the security interval just before
    stable = _in_stable_legs(walk, log.t)
    z = log.z
    flat = (z == 2) | (z == 5)
    edge = np.isin(z, (1, 3, 4, 6))
    onset = np.flatnonzero(flat[:-1] & edge[1:] & stable[1:]) + 1
    assert onset.size >= 1
    b = log.zmp_bounds
    outside = (log.zmp < b[:, 0]) | (log.zmp > b[:, 1])
    assert np.any(outside[flat & stable])


@pytest.mark.slow
def test_walk_with_correction_walks_twenty_regular_steps(model, walk, walk_log):
    log = walk_log
    assert not log.fell
    assert gait.real_steps(log.t, log.z) >= 20
    # the filter acted, and only in the stable legs
    stable = _in_stable_legs(walk, log.t)
    assert log.filter_active.any()
    assert not np.any(log.filter_active & ~stable)
    # forward progress: the hip moves forward by more than 20 x 3 cm
    assert _hip_x(model, log.q[-1]) - _hip_x(model, log.q[0]) > 20 * 0.03


@pytest.mark.slow
def test_walk_with_correction_is_periodic(model, walk, walk_log):
    """After a transient the hip advances by the same amount each cycle (two steps) and the
    stance foot alternates; each foot has flat stance phases and the intended toe tilt."""
    log = walk_log
    T = walk.trajectory_obj().period()
    dt = log.t[1] - log.t[0]
    n = int(round(T / dt))
    t0 = walk.trajectory.t_start
    k0 = int(round((t0 + 3 * T) / dt))  # skip three cycles of transient
    adv = [
        _hip_x(model, log.q[k0 + (j + 1) * n]) - _hip_x(model, log.q[k0 + j * n])
        for j in range((len(log.t) - 1 - k0) // n)
    ]
    adv = np.array(adv)
    assert adv.size >= 5
    assert np.all(adv > 0)
    assert np.ptp(adv) < 0.25 * adv.mean()  # roughly equal progress per period
    # per cycle after the transient: flat stance on each foot (z = 2 and z = 5, >= 0.1 s)
    # and the intended tilt over each foot's toe edge (z = 1: reference foot, right edge;
    # z = 4: opposite foot, right edge; walking towards +x the right edge is the toe)
    z = log.z
    for j in range(adv.size):
        seg = z[k0 + j * n : k0 + (j + 1) * n]
        for mode in (2, 5):
            assert np.count_nonzero(seg == mode) * dt >= 0.1, (j, mode)
        for mode in (1, 4):
            assert np.any(seg == mode), (j, mode)


@pytest.mark.slow
def test_walk_with_correction_walks_in_the_hybrid_engine_too(model, walk, walk_log):
    # The same scenario and controller on the rigid-contact hybrid model (Coulomb friction):
    # the first seven steps walk there as well, without a fall or an error, and the stance
    # foot changes as often as in MuJoCo over the same time.
    T = walk.trajectory.t_start + 7 * walk.trajectory_obj().period() / 2
    sc = scenario.load("walk", [f"sim.duration={T:.3f}"])
    hy = rollout.run(model, sc, engine="hybrid")
    assert not hy.incomplete and not hy.fell
    n_mj = gait.real_steps(walk_log.t[walk_log.t <= T], walk_log.z[walk_log.t <= T])
    n_hy = gait.real_steps(hy.t, hy.z)
    assert n_hy >= 5 and abs(n_hy - n_mj) <= 1
    assert _hip_x(model, hy.q[-1]) - _hip_x(model, hy.q[0]) > 5 * 0.03


@pytest.mark.slow
def test_knee_forward_branch_keeps_the_swing_foot_above_the_ground():
    # The shipped design's swing knee passes through the stretched leg in the leg mid -> reach
    # (its heel dips below the ground with the stance foot flat); started on the other branch
    # (gait.KNEE_FORWARD) the swing knee keeps its sign and the foot stays above the ground.
    def lowest(p):
        sc = scenario.from_dict(gait.scenario_dict(p, steps=1))
        traj = sc.trajectory_obj()
        t0 = sc.trajectory.t_start
        ts = np.arange(t0, t0 + sum(sc.trajectory.durations[:3]), 0.005)
        beta = np.array([traj(t)[0] for t in ts])
        low = min(motions.pose(np.r_[0.0, 0.0, 0.0, b]).opp_edges[:, 1].min() for b in beta)
        return low, beta[:, 3]

    low, knee = lowest(gait.WalkParams(time_scale=1.4))
    assert low < -0.01 and knee.min() < 0 < knee.max()
    low, knee = lowest(gait.WalkParams(time_scale=1.4, start_guess=gait.KNEE_FORWARD))
    assert low > 0 and knee.max() < 0


@pytest.mark.slow
def test_walk_designs_have_whole_millisecond_legs_and_are_judged_in_both_engines():
    from tiltbot_mj.motions import designs
    from tiltbot_mj.studies import designs as evaluation

    # the shipped design moved by 5 % (not rounded): its legs are still whole milliseconds
    params = evaluation.perturbed(
        {k: v for k, v in designs.WALK.items() if k != "start_guess"}, 0, 0.05, digits=None
    )
    assert all(abs(v / designs.WALK[k] - 1) > 1e-6 for k, v in params.items())
    d = designs.walk_dict(dict(params, start_guess=gait.KNEE_FORWARD))
    legs = np.array(d["trajectory"]["durations"])
    np.testing.assert_allclose(legs * 1000, np.round(legs * 1000), atol=1e-9)
    T = scenario.from_dict(d).trajectory_obj().period()
    assert abs(T * 1000 - round(T * 1000)) < 1e-6  # whole control steps per period
    with pytest.raises(ValueError, match="leg_resolution must be a positive"):
        gait.scenario_dict(gait.WalkParams(time_scale=1.4), leg_resolution=0.0)
    ok = {
        ("mujoco", True): (False, None, 8, 1.0),
        ("hybrid", True): (False, None, 8, 1.0),
        ("mujoco", False): (True, 3.0, 2, 0.3),
        ("hybrid", False): (True, 4.0, 2, 0.3),
    }
    paper = evaluation.walk_paper_result
    assert paper(ok)
    assert not paper({**ok, ("hybrid", False): (False, None, 8, 1.0)})
    assert not paper({**ok, ("mujoco", True): (True, 5.0, 3, 0.5)})
    assert not paper({**ok, ("mujoco", False): (True, 9.0, 6, 0.9)})  # too late


@pytest.mark.slow
def test_shipped_walk_shows_the_paper_result_in_both_engines(model, walk_log):
    """``studies.designs.walk_outcomes`` on the shipped design: with correction no fall and
    20 steps or more in both engines, without it a fall within ``MAX_FALL_S``; its MuJoCo run
    with correction is the design's own (the same steps and distance as a direct rollout)."""
    from tiltbot_mj.motions import designs
    from tiltbot_mj.studies import designs as evaluation

    d = designs.walk_dict()
    out = evaluation.walk_outcomes(d, model)
    assert evaluation.walk_paper_result(out)
    assert all(out[(e, True)][2] >= 20 for e in evaluation.ENGINES)
    fell, _, steps, dist = out[("mujoco", True)]
    direct = rollout.run(model, scenario.from_dict(d))
    assert not fell and steps == gait.real_steps(direct.t, direct.z)
    assert dist == pytest.approx(direct.q[-1, 0] - direct.q[0, 0], abs=1e-3)
    # the design is the shipped walk: as many steps as the shipped scenario's run
    assert steps == gait.real_steps(walk_log.t, walk_log.z)


def _flights(t, z) -> np.ndarray:
    """Durations (s) of the runs of z = 0 in a log, from its rows."""
    dt = float(t[1] - t[0])
    edges = np.diff(np.concatenate([[0], (np.asarray(z) == 0).astype(int), [0]]))
    return (np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]) * dt


@pytest.mark.slow
def test_the_flightless_walk_has_no_flight_and_repeats_itself_in_mujoco(model):
    """``walk_flightless`` (``designs.WALK_FLIGHTLESS``) is the committed file of its design;
    with correction it walks 20 steps or more in both engines with no flight longer than 5 ms
    (the shipped walk hops at every step), without correction it falls in both, and in MuJoCo
    its joint and foot angles one period apart agree within 0.01 rad over the last 4 periods."""
    from tiltbot_mj.motions import designs
    from tiltbot_mj.studies import designs as evaluation

    sc = scenario.load("walk_flightless")
    d = designs.walk_dict(designs.WALK_FLIGHTLESS)
    assert sc.trajectory.poses == pytest.approx(np.array(d["trajectory"]["poses"]), abs=1e-6)
    assert sc.sim.duration == d["sim"]["duration"]
    period = sum(d["trajectory"]["durations"])
    for engine in evaluation.ENGINES:
        log = rollout.run(model, sc, engine=engine)
        assert not log.fell and gait.real_steps(log.t, log.z) >= 20, engine
        assert np.all(_flights(log.t, log.z) <= 0.005 + 1e-9), engine
        if engine == "mujoco":
            k = int(round(period / (log.t[1] - log.t[0])))
            last = np.nonzero(log.t >= log.t[-1] - 4 * period)[0]
            drift = np.abs(log.q[last, 2:] - log.q[last - k, 2:])  # alpha and beta1..beta5
            assert drift.max() < 0.01
        uncorrected = scenario.load("walk_flightless", ["control.correction=false"])
        assert rollout.run(model, uncorrected, engine=engine).fell, engine
    shipped = rollout.run(model, scenario.load("walk"))
    assert _flights(shipped.t, shipped.z).max() > 0.05  # the test's rule sees the walk's hops

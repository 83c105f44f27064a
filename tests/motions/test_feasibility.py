"""What a plan asks of the ground (tiltbot_mj.motions.feasibility, `tiltbot plan`).

The planned load, ZMP and horizontal force come from the ZMP filter's eq. (7) coefficients and
the held foot's contact wrench (the mass matrix, the bias forces and the foot's constraint
Jacobian). They are checked against momentum balance, computed independently from MuJoCo's
centre of mass and momenta along the planned motion: the forces are ``M (g + z_c'')`` and
``M x_c''`` and the ZMP follows from the rate of the angular momentum about the sole centre;
at rest they are the weight, no horizontal force and the centre of mass.
"""

import json

import mujoco
import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.apps import cli
from tiltbot_mj.control.trajectories import CosineBlendTrajectory
from tiltbot_mj.motions import feasibility, swap
from tiltbot_mj.sim import scenario as S


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def planner(model):
    return feasibility.Planner(model)


def _mass_gravity(model):
    return float(np.sum(model.body_mass)), float(np.linalg.norm(model.opt.gravity))


def _momenta(planner, trajectory, t, stance):
    """Centre of mass (3,), its velocity (3,) and the CCW angular momentum about the world
    origin (the stance sole centre) at the planned state, from MuJoCo's subtree momenta."""
    m = planner.model
    b, bd, _ = trajectory(t)
    d = planner.set_state(b, bd, stance)
    mujoco.mj_subtreeVel(m, d)
    root = m.body("foot_ref").id
    c, v = d.subtree_com[root].copy(), d.subtree_linvel[root].copy()
    mass = _mass_gravity(m)[0]
    L = d.subtree_angmom[root] + mass * np.cross(c, v)
    return c, v, -float(L[1])  # CCW in the x-z plane is about world -y


def test_set_state_holds_the_stance_foot_flat_and_still(model, planner):
    tr = S.load("stepover").trajectory_obj()
    for t, stance in ((1.0, 0), (3.4, 1), (4.2, 1)):
        b, bd, _ = tr(t)
        d = planner.set_state(b, bd, stance)
        site = model.site(("ref_sole", "opp_sole")[stance]).id
        v = np.zeros(6)
        mujoco.mj_objectVelocity(model, d, mujoco.mjtObj.mjOBJ_SITE, site, v, 0)
        R = d.site_xmat[site].reshape(3, 3)
        np.testing.assert_allclose(d.site_xpos[site], 0.0, atol=1e-12)
        assert abs(np.arctan2(R[2, 0], R[0, 0])) < 1e-12
        np.testing.assert_allclose(v, 0.0, atol=1e-10)
        np.testing.assert_allclose(d.qpos[3:], b, atol=0)


def test_a_pose_at_rest_carries_the_weight_at_its_centre_of_mass(model, planner):
    beta = np.asarray(S.load("stepover").trajectory.poses[9], float)
    still = CosineBlendTrajectory(poses=[beta, beta], durations=[1.0])
    mass, g = _mass_gravity(model)
    for stance in feasibility.STANCES:
        pc = planner.contact(still, [0.5], stance)
        d = planner.set_state(beta, np.zeros(5), stance)
        com_x = d.subtree_com[model.body("foot_ref").id][0]
        assert pc.f_y[0] == pytest.approx(mass * g, rel=1e-12)
        assert pc.load()[0] == pytest.approx(1.0, rel=1e-12)
        assert pc.zmp[0] == pytest.approx(com_x, abs=1e-12)
        assert pc.f_x[0] == pytest.approx(0.0, abs=1e-9) and pc.friction()[0] < 1e-10


@pytest.mark.parametrize(
    "name,t,stance",
    [
        ("stepover", 1.0, 0),
        ("stepover", 3.4, 1),
        ("stepover", 4.2, 1),
        ("walk", 0.3, 0),
        ("walk", 1.45, 1),
    ],
)
def test_load_and_zmp_follow_momentum_balance(model, planner, name, t, stance):
    tr = S.load(name).trajectory_obj()
    mass, g = _mass_gravity(model)
    h = 1e-5
    c, _, _ = _momenta(planner, tr, t, stance)
    _, v_plus, l_plus = _momenta(planner, tr, t + h, stance)
    _, v_minus, l_minus = _momenta(planner, tr, t - h, stance)
    f_y = mass * (g + (v_plus[2] - v_minus[2]) / (2 * h))
    f_x = mass * (v_plus[0] - v_minus[0]) / (2 * h)
    zmp = ((l_plus - l_minus) / (2 * h) + mass * g * c[0]) / f_y
    pc = planner.contact(tr, [t], stance)
    assert pc.f_y[0] == pytest.approx(f_y, rel=1e-6)
    assert pc.f_x[0] == pytest.approx(f_x, abs=1e-6 * mass * g)
    assert pc.zmp[0] == pytest.approx(zmp, abs=1e-6)
    assert pc.friction()[0] == pytest.approx(abs(f_x) / f_y, abs=1e-6)


def test_a_slower_leg_asks_less_by_the_square_of_its_slowdown(model):
    """At a leg's start the plan's velocity is zero and its acceleration, hence the load's
    deviation from the weight, scales with 1 / T^2 (a half-cosine leg of duration T)."""
    sc = S.load("stepover")
    poses = np.asarray(sc.trajectory.poses, float)[7:10]
    planner = feasibility.Planner(model)
    dev = []
    for k in (1.0, 2.0):
        tr = CosineBlendTrajectory(poses=poses, durations=[0.16 * k, 0.4])
        dev.append(planner.contact(tr, [1e-9], 1).load()[0] - 1.0)
    assert abs(dev[0]) > 0.1
    assert dev[1] == pytest.approx(dev[0] / 4.0, rel=1e-6)


def test_leg_table_flags_follow_its_figures(model):
    rows = feasibility.leg_table(model, S.load("stepover").trajectory_obj(), samples=9)
    assert len(rows) == len(S.load("stepover").trajectory.durations)
    half = feasibility.Planner(model).half_foot
    assert half == pytest.approx(0.1, abs=1e-9)  # the 0.2 m sole
    for r in rows:
        assert r["t0"] < r["t1"]
        for f in feasibility.STANCE_NAMES:
            x = r[f]
            assert x["take_off"] == (x["min_load"] <= 0)
            assert x["tilt"] == (x["zmp_min"] < -half or x["zmp_max"] > half)
            assert x["friction"] >= 0 and "slip" not in x  # no floor given
    assert [r["stance"] for r in rows][:4] == ["ref"] * 4  # the swing foot above the floor


def test_slip_is_flagged_where_the_plan_needs_more_friction_than_the_floor_has(model):
    """The friction a leg needs is the largest |f_x| / f_y of its loaded samples (recomputed
    here from the series); a floor with less friction flags a slip, one with more does not."""
    series = feasibility.leg_series(model, S.load("walk").trajectory_obj(), samples=9)
    need = [
        max(float(np.max(pc.friction()[pc.f_y > 0])) for pc in feet.values()) for _, feet in series
    ]
    mu = 0.5 * (min(need) + max(need))
    rows = feasibility.table_of(series, mu=mu)
    for r, (_, feet) in zip(rows, series):
        for name, pc in feet.items():
            loaded = pc.f_y > 0
            assert r[name]["friction"] == pytest.approx(
                np.max(np.abs(pc.f_x[loaded]) / pc.f_y[loaded])
            )
            assert r[name]["slip"] == (r[name]["friction"] > mu)
    flagged = {r[f]["slip"] for r in rows for f in feasibility.STANCE_NAMES}
    assert flagged == {True, False}
    assert not any(
        r[f]["slip"] for r in feasibility.table_of(series, mu=2 * max(need)) for f in ("ref", "opp")
    )


def test_stance_guess_reads_the_lifted_foot(model, planner):
    start = np.asarray(S.load("stepover").trajectory.poses[0], float)  # swing foot lifted
    assert planner.stance(start) == "ref"
    assert planner.stance(swap(start)) == "opp"
    # the hopping stepover's landing pose: both feet down (the shipped one presses the new foot
    # 6 mm into the floor, below the other)
    landing = np.asarray(S.load("stepover_hopping").trajectory.poses[5], float)
    assert planner.stance(landing) == "both"
    with pytest.raises(ValueError, match="stance must be 0"):
        planner.set_state(start, np.zeros(5), 2)
    with pytest.raises(ValueError, match="must have shape"):
        planner.set_state(start[:4], np.zeros(5), 0)


def test_plan_command(capsys):
    assert cli.main(["plan", "stepover", "--samples", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "stepover" and out["half_foot"] == pytest.approx(0.1)
    assert len(out["legs"]) == 12
    assert set(out["legs"][0]) == {"leg", "t0", "t1", "stance", "ref", "opp"}
    assert set(out["legs"][0]["ref"]) >= {"min_load", "friction", "slip"}
    assert out["mu"] == pytest.approx(1.0)  # the model's floor
    assert cli.main(["plan", "stepover", "--samples", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sum(line[:3].strip().isdigit() for line in lines) == 12


def test_plan_command_reads_the_scenarios_floor(capsys):
    """``sim.mu`` is the floor the slip flags are judged against."""
    for mu in (0.3, 3.0):
        assert cli.main(["plan", "walk", "--samples", "9", "--json", "--set", f"sim.mu={mu}"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["mu"] == pytest.approx(mu)
        slips = [r[r["stance"]]["slip"] for r in out["legs"] if r["stance"] != "both"]
        assert all(slips) if mu == 0.3 else not any(slips)


@pytest.mark.parametrize(
    "argv,message",
    [(["plan", "stand"], "has no key poses"), (["plan", "nope"], "unknown scenario")],
)
def test_plan_bad_input(capsys, argv, message):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_plan_plot(tmp_path, capsys):
    out = tmp_path / "plan.png"
    assert cli.main(["plan", "stepover", "--samples", "5", "--plot", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    capsys.readouterr()
    assert cli.main(["plan", "stepover", "--samples", "5", "--plot", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_bytes() == data  # not overwritten
    bad = tmp_path / "plan.jpg"
    assert cli.main(["plan", "stepover", "--plot", str(bad)]) == 2
    assert "must end in .png" in capsys.readouterr().err and not bad.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.png"]  # no temporary left

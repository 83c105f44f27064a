"""Hybrid simulator: each test against an independent computation (closed form, conservation
law, MuJoCo's own rigid-body integrator, or the plastic-impact formula)."""

import copy
import dataclasses
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tiltbot_mj
from tiltbot_mj import hybrid
from tiltbot_mj.hybrid import modes
from tiltbot_mj.model.analytic import AnalyticModel

AM = AnalyticModel()
P = AM.params
G = P.gravity
MTOT = P.total_mass
BENT = np.array([0.2, -0.4, 0.4, -0.4, 0.2])


def stand_q(beta=BENT, eta=0.0, alpha=0.0):
    return np.concatenate([[0.0, eta, alpha], beta])


def ang_momentum_about_com(q, qd):
    """L about the COM (CCW) from the generalized momentum p = M qd: p_alpha is the angular
    momentum about the point (xi, eta), p_xi, p_eta the linear momentum."""
    p = AM.mass_matrix(q) @ qd
    c = AM.com(q)
    return p[2] + (q[0] - c[0]) * p[1] - (q[1] - c[1]) * p[0]


def test_flight_matches_mujoco_rk4_and_conserves_energy():
    model = tiltbot_mj.load_model()
    m = copy.deepcopy(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.timestep = 1e-4
    q0 = stand_q(eta=1.0)
    qd0 = np.array([0.3, 1.0, 1.5, 2.0, -1.0, 0.5, 1.0, -2.0])
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q0, qd0
    for _ in range(5000):
        mujoco.mj_step(m, d)
    tr = hybrid.simulate(AM, q0, qd0, None, 0.5, control_dt=0.01)
    assert tr.error == "" and not tr.events
    assert np.max(np.abs(tr.q[-1] - d.qpos)) < 1e-6
    e = tr.energy
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-8


def test_flight_with_joint_torques_is_ballistic_with_constant_angular_momentum():
    # Joint torques are internal: COM parabola and L about the COM are exact invariants.
    q0 = stand_q(eta=1.0)
    qd0 = np.array([0.4, 0.5, 1.0, 0, 0, 0, 0, 0])
    law = lambda t, q, qd, z: np.array([0.05, -0.03, 0.02, 0.04, -0.01]) * np.cos(20 * t)
    tr = hybrid.simulate(AM, q0, qd0, law, 0.3)
    c0 = AM.com(q0)
    v0 = AM.com_jacobian(q0) @ qd0
    for k in range(0, len(tr.t), 50):
        t = tr.t[k]
        expect = c0 + v0 * t + np.array([0.0, -0.5 * G * t * t])
        assert np.allclose(AM.com(tr.q[k]), expect, atol=1e-9)
        assert (
            abs(ang_momentum_about_com(tr.q[k], tr.qd[k]) - ang_momentum_about_com(q0, qd0)) < 1e-9
        )


def test_drop_lands_at_closed_form_time_and_loses_the_kinetic_energy():
    h = 0.05
    q0 = stand_q(beta=np.zeros(5), eta=h)
    tr = hybrid.simulate(AM, q0, np.zeros(8), None, 0.2)
    td = [e for e in tr.events if e["kind"] == "touchdown"]
    assert len(td) == 1
    assert abs(td[0]["t"] - math.sqrt(2 * h / G)) < 1e-9
    assert (td[0]["z_from"], td[0]["z_to"]) == (0, 2)
    # Pure translation onto a flat foot: the plastic impact removes all of (1/2) m v^2.
    assert td[0]["energy_lost"] == pytest.approx(MTOT * G * h, rel=1e-8)
    assert np.all(tr.z[tr.t > td[0]["t"]] == 2)
    assert np.max(np.abs(tr.qd[-1])) < 1e-9


def _modes_at(q):
    e = AM.edge_positions(q)
    return [modes.make_tilted(k, e) for k in range(4)] + [
        modes.make_flat(f, e, float(AM.foot_angles(q)[f])) for f in (0, 1)
    ]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1.5, 1.5), min_size=8, max_size=8),
    st.lists(st.floats(-3, 3), min_size=8, max_size=8),
)
def test_impact_map_is_the_plastic_projection(qv, qdv):
    sim = hybrid.HybridSimulator(AM)
    q, qd = np.array(qv), np.array(qdv)
    M = AM.mass_matrix(q)
    T = 0.5 * qd @ M @ qd
    for mode in _modes_at(q):
        qd_plus, _ = sim.dynamics.impact(mode, q, qd)
        J = AM.edge_jacobians(q)[mode.point]
        if mode.kind == modes.FLAT:
            J = np.vstack([J, AM.foot_angle_jacobians()[mode.foot]])
        Mi = np.linalg.inv(M)
        expect = qd - Mi @ J.T @ np.linalg.solve(J @ Mi @ J.T, J @ qd)
        assert np.allclose(qd_plus, expect, atol=1e-9)
        assert np.max(np.abs(J @ qd_plus)) < 1e-9
        assert 0.5 * qd_plus @ M @ qd_plus <= T * (1 + 1e-12) + 1e-15


def test_public_impact_picks_edges_by_mode_number():
    sim = hybrid.HybridSimulator(AM)
    q = stand_q(alpha=0.1)
    qd = np.arange(8) * 0.1
    for z, k in ((3, 0), (1, 1)):  # alpha > 0: the neg edge is the left one
        J = AM.edge_jacobians(q)[k]
        assert np.max(np.abs(J @ sim.impact(q, qd, z))) < 1e-10


def test_static_standing_forces_and_zmp():
    sim = hybrid.HybridSimulator(AM)
    q = stand_q()
    mode = sim.infer_mode(q)
    assert mode.z == 2
    hold = AM.gravity(q)[3:]  # flat foot held: tau = G_b gives qdd = 0
    qdd, lam = sim.accelerations(mode, q, np.zeros(8), hold)
    assert np.max(np.abs(qdd)) < 1e-10
    assert lam[1] == pytest.approx(MTOT * G, rel=1e-12)
    assert abs(lam[0]) < 1e-10
    assert sim.zmp(mode, q, lam) == pytest.approx(AM.com(q)[0], abs=1e-12)
    # Any torque: Newton's law for the whole robot, m c_dd = f + m g.
    tau = np.array([0.3, -0.2, 0.1, 0.4, -0.1])
    qdd, lam = sim.accelerations(mode, q, np.zeros(8), tau)
    cdd = AM.com_jacobian(q) @ qdd
    assert lam[0] == pytest.approx(MTOT * cdd[0], abs=1e-10)
    assert lam[1] == pytest.approx(MTOT * (cdd[1] + G), abs=1e-10)


def test_tilt_onset_located_where_the_zmp_reaches_the_edge():
    # Straight robot, constant ankle torque: the ZMP drifts to an edge during an interval.
    tr = hybrid.simulate(
        AM, np.zeros(8), np.zeros(8), lambda t, q, qd, z: np.array([0.2, 0, 0, 0, 0]), 0.25
    )
    tilt = [e for e in tr.events if e["kind"] == "tilt"]
    assert tilt and abs(tilt[0]["t"] / 1e-3 - round(tilt[0]["t"] / 1e-3)) > 1e-6  # mid-interval
    edge_x = 0.5 * P.foot_length  # the foot is at xi = 0 when it starts to tilt
    assert tilt[0]["zmp"] == pytest.approx(edge_x, abs=1e-9)
    assert tilt[0]["z_to"] == 1  # tilted about the right (+x) edge


def test_tilted_zero_torque_conserves_energy_and_holds_the_edge():
    q0 = stand_q(beta=np.zeros(5))
    q0[2] = 0.05
    q0[1] = -np.min(AM.edge_positions(q0)[:, 1])
    tr = hybrid.simulate(AM, q0, np.zeros(8), None, 0.08)
    # The light foot rolls back flat after a while; check the tilted rows before that.
    t_end = tr.events[0]["t"] if tr.events else np.inf
    rows = tr.t < t_end
    assert tr.z[0] == 3 and np.all(tr.z[rows] == 3) and rows.sum() > 10
    e = AM.edge_positions(q0)[0]
    for q in tr.q[rows]:
        assert np.allclose(AM.edge_positions(q)[0], [e[0], 0.0], atol=1e-11)
    assert np.max(np.abs(tr.energy[rows] - tr.energy[0])) < 1e-9


def test_drift_bounded_while_standing_and_moving():
    law = lambda t, q, qd, z: (
        AM.gravity(q)[3:] + 0.05 * np.sin(10 * t) * np.array([1, -1, 1, -1, 1]) - 0.5 * qd[3:]
    )
    tr = hybrid.simulate(AM, stand_q(), np.zeros(8), law, 0.4)
    assert np.all(tr.z == 2)
    h = np.array([AM.edge_positions(q)[:2] for q in tr.q])
    assert np.max(np.abs(h[:, :, 1])) < 1e-12
    assert np.max(np.abs(h[:, 0, 0] - h[0, 0, 0])) < 1e-12
    assert np.max(np.abs(tr.q[:, 2])) < 1e-12


def test_zeno_settles_and_terminates():
    # A foot repeatedly landing on its edge (lift-off/touchdown chatter) or rocking must end
    # in a settled mode, never in an endless loop; here zeno_dt is large so every repeated
    # impact of the stance foot settles.
    q0 = stand_q(beta=np.zeros(5))
    q0[2] = 0.02
    q0[1] = 0.003 - np.min(AM.edge_positions(q0)[:, 1])
    hold = lambda t, q, qd, z: AM.gravity(q)[3:] * 0  # zero torque
    tr = hybrid.simulate(AM, q0, np.zeros(8), hold, 0.1, zeno_dt=1.0)
    kinds = [e["kind"] for e in tr.events]
    assert tr.error == ""
    assert kinds[0] == "touchdown" and "zeno_settle" in kinds
    settle = next(e for e in tr.events if e["kind"] == "zeno_settle")
    assert settle["z_to"] == 2 and settle["energy_lost"] >= 0


def test_max_events_gives_an_error_not_a_hang():
    tr = hybrid.simulate(
        AM,
        np.zeros(8),
        np.zeros(8),
        lambda t, q, qd, z: np.array([0.5, 0, 0, 0, 0]),
        0.3,
        zeno_dt=0.0,
        max_events=50,
    )
    assert "more than 50 events" in tr.error and "mode" in tr.error


def test_fall_detected_for_an_unactuated_crouch():
    tr = hybrid.simulate(AM, stand_q(), np.zeros(8), None, 2.0)
    assert tr.fell and 0 < tr.fall_time < 2.0 and tr.error == ""
    assert tr.events[-1]["kind"] == "fall"
    assert tr.t[-1] <= tr.fall_time
    # The last row is just before the fall: a knee, the hip or a foot top close to the ground.
    sim = hybrid.HybridSimulator(AM)
    assert 0 < np.min(sim.fall_heights(tr.q[-1])) < 0.05


def test_infer_mode_and_errors():
    sim = hybrid.HybridSimulator(AM)
    assert sim.infer_mode(stand_q(eta=0.1)).z == 0
    q = stand_q(beta=np.zeros(5), alpha=-0.1)
    q[1] = -np.min(AM.edge_positions(q)[:, 1])
    assert sim.infer_mode(q).z == 1  # alpha < 0: the pos edge is low, the right one
    with pytest.raises(ValueError, match="below the ground"):
        sim.infer_mode(stand_q(eta=-0.01))
    with pytest.raises(ValueError, match="shape"):
        hybrid.simulate(AM, np.zeros(7), np.zeros(8), None, 0.1)
    with pytest.raises(ValueError, match="finite"):
        hybrid.simulate(AM, np.full(8, np.nan), np.zeros(8), None, 0.1)
    with pytest.raises(TypeError, match="callable"):
        hybrid.simulate(AM, np.zeros(8), np.zeros(8), 3.0, 0.1)
    with pytest.raises(TypeError, match="unknown option"):
        hybrid.simulate(AM, np.zeros(8), np.zeros(8), None, 0.1, foo=1)


class _NoParams:
    """The analytic model's functions without its parameters."""

    def __init__(self, am):
        self._am = am

    def __getattr__(self, name):
        if name == "params":
            raise AttributeError(name)
        return getattr(self._am, name)


def test_model_without_params_is_refused_and_a_models_params_are_used():
    with pytest.raises(ValueError, match=r"no params.*AnalyticModel\.from_mjmodel\(m\)") as exc:
        hybrid.HybridSimulator(_NoParams(AM))
    assert "\n" not in str(exc.value)
    # The model's own foot height, masses and gravity (not the paper's) set the fall test,
    # the weight and the Zeno threshold derived from it.
    p = dataclasses.replace(P, foot_height=0.01, foot_mass=0.35, gravity=9.7)
    sim = hybrid.HybridSimulator(AnalyticModel(p))
    assert sim.weight == pytest.approx((4 * p.link_mass + 2 * 0.35) * 9.7, rel=1e-12)
    assert sim.options.settle_force == pytest.approx(1e-3 * sim.weight, rel=1e-12)
    # Standing flat, the reference foot's top corners (after the fall geometry's points) are
    # one foot height above the ground.
    k = len(sim.functions.fall.points)
    assert np.allclose(sim.fall_heights(stand_q())[k : k + 2], 0.01, atol=1e-12)


def test_options_are_typed_and_read_only():
    opt = hybrid.HybridOptions()
    assert dict(hybrid.DEFAULT_OPTIONS) == dataclasses.asdict(opt)
    with pytest.raises(TypeError):
        hybrid.DEFAULT_OPTIONS["mu"] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        opt.mu = 1.0
    sim = hybrid.HybridSimulator(AM, mu=0.4, zeno_dt=1e-3, settle_force=0.02)
    assert (sim.options.mu, sim.options.zeno_dt, sim.options.settle_force) == (0.4, 1e-3, 0.02)
    assert sim.options.rtol == opt.rtol and sim.options.slip_on
    with pytest.raises(TypeError, match="unknown option.*foo; known: method, rtol, atol"):
        hybrid.HybridSimulator(AM, foo=1)


# ============================================================================ double support
# (an extension of the paper's seven modes: both feet in contact, z = -1)


def aframe(a, b, c, lift=0.0):
    """Both feet flat, reference foot at the origin: link angles theta = (-a, -b, -(pi - c),
    -(pi - d)) with d such that sum(l cos theta) = -lift, i.e. the opposite ankle is ``lift``
    above ankle height (its sole ``lift`` above the ground, sole facing down)."""
    d = math.acos(math.cos(a) + math.cos(b) - math.cos(c) - lift / P.link_length)
    th = np.array([-a, -b, -(math.pi - c), -(math.pi - d)])
    beta = np.concatenate([[th[0]], np.diff(th), [-math.pi - th[3]]])
    return np.concatenate([[0.0, 0.0, 0.0], beta])


def static_double_support_torque(q):
    """Joint torques (5,) that hold q still with both feet flat and zero ankle torques: the
    statics G(q) = S tau + J^T lam (J: both feet's neg edges and angles) solved by least squares
    over (tau2, tau3, tau4, lam); independent of the simulator's KKT code."""
    ej = AM.edge_jacobians(q)
    ja = AM.foot_angle_jacobians()
    J = np.vstack([ej[0], ja[0], ej[2], ja[1]])  # (6, 8)
    S = np.zeros((8, 3))
    S[4:7] = np.eye(3)  # beta2..beta4
    A = np.hstack([S, J.T])
    x, *_ = np.linalg.lstsq(A, AM.gravity(q), rcond=None)
    assert np.allclose(A @ x, AM.gravity(q), atol=1e-12)
    return np.array([0.0, x[0], x[1], x[2], 0.0])


def mujoco_com_x(q):
    model = tiltbot_mj.load_model()
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    return float(d.subtree_com[model.body("foot_ref").id, 0])


@pytest.mark.parametrize("c", [0.8, 0.6])  # 0.8: symmetric pose; 0.6: COM off the middle
def test_double_support_stands_still_with_lever_rule_forces(c):
    q0 = aframe(0.3, 0.8, c)
    tau = static_double_support_torque(q0)
    sim = hybrid.HybridSimulator(AM)
    mode = sim.infer_mode(q0)
    assert mode.z == -1 and [p.kind for p in mode.parts] == ["flat", "flat"]
    assert sim.constraint_rank(mode, q0)[0] == 6
    seen = []
    law = lambda t, q, qd, z: (seen.append(z), tau)[1]
    tr = hybrid.simulate(AM, q0, np.zeros(8), law, 0.2)
    assert tr.error == "" and not tr.events and np.all(tr.z == -1)
    assert set(seen) == {None}  # the controller gets z = None in double support (as MuJoCo's)
    assert np.max(np.abs(tr.q - q0)) < 1e-10 and np.max(np.abs(tr.qd)) < 1e-9
    # Statics: total normal force = m g, no net tangential force, and with zero ankle torques
    # each foot's load acts under its ankle (= sole centre): the lever rule about the COM.
    f = tr.lam[-1]
    x_ref, x_opp = 0.0, float(AM.edge_positions(q0)[2:, 0].mean())
    x_com = mujoco_com_x(q0)
    n_opp = MTOT * G * (x_com - x_ref) / (x_opp - x_ref)
    assert f[:, 1].sum() == pytest.approx(MTOT * G, rel=1e-10)
    assert abs(f[:, 0].sum()) < 1e-9
    assert f[2:, 1].sum() == pytest.approx(n_opp, rel=1e-9)
    assert f[:2, 1].sum() == pytest.approx(MTOT * G - n_opp, rel=1e-9)
    if c == 0.8:
        assert f[:2, 1].sum() == pytest.approx(0.5 * MTOT * G, rel=1e-9)
    # The ZMP of double support: the centre of the normal forces = the COM's x (statics).
    assert tr.zmp[-1] == pytest.approx(x_com, abs=1e-9)


def test_double_support_impact_is_the_plastic_projection_onto_both_feet():
    sim = hybrid.HybridSimulator(AM)
    q = aframe(0.3, 0.8, 0.6)
    rng = np.random.default_rng(1)
    M = AM.mass_matrix(q)
    Mi = np.linalg.inv(M)
    e = AM.edge_positions(q)
    ej, ja = AM.edge_jacobians(q), AM.foot_angle_jacobians()
    flat0 = modes.make_flat(0, e, 0.0)
    for opp, J in (
        (modes.make_flat(1, e, 0.0), np.vstack([ej[0], ja[0], ej[2], ja[1]])),
        (modes.make_tilted(3, e), np.vstack([ej[0], ja[0], ej[3]])),
    ):
        mode = modes.make_double(opp, flat0)  # any order: the reference foot first
        assert mode.z == -1 and mode.ncon == J.shape[0] and mode.parts[0] is not opp
        for _ in range(5):
            qd = rng.normal(size=8)
            qd_plus, _ = sim.dynamics.impact(mode, q, qd)
            expect = qd - Mi @ J.T @ np.linalg.solve(J @ Mi @ J.T, J @ qd)
            assert np.allclose(qd_plus, expect, atol=1e-10)
            assert 0.5 * qd_plus @ M @ qd_plus <= 0.5 * qd @ M @ qd + 1e-15
    assert np.max(np.abs(np.vstack([ej[0], ej[2], ej[3]]) @ sim.impact(q, qd, -1))) < 1e-10


def test_double_support_singular_chain_is_reported_with_the_time():
    # Both feet flat and the four links stretched horizontally between them: the opposite
    # foot cannot move along the chain, so J (6, 8) has rank 5.
    q = np.array([0.0, 0.0, 0.0, -math.pi / 2, 0.0, 0.0, 0.0, -math.pi / 2])
    sim = hybrid.HybridSimulator(AM)
    mode = sim.mode_of_z(q, -1)
    assert sim.constraint_rank(mode, q)[0] == 5
    tr = hybrid.simulate(AM, q, np.zeros(8), None, 0.01, z0=-1)
    assert "lose rank at t = 0.000000 s" in tr.error


# Both feet flat, the opposite foot 0.22 m ahead, the COM (x = 0.05 m) over the reference foot
# (found once by a constrained minimisation of the COM's x with all joints 8 cm up).
STEP_POSE = np.array([0.0, 0.0, 0.0, 1.207, -1.688, -1.8991, 0.2641, -1.0256])


def lifted(q, dz):
    """q with beta changed (least norm, Newton) so that the opposite sole is dz above the
    ground and flat (foot angle a multiple of 2 pi)."""
    q = q.copy()
    a = AM.foot_angles(q)[1]
    target = np.array([AM.edge_positions(q)[2, 0], dz, 2 * math.pi * round(a / (2 * math.pi))])
    for _ in range(20):
        r = target - np.array([*AM.edge_positions(q)[2], AM.foot_angles(q)[1]])
        J = np.vstack([AM.edge_jacobians(q)[2], AM.foot_angle_jacobians()[1]])[:, 3:]
        q[3:] += np.linalg.lstsq(J, r, rcond=None)[0]
    return q


def ref_flat_law(q_target, kp=100.0, kd=20.0):
    """Computed torque for the reference foot held flat (the paper's (5)-(6)): tau = M_s v + N_s
    + G_s with M_s = M[3:, 3:], v = kp (beta* - beta) - kd beta_dot (kept in double support)."""

    def law(t, q, qd, z):
        v = kp * (q_target[3:] - q[3:]) - kd * qd[3:]
        return AM.mass_matrix(q)[3:, 3:] @ v + AM.bias(q, qd)[3:]

    return law


def test_swing_foot_landing_on_loaded_stance_ends_in_double_support():
    # Reference foot flat and loaded, opposite foot flat 4 mm up; the law lowers the leg onto
    # the ground. The paper's impact map would release the stance foot, whose edges would then
    # sink at once (chatter); here the landing ends in double support and stays there.
    q0 = lifted(STEP_POSE, 0.004)
    assert AM.edge_positions(q0)[2:, 1] == pytest.approx([0.004, 0.004], abs=1e-12)
    law = ref_flat_law(lifted(STEP_POSE, -0.003))  # aims 3 mm below: it lands and presses
    tr = hybrid.simulate(AM, q0, np.zeros(8), law, 0.5, mu=1.0)
    assert tr.error == "" and not tr.fell
    assert tr.z[0] == 2 and tr.z[-1] == -1
    contact = [e for e in tr.events if e["kind"] not in ("slip", "stick")]  # no friction
    # Pins (regression bounds, not physics): a landing settles in a handful of events; many
    # more would be chatter, which the Zeno rule must prevent.
    assert 1 <= len(contact) <= 8, [(e["t"], e["z_from"], e["z_to"], e["kind"]) for e in tr.events]
    assert len(tr.events) - len(contact) <= 8  # a few stick/slip switches while it settles
    td = [e for e in tr.events if e["kind"] in ("touchdown", "zeno_settle")]
    assert all(e["energy_lost"] >= -1e-12 for e in td)
    assert td[0]["z_from"] == 2 and td[0]["z_to"] == -1 and td[0]["consistent"]
    # Both soles on the ground at the end; the stance foot never left it.
    assert np.max(np.abs(AM.edge_positions(tr.q[-1])[:, 1])) < 1e-10
    assert np.max(np.abs(np.array([AM.edge_positions(q)[:2, 1] for q in tr.q]))) < 1e-10
    # MuJoCo, same start and law: in double support too at the end (classifier z = None).
    model = tiltbot_mj.load_model()
    d = mujoco.MjData(model)
    d.qpos[:] = q0
    d.qpos[1] -= 1e-5  # soft contact: sink the stance sole to its static penetration
    from tiltbot_mj.contact.classifier import ContactClassifier

    cls = ContactClassifier(model)
    for _ in range(500):
        d.ctrl[:] = law(d.time, d.qpos.copy(), d.qvel.copy(), None)
        mujoco.mj_step(model, d)
    assert cls.classify(d).z is None


@pytest.mark.slow
def test_stepover_runs_through_its_landing_in_the_hybrid_engine():
    # The stepover lands its swing foot while the old stance foot still carries weight. Before
    # double support was modelled the run chattered (thousands of Zeno settlements) into the
    # event limit. Duration: up to half a second after MuJoCo's first double support (found
    # from the scenario as it is, so a re-tuned motion is still covered).
    from tiltbot_mj.sim import rollout, scenario

    model = tiltbot_mj.load_model()
    sc = scenario.load("stepover")
    mj = rollout.run(model, sc, engine="mujoco")
    ds = np.flatnonzero(mj.z == -1)
    assert ds.size, "the stepover has no double support in MuJoCo"
    t_end = min(float(sc.sim.duration), float(mj.t[ds[0]]) + 0.5)
    sc = scenario.load("stepover", [f"sim.duration={t_end:.3f}"])
    log = rollout.run(model, sc, engine="hybrid")  # raises SimulationDiverged on an error
    assert not log.incomplete and log.t[-1] == pytest.approx(t_end)
    assert np.any(log.z == -1)
    assert len(log.events) < 300  # pin: chatter would show as thousands of events
    impacts = [e for e in log.events if "energy_lost" in e]
    assert impacts and all(e["energy_lost"] >= -1e-12 for e in impacts)


@pytest.mark.parametrize("v0", [0.1, -0.1])
def test_sliding_sole_obeys_coulomb_and_sticks_at_rest(v0):
    # The robot stands flat on the reference foot (the other 2 cm up), its joints held by the
    # computed-torque law, and starts with the whole body moving sideways at v0 on a floor of
    # low friction: the sole slides, decelerates, and sticks once at rest.
    mu = 0.05
    q0 = lifted(STEP_POSE, 0.02)
    qd0 = np.zeros(8)
    qd0[0] = v0
    tr = hybrid.simulate(AM, q0, qd0, ref_flat_law(q0), 0.4, mu=mu)
    assert tr.error == "" and not tr.fell and np.all(tr.z == 2)
    assert [(e["kind"], e["foot"]) for e in tr.events] == [("stick", 0)]
    t_stick = tr.events[0]["t"]
    f = tr.lam.sum(axis=1)  # (N, 2): total ground force on the robot, world (f_x, f_z)
    slide = np.flatnonzero(tr.t < t_stick - 1e-3)
    # Coulomb while sliding: on the cone, against the motion
    np.testing.assert_allclose(f[slide, 0], -np.sign(v0) * mu * f[slide, 1], rtol=1e-12)
    # Momentum balance from the motion alone: m (v_com(t) - v_com(0)) = integral of f_x
    m = AM.params.total_mass
    vc = np.array([AM.com_jacobian(q)[0] @ qd for q, qd in zip(tr.q, tr.qd)])
    k = slide[-1]
    impulse = np.sum(0.5 * (f[1 : k + 1, 0] + f[:k, 0]) * np.diff(tr.t[: k + 1]))  # trapezoid
    assert m * (vc[k] - vc[0]) == pytest.approx(impulse, rel=1e-3)
    # Stopping time near |v0| / (mu g) (the held joints sway a little, so not exactly)
    assert t_stick == pytest.approx(abs(v0) / (mu * AM.params.gravity), rel=0.1)
    # At rest afterwards: the sole does not move and the force is inside the cone
    after = tr.t > t_stick + 1e-3
    x = np.array([AM.edge_positions(q)[0, 0] for q in tr.q[after]])
    assert np.ptp(x) < 1e-9
    assert np.all(np.abs(f[after, 0]) <= mu * f[after, 1] + 1e-9)
    # The paper's sticking friction (slip=False): the sole never moves; the start is a
    # plastic impact that removes the sole's sideways velocity
    st = hybrid.simulate(AM, q0, qd0, ref_flat_law(q0), 0.1, mu=mu, slip=False)
    assert [e["kind"] for e in st.events] == ["initial_impact"]
    xs = np.array([AM.edge_positions(q)[0, 0] for q in st.q])
    assert np.ptp(xs) < 1e-9


@pytest.mark.slow
def test_scenario_friction_setting_selects_sliding_or_sticking_contacts():
    # sim.friction = "coulomb" (default): the hopping stepover's landing on the new foot after
    # its hop (3.06 s) has stick/slip switches; "stick" (the paper's assumption): none, the
    # cone exits are only reported.
    from tiltbot_mj.sim import rollout, scenario

    model = tiltbot_mj.load_model()
    logs = {
        f: rollout.run(
            model,
            scenario.load("stepover_hopping", ["sim.duration=3.5", f'sim.friction="{f}"']),
            engine="hybrid",
        )
        for f in ("coulomb", "stick")
    }
    kinds = {f: {e["kind"] for e in log.events} for f, log in logs.items()}
    assert {"slip", "stick"} <= kinds["coulomb"]
    assert not {"slip", "stick"} & kinds["stick"]
    assert kinds["stick"] >= {"touchdown"}

"""Hybrid simulator: each test against an independent computation (closed form, conservation
law, MuJoCo's own rigid-body integrator, or the plastic-impact formula)."""

import copy
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import tiltbot_mj
from tiltbot_mj import hybrid
from tiltbot_mj.analytic import AnalyticModel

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
        assert abs(ang_momentum_about_com(tr.q[k], tr.qd[k])
                   - ang_momentum_about_com(q0, qd0)) < 1e-9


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
    return [hybrid._make_tilted(k, e) for k in range(4)] + [
        hybrid._make_flat(f, e, float(AM.foot_angles(q)[f])) for f in (0, 1)]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=8, max_size=8),
       st.lists(st.floats(-3, 3), min_size=8, max_size=8))
def test_impact_map_is_the_plastic_projection(qv, qdv):
    sim = hybrid.HybridSimulator(AM)
    q, qd = np.array(qv), np.array(qdv)
    M = AM.mass_matrix(q)
    T = 0.5 * qd @ M @ qd
    for mode in _modes_at(q):
        qd_plus, _ = sim._impact(mode, q, qd)
        J = AM.edge_jacobians(q)[mode.point]
        if mode.kind == hybrid.FLAT:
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
    tr = hybrid.simulate(AM, np.zeros(8), np.zeros(8),
                         lambda t, q, qd, z: np.array([0.2, 0, 0, 0, 0]), 0.25)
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
    law = lambda t, q, qd, z: AM.gravity(q)[3:] + 0.05 * np.sin(10 * t) * np.array(
        [1, -1, 1, -1, 1]) - 0.5 * qd[3:]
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
    tr = hybrid.simulate(AM, np.zeros(8), np.zeros(8),
                         lambda t, q, qd, z: np.array([0.5, 0, 0, 0, 0]), 0.3,
                         zeno_dt=0.0, max_events=50)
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

"""Return-map analysis: finite-difference Jacobians on maps with known Jacobians (smooth and
piecewise smooth), the hybrid stroboscopic map against the hybrid rollout, and the walk's
section state as a fixed point on one smooth piece (its Floquet multipliers and their
convergence: tests/apps/test_commands.py, on ``tiltbot analyze walk --json``)."""

import math

import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.apps import cli
from tiltbot_mj.sim import scenario
from tiltbot_mj.studies import analyze, floquet, stroboscopic


def test_fd_jacobian_of_a_linear_map_is_exact():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4))
    b = rng.standard_normal(4)
    J = analyze.fd_jacobian(lambda x: A @ x + b, rng.standard_normal(4), eps=1e-3)
    np.testing.assert_allclose(J, A, atol=1e-10)


def test_fd_jacobian_of_the_pendulum_flow_map_matches_the_closed_form():
    # Linear pendulum th'' = -w^2 th over time T: x = (th, om) -> the rotation-like map
    # [[cos wT, sin wT / w], [-w sin wT, cos wT]], whose eigenvalues have modulus 1.
    w, T = 2.0, 0.7

    def flow(x):
        th, om = x
        return np.array(
            [
                th * math.cos(w * T) + om * math.sin(w * T) / w,
                -th * w * math.sin(w * T) + om * math.cos(w * T),
            ]
        )

    J = analyze.fd_jacobian(flow, np.zeros(2), eps=1e-4)
    exact = np.array(
        [[math.cos(w * T), math.sin(w * T) / w], [-w * math.sin(w * T), math.cos(w * T)]]
    )
    np.testing.assert_allclose(J, exact, atol=1e-8)
    lam = analyze.floquet_multipliers(J)
    np.testing.assert_allclose(np.abs(lam), 1.0, atol=1e-8)


def test_fd_jacobian_of_a_nonlinear_map_has_second_order_error():
    f = lambda x: np.array([math.sin(x[0]) * x[1], x[0] ** 3])  # noqa: E731
    x0 = np.array([0.4, -1.3])
    exact = np.array([[math.cos(0.4) * -1.3, math.sin(0.4)], [3 * 0.4**2, 0.0]])
    e1 = np.abs(analyze.fd_jacobian(f, x0, 1e-2) - exact).max()
    e2 = np.abs(analyze.fd_jacobian(f, x0, 5e-3) - exact).max()
    assert e2 < e1 / 3  # halving eps cuts the error by about 4


def test_bad_input_raises():
    with pytest.raises(ValueError):
        analyze.fd_jacobian(lambda x: x, np.array([np.nan]))
    with pytest.raises(ValueError):
        analyze.fd_jacobian(lambda x: x, np.zeros(2), eps=-1.0)
    with pytest.raises(ValueError):
        analyze.floquet_multipliers(np.zeros((2, 3)))


def test_return_map_simulation_reproduces_the_rollout():
    from tiltbot_mj.sim import rollout

    m = load_model()
    sc = scenario.load("walk", ["sim.duration=1.5"])
    rm = analyze.ReturnMap(m, sc)
    q0, qd0 = rollout.initial_state(rm.m, sc, 0)
    q0[1] -= rollout.STAND_SINK
    log = rollout.run(m, sc)
    q, qd, z, fell = rm.simulate(q0, qd0, 0.0, 1200)
    np.testing.assert_allclose(q, log.q[1200], atol=1e-12)
    np.testing.assert_allclose(qd, log.qd[1200], atol=1e-10)


def test_lift_puts_the_state_on_the_section():
    # the lifted state has the opposite sole at the section height, the toe edge where the
    # fixed point had it and at rest, and its section coordinates are the ones lifted
    import mujoco

    m = load_model()
    sc = scenario.load("walk")
    rm = analyze.ReturnMap(m, sc)
    t, q, qd, hist = analyze.find_fixed_point(rm, 2)
    rm.set_base(t, q, qd)
    x = rm.section_state(t, q, qd)[analyze.FREE] + 1e-3
    tl, ql, qdl = rm.lift(x)
    np.testing.assert_allclose(rm.section_state(tl, ql, qdl)[analyze.FREE], x, atol=1e-9)
    d = mujoco.MjData(rm.m)
    d.qpos[:] = ql
    d.qvel[:] = qdl
    mujoco.mj_forward(rm.m, d)
    assert abs(d.site("opp_sole").xpos[2] - rm.height) < 1e-9
    np.testing.assert_allclose(d.site("ref_edge_pos").xpos[[0, 2]], rm.base["toe"], atol=1e-9)
    v = np.zeros(6)
    mujoco.mj_objectVelocity(rm.m, d, mujoco.mjtObj.mjOBJ_SITE, d.site("ref_edge_pos").id, v, 0)
    np.testing.assert_allclose(v[3:][[0, 2]], rm.base["toe_vel"], atol=1e-9)


def test_structured_jacobian_steps_around_a_jump():
    # f = A x + jump where x0 > c: a piecewise affine map whose pieces have Jacobian A. The
    # structure is the side of c; x0 sits just below c, closer than eps, so the central
    # difference of coordinate 0 would measure the jump. The structured difference takes the
    # backward side there and is exact (affine pieces).
    rng = np.random.default_rng(5)
    A = rng.standard_normal((3, 3))
    c = 0.3
    jump = np.array([1.0, -2.0, 0.5])

    def evaluate(x):
        side = bool(x[0] > c)
        return A @ x + jump * side, side

    x0 = np.array([c - 2e-4, 0.1, -0.2])
    J_plain = analyze.fd_jacobian(lambda x: evaluate(x)[0], x0, 1e-3)
    assert np.abs(J_plain - A).max() > 100  # the jump / (2 eps)
    J, kinds = analyze.structured_jacobian(evaluate, x0, 1e-3, False, workers=1)
    np.testing.assert_allclose(J, A, atol=1e-10)
    assert kinds == ["backward", "central", "central"]


def test_structured_jacobian_converges_on_a_smooth_map():
    # smooth map with a known Jacobian: the error falls like eps^2 and the moduli agree
    f = lambda x: np.array([math.sin(x[0]) * x[1], x[0] ** 3 + x[1]])  # noqa: E731
    x0 = np.array([0.4, -1.3])
    exact = np.array([[math.cos(0.4) * -1.3, math.sin(0.4)], [3 * 0.4**2, 1.0]])
    ev = lambda x: (f(x), 0)  # noqa: E731
    e1 = np.abs(analyze.structured_jacobian(ev, x0, 1e-2, 0)[0] - exact).max()
    J4 = analyze.structured_jacobian(ev, x0, 2.5e-3, 0)[0]
    e4 = np.abs(J4 - exact).max()
    assert e4 < e1 / 10  # a quarter of eps cuts the error by about 16
    assert floquet.moduli_agree(np.linalg.eigvals(exact), np.linalg.eigvals(J4))
    assert not floquet.moduli_agree([2.0, 0.0], [2.5, 0.0])


@pytest.fixture(scope="module")
def walk_map():
    """The hybrid stroboscopic map of the shipped walk at the section after the approach
    (``analyze.HYBRID_CYCLES`` cycles from the standing start), built once for this module."""
    return analyze.StroboscopicMap(load_model(), scenario.load("walk"), cycle=analyze.HYBRID_CYCLES)


def _section_state(log, k) -> np.ndarray:
    return np.concatenate([log.q[k, 3:], log.qd[k, 3:]])


@pytest.mark.slow
def test_stroboscopic_map_reproduces_the_hybrid_rollout(walk_map):
    """Restarting the hybrid engine at a section (z = 2, the clock shifted to it) gives the
    rollout's state one period later: the section state (beta, beta_dot) is the whole state
    there. The map at the last section, evaluated at the rollout's state one section earlier,
    gives the rollout's state at the last section (the walk's clock is periodic, so the map
    of one section is the map of the one before)."""
    sm = walk_map
    log = sm.approach
    k = int(round(sm.t_s / sm.dt))
    k0 = k - sm.n_period
    assert log.z[k] == 2 and log.z[k0] == 2  # the automatic phase: a flat stance
    np.testing.assert_allclose(log.q[[k0, k], 1:3], 0, atol=1e-12)  # eta, alpha of a flat foot
    np.testing.assert_allclose(log.qd[[k0, k], :3], 0, atol=1e-12)  # the foot at rest
    y, _ = sm.evaluate(_section_state(log, k0))
    np.testing.assert_allclose(y, _section_state(log, k), atol=1e-9)


@pytest.mark.slow
def test_walk_section_is_a_fixed_point_on_one_smooth_piece(walk_map):
    """After the approach the section state returns to itself (a period-1 orbit; stick/slip
    switches are located to the integrator's tolerance), and states a finite-difference step
    away keep its event structure: the smooth piece of the map on which ``analyze`` takes its
    Jacobian. The Jacobian itself, its convergence between eps and eps/4 and the stability
    verdict are checked on ``tiltbot analyze walk --json`` (tests/apps/test_commands.py)."""
    sm = walk_map
    x = _section_state(sm.approach, int(round(sm.t_s / sm.dt)))
    h = 1e-6 / 4
    r = np.random.default_rng(0).standard_normal(10)
    r /= np.linalg.norm(r)
    (fx, s0), (fp, sp), (fm, sm_) = floquet._map(sm.evaluate, [x, x + h * r, x - h * r], 2)
    assert np.linalg.norm(fx - x) < 1e-5
    assert sp == s0 and sm_ == s0
    # the central difference along r is finite and small: the flow contracts
    d = (fp - fm) / (2 * h)
    assert np.all(np.isfinite(d)) and np.linalg.norm(d) < 1.0


def test_analyze_bad_engine_is_bad_input(capsys):
    assert cli.main(["analyze", "walk", "--engine", "bullet"]) == 2
    assert "--engine" in capsys.readouterr().err


@pytest.mark.slow
def test_a_periodic_cosine_scenario_has_a_section_too():
    # stand.toml is a cosine trajectory (period 1 / frequency): its loop starts at t_start;
    # the automatic phase is found in a flat stance of the reference foot
    m = load_model()
    sc = scenario.load("stand", ["sim.duration=1"])
    assert stroboscopic.loop_start(sc.trajectory_obj()) == sc.trajectory.t_start
    assert (
        stroboscopic.loop_start(scenario.load("walk").trajectory_obj())
        == scenario.load("walk").trajectory.t_start
    )  # loop_from = 0
    sm = analyze.StroboscopicMap(m, sc, phase=None, cycle=0)
    assert sm.period == pytest.approx(sc.trajectory_obj().period()) and math.isfinite(sm.period)
    assert sm.approach.z[int(round(sm.t_s / sm.dt))] == 2
    rm = analyze.ReturnMap(m, sc)
    assert rm.t_loop == sc.trajectory.t_start


def test_chord_newton_converges_and_returns_the_jacobian_at_its_last_point():
    """``floquet.newton`` on P(x) = x* + A (x - x*) + (x - x*)^2 / 2 (elementwise), whose
    Jacobian A + diag(x - x*) is known: every step uses the start's Jacobian (chord steps), the
    residual falls to rounding, and the Jacobian returned is evaluated once, at the last point."""
    rng = np.random.default_rng(2)
    n = 4
    xs = rng.normal(size=n)
    A = 0.3 * rng.normal(size=(n, n))

    def P(x):
        e = x - xs
        return xs + A @ e + 0.5 * e**2

    def J(x):
        return A + np.diag(x - xs)

    calls = []

    def jacobian(x):
        calls.append(x.copy())
        return J(x), None

    x0 = xs + 1e-3 * rng.normal(size=n)
    x, fx, res, jac, log = floquet.newton(P, jacobian, x0, P(x0), (J(x0), None), 4)
    assert len(log) >= 2 and res < 1e-12 and res == log[-1][1]
    assert np.linalg.norm(x - xs) < 1e-11
    assert len(calls) == 1 and np.array_equal(calls[0], x)
    np.testing.assert_array_equal(jac[0], J(x))
    # each chord step cuts the residual by the Jacobian's change over the steps (~1e-3 here)
    r0 = np.linalg.norm(P(x0) - x0)
    assert log[0][1] < 1e-2 * r0 and log[1][1] < 1e-2 * log[0][1]

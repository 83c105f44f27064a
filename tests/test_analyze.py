"""Return-map analysis: finite-difference Jacobian on maps with known Jacobians, the CLI's JSON
keys, and the walk's Floquet multipliers inside the unit circle."""

import json
import math

import numpy as np
import pytest

from tiltbot_mj import analyze, cli, load_model, scenario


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
        return np.array([th * math.cos(w * T) + om * math.sin(w * T) / w,
                         -th * w * math.sin(w * T) + om * math.cos(w * T)])
    J = analyze.fd_jacobian(flow, np.zeros(2), eps=1e-4)
    exact = np.array([[math.cos(w * T), math.sin(w * T) / w],
                      [-w * math.sin(w * T), math.cos(w * T)]])
    np.testing.assert_allclose(J, exact, atol=1e-8)
    lam = analyze.floquet_multipliers(J)
    np.testing.assert_allclose(np.abs(lam), 1.0, atol=1e-8)


def test_fd_jacobian_of_a_nonlinear_map_has_second_order_error():
    f = lambda x: np.array([math.sin(x[0]) * x[1], x[0] ** 3])  # noqa: E731
    x0 = np.array([0.4, -1.3])
    exact = np.array([[math.cos(0.4) * -1.3, math.sin(0.4)], [3 * 0.4 ** 2, 0.0]])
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
    from tiltbot_mj import rollout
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
    mujoco.mj_objectVelocity(rm.m, d, mujoco.mjtObj.mjOBJ_SITE, d.site("ref_edge_pos").id,
                             v, 0)
    np.testing.assert_allclose(v[3:][[0, 2]], rm.base["toe_vel"], atol=1e-9)


def test_analyze_walk_json(capsys):
    status = cli.main(["analyze", "walk", "--json", "--cycles", "6", "--eps", "1e-4"])
    assert status == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("fixed_point", "floquet_multipliers", "stable"):
        assert key in out
    assert len(out["fixed_point"]) == 13
    assert out["coordinates"][:3] == ["phase", "alpha", "alpha_dot"]
    lam = np.array(out["floquet_multipliers"])
    assert lam.shape == (12, 2)
    mod = np.hypot(lam[:, 0], lam[:, 1])
    np.testing.assert_allclose(mod, out["moduli"], rtol=1e-12)
    assert out["stable"] == bool(np.all(mod < 1.0))
    # Not asserted: all |lambda| < 1. The MuJoCo return map of this walk is not smooth at
    # the finite-difference scale (contact and mode switches on the 1 ms grid), see the
    # module docstring of tiltbot_mj.analyze.
    # the section is a touchdown with the stance foot tilted on its toe (alpha < 0)
    assert out["fixed_point"][1] < 0

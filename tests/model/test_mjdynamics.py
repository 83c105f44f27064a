"""``MujocoDynamics``: MuJoCo's rigid-body terms under the analytic model's method names, held
to the analytic model (two derivations, one from the MJCF through MuJoCo, one symbolic) at
random states, and to finite differences where it differentiates (edge Jacobians and rates)."""

import numpy as np
import pytest

from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.model.mjdynamics import MujocoDynamics, copy_model

METHODS_Q = (
    "mass_matrix",
    "gravity",
    "edge_positions",
    "edge_jacobians",
    "foot_angles",
    "sole_centres",
    "joint_positions",
    "com",
    "potential_energy",
)
METHODS_QQD = ("bias", "edge_bias", "kinetic_energy")


def _states(n=8, seed=2):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = np.r_[rng.normal(0, 0.2, 2), rng.uniform(-2.5, 2.5, 6)]
        yield q, rng.normal(0, 1.5, 8)


def test_every_term_agrees_with_the_analytic_model(model):
    mj, am = MujocoDynamics(model), AnalyticModel.from_mjmodel(model)
    for q, qd in _states():
        for name in METHODS_Q:
            np.testing.assert_allclose(
                getattr(mj, name)(q), getattr(am, name)(q), atol=1e-9, err_msg=name
            )
        for name in METHODS_QQD:
            np.testing.assert_allclose(
                getattr(mj, name)(q, qd), getattr(am, name)(q, qd), atol=1e-8, err_msg=name
            )
    np.testing.assert_allclose(mj.foot_angle_jacobians(), am.foot_angle_jacobians(), atol=1e-12)


def test_edge_jacobians_and_rates_are_the_derivatives_of_the_positions(model):
    mj = MujocoDynamics(model)
    h = 1e-6
    for q, qd in _states(3, seed=5):
        J = mj.edge_jacobians(q)
        fd = np.stack(
            [
                (mj.edge_positions(q + h * e) - mj.edge_positions(q - h * e)) / (2 * h)
                for e in np.eye(8)
            ],
            axis=-1,
        )
        np.testing.assert_allclose(J, fd, atol=1e-7)
        # d/dt (J qd) along qd at fixed qd: Jdot qd
        jdot_qd = (mj.edge_jacobians(q + h * qd) - mj.edge_jacobians(q - h * qd)) / (2 * h) @ qd
        np.testing.assert_allclose(mj.edge_bias(q, qd), jdot_qd, atol=1e-5)


def test_it_leaves_the_given_model_alone_and_copies_are_independent(model):
    before = model.opt.timestep
    m2 = copy_model(model)
    m2.opt.timestep = 0.5 * before
    assert model.opt.timestep == before
    MujocoDynamics(model).mass_matrix(np.zeros(8))
    assert model.opt.timestep == before


def test_bad_shapes_are_refused(model):
    mj = MujocoDynamics(model)
    with pytest.raises(ValueError):
        mj.mass_matrix(np.zeros(7))

"""The robot in a second rigid-body library: Pinocchio's ``crba`` and ``rnea`` on the model
that ``tiltbot_mj.model.pinocchio.from_mjmodel`` builds, against the analytic model and
MuJoCo, and the analytic model's compiled dynamics against its generated Python code."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from tiltbot_mj.model import load_model
from tiltbot_mj.model._generated import analytic_code
from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.model.pinocchio import available, from_mjmodel


def _states(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3 * np.pi, 3 * np.pi, (n, 8))
    q[:, :2] = rng.uniform(-2.0, 2.0, (n, 2))
    return q, rng.uniform(-10.0, 10.0, (n, 8))


def _pin_dynamics(pm, pd, q, qd):
    """Pinocchio's M (crba fills the upper triangle) and N + G (rnea with qdd = 0)."""
    M = pin.crba(pm, pd, q)
    M = np.triu(M) + np.triu(M, 1).T
    return M, pin.rnea(pm, pd, q, qd, np.zeros(8))


def _heavier(model):
    """A copy with other masses, inertias and centres of mass (the analytic model reads them
    through ``Params.from_mjmodel``)."""
    m = load_model()
    links = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(1, 5)]
    m.body_mass[links] *= 1.7
    m.body_inertia[links] *= 1.3
    m.body_ipos[links, 2] *= 0.8
    return m


@pytest.mark.parametrize("variant", ["shipped", "heavier"])
def test_pinocchio_agrees_with_the_analytic_model_and_mujoco(model, variant):
    m = model if variant == "shipped" else _heavier(model)
    pm, pd = from_mjmodel(m)
    am = AnalyticModel.from_mjmodel(m)
    d = mujoco.MjData(m)
    full = np.zeros((8, 8))
    q, qd = _states(200, 3)
    for qi, qdi in zip(q, qd):
        M, b = _pin_dynamics(pm, pd, qi, qdi)
        scale_m, scale_b = np.abs(M).max(), np.abs(b).max()
        assert np.abs(am.mass_matrix(qi) - M).max() <= 1e-12 * scale_m
        assert np.abs(am.bias(qi, qdi) - b).max() <= 1e-12 * scale_b
        d.qpos[:], d.qvel[:] = qi, qdi
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        assert np.abs(full - M).max() <= 1e-12 * scale_m
        assert np.abs(d.qfrc_bias - b).max() <= 1e-12 * scale_b
    # the check can fail: a model whose parameters differ is told apart
    other = AnalyticModel.from_mjmodel(model if variant == "heavier" else _heavier(model))
    assert np.abs(other.mass_matrix(q[0]) - _pin_dynamics(pm, pd, q[0], qd[0])[0]).max() > 1e-3


def test_from_mjmodel_refuses_what_it_cannot_convert(model):
    assert available()
    m = load_model()
    m.dof_armature[4] = 0.01
    with pytest.raises(ValueError, match="armature"):
        from_mjmodel(m)
    spec = mujoco.MjSpec.from_string(
        '<mujoco><worldbody><body><joint type="ball"/><geom size="0.1"/></body>'
        "</worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match="slide or hinge"):
        from_mjmodel(spec.compile())


def test_compiled_dynamics_equal_the_generated_code():
    """``AnalyticModel``'s compiled M, bias and G are the generated Python functions' numbers,
    bit for bit (the same operations in the same order), also for a strided or list input."""
    am = AnalyticModel()
    f = analytic_code.make(**{k: getattr(am.params, k) for k in analytic_code.PARAM_NAMES})
    q, qd = _states(100, 4)
    for qi, qdi in zip(q, qd):
        ql, qdl = qi.tolist(), qdi.tolist()
        np.testing.assert_array_equal(am.mass_matrix(qi).ravel(), f["mass_matrix"](ql))
        np.testing.assert_array_equal(am.bias(qi, qdi), f["bias"](ql, qdl))
        np.testing.assert_array_equal(am.gravity(qi), f["gravity"](ql))
    strided = np.repeat(q[0], 2)[::2]
    np.testing.assert_array_equal(am.mass_matrix(strided), am.mass_matrix(q[0]))
    np.testing.assert_array_equal(am.bias(list(q[0]), qd[0]), am.bias(q[0], qd[0]))

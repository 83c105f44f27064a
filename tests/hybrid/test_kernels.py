"""The hybrid engine's compiled paths against their readable references.

- ``model/_generated/analytic_kernels.py`` (the compiled twin of the generated code) returns the
  generated Python functions' numbers exactly, and is the committed ``kernel_source`` of the
  committed ``analytic_code.py``;
- ``hybrid._kernels`` (the KKT system of eq. 4 and the impact matrix) against
  tests/reference_hybrid.py (assembled row by row with numpy) in every kind of mode: each edge
  tilted, each foot flat, sliding both ways, and double support of every pair of parts;
- the same kernel on a model that is not the analytic one (``MujocoDynamics``: its functions
  evaluated in Python, :func:`hybrid._kernels.kkt_solve`).
"""

import itertools
import pathlib
import zlib

import numpy as np
import pytest
import reference_hybrid as ref

import tiltbot_mj
from tiltbot_mj import hybrid
from tiltbot_mj.hybrid.dynamics import generalized_torque
from tiltbot_mj.hybrid.modes import Mode
from tiltbot_mj.model import kernel_source
from tiltbot_mj.model._generated import analytic_code, analytic_kernels
from tiltbot_mj.model.mjdynamics import MujocoDynamics

GEN = pathlib.Path(analytic_code.__file__).parent
MU = 0.7


@pytest.fixture(scope="module")
def model():
    return tiltbot_mj.load_model()


@pytest.fixture(scope="module")
def am(model):
    return hybrid.analytic_model(model)


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-1.0, 1.0, 8)
        q[:2] *= 0.1
        yield q, rng.normal(size=8), rng.normal(size=5)


def _single(kind, point, slip=0):
    foot = point // 2
    return Mode(kind, foot=foot, point=point, z=1, slip=slip)


def _modes():
    """Every kind of part: tilted on each edge (sticking, sliding +/-), flat on each foot
    (sticking, sliding +/-); double support of every reference-foot part with every
    opposite-foot part."""
    parts = []
    for point in range(4):
        for slip in (0, 1, -1):
            parts.append(_single("tilted", point, slip))
    for foot in (0, 1):
        for slip in (0, 1, -1):
            parts.append(_single("flat", 2 * foot, slip))
    singles = list(parts)
    doubles = [
        Mode("double", z=-1, parts=(a, b))
        for a, b in itertools.product(singles, singles)
        if a.foot == 0 and b.foot == 1
    ]
    return singles + doubles


def test_compiled_analytic_functions_equal_the_generated_ones(am):
    k = am._coef
    names = ["mass_matrix", "bias", "edge_positions", "edge_jacobians", "edge_bias", "com"]
    names += ["kinetic_energy", "potential_energy", "joint_positions", "foot_angles"]
    py = analytic_code.make(**{n: float(getattr(am.params, n)) for n in analytic_code.PARAM_NAMES})
    for q, qd, _ in _states(20):
        for name in names:
            args = (q, qd) if name in ("bias", "edge_bias", "kinetic_energy") else (q,)
            a = getattr(analytic_kernels, name)(*args, k)
            b = py[name](*(x.tolist() for x in args))
            assert np.array_equal(np.asarray(a, float), np.asarray(b, float)), name


def test_committed_kernels_are_the_transform_of_the_committed_code():
    text = (GEN / "analytic_code.py").read_text()
    assert (GEN / "analytic_kernels.py").read_text() == kernel_source.kernel_source(text)


@pytest.mark.parametrize("mode", _modes(), ids=lambda m: f"{m.kind}-{m.point}-{m.slip}")
def test_compiled_kkt_solve_equals_the_reference_in_every_mode(am, mode):
    sim = hybrid.HybridSimulator(am, mu=MU)
    dyn = sim.dynamics
    for q, qd, tau in _states(3, seed=zlib.crc32(repr(mode).encode())):
        try:
            qdd_ref, x_ref = ref.solve(am, mode, q, qd, tau, MU)
        except np.linalg.LinAlgError:  # a random pose whose chain is singular
            continue
        qdd, lam = dyn.solve(mode, q.tolist(), qd.tolist(), generalized_torque(tau))
        scale = 1.0 + np.max(np.abs(qdd_ref))
        np.testing.assert_allclose(qdd, qdd_ref, rtol=0, atol=1e-9 * scale)
        # lam in the full layout: a sliding part's f_x = -slip mu f_z inserted
        np.testing.assert_allclose(
            dyn.expand(mode, x_ref), lam, rtol=0, atol=1e-9 * (1 + np.max(np.abs(x_ref)))
        )
        for friction in (True, False):
            K = dyn.kkt_matrix(mode, q.tolist(), am.mass_matrix(q), friction=friction)
            np.testing.assert_allclose(
                K, ref.kkt_matrix(am, mode, q, MU, friction), rtol=0, atol=1e-12
            )


def test_flight_solve_equals_the_reference(am):
    dyn = hybrid.HybridSimulator(am).dynamics
    for q, qd, tau in _states(5):
        qdd, lam = dyn.solve(Mode("flight"), q.tolist(), qd.tolist(), generalized_torque(tau))
        qdd_ref, _ = ref.solve(am, Mode("flight"), q, qd, tau, MU)
        np.testing.assert_allclose(qdd, qdd_ref, rtol=0, atol=1e-9 * (1 + np.max(np.abs(qdd))))
        assert lam.size == 0


def test_kernel_on_a_model_evaluated_in_python(model, am):
    """MujocoDynamics (MuJoCo's CRB, same physics): the generic kernel path, held to the
    reference on the analytic model (the two models agree to ~1e-10)."""
    md = MujocoDynamics(model)
    dyn = hybrid.HybridSimulator(md, mu=MU).dynamics
    assert dyn.fn.coef is None
    for mode in (_single("tilted", 1), _single("flat", 2, slip=1)):
        for q, qd, tau in _states(3, seed=7):
            qdd, _ = dyn.solve(mode, q.tolist(), qd.tolist(), generalized_torque(tau))
            qdd_ref, _ = ref.solve(am, mode, q, qd, tau, MU)
            np.testing.assert_allclose(qdd, qdd_ref, rtol=0, atol=1e-6 * (1 + np.max(np.abs(qdd))))


def test_singular_kkt_matrix_raises(am):
    """Double support with both parts holding the same chain singular: a LinAlgError, as
    numpy.linalg.solve gives (the simulator turns it into an error with the time)."""
    dyn = hybrid.HybridSimulator(am).dynamics
    # the fully stretched chain of straight legs: both flat feet fix the same lines
    q = np.zeros(8)
    mode = Mode("double", z=-1, parts=(_single("flat", 0), _single("flat", 2)))
    with pytest.raises(np.linalg.LinAlgError):
        dyn.solve(mode, q.tolist(), np.zeros(8).tolist(), np.zeros(8))

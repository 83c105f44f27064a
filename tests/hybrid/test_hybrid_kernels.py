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


def test_combined_right_hand_side_terms_equal_the_separate_functions(am):
    """``dynamics_terms`` (each sine and cosine once, for the KKT solve's stages) gives the
    generated M, bias, edge Jacobians and edge biases bit for bit, also at large angles."""
    k = am._coef
    fns = ("mass_matrix", "bias", "edge_jacobians", "edge_bias")
    for q, qd, _ in [*_states(20), *_states(20, seed=8)]:
        for scale in (1.0, 40.0):
            got = analytic_kernels.dynamics_terms(scale * q, scale * qd, k)
            assert len(got) == len(fns)
            for name, a in zip(fns, got):
                args = (scale * q, scale * qd) if name in ("bias", "edge_bias") else (scale * q,)
                b = getattr(analytic_kernels, name)(*args, k)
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


@pytest.mark.parametrize("mode", _modes(), ids=lambda m: f"{m.kind}-{m.point}-{m.slip}")
def test_compiled_impact_equals_the_reference_in_every_mode(am, mode):
    """The plastic impact (and the frictionless velocity projection) in one compiled call:
    [[M, -W], [J, 0]] [qd+; Lam] = [M qd-; 0], held to the reference assembly solved by numpy;
    the velocity after it satisfies the mode's velocity constraints."""
    dyn = hybrid.HybridSimulator(am, mu=MU).dynamics
    assert dyn.fn.coef is not None
    for q, qd, _ in _states(3, seed=zlib.crc32(repr(mode).encode()) + 1):
        for friction in (True, False):
            K = ref.kkt_matrix(am, mode, q, MU, friction)
            try:
                x = np.linalg.solve(
                    K, np.concatenate([am.mass_matrix(q) @ qd, np.zeros(K.shape[0] - 8)])
                )
            except np.linalg.LinAlgError:  # a random pose whose chain is singular
                continue
            qd_plus, lam = dyn.impact(mode, q, qd, friction=friction)
            scale = 1.0 + np.max(np.abs(x))
            np.testing.assert_allclose(qd_plus, x[:8], rtol=0, atol=1e-9 * scale)
            mu = MU if friction else 0.0
            np.testing.assert_allclose(
                lam, dyn.expand(mode, x[8:], mu=mu), rtol=0, atol=1e-9 * scale
            )
            J, _, _ = ref.constraint_rows(am, mode, q, qd, MU)
            np.testing.assert_allclose(J @ qd_plus, 0.0, atol=1e-9 * scale)


def test_compiled_impact_equals_the_python_impact(model, am):
    """The analytic model's compiled impact against the Python path of a model evaluated in
    Python (MuJoCo's CRB, the same physics to ~1e-10)."""
    fast = hybrid.HybridSimulator(am, mu=MU).dynamics
    slow = hybrid.HybridSimulator(MujocoDynamics(model), mu=MU).dynamics
    assert slow.fn.coef is None
    for mode in (_single("tilted", 1), _single("flat", 2, slip=1), _modes()[-1]):
        for q, qd, _ in _states(3, seed=11):
            a, la = fast.impact(mode, q, qd, friction=True)
            b, lb = slow.impact(mode, q, qd, friction=True)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-7 * (1 + np.max(np.abs(b))))
            np.testing.assert_allclose(la, lb, rtol=0, atol=1e-7 * (1 + np.max(np.abs(lb))))


def test_impact_of_non_finite_numbers_is_nan_and_singular_raises(am):
    dyn = hybrid.HybridSimulator(am).dynamics
    mode = _single("tilted", 1)
    qd_plus, lam = dyn.impact(mode, np.zeros(8), np.full(8, np.nan))
    assert np.all(np.isnan(qd_plus)) and np.all(np.isnan(lam))
    stretched = Mode("double", z=-1, parts=(_single("flat", 0), _single("flat", 2)))
    with pytest.raises(np.linalg.LinAlgError, match="singular impact matrix"):
        dyn.impact(stretched, np.zeros(8), np.zeros(8))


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


@pytest.mark.parametrize("method", ["DOP853", "RK45", "RK23"])
@pytest.mark.parametrize(
    "mode",
    [_single("tilted", 1), _single("flat", 2), _single("tilted", 0, slip=-1), Mode("flight")]
    + [Mode("double", z=-1, parts=(_single("flat", 0), _single("tilted", 3)))],
    ids=lambda m: f"{m.kind}-{m.point}-{m.slip}",
)
def test_compiled_runge_kutta_step_equals_the_python_step(am, mode, method):
    """``hybrid._kernels.rk_step`` against ``integrator._step`` on the Python flow: the same
    accepted step size, state and stages to rounding, also after rejected steps (a first step
    far too long)."""
    from tiltbot_mj.hybrid import integrator
    from tiltbot_mj.hybrid.dynamics import ModeFlow

    dyn = hybrid.HybridSimulator(am, mu=MU).dynamics
    tab = integrator.tableau(method)
    for q, qd, tau in _states(2, seed=3):
        y = np.concatenate([q, 0.1 * qd])
        flow = ModeFlow(dyn, mode, generalized_torque(tau))
        try:
            f = flow(0.0, y)
        except np.linalg.LinAlgError:
            continue
        step = flow.compiled_step(tab, 1e-9, 1e-9)
        # a step far too long: rejected and shrunk; the shrink factors come from the error
        # estimate, a sum of stages that cancel to ~1e-9 of their size, so summation order
        # moves them by up to ~1e-4: the same accepted step to that
        K1 = np.empty((tab.n + 1, 16))
        K2 = np.empty((tab.n + 1, 16))
        a = integrator._step(flow, 0.0, y, f, 0.5, 1.0, 1e-13, K1, tab, 1e-9, 1e-9)
        b = step(0.0, y, f, 0.5, 1.0, 1e-13, K2)
        assert b[0] < 0.1 and a[0] == pytest.approx(b[0], rel=1e-3)
        assert a[4] == pytest.approx(b[4], rel=1e-3)  # the next step size
        # one step of the compiled step's size: the same state and stages to rounding
        a = integrator._step(flow, 0.0, y, f, b[3], 1.0, 1e-13, K1, tab, 1e-9, 1e-9)
        assert a[3] == b[3]
        np.testing.assert_allclose(b[1], a[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(K2, K1, rtol=1e-9, atol=1e-9 * np.max(np.abs(K1)))
        # the multipliers at the new state are cached for the event functions
        _, lam, _ = flow.evaluate(b[1])
        np.testing.assert_allclose(
            lam, dyn.solve(mode, b[1][:8], b[1][8:], flow.tau_full)[1], rtol=1e-12, atol=1e-9
        )


def test_compiled_step_is_not_used_without_compiled_functions(model, am):
    from tiltbot_mj.hybrid import integrator
    from tiltbot_mj.hybrid.dynamics import ModeFlow

    tab = integrator.tableau("DOP853")
    dyn = hybrid.HybridSimulator(am).dynamics
    assert ModeFlow(dyn, Mode("flight"), np.zeros(8)).compiled_step(tab, 1e-9, 1e-9) is not None
    dyn_md = hybrid.HybridSimulator(MujocoDynamics(model)).dynamics
    assert ModeFlow(dyn_md, _single("flat", 0), np.zeros(8)).compiled_step(tab, 1e-9, 1e-9) is None


def test_a_blown_up_state_gives_nan_rates_not_an_error(am):
    """As the LAPACK solve of the Python path does: the step is then rejected and shrunk."""
    from tiltbot_mj.hybrid import _kernels

    dyn = hybrid.HybridSimulator(am).dynamics
    out = np.zeros(22)
    q = np.full(8, np.nan)
    k = _kernels.contact_rhs(
        q, np.zeros(8), np.zeros(8), am._coef, dyn.parts(_single("flat", 0)), dyn.ja, 1.0, out
    )
    assert k == 3 and np.all(np.isnan(out[8 : 16 + k]))


@pytest.mark.parametrize("n", [8, 11, 14])
def test_lu_solve_equals_numpy_solve(n):
    """``hybrid._kernels.lu_solve`` against numpy.linalg.solve on random matrices of the KKT
    sizes, also ones that need row swaps (a zero leading block, as the KKT matrix has) and
    badly scaled ones; an exactly singular matrix raises."""
    from tiltbot_mj.hybrid import _kernels

    rng = np.random.default_rng(n)
    for case in range(60):
        A = rng.normal(size=(n, n))
        if case % 3 == 1:
            A[:2, :2] = 0.0  # the pivot must come from below
        if case % 3 == 2:
            A *= np.logspace(-4, 4, n)[:, None]
        b = rng.normal(size=n)
        x_ref = np.linalg.solve(A, b)
        K, x = A.copy(), b.copy()
        _kernels.lu_solve(K, x)
        cond = np.linalg.cond(A)
        np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-14 * cond * np.max(np.abs(x_ref)))
        np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-13 * cond * np.max(np.abs(b)))
    A = rng.normal(size=(n, n))
    A[3] = A[1]
    with pytest.raises(np.linalg.LinAlgError):
        _kernels.lu_solve(A.copy(), np.ones(n))


@pytest.mark.parametrize("mode", _modes(), ids=lambda m: f"{m.kind}-{m.point}-{m.slip}")
def test_compiled_constraint_rank_equals_the_numpy_svd(am, mode):
    """``_kernels.constraint_svals`` (the analytic model's rank check) against numpy's SVD of
    ``ContactDynamics.constraints``: the same singular values to rounding, the same rank; and
    the stretched chain of straight legs in double support loses rank in both."""
    from tiltbot_mj.hybrid import _kernels

    dyn = hybrid.HybridSimulator(am).dynamics
    for q, _, _ in _states(4, seed=13):
        s_ref = np.linalg.svd(dyn.constraints(mode, q)[0], compute_uv=False)
        s = _kernels.constraint_svals(q, am._coef, dyn.parts(mode), dyn.ja)
        np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-14 * s_ref[0])
        assert dyn.constraint_rank(mode, q) == (
            int(np.sum(s_ref > 1e-8 * s_ref[0])),
            pytest.approx(s_ref[-1], rel=1e-10, abs=1e-14 * s_ref[0]),
        )
    stretched = Mode("double", z=-1, parts=(_single("flat", 0), _single("flat", 2)))
    assert dyn.constraint_rank(stretched, np.zeros(8))[0] < stretched.ncon

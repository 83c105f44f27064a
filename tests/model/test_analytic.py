"""The analytic Euler-Lagrange model against MuJoCo, against itself and against physics.

Relative agreement "to r" means max|analytic - reference| <= r * max|reference| over the entries
of one state (entries near zero are judged on the scale of the whole array).
"""

import ast
import inspect
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import tiltbot_mj
from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.model.mjcf import EDGE_SITES, Params

ROOT = pathlib.Path(__file__).resolve().parents[2]
N_STATES = 1000


def random_states(n, seed, v_max=10.0):
    """n states: any angles (several turns), base within 2 m, velocities up to v_max."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3 * np.pi, 3 * np.pi, (n, 8))
    q[:, :2] = rng.uniform(-2.0, 2.0, (n, 2))
    qd = rng.uniform(-v_max, v_max, (n, 8))
    return q, qd


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b))


@pytest.fixture(scope="module")
def am(model):
    return AnalyticModel.from_mjmodel(model)


def set_state(model, data, q, qd):
    data.qpos[:] = q
    data.qvel[:] = qd
    mujoco.mj_forward(model, data)


# --- against MuJoCo ---------------------------------------------------------------------------
def test_params_from_shipped_model_are_the_papers(model):
    assert Params.from_mjmodel(model) == Params()


def test_mass_matrix_and_bias_match_mujoco(model, data, am):
    qs, qds = random_states(N_STATES, 1)
    full = np.zeros((8, 8))
    worst_m = worst_b = 0.0
    for q, qd in zip(qs, qds):
        set_state(model, data, q, qd)
        mujoco.mj_fullM(model, data, full)
        worst_m = max(worst_m, rel_err(am.mass_matrix(q), full))
        worst_b = max(worst_b, rel_err(am.bias(q, qd), data.qfrc_bias))
    assert worst_m < 1e-10
    assert worst_b < 1e-10


def test_gravity_is_bias_at_rest(model, data, am):
    for q in random_states(50, 2)[0]:
        set_state(model, data, q, np.zeros(8))
        assert rel_err(am.gravity(q), data.qfrc_bias) < 1e-10


def test_kinematics_match_mujoco(model, data, am):
    site_ids = [model.site(n).id for n in EDGE_SITES]
    sole_ids = [model.site(n).id for n in ("ref_sole", "opp_sole")]
    joint_ids = [model.joint(f"beta{i}").id for i in range(1, 6)]
    foot_ids = [model.body(n).id for n in ("foot_ref", "foot_opp")]
    jacp, jacr = np.zeros((3, 8)), np.zeros((3, 8))
    qs, qds = random_states(N_STATES, 3)
    for q, qd in zip(qs, qds):
        set_state(model, data, q, qd)
        np.testing.assert_allclose(
            am.edge_positions(q), data.site_xpos[site_ids][:, [0, 2]], rtol=0, atol=1e-12
        )
        jac = am.edge_jacobians(q)
        for k, sid in enumerate(site_ids):
            mujoco.mj_jacSite(model, data, jacp, None, sid)
            np.testing.assert_allclose(jac[k], jacp[[0, 2]], rtol=0, atol=1e-10)
        np.testing.assert_allclose(
            am.sole_centres(q), data.site_xpos[sole_ids][:, [0, 2]], rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(
            am.joint_positions(q), data.xanchor[joint_ids][:, [0, 2]], rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(am.com(q), data.subtree_com[0, [0, 2]], rtol=0, atol=1e-12)
        mujoco.mj_jacSubtreeCom(model, data, jacp, 0)
        np.testing.assert_allclose(am.com_jacobian(q), jacp[[0, 2]], rtol=0, atol=1e-10)
        # foot angles: the body's local x axis is R(angle)(1, 0); hinge axes are -y
        angles = am.foot_angles(q)
        for k, bid in enumerate(foot_ids):
            xmat = data.xmat[bid].reshape(3, 3)
            np.testing.assert_allclose(
                [np.cos(angles[k]), np.sin(angles[k])], xmat[[0, 2], 0], rtol=0, atol=1e-12
            )
            mujoco.mj_jacBody(model, data, None, jacr, bid)
            np.testing.assert_array_equal(am.foot_angle_jacobians()[k], -jacr[1])
    assert am.foot_angles(qs[0])[1] == pytest.approx(qs[0][2:].sum() + np.pi, abs=1e-12)


def test_edge_bias_matches_mj_jacdot_and_finite_differences(model, data, am):
    site_ids = [model.site(n).id for n in EDGE_SITES]
    jdot = np.zeros((3, 8))
    h = 1e-6
    qs, qds = random_states(200, 4)
    for q, qd in zip(qs, qds):
        set_state(model, data, q, qd)
        jqd = am.edge_bias(q, qd)
        for k, sid in enumerate(site_ids):
            mujoco.mj_jacDot(model, data, jdot, None, data.site_xpos[sid], model.site_bodyid[sid])
            ref = (jdot @ qd)[[0, 2]]
            assert np.max(np.abs(jqd[k] - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref)))
        # d/dt J along the motion, by a central difference of the analytic Jacobian
        fd = (am.edge_jacobians(q + h * qd) - am.edge_jacobians(q - h * qd)) / (2 * h) @ qd
        assert rel_err(jqd, fd) < 1e-6


def test_energies_match_mujoco():
    model = tiltbot_mj.load_model()
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    data = mujoco.MjData(model)
    am = AnalyticModel.from_mjmodel(model)
    for q, qd in zip(*random_states(200, 5)):
        set_state(model, data, q, qd)
        assert am.potential_energy(q) == pytest.approx(data.energy[0], rel=1e-12, abs=1e-12)
        assert am.kinetic_energy(q, qd) == pytest.approx(data.energy[1], rel=1e-12)
        # U from the body velocities equals 1/2 qd^T M qd from the (separately generated) M
        assert am.kinetic_energy(q, qd) == pytest.approx(
            0.5 * qd @ am.mass_matrix(q) @ qd, rel=1e-12
        )


def test_dynamics_match_mujoco_in_flight():
    model = tiltbot_mj.load_model()
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    data = mujoco.MjData(model)
    am = AnalyticModel.from_mjmodel(model)
    rng = np.random.default_rng(6)
    for q, qd in zip(*random_states(200, 6)):
        tau = rng.uniform(-3, 3, 5)
        data.ctrl[:] = tau
        set_state(model, data, q, qd)
        assert rel_err(am.dynamics(q, qd, tau), data.qacc) < 1e-9


def perturbed_model():
    """A tiltbot whose every planar parameter differs from the paper's, with the foot's centre
    of mass off its mid-height so that foot_com and foot_height - foot_com differ."""
    model = tiltbot_mj.load_model()
    link_length, foot_height, foot_half = 0.23, 0.012, 0.13
    links = [model.body(f"link{i}").id for i in range(1, 5)]
    feet = [model.body(n).id for n in ("foot_ref", "foot_opp")]
    for b in links:
        model.body_mass[b] = 0.151
        model.body_ipos[b] = [0, 0, 0.087]
        model.body_inertia[b] = [6.1e-4] * 3
    for b in links[1:]:
        model.body_pos[b] = [0, 0, link_length]
    model.body_pos[links[0]] = [0, 0, foot_height]
    model.body_pos[feet[1]] = [0, 0, link_length + foot_height]
    model.jnt_pos[model.joint("beta5").id] = [0, 0, foot_height]
    for b in feet:
        model.body_mass[b] = 0.41
        model.body_ipos[b] = [0, 0, 0.0041]
        model.body_inertia[b] = [1.7e-3] * 3
    for name in EDGE_SITES:
        sid = model.site(name).id
        model.site_pos[sid] = [np.sign(model.site_pos[sid][0]) * foot_half, 0, 0]
    model.opt.gravity[:] = [0, 0, -9.7]
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    return model, data


def test_parameters_enter_symbolically():
    """Parameters come from the compiled model: a perturbed model still agrees with MuJoCo."""
    model, data = perturbed_model()
    params = Params.from_mjmodel(model)
    assert params.link_length == 0.23 and params.foot_com == 0.0041 and params.gravity == 9.7
    am = AnalyticModel.from_mjmodel(model)
    site_ids = [model.site(n).id for n in EDGE_SITES]
    full = np.zeros((8, 8))
    for q, qd in zip(*random_states(100, 7)):
        set_state(model, data, q, qd)
        mujoco.mj_fullM(model, data, full)
        assert rel_err(am.mass_matrix(q), full) < 1e-10
        assert rel_err(am.bias(q, qd), data.qfrc_bias) < 1e-10
        np.testing.assert_allclose(
            am.edge_positions(q), data.site_xpos[site_ids][:, [0, 2]], rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(am.com(q), data.subtree_com[0, [0, 2]], rtol=0, atol=1e-12)


# --- physics without MuJoCo -------------------------------------------------------------------
def test_mass_matrix_symmetric_positive_definite():
    am = AnalyticModel()
    for q in random_states(200, 8)[0]:
        m = am.mass_matrix(q)
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0
        # translation block: the total mass, as for any free body
        np.testing.assert_allclose(m[:2, :2], Params().total_mass * np.eye(2), rtol=1e-14)


def coriolis_matrix(am, q, qd):
    """C(q, qd) with C qd = N, from the generated N alone: N(q, .) = Gamma(., .) is quadratic in
    qd, so the polarization C[:, j] = (N(qd + e_j) - N(qd - e_j)) / 4 = Gamma(qd, e_j) is exact
    and is the Christoffel-symbol C (Gamma symmetric in its two velocity slots)."""
    g = am.gravity(q)
    eye = np.eye(8)
    return np.column_stack([((am.bias(q, qd + e) - g) - (am.bias(q, qd - e) - g)) / 4 for e in eye])


def test_mdot_minus_2c_is_skew_symmetric():
    """Mdot from a finite difference of the generated M, C from the generated N: their
    skew-symmetry ties N to M (a wrong Coriolis term breaks it)."""
    am = AnalyticModel()
    h = 1e-6
    for q, qd in zip(*random_states(50, 9)):
        c = coriolis_matrix(am, q, qd)
        n = am.bias(q, qd) - am.gravity(q)
        assert rel_err(c @ qd, n) < 1e-12
        mdot = (am.mass_matrix(q + h * qd) - am.mass_matrix(q - h * qd)) / (2 * h)
        s = mdot - 2 * c
        assert np.max(np.abs(s + s.T)) < 1e-7 * np.max(np.abs(s))
        assert abs(qd @ s @ qd) < 1e-7 * np.max(np.abs(s)) * (qd @ qd)


def test_gravity_is_gradient_of_potential():
    am = AnalyticModel()
    h = 1e-6
    for q in random_states(50, 10)[0]:
        grad = [
            (am.potential_energy(q + h * e) - am.potential_energy(q - h * e)) / (2 * h)
            for e in np.eye(8)
        ]
        assert rel_err(am.gravity(q), grad) < 1e-7


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_energy_conserved_and_com_ballistic_in_free_flight(seed):
    """Zero torque, 1 s of flight from a random state (velocities up to 10 rad/s)."""
    am = AnalyticModel()
    q0, qd0 = (a[0] for a in random_states(1, seed))
    q0[1] = 1.0

    def rhs(_, y):
        return np.concatenate([y[8:], am.dynamics(y[:8], y[8:], np.zeros(5))])

    ts = np.linspace(0.0, 1.0, 21)
    sol = solve_ivp(
        rhs,
        (0.0, 1.0),
        np.concatenate([q0, qd0]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=ts,
    )
    assert sol.success
    energy = [am.kinetic_energy(y[:8], y[8:]) + am.potential_energy(y[:8]) for y in sol.y.T]
    u0 = am.kinetic_energy(q0, qd0)
    # drift relative to the kinetic energy (stricter than relative to U + V)
    assert np.max(np.abs(np.array(energy) - energy[0])) < 1e-8 * u0
    # internal torques cannot move the centre of mass: it flies a parabola under gravity
    com0 = am.com(q0)
    vcom0 = am.com_jacobian(q0) @ qd0
    for t, y in zip(sol.t, sol.y.T):
        ballistic = com0 + vcom0 * t + np.array([0.0, -0.5 * Params().gravity * t * t])
        np.testing.assert_allclose(am.com(y[:8]), ballistic, rtol=0, atol=1e-9)


# --- code and interface -----------------------------------------------------------------------
@pytest.mark.slow  # a full symbolic derivation: about a minute, several on a busy machine
def test_generated_code_equals_a_fresh_derivation():
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "derive_analytic.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert res.returncode == 0, res.stdout + res.stderr


_MJ_PREFIXES = ("mj_", "mju_", "mjv_", "mjr_", "mjt", "mjs", "Mj")


def _mujoco_uses(source: str) -> list[str]:
    """Every import of mujoco and every name or attribute that spells a MuJoCo name
    (``mujoco``, ``mj_*``, ``mju_*``, ``MjData``...) in Python ``source``."""
    uses = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            uses += [a.name for a in node.names if a.name.split(".")[0] == "mujoco"]
        elif isinstance(node, ast.ImportFrom):
            if (node.module or "").split(".")[0] == "mujoco":
                uses.append(f"from {node.module}")
            uses += [
                a.name for a in node.names if a.name == "mujoco" or a.name.startswith(_MJ_PREFIXES)
            ]
        elif isinstance(node, ast.Name) and (
            node.id == "mujoco" or node.id.startswith(_MJ_PREFIXES)
        ):
            uses.append(node.id)
        elif isinstance(node, ast.Attribute) and node.attr.startswith(_MJ_PREFIXES):
            uses.append(node.attr)
    return uses


def _analytic_modules():
    from tiltbot_mj.model import analytic
    from tiltbot_mj.model._generated import analytic_code

    return analytic, analytic_code


def test_the_scan_for_mujoco_finds_every_form_of_use():
    for src in (
        "import mujoco",
        "import mujoco.viewer as v",
        "from mujoco import MjData",
        "from mujoco import mj_forward as f",
        "from x import mujoco",
        "d = MjData(m)",
        "mj_step(m, d)",
        "x = lib.mj_fullM",
        "y = mujoco.rollout",
    ):
        assert _mujoco_uses(src), src
    assert (
        _mujoco_uses("from tiltbot_mj.model.mjcf import NU, Params\nParams.from_mjmodel(m)") == []
    )


def test_analytic_modules_do_not_refer_to_mujoco():
    """Neither the analytic model nor its generated code imports or names anything of MuJoCo,
    and none of their module-level names is a MuJoCo object (an alias imported from
    elsewhere would show here)."""
    for mod in _analytic_modules():
        assert _mujoco_uses(inspect.getsource(mod)) == [], mod.__name__
        for name, value in vars(mod).items():
            owner = (
                value.__name__
                if inspect.ismodule(value)
                else getattr(value, "__module__", None) or ""
            )
            assert not str(owner).startswith("mujoco"), (mod.__name__, name, owner)


def _mujoco_calls(fn) -> list[str]:
    """Run ``fn()`` under a profiler; the MuJoCo functions it called (compiled or Python)."""
    mj_dir = str(pathlib.Path(mujoco.__file__).parent)
    calls = []

    def profile(frame, event, arg):
        if event == "c_call" and str(getattr(arg, "__module__", None) or "").startswith("mujoco"):
            calls.append(arg.__name__)
        elif event == "call" and frame.f_code.co_filename.startswith(mj_dir):
            calls.append(frame.f_code.co_name)

    sys.setprofile(profile)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return calls


def test_no_mujoco_calls_at_evaluation_time(model):
    am = AnalyticModel.from_mjmodel(model)
    q, qd = (a[0] for a in random_states(1, 12))

    def evaluate():
        am.mass_matrix(q), am.bias(q, qd), am.gravity(q), am.dynamics(q, qd, np.ones(5))
        am.edge_positions(q), am.edge_jacobians(q), am.edge_bias(q, qd), am.sole_centres(q)
        am.foot_angles(q), am.foot_angle_jacobians(), am.joint_positions(q), am.com(q)
        am.com_jacobian(q), am.kinetic_energy(q, qd), am.potential_energy(q)

    d = mujoco.MjData(model)
    assert "mj_forward" in _mujoco_calls(lambda: mujoco.mj_forward(model, d))  # it can see one
    assert _mujoco_calls(evaluate) == []


def test_no_sympy_at_evaluation_time():
    code = (
        "import sys, numpy as np; from tiltbot_mj.analytic import AnalyticModel; "
        "am = AnalyticModel(); am.bias(np.zeros(8), np.ones(8)); "
        "assert 'sympy' not in sys.modules, 'sympy imported'"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert res.returncode == 0, res.stderr


def test_shapes_and_types():
    am = AnalyticModel()
    q, qd = (a[0] for a in random_states(1, 13))
    for arr, shape in [
        (am.mass_matrix(q), (8, 8)),
        (am.bias(q, qd), (8,)),
        (am.gravity(q), (8,)),
        (am.edge_positions(q), (4, 2)),
        (am.edge_jacobians(q), (4, 2, 8)),
        (am.edge_bias(q, qd), (4, 2)),
        (am.sole_centres(q), (2, 2)),
        (am.foot_angles(q), (2,)),
        (am.foot_angle_jacobians(), (2, 8)),
        (am.joint_positions(q), (5, 2)),
        (am.com(q), (2,)),
        (am.com_jacobian(q), (2, 8)),
        (am.dynamics(q, qd, np.zeros(5)), (8,)),
    ]:
        assert arr.shape == shape and arr.dtype == np.float64
    assert isinstance(am.kinetic_energy(q, qd), float)
    assert isinstance(am.potential_energy(q), float)
    # lists and integer arrays are accepted and give the same numbers
    np.testing.assert_array_equal(am.mass_matrix(list(q)), am.mass_matrix(q))
    np.testing.assert_array_equal(am.gravity(np.zeros(8, dtype=int)), am.gravity(np.zeros(8)))


@pytest.mark.parametrize(
    "bad, exc, text",
    [
        (np.zeros(7), ValueError, "shape (8,)"),
        (np.zeros((8, 1)), ValueError, "shape (8,)"),
        (np.array([0, 0, np.nan, 0, 0, 0, 0, 0]), ValueError, "finite"),
        (np.array([np.inf] + [0] * 7), ValueError, "finite"),
        ("abcdefgh", TypeError, "real numbers"),
        (np.zeros(8, dtype=complex), TypeError, "real numbers"),
        ([None] * 8, ValueError, "finite"),
    ],
)
def test_bad_input_raises_one_line_error(bad, exc, text):
    am = AnalyticModel()
    for call in (
        lambda: am.mass_matrix(bad),
        lambda: am.bias(np.zeros(8), bad),
        lambda: am.edge_bias(bad, np.zeros(8)),
    ):
        with pytest.raises(exc) as info:
            call()
        assert text in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(ValueError, match=r"tau5 must have shape \(5,\)"):
        am.dynamics(np.zeros(8), np.zeros(8), np.zeros(8))


def test_bad_params_raise():
    with pytest.raises(TypeError, match="Params"):
        AnalyticModel({"link_length": 0.2})
    with pytest.raises(ValueError, match="link_mass"):
        AnalyticModel(Params(link_mass=float("nan")))

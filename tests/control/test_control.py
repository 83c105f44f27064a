"""Computed torque, ZMP prediction and the ZMP filter: against forward dynamics, MuJoCo and
closed-form projections. The compiled law (tiltbot_mj.control._kernels) is tested directly where
it has a meaning of its own, and through Controller / ZmpFilter; the numpy reference of
reference_control.py is tested here against MuJoCo (tests/control/test_kernels.py then holds the kernel
to it)."""

import dataclasses
import math

import hypothesis.strategies as st
import mujoco
import numpy as np
import pytest
import reference_control as R
import scipy.optimize
from hypothesis import given, settings

from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.contact.zmp import ZmpMeter
from tiltbot_mj.control import _kernels as K
from tiltbot_mj.control import controller as C
from tiltbot_mj.control.trajectories import CosineTrajectory
from tiltbot_mj.sim import rollout

PENETRATION = 2.5e-4  # m, about the static penetration of a standing foot
# Poses in which the reference foot can tilt about its left edge (z = 3) and the opposite foot
# can stand or tilt (z = 5, 6).
BETA_A = np.array([-0.58, -0.8, 0.1, 0.26, -0.5])
BETA_B = np.array([0.21, 0.14, -0.27, 0.3, 0.11])
SWAY_OFFSET = np.array([0.0, 0.2, -0.4, 0.2, 0.0])


# ---------------------------------------------------------------------------------- helpers


def place(model, data, foot, beta, tilt=0.0, edge="left"):
    """``foot`` on the ground at x = 0, flat (tilt 0) or turned by ``tilt`` about ``edge``."""
    beta = np.asarray(beta, dtype=float)
    mujoco.mj_resetData(model, data)
    data.qpos[3:] = beta
    data.qpos[2] = tilt if foot == "ref" else np.pi - beta.sum() + tilt
    mujoco.mj_kinematics(model, data)
    p = data.site_xpos[[model.site(f"{foot}_edge_{s}").id for s in ("neg", "pos")]]
    if tilt == 0.0:
        target = data.site_xpos[model.site(f"{foot}_sole").id]
    else:
        target = p[np.argmin(p[:, 0])] if edge == "left" else p[np.argmax(p[:, 0])]
    data.qpos[0] -= target[0]
    data.qpos[1] -= target[2] + PENETRATION
    mujoco.mj_forward(model, data)


def mj_rows(model, data, foot, kind):
    """Constraint rows and Jdot qd of a mode, from mj_jacSite / mj_jacDot (independent of
    tiltbot_mj.control and of reference_control)."""
    if kind == "flight":
        return np.zeros((0, 8)), np.zeros(0)
    if kind == "flat":
        site = model.site(f"{foot}_sole").id
    else:
        ids = [model.site(f"{foot}_edge_{s}").id for s in ("neg", "pos")]
        x = data.site_xpos[ids, 0]
        site = ids[int(np.argmin(x))] if kind == "edge_left" else ids[int(np.argmax(x))]
    jacp = np.zeros((3, 8))
    jacr = np.zeros((3, 8))
    mujoco.mj_jacSite(model, data, jacp, jacr, site)
    dp = np.zeros((3, 8))
    dr = np.zeros((3, 8))
    mujoco.mj_jacDot(model, data, dp, dr, data.site_xpos[site], model.site_bodyid[site])
    rows = [jacp[0], jacp[2]]
    jd = [dp[0] @ data.qvel, dp[2] @ data.qvel]
    if kind == "flat":
        rows.append(-jacr[1])  # CCW angle rate: rotation about -y
        jd.append(-dr[1] @ data.qvel)
    return np.array(rows), np.array(jd)


def forward_constrained(M, bias, Jc, jd, tau):
    """Forward dynamics with constraints: [[M, -Jc^T], [Jc, 0]] [qdd; lam] = [S^T tau - bias;
    -jd]; returns qdd (8,), lam (k,)."""
    k = Jc.shape[0]
    K = np.zeros((8 + k, 8 + k))
    K[:8, :8] = M
    K[:8, 8:] = -Jc.T
    K[8:, :8] = Jc
    rhs = np.concatenate((np.concatenate((np.zeros(3), tau)) - bias, -jd))
    sol = np.linalg.solve(K, rhs)
    return sol[:8], sol[8:]


def mass_bias(model, data):
    M = np.zeros((8, 8))
    mujoco.mj_fullM(model, data, M)
    return M, data.qfrc_bias.copy()


def random_state(model, data, rng):
    data.qpos[:] = rng.normal(scale=0.5, size=8)
    data.qvel[:] = rng.normal(scale=1.0, size=8)
    mujoco.mj_forward(model, data)


def hold(beta):
    return CosineTrajectory(beta, np.zeros(5), 1.0, 0.0)


class _Recording:
    """A controller wrapper for :func:`tiltbot_mj.sim.rollout.closed_loop`: optionally forces
    the mode the controller is told (``z_override``) and keeps each step's ``last``."""

    def __init__(self, ctrl, z_override):
        self.ctrl, self.z_override, self.steps = ctrl, z_override, []

    @property
    def last(self):
        return self.ctrl.last

    def step(self, t, data, z):
        tau = self.ctrl.step(t, data, z if self.z_override is None else self.z_override)
        self.steps.append(self.ctrl.last)
        return tau


def closed_loop(model, ctrl, data, t_end, z_override=None):
    """The rollout's own loop (``rollout.closed_loop``) from ``data``'s state to ``t_end``, at
    the model's timestep, every row integrated; arrays per row: the state at ``t`` (``alpha``,
    ``beta``), the mode and ZMP classified there, the controller's output and ``err`` =
    max |beta - beta_d(t)|."""
    dt = model.opt.timestep
    t = data.time + dt * np.arange(int(round((t_end - data.time) / dt)))
    rec = _Recording(ctrl, z_override)
    run = rollout.closed_loop(model, data, rec, t, nstep=1, forward_last=False)
    log, last = run.log, rec.steps[: len(run.log.t)]
    beta_d = np.array([ctrl.trajectory(float(tk))[0] for tk in log.t]).reshape(-1, 5)
    return {
        "t": log.t,
        "z": log.z,
        "alpha": log.q[:, 2],
        "zmp": log.zmp,
        "bounds": log.zmp_bounds,
        "active": log.filter_active,
        "error_norm": np.array([s.error_norm for s in last]),
        "beta": log.q[:, 3:],
        "beta_d": beta_d,
        "err": np.abs(log.q[:, 3:] - beta_d).max(axis=1),
        "diverged": log.incomplete,
    }


# ------------------------------------------------------------ pure core: computed torque


@pytest.mark.parametrize(
    "foot,kind",
    [
        (None, "flight"),
        ("ref", "edge_left"),
        ("ref", "edge_right"),
        ("ref", "flat"),
        ("opp", "edge_left"),
        ("opp", "flat"),
    ],
)
def test_inverse_dynamics_gives_beta_dd_equal_v_under_constraints(model, data, foot, kind):
    rng = np.random.default_rng(7)
    for _ in range(5):
        random_state(model, data, rng)
        M, bias = mass_bias(model, data)
        Jc, jd = mj_rows(model, data, foot, kind)
        v = rng.normal(scale=5.0, size=5)
        tau, qdd, lam = R.inverse_dynamics(M, bias, Jc, jd, v)
        qdd_f, lam_f = forward_constrained(M, bias, Jc, jd, tau)
        np.testing.assert_allclose(qdd_f[3:], v, atol=1e-9 * (1 + np.abs(v).max()))
        np.testing.assert_allclose(qdd_f, qdd, atol=1e-8)
        np.testing.assert_allclose(lam_f, lam, atol=1e-8)


def test_reference_foot_flat_is_the_paper_form(model, data):
    rng = np.random.default_rng(3)
    random_state(model, data, rng)
    M, bias = mass_bias(model, data)
    v = rng.normal(size=5)
    Jc = np.hstack((np.eye(3), np.zeros((3, 5))))
    paper = M[3:, 3:] @ v + bias[3:]
    np.testing.assert_allclose(
        R.inverse_dynamics(M, bias, Jc, np.zeros(3), v)[0], paper, atol=1e-12
    )
    rows, jd = K.new_rows()
    rows[2, 2] = 1.0
    tau = np.empty(5)
    K.computed_torque(K.FLAT, 0, M, bias, rows, jd, v, tau)  # the compiled law, z = 2
    np.testing.assert_allclose(tau, paper, rtol=1e-14, atol=1e-14)


def test_point_jacobian_matches_mujoco(model, data):
    rng = np.random.default_rng(11)
    hinges = [model.joint(n).id for n in ("alpha", "beta1", "beta2", "beta3", "beta4", "beta5")]
    for _ in range(5):
        random_state(model, data, rng)
        anchors = data.xanchor[hinges][:, ::2]
        for site, n in (("ref_edge_neg", 1), ("ref_sole", 1), ("opp_edge_pos", 6), ("opp_sole", 6)):
            sid = model.site(site).id
            jacp = np.zeros((3, 8))
            mujoco.mj_jacSite(model, data, jacp, None, sid)
            dp = np.zeros((3, 8))
            mujoco.mj_jacDot(model, data, dp, None, data.site_xpos[sid], model.site_bodyid[sid])
            J, jd = R.point_jacobian(anchors, data.site_xpos[sid][::2], data.qvel, n)
            np.testing.assert_allclose(J, jacp[::2], atol=1e-12)
            np.testing.assert_allclose(jd, (dp @ data.qvel)[::2], atol=1e-12)
            # the compiled rows (the product's path)
            Jk, jdk = K.new_rows()
            p = data.site_xpos[sid]
            K.point_rows(data.qvel, data.xanchor, p[0], p[2], n, Jk, jdk)
            np.testing.assert_allclose(Jk[:2], jacp[::2], atol=1e-12)
            np.testing.assert_allclose(jdk[:2], (dp @ data.qvel)[::2], atol=1e-12)


@pytest.mark.parametrize("z", [0, 1, 2, 3, 4, 5, 6, None])
def test_controller_torque_tracks_v_in_every_mode(model, data, z):
    """ctrl.step's structured solves vs constrained forward dynamics with MuJoCo's Jacobians."""
    rng = np.random.default_rng(5)
    random_state(model, data, rng)
    traj = CosineTrajectory(rng.normal(scale=0.3, size=5), rng.normal(scale=0.2, size=5), 1.3, 0.4)
    ctrl = C.Controller(model, traj, correction=False)
    tau = ctrl.step(0.2, data, z)
    foot, kind = {0: (None, "flight"), None: ("ref", "flat")}.get(z, (None, None))
    if kind is None:
        foot = "ref" if z <= 3 else "opp"
        kind = {1: "edge_right", 2: "flat", 3: "edge_left"}[z if z <= 3 else z - 3]
    M, bias = mass_bias(model, data)
    Jc, jd = mj_rows(model, data, foot, kind)
    qdd, _ = forward_constrained(M, bias, Jc, jd, tau)
    np.testing.assert_allclose(qdd[3:], ctrl.last.beta_dd, atol=1e-8)
    # the nominal law (6)
    b, bd, bdd = traj(0.2)
    v_n = bdd + 40.0 * (bd - data.qvel[3:]) + 400.0 * (b - data.qpos[3:])
    np.testing.assert_allclose(ctrl.last.beta_dd_nominal, v_n, atol=1e-12)


def test_state_call_equals_step_and_double_support_holds_last_stance(model, data):
    rng = np.random.default_rng(2)
    traj = CosineTrajectory(np.zeros(5), 0.1 * np.ones(5), 1.0, 0.0)
    a = C.Controller(model, traj)
    b = C.Controller(model, traj)
    for _ in range(10):
        random_state(model, data, rng)
        for z in (3, None, 5, None, 0, 2):  # bit for bit: __call__ runs only the parts of the
            # forward pass that the step reads
            u = a(0.3, data.qpos, data.qvel, z)
            np.testing.assert_array_equal(u, b.step(0.3, data, z))
    # double support: the last single-support stance foot is held flat
    c = C.Controller(model, traj)
    c.step(0.1, data, None)
    assert c.last.constraints == "ref_flat"
    c.step(0.1, data, 6)
    c.step(0.1, data, -1)
    assert c.last.constraints == "opp_flat"
    assert math.isnan(c.last.zmp_predicted) and np.all(np.isnan(c.last.bounds))


@pytest.mark.parametrize("rule", C.DOUBLE_SUPPORT_RULES)
def test_compiled_call_equals_the_state_call(model, data, rule):
    """``K.state_torque`` with ``compiled_call``'s arguments (MuJoCo's forward pass
    called from compiled code) gives ``Controller.__call__``'s torques and output bit for bit
    in every mode, a shifted clock included; ``compiled_done`` then leaves the controller as
    the calls do (``last``, saturation count, the foot held in double support)."""
    rng = np.random.default_rng(4)
    traj = CosineTrajectory(np.zeros(5), 0.1 * np.ones(5), 1.0, 0.0)
    kw = dict(double_support=rule, torque_limit=3.0)
    a, b = C.Controller(model, traj, **kw), C.Controller(model, traj, **kw)
    n_sat = 0
    for i in range(8):
        random_state(model, data, rng)
        for z in (3, -1, 5, 1, 0, 2, 6, 4, -1):
            t = 0.3 + 0.01 * i
            u = a(t + 0.5, data.qpos, data.qvel, z)
            got = C.compiled_call(C.ShiftedClock(b, 0.5), z)
            assert got is not None and got[0] is b and got[1] == 0.5
            kind, foot, stable, args = got[2:]
            out = np.empty(K.OUT_SIZE)
            used = K.state_torque(t + 0.5, kind, foot, stable, data.qpos.copy(),
                                         data.qvel.copy(), *args, out)  # fmt: skip
            n_sat += a.last.saturated
            C.compiled_done(b, t + 0.5, z, out, used, int(a.last.saturated))
            np.testing.assert_array_equal(out[K.TAU : K.TAU + 5], u)
            la, lb = a.last, b.last
            for x, y in zip(dataclasses.astuple(la), dataclasses.astuple(lb)):
                np.testing.assert_array_equal(x, y)
            assert a._held_foot == b._held_foot
    assert a.saturation_count == b.saturation_count == n_sat > 0


# -------------------------------------------- the divergence of the fixed-base form, tilted


def test_tilted_mode_fixed_base_form_mistracks_mode_aware_tracks(model, data):
    """Instantaneous: MuJoCo's beta_dd under each law's torques, reference foot tilted (z = 3)."""
    place(model, data, "ref", BETA_A, tilt=0.05)
    assert ContactClassifier(model).classify(data).z == 3
    # let the soft contact settle to its penetration under load (10 ms, mode-aware)
    closed_loop(model, C.Controller(model, hold(BETA_A), correction=False), data, 0.01)
    assert ContactClassifier(model).classify(data).z == 3
    ctrl = C.Controller(model, hold(BETA_A + 0.01), correction=False)
    results = {}
    for label, z_used in (("aware", 3), ("fixed", 2)):
        mujoco.mj_forward(model, data)
        data.ctrl[:] = ctrl.step(0.0, data, z_used)
        mujoco.mj_forward(model, data)
        v = ctrl.last.beta_dd
        results[label] = np.abs(data.qacc[3:] - v).max()
    # the fixed-base torques whip the light foot about its edge: beta_dd is off by orders of
    # magnitude more than v itself (~4 rad/s^2 here)
    assert results["fixed"] > 100 * np.abs(v).max()
    # mode-aware: what is left comes from soft contact (the edge still accelerates a little
    # towards its equilibrium penetration), below 1 % of the fixed-base error
    assert results["aware"] < 0.01 * results["fixed"]


def test_tilted_mode_explanation_predicts_the_divergence(model, data):
    """The cause: with the foot free to turn about its edge the joints see the inertia M_eff,
    the fixed-base law multiplies the gains by eig(M_eff^-1 M_bb), and the sampled PD loop
    (explicit in the velocity) is unstable once that gain exceeds its stability bound."""
    place(model, data, "ref", BETA_A, tilt=0.05)
    M, bias = mass_bias(model, data)
    Jc, _ = mj_rows(model, data, "ref", "edge_left")
    Minv = np.linalg.inv(M)
    P = Minv - Minv @ Jc.T @ np.linalg.solve(Jc @ Minv @ Jc.T, Jc @ Minv)
    g = np.linalg.eigvals(P[3:, 3:] @ M[3:, 3:]).real.max()
    h = model.opt.timestep
    kp, kd = 400.0, 40.0

    def spectral_radius(gain):
        # e'' = -gain (kp e + kd e'), semi-implicit Euler as MuJoCo integrates the velocity
        A = np.array(
            [[1 - h * gain * kd, -h * gain * kp], [h * (1 - h * gain * kd), 1 - h * h * gain * kp]]
        )
        return np.abs(np.linalg.eigvals(A)).max()

    assert spectral_radius(1.0) < 1.0  # mode-aware: gain 1
    assert spectral_radius(g) > 1.0  # fixed-base in this tilted pose: unstable
    h_small = 2e-4  # a 0.2 ms step hides it
    A = np.array(
        [
            [1 - h_small * g * kd, -h_small * g * kp],
            [h_small * (1 - h_small * g * kd), 1 - h_small**2 * g * kp],
        ]
    )
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0

    # ... and the simulation does what the explanation says
    outcomes = {}
    for label, override in (("aware", None), ("fixed", 2)):
        place(model, data, "ref", BETA_A, tilt=0.05)
        ctrl = C.Controller(model, hold(BETA_A), correction=False)
        out = closed_loop(model, ctrl, data, 0.03, z_override=override)
        outcomes[label] = out
    aware, fixed = outcomes["aware"], outcomes["fixed"]
    assert np.all(aware["z"] == 3)  # still tilting on the left edge
    assert aware["err"].max() < 1e-3 and not aware["diverged"]
    # the fixed-base form diverges within 30 ms (the rollout's divergence test stops it; the
    # error has grown a hundredfold by its last row)
    assert fixed["diverged"] and fixed["t"][-1] < 0.03
    assert fixed["err"].max() > 10 * aware["err"].max()


def test_opposite_foot_tilted_mode_aware_tracks(model, data):
    place(model, data, "opp", BETA_B, tilt=0.05)
    assert ContactClassifier(model).classify(data).z == 6
    out = closed_loop(model, C.Controller(model, hold(BETA_B), correction=False), data, 0.03)
    assert np.all(out["z"] == 6)
    assert out["err"].max() < 1e-3
    place(model, data, "opp", BETA_B, tilt=0.05)
    out = closed_loop(
        model, C.Controller(model, hold(BETA_B), correction=False), data, 0.03, z_override=2
    )
    assert out["diverged"] or out["err"].max() > 0.1


# ---------------------------------------------------------------- ZMP prediction, eq. (7)


@pytest.mark.parametrize("foot", ["ref", "opp"])
def test_zmp_coefficients_match_constrained_forward_dynamics(model, data, foot):
    """lam from the held-foot KKT system with torques for random beta_dd gives the same ZMP,
    and the held foot's wrench is that lam."""
    rng = np.random.default_rng(9)
    f = C.ZmpFilter(model)
    for _ in range(5):
        random_state(model, data, rng)
        M, bias = mass_bias(model, data)
        Jc, jd = mj_rows(model, data, foot, "flat")
        coef = f.coefficients(data, stance=foot)
        bdd = rng.normal(scale=3.0, size=5)
        tau = R.inverse_dynamics(M, bias, Jc, jd, bdd)[0]
        _, lam = forward_constrained(M, bias, Jc, jd, tau)
        s = data.site_xpos[model.site(f"{foot}_sole").id]
        f_y = lam[1]
        mu_z = lam[2] + s[0] * lam[1] - s[2] * lam[0]  # moment about the world origin
        assert coef.normal_force(bdd) == pytest.approx(f_y, rel=1e-9, abs=1e-9)
        assert coef.f_y0 + coef.f_yi @ bdd == pytest.approx(f_y, rel=1e-9, abs=1e-9)
        assert coef.mu_z0 + coef.mu_zi @ bdd == pytest.approx(mu_z, rel=1e-9, abs=1e-9)
        pure = R.zmp_coefficients(M, bias, Jc, jd, s[::2])
        np.testing.assert_allclose(pure.f_yi, coef.f_yi, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(pure.mu_zi, coef.mu_zi, rtol=1e-9, atol=1e-9)
        L, l0 = f.wrench(data, foot)  # the whole wrench: (f_x, f_y, moment about the sole)
        np.testing.assert_allclose(L @ bdd + l0, lam, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("foot", ["ref", "opp"])
def test_predicted_zmp_at_mujoco_accelerations_matches_measured(model, data, foot):
    """Standing and swaying, at MuJoCo's own accelerations. The held-foot prediction ignores
    the small base accelerations that soft contact allows; adding them back (the same Newton
    equations, rows 0..2) closes the gap to round-off, which shows where the residual is from.
    Tolerance 1 mm: 5 % of the default 20 mm margin, what the filter may lose to soft contact."""
    beta0 = SWAY_OFFSET + np.array([0, 0, 0.1, 0, 0])
    place(model, data, foot, beta0)
    traj = CosineTrajectory(SWAY_OFFSET, np.array([0, 0, 0.1, 0, 0]), 1.0, 0.0, t_start=0.2)
    ctrl = C.Controller(model, traj, correction=False)
    closed_loop(model, ctrl, data, 0.45)
    f = C.ZmpFilter(model)
    meter = ZmpMeter(model)
    residuals = []
    for _ in range(3):
        closed_loop(model, ctrl, data, data.time + 0.05)
        mujoco.mj_forward(model, data)
        mujoco.mj_rnePostConstraint(model, data)
        assert ContactClassifier(model).classify(data).z == (2 if foot == "ref" else 5)
        measured = meter.measure(data)
        predicted = f.predict(data, data.qacc[3:], stance=foot)
        residuals.append(predicted - measured)
        # with the base accelerations: lam = Ja^-T (M qdd + bias - S^T tau)[0:3]
        M, bias = mass_bias(model, data)
        Jc, _ = mj_rows(model, data, foot, "flat")
        gen = (M @ data.qacc + bias)[:3]
        lam = np.linalg.solve(Jc[:, :3].T, gen)
        s = data.site_xpos[model.site(f"{foot}_sole").id]
        exact = (lam[2] + s[0] * lam[1] - s[2] * lam[0]) / lam[1]
        assert exact == pytest.approx(measured, abs=1e-6)
    assert np.abs(residuals).max() < 1e-3


# ------------------------------------------------------------------ ZMP filter, (8)-(10)


def _kkt_projection(A, rhs, bn, free):
    """argmin ||x - bn||^2 s.t. A x = rhs, x_j = bn_j off ``free``, via lstsq on the KKT
    system (independent of the closed form)."""
    n = len(free)
    K = np.zeros((n + 1, n + 1))
    K[:n, :n] = np.eye(n)
    K[:n, n] = A[free]
    K[n, :n] = A[free]
    r = np.concatenate((bn[free], [rhs - np.delete(A, free) @ np.delete(bn, free)]))
    x = np.linalg.lstsq(K, r, rcond=None)[0][:n]
    out = bn.copy()
    out[free] = x
    return out


def kernel_correct(coef, bn, b_lower, b_upper, sel, f_min=0.0):
    """The compiled filter (8)-(10) as a Correction."""
    v = np.empty(5)
    active, bound, p_n, unloading = K.correct(
        coef.f_y0, coef.f_yi, coef.mu_z0, coef.mu_zi, bn, b_lower, b_upper, sel, f_min, v
    )
    return C.Correction(v if active else bn, active, bound, p_n, unloading)


@settings(max_examples=150, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(["all", "ref_ankle", "opp_ankle"]),
    st.sampled_from([0.0, 4.0, 9.0]),
)
def test_correct_zmp_lands_on_bound_with_minimum_norm(seed, variant, f_min):
    """... and acts only while the predicted normal force exceeds ``f_min`` (N)."""
    rng = np.random.default_rng(seed)
    coef = C.ZmpCoefficients(
        f_y0=float(rng.uniform(5, 15)),
        f_yi=rng.normal(size=5),
        mu_z0=float(rng.normal(scale=0.5)),
        mu_zi=rng.normal(size=5),
    )
    bn = rng.normal(scale=3.0, size=5)
    b_lower, b_upper = -0.08 + rng.normal(scale=0.01), 0.08 + rng.normal(scale=0.01)
    free = {"all": None, "ref_ankle": [0], "opp_ankle": [4]}[variant]
    sel = K.NO_SELECTION if free is None else free[0]
    c = kernel_correct(coef, bn, b_lower, b_upper, sel, f_min)
    # the numpy reference decides the same
    r = R.correct_zmp(coef, bn, b_lower, b_upper, free, f_min)
    assert (c.active, c.unloading) == (r.active, r.unloading)
    np.testing.assert_allclose((c.bound, c.zmp_nominal), (r.bound, r.zmp_nominal), rtol=1e-12)
    np.testing.assert_allclose(c.beta_dd, r.beta_dd, rtol=1e-12, atol=1e-12)
    f_n = coef.normal_force(bn)
    if f_n <= f_min:
        assert not c.active and c.unloading and np.array_equal(c.beta_dd, bn)
        return
    p_n = coef.zmp(bn)
    if b_lower <= p_n <= b_upper:
        assert not c.active and np.array_equal(c.beta_dd, bn)
        return
    if not c.active:  # only when the correction itself would unload the foot
        assert c.unloading
        c0 = kernel_correct(coef, bn, b_lower, b_upper, sel)  # the same without the floor
        assert c0.unloading or coef.normal_force(c0.beta_dd) <= f_min
        return
    assert coef.normal_force(c.beta_dd) > f_min
    b = b_lower if p_n < b_lower else b_upper
    assert c.bound == b
    assert coef.zmp(c.beta_dd) == pytest.approx(b, abs=1e-9)
    A = coef.mu_zi - b * coef.f_yi
    rhs = b * coef.f_y0 - coef.mu_z0
    ref = _kkt_projection(A, rhs, bn, list(range(5)) if free is None else free)
    np.testing.assert_allclose(c.beta_dd, ref, atol=1e-9 * (1 + np.abs(bn).max()))
    if free is None:
        # the paper's pseudoinverse form (10), with numpy's pinv
        pinv = np.linalg.pinv(A[None, :])[:, 0]
        paper = pinv * rhs + (np.eye(5) - np.outer(pinv, A)) @ bn
        np.testing.assert_allclose(c.beta_dd, paper, atol=1e-9 * (1 + np.abs(bn).max()))
    else:
        keep = np.delete(np.arange(5), free)
        assert np.array_equal(c.beta_dd[keep], bn[keep])


@pytest.mark.parametrize("foot", ["ref", "opp"])
@pytest.mark.parametrize("variant", ["all", "ankle"])
def test_filter_on_mujoco_state(model, data, foot, variant):
    place(model, data, foot, SWAY_OFFSET)
    set_vel = np.random.default_rng(4).normal(scale=0.5, size=5)
    data.qvel[3:] = set_vel
    mujoco.mj_forward(model, data)
    f = C.ZmpFilter(model, margin=0.02, variant=variant)
    b_lower, b_upper = f.bounds(data, stance=foot)
    edges = data.site_xpos[[model.site(f"{foot}_edge_{s}").id for s in ("neg", "pos")], 0]
    assert b_lower == pytest.approx(edges.min() + 0.02, abs=1e-12)
    assert b_upper == pytest.approx(edges.max() - 0.02, abs=1e-12)
    coef = f.coefficients(data, stance=foot)
    # a nominal whose ZMP is at the centre of the interval, and ones pushed past each bound
    centre = 0.5 * (b_lower + b_upper)
    A_c = coef.mu_zi - centre * coef.f_yi
    inside = A_c * (centre * coef.f_y0 - coef.mu_z0) / (A_c @ A_c)
    assert f.predict(data, inside, stance=foot) == pytest.approx(centre, abs=1e-9)
    out, active = f.correct(data, inside, stance=foot)
    assert not active and np.array_equal(out, inside)
    f_in = coef.normal_force(inside)
    ankle = 0 if foot == "ref" else 4
    for push in (+1, -1):
        # (mu_z - centre f_y) grows by push * 0.2 f_in: the ZMP moves about 0.2 m
        bn = inside + push * 0.2 * f_in * A_c / (A_c @ A_c)
        p_n = f.predict(data, bn, stance=foot)
        assert not b_lower <= p_n <= b_upper
        out, active = f.correct(data, bn, stance=foot)
        assert active
        bound = b_upper if p_n > b_upper else b_lower
        assert f.predict(data, out, stance=foot) == pytest.approx(bound, abs=1e-9)
        if variant == "ankle":
            assert np.array_equal(np.delete(out, ankle), np.delete(bn, ankle))
        else:
            # minimum norm, checked against a general solver
            A = coef.mu_zi - bound * coef.f_yi
            rhs = bound * coef.f_y0 - coef.mu_z0
            res = scipy.optimize.minimize(
                lambda x: np.sum((x - bn) ** 2),
                bn,
                jac=lambda x: 2 * (x - bn),
                constraints=[{"type": "eq", "fun": lambda x: A @ x - rhs, "jac": lambda x: A}],
                method="SLSQP",
                options={"ftol": 1e-14, "maxiter": 200},
            )
            assert res.success
            np.testing.assert_allclose(out, res.x, atol=1e-6 * (1 + np.abs(bn).max()))


def test_filter_passes_unloading_nominal_unchanged(model, data):
    """A nominal beta_dd with predicted f_y <= 0 (a take-off) has no ZMP: predict is NaN and
    correct returns it unchanged with active False, even if its 'ZMP' formula is off-bounds."""
    place(model, data, "ref", SWAY_OFFSET)
    f = C.ZmpFilter(model)
    coef = f.coefficients(data, stance="ref")
    g = coef.f_yi / (coef.f_yi @ coef.f_yi)
    bn = -(coef.f_y0 + 2.0) * g  # f_y = -2 N
    assert coef.normal_force(bn) == pytest.approx(-2.0)
    assert math.isnan(f.predict(data, bn, stance="ref"))
    out, active = f.correct(data, bn, stance="ref")
    assert not active and np.array_equal(out, bn)
    assert f.correct_full(data, bn, stance="ref").unloading
    # the controller keeps the unloading command too and reports the ZMP as undefined
    ctrl = C.Controller(model, hold(SWAY_OFFSET), kp=0.0, kd=0.0, error_threshold=math.inf)
    ctrl.trajectory = lambda t: (data.qpos[3:].copy(), data.qvel[3:].copy(), bn)
    ctrl.step(0.0, data, 2)
    assert not ctrl.last.filter_active
    assert np.array_equal(ctrl.last.beta_dd, bn) and math.isnan(ctrl.last.zmp_predicted)


def pushed_standing(model, data):
    """The reference foot standing still, and a trajectory that holds the pose while commanding
    joint accelerations whose ZMP lies far past b^*: (filter, its coefficients, push, traj)."""
    place(model, data, "ref", SWAY_OFFSET)
    f = C.ZmpFilter(model)
    coef = f.coefficients(data, stance="ref")
    push = 40.0 * coef.mu_zi / (coef.mu_zi @ coef.mu_zi)
    beta, beta_dot = data.qpos[3:].copy(), data.qvel[3:].copy()
    return f, coef, push, lambda t: (beta, beta_dot, push)


def test_error_threshold_keeps_filter_off(model, data):
    _, _, push, traj = pushed_standing(model, data)
    on = C.Controller(model, traj, error_threshold=math.inf)
    on.step(0.0, data, 2)
    assert on.last.filter_active and on.last.error_norm == 0.0
    # a joint-velocity jump as after an impact: large control error, the filter stays off
    data.qvel[3:] += 2.0
    off = C.Controller(model, traj, error_threshold=10.0)
    off.step(0.0, data, 2)
    assert off.last.error_norm == pytest.approx(40.0 * 2.0 * math.sqrt(5))
    assert not off.last.filter_active
    on.step(0.0, data, 2)
    assert on.last.filter_active


def test_min_load_stands_the_filter_aside_on_a_fading_load(model, data):
    """The filter acts only while the predicted normal force exceeds ``min_load`` times the
    weight (the paper's mass under the model's gravity): a share just under the pushed pose's
    predicted load keeps it acting, one just over it passes the nominal accelerations as an
    unloading, in the filter and in the controller's compiled step alike."""
    f, coef, push, _ = pushed_standing(model, data)
    # the push with half the weight taken off the foot and its moment kept: the ZMP further out
    d = coef.f_yi - (coef.f_yi @ coef.mu_zi) / (coef.mu_zi @ coef.mu_zi) * coef.mu_zi
    push = push - (coef.normal_force(push) - 0.5 * R.WEIGHT) / (d @ coef.f_yi) * d
    share = coef.normal_force(push) / R.WEIGHT
    assert share == pytest.approx(0.5) and coef.zmp(push) > f.bounds(data, stance="ref")[1]
    beta, beta_dot = data.qpos[3:].copy(), data.qvel[3:].copy()

    def traj(t):
        return beta, beta_dot, push

    ctrl = C.Controller(model, traj, error_threshold=math.inf, min_load=0.98 * share)
    ctrl.step(0.0, data, 2)
    assert ctrl.last.filter_active and ctrl.filter.f_min == pytest.approx(0.98 * share * R.WEIGHT)
    ctrl.min_load = 1.02 * share  # the controller's name for the filter's setting
    ctrl.step(0.0, data, 2)
    assert not ctrl.last.filter_active and np.array_equal(ctrl.last.beta_dd, push)
    f.min_load = 1.02 * share
    c = f.correct_full(data, push, stance="ref")
    assert not c.active and c.unloading and np.array_equal(c.beta_dd, push)
    for bad, kind in (
        (1.0, ValueError),
        (-0.1, ValueError),
        (math.nan, ValueError),
        ("x", TypeError),
    ):
        with pytest.raises(kind, match="min_load"):
            f.min_load = bad
    assert f.min_load == 1.02 * share


def test_margin_and_variant_changed_after_construction_are_used(model, data):
    """Setting the filter's margin or variant later changes what ctrl.step and the filter do
    (the compiled step reads them from its packed constants, which must follow)."""
    f, coef, push, traj = pushed_standing(model, data)
    ctrl = C.Controller(model, traj, error_threshold=math.inf)
    edges = data.site_xpos[[model.site(f"ref_edge_{s}").id for s in ("neg", "pos")], 0]

    def check(margin, ankle_only):
        ctrl.step(0.0, data, 2)
        last = ctrl.last
        np.testing.assert_allclose(
            last.bounds, (edges.min() + margin, edges.max() - margin), atol=1e-12
        )
        assert last.filter_active and last.zmp_predicted == pytest.approx(last.bounds[1])
        assert coef.zmp(last.beta_dd) == pytest.approx(last.bounds[1], abs=1e-9)
        changed = np.flatnonzero(last.beta_dd != push)
        assert list(changed) == [0] if ankle_only else len(changed) == 5
        out, active = ctrl.filter.correct(data, push, stance="ref")
        assert active
        np.testing.assert_allclose(out, last.beta_dd, rtol=1e-12, atol=1e-12)

    check(0.02, False)
    ctrl.filter.margin = 0.05
    check(0.05, False)
    ctrl.filter.variant = "ankle"
    check(0.05, True)
    ctrl.margin, ctrl.variant = 0.03, "all"  # the controller's own names for the same
    assert (ctrl.filter.margin, ctrl.filter.variant) == (0.03, "all")
    check(0.03, False)
    ctrl.filter = C.ZmpFilter(model, margin=0.01, variant="ankle")
    check(0.01, True)
    # a filter on its own follows its settings too, and rejects bad ones (keeping the old)
    f.variant = "ankle"
    out, active = f.correct(data, push, stance="ref")
    assert active and list(np.flatnonzero(out != push)) == [0]
    f.margin = 0.05
    assert f.bounds(data, stance="ref") == pytest.approx(
        (edges.min() + 0.05, edges.max() - 0.05), abs=1e-12
    )
    with pytest.raises(ValueError, match="margin"):
        f.margin = 0.1
    with pytest.raises(TypeError, match="margin"):
        f.margin = "wide"
    with pytest.raises(ValueError, match="variant"):
        f.variant = "hip"
    assert (f.margin, f.variant) == (0.05, "ankle")
    with pytest.raises(TypeError, match="ZmpFilter"):
        ctrl.filter = object()


# ------------------------------------------------------------------- closed loop in MuJoCo


@pytest.mark.parametrize("foot", ["ref", "opp"])
def test_tracking_smooth_trajectory_in_stable_contact(model, data, foot):
    """Gentle sway from rest after the contact has settled (0.3 s holding the start pose)."""
    amp = np.array([0.05, -0.1, 0.1, -0.05, 0.05])
    place(model, data, foot, SWAY_OFFSET + amp)
    traj = CosineTrajectory(SWAY_OFFSET, amp, 0.5, 0.0, t_start=0.3)
    out = closed_loop(model, C.Controller(model, traj), data, 1.5)
    assert np.all(out["z"] == (2 if foot == "ref" else 5))
    moving = out["t"] >= 0.3
    assert out["err"][moving].max() < 1e-3


@pytest.mark.parametrize("variant", ["all", "ankle"])
def test_filter_keeps_the_foot_flat_where_the_nominal_tips_it(model, data, variant):
    """A 2 Hz hip swing whose nominal ZMP leaves the foot: without the filter the reference
    foot tilts; with it the foot stays flat and the measured ZMP stays in [b_*, b^*] up to
    1 mm (5 % of the margin; soft contact lets the real ZMP differ from the held-foot
    prediction by the base's small accelerations, see the prediction test)."""
    amp = np.array([0.0, 0.0, 0.08, 0.0, 0.0])
    traj = CosineTrajectory(SWAY_OFFSET, amp, 2.0, 0.0, t_start=0.1)

    place(model, data, "ref", SWAY_OFFSET + amp)
    free = closed_loop(model, C.Controller(model, traj, correction=False), data, 1.2)
    assert np.any((free["z"] == 1) | (free["z"] == 3))
    assert np.abs(free["alpha"]).max() > 0.05

    place(model, data, "ref", SWAY_OFFSET + amp)
    ctrl = C.Controller(model, traj, correction=True, margin=0.02, variant=variant)
    out = closed_loop(model, ctrl, data, 1.2)
    assert np.all(out["z"] == 2)
    assert np.abs(out["alpha"]).max() < 1e-3
    assert out["active"].any()
    b = out["bounds"]
    assert np.all(out["zmp"] >= b[:, 0] - 1e-3) and np.all(out["zmp"] <= b[:, 1] + 1e-3)
    assert out["error_norm"].max() < C.DEFAULT_ERROR_THRESHOLD


# -------------------------------------------------------------- saturation and bad input


def test_torque_limit_clips_and_reports(model, data):
    place(model, data, "ref", SWAY_OFFSET)
    ctrl = C.Controller(model, hold(SWAY_OFFSET + 0.3), torque_limit=0.05)
    tau = ctrl.step(0.0, data, 2)
    free = C.Controller(model, hold(SWAY_OFFSET + 0.3)).step(0.0, data, 2)
    assert np.abs(free).max() > 0.05
    np.testing.assert_allclose(tau, np.clip(free, -0.05, 0.05))
    assert ctrl.last.saturated and ctrl.saturation_count == 1
    ctrl2 = C.Controller(model, hold(SWAY_OFFSET), torque_limit=100.0)
    ctrl2.step(0.0, data, 2)
    assert not ctrl2.last.saturated and ctrl2.saturation_count == 0


def test_bad_input_messages(model, data):
    traj = hold(np.zeros(5))
    with pytest.raises(ValueError, match="margin"):
        C.ZmpFilter(model, margin=0.1)
    with pytest.raises(ValueError, match="variant"):
        C.ZmpFilter(model, variant="hip")
    with pytest.raises(ValueError, match="torque_limit"):
        C.Controller(model, traj, torque_limit=-1.0)
    with pytest.raises(TypeError, match="callable"):
        C.Controller(model, [0, 0, 0])
    ctrl = C.Controller(model, traj)
    with pytest.raises(ValueError, match="shape"):
        ctrl(0.0, np.zeros(7), np.zeros(8), 2)
    with pytest.raises(ValueError, match="finite"):
        ctrl(0.0, np.zeros(8), np.full(8, np.inf), 2)
    mujoco.mj_forward(model, data)
    with pytest.raises(ValueError, match="mode"):
        ctrl.step(0.0, data, 7)

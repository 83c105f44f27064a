"""The compiled per-step kernels against readable numpy / Python references written in the
tests: Controller.step vs reference_control.ReferenceController, ContactClassifier.classify vs
reference_contact.classify (both cones), the trajectories' packed evaluation vs their __call__,
the rollout's divergence test vs its numpy expression."""

import copy
import math
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import reference_contact
from reference_control import ReferenceController

from tiltbot_mj import _compile
from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.control import controller as C
from tiltbot_mj.control.trajectories import CosineBlendTrajectory, CosineTrajectory
from tiltbot_mj.sim import _kernels as sim_kernels
from tiltbot_mj.sim import rollout, scenario

RTOL = 1e-9
MODES = (0, 1, 2, 3, 4, 5, 6, None)
BETA_A = np.array([-0.58, -0.8, 0.1, 0.26, -0.5])


class TableTrajectory:
    """A trajectory the kernel does not know (evaluated in Python): values set per time, with
    leg_at for correction_legs."""

    def __init__(self):
        self.values = {}
        self.legs = {}

    def set(self, t, data, rng):
        """Desired values near the state of ``data`` (the control error mostly below the
        filter's threshold, sometimes above), accelerations from small to large enough to
        unload the foot."""
        spread = rng.choice([0.01, 0.03, 0.2])
        self.values[float(t)] = (
            data.qpos[3:] + spread * rng.standard_normal(5),
            data.qvel[3:] + 10 * spread * rng.standard_normal(5),
            rng.choice([3.0, 30.0, 300.0]) * rng.standard_normal(5),
        )
        self.legs[float(t)] = int(rng.integers(0, 3))

    def __call__(self, t):
        return tuple(a.copy() for a in self.values[float(t)])

    def leg_at(self, t):
        return self.legs[float(t)], 0.0


def random_state(model, data, rng):
    data.qpos[:3] = (
        0.3 * rng.standard_normal(),
        0.05 * rng.standard_normal(),
        0.3 * rng.standard_normal(),
    )
    data.qpos[3:] = BETA_A + 0.4 * rng.standard_normal(5)
    data.qvel[:] = 2.0 * rng.standard_normal(8)
    mujoco.mj_fwdPosition(model, data)
    mujoco.mj_fwdVelocity(model, data)


def assert_same_step(a, b):
    """Two ControlSteps agree: flags and labels exactly, numbers to RTOL."""
    assert (a.filter_active, a.saturated, a.constraints) == (
        b.filter_active,
        b.saturated,
        b.constraints,
    )
    for name in ("tau", "beta_dd", "beta_dd_nominal", "bounds"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        np.testing.assert_allclose(
            x, y, rtol=RTOL, atol=RTOL * (1.0 + np.max(np.abs(np.nan_to_num(y)))), err_msg=name
        )
    for name in ("zmp_predicted", "error_norm"):
        x, y = getattr(a, name), getattr(b, name)
        assert math.isnan(x) == math.isnan(y), name
        if not math.isnan(y):
            assert abs(x - y) <= RTOL * (1.0 + abs(y)), name


def make_pair(model, trajectory, **kw):
    return C.Controller(model, trajectory, **kw), ReferenceController(model, trajectory, **kw)


CONFIGS = [
    dict(variant="all"),
    dict(variant="ankle"),
    dict(variant="all", correction=False),
    dict(variant="all", torque_limit=[2.0, 1.5, 1.0, 1.5, 2.0]),
    dict(variant="ankle", margin=0.06, kp=[300.0, 400, 500, 400, 300], kd=35.0),
    dict(variant="all", correction_legs=[1], double_support="com"),
    dict(variant="all", error_threshold=30.0, double_support="com"),
    dict(variant="all", recovery_legs=[0, 2], error_threshold=100.0),
    dict(variant="ankle", recovery_legs=[1], recovery_kp=50.0, recovery_kd=5.0),
    dict(variant="all", recovery_legs=[0, 1, 2], correction=False),
]


@pytest.mark.parametrize("kw", CONFIGS, ids=[str(i) for i in range(len(CONFIGS))])
def test_step_matches_reference_in_every_mode(model, kw):
    rng = np.random.default_rng(7)
    times = np.round(rng.uniform(0.0, 3.0, 80), 4)
    traj = TableTrajectory()
    fast, ref = make_pair(model, traj, **kw)
    d = mujoco.MjData(model)
    seen, recovered = set(), set()
    for t in times:
        random_state(model, d, rng)
        traj.set(t, d, rng)
        for z in MODES:
            tau = fast.step(t, d, z)
            tau_ref = ref.step(t, d, z)
            assert tau is fast.last.tau
            assert_same_step(fast.last, ref.last)
            np.testing.assert_allclose(tau, tau_ref, rtol=RTOL, atol=RTOL)
            if z in (2, 5):
                seen.add(
                    "active"
                    if ref.last.filter_active
                    else "unloaded"
                    if math.isnan(ref.last.zmp_predicted)
                    else "passed"
                )
            elif z in (1, 3, 4, 6):
                assert fast.last.recovering == ref.last.recovering == ref.last.filter_active
                recovered.add(ref.last.recovering)
    assert fast.saturation_count == ref.saturation_count
    # the tilt recovery acted (and passed) where its legs and settings allow, and only there
    rec_on = "recovery_legs" in kw and kw.get("correction", True)
    assert recovered == ({True, False} if rec_on else {False}), recovered
    # every branch of the filter was compared
    expected = (
        {"active", "unloaded", "passed"} if kw.get("correction", True) else {"unloaded", "passed"}
    )
    assert seen == expected, seen
    if "torque_limit" in kw:
        assert ref.saturation_count > 0


@pytest.mark.parametrize("kind", ["blend", "blend_loop", "cosine1", "cosine3"])
def test_known_trajectories_in_the_kernel_match_their_call(model, kind):
    rng = np.random.default_rng(3)
    if kind.startswith("blend"):
        poses = BETA_A + 0.2 * rng.standard_normal((4, 5))
        if kind == "blend_loop":
            poses[3] = poses[1]
        traj = CosineBlendTrajectory(
            poses,
            rng.uniform(0.2, 0.6, 3),
            t_start=0.3,
            loop_from=1 if kind == "blend_loop" else None,
        )
        legs = dict(correction_legs=[0, 2])
    else:
        k = 1 if kind == "cosine1" else 3
        traj = CosineTrajectory(
            BETA_A,
            0.1 * rng.standard_normal((5, k)),
            rng.uniform(0.2, 2.0, (5, k)),
            rng.uniform(0, 6, (5, k)),
            t_start=0.4,
            t_end=2.2,
        )
        legs = {}
    fast, ref = make_pair(model, traj, margin=0.05, **legs)
    d = mujoco.MjData(model)
    # before the start, inside, at the key poses, after the end / many cycles
    times = np.concatenate(
        (rng.uniform(-1.0, 4.0, 150), traj.t_start + np.array([0.0, 1e-12]), [5.0, 17.3])
    )
    if kind.startswith("blend"):
        times = np.concatenate((times, traj._times))
    active = 0
    for t in times:
        random_state(model, d, rng)  # then near the trajectory: the filter may act
        b, bd, _ = traj(float(t))
        d.qpos[3:] = b + 0.01 * rng.standard_normal(5)
        d.qvel[3:] = bd + 0.1 * rng.standard_normal(5)
        mujoco.mj_fwdPosition(model, d)
        mujoco.mj_fwdVelocity(model, d)
        for z in (2, 5, 3):
            fast.step(float(t), d, z)
            ref.step(float(t), d, z)
            assert_same_step(fast.last, ref.last)
            active += ref.last.filter_active
    assert fast._traj[0] != 0.0  # evaluated by the kernel, not by Python
    assert active > 0


def test_settings_changed_after_construction_are_used(model, data):
    rng = np.random.default_rng(11)
    traj = CosineTrajectory(BETA_A, 0.1, 0.5, 0.0)
    fast, ref = make_pair(model, traj)
    random_state(model, data, rng)
    for name, value in (
        ("kp", 123.0),
        ("kd", np.full(5, 7.0)),
        ("margin", 0.06),
        ("variant", "ankle"),
        ("correction", False),
        ("torque_limit", np.full(5, 0.5)),
        ("error_threshold", 1e-3),
    ):
        setattr(fast, name, value)
        setattr(ref, name, value)
        for z in (2, 5, 1):
            fast.step(0.7, data, z)
            ref.step(0.7, data, z)
            assert_same_step(fast.last, ref.last)
    other = CosineTrajectory(BETA_A + 0.1, 0.2, 0.3, 1.0)
    fast.trajectory = ref.trajectory = other
    fast.step(0.9, data, 2)
    ref.step(0.9, data, 2)
    assert_same_step(fast.last, ref.last)


def test_step_rejects_bad_mode_and_time(model, data):
    ctrl = C.Controller(model, CosineTrajectory(BETA_A, 0.1, 0.5, 0.0))
    mujoco.mj_forward(model, data)
    with pytest.raises(ValueError, match="z must be a mode"):
        ctrl.step(0.0, data, 7)
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(math.nan, data, 2)
    with pytest.raises(TypeError, match="real number"):
        ctrl.step("0", data, 2)


def test_classifier_matches_reference_along_rollouts(model):
    d = mujoco.MjData(model)
    pyramidal = copy.deepcopy(model)
    pyramidal.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    d_pyr = mujoco.MjData(pyramidal)
    cl_pyr = ContactClassifier(pyramidal)
    seen = set()
    seen_pyr = set()
    for name, corr in (("stepover", True), ("stepover", False), ("walk", False)):
        sc = scenario.load(name, [] if corr else ["control.correction=false"])
        log = rollout.run(model, sc)
        cl = ContactClassifier(model)
        for k in [*range(0, len(log.t), 3), len(log.t) - 1]:
            d.qpos[:] = log.q[k]
            d.qvel[:] = log.qd[k]
            d.ctrl[:] = log.tau[k]
            mujoco.mj_forward(model, d)
            s = cl.classify(d)
            assert s is reference_contact.classify(cl, d)
            seen.add((s.z, s.ground_contact))
            # a pyramidal cone: the forces from mj_contactForce, the same rules
            d_pyr.qpos[:], d_pyr.qvel[:], d_pyr.ctrl[:] = d.qpos, d.qvel, d.ctrl
            mujoco.mj_forward(pyramidal, d_pyr)
            s_pyr = cl_pyr.classify(d_pyr)
            assert s_pyr is reference_contact.classify(cl_pyr, d_pyr)
            seen_pyr.add(s_pyr.z)
    # flat, both edges of a foot, flight, double support and a fall were all compared
    zs = {z for z, _ in seen}
    assert {0, 2, 5, None} <= zs and len(zs & {1, 3, 4, 6}) >= 2, seen
    assert any(g for _, g in seen), seen
    # the pyramidal path classifies too (its forces differ a little from the elliptic ones)
    assert {0, 2, 5} <= seen_pyr and seen_pyr & {1, 3, 4, 6}, seen_pyr


def test_state_ok_is_the_numpy_test():
    """``sim._kernels.state_ok`` against numpy: no watched MuJoCo warning counter above 0 (on a
    real ``data.warning.number`` view), a finite state and torque, a speed below the limit."""
    import mujoco

    import tiltbot_mj
    from tiltbot_mj.sim import rollout

    rng = np.random.default_rng(5)
    q, qd, u = rng.standard_normal(8), rng.standard_normal(8), rng.standard_normal(5)
    d = mujoco.MjData(tiltbot_mj.load_model())
    watched = rollout._WATCHED
    for case in range(8):
        q2, qd2, u2 = q.copy(), qd.copy(), u.copy()
        d.warning.number[:] = 0
        if case == 1:
            q2[3] = math.nan
        elif case == 2:
            u2[1] = math.inf
        elif case == 3:
            qd2[2] = 2e3
        elif case == 4:
            qd2[0] = math.nan
        elif case == 6:
            d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
        elif case == 7:  # a warning the loop does not watch
            d.warning[mujoco.mjtWarning.mjWARN_CONTACTFULL].number = 2
        w = d.warning.number
        expected = (
            not w[watched].any()
            and np.dot(qd2, qd2) < 1e6
            and math.isfinite(np.dot(u2, u2) + q2.sum())
        )
        assert sim_kernels.state_ok(q2, qd2, u2, 1e6, w, watched) == expected
        assert expected == (case in (0, 5, 7))


def test_cache_failure_falls_back_to_compiling_in_memory(tmp_path):
    # A cache that fails on load and save (as an unreadable or full disk would) must not stop
    # classification, the analytic model or the hybrid engine: the kernels are compiled in
    # memory instead.
    code = """
import numba.core.caching as caching
def fail(*args, **kwargs):
    raise OSError("cache unavailable")
caching.Cache.load_overload = fail
caching.Cache.save_overload = fail
import sys
sys.path.insert(0, sys.argv[1])
import tiltbot_mj, mujoco
import reference_contact
from tiltbot_mj.contact.classifier import ContactClassifier
m = tiltbot_mj.load_model()
d = mujoco.MjData(m)
d.qpos[1] = -1e-4
mujoco.mj_forward(m, d)
cl = ContactClassifier(m)
assert cl.classify(d) is reference_contact.classify(cl, d)
# the analytic model's compiled dynamics and the hybrid engine's compiled impact too
import numpy as np
from tiltbot_mj import hybrid
from tiltbot_mj.hybrid.modes import Mode
from tiltbot_mj.model.analytic import AnalyticModel
am = AnalyticModel()
M = am.mass_matrix(np.full(8, 0.3))
assert np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)
dyn = hybrid.HybridSimulator(hybrid.analytic_model(m)).dynamics
qd_plus, _ = dyn.impact(Mode("tilted", foot=0, point=1, z=1), np.full(8, 0.3), np.ones(8))
assert np.all(np.isfinite(qd_plus))
# a few control intervals of the hybrid engine: its quiet interval, force check, projection
q0 = np.array([0, 0, 0, 0.25, -0.4, 0.45, -0.4, 0.2])
tr = hybrid.simulate(hybrid.analytic_model(m), q0, np.zeros(8), None, 0.003, z0=2)
assert not tr.error and len(tr.t) == 4 and np.all(np.isfinite(tr.q)), tr.error
from tiltbot_mj.hybrid import _event_kernels as hev
from tiltbot_mj.hybrid import _kernels as hk
assert hev.quiet_interval.signatures and hev.consistent_as_is.signatures
assert hk.project_as_is.signatures
# and under a controller: the compiled rows, with the control law calling MuJoCo
from tiltbot_mj.control import Controller
from tiltbot_mj.control.trajectories import CosineTrajectory
from tiltbot_mj.hybrid import _rows
ctrl = Controller(m, CosineTrajectory(q0[3:], 0.01 * np.ones(5), 1.0, 0.0))
tr = hybrid.simulate(hybrid.analytic_model(m), q0, np.zeros(8), ctrl, 0.003, z0=2)
assert not tr.error and len(tr.t) == 4 and np.all(np.isfinite(tr.tau)), tr.error
assert _rows.quiet_rows.signatures
print("ok", cl.classify(d).z)
"""
    tests = str(pathlib.Path(__file__).resolve().parents[1])
    r = subprocess.run(
        [sys.executable, "-c", code, tests],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[0] == "ok"


def test_preload_compiles_for_the_argument_types_without_calling():
    ns = {}
    exec("def f(a, x):\n    a[0] = x\n    return 1\n", ns)  # writes its argument when called
    f = _compile.jit(ns["f"])
    a = np.zeros(3)
    _compile.preload(f, a, 2.5)
    assert len(f.signatures) == 1 and a[0] == 0.0  # compiled, not called
    assert f(a, 2.5) == 1 and len(f.signatures) == 1  # the call found that compilation


def test_jit_without_a_cache_location_compiles_in_memory():
    ns = {}
    exec("def f(x):\n    return 2.0 * x + 1.0\n", ns)  # no source file: numba cannot cache it
    f = _compile.jit(ns["f"])
    assert f(3.0) == 7.0

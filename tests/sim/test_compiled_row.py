"""The MuJoCo loop's compiled row (``sim.rollout._CompiledRow``, ``sim._kernels.control_row``)
against the Python row it stands in for: whole runs bit for bit (every log column, the fall,
the divergence and its message, the steps, and the controller's state after the run), with the
controller in every mode (both double-support rules, flight, control_dt > timestep), and the
cases that keep the Python row (another controller, a watch, probes)."""

from __future__ import annotations

import contextlib

import mujoco
import numpy as np
import pytest
from compare import assert_same_controller

from tiltbot_mj.control import controller as ctl
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario as sc
from tiltbot_mj.sim.log import ARRAY_FIELDS


@contextlib.contextmanager
def _compiled(on: bool, seen: list | None = None):
    """Runs with the compiled row (recording that it was used) or without it."""
    orig = rollout._CompiledRow.of

    def of(*args):
        got = orig(*args)
        if seen is not None:
            seen.append(got is not None)
        return got

    rollout._CompiledRow.of = staticmethod(of) if on else staticmethod(lambda *a: None)
    try:
        yield
    finally:
        rollout._CompiledRow.of = orig


def _run(model, name, overrides, on, seen=None):
    s = sc.load(name, list(overrides))
    ctrl = rollout.make_controller(model, s)
    with _compiled(on, seen):
        try:
            log = rollout.run(model, s, controller=ctrl)
        except rollout.SimulationDiverged as exc:
            log = exc.log
    return log, ctrl


def _assert_same(a, b):
    for key in ARRAY_FIELDS + ("saturated",):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    for key in ("fell", "fall_time", "incomplete", "error", "steps"):
        assert repr(getattr(a, key)) == repr(getattr(b, key)), key


CASES = [
    ("stepover", ()),
    ("stepover", ("control.correction=false",)),  # rocks and falls
    ("walk", ("sim.duration=4.0",)),  # double support, flight
    ("walk", ("sim.duration=3.0", "control.double_support='com'")),
    ("drop_edge", ("sim.timestep=0.0005", "sim.control_dt=0.001")),  # 2 physics steps a row
    ("stand", ("control.kp=1e9", "sim.duration=0.5")),  # diverges
    ("stand", ("control.torque_limit=0.5", "sim.duration=0.5")),  # saturates
]


@pytest.mark.parametrize("name, overrides", CASES, ids=str)
def test_runs_with_and_without_the_compiled_row_are_identical(model, name, overrides):
    seen = []
    a, ca = _run(model, name, overrides, True, seen)
    b, cb = _run(model, name, overrides, False)
    assert seen == [True]  # the compiled row ran
    _assert_same(a, b)
    assert_same_controller(ca, cb)
    if "control.kp=1e9" in overrides:
        assert a.incomplete and "diverged at t = " in a.error
    if "control.torque_limit=0.5" in overrides:
        assert ca.saturation_count > 0


class _Halved(ctl.Controller):
    """A controller whose step the compiled row cannot know."""

    def step(self, t, data, z):
        return 0.5 * super().step(t, data, z)


def test_other_controllers_watches_and_probes_keep_the_python_row(model, data):
    """A Controller subclass, a ``watch`` or ``probes``: no compiled row (they run between
    MuJoCo's steps), and the same rows as without it."""
    s = sc.load("drop_edge", ["sim.duration=0.05"])
    plain = rollout.make_controller(model, s)
    sub = _Halved(model, plain.trajectory)
    t = np.arange(51) * 0.001
    for kw in ({"watch": lambda k, tk, d: False}, {"probes": {"x": ((), lambda d: d.qpos[0])}}):
        seen = []
        with _compiled(True, seen):
            rollout.closed_loop(model, data, plain, t, **kw)
        assert seen == []  # not even asked
    seen = []
    with _compiled(True, seen):
        rollout.closed_loop(model, data, sub, t)
    assert seen == [False]
    assert ctl.compiled_call(sub, 2, data=data) is None


def test_a_mujoco_warning_in_the_compiled_row_is_the_same_divergence(model):
    """A start MuJoCo rejects (a huge joint angle: its bad-qpos warning, counted inside the
    compiled ``mj_step1``) ends both loops at the same row with the same message."""
    runs = []
    for on in (True, False):
        d = mujoco.MjData(model)
        d.qpos[5] = 1e12
        ctrl = rollout.make_controller(model, sc.load("stand"))
        seen = []
        with _compiled(on, seen):
            runs.append(rollout.closed_loop(model, d, ctrl, np.arange(10) * 0.001, z0=2).log)
        assert seen == ([True] if on else [])
    a, b = runs
    assert "bad qpos" in a.error and a.incomplete
    _assert_same(a, b)

"""The compiled rows of a hybrid run (``hybrid.quiet.QuietRows``, ``hybrid._rows.quiet_rows``)
against the Python run loop they stand in for.

- whole runs with and without them are the same bit for bit: every column of the trajectory
  (also the forces and the energy), the events and warnings, the step count, the fall, and
  the controller's state after the run; in every kind of mode (tilted, flat, sliding,
  double support under both rules, flight), with the hand-over to Python at each stage;
- the stroboscopic map's shifted clock runs compiled and equals its Python path;
- torque laws the kernel does not know, and a MuJoCo library that cannot be loaded, take the
  Python path (and give the same runs).

(``_kernels.state_torque``, the controller's call in the rows, is held to
``Controller.__call__`` in tests/control/test_kernels.py.)
"""

from __future__ import annotations

import collections
import contextlib

import numpy as np
import pytest
from compare import assert_same_controller

from tiltbot_mj import hybrid
from tiltbot_mj.control import controller as ctl
from tiltbot_mj.hybrid import _rows, quiet
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario as sc

COLUMNS = ("t", "q", "qd", "tau", "z", "zmp", "lam", "energy", "filter_active", "zmp_bounds",
           "saturated")  # fmt: skip


@contextlib.contextmanager
def _compiled_rows(on: bool):
    """Runs with the compiled rows (counting the rows they did and the stages they handed
    over at) or without them."""
    orig = quiet.QuietRows.__call__
    stats = collections.Counter()

    def counted(self, k, T, mode, q, qd, rows):
        got = orig(self, k, T, mode, q, qd, rows)
        if got is not None:
            stats["rows"] += got[0] - k
            stats[("stage", got[1])] += 1
            stats[("kind", mode.kind)] += got[0] - k
        return got

    quiet.QuietRows.__call__ = counted if on else (lambda self, *a: None)
    try:
        yield stats
    finally:
        quiet.QuietRows.__call__ = orig


def _hybrid_run(model, name, overrides, torque=None):
    """The scenario's hybrid trajectory as ``rollout`` runs it, and its controller."""
    s = sc.load(name, list(overrides))
    q0, qd0 = rollout.initial_state(model, s, 0)
    _, cdt, _ = rollout.resolve_timing(s, model.opt.timestep)
    ctrl = rollout.make_controller(model, s)
    law = ctrl if torque is None else torque(ctrl)
    tr = hybrid.simulate(
        hybrid.analytic_model(model), q0, qd0, law, s.sim.duration, control_dt=cdt,
        mu=hybrid.friction_of(model), slip=s.sim.friction == "coulomb",
    )  # fmt: skip
    return tr, ctrl


def _assert_same(a, b):
    for key in COLUMNS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert (a.steps, a.fell, repr(a.fall_time), a.error) == (
        b.steps,
        b.fell,
        repr(b.fall_time),
        b.error,
    )
    assert repr(a.events) == repr(b.events)  # exact floats, NaN too
    assert repr(a.warnings) == repr(b.warnings)


CASES = [
    ("stepover", ()),
    ("stepover", ("control.correction=false", "sim.friction='stick'")),
    ("walk", ("sim.duration=4.0",)),
    ("walk", ("sim.duration=3.0", "control.double_support='com'")),
    ("drop_edge", ()),
    ("flight", ()),
]


@pytest.mark.parametrize("name, overrides", CASES, ids=lambda c: str(c))
def test_whole_runs_with_and_without_the_compiled_rows_are_identical(model, name, overrides):
    """Every column, event, warning, the step count, the fall and the controller's state
    after the run are the same bit for bit; the compiled rows did most rows."""
    with _compiled_rows(True) as stats:
        a, ca = _hybrid_run(model, name, overrides)
    with _compiled_rows(False):
        b, cb = _hybrid_run(model, name, overrides)
    _assert_same(a, b)
    assert_same_controller(ca, cb, scratch_time=True)
    assert stats["rows"] > 0.8 * len(a.t), stats
    if name == "walk":  # every kind of mode, and every hand-over
        for kind in ("tilted", "flat", "double", "flight"):
            assert stats[("kind", kind)] > 0, stats
        for stage in (_rows.ROW_START, _rows.ROW_LOGGED):
            assert stats[("stage", stage)] > 0, stats
    if name == "flight":  # (a run that ends in the compiled rows)
        assert stats[("stage", _rows.ROWS_DONE)] == 1


def test_sliding_contacts_run_compiled(model):
    """The walk with Coulomb friction slides (the modes' ``slip``) in the compiled rows."""
    slid = collections.Counter()
    orig = quiet.QuietRows.__call__

    def spy(self, k, T, mode, q, qd, rows):
        got = orig(self, k, T, mode, q, qd, rows)
        if got is not None and mode.sliding:
            slid["rows"] += got[0] - k
        return got

    quiet.QuietRows.__call__ = spy
    try:
        a, _ = _hybrid_run(model, "walk", ("sim.duration=3.0",))
    finally:
        quiet.QuietRows.__call__ = orig
    assert slid["rows"] > 50


def test_shifted_clock_runs_compiled_and_equals_the_python_path(model):
    """``control.ShiftedClock`` (the stroboscopic map's torque law): compiled rows, the same
    run as without them, and the same run as the unshifted controller on the shifted grid."""

    def shifted(ctrl):
        return ctl.ShiftedClock(ctrl, 1.25)

    with _compiled_rows(True) as stats:
        a, _ = _hybrid_run(model, "walk", ("sim.duration=1.0",), torque=shifted)
    with _compiled_rows(False):
        b, _ = _hybrid_run(model, "walk", ("sim.duration=1.0",), torque=shifted)
    _assert_same(a, b)
    assert stats["rows"] > 0.8 * len(a.t)


class _Subclass(ctl.Controller):
    """A controller whose call the kernel cannot know."""

    def __call__(self, t, q, qd, z):
        return 0.5 * super().__call__(t, q, qd, z)


def test_torque_laws_the_kernel_does_not_know_take_the_python_path(model, monkeypatch):
    """A plain function, a Controller subclass and a missing MuJoCo library: no compiled rows,
    and the runs are those of the Python loop."""
    s = sc.load("drop_edge")
    ctrl = rollout.make_controller(model, s)
    assert ctl.compiled_call(ctrl, 2) is not None
    assert ctl.compiled_call(lambda t, q, qd, z: np.zeros(5), 2) is None
    sub = _Subclass(model, ctrl.trajectory)
    assert ctl.compiled_call(sub, 2) is None
    monkeypatch.setattr(ctl._mjlib, "AVAILABLE", False)
    assert ctl.compiled_call(ctrl, 2) is None
    with _compiled_rows(True) as stats:
        a, _ = _hybrid_run(model, "drop_edge", ())
    monkeypatch.undo()
    assert stats["rows"] == 0
    with _compiled_rows(True) as stats:
        b, _ = _hybrid_run(model, "drop_edge", ())
    assert stats["rows"] > 0
    _assert_same(a, b)


def test_a_singular_matrix_in_the_rows_is_the_python_paths_error(model, monkeypatch):
    """An exception inside the compiled rows (a singular matrix) hands over at the last row
    done: the Python path takes that row from its start (and, for a real singular matrix,
    raises with its own message). Here the kernel is made to fail after logging its third
    row: the run is the same as without the compiled rows."""
    calls = collections.Counter()
    orig = _rows.quiet_rows

    def failing(k0, T, state, *args):
        info = args[-1]
        calls["n"] += 1
        if calls["n"] == 1:
            # two rows done, then the failure: state and info as the kernel leaves them
            orig(k0, T[: k0 + 3], state, *args)
            assert info[_rows.I_STAGE] == _rows.ROWS_DONE and info[_rows.I_ROW] == k0 + 2
            info[_rows.I_STAGE] = _rows.ROW_START  # (row k0 + 2 logged, not done)
            info[_rows.I_SAT] -= float(args[6][-1][k0 + 2])
            raise np.linalg.LinAlgError("singular matrix")
        return orig(k0, T, state, *args)

    with _compiled_rows(False):
        b, cb = _hybrid_run(model, "drop_edge", ("sim.duration=0.05",))
    monkeypatch.setattr(_rows, "quiet_rows", failing)
    a, ca = _hybrid_run(model, "drop_edge", ("sim.duration=0.05",))
    assert calls["n"] >= 2
    _assert_same(a, b)
    assert_same_controller(ca, cb, scratch_time=True)

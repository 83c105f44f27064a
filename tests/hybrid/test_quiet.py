"""The compiled quiet interval (``hybrid.quiet``, ``hybrid._event_kernels.quiet_interval``) and the
compiled force check (``hybrid._event_kernels.consistent_as_is``) against the Python paths they stand
in for.

- its event functions are ``events.EventSurfaces``'s, bit for bit, in every kind of mode (each
  edge tilted, each foot flat, sliding both ways, double support; friction sliding or held);
- on intervals taken from real runs it gives the Python path's state bit for bit when no event
  fires, and declines every interval in which the Python path finds an event;
- whole runs with it equal whole runs without it, bit for bit (logs and events);
- the force check keeps a mode exactly where ``SmoothSwitch._consistent`` keeps it, and the
  forces it leaves in the force cache are the cache's own, bit for bit.
"""

import contextlib
import dataclasses

import numpy as np
import pytest
from test_hybrid_kernels import MU, _modes, _states

from tiltbot_mj import hybrid
from tiltbot_mj.hybrid import _event_kernels, _kernels, quiet, simulator
from tiltbot_mj.hybrid.dynamics import NQ, ForceCache, ModeFlow, generalized_torque
from tiltbot_mj.hybrid.events import EventSurfaces
from tiltbot_mj.hybrid.modes import Mode
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario as sc
from tiltbot_mj.sim.log import ARRAY_FIELDS


@pytest.fixture(scope="module")
def am(model):  # ``model``: the session's (tests/conftest.py)
    return hybrid.analytic_model(model)


def _kernel_events(qi, mode, y0, y1, tau, lam0, lam1):
    """The kernel's event functions of a segment from y0, at y1: ``(g (n,), on (n,))``."""
    touch, force, fric, cfg, _ = qi._spec(mode)
    dyn = qi.dyn
    parts, coef, mu = dyn.parts(mode), dyn.fn.coef, float(dyn.mu)
    n = (
        len(touch)
        + len(force)
        + len(qi.fall_pts)
        + 4
        + len(fric)
        + int(cfg[_event_kernels.CONE_ON])
    )
    f = np.zeros((4, 2))
    raw0, raw1, d, on = np.empty(n), np.empty(n), np.zeros(n), np.ones(n, bool)
    for y, lam, raw in ((y0, lam0, raw0), (y1, lam1, raw1)):
        args = (y[:NQ], y[NQ:], lam, coef, parts, mu, touch, force, fric, qi.fall_pts, cfg, f)
        assert _event_kernels.event_raw(*args, raw) == n
    _event_kernels.event_offsets(
        raw0, len(touch), len(force), len(qi.fall_pts) + 4, fric, cfg, d, on
    )
    return raw1 + d, on


@pytest.mark.parametrize("slip", [True, False], ids=["coulomb", "stick"])
@pytest.mark.parametrize(
    "mode", _modes() + [Mode("flight")], ids=lambda m: f"{m.kind}-{m.point}-{m.slip}"
)
def test_event_functions_equal_the_python_surfaces_in_every_mode(am, mode, slip):
    """``_event_kernels.event_raw`` + ``event_offsets`` at a state y1 of a segment started at y0 are
    ``EventSurfaces.values`` there, bit for bit (the events that can fire)."""
    sim = hybrid.HybridSimulator(am, mu=MU, slip=slip)
    run = simulator._Run(sim, None)
    qi = run.quiet
    checked = 0
    for q, qd, tau in _states(4, seed=11):
        y0 = np.concatenate([q, 0.1 * qd])
        y1 = y0 + 1e-3 * np.sin(np.arange(16.0))
        tau_full = generalized_torque(tau)
        flow = ModeFlow(sim.dynamics, mode, tau_full)
        try:
            f0 = ForceCache(sim.dynamics)(mode, y0[:NQ], y0[NQ:], tau)[2]
            _, lam1, _ = flow.evaluate(y1)
        except np.linalg.LinAlgError:
            continue
        ev = EventSurfaces(flow, y0[:NQ], y0[NQ:], f0, sim.options, run.coulomb)
        g_py = ev.values(0.0, y1)
        out = np.empty(2 * NQ + 6)
        k = _kernels.contact_rhs(y0[:NQ], y0[NQ:], tau_full, am._coef, sim.dynamics.parts(mode),
                                 sim.dynamics.ja, float(sim.dynamics.mu), out)  # fmt: skip
        lam0 = out[2 * NQ : 2 * NQ + k].copy()
        _kernels.contact_rhs(y1[:NQ], y1[NQ:], tau_full, am._coef, sim.dynamics.parts(mode),
                             sim.dynamics.ja, float(sim.dynamics.mu), out)  # fmt: skip
        g, on = _kernel_events(qi, mode, y0, y1, tau, lam0, out[2 * NQ : 2 * NQ + k])
        np.testing.assert_array_equal(g[on], g_py)
        checked += 1
    assert checked >= 2


@contextlib.contextmanager
def _python_rows():
    """Runs without the compiled rows (``quiet.QuietRows``, tests/hybrid/test_quiet_rows.py),
    so that every interval goes through ``_Run._interval`` and its quiet path."""
    orig = quiet.QuietRows.__call__
    quiet.QuietRows.__call__ = lambda self, *a: None
    try:
        yield
    finally:
        quiet.QuietRows.__call__ = orig


def _intervals(model, name, overrides=(), n=300):
    """The quiet-interval requests ``(t, t1, mode, q, qd, tau)`` of the hybrid run of scenario
    ``name``: every one the quiet path declined and the first ``n`` it took."""
    seen, orig = [], quiet.QuietInterval.__call__
    took = [0]

    def spy(self, t, t1, mode, q, qd, tau):
        done = orig(self, t, t1, mode, q, qd, tau)
        if done is None or took[0] < n:
            took[0] += done is not None
            seen.append((t, t1, mode, q.copy(), qd.copy(), tau.copy()))
        return done

    quiet.QuietInterval.__call__ = spy
    try:
        with _python_rows():
            rollout.run(model, sc.load(name, list(overrides)), engine="hybrid")
    finally:
        quiet.QuietInterval.__call__ = orig
    return seen


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("drop_edge", ()),
        ("stepover", ("sim.duration=2.2",)),
        ("stepover", ("sim.duration=2.2", "sim.friction='stick'")),
        ("walk", ("sim.duration=2.0",)),
        ("flight", ()),
    ],
)
def test_quiet_interval_equals_the_python_segment(model, am, name, overrides):
    """Each interval of a run, integrated by the quiet path and by ``_Run._segment``: where the
    Python path reaches t1 with no event, the quiet path gives its state and step count bit
    for bit; where the Python path stops at an event, the quiet path declines."""
    s = sc.load(name, list(overrides))
    slip = s.sim.friction == "coulomb"
    sim = hybrid.HybridSimulator(am, mu=hybrid.friction_of(model), slip=slip)
    took = declined = 0
    for t, t1, mode, q, qd, tau in _intervals(model, name, overrides):
        run = simulator._Run(sim, None)
        got = run.quiet(t, t1, mode, q, qd, tau)
        t_end, q_py, qd_py, fired = run._segment(t, t1, mode, q, qd, tau)
        if fired:
            assert got is None, f"an event at t = {t_end} but the quiet path went on"
            declined += 1
            continue
        assert got is not None
        np.testing.assert_array_equal(got[0], q_py)
        np.testing.assert_array_equal(got[1], qd_py)
        assert got[2] == run.steps
        took += 1
    assert took >= 200  # (the flight scenario has 250 intervals)
    if name in ("drop_edge", "walk"):  # touchdowns and releases inside intervals
        assert declined >= 1


def _run(model, name, overrides, use_quiet):
    orig = quiet.QuietInterval.__call__
    calls = {"quiet": 0}

    def counted(self, *a):
        done = orig(self, *a)
        calls["quiet"] += done is not None
        return done

    quiet.QuietInterval.__call__ = counted if use_quiet else (lambda self, *a: None)
    try:
        with _python_rows():
            log = rollout.run(model, sc.load(name, list(overrides)), engine="hybrid")
    finally:
        quiet.QuietInterval.__call__ = orig
    return log, calls["quiet"]


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("stepover", ()),
        ("stepover", ("control.correction=false", "sim.friction='stick'")),
        ("walk", ("sim.duration=3.0",)),
        ("drop_flat", ()),
    ],
)
def test_whole_runs_with_and_without_the_quiet_path_are_identical(model, name, overrides):
    """The same log and events, bit for bit, with the quiet path and with the Python path
    alone; the quiet path took most intervals."""
    a, n_quiet = _run(model, name, overrides, True)
    b, _ = _run(model, name, overrides, False)
    assert n_quiet > 0.5 * len(a.t)
    for key in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert (a.steps, a.fell, repr(a.fall_time)) == (b.steps, b.fell, repr(b.fall_time))
    assert len(a.events) > 0 and repr(a.events) == repr(b.events)  # exact floats, NaN too


def _check_both_ways(sim, mode, q, qd, tau):
    """``(kernel verdict, Python keeps the mode, a sliding contact not moving its way faster
    than stick_vtol)`` on fresh run objects; the forces the kernel primed equal the force
    cache's own, bit for bit."""
    run = simulator._Run(sim, None)
    try:
        as_is = run.switch._as_is(mode, q, qd, tau)
    except np.linalg.LinAlgError:
        return None
    if mode.kind != "flight":
        primed = run.forces._val
        fresh = ForceCache(sim.dynamics)(mode, q, qd, tau)
        for a, b in zip(primed, fresh):
            np.testing.assert_array_equal(a, b)
    run2 = simulator._Run(sim, None)
    try:
        kept = run2.switch._consistent(0.0, mode, q, qd, tau) is mode
    except np.linalg.LinAlgError:
        return None
    kept = kept and not run2.record.events
    at_rest = sim.options.slip_on and any(
        p.slip and p.slip * run2.coulomb.slip_velocity(p, q, qd) <= sim.options.stick_vtol
        for p in (mode.parts if mode.kind == "double" else (mode,))
    )
    return as_is, kept, at_rest


@pytest.mark.parametrize("slip", [True, False], ids=["coulomb", "stick"])
@pytest.mark.parametrize("mode", _modes(), ids=lambda m: f"{m.kind}-{m.point}-{m.slip}")
def test_force_check_keeps_a_mode_where_the_python_check_does(am, mode, slip):
    """Random states in every kind of mode: the kernel keeps the mode exactly when the Python
    check does (but leaves a sliding contact that does not move its way to Python: its stick
    test needs another solve)."""
    sim = hybrid.HybridSimulator(am, mu=MU, slip=slip)
    for q, qd, tau in _states(6, seed=5):
        got = _check_both_ways(sim, mode, q, 0.1 * qd, 20 * tau)
        if got is None:
            continue
        as_is, kept, at_rest = got
        assert as_is == (kept and not at_rest)


@pytest.mark.parametrize("name", ["stepover", "walk"])
def test_force_check_on_the_states_of_a_run(model, am, name):
    """At the control instants of real runs (mostly consistent states, all kinds of mode the
    run visits) the kernel and the Python check agree, and the kernel keeps most modes."""
    sim = hybrid.HybridSimulator(am, mu=hybrid.friction_of(model), slip=True)
    kept_count = n = 0
    for t, _, mode, q, qd, tau in _intervals(model, name, ["sim.duration=2.5"], n=400):
        got = _check_both_ways(sim, mode, q, qd, tau)
        if got is None or mode.kind == "flight":
            continue
        as_is, kept, at_rest = got
        assert as_is == (kept and not at_rest), (t, mode)
        kept_count += as_is
        n += 1
    assert n > 300 and kept_count > 0.8 * n


@pytest.mark.parametrize("mode", _modes(), ids=lambda m: f"{m.kind}-{m.point}-{m.slip}")
def test_compiled_projection_equals_the_newton_projection(am, mode):
    """``ContactDynamics.project`` (``_kernels.project_as_is`` when q is on the constraints)
    against its Python path ``_project_newton``, bit for bit: on states the Newton steps put
    on the constraints (the compiled path taken) and on states 1e-9 off them (declined)."""
    dyn = hybrid.HybridSimulator(am, mu=MU).dynamics
    taken = 0
    for q, qd, _ in _states(5, seed=9):
        # the mode's anchors where its edges are at q, then q moved off and projected back
        e = am.edge_positions(q)
        parts = mode.parts if mode.kind == "double" else (mode,)
        held = tuple(
            dataclasses.replace(p, anchor=tuple(e[p.point]), angle=float(am.foot_angles(q)[p.foot]))
            for p in parts
        )
        m = dataclasses.replace(mode, parts=held) if mode.kind == "double" else held[0]
        try:
            q_on, _ = dyn._project_newton(m, q + 1e-6 * np.cos(np.arange(8.0)), qd)
            for dq in (0.0, 1e-9):
                qq = q_on + dq
                out = np.empty(NQ + 6)
                k = _kernels.project_as_is(qq, qd, am._coef, dyn.parts(m), dyn.anchors(m),
                                           dyn.ja, float(dyn.mu), out)  # fmt: skip
                assert (k == -2) == (dq > 0 or np.max(np.abs(dyn.violation(m, qq))) >= 1e-14)
                taken += k != -2
                a, b = dyn.project(m, qq, qd), dyn._project_newton(m, qq, qd)
                np.testing.assert_array_equal(a[0], b[0])
                np.testing.assert_array_equal(a[1], b[1])
        except np.linalg.LinAlgError:
            continue
    assert taken >= 2

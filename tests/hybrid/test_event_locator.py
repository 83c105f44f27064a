"""The compiled root refinement of the hybrid engine's events (``hybrid.quiet.EventLocator``,
``hybrid._event_kernels.locate_roots``) against ``scipy.optimize.brentq`` on the Python event
functions, which it stands in for:

- at every event located in real runs (touchdowns, releases, friction switches, flight), the
  roots are brentq's bit for bit, and so is the dense output it evaluates;
- whole runs with and without it are the same bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from tiltbot_mj.hybrid import _event_kernels, integrator, quiet, simulator
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario as sc

CASES = [
    ("walk", ("sim.duration=3.0",)),
    ("stepover", ("control.correction=false",)),
    ("drop_edge", ()),
]


def _located(model, name, overrides):
    """Each compiled location of a run: (roots, the Python roots, the dense output's states at
    the roots by both)."""
    orig_call, orig_integrate = quiet.EventLocator.__call__, integrator.integrate
    seen = []
    gones = []

    def spy_integrate(*args, **kw):
        gones.append(args[11] if len(args) > 11 else kw.get("gone"))
        return orig_integrate(*args, **kw)

    def spy(self, active, t_old, t_new, sol):
        roots = orig_call(self, active, t_old, t_new, sol)
        gone = gones[-1]
        ref = [
            brentq(integrator._on_dense, t_old, t_new, args=(gone, i, sol), xtol=integrator.XTOL,
                   rtol=integrator.XTOL)
            for i in active
        ]  # fmt: skip
        seen.append((roots, np.array(ref), sol))
        return roots

    quiet.EventLocator.__call__ = spy
    simulator.integrate = spy_integrate
    try:
        rollout.run(model, sc.load(name, list(overrides)), engine="hybrid")
    finally:
        quiet.EventLocator.__call__ = orig_call
        simulator.integrate = orig_integrate
    return seen


@pytest.mark.parametrize("name, overrides", CASES, ids=str)
def test_roots_are_brentqs_bit_for_bit(model, name, overrides):
    seen = _located(model, name, overrides)
    assert len(seen) >= 2
    for roots, ref, sol in seen:
        assert roots is not None
        np.testing.assert_array_equal(roots, ref)
        y = np.empty(16)
        for r in roots:  # the compiled dense output is the Python one
            _event_kernels.dense_state(r, sol.t_old, sol.h, np.array(sol.F), sol.y_old, y)
            np.testing.assert_array_equal(y, sol(r))


@pytest.mark.parametrize("name, overrides", CASES, ids=str)
def test_whole_runs_with_and_without_the_compiled_location_are_identical(model, name, overrides):
    s = sc.load(name, list(overrides))
    a = rollout.run(model, s, engine="hybrid")
    orig = quiet.EventLocator.__call__
    quiet.EventLocator.__call__ = lambda self, *args: None  # brentq in Python
    try:
        b = rollout.run(model, s, engine="hybrid")
    finally:
        quiet.EventLocator.__call__ = orig
    for key in ("t", "q", "qd", "tau", "z", "zmp"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert repr(a.events) == repr(b.events) and a.steps == b.steps
    assert len(a.events) > 0

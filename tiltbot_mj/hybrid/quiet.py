"""A control interval that no event interrupts, as one compiled call.

Most control intervals of a run stay in one contact mode from start to end. For those,
:class:`QuietInterval` integrates the whole interval in one call of
:func:`tiltbot_mj.hybrid._kernels.quiet_interval`: the Runge-Kutta steps of
:func:`tiltbot_mj.hybrid.integrator.integrate` and, after each, the event functions of
:class:`tiltbot_mj.hybrid.events.EventSurfaces` (the same functions, offsets and directions,
compiled). If any event surface is crossed (or a step fails), the call is discarded and the run
integrates the interval in Python as before, from its start; so the compiled path only ever
gives the result the Python path gives (the tests compare whole runs bit for bit).

It serves the analytic model (its compiled functions) in every mode and the explicit
Runge-Kutta methods; anything else takes the Python path.
"""

from __future__ import annotations

import numpy as np

from tiltbot_mj._compile import call
from tiltbot_mj.hybrid import _kernels
from tiltbot_mj.hybrid.dynamics import NQ, ContactDynamics, cached, generalized_torque
from tiltbot_mj.hybrid.friction import Coulomb
from tiltbot_mj.hybrid.modes import DOUBLE, FLIGHT, TILTED, Mode, parts_of
from tiltbot_mj.hybrid.options import HybridOptions

_I64 = np.int64


class QuietInterval:
    """The compiled path of an uninterrupted control interval of one run (see the module).

    Args:
      dyn: the run's contact dynamics; opt: its options (``settle_force`` resolved);
      coulomb: its friction switches; tab: the integrator's tableau (None: an implicit method,
      no compiled path).

    Call ``quiet(t, t1, mode, q, qd, tau)`` (q, qd (8,), tau (5,)): ``(q, qd, steps, cone)`` at
    t1 (before the end-of-interval projection; ``cone`` the cone margin at t for
    ``RunRecord.cone`` when friction is assumed to hold, else None), or None when the interval
    needs the Python path.
    """

    def __init__(self, dyn: ContactDynamics, opt: HybridOptions, coulomb: Coulomb, tab):
        self.dyn, self.opt, self.coulomb, self.tab = dyn, opt, coulomb, tab
        fn = dyn.fn
        self.on = tab is not None and fn.coef is not None
        if not self.on:
            return
        self.fall_pts = np.array(
            [[k, s / fn.link_length, r] for k, s, r in fn.fall.points], float
        ).reshape(-1, 3)
        if tab.dop:
            self.E, self.E3, self.E5 = np.zeros(0), tab.E3, tab.E5
        else:
            self.E, self.E3, self.E5 = tab.E, np.zeros(0), np.zeros(0)
        self.K = np.empty((tab.n + 1, 2 * NQ))
        self._specs: dict = {}

    def _spec(self, mode: Mode):
        """The mode's event layout (as ``EventSurfaces`` sets it up): touchdown edges, force
        edges, friction rows (int64 (n, 4): a part's edges (-1 none), its point and slip) and
        cfg (cached)."""
        return cached(self._specs, mode, self._make_spec)

    def _make_spec(self, mode: Mode):
        opt, coulomb, k = self.opt, self.coulomb, _kernels
        touch = np.array([e for e in range(4) if e not in mode.edges], _I64)
        force = np.zeros(0, _I64)
        if not (mode.kind == TILTED and mode.settled):
            force = np.array(mode.edges, _I64)
        fric = []
        if coulomb.slip_on:
            for part in parts_of(mode):
                if not (part.kind == TILTED and part.settled):
                    edges = part.edges
                    b = edges[1] if len(edges) > 1 else -1
                    fric.append((edges[0], b, part.point, part.slip))
        cfg = np.zeros(k.CFG_SIZE)
        cfg[k.TOUCH_SLACK], cfg[k.FORCE_SLACK] = opt.touch_slack, opt.force_slack
        cfg[k.FORCE_BASE] = opt.settle_force if mode.settled else 0.0
        cfg[k.FALL_HEIGHT], cfg[k.MU_F] = opt.fall_height, coulomb.mu
        cone_on = opt.mu is not None and mode.kind != FLIGHT and not coulomb.slip_on
        cfg[k.MU_CONE], cfg[k.CONE_ON] = (float(opt.mu), 1.0) if cone_on else (0.0, 0.0)
        cfg[k.DOUBLE] = float(mode.kind == DOUBLE)
        cfg[k.FOOT_H] = self.dyn.fn.foot_height
        cfg[k.STICK_SLACK] = opt.stick_vtol * 1e-2
        return touch, force, np.array(fric, _I64).reshape(-1, 4), cfg, cone_on

    def __call__(self, t, t1, mode: Mode, q, qd, tau):
        if not self.on or self.coulomb.muted:
            return None
        touch, force, fric, cfg, cone_on = self._spec(mode)
        dyn, tab, opt = self.dyn, self.tab, self.opt
        y0 = np.concatenate([q, qd])
        y = np.empty(2 * NQ)
        info = np.zeros(2)
        args = (float(t), float(t1), y0, self.K, tab.A2, tab.B, tab.C, tab.n, tab.exponent,
                self.E, self.E3, self.E5, tab.dop, float(opt.rtol), float(opt.atol),
                generalized_torque(tau), dyn.fn.coef, dyn.parts(mode), dyn.ja, float(dyn.mu),
                touch, force, fric, self.fall_pts, cfg, y, info)  # fmt: skip
        if call(_kernels.quiet_interval, *args) != 0:
            return None
        return y[:NQ].copy(), y[NQ:].copy(), int(info[0]), (float(info[1]) if cone_on else None)

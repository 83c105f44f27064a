"""A control interval that no event interrupts, as one compiled call.

Most control intervals of a run stay in one contact mode from start to end. For those,
:class:`QuietInterval` integrates the whole interval in one call of
:func:`tiltbot_mj.hybrid._event_kernels.quiet_interval`: the Runge-Kutta steps of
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
from tiltbot_mj.control import _kernels as _ck
from tiltbot_mj.control.controller import compiled_call, compiled_done
from tiltbot_mj.hybrid import _event_kernels, _kernels, _rows
from tiltbot_mj.hybrid.dynamics import NQ, ContactDynamics, cached, generalized_torque
from tiltbot_mj.hybrid.friction import Coulomb
from tiltbot_mj.hybrid.integrator import XTOL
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
        opt, coulomb, k = self.opt, self.coulomb, _event_kernels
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
        if call(_event_kernels.quiet_interval, *args) != 0:
            return None
        return y[:NQ].copy(), y[NQ:].copy(), int(info[0]), (float(info[1]) if cone_on else None)


class EventLocator:
    """The compiled root refinement of a segment's events
    (:func:`tiltbot_mj.hybrid._event_kernels.locate_roots`), ``integrate``'s ``locate``: the
    event functions of ``EventSurfaces`` (the kernel's, bit for bit) on DOP853's dense output,
    Brent's method as ``scipy.optimize.brentq`` runs it, so the same roots.

    Args: the run's :class:`QuietInterval`, the segment's mode, its start ``(q, qd)`` (8,) each,
    the torque ``tau`` (5,) and its ``EventSurfaces`` (their order maps onto the kernel's).
    Call ``locate(active, t_old, t_new, sol)``: the roots (len(active),), or None (brentq's
    errors, or a layout the kernel does not have) to leave them to brentq.
    """

    def __init__(self, quiet: QuietInterval, mode: Mode, q, qd, tau, surfaces):
        self.quiet, self.mode, self.n = quiet, mode, len(surfaces)
        self.y0, self.tau_full = np.concatenate([q, qd]), generalized_torque(tau)
        self.args = None

    def _setup(self):
        """The kernel's event layout and the offsets at the segment's start (as
        ``QuietInterval``'s), and the map from ``EventSurfaces``' order to it; None if they
        do not match."""
        quiet, dyn, y0 = self.quiet, self.quiet.dyn, self.y0
        touch, force, fric, cfg, _ = quiet._spec(self.mode)
        parts, coef, ja, mu = dyn.parts(self.mode), dyn.fn.coef, dyn.ja, float(dyn.mu)
        out = np.empty(2 * NQ + 6)
        k = call(_kernels.contact_rhs, y0[:NQ], y0[NQ:], self.tau_full, coef, parts, ja, mu, out)
        ng = call(_event_kernels.n_events, touch, force, quiet.fall_pts, fric, cfg)
        raw, d, on = np.empty(ng), np.zeros(ng), np.ones(ng, np.bool_)
        f = np.zeros((4, 2))
        call(_event_kernels.event_raw, y0[:NQ], y0[NQ:], out[2 * NQ : 2 * NQ + k], coef, parts, mu,
             touch, force, fric, quiet.fall_pts, cfg, f, raw)  # fmt: skip
        call(_event_kernels.event_offsets, raw, len(touch), len(force), len(quiet.fall_pts) + 4,
             fric, cfg, d, on)  # fmt: skip
        kmap = np.flatnonzero(on).astype(np.int64)
        if len(kmap) != self.n:
            return None
        args = (self.tau_full, coef, parts, ja, mu, touch, force, fric, quiet.fall_pts, cfg, d)
        return kmap, args

    def __call__(self, active, t_old, t_new, sol):
        if self.args is None:
            self.args = self._setup() or False
        if self.args is False:
            return None
        kmap, args = self.args
        roots = np.empty(len(active))
        F = np.array(sol.F)
        try:
            bad = call(_event_kernels.locate_roots, kmap[active], float(t_old), float(t_new),
                       float(sol.h), F, sol.y_old, *args, XTOL, XTOL, roots)  # fmt: skip
        except np.linalg.LinAlgError:
            return None  # (the Python refinement raises it with its message)
        return None if bad else roots


class QuietRows:
    """The compiled rows of one run (:func:`tiltbot_mj.hybrid._rows.quiet_rows`): the run
    loop's control steps in one mode, each with its torque, force check, log row, quiet
    interval and projection, in one call for as many rows as no switch, event or warning
    interrupts; the Python path takes over at the row where one does (the tests compare whole
    runs bit for bit).

    Args:
      quiet: the run's :class:`QuietInterval`; switch: its smooth switch
      (``switching.SmoothSwitch``); record: its ``RunRecord``; torque: its torque law (the
      compiled path needs a plain ``tiltbot_mj.control.Controller`` or a ``ShiftedClock`` of one).

    Call ``quiet_rows(k, T, mode, q, qd, rows)`` (T (n,) the control instants, ``rows`` the log's
    arrays, ``(q, qd)`` (8,) each the state at ``T[k]``): None (row k is Python's), or
    ``(k1, stage, q, qd, tau, steps, declined)``: rows before ``k1`` done; ``stage``
    ``_rows.ROW_START`` (``(q, qd)`` at ``T[k1]``, its row to be done), ``_rows.ROW_LOGGED``
    (row ``k1`` logged, its interval to run under ``tau`` (5,); ``declined``: the quiet
    interval declined it, so that its Python path need not try) or ``_rows.ROWS_DONE`` (the
    last row logged).
    """

    def __init__(self, quiet: QuietInterval, switch, record, torque):
        self.quiet, self.switch, self.record, self.torque = quiet, switch, record, torque
        self.on = quiet.on and torque is not None

    def __call__(self, k, T, mode: Mode, q, qd, rows):
        if not self.on or self.quiet.coulomb.muted:
            return None
        cc = compiled_call(self.torque, mode.z)
        if cc is None:
            return None
        ctrl, t_offset, ctl = cc[0], cc[1], cc[2:]
        quiet, dyn, tab = self.quiet, self.quiet.dyn, self.quiet.tab
        touch, force, fric, cfg, cone_on = quiet._spec(mode)
        kind = {FLIGHT: 0, TILTED: _kernels.TILTED_CODE, DOUBLE: _rows.DOUBLE_CODE}.get(
            mode.kind, _kernels.FLAT_CODE
        )
        point = max(mode.point, 0)  # (not read in flight or double support)
        r0 = 0 if mode.slip else 1
        mode_args = (int(mode.z), kind, int(point), r0, dyn.parts(mode), dyn.fn.coef, dyn.ja,
                     float(dyn.mu))  # fmt: skip
        quiet_args = (quiet.K, tab.A2, tab.B, tab.C, tab.n, tab.exponent, quiet.E, quiet.E3,
                      quiet.E5, tab.dop, float(quiet.opt.rtol), float(quiet.opt.atol), touch,
                      force, fric, quiet.fall_pts, cfg, bool(cone_on),
                      bool(self.record.outside_cone))  # fmt: skip
        anchors = dyn.anchors(mode) if mode.kind != FLIGHT else np.zeros((0, 3))
        state = np.concatenate([q, qd])
        cout, prev = np.empty(_ck.OUT_SIZE), np.empty(_ck.OUT_SIZE)
        info = np.zeros(_rows.N_INFO)
        table = tuple(rows[c] for c in _COLUMNS)
        try:
            call(_rows.quiet_rows, k, T, state, mode_args, t_offset, ctl,
                 self.switch.as_is_args(mode), quiet_args, anchors, table, cout, prev,
                 info)  # fmt: skip
        except np.linalg.LinAlgError:
            pass  # state and info say where: the Python path raises it with its message
        k1, stage = int(info[_rows.I_ROW]), int(info[_rows.I_STAGE])
        sat = info[_rows.I_SAT]
        if stage != _rows.ROW_START:
            t, out, foot = float(T[k1]) + t_offset, cout, info[_rows.I_FOOT]
        elif info[_rows.I_PREV]:
            t, out, foot = float(T[k1 - 1]) + t_offset, prev, info[_rows.I_PREV_FOOT]
        else:
            out = None
        if out is not None:
            compiled_done(ctrl, t, mode.z, out, foot, sat)
        tau = cout[_ck.TAU : _ck.TAU + 5] if stage == _rows.ROW_LOGGED else None
        quiet_declined = bool(info[_rows.I_NOT_QUIET])
        return (k1, stage, state[:NQ].copy(), state[NQ:].copy(), tau, int(info[_rows.I_STEPS]),
                quiet_declined)  # fmt: skip


# the log's columns in the order of _rows.quiet_rows's ``rows``
_COLUMNS = ("q", "qd", "tau", "z", "zmp", "lam", "energy", "filter_active", "zmp_bounds",
            "saturated")  # fmt: skip

"""Explicit Runge-Kutta integration with event location, for one mode at a time.

The algorithm of ``scipy.integrate.solve_ivp`` with one of its explicit Runge-Kutta methods
(``RK23``, ``RK45``, ``DOP853``): the same step-size control, error norm and dense output,
and events located by ``brentq`` on the dense output to 4 machine epsilons of time, run by the
loop of :func:`integrate` instead of one solve_ivp call per control interval: the same steps
and roots, less overhead. All event functions are evaluated together (one call per state); a
root is refined on its event alone. Other solve_ivp methods (Radau, BDF, LSODA) go through
solve_ivp itself (:func:`integrate_solve_ivp`).

States y are (n,) arrays; ``fun(t, y) -> (n,)``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.integrate import DOP853, RK23, RK45, solve_ivp
from scipy.optimize import brentq

_EPS = np.finfo(float).eps
XTOL = 4 * _EPS  # brentq's xtol and rtol for an event's time
METHODS = {"RK23": RK23, "RK45": RK45, "DOP853": DOP853}


class Tableau:
    """Butcher tableau, error estimator and dense output of one of scipy's explicit
    Runge-Kutta methods (``RK23``, ``RK45``, ``DOP853``), for :func:`integrate`."""

    def __init__(self, name):
        c = METHODS[name]
        self.name = name
        self.n = int(c.n_stages)
        self.A = [np.array(c.A[s, :s], float) for s in range(self.n)]
        self.A2 = np.ascontiguousarray(c.A[: self.n, : self.n], float)  # for compiled steps
        self.B = np.array(c.B, float)
        self.C = np.array(c.C[: self.n], float)
        self.exponent = -1.0 / (c.error_estimator_order + 1)
        self.dop = name == "DOP853"
        if self.dop:
            self.E3, self.E5, self.D = (np.array(x, float) for x in (c.E3, c.E5, c.D))
            self.A_extra = [np.array(a, float) for a in c.A_EXTRA]
            self.C_extra = np.array(c.C_EXTRA, float)
        else:
            self.E, self.P = np.array(c.E, float), np.array(c.P, float)

    def error_norm(self, K, h, scale):
        """scipy's error norm of the step (accepted when < 1)."""
        if self.dop:
            e5 = (self.E5 @ K) / scale
            e3 = (self.E3 @ K) / scale
            n5, n3 = float(e5 @ e5), float(e3 @ e3)
            if n5 == 0.0 and n3 == 0.0:
                return 0.0
            return abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * len(scale))
        e = (self.E @ K) * h / scale
        return math.sqrt(float(e @ e) / len(scale))

    def dense(self, fun, t_old, t, y_old, y, f_old, f, K, h):
        """Dense output ``sol(t') -> y`` on [t_old, t] (DOP853: 3 extra stages)."""
        if self.dop:
            Kx = np.empty((self.n + 1 + len(self.A_extra), len(y)))
            Kx[: self.n + 1] = K
            for s, (a, c) in enumerate(zip(self.A_extra, self.C_extra), start=self.n + 1):
                Kx[s] = fun(t_old + c * h, y_old + (a[:s] @ Kx[:s]) * h)
            dy = y - y_old
            F = [dy, h * f_old - dy, 2 * dy - h * (f + f_old)] + list(h * (self.D @ Kx))
            F.reverse()
            return DopDense(F, t_old, h, y_old)
        Q = K.T @ self.P

        def sol(tt):
            x = (tt - t_old) / h
            return y_old + h * (Q @ np.cumprod(np.full(Q.shape[1], x)))

        return sol


class DopDense:
    """DOP853's dense output on [t_old, t_old + h]: ``sol(t') -> y``. ``F`` its coefficients
    (a list of (n,) arrays, in evaluation order); compiled code evaluates the same sum
    (``hybrid._event_kernels.dense_state``, on ``np.array(F)``)."""

    __slots__ = ("F", "t_old", "h", "y_old")

    def __init__(self, F, t_old, h, y_old):
        self.F, self.t_old, self.h, self.y_old = F, t_old, h, y_old

    def __call__(self, tt):
        x = (tt - self.t_old) / self.h
        out = np.zeros_like(self.y_old)
        for i, fi in enumerate(self.F):
            out += fi
            out *= x if i % 2 == 0 else 1 - x
        return out + self.y_old


_TABLEAUS: dict = {}


def tableau(name) -> Tableau:
    """The (shared) :class:`Tableau` of method ``name``."""
    if name not in _TABLEAUS:
        _TABLEAUS[name] = Tableau(name)
    return _TABLEAUS[name]


def _step(fun, t, y, f, h_abs, t1, snap, K, tab, rtol, atol):
    """One accepted step from ``(t, y)`` (``f = fun(t, y)``), shrinking the step on rejection:
    ``(t_new, y_new, f_new, h, h_abs of the next step)``, or None if the step size collapses.
    ``K`` (n_stages + 1, n) receives the stages."""
    A, B, C, n, expo = tab.A, tab.B, tab.C, tab.n, tab.exponent
    min_step = 10 * abs(np.nextafter(t, np.inf) - t)
    if h_abs < min_step:
        h_abs = min_step
    rejected = False
    while True:
        if h_abs < min_step:
            return None
        t_new = t + h_abs
        if t_new > t1 - snap:  # (also: do not leave a sliver of a few ulps to t1)
            t_new = t1
        h = t_new - t
        h_abs = abs(h)
        K[0] = f
        for s in range(1, n):
            K[s] = fun(t + C[s] * h, y + (A[s] @ K[:s]) * h)
        y_new = y + (B @ K[:n]) * h
        f_new = fun(t_new, y_new)
        K[n] = f_new
        scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
        err = tab.error_norm(K, h, scale)
        if err < 1:
            factor = 10.0 if err == 0 else min(10.0, 0.9 * err**expo)
            if rejected:
                factor = min(1.0, factor)
            return t_new, y_new, f_new, h, h_abs * factor
        # also a non-finite error (a state that blew up) rejects the step
        h_abs *= max(0.2, 0.9 * err**expo) if math.isfinite(err) else 0.2
        rejected = True


def _one_event(gfun, i, t, y) -> float:
    """Event i of ``gfun(t, y)``."""
    return gfun(t, y)[i]


def _on_dense(tt, gone, i, sol) -> float:
    """Event i at time ``tt`` on the dense output ``sol`` (the function brentq refines)."""
    return gone(i, tt, sol(tt))


class _SolveIvpEvent:
    """Event i of ``gfun`` as a solve_ivp event function (with ``terminal``, ``direction``)."""

    def __init__(self, gfun, i, terminal, direction):
        self.gfun, self.i = gfun, i
        self.terminal, self.direction = bool(terminal), float(direction)

    def __call__(self, t, y):
        return self.gfun(t, y)[self.i]


def integrate(
    fun, gfun, t0, t1, y0, direction, terminal, tab, rtol, atol, first_step, gone=None, step=None,
    locate=None,
):  # fmt: skip
    """Integrate ``y' = fun(t, y)`` from t0 to t1, stopping at the first terminal event.

    ``gfun(t, y) -> (n_events,)``: all event functions together; ``gone(i, t, y)``
    (optional) is event i alone, used by the root refinement. ``step(t, y, f, h_abs, t1, snap,
    K)`` (optional): a compiled equivalent of the Runge-Kutta step of ``fun`` (the same
    arguments and result as ``_step`` without ``fun`` and the tableau). ``locate(active, t,
    t_new, sol)`` (optional, DOP853): a compiled equivalent of the root refinement of the
    events ``active`` on the dense output ``sol`` (a :class:`DopDense`), their roots (the same
    as brentq's), or None to leave them to brentq. ``direction`` (n_events,) as
    solve_ivp's (-1: falling zero crossings only, 0: both), ``terminal`` (n_events,) bool.

    Returns ``(status, t, y, steps, t_events, y_events, message)``: status 0 (reached t1),
    1 (terminal event at t), -1 (step size collapsed); t_events / y_events per event.
    """
    t, y = t0, y0
    f = fun(t, y)
    h_abs = first_step
    g = gfun(t, y)
    nev = len(g)
    t_events = [[] for _ in range(nev)]
    y_events = [[] for _ in range(nev)]
    K = np.empty((tab.n + 1, len(y0)))
    steps = 0
    snap = 1e-13 * max(1.0, abs(t1))
    if gone is None:
        gone = functools.partial(_one_event, gfun)
    while t < t1:
        if step is None:
            done = _step(fun, t, y, f, h_abs, t1, snap, K, tab, rtol, atol)
        else:
            done = step(t, y, f, h_abs, t1, snap, K)
        if done is None:
            return (
                -1,
                t,
                y,
                steps,
                t_events,
                y_events,
                "Required step size is less than spacing between numbers.",
            )
        t_new, y_new, f_new, h, h_abs = done
        steps += 1
        g_new = gfun(t_new, y_new)
        active = np.nonzero(
            ((g <= 0) & (g_new >= 0) & (direction >= 0))
            | ((g >= 0) & (g_new <= 0) & (direction <= 0))
        )[0]
        if active.size:
            sol = tab.dense(fun, t, t_new, y, y_new, f, f_new, K, h)
            roots = None if (locate is None or not tab.dop) else locate(active, t, t_new, sol)
            if roots is None:
                roots = np.array(
                    [
                        brentq(_on_dense, t, t_new, args=(gone, i, sol), xtol=XTOL, rtol=XTOL)
                        for i in active
                    ]
                )
            term = terminal[active]
            stop = math.inf
            if term.any():
                stop = float(np.min(roots[term]))
            for i, r in zip(active, roots):
                if r <= stop:
                    t_events[i].append(float(r))
                    y_events[i].append(sol(r))
            if stop < math.inf:
                return 1, stop, sol(stop), steps, t_events, y_events, "event"
        t, y, f, g = t_new, y_new, f_new, g_new
    return 0, t, y, steps, t_events, y_events, "reached t1"


def integrate_solve_ivp(fun, gfun, t0, t1, y0, direction, terminal, method, rtol, atol, first_step):
    """:func:`integrate` through ``scipy.integrate.solve_ivp`` (any of its methods), with
    one wrapper per event; the same return value."""
    evs = [_SolveIvpEvent(gfun, i, terminal[i], direction[i]) for i in range(len(direction))]
    sol = solve_ivp(
        fun,
        (t0, t1),
        y0,
        method=method,
        rtol=rtol,
        atol=atol,
        events=evs or None,
        first_step=first_step,
    )
    steps = max(len(sol.t) - 1, 0)
    t_events = sol.t_events if evs else []
    y_events = sol.y_events if evs else []
    return sol.status, float(sol.t[-1]), sol.y[:, -1], steps, t_events, y_events, sol.message

"""Finite-difference Jacobians, Floquet multipliers and fixed points of return maps.

The numerical side of ``tiltbot analyze`` (:mod:`tiltbot_mj.studies.analyze`), free of the
robot: maps ``x (n,) -> (m,)`` given as callables.

Finite differences and their convergence. :func:`fd_jacobian` takes plain central
differences. :func:`structured_jacobian` takes them on a piecewise smooth map (the return map
of a hybrid gait jumps where an event crosses a control instant): a column whose two perturbed
runs do not both keep the base point's *structure* (for a gait: the mode at every control
instant and the sequence of events with their kinds) uses the one-sided difference of the side
that keeps it, and a column with neither side keeping it is retried with ``eps / 4`` (up to
:data:`MAX_HALVINGS` times) - a difference across a jump measures the jump, not the
derivative. Convergence (:func:`moduli_agree`): the moduli of the multipliers at ``eps`` and at
``eps / 4`` agree to ``CONVERGENCE_RTOL`` (relative) or ``CONVERGENCE_ATOL`` times the largest
modulus (at least 1; absolute, for the ~0 ones, whose finite-difference noise scales with the
size of the Jacobian).

Fixed points (:func:`newton`): damped Newton steps on ``P(x) - x`` with a finite-difference
Jacobian, each kept only if it shrinks the residual ``|P(x) - x|``.

The perturbed runs of a Jacobian are independent and deterministic; :func:`structured_jacobian`
spreads them over forked worker processes.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import typing

import numpy as np

MAX_HALVINGS = 3
CONVERGENCE_RTOL = 0.05
CONVERGENCE_ATOL = 1e-3
NEWTON_FRACTIONS = (1.0, 0.5, 0.25, 0.125, 0.0625)


class GaitFell(ValueError):
    """The robot fell (or never reached the section) while the return map was evaluated."""


def fd_jacobian(f: typing.Callable[[np.ndarray], np.ndarray], x, eps: float = 1e-5) -> np.ndarray:
    """Jacobian ``(m, n)`` of ``f: (n,) -> (m,)`` at ``x`` (n,) by central differences
    ``(f(x + eps_i e_i) - f(x - eps_i e_i)) / (2 eps_i)``; exact for affine ``f``, error
    O(eps^2). ``eps``: a positive scalar or (n,) per-coordinate steps."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError(f"x must be a finite 1-d array, got shape {x.shape}; pass the state")
    e_arr = (
        np.broadcast_to(np.asarray(eps, dtype=float), x.shape)
        if not isinstance(eps, (str, bytes))
        else None
    )
    if e_arr is None or not (np.all(np.isfinite(e_arr)) and np.all(e_arr > 0)):
        raise ValueError(
            f"eps must be a positive finite number (or one per coordinate), got {eps!r}"
        )
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = e_arr[i]
        cols.append((np.asarray(f(x + e), float) - np.asarray(f(x - e), float)) / (2 * e_arr[i]))
    return np.stack(cols, axis=1)


def floquet_multipliers(J: np.ndarray) -> np.ndarray:
    """Eigenvalues (n,) complex of the return map's Jacobian ``J`` (n, n), by decreasing
    modulus."""
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != J.shape[1] or not np.all(np.isfinite(J)):
        raise ValueError(f"J must be a finite square matrix, got shape {J.shape}")
    lam = np.linalg.eigvals(J)
    return lam[np.argsort(-np.abs(lam), kind="stable")]


_POOL_FN = None  # the function evaluated by forked workers (set before the fork)


def _pool_call(x):
    try:
        return _POOL_FN(x)
    except GaitFell as exc:
        return exc


def _worker_signals() -> None:
    """Workers take the default signal handling (the parent handles Ctrl-C and SIGTERM)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _map(fn, xs, workers: int):
    """``[fn(x) for x in xs]`` (GaitFell results returned, not raised), in ``workers`` forked
    processes when ``workers > 1`` (each run is independent and deterministic)."""
    global _POOL_FN
    _POOL_FN = fn
    try:
        if workers > 1 and len(xs) > 1 and "fork" in multiprocessing.get_all_start_methods():
            pool = multiprocessing.get_context("fork").Pool(
                min(workers, len(xs)), initializer=_worker_signals
            )
            try:
                return pool.map(_pool_call, list(xs))
            finally:
                pool.close()
                pool.join()
        return [_pool_call(x) for x in xs]
    finally:
        _POOL_FN = None


def structured_jacobian(
    evaluate, x, eps: float, base_structure, workers: int = 1, f0=None
) -> tuple[np.ndarray, list[str]]:
    """Jacobian ``(m, n)`` of a piecewise smooth map at ``x`` (n,) by differences that stay in
    the base point's smooth piece (module docstring).

    ``evaluate(x) -> (f(x) (m,), structure)``; ``base_structure``: the structure at ``x``.
    Per column: central difference if both ``x +- eps e_i`` keep the structure, else the
    one-sided difference of the side that keeps it (needs ``f(x)``: ``f0`` if given, else
    ``evaluate(x)`` when first needed), else retried with ``eps / 4`` (up to :data:`MAX_HALVINGS` times), else
    NaN. Returns ``(J, kinds)`` with ``kinds[i]`` in ``"central"``, ``"forward"``,
    ``"backward"``, ``"none"`` (with ``"/4"``, ``"/16"``, ... when the step was reduced)."""
    x = np.asarray(x, float)
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise ValueError(f"eps must be a positive finite number, got {eps!r}")
    n = x.size
    f0 = None if f0 is None else np.asarray(f0, float)
    J = [None] * n
    kinds = ["none"] * n
    todo = list(range(n))
    h = float(eps)
    for level in range(MAX_HALVINGS + 1):
        pts = []
        for i in todo:
            e = np.zeros(n)
            e[i] = h
            pts += [x + e, x - e]
        out = _map(evaluate, pts, workers)
        left = []
        for j, i in enumerate(todo):
            p, m_ = out[2 * j], out[2 * j + 1]
            ok_p = not isinstance(p, Exception) and p[1] == base_structure
            ok_m = not isinstance(m_, Exception) and m_[1] == base_structure
            suffix = "" if level == 0 else "/" + str(4**level)
            if ok_p and ok_m:
                J[i], kinds[i] = (p[0] - m_[0]) / (2 * h), "central" + suffix
            elif ok_p or ok_m:
                if f0 is None:
                    f0 = np.asarray(evaluate(x)[0], float)
                if ok_p:
                    J[i], kinds[i] = (p[0] - f0) / h, "forward" + suffix
                else:
                    J[i], kinds[i] = (f0 - m_[0]) / h, "backward" + suffix
            else:
                left.append(i)
        todo = left
        if not todo:
            break
        h /= 4
    size = next((c.size for c in J if c is not None), None)
    if size is None:
        size = np.asarray(evaluate(x)[0]).size
    for i in todo:
        J[i] = np.full(size, np.nan)
    return np.stack(J, axis=1), kinds


def moduli_agree(a, b) -> bool:
    """The moduli of two sets of multipliers agree: sorted, each pair within
    ``CONVERGENCE_RTOL`` relative or ``CONVERGENCE_ATOL * max(1, largest modulus)`` absolute (the
    finite-difference noise of a Jacobian scales with its size)."""
    a, b = np.sort(np.abs(a))[::-1], np.sort(np.abs(b))[::-1]
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return False
    atol = CONVERGENCE_ATOL * max(1.0, float(a[0]), float(b[0]))
    return bool(np.all(np.abs(a - b) <= atol + CONVERGENCE_RTOL * np.maximum(a, b)))


def workers_of(workers):
    if workers is None:
        return max(1, min(2, os.cpu_count() or 1))
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return workers


def eigen_modes(vecs, lam) -> list[dict]:
    """Eigenvectors (n, k) in a readable form: for each multiplier its vector's largest
    components (normalised to unit norm, phase of the largest entry removed)."""
    out = []
    for j in range(vecs.shape[1]):
        v = vecs[:, j]
        v = v / v[np.argmax(np.abs(v))]
        v = v / np.linalg.norm(v)
        out.append([[float(c.real), float(c.imag)] for c in v])
    return out


def newton(evaluate, jacobian, x, fx, jac, steps: int, fractions=NEWTON_FRACTIONS):
    """Damped chord-Newton steps on ``P(x) - x`` from ``x`` (n,) with ``fx = P(x)``.

    ``evaluate(x) -> P(x)`` (n,) (may raise ValueError: that step size is skipped);
    ``jacobian(x) -> (J (n, n), info)``, ``jac`` its value at ``x``. Each of the ``steps``
    steps solves ``(J - I) dx = -(P(x) - x)`` with the start's ``J`` (chord steps: a Jacobian
    costs 2n runs of the map, and from a start near the fixed point it barely changes over the
    steps) and takes the first fraction of ``dx`` in ``fractions`` that lowers the residual
    ``|P(x) - x|``; none: stop (also on a non-finite or singular ``J``). Returns ``(x, fx,
    residual, jac, log)``: ``jac`` the Jacobian at the returned ``x`` (evaluated there again
    after a step), ``log`` [fraction, residual] per accepted step.
    """
    n = x.size
    res = float(np.linalg.norm(fx - x))
    log = []
    for _ in range(steps):
        if not np.all(np.isfinite(jac[0])):
            break
        try:
            dx = -np.linalg.solve(jac[0] - np.eye(n), fx - x)
        except np.linalg.LinAlgError:
            break
        # damped: the map jumps where an event crosses a control instant, so a full step
        # may land where the linearisation does not hold; halve it until the residual shrinks
        for frac in fractions:
            try:
                x_new = x + frac * dx
                f_new = evaluate(x_new)
            except ValueError:
                continue
            r_new = float(np.linalg.norm(f_new - x_new))
            if r_new < res:
                break
        else:
            break
        log.append([frac, r_new])
        x, fx, res = x_new, f_new, r_new
    if log:
        jac = jacobian(x)
    return x, fx, res, jac, log

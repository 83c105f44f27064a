"""Desired joint trajectories: sums of cosines, the paper's heuristic trajectory family (sec. 3).

For joint i (``beta_i``, i = 1..5) and harmonics k = 1..K::

    beta_d_i(t) = offset_i + sum_k amplitude_ik * cos(2 pi frequency_ik * (t - t_start) + phase_ik)

with position, velocity and acceleration in closed form. Outside ``[t_start, t_end]`` the
trajectory holds the value it has at the nearer end, with zero velocity and acceleration.
Angles in rad, frequencies in Hz, times in s.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import numpy as np

from tiltbot_mj._compile import call
from tiltbot_mj.control._trajectory_kernels import eval_blend, eval_cosine, pack_blend, pack_cosine

NJ = 5


def _evaluate(kernel, packed: np.ndarray, t: float):
    """``(beta, beta_dot, beta_ddot)``, (5,) each, of a packed trajectory at time ``t`` by its
    compiled evaluation (the formulas above; tests/control/test_trajectories.py checks them against
    finite differences and closed forms)."""
    _check_time(t)
    bd, bdd, bddd = np.empty(NJ), np.empty(NJ), np.empty(NJ)
    call(kernel, float(t), packed, bd, bdd, bddd)
    return bd, bdd, bddd


def _floats(name: str, value) -> np.ndarray:
    """``value`` as a float array; ``TypeError`` (one line, naming ``name``) if it is not
    numbers, ``ValueError`` if it is a ragged nested list."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(
            f"{name} must be numbers (an array of shape (5,) or (5, K)), got {type(value).__name__}"
        )
    try:
        return np.asarray(value, dtype=float)
    except TypeError:
        raise TypeError(f"{name} must be numbers, got {value!r}") from None
    except ValueError:
        raise ValueError(
            f"{name} must be a rectangular array of numbers (5,) or (5, K), got {value!r}"
        ) from None


def _time(name: str, value) -> float:
    """``value`` as a float; ``TypeError`` naming ``name`` if it is not a real number."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be a real number (s), got {type(value).__name__}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number (s), got {value!r}") from None


def _check_time(t) -> None:
    """Raise a one-line TypeError/ValueError unless ``t`` is a finite real number."""
    try:
        finite = math.isfinite(t)
    except TypeError:
        raise TypeError(f"t must be a real number (s), got {type(t).__name__}") from None
    if not finite:
        raise ValueError(f"t must be finite, got {t}; pass the time in s")


def _as_matrix(name: str, value, k: int | None = None) -> np.ndarray:
    a = _floats(name, value)
    if a.ndim == 0:
        a = np.full((NJ, 1), float(a))
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != NJ:
        raise ValueError(f"{name} must have shape (5,) or (5, K), got {np.shape(value)}")
    if k is not None and a.shape[1] != k:
        if a.shape[1] == 1:
            a = np.repeat(a, k, axis=1)
        else:
            raise ValueError(f"{name} has {a.shape[1]} harmonics, amplitude has {k}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {value}")
    return a


@dataclasses.dataclass(frozen=True)
class CosineTrajectory:
    """Cosine-shaped desired trajectory of the five actuated joints.

    Attributes:
      offset: (5,) constant part, rad.
      amplitude: (5,) or (5, K) cosine amplitudes, rad.
      frequency: scalar, (5,) or (5, K) frequencies, Hz (broadcast over joints and harmonics).
      phase: scalar, (5,) or (5, K) phases, rad (broadcast over joints and harmonics).
      t_start, t_end: active window, s; the trajectory holds outside it.
    """

    offset: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray
    t_start: float = 0.0
    t_end: float = math.inf

    def __post_init__(self):
        off = _floats("offset", self.offset).reshape(-1)
        if off.shape != (NJ,) or not np.all(np.isfinite(off)):
            raise ValueError(f"offset must be 5 finite numbers, got {self.offset}")
        amp = _as_matrix("amplitude", self.amplitude)
        k = amp.shape[1]
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "amplitude", amp)
        object.__setattr__(self, "frequency", _as_matrix("frequency", self.frequency, k))
        object.__setattr__(self, "phase", _as_matrix("phase", self.phase, k))
        object.__setattr__(self, "t_start", _time("t_start", self.t_start))
        object.__setattr__(self, "t_end", _time("t_end", self.t_end))
        if not (math.isfinite(self.t_start) and self.t_end > self.t_start):
            raise ValueError(f"need a finite t_start < t_end, got {self.t_start}, {self.t_end}")
        # the constants of the compiled evaluation (_trajectory_kernels.pack_cosine)
        object.__setattr__(
            self,
            "packed",
            pack_cosine(
                self.offset,
                self.amplitude,
                2.0 * np.pi * self.frequency,
                self.phase,
                self.t_start,
                self.t_end,
            ),
        )

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired (beta, beta_dot, beta_ddot) at time ``t``, each of shape (5,)."""
        return _evaluate(eval_cosine, self.packed, t)

    def period(self) -> float:
        """Common period (s) when all non-zero frequencies are rational multiples, else ``inf``."""
        f = self.frequency[(self.amplitude != 0) & (self.frequency != 0)]
        if f.size == 0:
            return math.inf
        base = f.min()
        ratios = f / base
        if np.allclose(ratios, np.round(ratios), atol=1e-9):
            return 1.0 / base
        return math.inf


@dataclasses.dataclass(frozen=True)
class CosineBlendTrajectory:
    """Joint trajectory through key poses, each leg a half cosine (the stepover and walk shape).

    Between key pose ``P_k`` (at ``t_k``) and ``P_(k+1)`` (at ``t_k + T_k``) every joint follows

        beta_d(t) = P_k + (P_(k+1) - P_k) * (1 - cos(pi * s)) / 2,    s = (t - t_k) / T_k,

    a cosine of amplitude ``(P_(k+1) - P_k) / 2`` and frequency ``1 / (2 T_k)``, so the velocity
    is zero at every key pose and the acceleration is piecewise cosine (it jumps at the key
    poses; the computed-torque law follows such jumps exactly). Before ``t_start`` the
    trajectory holds ``P_0``; after the last leg it holds the last pose, or, with
    ``loop_from = j``, repeats the legs ``j .. K-1`` for ever (the last pose must then equal
    ``P_j``: a periodic gait).

    Attributes:
      poses: (K+1, 5) key poses beta, rad.
      durations: (K,) leg durations, s, each > 0.
      t_start: time of ``P_0``, s.
      loop_from: ``None`` (hold at the end) or the index of the key pose the cycle restarts at.
    """

    poses: np.ndarray
    durations: np.ndarray
    t_start: float = 0.0
    loop_from: int | None = None

    def __post_init__(self):
        p = np.asarray(self.poses, dtype=float)
        if p.ndim != 2 or p.shape[1] != NJ or p.shape[0] < 2:
            raise ValueError(
                f"poses must have shape (K+1, 5) with K >= 1, got {p.shape}; "
                "give one row of five joint angles per key pose"
            )
        dur = np.asarray(self.durations, dtype=float).reshape(-1)
        if dur.shape != (p.shape[0] - 1,):
            raise ValueError(
                f"durations must have one entry per leg ({p.shape[0] - 1}), got "
                f"{dur.shape[0]}; give K durations for K+1 poses"
            )
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(dur)) and np.all(dur > 0)):
            raise ValueError(
                "poses must be finite and durations finite and positive; fix the "
                "[trajectory] poses / durations"
            )
        if not math.isfinite(self.t_start):
            raise ValueError(f"t_start must be finite, got {self.t_start}")
        if self.loop_from is not None:
            j = int(self.loop_from)
            if not 0 <= j < p.shape[0] - 1:
                raise ValueError(f"loop_from must index a key pose 0..{p.shape[0] - 2}, got {j}")
            if not np.allclose(p[-1], p[j], atol=1e-6):
                raise ValueError(
                    f"a periodic trajectory must end at its pose {j}; make the last "
                    "pose equal to poses[loop_from]"
                )
            object.__setattr__(self, "loop_from", j)
        object.__setattr__(self, "poses", p)
        object.__setattr__(self, "durations", dur)
        object.__setattr__(self, "_times", self.t_start + np.concatenate([[0.0], np.cumsum(dur)]))
        object.__setattr__(self, "_times_list", self._times.tolist())
        object.__setattr__(self, "_dur_list", dur.tolist())
        # the constants of the compiled evaluation (_trajectory_kernels.pack_blend)
        object.__setattr__(
            self,
            "packed",
            pack_blend(self._times, dur, p, 0.5 * np.diff(p, axis=0), self.loop_from),
        )

    @property
    def t_end(self) -> float:
        """End of the last leg (s); ``inf`` for a periodic trajectory."""
        return math.inf if self.loop_from is not None else float(self._times[-1])

    def period(self) -> float:
        """Duration of the repeated cycle (s); ``inf`` if not periodic."""
        if self.loop_from is None:
            return math.inf
        return float(np.sum(self.durations[self.loop_from :]))

    def leg_at(self, t: float) -> tuple[int, float]:
        """``(k, s)``: the leg index and its normalised time ``s`` in [0, 1) at time ``t``;
        ``k = -1`` before the start and ``k = K`` after the end (no loop)."""
        times = self._times_list
        if t < times[0]:
            return -1, 0.0
        if t >= times[-1]:
            if self.loop_from is None:
                return len(self._dur_list), 0.0
            t0 = times[self.loop_from]
            t = t0 + (t - t0) % (times[-1] - t0)
        k = min(bisect.bisect_right(times, t) - 1, len(self._dur_list) - 1)
        return k, (t - times[k]) / self._dur_list[k]

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired (beta, beta_dot, beta_ddot) at time ``t``, each of shape (5,)."""
        return _evaluate(eval_blend, self.packed, t)

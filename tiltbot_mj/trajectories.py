"""Desired joint trajectories: sums of cosines, the paper's heuristic trajectory family (sec. 3).

For joint i (``beta_i``, i = 1..5) and harmonics k = 1..K::

    beta_d_i(t) = offset_i + sum_k amplitude_ik * cos(2 pi frequency_ik * (t - t_start) + phase_ik)

with position, velocity and acceleration in closed form. Outside ``[t_start, t_end]`` the
trajectory holds the value it has at the nearer end, with zero velocity and acceleration.
Angles in rad, frequencies in Hz, times in s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

NJ = 5


def _as_matrix(name: str, value, k: int | None = None) -> np.ndarray:
    a = np.asarray(value, dtype=float)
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
        off = np.asarray(self.offset, dtype=float).reshape(-1)
        if off.shape != (NJ,) or not np.all(np.isfinite(off)):
            raise ValueError(f"offset must be 5 finite numbers, got {self.offset}")
        amp = _as_matrix("amplitude", self.amplitude)
        k = amp.shape[1]
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "amplitude", amp)
        object.__setattr__(self, "frequency", _as_matrix("frequency", self.frequency, k))
        object.__setattr__(self, "phase", _as_matrix("phase", self.phase, k))
        if not (math.isfinite(self.t_start) and self.t_end > self.t_start):
            raise ValueError(f"need a finite t_start < t_end, got {self.t_start}, {self.t_end}")

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired (beta, beta_dot, beta_ddot) at time ``t``, each of shape (5,)."""
        moving = self.t_start <= t <= self.t_end
        tau = min(max(t, self.t_start), self.t_end) - self.t_start
        w = 2.0 * np.pi * self.frequency
        arg = w * tau + self.phase
        c = np.cos(arg)
        pos = self.offset + np.sum(self.amplitude * c, axis=1)
        if not moving:
            return pos, np.zeros(NJ), np.zeros(NJ)
        vel = -np.sum(self.amplitude * w * np.sin(arg), axis=1)
        acc = -np.sum(self.amplitude * w * w * c, axis=1)
        return pos, vel, acc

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

"""The rollout log: what both engines (MuJoCo and the hybrid simulator) return.

One row per control step (at most 1 ms apart). Arrays:

=================  ========  ==========================================================
``t``              (N,)      time, s
``q``              (N, 8)    generalized coordinates (xi, eta, alpha, beta1..beta5)
``qd``             (N, 8)    their velocities
``tau``            (N, 5)    joint torques applied from this row until the next, N m
``z``              (N,)      contact mode 0..6; -1 for double support (both feet touch)
``zmp``            (N,)      measured ZMP, world x in m; NaN where undefined
``filter_active``  (N,)      the ZMP filter replaced the nominal accelerations
``zmp_bounds``     (N, 2)    security interval [b_lower, b_upper], world x; NaN where undefined
=================  ========  ==========================================================
"""

from __future__ import annotations

import dataclasses

import numpy as np

DOUBLE_SUPPORT = -1
# s: a single-foot stance shorter than this is not a step (see stance_changes): the rocks onto
# the other foot during a weight shift and contact flicker last up to about 0.13 s in the shipped
# motions, a real stance several tenths of a second
MIN_STANCE = 0.15
ARRAY_FIELDS = ("t", "q", "qd", "tau", "z", "zmp", "filter_active", "zmp_bounds")


@dataclasses.dataclass
class RolloutLog:
    """A rollout: the arrays above plus how the run ended.

    Attributes:
      t, q, qd, tau, z, zmp, filter_active, zmp_bounds: see the module docstring.
      fell: a link, the hip or a foot's top face reached the ground.
      fall_time: time of the fall, s (NaN if it did not fall).
      incomplete: the run stopped early on an error (divergence); ``error`` says why.
      steps: physics steps (MuJoCo) or integrator steps (hybrid).
      sim_wall_s: wall-clock seconds spent in the simulation loop.
      events: exact transition times of the hybrid simulator: list of dicts with at least
        ``t``, ``z_from``, ``z_to``, ``kind``; empty for MuJoCo.
      saturated: (N,) the torque limit bit at that row (all False without limits).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    z: np.ndarray
    zmp: np.ndarray
    filter_active: np.ndarray
    zmp_bounds: np.ndarray
    fell: bool = False
    fall_time: float = float("nan")
    incomplete: bool = False
    error: str = ""
    steps: int = 0
    sim_wall_s: float = 0.0
    events: list = dataclasses.field(default_factory=list)
    saturated: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """The logged arrays by name (the contents of ``log.npz``)."""
        out = {k: getattr(self, k) for k in ARRAY_FIELDS}
        if self.saturated is not None:
            out["saturated"] = self.saturated
        return out

    def modes(self) -> list[list[float]]:
        """Mode sequence as ``[[t_start, z], ...]``, a new entry each time z changes."""
        z = np.asarray(self.z)
        if z.size == 0:
            return []
        change = np.flatnonzero(np.diff(z) != 0) + 1
        starts = np.concatenate([[0], change])
        return [[float(self.t[i]), int(z[i])] for i in starts]

    def stance_changes(self, min_stance: float = MIN_STANCE) -> int:
        """How often the stance foot changed: the reference foot (z 1..3) to the opposite one
        (z 4..6) or back (see :func:`stance_runs`)."""
        return int(max(len(stance_runs(self.t, self.z, min_stance)[0]) - 1, 0))


def stance_runs(t, z, min_stance: float = MIN_STANCE) -> tuple[np.ndarray, np.ndarray]:
    """The stances of a log: ``(start_times (n,), feet (n,))``, foot 0 reference, 1 opposite.

    Flight and double support between two stances of the same foot do not split it. A stance
    that lasts less than ``min_stance`` seconds in single support before the other foot takes
    over (a brief rock onto the other foot during a weight shift, contact flicker) is dropped,
    and the stances around it merge. ``t``, ``z``: (N,) evenly spaced rows of a rollout log.
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z)
    if t.shape != z.shape or t.ndim != 1:
        raise ValueError(f"t and z must be 1-d arrays of one length, got {t.shape}, {z.shape}")
    foot = np.where((z >= 1) & (z <= 3), 0, np.where(z >= 4, 1, -1))
    rows = np.flatnonzero(foot >= 0)
    if rows.size == 0:
        return np.zeros(0), np.zeros(0, dtype=int)
    f = foot[rows]
    start = np.flatnonzero(np.concatenate([[True], np.diff(f) != 0]))
    end = np.concatenate([start[1:], [f.size]])
    dt = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 0.0
    keep = (end - start) * dt >= min_stance
    start, feet = start[keep], f[start[keep]]
    # merge neighbours of one foot left behind by a dropped stance
    first = np.concatenate([[True], np.diff(feet) != 0]) if feet.size else np.zeros(0, bool)
    return t[rows[start[first]]], feet[first]

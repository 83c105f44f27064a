"""The rollout log: what both engines (MuJoCo and the hybrid simulator) return.

One row per control step (at most 1 ms apart). Arrays:

=================  ========  ==========================================================
``t``              (N,)      time, s
``q``              (N, 8)    generalized coordinates (xi, eta, alpha, beta1..beta5)
``qd``             (N, 8)    their velocities
``tau``            (N, 5)    joint torques applied from this row until the next, N m
``z``              (N,)      contact mode 0..6; -1 for double support (both feet touch)
``zmp``            (N,)      measured ZMP, world x in m; NaN where undefined
``filter_active``  (N,)      the correction replaced the nominal accelerations: the ZMP
                             filter (z = 2, 5) or the tilt recovery (a tilted mode)
``zmp_bounds``     (N, 2)    security interval [b_lower, b_upper], world x; NaN where undefined
=================  ========  ==========================================================
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tiltbot_mj.contact.modes import MIN_STANCE, stance_runs

ARRAY_FIELDS = ("t", "q", "qd", "tau", "z", "zmp", "filter_active", "zmp_bounds")


@dataclasses.dataclass
class RolloutLog:
    """A rollout: the arrays above plus how the run ended.

    Attributes:
      t, q, qd, tau, z, zmp, filter_active, zmp_bounds: see the module docstring.
      fell: a link's capsule, a knee's or the hip's disc or a foot's top face touched the
        ground (the shapes of ``tiltbot_mj.model.FallGeometry``).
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


def from_hybrid(traj) -> RolloutLog:
    """The :class:`RolloutLog` of a :class:`tiltbot_mj.hybrid.HybridTrajectory` (``z`` as
    int8, the exact events kept, ``incomplete`` when the run stopped on an error)."""
    return RolloutLog(
        t=traj.t,
        q=traj.q,
        qd=traj.qd,
        tau=traj.tau,
        z=traj.z.astype(np.int8),
        zmp=traj.zmp,
        filter_active=traj.filter_active,
        zmp_bounds=traj.zmp_bounds,
        fell=traj.fell,
        fall_time=traj.fall_time,
        incomplete=bool(traj.error),
        error=traj.error,
        steps=traj.steps,
        sim_wall_s=traj.wall_s,
        events=list(traj.events),
        saturated=traj.saturated,
    )

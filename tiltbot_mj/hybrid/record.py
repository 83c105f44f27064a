"""The record of one hybrid run: the trajectory it returns (:class:`HybridTrajectory`), its events
and warnings, and the error that ends a run early.

Events are dicts with ``t``, ``z_from``, ``z_to``, ``kind`` and extra keys (see
:class:`tiltbot_mj.hybrid.HybridTrajectory`); warnings are dicts with ``t``, ``kind`` and
``detail``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


class SimulationStop(Exception):
    """Ends a run with an error message (time and mode)."""


class RunRecord:
    """Events and warnings of one run, in time order.

    Args:
      max_events: more events than this end the run (:class:`SimulationStop`).
    """

    def __init__(self, max_events: int):
        self.max_events = max_events
        self.events: list = []
        self.warnings: list = []
        self.outside_cone = False  # friction assumed to hold: the force is outside the cone

    def event(self, t, z_from, z_to, kind, **extra):
        """Append a mode transition; :class:`SimulationStop` beyond ``max_events``."""
        self.events.append(dict(t=float(t), z_from=int(z_from), z_to=int(z_to), kind=kind, **extra))
        if len(self.events) > self.max_events:
            raise SimulationStop(
                f"more than {self.max_events} events by t = {t:.6f} s (mode z = {z_to}, last "
                f"kind {kind}); chattering that the Zeno rule does not catch: raise zeno_dt or "
                "max_events"
            )

    def warn(self, t, kind: str, detail: str):
        """Append a warning."""
        self.warnings.append(dict(t=float(t), kind=kind, detail=detail))

    def cone(self, t, g, force_flip=False):
        """Friction assumed to hold (``slip=False``): the cone margin ``g = mu f_z - |f_x|``
        at t; a change of side (or, ``force_flip``, a located crossing) is a warning
        ``friction_cone_exit`` / ``friction_cone_enter``."""
        outside = g < 0 if not force_flip else not self.outside_cone
        if outside != self.outside_cone:
            self.outside_cone = outside
            self.warn(
                t,
                "friction_cone_exit" if outside else "friction_cone_enter",
                f"mu f_z - |f_x| = {g:.3g} N",
            )


@dataclasses.dataclass
class HybridTrajectory:
    """Result of :func:`simulate`, one row per control step (N rows).

    Attributes:
      t: (N,) s. q, qd: (N, 8). tau: (N, 5) N m, applied from the row to the next.
      z: (N,) mode 0..6 at the row (after any event at that instant); -1 in double support.
      zmp: (N,) world x of the ZMP, m, from the contact forces (NaN in flight).
      lam: (N, 4, 2) force of the ground on each edge, world (f_x, f_z), N; for a flat foot the
        tangential force (statically indeterminate) is split in proportion to the normal forces.
      energy: (N,) kinetic + potential energy, J.
      filter_active: (N,) bool, zmp_bounds: (N, 2): from ``torque.last`` when it has them.
      saturated: (N,) bool from ``torque.last`` (False otherwise).
      events: mode transitions at their exact times: dicts with ``t``, ``z_from``, ``z_to``,
        ``kind`` (``tilt``, ``lift_off``, ``touchdown``, ``zeno_settle``, ``initial_impact``,
        ``fall``; ``slip`` and ``stick`` for friction switches, z unchanged, with ``foot``) and
        for impacts ``impulse`` (Lam), ``energy_lost`` (J, >= 0), ``consistent``.
      warnings: dicts (``t``, ``kind``, ``detail``): friction-cone exits, inconsistent impacts.
      fell, fall_time: the run ended in a fall at ``fall_time`` (NaN otherwise).
      error: non-empty if the run stopped early on a numerical failure.
      steps: accepted integrator steps.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    z: np.ndarray
    zmp: np.ndarray
    lam: np.ndarray
    energy: np.ndarray
    filter_active: np.ndarray
    zmp_bounds: np.ndarray
    saturated: np.ndarray
    events: list
    warnings: list
    fell: bool = False
    fall_time: float = math.nan
    error: str = ""
    steps: int = 0
    wall_s: float = 0.0

    def modes(self) -> list[list[float]]:
        """Mode sequence ``[[t_start, z], ...]`` with exact event times."""
        out = [[float(self.t[0]), int(self.z[0])]] if len(self.t) else []
        for e in self.events:
            if e["z_to"] != e["z_from"] and e["kind"] != "fall":
                out.append([float(e["t"]), int(e["z_to"])])
        return out

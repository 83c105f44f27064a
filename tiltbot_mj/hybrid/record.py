"""The record of one hybrid run: its events and warnings, and the error that ends a run early.

Events are dicts with ``t``, ``z_from``, ``z_to``, ``kind`` and extra keys (see
:class:`tiltbot_mj.hybrid.HybridTrajectory`); warnings are dicts with ``t``, ``kind`` and
``detail``.
"""

from __future__ import annotations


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
        self.events.append(dict(t=float(t), z_from=int(z_from), z_to=int(z_to), kind=kind,
                                **extra))
        if len(self.events) > self.max_events:
            raise SimulationStop(
                f"more than {self.max_events} events by t = {t:.6f} s (mode z = {z_to}, last "
                f"kind {kind}); chattering that the Zeno rule does not catch: raise zeno_dt or "
                "max_events")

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
            self.warn(t, "friction_cone_exit" if outside else "friction_cone_enter",
                      f"mu f_z - |f_x| = {g:.3g} N")

"""Control: the paper's computed-torque controller (eqs. 5-6) and its ZMP filter (eqs. 7-10).

Layer above :mod:`tiltbot_mj.contact`. Modules:

- :mod:`~tiltbot_mj.control.trajectories`: desired joint trajectories β_d(t);
- :mod:`~tiltbot_mj.control.controller`: :class:`Controller` (mode-aware computed torque);
- :mod:`~tiltbot_mj.control.zmp_filter`: :class:`ZmpFilter` (ZMP prediction and correction);
- :mod:`~tiltbot_mj.control.recovery`: the tilt recovery (a tilted stance foot brought back flat);
- ``_kernels``, ``_trajectory_kernels``, ``_recovery_kernels``: the compiled law, the one
  implementation of it.
"""

from tiltbot_mj.control.controller import (
    DEFAULT_ERROR_THRESHOLD,
    Controller,
    ControlStep,
    ShiftedClock,
)
from tiltbot_mj.control.zmp_filter import Correction, ZmpCoefficients, ZmpFilter

__all__ = [
    "Controller",
    "ControlStep",
    "Correction",
    "DEFAULT_ERROR_THRESHOLD",
    "ShiftedClock",
    "ZmpCoefficients",
    "ZmpFilter",
]

"""Control: the paper's computed-torque controller (eqs. 5-6) and its ZMP filter (eqs. 7-10).

Layer above :mod:`tiltbot_mj.contact`. Modules:

- :mod:`~tiltbot_mj.control.trajectories`: desired joint trajectories β_d(t);
- :mod:`~tiltbot_mj.control.controller`: :class:`Controller`, :class:`ZmpFilter`;
- ``_kernels``: the compiled per-step path.
"""

from tiltbot_mj.control.controller import (
    Controller,
    ControlStep,
    Correction,
    ZmpCoefficients,
    ZmpFilter,
    computed_torque,
    correct_zmp,
    fixed_base_torque,
    inverse_dynamics,
    point_jacobian,
    zmp_coefficients,
)

__all__ = ["Controller", "ControlStep", "Correction", "ZmpCoefficients", "ZmpFilter",
           "computed_torque", "correct_zmp", "fixed_base_torque", "inverse_dynamics",
           "point_jacobian", "zmp_coefficients"]

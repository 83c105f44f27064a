"""The paper's hybrid model as an event-driven simulator, independent of MuJoCo's contacts.

Layer above :mod:`tiltbot_mj.model` and :mod:`tiltbot_mj.contact`: constrained dynamics per
mode (eq. 4), transitions (ZMP, normal force, touchdown), plastic impacts.
"""

from tiltbot_mj.hybrid.simulator import (
    DEFAULT_OPTIONS,
    HybridSimulator,
    HybridTrajectory,
    Mode,
    analytic_model,
    friction_of,
    simulate,
)

__all__ = ["DEFAULT_OPTIONS", "HybridSimulator", "HybridTrajectory", "Mode", "analytic_model",
           "friction_of", "simulate"]

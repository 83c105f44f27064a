"""The paper's hybrid model as an event-driven simulator, independent of MuJoCo's contacts.

Layer above :mod:`tiltbot_mj.model`, :mod:`tiltbot_mj.contact` and :mod:`tiltbot_mj.control`
(the run loop's compiled rows call the package's control law): constrained dynamics per mode
(eq. 4), transitions (ZMP, normal force, touchdown), plastic impacts.

Modules: ``simulator`` (:class:`HybridSimulator`, :func:`simulate`, the run loop), ``options``
(:class:`HybridOptions`), ``modes`` (:class:`Mode` and its constructors), ``dynamics`` (KKT
solve, impact map), ``events`` (transition surfaces), ``integrator`` (Runge-Kutta with event
location), ``switching`` (smooth switches, contact LCP), ``friction`` (Coulomb), ``impact``
(touchdowns, Zeno rule), ``record`` (events and warnings of a run), ``quiet`` (the compiled
paths of an uninterrupted control interval and of uninterrupted rows); the compiled kernels
``_kernels`` (KKT system, Runge-Kutta step), ``_event_kernels`` (event functions, quiet
interval, force check) and ``_rows`` (the rows).
"""

from tiltbot_mj.hybrid.modes import EDGE_NAMES, Mode
from tiltbot_mj.hybrid.options import DEFAULT_OPTIONS, HybridOptions
from tiltbot_mj.hybrid.simulator import (
    HybridSimulator,
    HybridTrajectory,
    analytic_model,
    friction_of,
    simulate,
)

__all__ = [
    "DEFAULT_OPTIONS",
    "EDGE_NAMES",
    "HybridOptions",
    "HybridSimulator",
    "HybridTrajectory",
    "Mode",
    "analytic_model",
    "friction_of",
    "simulate",
]

"""The robot: its MJCF (:func:`load_model`, :class:`Params`, names) and its analytic model.

Lowest layer of the package; imports nothing else of it. Modules:

- :mod:`~tiltbot_mj.model.mjcf`: loading and checking the MuJoCo model, the paper's parameters;
- :mod:`~tiltbot_mj.model.analytic`: Euler–Lagrange model M(q) q̈ + N + G = τ (generated code);
- :mod:`~tiltbot_mj.model.mjdynamics`: the same quantities evaluated by MuJoCo;
- :mod:`~tiltbot_mj.model.paths`: where the shipped model and scenario files are.
"""

from tiltbot_mj.model.mjcf import (
    EDGE_SITES,
    FALL_GEOMS,
    FOOT_BODIES,
    GRAVITY,
    JOINT_DISCS,
    JOINT_NAMES,
    LINK_NAMES,
    NQ,
    NU,
    PAPER_FOOT_HEIGHT,
    PAPER_FOOT_LENGTH,
    PAPER_FOOT_MASS,
    PAPER_LINK_LENGTH,
    PAPER_LINK_MASS,
    FallGeometry,
    Params,
    check_model,
    contact_settings,
    load_model,
    set_contact,
)

__all__ = [
    "EDGE_SITES",
    "FALL_GEOMS",
    "FOOT_BODIES",
    "GRAVITY",
    "JOINT_DISCS",
    "JOINT_NAMES",
    "LINK_NAMES",
    "NQ",
    "NU",
    "PAPER_FOOT_HEIGHT",
    "PAPER_FOOT_LENGTH",
    "PAPER_FOOT_MASS",
    "PAPER_LINK_LENGTH",
    "PAPER_LINK_MASS",
    "FallGeometry",
    "Params",
    "check_model",
    "contact_settings",
    "load_model",
    "set_contact",
]

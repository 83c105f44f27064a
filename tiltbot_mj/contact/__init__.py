"""Contact: the modes z = 0..6 read from MuJoCo's contacts, and the ZMP measured from them.

Layer above :mod:`tiltbot_mj.model`. Modules:

- :mod:`~tiltbot_mj.contact.classifier`: :func:`classify`, :class:`ContactClassifier`;
- :mod:`~tiltbot_mj.contact.zmp`: :func:`~tiltbot_mj.contact.zmp.measured_zmp` from ``cfrc_ext``.
"""

from tiltbot_mj.contact.classifier import (
    FOOT_STATES,
    Z_FEET,
    ContactClassifier,
    ContactState,
    classify,
    mode_from_feet,
)

__all__ = [
    "FOOT_STATES",
    "Z_FEET",
    "ContactClassifier",
    "ContactState",
    "classify",
    "mode_from_feet",
]

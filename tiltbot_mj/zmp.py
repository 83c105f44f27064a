"""``tiltbot_mj.zmp``: the measured ZMP, the module :mod:`tiltbot_mj.contact.zmp` under its public name.

``import tiltbot_mj.zmp`` and ``tiltbot_mj.zmp`` give that one module object.
"""

import importlib as _importlib
import sys as _sys

_sys.modules[__name__] = _importlib.import_module("tiltbot_mj.contact.zmp")

"""``tiltbot_mj.gym``: the Gymnasium adapter, the module :mod:`tiltbot_mj.apps.gym` under its public name.

``import tiltbot_mj.gym`` and ``tiltbot_mj.gym`` give that one module object.
"""

import importlib as _importlib
import sys as _sys

_sys.modules[__name__] = _importlib.import_module("tiltbot_mj.apps.gym")

"""``tiltbot_mj.env``: the dm_control tasks, the module :mod:`tiltbot_mj.apps.env` under its public name.

``import tiltbot_mj.env`` and ``tiltbot_mj.env`` give that one module object.
"""

import importlib as _importlib
import sys as _sys

_sys.modules[__name__] = _importlib.import_module("tiltbot_mj.apps.env")

"""``tiltbot_mj.analytic``: the analytic model, the module :mod:`tiltbot_mj.model.analytic` under its public name.

``import tiltbot_mj.analytic`` and ``tiltbot_mj.analytic`` give that one module object.
"""

import importlib as _importlib
import sys as _sys

_sys.modules[__name__] = _importlib.import_module("tiltbot_mj.model.analytic")

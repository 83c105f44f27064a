"""tiltbot_mj: the planar five-joint tilting robot in MuJoCo and as an analytic hybrid model.

The package is layered; lower layers never import upper ones:

    model -> contact -> control -> hybrid -> motions -> sim -> studies -> apps

Public names load on first use (PEP 562), so ``import tiltbot_mj`` stays cheap:
``tiltbot_mj.load_model``, ``tiltbot_mj.analytic``, ``tiltbot_mj.contact``, ``tiltbot_mj.zmp``,
``tiltbot_mj.control``, ``tiltbot_mj.hybrid``, ``tiltbot_mj.env`` and the layers by name.

Importing the package selects MuJoCo's headless EGL backend (``MUJOCO_GL=egl``) unless the
user already chose one, so that rendering works on machines without a display. This must
happen before ``mujoco`` is imported anywhere in the process.
"""

import importlib as _importlib
import os as _os

# Whether the user chose the backend (tiltbot_mj.sim.render only falls back when they did not).
_MUJOCO_GL_FROM_USER = "MUJOCO_GL" in _os.environ
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    _os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

__version__ = "0.1.0"

# name -> module it loads
_MODULES = {
    "model": "tiltbot_mj.model",
    "analytic": "tiltbot_mj.model.analytic",
    "contact": "tiltbot_mj.contact",
    "zmp": "tiltbot_mj.contact.zmp",
    "control": "tiltbot_mj.control",
    "hybrid": "tiltbot_mj.hybrid",
    "motions": "tiltbot_mj.motions",
    "sim": "tiltbot_mj.sim",
    "studies": "tiltbot_mj.studies",
    "apps": "tiltbot_mj.apps",
    "env": "tiltbot_mj.apps.env",
    "gym": "tiltbot_mj.apps.gym",
}

__all__ = ["load_model", *_MODULES]


def __getattr__(name: str):
    if name == "load_model":
        from tiltbot_mj.model import load_model

        return load_model
    if name in _MODULES:
        return _importlib.import_module(_MODULES[name])
    raise AttributeError(f"module 'tiltbot_mj' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *__all__])

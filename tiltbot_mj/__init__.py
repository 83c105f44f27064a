"""tiltbot_mj: the planar five-joint tilting robot in MuJoCo and as an analytic hybrid model.

Importing the package selects MuJoCo's headless EGL backend (``MUJOCO_GL=egl``) unless the
user already chose one, so that rendering works on machines without a display. This must
happen before ``mujoco`` is imported anywhere in the process.
"""

import os as _os

# Whether the user chose the backend (tiltbot_mj.render only falls back when they did not).
_MUJOCO_GL_FROM_USER = "MUJOCO_GL" in _os.environ
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    _os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

from tiltbot_mj.model import load_model  # noqa: E402

__all__ = ["load_model"]
__version__ = "0.1.0"

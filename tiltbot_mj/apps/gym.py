"""Gymnasium adapter of the dm_control tasks in :mod:`tiltbot_mj.env` (optional extra ``gym``).

Importing this module registers three environments::

    import gymnasium
    import tiltbot_mj.gym  # noqa: F401
    e = gymnasium.make("tiltbot_mj/Walk-v0")            # render_mode "rgb_array" by default
    obs, info = e.reset(seed=0)
    obs, reward, terminated, truncated, info = e.step(e.action_space.sample())
    frame = e.render()                                  # (height, width, 3) uint8

========================  ===========  =====================================
id                        task          default episode
========================  ===========  =====================================
``tiltbot_mj/Stand-v0``     ``stand``      5 s (1000 steps of 5 ms)
``tiltbot_mj/Stepover-v0``  ``stepover``   3 s
``tiltbot_mj/Walk-v0``      ``walk``       10 s
========================  ===========  =====================================

Spaces: the action is the five joint torques on beta1..beta5, N m, a ``Box`` bounded by the
task's ``torque_limit``. The observation is the dm_control observation flattened into one
float64 vector in the order of :data:`tiltbot_mj.env` (``beta`` (5), ``beta_dot`` (5),
``foot_angle`` (2), ``foot_angle_dot`` (2), ``com`` (2), ``contact_mode`` (8), ``zmp`` (2):
26 numbers); ``info["observation"]`` holds the named pieces, ``info["z"]`` the contact mode
(``None`` in double support). ``terminated`` is a fall, ``truncated`` the time limit.

Rendering goes through MuJoCo's own ``mujoco.Renderer`` on the EGL backend that importing
``tiltbot_mj`` selects, created on the first :meth:`TiltbotEnv.render` call. Gymnasium's
``MujocoRenderer`` is not used: it opens a GLFW window context, which aborts the process on a
machine without a display.
"""

from __future__ import annotations

import os

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from tiltbot_mj.apps import env as _env

ENV_IDS = {
    "tiltbot_mj/Stand-v0": "stand",
    "tiltbot_mj/Stepover-v0": "stepover",
    "tiltbot_mj/Walk-v0": "walk",
}


class TiltbotEnv(gymnasium.Env):
    """A :mod:`tiltbot_mj.env` task as a ``gymnasium.Env``.

    Args:
      task: ``"stand"``, ``"stepover"`` or ``"walk"``.
      render_mode: ``"rgb_array"`` or ``None``.
      width, height: size of rendered frames, pixels (at most the model's offscreen buffer,
        1280 x 960).
      camera: MJCF camera name (default ``"track"``, which follows the centre of mass).
      **task_kwargs: passed to :func:`tiltbot_mj.env.load` (``time_limit``, ``torque_limit``,
        ``init_noise``, ``margin`` / ``speed``).
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": int(round(1.0 / _env.CONTROL_TIMESTEP)),
    }

    def __init__(
        self,
        task: str = "stand",
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        camera: str = "track",
        **task_kwargs,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if "random" in task_kwargs:
            raise ValueError("pass the seed to reset(seed=...), not random= to the constructor")
        self.task_name = task
        self.render_mode = render_mode
        self._dm = _env.load(task, task_kwargs=task_kwargs)
        physics = self._dm.physics
        if not (
            0 < width <= physics.model.vis.global_.offwidth
            and 0 < height <= physics.model.vis.global_.offheight
        ):
            raise ValueError(
                f"width x height = {width} x {height} exceeds the model's offscreen "
                f"buffer {physics.model.vis.global_.offwidth} x "
                f"{physics.model.vis.global_.offheight}; render smaller frames"
            )
        self._width, self._height, self._camera = int(width), int(height), camera
        self._renderer: mujoco.Renderer | None = None

        aspec = self._dm.action_spec()
        self.action_space = spaces.Box(
            low=aspec.minimum.astype(np.float64),
            high=aspec.maximum.astype(np.float64),
            shape=aspec.shape,
            dtype=np.float64,
        )
        ospec = self._dm.observation_spec()
        self._obs_sizes = {k: int(np.prod(v.shape)) for k, v in ospec.items()}
        n = sum(self._obs_sizes.values())
        self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(n,), dtype=np.float64)

    @property
    def physics(self) -> _env.Physics:
        """The dm_control :class:`tiltbot_mj.env.Physics` (accessors ``zmp``, ``com``, ...)."""
        return self._dm.physics

    def _flat(self, observation) -> np.ndarray:
        return np.concatenate(
            [np.asarray(v, dtype=np.float64).ravel() for v in observation.values()]
        )

    def _info(self, observation) -> dict:
        return {
            "observation": {k: np.array(v) for k, v in observation.items()},
            "z": self.physics.contact_mode(),
            "t": float(self.physics.data.time),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` reseeds the perturbation of the start pose."""
        super().reset(seed=seed)
        # The task draws from its own RandomState; derive it from gymnasium's seeded generator.
        self._dm.task._random = np.random.RandomState(int(self.np_random.integers(2**31)))
        ts = self._dm.reset()
        return self._flat(ts.observation), self._info(ts.observation)

    def step(self, action):
        """Hold the torques ``action`` (5,), N m, for one control step (5 ms)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (5,):
            raise ValueError(
                f"action must have shape (5,) (torques on beta1..beta5), got {a.shape}"
            )
        ts = self._dm.step(a)
        terminated = bool(ts.last() and ts.discount == 0.0)
        truncated = bool(ts.last() and not terminated)
        return (
            self._flat(ts.observation),
            float(ts.reward),
            terminated,
            truncated,
            self._info(ts.observation),
        )

    def render(self):
        """An RGB frame ``(height, width, 3)`` uint8 of the current state (``rgb_array``)."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without render_mode; make the environment "
                "with render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            _check_backend()
            self._renderer = mujoco.Renderer(self.physics.model.ptr, self._height, self._width)
        self._renderer.update_scene(self.physics.data.ptr, camera=self._camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _check_backend() -> None:
    """``RuntimeError`` when MuJoCo chose GLFW on a machine without a display.

    MuJoCo fixes its OpenGL backend when it is first imported; a program that imports
    ``mujoco`` before ``tiltbot_mj`` (with ``MUJOCO_GL`` unset) gets GLFW, which cannot create
    a context headless.
    """
    from mujoco.rendering.classic import gl_context

    ctx = getattr(gl_context, "GLContext", None)
    if (
        ctx is not None
        and "glfw" in getattr(ctx, "__module__", "")
        and not os.environ.get("DISPLAY")
    ):
        raise RuntimeError(
            "mujoco was imported before tiltbot_mj and chose GLFW, which needs a "
            "display; import tiltbot_mj first or set MUJOCO_GL=egl"
        )


def register() -> None:
    """Register the three ids (done on import; repeated calls are no-ops)."""
    for env_id, task in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="tiltbot_mj.gym:TiltbotEnv",
            kwargs={"task": task, "render_mode": "rgb_array"},
        )


register()

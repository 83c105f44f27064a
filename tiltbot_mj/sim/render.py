"""Offscreen rendering of a logged rollout to an H.264 MP4.

Backend: MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is first imported; the
package sets ``egl`` unless the user chose one (``tiltbot_mj/__init__.py``). When EGL cannot
create a context and the user did not choose the backend, :func:`probe` reports it and the
command line restarts itself once with ``MUJOCO_GL=osmesa`` (a backend cannot be switched inside
a process that has already loaded OpenGL).

Frames are rendered at the video rate from the logged states (set ``qpos``, ``mj_kinematics``,
render with a camera that follows the robot's centre of mass along x), not at every physics
step. The ZMP (red sphere) and
the security bounds b_lower, b_upper (blue posts) are added to the scene as user geoms; the mode
z and the time are drawn into the image's top-left corner with PIL.

Video: ``mediapy.VideoWriter`` (H.264, yuv420p) with the ffmpeg binary shipped by
``imageio-ffmpeg`` (mediapy only looks on PATH otherwise).
"""

from __future__ import annotations

import copy
import math
import os
import typing

import mujoco
import numpy as np

from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.sim.log import RolloutLog

MAX_WIDTH, MAX_HEIGHT = 3840, 2160
DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FPS = 640, 480, 30
CAMERA = "track"  # the model's camera (trackcom); FrameRenderer's default is FOLLOW instead
FOLLOW = "follow"
# The follow camera: looks along +y at (COM x, 0, FOLLOW_HEIGHT) from FOLLOW_DISTANCE, slightly
# from above. The model's ``track`` camera keeps a fixed offset to the COM and at 4:3 cuts off
# the top of the stretched robot (0.83 m), so the video uses this one.
FOLLOW_HEIGHT = 0.40
FOLLOW_DISTANCE = 1.5
FOLLOW_ELEVATION = -4.0
ZMP_RGBA = np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32)
BOUND_RGBA = np.array([0.1, 0.3, 0.9, 0.8], dtype=np.float32)
_EYE3 = np.eye(3).reshape(-1)  # orientation of the markers: world axes


class RenderUnavailable(ValueError):
    """No OpenGL backend can render here (the message says which and how to fix it)."""


def check_size(width, height, fps=None) -> None:
    """``ValueError`` unless width, height (pixels) and fps are positive integers in range.

    H.264 in yuv420p needs even sizes; at most 3840 x 2160.
    """
    for name, v in (("--width", width), ("--height", height)) + (
        (("--fps", fps),) if fps is not None else ()
    ):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name} must be an integer, got {v!r}")
        if v <= 0:
            raise ValueError(
                f"{name} must be positive, got {v}; give e.g. {name} "
                f"{ {'--width': 640, '--height': 480, '--fps': 30}[name] }"
            )
    if width > MAX_WIDTH or height > MAX_HEIGHT:
        raise ValueError(
            f"frame {width}x{height} is larger than {MAX_WIDTH}x{MAX_HEIGHT}; "
            "choose a smaller --width/--height"
        )
    if width % 2 or height % 2:
        raise ValueError(
            f"frame {width}x{height} has an odd side; H.264 needs even --width and --height"
        )
    if fps is not None and fps > 1000:
        raise ValueError(f"--fps {fps} exceeds the 1 kHz log rate; choose --fps <= 1000")


def backend() -> str:
    """The OpenGL backend MuJoCo uses in this process (``MUJOCO_GL``)."""
    return os.environ.get("MUJOCO_GL", "")


def user_chose_backend() -> bool:
    """Whether ``MUJOCO_GL`` was set before the package was imported."""
    import tiltbot_mj

    return bool(getattr(tiltbot_mj, "_MUJOCO_GL_FROM_USER", True))


def probe(model: mujoco.MjModel) -> None:
    """Render one tiny frame; ``RenderUnavailable`` with a one-line message if that fails."""
    try:
        r = mujoco.Renderer(model, 32, 32)
        try:
            d = mujoco.MjData(model)
            mujoco.mj_forward(model, d)
            r.update_scene(d, CAMERA)
            r.render()
        finally:
            r.close()
    except Exception as exc:  # any backend failure: missing library, no device, bad context
        msg = " ".join(str(exc).split())
        msg = msg.split(". ")[0][:160]  # the first sentence says what failed
        raise RenderUnavailable(
            f"offscreen rendering with MUJOCO_GL={backend() or 'default'} failed ({msg}); install "
            "Mesa EGL or OSMesa (scripts/install-system-deps.sh) or set MUJOCO_GL=osmesa"
        ) from None


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary of ``imageio-ffmpeg`` (also given to mediapy)."""
    import imageio_ffmpeg
    import mediapy

    exe = imageio_ffmpeg.get_ffmpeg_exe()
    mediapy.set_ffmpeg(exe)
    return exe


def frame_times(t_end: float, fps: int) -> np.ndarray:
    """Video frame times 0, 1/fps, ... up to ``t_end`` included, shape (F,)."""
    n = int(math.floor(t_end * fps + 1e-9)) + 1
    return np.arange(n) / fps


def frame_rows(t: np.ndarray, fps: int) -> np.ndarray:
    """Log row of each video frame: the last row at or before the frame time, shape (F,)."""
    t = np.asarray(t)
    if t.size == 0:
        return np.zeros(0, dtype=int)
    ft = frame_times(float(t[-1] - t[0]), fps) + t[0]
    return np.clip(np.searchsorted(t, ft + 1e-9, side="right") - 1, 0, len(t) - 1)


def follow_camera(com_x: float = 0.0) -> mujoco.MjvCamera:
    """The free camera of the video, looking along +y at (com_x, 0, FOLLOW_HEIGHT)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth, cam.elevation, cam.distance = 90.0, FOLLOW_ELEVATION, FOLLOW_DISTANCE
    cam.lookat[:] = (com_x, 0.0, FOLLOW_HEIGHT)
    return cam


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def add_markers(
    scene: mujoco.MjvScene,
    zmp: float = math.nan,
    bounds: typing.Sequence[float] = (math.nan, math.nan),
) -> int:
    """Append the ZMP and the security bounds to the geoms of ``scene``; returns how many.

    The bounds b_lower, b_upper become blue posts (boxes 6 x 120 x 50 mm standing on the floor
    at world x = b, y = 0), the ZMP a red sphere of radius 9 mm resting on the floor at
    world x = ``zmp``; NaN values are not drawn. Used by :class:`FrameRenderer` (the video) and
    by the interactive viewer (its ``user_scn``); a full scene gets no more geoms.

    Args:
      scene: the scene to add to (``ngeom`` grows).
      zmp: world x of the ZMP, m.
      bounds: (2,) world x of b_lower and b_upper, m.
    """
    markers = [
        (mujoco.mjtGeom.mjGEOM_BOX, (0.003, 0.06, 0.025), (b, 0.0, 0.025), BOUND_RGBA)
        for b in bounds
        if math.isfinite(b)
    ]
    if math.isfinite(zmp):
        markers.append((mujoco.mjtGeom.mjGEOM_SPHERE, (0.009, 0, 0), (zmp, 0.0, 0.009), ZMP_RGBA))
    added = 0
    for gtype, size, pos, rgba in markers:
        if scene.ngeom >= scene.maxgeom:
            break
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float), _EYE3, rgba)
        g.category = mujoco.mjtCatBit.mjCAT_DECOR
        scene.ngeom += 1
        added += 1
    return added


class FrameRenderer:
    """Renders poses of one model with the markers and the text overlay.

    Args:
      model: a compiled tiltbot model (not modified: a copy gets a larger offscreen buffer
        when the frame needs it).
      width, height: frame size, pixels.
      camera: ``"follow"`` (default: a free camera following the centre of mass along x, see
        ``FOLLOW_*``), the name of a model camera such as ``"track"``, or a
        ``mujoco.MjvCamera`` (copied; e.g. the interactive viewer's camera).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = DEFAULT_WIDTH,
        height: int = DEFAULT_HEIGHT,
        camera: str | mujoco.MjvCamera = FOLLOW,
    ):
        check_size(width, height)
        m = model
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            m = copy.copy(model)
            m.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
            m.vis.global_.offheight = max(height, model.vis.global_.offheight)
        self.model = m
        self.data = mujoco.MjData(m)
        self.width, self.height = width, height
        self._follow = isinstance(camera, str) and camera == FOLLOW
        if self._follow:
            self.camera = follow_camera()
        elif isinstance(camera, mujoco.MjvCamera):
            self.camera = copy.copy(camera)
        else:
            self.camera = camera
        self._root = m.body("foot_ref").id
        self.renderer = mujoco.Renderer(m, height, width)
        self._font = _font(max(12, height // 28))
        # The very first render of a context differs slightly (floor reflection and shadow
        # buffers are set up then); render once so every frame is drawn the same way.
        mujoco.mj_forward(m, self.data)
        self.renderer.update_scene(self.data, self.camera)
        self.renderer.render()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def render(
        self,
        q: np.ndarray,
        zmp: float = math.nan,
        bounds: typing.Sequence[float] = (math.nan, math.nan),
        text: str | None = None,
    ) -> np.ndarray:
        """One frame of pose ``q`` (8,): uint8 (height, width, 3).

        ``zmp`` and ``bounds`` (world x, m; NaN: not drawn) become scene markers, ``text`` the
        overlay.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (8,) or not np.all(np.isfinite(q)):
            raise ValueError(
                f"q must be 8 finite numbers (xi, eta, alpha, beta1..5), got shape "
                f"{q.shape}; pass one row of the logged q"
            )
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)  # subtree COM for the tracking camera
        mujoco.mj_camlight(self.model, d)
        if self._follow:
            self.camera.lookat[0] = d.subtree_com[self._root][0]
        self.renderer.update_scene(d, self.camera)
        add_markers(self.renderer.scene, zmp, bounds)
        img = self.renderer.render()
        if text:
            img = self._overlay(img, text)
        return img

    def _overlay(self, img: np.ndarray, text: str) -> np.ndarray:
        from PIL import Image, ImageDraw

        im = Image.fromarray(img)
        dr = ImageDraw.Draw(im)
        pad = max(4, self.height // 80)
        box = dr.multiline_textbbox((pad, pad), text, font=self._font)
        dr.rectangle(
            (box[0] - pad // 2, box[1] - pad // 2, box[2] + pad // 2, box[3] + pad // 2),
            fill=(255, 255, 255),
        )
        dr.multiline_text((pad, pad), text, fill=(0, 0, 0), font=self._font)
        return np.asarray(im)


def overlay_text(t: float, z: int) -> str:
    """The corner text: time and mode."""
    mode = "both feet" if z == DOUBLE_SUPPORT else f"z = {int(z)}"
    return f"t = {t:6.3f} s\n{mode}"


def write_video(
    model: mujoco.MjModel,
    log: RolloutLog,
    path,
    fps: int = DEFAULT_FPS,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    progress: typing.Callable[[int, int], None] | None = None,
) -> int:
    """Render the log at ``fps`` and write an H.264 MP4 to ``path``; returns the frame count.

    The file at ``path`` is written directly; callers wanting atomicity pass a temporary name
    (``tiltbot_mj.sim.io.atomic_path``).
    """
    import mediapy

    check_size(width, height, fps)
    ffmpeg_exe()
    rows = frame_rows(log.t, fps)
    z = np.asarray(log.z)
    with (
        FrameRenderer(model, width, height) as fr,
        mediapy.VideoWriter(
            str(path), shape=(height, width), fps=fps, codec="h264", encoded_format="yuv420p"
        ) as w,
    ):
        for k, r in enumerate(rows):
            img = fr.render(
                log.q[r],
                float(log.zmp[r]),
                log.zmp_bounds[r],
                overlay_text(float(log.t[r]), int(z[r])),
            )
            w.add_image(img)
            if progress is not None:
                progress(k + 1, len(rows))
    return len(rows)


def read_video(path) -> tuple[np.ndarray, float]:
    """Frames (F, H, W, 3) uint8 and fps of an MP4, read with imageio-ffmpeg's own reader."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    return np.stack(frames) if frames else np.zeros((0, h, w, 3), np.uint8), float(meta["fps"])

"""Video-writing cost beside bare ``mujoco.Renderer.render`` for the same frames.

Usage: python scripts/bench_render.py [SCENARIO] [--fps 30] [--width 640] [--height 480]

Bare: for every video frame, set qpos, mj_kinematics + mj_comPos + mj_camlight, update_scene,
render (what any offscreen rendering of these frames costs). Full: tiltbot_mj.render.write_video
(the same plus markers, text overlay and H.264 encoding through ffmpeg). Goal: full within 25%
of bare.
"""

import argparse
import pathlib
import tempfile
import time

import tiltbot_mj  # noqa: F401  (selects the EGL backend before mujoco loads)
import mujoco
import numpy as np

from tiltbot_mj.sim import render
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="stand")
    ap.add_argument("--fps", type=int, default=30)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    model = tiltbot_mj.load_model()
    log = rollout.run(model, scenario.load(a.scenario))
    rows = render.frame_rows(log.t, a.fps)
    print(f"{a.scenario}: {len(rows)} frames of {a.width}x{a.height} at {a.fps} fps, "
          f"MUJOCO_GL={render.backend()}")

    def bare():
        r = mujoco.Renderer(model, a.height, a.width)
        d = mujoco.MjData(model)
        mujoco.mj_forward(model, d)
        cam = render.follow_camera()
        root = model.body("foot_ref").id
        r.update_scene(d, cam)
        r.render()  # same warm-up as FrameRenderer
        t0 = time.perf_counter()
        for k in rows:
            d.qpos[:] = log.q[k]
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            mujoco.mj_camlight(model, d)
            cam.lookat[0] = d.subtree_com[root][0]
            r.update_scene(d, cam)
            r.render()
        dt = time.perf_counter() - t0
        r.close()
        return dt

    def full():
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            render.write_video(model, log, pathlib.Path(tmp) / "v.mp4", fps=a.fps,
                               width=a.width, height=a.height)
            return time.perf_counter() - t0

    # alternate the two so that a change of load on the machine hits both alike
    tb, tf = [], []
    for _ in range(a.repeat):
        tb.append(bare())
        tf.append(full())
    tb, tf = min(tb), min(tf)
    print(f"bare Renderer.render: {tb:.3f} s ({1e3 * tb / len(rows):.2f} ms/frame)")
    print(f"write_video:          {tf:.3f} s ({1e3 * tf / len(rows):.2f} ms/frame)")
    print(f"ratio full/bare: {tf / tb:.3f} (goal <= 1.25)")


if __name__ == "__main__":
    main()

"""Offscreen rendering and the MP4: size, frame count, motion, markers, overlay, big frames."""

import json

import numpy as np
import pytest

from tiltbot_mj.apps import cli
from tiltbot_mj.sim import render, rollout, scenario


@pytest.fixture(scope="module")
def flight_log(model):
    return rollout.run(model, scenario.load("flight"))


def test_frame_grid():
    assert len(render.frame_times(1.0, 30)) == 31
    assert len(render.frame_times(0.25, 20)) == 6
    t = np.arange(251) * 1e-3
    rows = render.frame_rows(t, 20)
    assert np.array_equal(rows, [0, 50, 100, 150, 200, 250])


@pytest.mark.parametrize(
    "w,h,fps,words",
    [
        (0, 480, 30, "--width must be positive"),
        (640, -2, 30, "--height must be positive"),
        (640, 480, 0, "--fps must be positive"),
        (3842, 480, 30, "larger than 3840x2160"),
        (640, 2162, 30, "larger than 3840x2160"),
        (641, 480, 30, "odd side"),
    ],
)
def test_check_size(w, h, fps, words):
    with pytest.raises(ValueError, match=words):
        render.check_size(w, h, fps)
    with pytest.raises(TypeError):
        render.check_size(640.0, 480, 30)


@pytest.mark.slow
def test_video_size_frame_count_and_motion(model, flight_log, tmp_path):
    path = tmp_path / "v.mp4"
    n = render.write_video(model, flight_log, path, fps=20, width=160, height=120)
    frames, fps = render.read_video(path)
    assert n == len(render.frame_times(flight_log.t[-1], 20)) == 6
    assert frames.shape == (6, 120, 160, 3) and fps == 20
    # The robot moves: consecutive frames differ in the picture area below the overlay.
    body = frames[:, 40:, :, :].astype(float)
    diffs = np.abs(np.diff(body, axis=0)).mean(axis=(1, 2, 3))
    assert np.all(diffs > 0.5), diffs


def test_markers_and_overlay_are_drawn(model):
    q = np.array([0, 0, 0, 0.2, -0.4, 0.4, -0.4, 0.2])
    with render.FrameRenderer(model, 320, 240) as fr:
        plain = fr.render(q).astype(int)
        marked = fr.render(q, zmp=0.02, bounds=(-0.08, 0.08)).astype(int)
        texted = fr.render(q, text="t = 0.000 s\nz = 2").astype(int)
        again = fr.render(q).astype(int)
    assert np.array_equal(plain, again)  # rendering is repeatable, so differences are ours
    changed = np.abs(marked - plain).sum(axis=2) > 30
    assert changed.sum() > 20
    # Markers sit at the feet (lower half of the frame with the tracking camera at COM height),
    # the ZMP sphere is red.
    ys, xs = np.nonzero(changed)
    assert ys.min() > 240 // 2
    red = (marked[..., 0] > 150) & (marked[..., 1] < 80) & (marked[..., 2] < 80)
    assert (red & changed).sum() > 3
    # The overlay is a white box in the top-left corner with dark text in it.
    corner = texted[2:20, 2:40]
    assert (corner == 255).all(axis=2).mean() > 0.4 and (corner.sum(axis=2) < 200).any()
    assert np.array_equal(texted[120:], plain[120:])
    with render.FrameRenderer(model, 64, 48) as fr:
        with pytest.raises(ValueError, match="q must be 8 finite numbers"):
            fr.render(np.zeros(7))
        with pytest.raises(ValueError, match="q must be 8 finite numbers"):
            fr.render(np.full(8, np.nan))


def test_frames_bigger_than_the_offscreen_buffer(model):
    assert model.vis.global_.offwidth < 1600
    with render.FrameRenderer(model, 1600, 1200) as fr:
        img = fr.render(np.zeros(8))
    assert img.shape == (1200, 1600, 3)
    assert model.vis.global_.offwidth < 1600  # a copy got the bigger buffer


@pytest.mark.slow
def test_cli_render_writes_video(tmp_path, capsys):
    out = tmp_path / "r"
    rc = cli.main(
        [
            "run",
            "flight",
            "--render",
            "--fps",
            "10",
            "--width",
            "128",
            "--height",
            "96",
            "--duration",
            "0.2",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    frames, fps = render.read_video(out / "video.mp4")
    assert frames.shape == (3, 96, 128, 3) and fps == 10
    assert json.loads((out / "summary.json").read_text())["modes"] == [[0.0, 0]]


def test_probe_reports_a_missing_backend(model, monkeypatch):
    class Broken:
        def __init__(self, *a, **k):
            raise RuntimeError("no EGL device")

    monkeypatch.setattr(render.mujoco, "Renderer", Broken)
    with pytest.raises(render.RenderUnavailable) as exc:
        render.probe(model)
    msg = str(exc.value)
    assert "no EGL device" in msg and "MUJOCO_GL=osmesa" in msg and "\n" not in msg


@pytest.mark.slow  # two runs in fresh interpreters
def test_falls_back_to_osmesa_when_egl_fails(tmp_path):
    """EGL made unusable (no vendor library): the command restarts itself with OSMesa."""
    import os
    import subprocess
    import sys

    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "TILTBOT_GL_FALLBACK")
    }
    env["__EGL_VENDOR_LIBRARY_FILENAMES"] = str(tmp_path / "none.json")
    out = tmp_path / "o"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tiltbot_mj",
            "run",
            "flight",
            "--render",
            "--duration",
            "0.1",
            "--width",
            "64",
            "--height",
            "48",
            "--out",
            str(out),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert "using OSMesa" in p.stderr
    frames, _ = render.read_video(out / "video.mp4")
    assert frames.shape == (4, 48, 64, 3)
    # A backend the user chose is respected: no fallback, a one-line error, nothing written.
    env["MUJOCO_GL"] = "egl"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tiltbot_mj",
            "run",
            "flight",
            "--render",
            "--out",
            str(tmp_path / "p"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and "MUJOCO_GL=egl failed" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "p").exists()

"""Gymnasium adapter: gymnasium's own checker, spaces, seeding and EGL rendering."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import tiltbot_mj.gym as tgym  # noqa: E402  (registers the ids)

IDS = sorted(tgym.ENV_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id):
    e = gymnasium.make(env_id, time_limit=0.05)
    try:
        check_env(e.unwrapped)
    finally:
        e.close()


@pytest.mark.parametrize("env_id", IDS)
def test_render_is_an_rgb_frame_of_the_robot(env_id):
    e = gymnasium.make(env_id, time_limit=0.05, width=64, height=48)
    assert e.render_mode == "rgb_array"
    e.reset(seed=0)
    frame = e.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # not a blank buffer
    e.close()


def test_episode_ends_truncated_at_the_time_limit_or_terminated_by_a_fall():
    e = gymnasium.make("tiltbot_mj/Stand-v0", time_limit=0.05)
    obs, info = e.reset(seed=1)
    assert obs.shape == e.observation_space.shape == (26,)
    np.testing.assert_array_equal(obs[:5], info["observation"]["beta"])
    n, done = 0, False
    while not done:
        obs, r, term, trunc, info = e.step(np.zeros(5))
        n += 1
        done = term or trunc
    assert trunc and not term and n == 10  # 0.05 s of 5 ms control steps, standing still
    e.close()

    e = gymnasium.make("tiltbot_mj/Walk-v0", time_limit=3.0)
    e.reset(seed=1)
    term = trunc = False
    while not (term or trunc):
        _, r, term, trunc, info = e.step(np.zeros(5))
    assert term and not trunc and e.unwrapped.physics.fallen() and r == 0.0
    e.close()


def test_seeding_reproduces_the_start_and_changes_with_the_seed():
    e = gymnasium.make("tiltbot_mj/Stepover-v0", time_limit=0.05)
    a, _ = e.reset(seed=5)
    b, _ = e.reset(seed=5)
    c, _ = e.reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    e.close()


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="render_mode"):
        tgym.TiltbotEnv("stand", render_mode="human")
    with pytest.raises(ValueError, match="offscreen"):
        tgym.TiltbotEnv("stand", width=5000)
    e = tgym.TiltbotEnv("walk")
    e.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        e.step(np.zeros(3))


@pytest.mark.slow  # a fresh interpreter
def test_a_new_users_script_renders_headless():
    """gymnasium imported first, as a user would; rendering must not reach for GLFW."""
    import subprocess
    import sys

    code = (
        "import gymnasium\nimport tiltbot_mj.gym\n"
        "e = gymnasium.make('tiltbot_mj/Walk-v0')\ne.reset(seed=0)\n"
        "f = e.render()\nprint(f.shape, f.std() > 0)\n"
    )
    env = {
        k: v
        for k, v in __import__("os").environ.items()
        if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")
    }
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split("\n")[-2] == "(360, 480, 3) True"

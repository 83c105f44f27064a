"""Shared fixtures."""

# tiltbot_mj first: it selects MUJOCO_GL=egl, which mujoco reads when it is first imported
# (imported after mujoco, rendering tests would get GLFW and fail without a display).
import tiltbot_mj  # noqa: I001

import mujoco
import pytest


@pytest.fixture(scope="session")
def model() -> mujoco.MjModel:
    return tiltbot_mj.load_model()


@pytest.fixture()
def data(model) -> mujoco.MjData:
    return mujoco.MjData(model)

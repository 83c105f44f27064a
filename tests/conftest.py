"""Shared fixtures."""

import mujoco
import pytest

import tiltbot_mj


@pytest.fixture(scope="session")
def model() -> mujoco.MjModel:
    return tiltbot_mj.load_model()


@pytest.fixture()
def data(model) -> mujoco.MjData:
    return mujoco.MjData(model)

"""Comparisons that several tests share."""

from __future__ import annotations

import dataclasses

import numpy as np


def assert_same_controller(a, b, scratch_time: bool = False) -> None:
    """Two ``Controller`` objects left in the same state, bit for bit: the saturation count,
    the foot held in double support, every field of ``last`` (NaN equal to NaN), and with
    ``scratch_time`` the time of their scratch data (the hybrid engine's calls set it)."""
    assert a.saturation_count == b.saturation_count
    assert a.held_foot == b.held_foot
    if scratch_time:
        assert repr(a._scratch.time) == repr(b._scratch.time)
    for x, y in zip(dataclasses.astuple(a.last), dataclasses.astuple(b.last)):
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert repr(x) == repr(y)

"""Cosine joint trajectories: closed-form derivatives against finite differences."""

import numpy as np
import pytest

from tiltbot_mj.control.trajectories import CosineTrajectory


def _random(k, seed=0, **kw):
    rng = np.random.default_rng(seed)
    shape = (5, k) if k > 1 else (5,)
    return CosineTrajectory(
        rng.normal(size=5),
        rng.normal(size=shape),
        rng.uniform(0.3, 2, shape),
        rng.normal(size=shape),
        **kw,
    )


@pytest.mark.parametrize("k", [1, 3])
def test_derivatives_match_central_differences(k):
    tr = _random(k, t_start=0.1, t_end=4.0)
    h = 1e-5
    for t in np.linspace(0.2, 3.9, 17):
        p, v, a = tr(t)
        pp, vp, _ = tr(t + h)
        pm, vm, _ = tr(t - h)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-5)


@pytest.mark.parametrize("k", [1, 3])
def test_closed_form_value(k):
    tr = _random(k, seed=3, t_start=0.5)
    t = 1.7
    amp, f, ph = tr.amplitude, tr.frequency, tr.phase
    expect = tr.offset + np.sum(amp * np.cos(2 * np.pi * f * (t - 0.5) + ph), axis=1)
    np.testing.assert_allclose(tr(t)[0], expect, rtol=1e-13, atol=1e-13)


def test_holds_outside_window():
    tr = _random(1, t_start=0.5, t_end=2.0)
    for t, edge in ((0.0, 0.5), (0.49, 0.5), (2.5, 2.0), (10.0, 2.0)):
        p, v, a = tr(t)
        np.testing.assert_array_equal(p, tr(edge)[0])
        assert not v.any() and not a.any()


def test_scalar_frequency_and_phase_broadcast():
    a = CosineTrajectory(np.zeros(5), np.ones(5), 2.0, 0.5)
    b = CosineTrajectory(np.zeros(5), np.ones(5), np.full(5, 2.0), np.full(5, 0.5))
    for t in (0.0, 0.3, 1.1):
        for x, y in zip(a(t), b(t)):
            np.testing.assert_array_equal(x, y)


def test_period():
    assert CosineTrajectory(np.zeros(5), np.ones((5, 2)), [[1.0, 2.0]] * 5, 0.0).period() == 1.0
    assert CosineTrajectory(np.zeros(5), np.zeros(5), 1.0, 0.0).period() == np.inf


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"offset": np.zeros(4)}, "offset"),
        ({"offset": [0, 0, np.nan, 0, 0]}, "offset"),
        ({"amplitude": np.zeros((4, 1))}, "amplitude"),
        ({"frequency": np.zeros((5, 2))}, "harmonics"),
        ({"phase": [0, 0, 0, np.inf, 0]}, "phase"),
        ({"t_start": 2.0, "t_end": 1.0}, "t_start"),
    ],
)
def test_bad_input(kw, match):
    args = {"offset": np.zeros(5), "amplitude": np.ones(5), "frequency": 1.0, "phase": 0.0}
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        CosineTrajectory(**args)

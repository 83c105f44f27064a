"""Compiled evaluation of the known desired trajectories (numba), for the control kernel.

:func:`pack_blend` / :func:`pack_cosine` lay a
:class:`~tiltbot_mj.control.trajectories.CosineBlendTrajectory` /
:class:`~tiltbot_mj.control.trajectories.CosineTrajectory` out as one float64 array;
:func:`eval_blend` and :func:`eval_cosine` evaluate it at a time ``t`` into ``bd, bdd, bddd``
(5,) each (position, velocity, acceleration: rad, rad/s, rad/s^2), with the formulas of the
classes' ``__call__`` (tests/control/test_kernels.py compares the two).
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj._compile import jit as _jit


def pack_blend(times, durations, poses, half, loop_from) -> np.ndarray:
    """``[1, K, loop_from (-1 none), times (K+1), durations (K), poses (K+1, 5), half (K, 5)]``."""
    k = len(durations)
    lf = -1.0 if loop_from is None else float(loop_from)
    return np.concatenate(
        (
            [1.0, float(k), lf],
            np.asarray(times, float),
            np.asarray(durations, float),
            np.asarray(poses, float).ravel(),
            np.asarray(half, float).ravel(),
        )
    )


def pack_cosine(offset, amp, w, phase, t_start, t_end) -> np.ndarray:
    """``[2, K, t_start, t_end, offset (5), amp (5, K), w (5, K), phase (5, K)]``."""
    amp = np.asarray(amp, float).reshape(5, -1)
    k = amp.shape[1]
    return np.concatenate(
        (
            [2.0, float(k), float(t_start), float(t_end)],
            np.asarray(offset, float),
            amp.ravel(),
            np.asarray(w, float).reshape(5, k).ravel(),
            np.asarray(phase, float).reshape(5, k).ravel(),
        )
    )


@_jit
def eval_blend(t, tp, bd, bdd, bddd):
    """CosineBlendTrajectory.__call__ and leg_at into bd, bdd, bddd; returns the leg k (-1 .. K)."""
    K = int(tp[1])
    lf = int(tp[2])
    o_t = 3
    o_d = o_t + K + 1
    o_p = o_d + K
    o_h = o_p + 5 * (K + 1)
    t0 = tp[o_t]
    t_last = tp[o_t + K]
    if t < t0:
        for i in range(5):
            bd[i] = tp[o_p + i]
            bdd[i] = 0.0
            bddd[i] = 0.0
        return -1
    if t >= t_last:
        if lf < 0:
            for i in range(5):
                bd[i] = tp[o_p + 5 * K + i]
                bdd[i] = 0.0
                bddd[i] = 0.0
            return K
        tl = tp[o_t + lf]
        t = tl + (t - tl) % (t_last - tl)
    # bisect_right(times, t) - 1, capped at K - 1
    k = 0
    while k + 1 <= K and tp[o_t + k + 1] <= t:
        k += 1
    if k > K - 1:
        k = K - 1
    dur = tp[o_d + k]
    s = (t - tp[o_t + k]) / dur
    w = math.pi / dur
    c = math.cos(math.pi * s)
    sn = w * math.sin(math.pi * s)
    ww = w * w * c
    for i in range(5):
        h = tp[o_h + 5 * k + i]
        bd[i] = tp[o_p + 5 * k + i] + (1.0 - c) * h
        bdd[i] = sn * h
        bddd[i] = ww * h
    return k


@_jit
def eval_cosine(t, tp, bd, bdd, bddd):
    """CosineTrajectory.__call__."""
    K = int(tp[1])
    t_start = tp[2]
    t_end = tp[3]
    moving = t_start <= t <= t_end
    tau = min(max(t, t_start), t_end) - t_start
    o_off = 4
    o_a = o_off + 5
    o_w = o_a + 5 * K
    o_ph = o_w + 5 * K
    for i in range(5):
        pos = 0.0
        vel = 0.0
        acc = 0.0
        for j in range(K):
            a = tp[o_a + K * i + j]
            w = tp[o_w + K * i + j]
            arg = w * tau + tp[o_ph + K * i + j]
            ac = a * math.cos(arg)
            pos += ac
            vel += a * w * math.sin(arg)
            acc += w * w * ac
        bd[i] = tp[o_off + i] + pos
        if moving:
            bdd[i] = -vel
            bddd[i] = -acc
        else:
            bdd[i] = 0.0
            bddd[i] = 0.0
    return 0

"""Mode bookkeeping shared by both engines: the double-support code and stance runs.

``z`` is the paper's mode 0..6 (see ``docs/conventions.md``); logs write double support (both
feet touching, outside the paper's seven modes) as :data:`DOUBLE_SUPPORT`.
"""

from __future__ import annotations

import numpy as np

DOUBLE_SUPPORT = -1
# s: a single-foot stance shorter than this is not a step (see stance_runs): the rocks onto
# the other foot during a weight shift and contact flicker last up to about 0.13 s in the shipped
# motions, a real stance several tenths of a second
MIN_STANCE = 0.15


def stance_runs(t, z, min_stance: float = MIN_STANCE) -> tuple[np.ndarray, np.ndarray]:
    """The stances of a log: ``(start_times (n,), feet (n,))``, foot 0 reference, 1 opposite.

    Flight and double support between two stances of the same foot do not split it. A stance
    that lasts less than ``min_stance`` seconds in single support before the other foot takes
    over (a brief rock onto the other foot during a weight shift, contact flicker) is dropped,
    and the stances around it merge. ``t``, ``z``: (N,) evenly spaced rows of a rollout log.
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z)
    if t.shape != z.shape or t.ndim != 1:
        raise ValueError(f"t and z must be 1-d arrays of one length, got {t.shape}, {z.shape}")
    foot = np.where((z >= 1) & (z <= 3), 0, np.where(z >= 4, 1, -1))
    rows = np.flatnonzero(foot >= 0)
    if rows.size == 0:
        return np.zeros(0), np.zeros(0, dtype=int)
    f = foot[rows]
    start = np.flatnonzero(np.concatenate([[True], np.diff(f) != 0]))
    end = np.concatenate([start[1:], [f.size]])
    dt = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 0.0
    keep = (end - start) * dt >= min_stance
    start, feet = start[keep], f[start[keep]]
    # merge neighbours of one foot left behind by a dropped stance
    first = np.concatenate([[True], np.diff(feet) != 0]) if feet.size else np.zeros(0, bool)
    return t[rows[start[first]]], feet[first]

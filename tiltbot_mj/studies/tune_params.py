"""The parameters of ``tiltbot tune``: scenario keys with list indices (``KEY[i][k]``), their
search intervals, and reading and writing them in a scenario dict (see
:mod:`tiltbot_mj.studies.tune`)."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

_KEY = re.compile(r"^([A-Za-z_][\w]*(?:\.[A-Za-z_][\w]*)*)((?:\[\d+\])*)$")


@dataclasses.dataclass(frozen=True)
class Param:
    """One tuned scalar: a dotted scenario key with indices and its search interval."""

    key: str  # e.g. "trajectory.durations[2]"
    path: tuple  # e.g. ("trajectory", "durations", 2)
    lo: float
    hi: float


def _parse_key(key: str) -> tuple:
    m = _KEY.match(key.strip())
    if not m:
        raise ValueError(
            f"--param key {key!r} is not of the form section.field[i][j]; write "
            "e.g. trajectory.durations[2]"
        )
    parts = tuple(m.group(1).split("."))
    idx = tuple(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return parts + idx


def _get(data: dict, path: tuple, key: str):
    node = data
    for p in path:
        try:
            node = node[p]
        except (KeyError, IndexError, TypeError):
            raise ValueError(
                f"--param {key}: the scenario has no value there; use a key of "
                "the scenario file with valid indices, e.g. "
                "trajectory.durations[0]"
            ) from None
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise ValueError(
            f"--param {key} is not a single number in the scenario; index it "
            "down to one number, e.g. trajectory.poses[2][0]"
        )
    return float(node)


def _set(data: dict, path: tuple, value: float) -> None:
    node = data
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = float(value)


def _check_schema(path: tuple, key: str) -> None:
    from tiltbot_mj.sim import scenario as scn

    names = [p for p in path if isinstance(p, str)]
    cls = scn.Scenario
    for i, n in enumerate(names):
        fields = scn._fields(cls)
        if n not in fields:
            raise ValueError(
                f"--param {key}: unknown key {'.'.join(names[: i + 1])}; known "
                f"here: {', '.join(fields)}"
            )
        tp = fields[n][1]
        if dataclasses.is_dataclass(tp):
            cls = tp
        elif i != len(names) - 1:
            raise ValueError(f"--param {key}: {'.'.join(names[: i + 1])} is not a section")


def parse_param(text: str, data: dict) -> Param:
    """``KEY`` or ``KEY=LO:HI`` -> :class:`Param`; ``ValueError`` with the fix on bad input."""
    key, _, rng = text.partition("=")
    key = key.strip()
    path = _parse_key(key)
    _check_schema(path, key)
    v = _get(data, path, key)
    if rng:
        try:
            lo_s, hi_s = rng.split(":")
            lo, hi = float(lo_s), float(hi_s)
        except ValueError:
            raise ValueError(
                f"--param {text!r}: the range must be LO:HI with two numbers, e.g. {key}=0.1:0.5"
            ) from None
    elif v == 0.0:
        lo, hi = -0.1, 0.1
    else:
        lo, hi = sorted((0.5 * v, 1.5 * v))
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"--param {text!r}: need finite LO < HI, got {lo}:{hi}")
    if not lo <= v <= hi:
        raise ValueError(
            f"--param {text!r}: the scenario's value {v:g} is outside "
            f"[{lo:g}, {hi:g}]; widen the range to contain the start"
        )
    return Param(key, path, lo, hi)


def default_params(data: dict) -> list[str]:
    """The keys tuned without ``--param``: the key-pose durations, else the cosine amplitudes
    and the frequency (scalar or per joint)."""
    tr = data.get("trajectory", {})
    if tr.get("poses") is not None:
        return [f"trajectory.durations[{i}]" for i in range(len(tr["durations"]))]
    keys = []
    amp = np.asarray(tr.get("amplitude", [0.0] * 5), float)
    for idx in np.ndindex(amp.shape):
        if amp[idx] != 0:
            keys.append("trajectory.amplitude" + "".join(f"[{i}]" for i in idx))
    f = tr.get("frequency", 1.0)
    keys += (
        ["trajectory.frequency"]
        if not isinstance(f, list)
        else [f"trajectory.frequency[{i}]" for i in range(len(f))]
    )
    return keys

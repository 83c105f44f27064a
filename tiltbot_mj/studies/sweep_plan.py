"""The plan of a sweep: ``--param KEY=LO:HI[:N]`` specifications, the grid or random sets of
values they span, and the ``--set`` assignments that put one set into the base scenario.

See :mod:`tiltbot_mj.studies.sweep` for the command and its outputs.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
import typing

import numpy as np

_PARAM_RE = re.compile(
    r"^(?P<key>[A-Za-z_][\w.]*)(?:\[(?P<idx>\s*\d+\s*(?:,\s*\d+\s*)?)\])?"
    r"=(?P<lo>[^:]+):(?P<hi>[^:]+)(?::(?P<n>[^:]+))?$"
)


# ----------------------------------------------------------------------------- parameters


@dataclasses.dataclass(frozen=True)
class Param:
    """One swept parameter.

    Attributes:
      key: the column name, e.g. ``control.kp`` or ``trajectory.amplitude[2]``.
      path: the scenario key without the index, e.g. ``trajectory.amplitude``.
      index: ``()`` for a scalar key, ``(i,)`` or ``(i, k)`` for an array element.
      lo, hi: the range (lo <= hi).
      n: number of grid values (``None``: random sampling only).
    """

    key: str
    path: str
    index: tuple[int, ...]
    lo: float
    hi: float
    n: int | None

    def grid(self) -> np.ndarray:
        """The N grid values, shape (N,)."""
        if self.n is None:
            raise ValueError(
                f"--param {self.key} has no N; write {self.key}=LO:HI:N for a grid "
                "or use --random K"
            )
        return np.linspace(self.lo, self.hi, self.n)


def parse_param(text: str) -> Param:
    """Parse ``KEY=LO:HI:N``, ``KEY=LO:HI`` or ``KEY[i]=LO:HI:N``; ``ValueError`` if malformed."""
    m = _PARAM_RE.match(text.strip())
    if not m:
        raise ValueError(
            f"--param {text!r} is not KEY=LO:HI:N; write e.g. "
            "--param trajectory.time_scale=0.9:1.1:5"
        )
    try:
        lo, hi = float(m["lo"]), float(m["hi"])
    except ValueError:
        raise ValueError(f"--param {text!r}: LO and HI must be numbers") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"--param {text!r}: LO and HI must be finite")
    if lo > hi:
        raise ValueError(f"--param {text!r}: LO > HI; swap them")
    n = None
    if m["n"] is not None:
        try:
            n = int(m["n"])
        except ValueError:
            raise ValueError(f"--param {text!r}: N must be a positive integer") from None
        if n < 1:
            raise ValueError(f"--param {text!r}: N must be a positive integer")
        if n == 1 and lo != hi:
            raise ValueError(f"--param {text!r}: N = 1 needs LO = HI; give N >= 2")
    idx = tuple(int(x) for x in m["idx"].split(",")) if m["idx"] else ()
    key = m["key"] + (f"[{','.join(map(str, idx))}]" if idx else "")
    return Param(key=key, path=m["key"], index=idx, lo=lo, hi=hi, n=n)


def plan(
    params: typing.Sequence[Param], random: int | None = None, seed: int = 0
) -> list[dict[str, float]]:
    """The parameter sets, one dict ``{key: value}`` per job, in job order.

    Grid (``random`` is None): the Cartesian product of each parameter's grid, the first
    parameter varying slowest. Random: ``random`` sets, each value uniform in [lo, hi], drawn
    from ``numpy.random.default_rng(seed)`` job by job, parameter by parameter.
    """
    if not params:
        raise ValueError("give at least one --param KEY=LO:HI:N")
    keys = [p.key for p in params]
    if len(set(keys)) != len(keys):
        raise ValueError(f"--param keys repeat ({', '.join(keys)}); give each key once")
    if random is None:
        grids = [p.grid() for p in params]
        return [dict(zip(keys, map(float, vals))) for vals in itertools.product(*grids)]
    if random < 1:
        raise ValueError(f"--random must be a positive integer, got {random}")
    rng = np.random.default_rng(seed)
    lo = np.array([p.lo for p in params])
    hi = np.array([p.hi for p in params])
    draws = lo + (hi - lo) * rng.random((random, len(params)))
    return [dict(zip(keys, map(float, row))) for row in draws]


# ----------------------------------------------------------------------------- jobs


def _get_path(obj, path: str):
    """The value of the dotted scenario key ``path``; ``ValueError`` for an unknown key."""
    for part in path.split("."):
        if not dataclasses.is_dataclass(obj) or part not in {
            f.name for f in dataclasses.fields(obj)
        }:
            raise ValueError(
                f"unknown scenario key {path!r} in --param; `tiltbot run --help` "
                "lists the settable keys"
            )
        obj = getattr(obj, part)
    if dataclasses.is_dataclass(obj):
        raise ValueError(f"--param {path} names a section; sweep one of its keys")
    return obj


def _toml(v) -> str:
    """A TOML literal of a number or a nested list of numbers."""
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v))


def job_overrides(base, values: dict[str, float], params: typing.Sequence[Param]) -> list[str]:
    """``--set`` assignments that put ``values`` into the base scenario ``base``.

    An array element ``KEY[i]`` becomes ``KEY=[...]`` with the base array's other elements.
    """
    out = []
    by_path: dict[str, typing.Any] = {}
    for p in params:
        v = values[p.key]
        if not p.index:
            current = _get_path(base, p.path)
            if isinstance(current, list):
                raise ValueError(
                    f"--param {p.key}: the key holds an array; sweep one element, e.g. {p.path}[0]"
                )
            out.append(f"{p.path}={_toml(v)}")
            continue
        arr = by_path.get(p.path)
        if arr is None:
            current = _get_path(base, p.path)
            if not isinstance(current, list):
                raise ValueError(
                    f"--param {p.key}: {p.path} is a number in the scenario, not "
                    f"an array; drop the index"
                )
            arr = json.loads(json.dumps(current))  # a deep copy of the nested list
            by_path[p.path] = arr
        node = arr
        for depth, i in enumerate(p.index):
            if not isinstance(node, list) or i >= len(node):
                raise ValueError(
                    f"--param {p.key}: index out of range for {p.path} of shape "
                    f"{np.shape(_get_path(base, p.path))}"
                )
            if depth == len(p.index) - 1:
                if isinstance(node[i], list):
                    raise ValueError(
                        f"--param {p.key}: {p.path} is 2-D; give both indices, e.g. {p.path}[{i},0]"
                    )
                node[i] = v
            else:
                node = node[i]
    out += [f"{path}={_toml(arr)}" for path, arr in by_path.items()]
    return out


def check_overrides(overrides: typing.Sequence[str], keys, by: str, fix: str) -> None:
    """ValueError (one line) for a ``--set KEY=VALUE`` of one of ``keys``, the keys that every
    job sets itself (``by`` says what sets them, ``fix`` what to do): the job's value would
    replace the set one without a word."""
    for key in (o.split("=", 1)[0].strip() for o in overrides):
        if key in keys:
            raise ValueError(f"--set {key}: {by} sets {key} in every job, replacing it; {fix}")

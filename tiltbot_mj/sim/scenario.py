"""Scenarios: what a rollout simulates, read from TOML files in ``scenarios/``.

A scenario is a tree of dataclasses; each field carries its type and, through ``metadata``,
its allowed shape and range. The same schema checks TOML files and ``--set KEY=VALUE``
overrides (dotted keys such as ``control.kp``), so adding a field is adding one line to a
dataclass below. Every check raises ``ValueError`` with a one-line message that names the key,
the problem and the fix.

Sections (SI units, angles in rad)::

    name, description        one line each
    [sim]         timestep (default: the model's), duration, control_dt (default: timestep;
                  a multiple of timestep, at most 1 ms), model (optional MJCF path);
                  contact_timeconst, contact_dampratio (MuJoCo's solref, the rigid hybrid
                  contact has none), mu (friction, both engines), friction (hybrid engine:
                  "coulomb" or "stick"); unset: the model's values
    [initial]     q0 (8), qd0 (8): (xi, eta, alpha, beta1..beta5) and velocities;
                  place: "as_given" | "ref_flat" | "lowest_edge"; clearance (m);
                  noise, noise_qd: std of Gaussian perturbations of beta and beta_dot, drawn
                  from ``numpy.random.default_rng(seed)`` (``--seed``)
    [control]     kp, kd, torque_limit, correction, margin, variant ("all" | "ankle"),
                  min_load, error_threshold, double_support, correction_legs, recovery_legs,
                  recovery_kp, recovery_kd (the keyword arguments of ``control.Controller``)
    [trajectory]  offset (5), amplitude, frequency, phase ((5,) or (5, K); frequency and
                  phase also a scalar), t_start, t_end (a ``CosineTrajectory``); or key poses:
                  poses (K+1, 5), durations (K,), loop_from (a ``CosineBlendTrajectory``)

``place`` states how ``eta`` (and for ``ref_flat`` also ``alpha``) is set so that the start is
consistent with the ground: ``ref_flat`` puts the reference foot's sole flat (alpha = 0) at
height ``clearance`` (0: standing on it); ``lowest_edge`` keeps alpha and the betas and sets
eta so that the lowest of the four sole edges is ``clearance`` above the ground (a drop onto an
edge); ``as_given`` uses q0 unchanged.

A trajectory whose beta_d(0) differs from q0's beta is legal: the controller pulls the joints
onto it. :func:`warnings` reports it (the command line prints it as a note) because a large
initial error produces large torques at t = 0.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re
import tomllib
import typing

import numpy as np

from tiltbot_mj.model import paths
from tiltbot_mj.sim.timing import (
    MAX_CONTROL_DT,
    check_dt,
    check_timeconst,
    resolve_timing,  # noqa: F401  (also this module's name)
)

PLACES = ("as_given", "ref_flat", "lowest_edge")
VARIANTS = ("all", "ankle")


def _f(default, *, shape=None, positive=False, nonneg=False, choices=None, doc=""):
    """A schema field: default, allowed shapes (tuples, ``None`` = any length), range."""
    meta = {"shape": shape, "positive": positive, "nonneg": nonneg, "choices": choices, "doc": doc}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: _copy(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _copy(v):
    return [_copy(x) for x in v] if isinstance(v, list) else v


@dataclasses.dataclass
class SimConfig:
    timestep: float | None = _f(None, positive=True, doc="physics step, s (default: the model's)")
    duration: float = _f(3.0, positive=True, doc="simulated time, s")
    control_dt: float | None = _f(
        None, positive=True, doc="control period, s: a multiple of timestep, <= 1 ms"
    )
    model: str | None = _f(None, doc="MJCF path (default: the packaged tiltbot.xml)")
    contact_timeconst: float | None = _f(
        None,
        positive=True,
        doc="MuJoCo: contact solref time constant, s, >= 2 timesteps (default: the model's; "
        "the hybrid engine's contact is rigid)",
    )
    contact_dampratio: float | None = _f(
        None, positive=True, doc="MuJoCo: contact solref damping ratio (default: the model's)"
    )
    mu: float | None = _f(
        None,
        positive=True,
        doc="floor-sole friction coefficient, both engines (default: the model's)",
    )
    friction: str = _f(
        "coulomb",
        choices=("coulomb", "stick"),
        doc="hybrid engine: contacts slide by Coulomb's law with the model's mu, "
        "or always stick (the paper's assumption)",
    )


@dataclasses.dataclass
class InitialConfig:
    q0: list = _f([0.0] * 8, shape=((8,),), doc="initial q = (xi, eta, alpha, beta1..5)")
    qd0: list = _f([0.0] * 8, shape=((8,),), doc="initial q velocity")
    place: str = _f("as_given", choices=PLACES, doc="how eta/alpha are made consistent")
    clearance: float = _f(0.0, nonneg=True, doc="height of the lowest sole point, m")
    noise: float = _f(0.0, nonneg=True, doc="std of the seeded perturbation of beta, rad")
    noise_qd: float = _f(0.0, nonneg=True, doc="std of the seeded perturbation of beta_dot")


@dataclasses.dataclass
class ControlConfig:
    kp: float = _f(400.0, positive=True, doc="position gain K_P, 1/s^2")
    kd: float = _f(40.0, nonneg=True, doc="velocity gain K_D, 1/s")
    torque_limit: float | None = _f(None, positive=True, doc="|tau| limit, N m (none: no limit)")
    correction: bool = _f(True, doc="ZMP-correcting filter on (paper sec. 3.2)")
    margin: float = _f(0.02, nonneg=True, doc="security margin inside the support, m")
    variant: str = _f("all", choices=VARIANTS, doc="filter corrects all joints or the ankle")
    min_load: float = _f(
        0.0, nonneg=True, doc="filter acts only above this share of the weight (below 1)"
    )
    error_threshold: float | None = _f(
        None, positive=True, doc="filter off while |e| exceeds this (none: always on)"
    )
    double_support: str = _f(
        "last",
        choices=("last", "com"),
        doc="foot held in double support: last stance foot or nearer the COM",
    )
    correction_legs: list | None = _f(
        None, shape=((None,),), doc="key-pose legs in which the filter may act (none: all)"
    )
    recovery_legs: list | None = _f(
        None,
        shape=((None,),),
        doc="key-pose legs in which a tilt of the stance foot is undone (none: nowhere)",
    )
    recovery_kp: float | None = _f(
        None, positive=True, doc="tilt recovery's gain on the tilt, 1/s^2 (none: the default)"
    )
    recovery_kd: float | None = _f(
        None, positive=True, doc="tilt recovery's gain on its rate, 1/s (none: the default)"
    )


@dataclasses.dataclass
class TrajectoryConfig:
    offset: list = _f([0.0] * 5, shape=((5,),), doc="beta offsets, rad")
    amplitude: list = _f([0.0] * 5, shape=((5,), (5, None)), doc="cosine amplitudes, rad")
    frequency: float | list = _f(1.0, shape=((), (5,), (5, None)), doc="frequencies, Hz")
    phase: float | list = _f(0.0, shape=((), (5,), (5, None)), doc="phases, rad")
    t_start: float = _f(0.0, doc="start of the motion, s")
    t_end: float = _f(math.inf, doc="end of the motion, s (inf: never)")
    # Key-pose form (optional; when ``poses`` is given it replaces the cosine sums above):
    # a ``CosineBlendTrajectory`` through the poses, starting at t_start.
    poses: list | None = _f(
        None,
        shape=((None, 5),),
        doc="key poses beta (K+1, 5), rad "
        "(replaces offset/amplitude: half-cosine legs between them)",
    )
    durations: list | None = _f(None, shape=((None,),), doc="leg durations (K,), s")
    time_scale: float = _f(
        1.0,
        positive=True,
        doc="key-pose form: every leg duration multiplied by this (a tempo knob for sweeps)",
    )
    loop_from: int | None = _f(None, doc="periodic: repeat legs from this key pose (none: hold)")
    amplitude_scale: float = _f(
        1.0,
        positive=True,
        doc="key-pose form: every pose moved to "
        "mean + scale (pose - mean), mean over the (repeated) poses "
        "(a joint-amplitude knob for sweeps)",
    )


@dataclasses.dataclass
class Scenario:
    name: str = _f("unnamed", doc="short name")
    description: str = _f("", doc="one line")
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    initial: InitialConfig = dataclasses.field(default_factory=InitialConfig)
    control: ControlConfig = dataclasses.field(default_factory=ControlConfig)
    trajectory: TrajectoryConfig = dataclasses.field(default_factory=TrajectoryConfig)
    source: str | None = dataclasses.field(default=None, compare=False, metadata={"internal": True})

    def to_dict(self) -> dict:
        """Plain nested dict that :func:`from_dict` accepts back."""

        def conv(v):
            return [conv(x) for x in v] if isinstance(v, list) else v

        out = {}
        for f in dataclasses.fields(self):
            if f.metadata.get("internal"):
                continue
            v = getattr(self, f.name)
            if dataclasses.is_dataclass(v):
                out[f.name] = {g.name: conv(getattr(v, g.name)) for g in dataclasses.fields(v)}
            else:
                out[f.name] = conv(v)
        return out

    def trajectory_obj(self):
        """The :class:`~tiltbot_mj.control.trajectories.CosineTrajectory` of ``[trajectory]``."""
        from tiltbot_mj.control.trajectories import CosineBlendTrajectory, CosineTrajectory

        tr = self.trajectory
        if tr.poses is not None:
            if tr.durations is None:
                raise ValueError("trajectory.poses needs trajectory.durations (one per leg)")
            poses = np.asarray(tr.poses, float)
            if tr.amplitude_scale != 1.0:
                # scale the joint excursions about the mean pose of the cycle (or of all poses)
                cyc = poses[tr.loop_from : -1] if tr.loop_from is not None else poses
                mean = cyc.mean(axis=0)
                poses = mean + tr.amplitude_scale * (poses - mean)
            return CosineBlendTrajectory(
                poses=poses,
                durations=tr.time_scale * np.asarray(tr.durations, float),
                t_start=tr.t_start,
                loop_from=tr.loop_from,
            )
        return CosineTrajectory(
            offset=np.asarray(tr.offset, float),
            amplitude=np.asarray(tr.amplitude, float),
            frequency=np.asarray(tr.frequency, float),
            phase=np.asarray(tr.phase, float),
            t_start=tr.t_start,
            t_end=tr.t_end,
        )

    def controller_kwargs(self) -> dict:
        """Keyword arguments of ``control.Controller`` (unset optional ones left out)."""
        c = self.control
        kw = dict(
            kp=c.kp,
            kd=c.kd,
            torque_limit=c.torque_limit,
            correction=c.correction,
            margin=c.margin,
            variant=c.variant,
            min_load=c.min_load,
        )
        if c.error_threshold is not None:
            kw["error_threshold"] = c.error_threshold
        if c.double_support != "last":
            kw["double_support"] = c.double_support
        # leg lists as given: the controller rejects what is not a leg index (e.g. 0.5)
        for key in ("correction_legs", "recovery_legs", "recovery_kp", "recovery_kd"):
            if getattr(c, key) is not None:
                kw[key] = getattr(c, key)
        return kw


# ----------------------------------------------------------------------------- type checking


def _type_name(tp) -> str:
    return {
        float: "a number",
        int: "an integer",
        bool: "true or false",
        str: "a string",
        list: "an array",
    }.get(tp, getattr(tp, "__name__", str(tp)))


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _shape_of(v):
    """Shape of a nested list of numbers, or ``None`` if ragged / not numbers."""
    if _is_number(v):
        return ()
    if isinstance(v, list):
        if not v:
            return (0,)
        subs = [_shape_of(x) for x in v]
        if any(s is None for s in subs) or len(set(subs)) != 1:
            return None
        return (len(v),) + subs[0]
    return None


def _shape_ok(shape, allowed) -> bool:
    for a in allowed:
        if len(a) == len(shape) and all(x is None or x == y for x, y in zip(a, shape)):
            return True
    return False


def _fmt_shapes(allowed) -> str:
    def one(a):
        if a == ():
            return "a number"
        return (
            "("
            + ", ".join("K" if x is None else str(x) for x in a)
            + ("," if len(a) == 1 else "")
            + ")"
        )

    return " or ".join(one(a) for a in allowed)


def _check_value(key: str, f: dataclasses.Field, tp, v):
    """Validate and normalise ``v`` for field ``f`` (type ``tp``); return the clean value."""
    meta = f.metadata
    args = typing.get_args(tp)
    optional = type(None) in args
    base = [a for a in args if a is not type(None)] if args else [tp]
    if v is None or (isinstance(v, str) and v.lower() in ("none", "null") and str not in base):
        if optional:
            return None
        raise ValueError(f"{key} cannot be empty; give {_type_name(base[0])}")
    if list in base and meta.get("shape"):
        allowed = meta["shape"]
        shape = _shape_of(v)
        if shape is None or not _shape_ok(shape, allowed):
            raise ValueError(
                f"{key} must be {_fmt_shapes(allowed)} numbers, got {v!r}; fix the array's length"
            )
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{key} must be finite, got {v!r}; replace nan/inf by numbers")
        if shape == ():
            return float(v)
        return arr.tolist()
    if bool in base:
        if not isinstance(v, bool):
            raise ValueError(f"{key} must be true or false, got {v!r}")
        return v
    if float in base:
        if not _is_number(v):
            raise ValueError(f"{key} must be a number, got {v!r}; write e.g. {key}=0.5")
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and not (f.name == "t_end" and v > 0)):
            raise ValueError(f"{key} must be finite, got {v}; give a finite number")
        if meta.get("positive") and not v > 0:
            raise ValueError(f"{key} must be positive, got {v}; give a value > 0")
        if meta.get("nonneg") and not v >= 0:
            raise ValueError(f"{key} must not be negative, got {v}; give a value >= 0")
        return v
    if int in base:
        if not isinstance(v, int) or isinstance(v, bool):
            raise ValueError(f"{key} must be an integer, got {v!r}")
        return v
    if str in base:
        if not isinstance(v, str):
            raise ValueError(f"{key} must be a string, got {v!r}; quote it")
        if meta.get("choices") and v not in meta["choices"]:
            raise ValueError(f"{key} must be one of {', '.join(meta['choices'])}, got {v!r}")
        return v
    raise TypeError(f"{key}: unsupported schema type {tp}")  # a bug in the schema itself


def _fields(cls) -> dict:
    hints = typing.get_type_hints(cls)
    return {
        f.name: (f, hints[f.name])
        for f in dataclasses.fields(cls)
        if not f.metadata.get("internal")
    }


def _build(cls, data: dict, prefix: str = ""):
    if not isinstance(data, dict):
        raise ValueError(f"{prefix.rstrip('.') or 'scenario'} must be a table, got {data!r}")
    fields = _fields(cls)
    kwargs = {}
    for k, v in data.items():
        key = prefix + k
        if k not in fields:
            raise ValueError(
                f"unknown key {key}; known keys: {', '.join(prefix + n for n in fields)}"
            )
        f, tp = fields[k]
        if dataclasses.is_dataclass(tp):
            kwargs[k] = _build(tp, v, key + ".")
        else:
            kwargs[k] = _check_value(key, f, tp, v)
    return cls(**kwargs)


_COSINE_KEYS = ("offset", "amplitude", "frequency", "phase", "t_end")
_POSE_KEYS = ("durations", "time_scale", "loop_from", "amplitude_scale")


def _is_default(name: str, value) -> bool:
    """Whether ``value`` equals the schema default of ``trajectory.<name>`` (a value of the
    wrong type is not judged here: the field's own check reports it)."""
    f = {g.name: g for g in dataclasses.fields(TrajectoryConfig)}[name]
    default = f.default_factory() if f.default is dataclasses.MISSING else f.default
    if value is None or default is None:
        return value is default
    try:
        return bool(np.array_equal(np.asarray(value, float), np.asarray(default, float)))
    except (TypeError, ValueError):
        return True


def _check_trajectory_form(tr: dict) -> None:
    """A key of the other trajectory form would be silently ignored: refuse it (a default
    value, as :meth:`Scenario.to_dict` writes, is not a change)."""
    if not isinstance(tr, dict):
        return
    if tr.get("poses") is not None:
        bad = [k for k in _COSINE_KEYS if k in tr and not _is_default(k, tr[k])]
        if bad:
            raise ValueError(
                f"trajectory.{bad[0]} has no effect on a key-pose trajectory "
                "(trajectory.poses is set); change trajectory.time_scale, "
                "amplitude_scale, durations[i] or poses[i][j] instead"
            )
    else:
        bad = [k for k in _POSE_KEYS if k in tr and not _is_default(k, tr[k])]
        if bad:
            raise ValueError(
                f"trajectory.{bad[0]} applies only to a key-pose trajectory, and "
                "trajectory.poses is not set; change trajectory.offset, "
                "amplitude, frequency or phase instead"
            )


def from_dict(data: dict, source: str | None = None) -> Scenario:
    """Build and check a :class:`Scenario` from a nested dict (as read from TOML)."""
    sc = _build(Scenario, data)
    _check_trajectory_form(dataclasses.asdict(sc.trajectory))
    sc.source = source
    check(sc)
    return sc


def check(sc: Scenario) -> None:
    """Cross-field checks (those a single field cannot make); raises ``ValueError``."""
    try:
        sc.trajectory_obj()
    except ValueError as exc:
        raise ValueError(f"trajectory: {exc}; fix the [trajectory] arrays") from None
    s = sc.sim
    if s.timestep is not None and s.control_dt is not None:
        check_dt(s.timestep, s.control_dt)
    elif s.control_dt is not None and s.control_dt > MAX_CONTROL_DT * (1 + 1e-9):
        raise ValueError(
            f"sim.control_dt = {s.control_dt} exceeds 1 ms (the log must be "
            "sampled at most 1 ms apart); set sim.control_dt <= 0.001"
        )
    if s.timestep is not None and s.contact_timeconst is not None:
        check_timeconst(s.timestep, s.contact_timeconst)


# ----------------------------------------------------------------------------- overrides


def parse_value(text: str):
    """A ``--set`` value: TOML syntax (``0.5``, ``true``, ``[1, 2]``, ``"all"``), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(data: dict, assignment: str) -> None:
    """Apply ``KEY=VALUE`` (dotted key) to the nested dict ``data`` in place.

    The key must exist in the schema; the value is checked when the scenario is built. A key
    may end in indices, ``trajectory.durations[7]=0.08`` or ``trajectory.poses[2][0]=0.1``:
    that element of the list the scenario already holds is replaced.
    """
    if "=" not in assignment:
        raise ValueError(f"--set {assignment!r} is not KEY=VALUE; write e.g. --set control.kp=400")
    key, text = assignment.split("=", 1)
    key = key.strip()
    m = re.fullmatch(r"(.*?)((?:\[\d+\])*)", key)
    key, index = m.group(1), [int(i) for i in re.findall(r"\d+", m.group(2))]
    parts = key.split(".")
    cls = Scenario
    node = data
    for i, p in enumerate(parts):
        fields = _fields(cls)
        prefix = ".".join(parts[:i])
        if p not in fields:
            known = ", ".join((prefix + "." if prefix else "") + n for n in fields)
            raise ValueError(f"unknown --set key {key!r}; known keys here: {known}")
        f, tp = fields[p]
        last = i == len(parts) - 1
        if dataclasses.is_dataclass(tp):
            if last:
                raise ValueError(
                    f"--set {key} names a section; set one of its keys, e.g. "
                    f"{key}.{next(iter(_fields(tp)))}=..."
                )
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"{prefix or p} must be a table in the scenario file")
            cls = tp
        else:
            if not last:
                raise ValueError(
                    f"unknown --set key {key!r}: {'.'.join(parts[: i + 1])} is not a section"
                )
            value = parse_value(text.strip())
            if not index:
                node[p] = value
                continue
            full = f"{key}{''.join(f'[{j}]' for j in index)}"
            target = node.get(p)
            for depth, j in enumerate(index):
                if not isinstance(target, list):
                    raise ValueError(
                        f"--set {full}: {key} holds no list of that depth in this "
                        f"scenario; set the whole value, --set {key}=VALUE"
                    )
                if j >= len(target):
                    raise ValueError(
                        f"--set {full}: index {j} is out of range (the list has "
                        f"{len(target)} items)"
                    )
                if depth == len(index) - 1:
                    target[j] = value
                else:
                    target = target[j]


# ----------------------------------------------------------------------------- files


def available() -> list[pathlib.Path]:
    """The scenario files shipped with the package, sorted by name."""
    d = paths.scenarios_dir()
    return sorted(d.glob("*.toml")) if d.is_dir() else []


def find(name_or_path: str) -> pathlib.Path:
    """Path of a scenario given by name (``stand``) or path; ``ValueError`` if none."""
    p = pathlib.Path(name_or_path)
    if p.suffix == ".toml" or p.parent != pathlib.Path("."):
        if p.is_file():
            return p
        raise ValueError(
            f"scenario file {p} does not exist; give a path to a .toml file or a "
            "name from `tiltbot scenarios`"
        )
    cand = paths.scenarios_dir() / f"{name_or_path}.toml"
    if cand.is_file():
        return cand
    if p.is_file():
        return p
    names = ", ".join(q.stem for q in available()) or "none"
    raise ValueError(
        f"unknown scenario {name_or_path!r}; choose one of {names} or give a path to a .toml file"
    )


def read_toml(path: pathlib.Path) -> dict:
    """The raw dict of a scenario file; ``ValueError`` for unreadable or malformed TOML."""
    try:
        raw = pathlib.Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(
            f"scenario file {path} cannot be read ({exc.strerror}); "
            "check the path and its permissions"
        ) from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"scenario file {path} is not UTF-8 text; save it as UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(
            f"scenario file {path} is not valid TOML ({exc}); fix the syntax"
        ) from None


def load(name_or_path: str, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Load a scenario by name or path and apply ``KEY=VALUE`` overrides (checked)."""
    path = find(name_or_path)
    data = read_toml(path)
    for a in overrides:
        apply_override(data, a)
    if "name" not in data:
        data["name"] = path.stem
    try:
        return from_dict(data, source=str(path))
    except ValueError as exc:
        raise ValueError(f"{exc} (in {path.name})") from None


def warnings(sc: Scenario) -> list[str]:
    """Legal but suspicious settings, one line each (e.g. beta_d(0) far from q0's beta)."""
    out = []
    beta_d0, _, _ = sc.trajectory_obj()(0.0)
    err = np.abs(beta_d0 - np.asarray(sc.initial.q0[3:], float))
    if err.max() > 0.05:
        j = int(np.argmax(err))
        out.append(
            f"trajectory beta_d(0) differs from initial.q0 by up to {err.max():.3f} rad "
            f"(beta{j + 1}); the controller pulls the joint onto the trajectory"
        )
    return out


def describe_fields(cls=Scenario, prefix: str = "") -> list[tuple[str, str, str]]:
    """``(key, default, doc)`` of every settable key (for ``--help``)."""
    rows = []
    for name, (f, tp) in _fields(cls).items():
        if dataclasses.is_dataclass(tp):
            rows += describe_fields(tp, prefix + name + ".")
        else:
            d = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            rows.append((prefix + name, repr(d), f.metadata.get("doc", "")))
    return rows

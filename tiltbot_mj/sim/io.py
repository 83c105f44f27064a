"""Safe outputs: every file is written to a hidden temporary name in its directory and renamed.

``os.replace`` within one directory is atomic on POSIX, so a reader (or an interrupted run)
sees either the complete old file, the complete new file, or none. Temporary names start with
``.tmp-`` and are removed when writing fails or is interrupted.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import pathlib
import tempfile
import typing

import numpy as np

from tiltbot_mj.sim.log import ARRAY_FIELDS, RolloutLog

TMP_PREFIX = ".tmp-"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> typing.Iterator[pathlib.Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``, else delete it.

    The temporary name keeps the suffix of ``path`` (writers such as ffmpeg or matplotlib pick
    the format from it).
    """
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(
        prefix=TMP_PREFIX + path.stem + "-", suffix=path.suffix, dir=path.parent
    )
    os.close(fd)
    tmp = pathlib.Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def json_safe(v):
    """NaN -> null, +-inf -> "inf"/"-inf" (JSON has neither)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, np.generic):
        return json_safe(v.item())
    return v


def json_restore(v):
    """The inverse of :func:`json_safe` for infinities: "inf"/"-inf" -> +-inf, recursively
    (``null`` stays ``None``: a NaN and a missing value read alike)."""
    if v in ("inf", "-inf"):
        return math.inf if v == "inf" else -math.inf
    if isinstance(v, dict):
        return {k: json_restore(x) for k, x in v.items()}
    if isinstance(v, list):
        return [json_restore(x) for x in v]
    return v


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON atomically (NaN as ``null``, inf as ``"inf"``)."""
    text = json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n"
    write_bytes(path, text.encode())


def write_npz(path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays to an uncompressed ``.npz`` atomically.

    ``numpy.savez`` writes zip members with a fixed timestamp, so the same arrays give the same
    bytes.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())


def log_columns(log: RolloutLog) -> tuple[list[str], np.ndarray]:
    """CSV header and (N, C) table of a log: t, q (by name), qd, tau, z, zmp, filter, bounds."""
    from tiltbot_mj.model.mjcf import JOINT_NAMES

    names = (
        ["t"]
        + [f"q_{n}" for n in JOINT_NAMES]
        + [f"qd_{n}" for n in JOINT_NAMES]
        + [f"tau_beta{i}" for i in range(1, 6)]
        + ["z", "zmp", "filter_active", "b_lower", "b_upper"]
    )
    n = len(log.t)
    cols = [
        np.asarray(log.t).reshape(n, 1),
        np.asarray(log.q).reshape(n, 8),
        np.asarray(log.qd).reshape(n, 8),
        np.asarray(log.tau).reshape(n, 5),
        np.asarray(log.z, float).reshape(n, 1),
        np.asarray(log.zmp).reshape(n, 1),
        np.asarray(log.filter_active, float).reshape(n, 1),
        np.asarray(log.zmp_bounds).reshape(n, 2),
    ]
    return names, np.hstack(cols) if n else np.zeros((0, len(names)))


def write_csv(path, log: RolloutLog) -> None:
    """The log as CSV, one row per control step (empty fields where NaN), atomically."""
    names, table = log_columns(log)
    ints = {names.index("z"), names.index("filter_active")}
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for row in table:
                w.writerow(
                    [
                        ""
                        if not math.isfinite(v)
                        else (str(int(v)) if j in ints else repr(float(v)))
                        for j, v in enumerate(row)
                    ]
                )


def read_npz(path) -> dict[str, np.ndarray]:
    """The arrays of a ``log.npz``."""
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def log_from_npz(path) -> RolloutLog:
    """A :class:`RolloutLog` (arrays only) from a ``log.npz``."""
    a = read_npz(path)
    return RolloutLog(**{k: a[k] for k in ARRAY_FIELDS}, saturated=a.get("saturated"))


def check_writable_dir(out: pathlib.Path, force: bool) -> None:
    """Raise ``ValueError`` unless ``out`` can receive outputs (nothing is created).

    An existing non-empty directory needs ``force``; a missing one needs a writable nearest
    existing ancestor.
    """
    out = pathlib.Path(out)
    if out.exists():
        if not out.is_dir():
            raise ValueError(
                f"output path {out} exists and is not a directory; choose another --out"
            )
        if any(out.iterdir()) and not force:
            raise ValueError(
                f"output directory {out} is not empty; pass --force to overwrite "
                "or choose another --out"
            )
        if not _can_write(out):
            raise ValueError(f"output directory {out} is not writable; choose another --out")
        return
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(
            f"cannot create output directory {out}: {parent} is not a directory; "
            "choose another --out"
        )
    if not _can_write(parent):
        raise ValueError(
            f"cannot create output directory {out}: {parent} is not writable; choose another --out"
        )


def _can_write(directory: pathlib.Path) -> bool:
    """Whether a file can be created in ``directory`` (probed with an anonymous temp file,
    which leaves nothing behind; ``os.access`` alone is wrong for root and read-only mounts)."""
    if not os.access(directory, os.W_OK | os.X_OK):
        return False
    try:
        with tempfile.TemporaryFile(dir=directory, prefix=TMP_PREFIX):
            pass
    except OSError:
        return False
    return True

"""The outputs of a sweep: ``results.csv``, ``results.parquet``, ``sweep.json`` and
``summary.png`` (see :mod:`tiltbot_mj.studies.sweep`), each written atomically."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import typing

import numpy as np

from tiltbot_mj.studies.sweep_plan import Param


def write_outputs(out: pathlib.Path, result, params: typing.Sequence[Param], meta: dict) -> None:
    """``results.csv``, ``results.parquet``, ``sweep.json`` and ``summary.png``, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from tiltbot_mj.sim import io

    cols = result.columns
    with io.atomic_path(out / "results.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            f.write(",".join(cols) + "\n")
            for r in result.rows:
                f.write(",".join(_csv_cell(r[c]) for c in cols) + "\n")
    types = {
        "job": pa.int64(),
        "fell": pa.bool_(),
        "incomplete": pa.bool_(),
        "stance_changes": pa.int64(),
    }
    table = pa.table(
        {c: pa.array([r[c] for r in result.rows], type=types.get(c, pa.float64())) for c in cols}
    )
    with io.atomic_path(out / "results.parquet") as tmp:
        pq.write_table(table, tmp)
    io.write_json(
        out / "sweep.json",
        {
            "jobs": len(result.rows),
            "workers": result.workers,
            "elapsed_s": result.elapsed_s,
            "resumed": result.resumed,
            "params": [dataclasses.asdict(p) for p in params],
            **meta,
        },
    )
    from tiltbot_mj.sim import plots

    with io.atomic_path(out / "summary.png") as tmp:
        plots.save(plot_summary(result.rows, params, meta.get("scenario", "")), tmp)


def _csv_cell(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def plot_summary(rows: list[dict], params: typing.Sequence[Param], title: str = ""):
    """Figure: where the robot stays up. Two or more parameters: the first two as axes, each
    job a marker coloured by ``distance`` (filled: did not fall; x: fell). One parameter:
    ``distance`` and ``fall_time`` against it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fell = np.array([bool(r["fell"]) for r in rows], bool)
    dist = np.array([r["distance"] for r in rows], float)
    if len(params) >= 2:
        fig, ax = plt.subplots(figsize=(6.4, 5.0), layout="constrained")
        x = np.array([r[params[0].key] for r in rows], float)
        y = np.array([r[params[1].key] for r in rows], float)
        lim = max(float(np.nanmax(np.abs(dist))) if len(dist) else 0.0, 1e-6)
        sc = ax.scatter(
            x[~fell],
            y[~fell],
            c=dist[~fell],
            cmap="coolwarm",
            vmin=-lim,
            vmax=lim,
            s=80,
            marker="o",
            edgecolors="k",
            label="stays up",
        )
        ax.scatter(
            x[fell],
            y[fell],
            c=dist[fell],
            cmap="coolwarm",
            vmin=-lim,
            vmax=lim,
            s=60,
            marker="X",
            label="falls",
        )
        fig.colorbar(sc, ax=ax, label="distance of the hip, m")
        ax.set_xlabel(params[0].key)
        ax.set_ylabel(params[1].key)
        ax.legend(loc="best", fontsize="small")
        ups = int(np.count_nonzero(~fell))
        stances = np.array([r["stance_changes"] for r in rows], int)
        walks = int(np.count_nonzero(~fell & (stances >= 2)))
        for xi, yi, k in zip(x, y, stances):  # how often the stance foot changed
            if k:
                ax.annotate(
                    str(k), (xi, yi), textcoords="offset points", xytext=(6, 6), fontsize="x-small"
                )
        ax.set_title(
            f"{title}: {ups} of {len(rows)} stay up, {walks} walk\n(walk: no fall and "
            ">= 2 stance changes; labels: stance changes)"
            + (
                f" (other parameters: {', '.join(p.key for p in params[2:])})"
                if len(params) > 2
                else ""
            ),
            fontsize="medium",
        )
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
        x = np.array([r[params[0].key] for r in rows], float)
        order = np.argsort(x, kind="stable")
        ax.plot(x[order], dist[order], "-", color="0.6")
        ax.scatter(x[~fell], dist[~fell], marker="o", color="tab:blue", label="stays up")
        ax.scatter(x[fell], dist[fell], marker="X", color="tab:red", label="falls")
        ax.set_xlabel(params[0].key)
        ax.set_ylabel("distance of the hip, m")
        ax.legend(loc="best", fontsize="small")
        ax.set_title(
            f"{title}: {int(np.count_nonzero(~fell))} of {len(rows)} stay up", fontsize="medium"
        )
    return fig


# ----------------------------------------------------------------------------- command line

"""The outputs of ``tiltbot robustness``: the table, the summary and the plot (see
:mod:`tiltbot_mj.studies.robustness`), each written atomically."""

from __future__ import annotations

import pathlib

import numpy as np

from tiltbot_mj.studies.sweep_outputs import _csv_cell

_TYPES = {
    "run": "int64",
    "variant": "int64",
    "final_z": "int64",
    "stance_changes": "int64",
    "engine": "string",
    "correction": "bool",
    "success": "bool",
    "fell": "bool",
    "incomplete": "bool",
}


def write_outputs(out: pathlib.Path, res, meta: dict) -> None:
    """``robustness.csv``, ``robustness.parquet`` (when pyarrow is installed),
    ``robustness.json`` and ``robustness.png`` in ``out``."""
    from tiltbot_mj.sim import io, plots

    cols = res.columns
    with io.atomic_path(out / "robustness.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            f.write(",".join(cols) + "\n")
            for r in res.rows:
                f.write(",".join(_csv_cell(r[c]) for c in cols) + "\n")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pa = None
    if pa is not None:
        kind = {"int64": pa.int64(), "string": pa.string(), "bool": pa.bool_()}
        table = pa.table(
            {
                c: pa.array([r[c] for r in res.rows], type=kind.get(_TYPES.get(c), pa.float64()))
                for c in cols
            }
        )
        with io.atomic_path(out / "robustness.parquet") as tmp:
            pq.write_table(table, tmp)
    io.write_json(
        out / "robustness.json",
        {
            **res.summary,
            "runs": len(res.rows),
            "workers": res.workers,
            "elapsed_s": res.elapsed_s,
            "resumed": res.resumed,
            **meta,
        },
    )
    with io.atomic_path(out / "robustness.png") as tmp:
        plots.save(plot_rates(res.summary, res.rows, meta.get("scenario", ""), res.rule), tmp)


def plot_rates(summary: dict, rows: list[dict], title: str = "", rule: str = ""):
    """Figure: the success rates by engine and correction (bars, 95 % Wilson intervals) and the
    engines' agreement; on the right each variant's outcome with correction over the first
    two drawn keys."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_bars = len(summary["rates"]) + len(summary["agreement"])
    fig, (ax, ax2) = plt.subplots(
        1, 2, figsize=(6.0 + 1.0 * n_bars, 4.4), layout="constrained", width_ratios=(n_bars, 4)
    )
    labels, rates, err, colors = [], [], [], []
    for r in summary["rates"]:
        labels.append(f"{r['engine']}\n{'with' if r['correction'] else 'without'}")
        colors.append("tab:blue" if r["correction"] else "tab:red")
        rates.append(r["rate"])
        err.append(r["ci95"])
    for r in summary["agreement"]:
        labels.append(f"engines agree\n{'with' if r['correction'] else 'without'}")
        colors.append("0.55")
        rates.append(r["rate"])
        err.append(r["ci95"])
    x = np.arange(len(rates))
    rates = np.array(rates, float)
    ci = np.array(err, float).reshape(-1, 2)
    ax.bar(x, 100 * rates, color=colors)
    ax.errorbar(x, 100 * rates, yerr=100 * np.abs(ci.T - rates), fmt="none", ecolor="k", capsize=4)
    ax.set_xticks(x, labels, fontsize="small")
    ax.set_ylim(0, 105)
    ax.set_ylabel("share of variants, % (95 % Wilson interval)")
    ax.set_xlabel("success with / without correction; agreement of the engines' outcomes")
    n = len({r["variant"] for r in rows})
    ax.set_title(f"{title}: {n} variants, success = {rule}", fontsize="medium")
    keys = [k for k in rows[0] if "." in k and k != "sim.duration"] if rows else []
    on = [r for r in rows if r["correction"]] or rows
    if len(keys) >= 2 and on:
        for e, mk in (("mujoco", "o"), ("hybrid", "s")):
            sel = [r for r in on if r["engine"] == e]
            if not sel:
                continue
            xs = np.array([r[keys[0]] for r in sel], float)
            ys = np.array([r[keys[1]] for r in sel], float)
            ok = np.array([bool(r["success"]) for r in sel])
            ax2.scatter(
                xs[ok],
                ys[ok],
                marker=mk,
                facecolors="none",
                edgecolors="tab:blue",
                s=70 if e == "mujoco" else 30,
                label=f"{e}: success",
            )
            ax2.scatter(
                xs[~ok],
                ys[~ok],
                marker="x",
                color="tab:red",
                s=70 if e == "mujoco" else 30,
                label=f"{e}: failure",
            )
        ax2.set_xlabel(keys[0])
        ax2.set_ylabel(keys[1])
        ax2.tick_params(axis="x", labelrotation=30)
        ax2.legend(fontsize="x-small", loc="best")
        ax2.set_title(
            f"outcome with correction{' (correction off not run)' if on is rows else ''}",
            fontsize="medium",
        )
    else:
        ax2.axis("off")
    return fig


def _line(r: dict) -> str:
    lo, hi = r["ci95"]
    return f"{r['k']:3d}/{r['n']:<3d} = {100 * r['rate']:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]"


def _rate_lines(summary: dict, indent: str = "  ") -> list[str]:
    lines = []
    for r in summary["rates"]:
        on = "on " if r["correction"] else "off"
        lines.append(f"{indent}{r['engine']:<7} correction {on}: success {_line(r)}")
    for r in summary["agreement"]:
        on = "on " if r["correction"] else "off"
        lines.append(f"{indent}engines agree, correction {on}: {_line(r)}")
    return lines


def report(res, scenario: str, out, split: dict | None = None) -> str:
    """The human summary of a :class:`~tiltbot_mj.studies.robustness.RobustnessResult`: one
    line per engine and correction, and the agreement; with ``split``
    (:func:`~tiltbot_mj.studies.robustness.split_summary`) the same for each side of it."""
    lines = [
        f"robustness {scenario}: {len({r['variant'] for r in res.rows})} variants, success = "
        f"{res.rule}; rates with 95 % Wilson intervals; outputs in {out}"
    ]
    lines += _rate_lines(res.summary)
    if split is not None:
        for side, op in (("below", "<"), ("above", ">=")):
            part = split[side]
            lines.append(f"  {split['key']} {op} {split['at']:g} ({part['variants']} variants):")
            lines += _rate_lines(part, "    ")
    return "\n".join(lines)

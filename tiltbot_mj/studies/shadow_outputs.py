"""The plots of ``tiltbot validate --shadow --plot DIR`` (:mod:`tiltbot_mj.studies.shadow`):
one ``shadow_CASE.png`` per case, written atomically."""

from __future__ import annotations

import pathlib
import re

import numpy as np

MAX_PANELS = 6  # the misses drawn in detail (the first ones of the run)


def plot_name(case: str) -> str:
    """The file name of a case's plot: ``"stepover (no correction)"`` ->
    ``shadow_stepover_no-correction.png``."""
    slug = re.sub(r"[^A-Za-z0-9_]+", "-", case.replace(" (", "_")).strip("-")
    return f"shadow_{slug}.png"


def plot_case(r: dict):
    """Figure of one shadowed case (``shadow.shadow_case`` with its runs): MuJoCo's filtered
    mode over the whole run with each transition marked (hit within 2 ms, within 5 ms, miss),
    and under it alpha in MuJoCo and in the restarted hybrid run around the first misses
    (vertical lines: MuJoCo's transition, solid; the hybrid's predicted one, dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mj, runs = r["_runs"]
    misses = [i for i, x in enumerate(r["transitions"]) if not x["hit_5ms"]]
    shown = misses[:MAX_PANELS]
    rows = 1 + (len(shown) + 2) // 3
    fig = plt.figure(figsize=(11, 2.6 + 2.3 * (rows - 1)), layout="constrained")
    grid = fig.add_gridspec(rows, 3)
    ax = fig.add_subplot(grid[0, :])
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    ax.step(t, z, where="post", color="0.75", lw=0.8, label="MuJoCo z (raw rows)")
    styles = (
        ("hit_2ms", lambda x: x["hit_2ms"], "o", "tab:green", "within 2 ms"),
        ("hit_5ms", lambda x: x["hit_5ms"] and not x["hit_2ms"], "o", "tab:olive", "2-5 ms"),
        ("miss", lambda x: not x["hit_5ms"], "x", "tab:red", "miss"),
    )
    for _, sel, marker, color, label in styles:
        xs = [x for x in r["transitions"] if sel(x)]
        ax.plot(
            [x["t_mujoco"] for x in xs],
            [x["z_to"] for x in xs],
            marker,
            color=color,
            ms=5,
            ls="none",
            label=f"{label} ({len(xs)})",
        )
    ax.set_yticks(range(-1, 7))
    ax.set_ylim(-1.6, 8.6)  # room for the key above the modes
    ax.set_ylabel("z")
    ax.set_xlabel("t (s)")
    ax.set_xlim(0, max(r["duration"], 1e-3))
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax.set_title(
        f"{r['case']}: {len(r['transitions'])} of MuJoCo's transitions, "
        f"{_pct(r['predicted_5ms'])} predicted within 5 ms, {_pct(r['predicted_2ms'])} "
        f"within 2 ms (restart {r['lead_s'] * 1e3:g} ms before)",
        fontsize=9,
    )
    for n, i in enumerate(shown):
        x, tr = r["transitions"][i], runs[i]
        a = fig.add_subplot(grid[1 + n // 3, n % 3])
        k = (t >= tr.t[0] - 1e-9) & (t <= tr.t[-1] + 1e-9)
        a.plot(t[k], mj["q"][k, 2], color="k", lw=1.2, label="MuJoCo")
        a.plot(tr.t, tr.q[:, 2], color="tab:red", lw=1.0, ls="--", label="hybrid (restarted)")
        a.axvline(x["t_mujoco"], color="k", lw=0.7)
        if x["gap_ms"] is not None:
            a.axvline(x["t_mujoco"] + x["gap_ms"] * 1e-3, color="tab:red", lw=0.7, ls="--")
        a.set_title(
            f"t = {x['t_mujoco']:.3f} s, {x['z_from']} -> {x['z_to']}: hybrid "
            f"{'none' if x['z_hybrid'] is None else x['z_hybrid']}\n{x['cause'].split(':')[0]}",
            fontsize=8,
        )
        a.set_xlabel("t (s)", fontsize=8)
        a.set_ylabel("alpha (rad)", fontsize=8)
        a.tick_params(labelsize=7)
        if n == 0:
            a.legend(fontsize=7)
    if len(misses) > len(shown):
        fig.suptitle(f"alpha around the first {len(shown)} of {len(misses)} misses", fontsize=9)
    return fig


def _pct(f) -> str:
    return "-" if f != f else f"{f * 100:.0f} %"


def write_plots(out: pathlib.Path, res: dict) -> list[pathlib.Path]:
    """``shadow_CASE.png`` for each case of ``res`` (``shadow.shadow``) in ``out``."""
    from tiltbot_mj.sim import io, plots

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in res["scenarios"]:
        path = out / plot_name(r["case"])
        with io.atomic_path(path) as tmp:
            plots.save(plot_case(r), tmp)
        paths.append(path)
    return paths

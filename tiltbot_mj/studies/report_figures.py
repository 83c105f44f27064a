"""The interactive figures of ``tiltbot report`` (plotly), built from arrays; no I/O.

- :func:`run_figure`: one rollout on a shared time axis (zoom in one panel zooms them all): the
  reference foot's angle alpha over the contact modes z as coloured bands, the ZMP (world x)
  with its security bounds [b_lower, b_upper] and the filter's activity, the joint angles beta
  against beta_d, the torques tau, and the mode timeline.
- :func:`sweep_figure`: the outcome of a sweep over its first two swept keys (or over the one).
- :func:`validate_figure`: one validation case in both engines, overlaid: alpha, z and the ZMP.

Colours and mode names are those of the static figures (:mod:`tiltbot_mj.sim.plots`), so the
page and ``plot.png`` read alike. Data go in as float32 (plotly stores NumPy arrays as typed
binary arrays), which keeps a 30 s walk's page at a few MB.
"""

from __future__ import annotations

import math
import typing

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.sim.log import RolloutLog
from tiltbot_mj.sim.plots import MODE_COLORS, MODE_LABELS, bool_spans, mode_spans

JOINT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd")
ENGINE_COLORS = {"mujoco": "#222222", "hybrid": "#d62728"}
# Rows of the run figure, top to bottom.
RUN_PANELS = (
    "foot angle α (rad) over the contact modes",
    "ZMP, world x (m)",
    "joint angles β (rad), desired β_d dashed",
    "torques τ (N m)",
    "contact mode z",
)
# The mode timeline's rows: double support at the top, flight at the bottom.
MODE_ORDER = (0, 1, 2, 3, 4, 5, 6, DOUBLE_SUPPORT)


def _f32(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float32)


def _mode_y(z: int) -> int:
    return MODE_ORDER.index(z) if z in MODE_ORDER else -1


def _span_range(y: np.ndarray) -> tuple[float, float]:
    """The vertical extent of background bands behind the finite values of ``y``."""
    y = np.asarray(y, float)
    y = y[np.isfinite(y)]
    if y.size == 0:
        return -1.0, 1.0
    lo, hi = float(y.min()), float(y.max())
    pad = 0.05 * (hi - lo) or 0.05
    return lo - pad, hi + pad


def _bands(spans, lo: float, hi: float, color: str | None, opacity: float) -> go.Scatter:
    """Time spans ``[(t0, t1), ...]`` as filled rectangles from ``lo`` to ``hi``: one trace
    for them all (as many layout shapes, plotly slows down with hundreds of spans)."""
    xs, ys = [], []
    for a, b in spans:
        xs += [a, a, b, b, a, None]
        ys += [lo, hi, hi, lo, lo, None]
    return go.Scatter(
        x=xs,
        y=ys,
        mode="lines",
        fill="toself",
        fillcolor=color or "#ffffff",
        opacity=opacity,
        line=dict(width=0),
        hoverinfo="skip",
        showlegend=False,
        name="bands",
    )


def _spans_trace(spans, z, row_y, width, showlegend, name=None, group=None) -> go.Scatter:
    """One trace drawing the spans of mode ``z`` as thick horizontal bars at ``row_y``."""
    xs, ys = [], []
    for a, b, zz in spans:
        if zz == z:
            xs += [a, b, None]
            ys += [row_y, row_y, None]
    return go.Scatter(
        x=xs,
        y=ys,
        mode="lines",
        line=dict(color=MODE_COLORS.get(z, "#ffffff"), width=width),
        name=name or MODE_LABELS.get(z, str(z)),
        legendgroup=group or f"z{z}",
        showlegend=showlegend,
        hovertemplate=f"{MODE_LABELS.get(z, z)}<br>t = %{{x:.4f}} s<extra></extra>",
    )


def run_figure(
    log: RolloutLog, trajectory: typing.Callable | None = None, title: str = ""
) -> go.Figure:
    """The run's five panels on one shared, zoomable time axis.

    Args:
      log: the rollout: t (N,), q (N, 8) = (xi, eta, alpha, beta1..5), tau (N, 5), z (N,),
        zmp (N,) (world x, m; NaN without a stance foot), zmp_bounds (N, 2), filter_active (N,).
      trajectory: optional ``t -> (beta_d (5,), ...)``, the desired joint angles.
      title: figure title.
    Returns:
      a plotly ``Figure``; a fall is a red vertical line through every panel.
    """
    t = np.asarray(log.t, float)
    z = np.asarray(log.z, int)
    q = np.asarray(log.q, float).reshape(-1, 8)
    fig = make_subplots(
        rows=5,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.035,
        row_heights=[0.24, 0.2, 0.24, 0.2, 0.12],
        subplot_titles=RUN_PANELS,
    )
    spans = mode_spans(t, z)
    lo, hi = _span_range(q[:, 2])
    for zz in sorted({m for _, _, m in spans}, key=_mode_y):  # alpha's background: mode bands
        fig.add_trace(
            _bands([(a, b) for a, b, m in spans if m == zz], lo, hi, MODE_COLORS.get(zz), 0.55),
            row=1,
            col=1,
        )
    fig.add_trace(
        go.Scatter(x=_f32(t), y=_f32(q[:, 2]), name="α, reference foot", line=dict(color="black")),
        row=1,
        col=1,
    )
    if len(t):  # the opposite foot's angle to the ground while it touches
        phi = np.angle(np.exp(1j * (q[:, 2] + q[:, 3:].sum(axis=1) + np.pi)))
        on_opp = (z >= 4) | (z == DOUBLE_SUPPORT)
        if on_opp.any():
            fig.add_trace(
                go.Scatter(
                    x=_f32(t),
                    y=_f32(np.where(on_opp, phi, np.nan)),
                    name="opposite foot (in contact)",
                    line=dict(color="#595959", dash="dash"),
                ),
                row=1,
                col=1,
            )
    _zmp_panel(fig, log, t)
    _joint_panels(fig, t, q, np.asarray(log.tau, float).reshape(-1, 5), trajectory)
    for zz in MODE_ORDER:
        if any(s[2] == zz for s in spans):
            fig.add_trace(_spans_trace(spans, zz, _mode_y(zz), 14, True), row=5, col=1)
    fig.update_yaxes(
        tickvals=list(range(len(MODE_ORDER))),
        ticktext=["ds" if m == DOUBLE_SUPPORT else str(m) for m in MODE_ORDER],
        range=[-0.7, len(MODE_ORDER) - 0.3],
        row=5,
        col=1,
    )
    if log.fell and math.isfinite(log.fall_time):
        fig.add_vline(x=float(log.fall_time), line=dict(color="red", width=1.5), row="all")
    fig.update_xaxes(title_text="time t (s)", row=5, col=1)
    fig.update_layout(
        title=title,
        height=1150,
        hovermode="x unified",
        legend=dict(font=dict(size=10), tracegroupgap=2),
        margin=dict(l=60, r=20, t=70, b=50),
        template="plotly_white",
    )
    return fig


def _joint_panels(fig: go.Figure, t, q, tau, trajectory) -> None:
    """Rows 3 and 4: beta (N, 5) with beta_d dashed, and tau (N, 5)."""
    for i in range(5):
        fig.add_trace(
            go.Scatter(
                x=_f32(t),
                y=_f32(q[:, 3 + i]),
                name=f"β{i + 1}",
                legendgroup=f"b{i}",
                line=dict(color=JOINT_COLORS[i]),
            ),
            row=3,
            col=1,
        )
    if trajectory is not None and len(t):
        ts = t[:: max(1, len(t) // 2000)]
        bd = np.array([trajectory(float(s))[0] for s in ts]).reshape(len(ts), 5)
        for i in range(5):
            fig.add_trace(
                go.Scatter(
                    x=_f32(ts),
                    y=_f32(bd[:, i]),
                    name=f"β{i + 1}_d",
                    legendgroup=f"b{i}",
                    line=dict(color=JOINT_COLORS[i], dash="dash", width=1),
                ),
                row=3,
                col=1,
            )
    for i in range(5):
        fig.add_trace(
            go.Scatter(
                x=_f32(t),
                y=_f32(tau[:, i]),
                name=f"τ{i + 1}",
                line=dict(color=JOINT_COLORS[i], width=1),
                showlegend=True,
            ),
            row=4,
            col=1,
        )


def _zmp_panel(fig: go.Figure, log: RolloutLog, t: np.ndarray) -> None:
    """Row 2: the measured ZMP, b_lower and b_upper, the filter's activity as grey bands."""
    bounds = np.asarray(log.zmp_bounds, float).reshape(-1, 2)
    lo, hi = _span_range(np.concatenate([np.asarray(log.zmp, float), bounds.ravel()]))
    active = bool_spans(t, log.filter_active)
    if active:
        fig.add_trace(_bands(active, lo, hi, "#999999", 0.3), row=2, col=1)
    for k, (name, color) in enumerate((("b_lower", "#d62728"), ("b_upper", "#1f77b4"))):
        fig.add_trace(
            go.Scatter(
                x=_f32(t), y=_f32(bounds[:, k]), name=name, line=dict(color=color, dash="dash")
            ),
            row=2,
            col=1,
        )
    fig.add_trace(
        go.Scatter(x=_f32(t), y=_f32(log.zmp), name="ZMP (measured)", line=dict(color="black")),
        row=2,
        col=1,
    )
    active = np.asarray(log.filter_active, bool)
    fig.add_trace(  # legend entry of the grey bands; the markers sit on the ZMP
        go.Scatter(
            x=_f32(t[active]),
            y=_f32(np.asarray(log.zmp)[active]),
            mode="markers",
            marker=dict(color="#999999", size=3),
            name="correction active",
        ),
        row=2,
        col=1,
    )


def sweep_figure(rows: list[dict], keys: typing.Sequence[str], title: str = "") -> go.Figure:
    """The outcome over the swept keys.

    Args:
      rows: one dict per job with the swept keys and ``fell``, ``distance`` (m),
        ``stance_changes``, ``fall_time`` (s).
      keys: the swept scenario keys in sweep order; the first two are the axes.
      title: figure title.
    Returns:
      two or more keys: each job a marker at (key 1, key 2) coloured by the hip's distance,
      a circle if it stays up and a cross if it falls; one key: distance against it.
    """
    fell = np.array([bool(r["fell"]) for r in rows], bool)
    dist = np.array([float(r["distance"]) for r in rows], float)
    stances = [int(r["stance_changes"]) for r in rows]
    hover = [
        "<br>".join(f"{k} = {r[k]:.6g}" for k in keys)
        + f"<br>distance {r['distance']:.4f} m<br>stance changes {r['stance_changes']}"
        + (f"<br>fell at {r['fall_time']:.3f} s" if r["fell"] else "<br>stays up")
        for r in rows
    ]
    fig = go.Figure()
    lim = max(float(np.nanmax(np.abs(dist))) if len(dist) else 0.0, 1e-6)
    for outcome, mask, symbol in (("stays up", ~fell, "circle"), ("falls", fell, "x")):
        idx = np.flatnonzero(mask)
        x = [rows[i][keys[0]] for i in idx]
        y = [rows[i][keys[1]] for i in idx] if len(keys) >= 2 else dist[idx]
        fig.add_trace(
            go.Scatter(
                x=x,
                y=y,
                mode="markers+text" if len(keys) >= 2 else "markers",
                name=outcome,
                text=[str(stances[i]) if stances[i] else "" for i in idx],
                textposition="top right",
                hovertext=[hover[i] for i in idx],
                hoverinfo="text",
                marker=dict(
                    symbol=symbol,
                    size=13,
                    color=dist[idx],
                    colorscale="RdBu_r",
                    cmin=-lim,
                    cmax=lim,
                    line=dict(width=1, color="black"),
                    showscale=outcome == "stays up",
                    colorbar=dict(title="distance (m)"),
                ),
            )
        )
    ups = int(np.count_nonzero(~fell))
    fig.update_layout(
        title=f"{title}: {ups} of {len(rows)} stay up (labels: stance changes)",
        xaxis_title=keys[0],
        yaxis_title=keys[1] if len(keys) >= 2 else "distance of the hip (m)",
        height=560,
        template="plotly_white",
    )
    return fig


def validate_figure(name: str, engines: dict[str, dict], window: float | None = None) -> go.Figure:
    """One validation case in both engines on a shared time axis.

    Args:
      name: the case's name (the title).
      window: the end of the compared time, s (a dotted line), when it ends before the runs.
      engines: ``{"mujoco": arrays, "hybrid": arrays}``, each with t (N,), q (N, 8), z (N,)
        and zmp (N,) (world x, m).
    Returns:
      three panels: alpha, the mode z (MuJoCo's rows, the hybrid engine's exact segments)
      and the ZMP, MuJoCo black, the hybrid engine red.
    """
    fig = make_subplots(
        rows=3,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.06,
        row_heights=[0.45, 0.25, 0.3],
        subplot_titles=("foot angle α (rad)", "contact mode z", "ZMP, world x (m)"),
    )
    for engine, a in engines.items():
        color = ENGINE_COLORS.get(engine, "#1f77b4")
        t = np.asarray(a["t"], float)
        q = np.asarray(a["q"], float).reshape(-1, 8)
        dash = "dash" if engine == "hybrid" else "solid"
        common = dict(legendgroup=engine, line=dict(color=color, dash=dash))
        fig.add_trace(go.Scatter(x=_f32(t), y=_f32(q[:, 2]), name=engine, **common), 1, 1)
        zy = [_mode_y(int(v)) for v in np.asarray(a["z"], int)]
        fig.add_trace(
            go.Scatter(
                x=_f32(t), y=zy, name=f"{engine} z", showlegend=False, line_shape="hv", **common
            ),
            2,
            1,
        )
        fig.add_trace(
            go.Scatter(
                x=_f32(t), y=_f32(a["zmp"]), name=f"{engine} ZMP", showlegend=False, **common
            ),
            3,
            1,
        )
    fig.update_yaxes(
        tickvals=list(range(len(MODE_ORDER))),
        ticktext=["ds" if m == DOUBLE_SUPPORT else str(m) for m in MODE_ORDER],
        row=2,
        col=1,
    )
    fig.update_xaxes(title_text="time t (s)", row=3, col=1)
    fig.update_layout(title=name, height=620, hovermode="x unified", template="plotly_white")
    return fig

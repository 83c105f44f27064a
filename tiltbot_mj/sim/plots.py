"""Figures of a rollout, in the style of the paper's Figs. 2-6 (matplotlib, Agg backend).

- :func:`plot_rollout`: three panels over time: the tilting angle alpha with the contact modes z
  as coloured bands labelled with their number (Figs. 4, 6 top/middle); the measured ZMP with its
  security bounds [b_lower, b_upper] and the filter's activity shaded grey (Fig. 4 bottom); the
  joint angles beta against the desired beta_d (dashed).
- :func:`plot_plan`: what a key-pose plan asks of the stance foot (``tiltbot plan --plot``):
  the load f_y / (M g), the ZMP and the friction needed |f_x| / f_y over time, per leg the
  foot it stands on drawn solid and the other dotted, with the take-off line (load 0), the
  sole's edges and the floor's friction coefficient.
- :func:`plot_snapshots`: a pose series drawn from the logged q: stick figure of the four links,
  the black reference foot and the white opposite foot (Fig. 2), poses side by side along x
  with the later ones darker (Figs. 3, 5).

Both only draw: the poses come from :func:`pose_points` (pure forward kinematics of the paper's
geometry, module docstring of ``tiltbot_mj.model``), the files are written by the caller.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from tiltbot_mj.contact.modes import DOUBLE_SUPPORT  # noqa: E402
from tiltbot_mj.model.mjcf import Params  # noqa: E402
from tiltbot_mj.sim.log import RolloutLog  # noqa: E402

MODE_COLORS = {
    0: "#d9d9d9",
    1: "#fdb863",
    2: "#b2df8a",
    3: "#fb9a99",
    4: "#fee0b6",
    5: "#a6cee3",
    6: "#cab2d6",
    DOUBLE_SUPPORT: "#ffffb3",
}
MODE_LABELS = {
    0: "0 flight",
    1: "1 ref. tilted right",
    2: "2 ref. flat",
    3: "3 ref. tilted left",
    4: "4 opp. tilted right",
    5: "5 opp. flat",
    6: "6 opp. tilted left",
    DOUBLE_SUPPORT: "both feet",
}


def _rot(theta: np.ndarray, x: np.ndarray, zc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R(theta)(x, z) = (x cos - z sin, x sin + z cos), elementwise."""
    c, s = np.cos(theta), np.sin(theta)
    return x * c - zc * s, x * s + zc * c


def pose_points(q: np.ndarray, params: Params | None = None) -> dict[str, np.ndarray]:
    """World x-z points of the robot for each pose.

    Args:
      q: (N, 8) or (8,) generalized coordinates (xi, eta, alpha, beta1..beta5).
      params: geometry (default: the paper's).

    Returns:
      dict with ``joints`` (N, 6, 2): ankle A1, knee, hip, knee, ankle A2 ... i.e. P_1..P_5 and
      the opposite foot's sole centre; ``ref_foot`` and ``opp_foot`` (N, 4, 2): the corners of
      each foot's rectangle (sole edge neg, sole edge pos, top pos, top neg).
    """
    p = params or Params()
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1:] != (8,):
        raise ValueError(f"q must have shape (N, 8) or (8,), got {q.shape}; pass logged q rows")
    xi, eta, alpha = q[:, 0], q[:, 1], q[:, 2]
    l, lf, hf = p.link_length, p.foot_length, p.foot_height
    zero = np.zeros_like(xi)

    def foot(cx, cz, ang):
        pts = []
        for fx, fz in ((-lf / 2, 0.0), (lf / 2, 0.0), (lf / 2, hf), (-lf / 2, hf)):
            dx, dz = _rot(ang, zero + fx, zero + fz)
            pts.append(np.stack([cx + dx, cz + dz], axis=-1))
        return np.stack(pts, axis=1)

    ax_, az_ = _rot(alpha, zero, zero + hf)
    px, pz = xi + ax_, eta + az_
    joints = [np.stack([px, pz], -1)]
    theta = alpha.copy()
    for i in range(4):
        theta = theta + q[:, 3 + i]
        dx, dz = _rot(theta, zero, zero + l)
        px, pz = px + dx, pz + dz
        joints.append(np.stack([px, pz], -1))
    th5 = theta + q[:, 7]
    dx, dz = _rot(th5, zero, zero + hf)
    ox, oz = px + dx, pz + dz
    joints.append(np.stack([ox, oz], -1))
    return {
        "joints": np.stack(joints, axis=1),
        "ref_foot": foot(xi, eta, alpha),
        "opp_foot": foot(ox, oz, th5 + np.pi),
    }


def mode_spans(t: np.ndarray, z: np.ndarray):
    """``[(t0, t1, z), ...]`` maximal runs of constant z."""
    if len(t) == 0:
        return []
    change = np.flatnonzero(np.diff(z) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(t)]])
    dt = t[1] - t[0] if len(t) > 1 else 0.0
    return [(t[a], t[b] if b < len(t) else t[-1] + dt, int(z[a])) for a, b in zip(starts, ends)]


def bool_spans(t, flag):
    f = np.asarray(flag, bool).astype(np.int8)
    return [(a, b) for a, b, v in mode_spans(t, f) if v]


def plot_rollout(log: RolloutLog, trajectory=None, title: str = "", fall_time=None):
    """The paper-style figure; returns the matplotlib ``Figure`` (caller saves/closes it).

    Args:
      log: the rollout (arrays of :class:`RolloutLog`).
      trajectory: optional callable ``t -> (beta_d, ...)`` for the desired joint angles.
      title: figure title.
    """
    t = np.asarray(log.t)
    z = np.asarray(log.z)
    fig, axes = plt.subplots(
        3, 1, figsize=(9, 8.5), sharex=True, gridspec_kw={"height_ratios": [1.1, 1.0, 1.2]}
    )
    ax_a, ax_z, ax_b = axes
    _alpha_panel(ax_a, log, t, z, title)
    _zmp_panel(ax_z, log, t)
    _beta_panel(ax_b, log, t, trajectory)
    ft = log.fall_time if fall_time is None else fall_time
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        if log.fell and np.isfinite(ft):
            ax.axvline(ft, color="tab:red", lw=1.0)
    if log.fell and np.isfinite(ft):
        ax_a.text(ft, ax_a.get_ylim()[0], " fall", color="tab:red", fontsize=8, va="bottom")
    if len(t) > 1:
        ax_b.set_xlim(t[0], t[-1])
    fig.tight_layout()
    return fig


def _alpha_panel(ax_a, log, t, z, title):
    """Top panel: alpha (and the opposite foot's angle while it touches) over the modes."""
    spans = mode_spans(t, z)
    used = []
    for a, b, zz in spans:
        ax_a.axvspan(a, b, color=MODE_COLORS.get(zz, "#ffffff"), alpha=0.6, lw=0)
        if zz not in used:
            used.append(zz)
    qa = np.asarray(log.q)
    alpha = qa[:, 2] if len(t) else np.zeros(0)
    ax_a.plot(t, alpha, color="k", lw=1.4)
    # The opposite foot's angle to the ground, phi = alpha + sum(beta) + pi wrapped to
    # (-pi, pi] (0: sole flat on the ground), drawn while that foot touches: after a stepover
    # it is the stance foot whose tilting Fig. 4 is about.
    if len(t):
        phi = np.angle(np.exp(1j * (alpha + qa[:, 3:].sum(axis=1) + np.pi)))
        on_opp = (z >= 4) | (z == DOUBLE_SUPPORT)
        if on_opp.any():
            ax_a.plot(t, np.where(on_opp, phi, np.nan), color="0.35", lw=1.2, ls="--")
            line_handles = [
                Line2D([], [], color="k", lw=1.4, label="α, reference foot"),
                Line2D([], [], color="0.35", lw=1.2, ls="--", label="opposite foot (in contact)"),
            ]
            ax_a.add_artist(
                ax_a.legend(
                    handles=line_handles, fontsize=7, loc="lower left", frameon=True, framealpha=0.8
                )
            )
    ax_a.axhline(0.0, color="k", lw=0.5, ls=":")
    # Circled mode numbers as in Fig. 4: at the middle of every span wide enough to read.
    if len(t) > 1:
        width = t[-1] - t[0] if t[-1] > t[0] else 1.0
        ylim = ax_a.get_ylim()
        ytext = ylim[1] - 0.12 * (ylim[1] - ylim[0])
        last_x, last_z = -np.inf, None
        for a, b, zz in spans:
            mid = 0.5 * (a + b)
            # Label a span when it is wide enough and not a return to the mode just labelled
            # after a flicker of a millisecond or two.
            if b - a > 0.025 * width and mid - last_x > 0.03 * width and zz != last_z:
                label = "ds" if zz == DOUBLE_SUPPORT else str(zz)
                ax_a.text(
                    mid,
                    ytext,
                    label,
                    ha="center",
                    va="center",
                    fontsize=8,
                    bbox=dict(boxstyle="circle,pad=0.2", fc="white", ec="0.3", lw=0.6),
                )
                last_x, last_z = mid, zz
    ax_a.set_ylabel("foot angle to ground (rad)")
    handles = [
        Patch(color=MODE_COLORS.get(zz, "#fff"), alpha=0.6, label=MODE_LABELS.get(zz, str(zz)))
        for zz in sorted(used)
    ]
    if handles:
        ax_a.legend(
            handles=handles,
            title="contact mode z",
            fontsize=7,
            title_fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            frameon=False,
        )
    ax_a.set_title(title or "rollout", fontsize=11)


def _zmp_panel(ax_z, log, t):
    """Middle panel: the measured ZMP, its security bounds and the filter's activity."""
    for a, b in bool_spans(t, log.filter_active):
        ax_z.axvspan(a, b, color="0.6", alpha=0.35, lw=0)
    bounds = np.asarray(log.zmp_bounds)
    zmp = np.asarray(log.zmp)
    if len(t):
        ax_z.plot(t, bounds[:, 0], color="tab:red", lw=1.0, ls="--", label="b_* (lower bound)")
        ax_z.plot(t, bounds[:, 1], color="tab:blue", lw=1.0, ls="--", label="b^* (upper bound)")
        ax_z.plot(t, zmp, color="k", lw=1.2, label="ZMP (measured)")
    handles, labels = ax_z.get_legend_handles_labels()
    handles.append(Patch(color="0.6", alpha=0.35, label="correction active"))
    ax_z.legend(
        handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False
    )
    ax_z.set_ylabel("ZMP, world x (m)")
    if len(t) and not np.any(np.isfinite(zmp)):
        ax_z.text(
            0.5,
            0.5,
            "ZMP undefined (no stable contact)",
            transform=ax_z.transAxes,
            ha="center",
            va="center",
            color="0.4",
        )


def _beta_panel(ax_b, log, t, trajectory):
    """Bottom panel: the joint angles beta and, given a trajectory, the desired beta_d."""
    beta = np.asarray(log.q)[:, 3:] if len(t) else np.zeros((0, 5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(5):
        ax_b.plot(t, beta[:, i], color=colors[i], lw=1.2, label=f"β{i + 1}")
    if trajectory is not None and len(t):
        ts = t[:: max(1, len(t) // 400)]
        bd = np.array([trajectory(float(s))[0] for s in ts])
        for i in range(5):
            ax_b.plot(ts, bd[:, i], color=colors[i], lw=0.9, ls="--")
        ax_b.plot([], [], color="0.3", ls="--", lw=0.9, label="desired β_d")
    ax_b.set_ylabel("joint angle β (rad)")
    ax_b.set_xlabel("time t (s)")
    ax_b.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def snapshot_indices(log: RolloutLog, n: int = 8) -> np.ndarray:
    """Row indices of ``n`` poses evenly spread in time (first and last included)."""
    rows = len(log.t)
    if rows == 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, rows - 1, min(n, rows)).round().astype(int))


def plot_snapshots(
    log: RolloutLog,
    n: int = 8,
    params: Params | None = None,
    title: str = "",
    spread: float | None = None,
):
    """Pose series; returns the ``Figure``.

    Poses are drawn in their world x-z position, shifted right by ``spread`` (m) per pose so that
    they stand side by side (default: one robot width when the robot barely moves, zero when it
    travels further than that); times are written under each pose.
    """
    p = params or Params()
    idx = snapshot_indices(log, n)
    q = np.asarray(log.q)[idx] if len(idx) else np.zeros((0, 8))
    pts = pose_points(q, p) if len(idx) else None
    if spread is None:
        travel = float(np.ptp(np.asarray(log.q)[:, 0])) if len(log.t) else 0.0
        if pts is None or travel > 0.5:
            spread = 0.0
        else:  # the widest pose plus a gap, so that neighbours do not overlap
            allx = np.concatenate(
                [pts["joints"][..., 0], pts["ref_foot"][..., 0], pts["opp_foot"][..., 0]], axis=1
            )
            spread = float(np.ptp(allx, axis=1).max()) + 0.08
    fig, ax = plt.subplots(figsize=(min(2.0 + 1.6 * max(len(idx), 1), 16), 4.2))
    ax.axhline(0.0, color="0.3", lw=1.0)
    ax.fill_between([-10, 10], -0.05, 0.0, color="0.85", zorder=0)
    xs = []
    for k in range(len(idx)):
        shift = spread * k
        fade = 0.35 + 0.65 * (k + 1) / len(idx)
        j = pts["joints"][k].copy()
        j[:, 0] += shift
        ax.plot(
            j[:5, 0],
            j[:5, 1],
            "-",
            color=(0.15, 0.3, 0.7, fade),
            lw=3,
            solid_capstyle="round",
            zorder=2,
        )
        ax.plot(j[:5, 0], j[:5, 1], "o", ms=4, color=(0.1, 0.1, 0.1, fade), zorder=3)
        for key, face in (("ref_foot", "black"), ("opp_foot", "white")):
            c = pts[key][k].copy()
            c[:, 0] += shift
            ax.fill(
                c[:, 0], c[:, 1], facecolor=face, edgecolor="black", lw=1.0, alpha=fade, zorder=4
            )
        ax.text(
            pts["joints"][k][0, 0] + shift,
            -0.035,
            f"{log.t[idx[k]]:.2f} s",
            ha="center",
            va="top",
            fontsize=8,
        )
        xs.append(j[:, 0])
        xs.append(pts["ref_foot"][k][:, 0] + shift)
        xs.append(pts["opp_foot"][k][:, 0] + shift)
    if xs:
        allx = np.concatenate(xs)
        ax.set_xlim(allx.min() - 0.12, allx.max() + 0.12)
    top = float(np.nanmax(pts["joints"][:, :, 1])) if pts is not None else 0.9
    ax.set_ylim(-0.07, max(top, 0.2) + 0.06)
    ax.set_aspect("equal")
    ax.set_xlabel(
        "world x (m)" + (f", pose k drawn shifted by k × {spread:.2f} m" if spread else "")
    )
    ax.set_ylabel("world z (m)")
    ax.set_title(title or "pose series (black: reference foot, white: opposite foot)", fontsize=10)
    fig.tight_layout()
    return fig


def plot_plan(series, half_foot: float, title: str = "", mu: float | None = None):
    """Three panels over time from :func:`tiltbot_mj.motions.feasibility.leg_series`: the load
    ``f_y / (M g)``, the ZMP relative to the sole centre (mm) and the friction the sole needs
    ``|f_x| / f_y``, the reference foot blue and the opposite foot orange, solid where the leg
    stands on that foot (both in double support), with the take-off line at 0, the sole's
    edges at ``+-half_foot`` (m), the floor's friction coefficient ``mu`` (when given) and the
    legs' ends."""
    fig, (ax_l, ax_z, ax_f) = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    top = 1.5 if mu is None else max(1.5, 1.5 * mu)  # friction drawn up to this (clipped)
    colors = {"ref": "tab:blue", "opp": "tab:orange"}
    for stance, feet in series:
        for name, pc in feet.items():
            own = stance in (name, "both")
            style = dict(
                color=colors[name],
                lw=1.6 if own else 0.8,
                ls="-" if own else ":",
                alpha=1.0 if own else 0.6,
            )
            ax_l.plot(pc.t, pc.load(), **style)
            ax_z.plot(pc.t, np.clip(1e3 * pc.zmp, -400.0, 400.0), **style)
            ax_f.plot(pc.t, np.minimum(pc.friction(), top), **style)
        ax_l.axvline(pc.t[0], color="0.85", lw=0.6, zorder=0)
    ax_l.axhline(0.0, color="k", lw=0.8)
    ax_l.set_ylabel("load f_y / (M g)")
    for b in (-half_foot, half_foot):
        ax_z.axhline(1e3 * b, color="k", lw=0.8)
    ax_z.set_ylim(-400.0, 400.0)
    ax_z.set_ylabel("ZMP from sole centre (mm)")
    if mu is not None:
        ax_f.axhline(mu, color="k", lw=0.8)
        ax_f.text(ax_f.get_xlim()[0], mu, f" floor mu = {mu:g}", va="bottom", fontsize=8)
    ax_f.set_ylim(0.0, top)
    ax_f.set_ylabel("friction needed |f_x| / f_y")
    ax_f.set_xlabel("t (s)")
    handles = [
        Line2D([], [], color=colors["ref"], label="reference foot held"),
        Line2D([], [], color=colors["opp"], label="opposite foot held"),
        Line2D([], [], color="0.3", ls=":", label="not the leg's stance foot"),
    ]
    ax_l.legend(handles=handles, loc="lower left", fontsize=8)
    ax_l.set_title(title or "what the plan asks of the stance foot (exact tracking)")
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    """Save ``fig`` as PNG to ``path`` (a temporary name from ``tiltbot_mj.sim.io``) and close it."""
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)

"""The report of ``tiltbot bench``: the text table of its sections and the JSON-safe form of
its results (see :mod:`tiltbot_mj.studies.bench`)."""

from __future__ import annotations

import numpy as np


def finite(v):
    """``v`` with NaN/inf floats replaced by ``None`` (strict JSON)."""
    if isinstance(v, dict):
        return {k: finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [finite(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.generic):
        return v.item()
    return v


def goal(value, bound, kind) -> dict:
    if value is None or not np.isfinite(value):
        return {"value": None, "goal": bound, "met": None}
    met = value <= bound if kind == "max" else value >= bound
    return {
        "value": float(value),
        "goal": f"{'<=' if kind == 'max' else '>='} {bound}",
        "met": bool(met),
    }


def format_table(r: dict) -> str:
    """The results as a short human-readable report."""
    lines = [
        f"tiltbot bench ({'quick' if r['machine']['quick'] else 'full'}; "
        f"{r['machine']['cpus']} CPUs, mujoco {r['machine']['mujoco']}, "
        f"Python {r['machine']['python']})"
    ]

    def sec(name, fmt):
        s = r.get(name, {})
        if "error" in s and len(s) == 1:
            lines.append(f"  {name}: failed: {s['error']}")
            return
        if s.get("available") is False:
            lines.append(
                f"  {name}: not available" + (f" ({s['error']})" if s.get("error") else "")
            )
        else:
            lines.append(fmt(s))

    sec(
        "closed_loop",
        lambda s: (
            f"  closed loop ({s['scenario']}, correction {'on' if s['correction'] else 'off'}, "
            f"{s['physics_steps']} steps): {s['closed_us_per_step']:.1f} us/step vs bare mj_step "
            f"{s['bare_us_per_step']:.1f} us/step = {s['ratio']:.2f}x (zero-torque loop "
            f"{s['loop_us_per_step']:.1f} us/step); "
            f"{s['steps_per_s']:.0f} steps/s, {s['realtime_factor']:.1f}x real time "
            f"({s['realtime_factor_end_to_end']:.1f}x end to end)"
        ),
    )
    sec(
        "analytic",
        lambda s: (
            f"  M + N + G: analytic {s['analytic_us']:.2f} us vs MuJoCo {s['mujoco_us']:.2f} us "
            f"per call = {s['ratio']:.2f}x"
        ),
    )
    sec(
        "hybrid",
        lambda s: (
            f"  hybrid simulator: {s['simulated_s']:.2f} s simulated in {s['wall_s']:.2f} s = "
            f"{s['realtime_factor']:.2f}x real time"
            + (f" (stopped: {s['error']})" if s["error"] else "")
        ),
    )
    sec(
        "control",
        lambda s: (
            "  control step parts: "
            + ", ".join(f"{k} {v:.2f} us" for k, v in s["parts_us"].items())
            + "\n  control every N physics steps, loop cost per physics step: "
            + ", ".join(
                f"N = {k}: {v['us_per_step']:.1f} us ({v['ratio']:.2f}x bare)"
                for k, v in s["every"].items()
            )
        ),
    )
    sec(
        "engines",
        lambda s: "\n".join(
            f"  engines on {k}: {v['duration_s']:.2f} s, hybrid {v['hybrid']['realtime_factor']:.2f}x, "
            f"mujoco {v['mujoco']['realtime_factor']:.2f}x real time"
            for k, v in s.items()
        ),
    )
    sec(
        "render",
        lambda s: (
            f"  render {s['width']}x{s['height']} ({s['backend']}): {s['frame_ms']:.2f} ms/frame vs "
            f"bare Renderer {s['bare_ms']:.2f} ms = {s['ratio']:.2f}x"
            + (f"; video {s['video_ms']:.2f} ms/frame" if "video_ms" in s else "")
        ),
    )
    sec(
        "sweep",
        lambda s: (
            f"  sweep of {s['jobs']} walks: {s['elapsed_s_1']:.2f} s on 1 worker, "
            f"{s['elapsed_s_2']:.2f} s on 2 = {s['speedup']:.2f}x"
        ),
    )
    lines += _target_lines(r.get("targets", {}))
    for k, g in r["goals"].items():
        state = {True: "met", False: "NOT met", None: "not measured"}[g["met"]]
        v = "-" if g["value"] is None else f"{g['value']:.2f}"
        lines.append(f"  goal {k} {g['goal']}: {v} ({state})")
    return "\n".join(lines)


_TARGET_TEXT = {
    "hybrid_walk": lambda s: (
        f"hybrid engine over the walk {s['hybrid_s']:.2f} s vs bare mj_step replay "
        f"{s['bare_s']:.3f} s = {s['ratio']:.1f}x ({s['realtime_factor']:.1f}x real time)"
    ),
    "analyze_walk": lambda s: (
        f"analyze walk {s['analyze_s']:.1f} s vs bare walk {s['bare_s']:.3f} s = {s['ratio']:.0f}x"
    ),
    "analytic": lambda s: (
        f"M + N + G: analytic {s['analytic_us']:.2f} us vs Pinocchio crba + rnea "
        f"{s['pinocchio_us']:.2f} us = {s['ratio']:.2f}x"
    ),
    "closed_loop": lambda s: f"closed loop per physics step = {s['ratio']:.2f}x bare",
    "env_overhead": lambda s: (
        f"env.step overhead: walk task {s['tiltbot_walk']['overhead_us']:.0f} us "
        f"({s['tiltbot_walk']['physics_steps']} physics steps) vs dm_control walker "
        f"{s['walker_walk']['overhead_us']:.0f} us ({s['walker_walk']['physics_steps']}) "
        f"= {s['ratio']:.2f}x"
    ),
    "sweep": lambda s: (
        f"sweep of {s['jobs']} {'full-length ' if s['full_length'] else ''}walks: "
        f"{s['elapsed_s_1']:.2f} s on 1 worker, {s['elapsed_s_2']:.2f} s on 2 = {s['ratio']:.2f}x"
        + (
            f" (plain arithmetic on this machine: {s['machine_ratio']:.2f}x)"
            if "machine_ratio" in s
            else ""
        )
    ),
}


def _target_lines(t: dict) -> list[str]:
    """One line per row of the ``targets`` section, with its verdicts."""
    lines = ["  targets:"] if t else []
    for name, s in t.items():
        if "ratio" not in s:
            lines.append(f"    {name}: {s.get('error', 'not measured')}")
            continue
        verdict = {True: "met", False: "NOT met"}
        lines.append(
            f"    {name}: {_TARGET_TEXT[name](s)}; target {verdict[s['target']]}, "
            f"goal {verdict[s['goal']]}"
        )
    return lines

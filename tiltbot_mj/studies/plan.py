"""``tiltbot plan SCENARIO [--set KEY=VALUE] [--samples N] [--json] [--plot FILE]``: what a key-pose plan asks
of the ground, leg by leg (:mod:`tiltbot_mj.motions.feasibility`).

No simulation: for every leg of the scenario's trajectory (one cycle of a periodic one) and
each foot held flat, the least vertical load ``f_y / (M g)``, the ZMP's range relative to
the sole centre and the friction coefficient the sole needs (the largest ``|f_x| / f_y``)
under exact tracking. The line of a leg shows the foot it stands on (guessed from the plan's
kinematics, ``both`` in double support) and flags a planned take-off (load <= 0: the foot
leaves the ground whatever the contact model), a planned tilt (the ZMP beyond a sole edge: the
foot tilts unless the ZMP filter acts) or a planned slip (more friction than the scenario's
floor has, ``sim.mu`` or the model's: the sole slides). ``--json`` prints every figure of
both feet; ``--plot FILE`` draws the load, the ZMP and the friction over time (a PNG).
"""

from __future__ import annotations

import json

HELP = "what a scenario's joint plan asks of the stance foot, leg by leg (no simulation)"


def add_arguments(p) -> None:
    """Options of ``tiltbot plan``."""
    from tiltbot_mj.studies.cmdline import integer

    p.add_argument("scenario", metavar="SCENARIO", help="a scenario with key poses, e.g. stepover")
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a scenario key (as for run)"
    )
    p.add_argument(
        "--samples",
        type=integer("--samples", positive=True),
        default=41,
        metavar="N",
        help="times sampled per leg, its ends included (default 41)",
    )
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument(
        "--plot", metavar="FILE", help="also draw the load and the ZMP over time into FILE (PNG)"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --plot file")


def _flags(r: dict) -> str:
    flags = (("take-off", r["take_off"]), ("tilt", r["tilt"]), ("slip", r.get("slip", False)))
    return " ".join(w for w, on in flags if on)


def _mm(x: float) -> str:
    """A ZMP in mm; beyond a metre (a nearly unloaded foot) only its side."""
    return f"{1e3 * x:+7.1f}" if abs(x) < 1.0 else ("  <-1 m" if x < 0 else "  >+1 m")


def _line(row: dict) -> str:
    feet = ("ref", "opp") if row["stance"] == "both" else (row["stance"],)
    cells = []
    for f in feet:
        r = row[f]
        cells.append(
            f"{f}: load >= {r['min_load']:+5.2f}, ZMP {_mm(r['zmp_min'])} .. "
            f"{_mm(r['zmp_max'])} mm, mu >= {r['friction']:4.2f} {_flags(r)}".rstrip()
        )
    return f"{row['leg']:3d}  {row['t0']:7.3f} {row['t1']:7.3f}  {row['stance']:4s}  " + "; ".join(
        cells
    )


def _plot_path(args):
    """``--plot`` as a path (None without it); ValueError when it cannot be written."""
    import pathlib

    if args.plot is None:
        return None
    path = pathlib.Path(args.plot)
    if path.suffix.lower() != ".png":
        raise ValueError(f"--plot {path} must end in .png; give a PNG file name")
    if not path.parent.is_dir():
        raise ValueError(
            f"directory {path.parent} does not exist; create it or choose another --plot"
        )
    if path.exists() and not args.force:
        raise ValueError(f"{path} exists; pass --force to overwrite it or choose another --plot")
    return path


def main(args) -> int:
    """Run ``tiltbot plan``; bad input is :class:`tiltbot_mj.studies.cmdline.BadInput`."""
    from tiltbot_mj import hybrid
    from tiltbot_mj.model.mjcf import load_model
    from tiltbot_mj.motions import feasibility
    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.studies import cmdline

    try:
        sc = scn.load(args.scenario, list(args.set or []))
        if sc.trajectory.poses is None:
            raise ValueError(
                f"scenario {sc.name!r} has no key poses (a cosine trajectory); "
                "`tiltbot plan` reads [trajectory] poses and durations"
            )
        plot = _plot_path(args)
        model = rollout.prepare_model(load_model(sc.sim.model), sc)[0]
        mu = hybrid.friction_of(model)  # the scenario's floor (sim.mu) or the model's
        series = feasibility.leg_series(model, sc.trajectory_obj(), samples=args.samples)
        rows = feasibility.table_of(series, mu=mu)
    except ValueError as exc:
        raise cmdline.BadInput(str(exc)) from None
    half = series[0][1]["ref"].half_foot  # the same for every leg and foot
    if plot is not None:
        from tiltbot_mj.sim import io, plots

        with io.atomic_path(plot) as tmp:
            plots.save(
                plots.plot_plan(
                    series, half, f"{sc.name}: what the plan asks of the stance foot", mu=mu
                ),
                tmp,
            )
    if args.json:
        from tiltbot_mj.sim.io import json_safe

        out = {"scenario": sc.name, "half_foot": half, "mu": mu, "legs": rows}
        print(json.dumps(json_safe(out)))
        return cmdline.EXIT_OK
    print(
        f"{sc.name}: the stance foot's least load f_y / (M g), ZMP (from the sole centre; "
        f"edges at +-{1e3 * half:.0f} mm) and friction needed |f_x| / f_y (the floor's "
        f"mu = {mu:g}) per leg, exact tracking"
    )
    print("leg  t0 (s)  t1 (s)  foot")
    for row in rows:
        print(_line(row))
    for what in ("take_off", "tilt", "slip"):
        legs = [r["leg"] for r in rows if r["stance"] != "both" and r[r["stance"]][what]]
        if legs:
            print(f"planned {what.replace('_', '-')} in single support: legs {legs}")
    return cmdline.EXIT_OK

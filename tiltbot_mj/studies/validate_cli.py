"""``tiltbot validate``: its options, the table it prints, and with ``--out DIR`` its files
(``validate.json``, ``traces.npz`` and with ``--report`` ``report.html``); the comparison
itself is :mod:`tiltbot_mj.studies.validate`, the shadowing :mod:`tiltbot_mj.studies.shadow`."""

from __future__ import annotations

import argparse
import json
import math

from tiltbot_mj.sim.io import json_safe
from tiltbot_mj.studies import validate


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``tiltbot validate``."""
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument(
        "--case",
        action="append",
        metavar="NAME",
        help=f"run only this case (repeatable; one of {', '.join(validate.ALL_CASES)}, or "
        "any scenario by name or .toml file)",
    )
    p.add_argument("--timestep", type=float, help="MuJoCo timestep, s (> 0)")
    p.add_argument("--timeconst", type=float, help="MuJoCo contact solref time constant, s (> 0)")
    p.add_argument("--dampratio", type=float, help="MuJoCo contact solref damping ratio (> 0)")
    p.add_argument("--mu", type=float, help="floor-sole friction coefficient of both engines (> 0)")
    p.add_argument(
        "--whole-run",
        action="store_true",
        help="compare each case over its whole duration, also past MuJoCo's "
        "reproducibility horizon",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write validate.json (the results) and traces.npz (both engines' t, q, z, zmp per "
        "case) into DIR",
    )
    p.add_argument(
        "--report",
        action="store_true",
        help=f"also write DIR/report.html, both engines overlaid per case (DIR: --out, default "
        f"{validate.DEFAULT_OUT})",
    )
    p.add_argument(
        "--force", action="store_true", help="write into an existing non-empty --out directory"
    )
    from tiltbot_mj.studies import shadow

    shadow.add_arguments(p)


def out_dir(args):
    """The output directory of ``--out``/``--report`` (a ``pathlib.Path``), or None."""
    import pathlib

    if args.out is None and not args.report:
        return None
    return pathlib.Path(args.out or validate.DEFAULT_OUT)


def write_outputs(out, res: dict, report: bool) -> None:
    """``validate.json`` (the rows of :func:`validate.validate`), ``traces.npz`` (keys
    ``CASE/ENGINE/FIELD``, ``FIELD`` in ``validate.TRACE_FIELDS``) and with ``report``
    ``report.html``, each atomically, in ``out``."""
    from tiltbot_mj.sim import io

    out.mkdir(parents=True, exist_ok=True)
    io.write_json(out / "validate.json", {"scenarios": res["scenarios"]})
    flat = {
        f"{case}/{engine}/{k}": v
        for case, engines in res["traces"].items()
        for engine, arrays in engines.items()
        for k, v in arrays.items()
    }
    io.write_npz(out / "traces.npz", flat)
    if report:
        from tiltbot_mj.studies import report as page

        page.write_report(out, force=True)


def _fmt(v, scale=1.0, spec=".2e", unit=""):
    return "-" if v is None or not math.isfinite(v) else f"{v * scale:{spec}}{unit}"


def run(args) -> int:
    """Run ``tiltbot validate`` with parsed ``args``; returns the exit status (0).

    Raises:
      ValueError: bad input (before anything is simulated).
    """
    from tiltbot_mj.studies.cmdline import note

    names = list(validate.ALL_CASES) if args.case is None else list(args.case)
    validate.check_inputs(
        names, args.timestep, args.timeconst, mu=args.mu, dampratio=args.dampratio
    )
    if getattr(args, "shadow", False):
        from tiltbot_mj.studies import shadow

        return shadow.run(args, names)
    out = out_dir(args)
    res = validate.validate(
        names=names,
        timestep=args.timestep,
        timeconst=args.timeconst,
        mu=args.mu,
        dampratio=args.dampratio,
        use_horizon=not args.whole_run,
        traces=out is not None,
    )
    if out is not None:
        write_outputs(out, res, args.report)
        res = {"scenarios": res["scenarios"]}
    if args.json:
        print(json.dumps(json_safe(res), indent=1))
        return 0
    for r in res["scenarios"]:
        ok = (
            "agrees"
            if r["agrees"] and not r["hybrid_error"]
            else "DIFFERS"
            if r["same_modes"]
            else "MODES DIFFER"
        )
        print(
            f"{r['name']:10s} {ok:12s} mujoco {r['modes_mujoco']} hybrid {r['modes_hybrid']} "
            f"gap {_fmt(r['max_transition_gap_s'], 1e3, '.2f', ' ms')}  alpha rms "
            f"{_fmt(r['alpha_rms'])} rad  q rms {_fmt(r['q_rms'])}  zmp rms "
            f"{_fmt(r['zmp_rms'], 1e3, '.2f', ' mm')}  E {r['energy_mujoco_final']:.4f} / "
            f"{r['energy_hybrid_final']:.4f} J"
            + (f"  hybrid stopped: {r['hybrid_error']}" if r["hybrid_error"] else "")
        )
        if r["window_s"] < r["duration_s"]:
            print(
                f"{'':10s} compared over {r['window_s']:.3f} s of {r['duration_s']:.3f} s: "
                f"from there MuJoCo with its {r['horizon_variant']} disagrees with itself"
            )
    if out is not None:
        note(f"results in {out}" + (f"; open {out / 'report.html'}" if args.report else ""), False)
    return 0


SHADOW_ONLY = (
    "lead", "plot", "baseline", "baseline_start", "variants", "seed", "family", "percent",
)  # fmt: skip
HELP = "compare the hybrid simulator with MuJoCo on the validation cases"


def main(args) -> int:
    """``tiltbot validate``: check the input, then :func:`run`."""
    from tiltbot_mj.studies import cmdline

    try:
        names = list(validate.ALL_CASES) if args.case is None else list(args.case)
        validate.check_inputs(
            names, args.timestep, args.timeconst, mu=args.mu, dampratio=args.dampratio
        )
        if args.shadow:
            from tiltbot_mj.studies import shadow

            shadow.check_args(args, names)
        elif any(getattr(args, k) is not None for k in SHADOW_ONLY):
            raise ValueError(
                f"{', '.join('--' + k.replace('_', '-') for k in SHADOW_ONLY)} belong to "
                "--shadow; add --shadow or drop them"
            )
        out = out_dir(args)
        if out is not None:
            if args.shadow:
                raise ValueError(
                    "--out and --report do not apply to --shadow; use --plot DIR for its plots"
                )
            from tiltbot_mj.sim import io

            io.check_writable_dir(out, args.force)
    except ValueError as exc:
        raise cmdline.BadInput(str(exc)) from None
    return run(args)

"""Agreement of the hybrid simulator with MuJoCo against MuJoCo's timestep and contact solref.

Prints a Markdown table: for each validation case and each (timestep, solref time constant),
whether the mode sequences agree, the largest transition gap, and the RMS of alpha, q and the
ZMP. Run: ``python research/agreement_table.py [--case NAME ...]`` (all cases of
``validate.ALL_CASES`` by default, the contact-transition cases and the stepover and walk
motions: a few minutes; the motions take most of it).

A solref time constant below two timesteps is not stable in MuJoCo; such pairs are skipped.
Each case is compared up to MuJoCo's reproducibility horizon at that setting
(``validate.horizon``: the motions part there); ``--whole`` compares the whole scenarios
instead (``research/stepover_divergence.py`` shows why the stepover's engines part).
"""

import argparse
import sys
import time

import numpy as np

import tiltbot_mj
from tiltbot_mj.studies import validate

TIMESTEPS = (0.0005, 0.001, 0.002)
TIMECONSTS = (0.002, 0.004, 0.008)


def _differ(r, n=12):
    """'no: MuJoCo [...] / hybrid [...]', long sequences cut after n modes."""

    def cut(seq):
        return str(seq[:n])[:-1] + (", ...]" if len(seq) > n else "]")

    return f"no: MuJoCo {cut(r['modes_mujoco'])} / hybrid {cut(r['modes_hybrid'])}" + (
        f" (hybrid stopped: {r['hybrid_error'][:60]})" if r["hybrid_error"] else ""
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--case", action="append", choices=validate.ALL_CASES, help="only this case (repeatable)"
    )
    ap.add_argument(
        "--whole",
        action="store_true",
        help="compare whole scenarios, also past MuJoCo's reproducibility horizon",
    )
    args = ap.parse_args(argv)
    names = args.case or list(validate.ALL_CASES)
    model = tiltbot_mj.load_model()
    am, dyn = validate.dynamics_model(model)
    w0 = time.perf_counter()
    rows = []
    for ts in TIMESTEPS:
        for tc in TIMECONSTS:
            if tc < 2 * ts - 1e-12:
                continue
            res = validate.validate(
                model,
                names,
                timestep=ts,
                timeconst=tc,
                am=am,  # the controller every validate.control_step: 1 ms, 2 ms at a 2 ms step
                use_horizon=not args.whole,
            )
            for r in res["scenarios"]:
                rows.append((r["name"], ts, tc, r))
    windows = (
        "whole runs"
        if args.whole
        else "each compared up to MuJoCo's reproducibility horizon at that setting"
    )
    print(
        f"Hybrid ({dyn} dynamics) vs MuJoCo; control step 1 ms (2 ms for timestep 2 ms); "
        f"{windows}.\n"
    )
    print(
        "| case | timestep ms | timeconst ms | compared s | modes agree | max gap ms "
        "| alpha RMS rad | q RMS | ZMP RMS mm | E final MuJoCo / hybrid J |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, ts, tc, r in sorted(rows, key=lambda x: (validate.ALL_CASES.index(x[0]), x[1], x[2])):
        gap = r["max_transition_gap_s"]
        zr = r["zmp_rms"]
        print(
            f"| {name} | {ts * 1e3:g} | {tc * 1e3:g} | {r['window_s']:.3f} | "
            f"{'yes' if r['same_modes'] else _differ(r)} | "
            f"{'-' if not np.isfinite(gap) else f'{gap * 1e3:.1f}'} | {r['alpha_rms']:.1e} | "
            f"{r['q_rms']:.1e} | {'-' if not np.isfinite(zr) else f'{zr * 1e3:.2f}'} | "
            f"{r['energy_mujoco_final']:.4f} / {r['energy_hybrid_final']:.4f} |"
        )
    print(f"\n({time.perf_counter() - w0:.0f} s)", file=sys.stderr)


if __name__ == "__main__":
    main()

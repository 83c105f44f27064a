"""How well MuJoCo predicts itself: shadowing with MuJoCo at other contact settings in place of the
rigid model, the yardstick for the rigid model's shadowing rates (docs/validation.md).

    python research/shadow_mujoco_self.py [--case NAME ...] [--json] [--timeconst S --dampratio R --mu M]
    python research/shadow_mujoco_self.py --misses [--case NAME ...]
    python research/shadow_mujoco_self.py --family N [--seed S] [--case NAME ...]
    python research/shadow_mujoco_self.py --solimp D0,D1 [--case NAME ...]

The table of docs/validation.md: per motion case, the rates of
:func:`tiltbot_mj.studies.shadow_self.rates` (``tiltbot validate --shadow --baseline S`` gives
one of its columns) for MuJoCo restarted at the reference's own settings (``same``: only the
restart, a fresh ``MjData`` and controller), with the contact time constant halved and doubled
(2 and 8 ms against the default 4 ms) and with half the timestep (0.5 ms); ``same, rigid
start``: MuJoCo at its own settings restarted from the rigid model's restart states instead
(MuJoCo's rows projected onto the contact constraints, the first rows of the shadowing's hybrid
runs: the edges on the floor, none of the soft contact's penetration); ``rigid``: the rigid
model's own shares. About 80 s for the four motion cases on two cores. ``--timeconst``,
``--dampratio``, ``--mu``: the reference run at another contact setting (the variants' time
constants and step are then set on top of it).

``--misses``: the rigid model's misses (``tiltbot validate --shadow``) beside MuJoCo's at time
constants of 2 and 8 ms and at its own settings from the rigid model's start: per case and
predictor, the misses of both by the rigid model's cause, those of the rigid model only, and
those of MuJoCo only by ``(z_from, z_to)``.

``--family N [--seed S]``: the rigid model's and MuJoCo's (from the rigid model's start)
shares pooled over N design variants (+-2 %, ``tiltbot validate --shadow --variants N --family
design``) of each corrected case, with their 95 % intervals (``shadow_family.pooled_interval``).
About 30 s a walk variant, 3 s a stepover variant.

``--solimp D0,D1``: ``tiltbot validate --shadow`` of the cases with every geom's ``solimp``
impedance set to ``D0`` (at the surface) and ``D1`` (from its width on); the model has 0.95, 0.99.
"""

import argparse
import collections
import copy
import json

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.model.mjcf import set_contact
from tiltbot_mj.studies import shadow, shadow_self, validate

VARIANTS = {
    "same": {},
    "timeconst 2 ms": {"timeconst": 0.002},
    "timeconst 8 ms": {"timeconst": 0.008},
    "timestep 0.5 ms": {"timestep": 0.0005},
}


def misses(base, names) -> None:
    """Print the ``--misses`` table (module docstring)."""
    res = shadow.shadow(base, names)
    for sc, r in zip(shadow.cases(names), res["scenarios"]):
        mj = r["_runs"][0]
        case = shadow.load_case(base, sc)
        segs = validate.segments(np.asarray(mj["t"]), np.asarray(mj["z"]), edge_z=mj["edge_z"])
        starts = shadow_self.rigid_starts(r["_runs"][1])
        predictors = [
            ("at 2 ms", set_contact(base, timeconst=0.002), None),
            ("at 8 ms", set_contact(base, timeconst=0.008), None),
            ("at its own settings from the rigid model's start", base, starts),
        ]
        for label, model, start in predictors:
            both, rigid, own = collections.Counter(), collections.Counter(), collections.Counter()
            for i, rec in enumerate(r["transitions"], start=1):
                s_i = None if start is None else start[i - 1]
                pred = shadow_self.predict(model, case, mj, segs, i, start=s_i)
                hit = pred is not None and pred[1] == segs[i][1]
                hit = hit and abs(pred[0] - segs[i][0]) * 1e3 <= shadow.HIT_MS[1]
                cause = rec["cause"].split(":")[0]
                if not rec["hit_5ms"]:
                    (rigid if hit else both)[cause] += 1
                elif not hit:
                    own[f"{rec['z_from']} -> {rec['z_to']}"] += 1
            print(
                f"{r['case']}, MuJoCo {label}: missed by both {dict(both)}; by the "
                f"rigid model only {dict(rigid)}; by MuJoCo only {dict(own)}"
            )


def family(base, names, count: int, seed: int) -> None:
    """Print the ``--family`` lines (module docstring): the rigid model's and MuJoCo's (from
    the rigid model's start) pooled shares over ``count`` design variants of each case."""
    from tiltbot_mj.sim import scenario
    from tiltbot_mj.studies import robustness, shadow_family

    fam = robustness.family("design", 2.0)
    for sc in shadow.cases(names):
        if sc.correction is False:
            continue
        draws = shadow_family.variants(fam, count, seed, scenario.load(sc.name).sim.duration)
        n, k = [], {"rigid": {2: [], 5: []}, "mujoco": {2: [], 5: []}}
        for values, assignments in draws:
            m, case = shadow_family.variant_case(base, sc, values, assignments)
            r = shadow.shadow_case(m, case, control_dt=validate.control_step(m))
            mj, runs = r["_runs"]
            y = shadow_self.rates(m, case, mj, starts=shadow_self.rigid_starts(runs))
            n.append(len(r["transitions"]))
            for tol in shadow.HIT_MS:
                k["rigid"][tol].append(round(r[f"predicted_{tol:g}ms"] * n[-1]))
                k["mujoco"][tol].append(round(y[f"predicted_{tol:g}ms"] * n[-1]))
        cells = []
        for who, label in (("rigid", "rigid model"), ("mujoco", "MuJoCo from the rigid start")):
            for tol in (5, 2):
                lo, hi = shadow_family.pooled_interval(k[who][tol], n)
                p = sum(k[who][tol]) / sum(n)
                cells.append(f"{label} {tol} ms {100 * p:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]")
        print(
            f"{sc.label}, {count} design variants (seed {seed}), {sum(n)} transitions: "
            + "; ".join(cells),
            flush=True,
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, metavar="NAME")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--misses", action="store_true")
    ap.add_argument("--solimp", default=None, metavar="D0,D1")
    ap.add_argument("--family", type=int, default=None, metavar="N")
    ap.add_argument("--seed", type=int, default=1)
    for flag in ("--timeconst", "--dampratio", "--mu"):  # the reference run's contact setting
        ap.add_argument(flag, type=float, default=None)
    a = ap.parse_args(argv)
    setting = dict(timeconst=a.timeconst, dampratio=a.dampratio, mu=a.mu)
    if any(v is not None and not (np.isfinite(v) and v > 0) for v in setting.values()):
        ap.error("--timeconst, --dampratio and --mu must be positive numbers")
    base = set_contact(load_model(), **setting)
    if a.solimp is not None:
        m = copy.deepcopy(base)
        m.geom_solimp[:, 0], m.geom_solimp[:, 1] = map(float, a.solimp.split(","))
        for r in shadow.shadow(m, a.case or list(validate.MOTION_CASES))["scenarios"]:
            print(
                f"{r['case']}: {len(r['transitions'])} transitions, "
                f"{100 * r['predicted_5ms']:.0f} % within 5 ms, "
                f"{100 * r['predicted_2ms']:.0f} % within 2 ms; misses {r['causes']}"
            )
        return
    if a.misses:
        misses(base, a.case or list(validate.MOTION_CASES))
        return
    if a.family is not None:
        if a.family < 1:
            ap.error("--family must be a positive number of variants, e.g. --family 20")
        family(base, a.case or list(validate.MOTION_CASES), a.family, a.seed)
        return
    for sc in shadow.cases(a.case or list(validate.MOTION_CASES)):
        case = shadow.load_case(base, sc)
        rigid = shadow.shadow_case(base, case)
        mj, runs = rigid["_runs"]
        row = {"case": case.name}
        for name, kw in VARIANTS.items():
            r = shadow_self.rates(set_contact(base, **kw), case, mj)
            row[name] = {k: round(r[k], 3) for k in ("predicted_5ms", "predicted_2ms")}
        # MuJoCo at its own settings from the rigid model's restart states (its rows projected
        # onto the contact constraints: no penetration), and the rigid model itself
        r = shadow_self.rates(base, case, mj, starts=shadow_self.rigid_starts(runs))
        row["same, rigid start"] = {k: round(r[k], 3) for k in ("predicted_5ms", "predicted_2ms")}
        row["rigid"] = {k: round(rigid[k], 3) for k in ("predicted_5ms", "predicted_2ms")}
        if a.json:
            print(json.dumps(row), flush=True)
            continue
        cells = ", ".join(
            f"{k} {100 * v['predicted_5ms']:.0f} / {100 * v['predicted_2ms']:.0f} %"
            for k, v in row.items()
            if isinstance(v, dict)
        )
        print(f"{row['case']}: within 5 / 2 ms: {cells}")


if __name__ == "__main__":
    main()

"""The rigid model's shadowing of MuJoCo at other contact settings, and the soft-gain drop's
whole run: what the misses of docs/validation.md depend on.

    python research/shadow_contact_settings.py [--case NAME ...] [--setting TEXT ...]
        [--horizon] [--family N] [--json]

For each contact setting of :data:`SETTINGS` (friction coefficient, solref damping ratio, time
constant and timestep, solimp, impratio, noslip iterations; both engines read the friction,
only MuJoCo the rest; ``--setting`` keeps the settings whose label contains the text):

- ``tiltbot validate --shadow`` of the corrected motions (default: stepover and walk; the
  hybrid engine restarted from MuJoCo's run at that setting): transitions, MuJoCo's run time
  and whether it fell, the shares within 5 and 2 ms, the misses by cause;
- ``tiltbot validate --case drop_edge_soft --whole-run``: whether the two engines go through
  the same modes and the largest gap between their transitions;
- with ``--horizon``: ``tiltbot validate`` of the motions (the horizon comparison at that
  setting: whether it agrees, the largest gap, the horizon);
- with ``--family N``: ``tiltbot validate --shadow --variants N --family design --seed 1`` of
  the corrected motions, the pooled shares with their 95 % intervals.

One line per setting (``--json``: one object). About 10 minutes on one core for every setting;
``--horizon`` adds about 8 s a setting, ``--family 20`` about 5 minutes.
"""

import argparse
import json

from tiltbot_mj import load_model
from tiltbot_mj.model.mjcf import set_contact
from tiltbot_mj.studies import shadow, shadow_family, validate

SETTINGS = {
    "defaults (mu 1, dampratio 2, 4 ms, 1 ms step)": {},
    "mu 1.5": {"mu": 1.5},
    "mu 2": {"mu": 2.0},
    "mu 3": {"mu": 3.0},
    "mu 5": {"mu": 5.0},
    "mu 10": {"mu": 10.0},
    "dampratio 1": {"dampratio": 1.0},
    "timeconst 2 ms": {"timeconst": 0.002},
    "timeconst 1 ms, 0.5 ms step": {"timeconst": 0.001, "timestep": 0.0005},
    "timeconst 0.5 ms, 0.25 ms step": {"timeconst": 0.0005, "timestep": 0.00025},
    "mu 10, timeconst 2 ms": {"mu": 10.0, "timeconst": 0.002},
    "dampratio 1.5": {"dampratio": 1.5},
    "dampratio 3": {"dampratio": 3.0},
    "dampratio 4": {"dampratio": 4.0},
    "dampratio 6": {"dampratio": 6.0},
    "timeconst 3 ms": {"timeconst": 0.003},
    "solimp 0.99 0.999": {"solimp": (0.99, 0.999)},
    "impratio 1": {"impratio": 1.0},
    "noslip 10": {"noslip": 10},
    # the stiffness of the defaults (solref's k grows as 1 / (timeconst * dampratio)^2), twice
    # their damping (b as 1 / timeconst)
    "timeconst 2 ms, dampratio 4": {"timeconst": 0.002, "dampratio": 4.0},
    "timeconst 2 ms, dampratio 4, mu 1.5": {"timeconst": 0.002, "dampratio": 4.0, "mu": 1.5},
    "timeconst 2 ms, dampratio 4, mu 2": {"timeconst": 0.002, "dampratio": 4.0, "mu": 2.0},
    "timeconst 2.5 ms, dampratio 3, mu 2": {"timeconst": 0.0025, "dampratio": 3.0, "mu": 2.0},
    "timeconst 3 ms, dampratio 3, mu 2": {"timeconst": 0.003, "dampratio": 3.0, "mu": 2.0},
}


def contact_model(base, solimp=None, impratio=None, noslip=None, **kw):
    """``base`` at a setting of :data:`SETTINGS`: ``set_contact``'s keys, and ``solimp`` (its
    first values for every geom), ``impratio``, ``noslip`` (``opt.noslip_iterations``)."""
    m = set_contact(base, **kw)
    if solimp is not None:
        m.geom_solimp[:, : len(solimp)] = solimp
    if impratio is not None:
        m.opt.impratio = impratio
    if noslip is not None:
        m.opt.noslip_iterations = noslip
    return m


def measure(model, names, horizon=False, family=0) -> dict:
    """Shadowing of the corrected ``names`` and the soft-gain drop's whole run in ``model``;
    the horizon comparison of ``names`` and the shadowing of ``family`` design variants of
    each when asked."""
    row = {}
    cases = [shadow.ShadowCase(n, True) for n in names]
    for r in shadow.shadow(model, cases)["scenarios"]:
        row[r["case"]] = dict(
            transitions=len(r["transitions"]),
            duration=round(r["duration"], 3),
            fell_mujoco=r["fell_mujoco"],
            predicted_5ms=round(r["predicted_5ms"], 4),
            predicted_2ms=round(r["predicted_2ms"], 4),
            causes=r["causes"],
        )
    v = validate.validate(model, ["drop_edge_soft"], use_horizon=False)["scenarios"][0]
    row["drop_edge_soft"] = dict(
        same_modes=v["same_modes"],
        modes_mujoco=v["modes_mujoco"],
        max_gap_ms=round(1e3 * v["max_transition_gap_s"], 2),
    )
    if horizon:
        for v in validate.validate(model, names)["scenarios"]:
            row[v["name"]].update(
                horizon_agrees=v["agrees"],
                horizon_gap_ms=round(1e3 * v["max_transition_gap_s"], 2),
                horizon_s=round(v["window_s"], 3),
            )
    if family:
        res = shadow_family.shadow_family(cases, family, 1, family="design", model=model)
        for r in res["scenarios"]:
            row[r["case"]]["family"] = {
                f"predicted_{t}ms{ci}": [round(x, 4) for x in r[f"predicted_{t}ms{ci}"]]
                if ci
                else round(r[f"predicted_{t}ms"], 4)
                for t in (5, 2)
                for ci in ("", "_ci95")
            }
    return row


def cell(name: str, r: dict) -> str:
    """One case's part of a setting's line."""
    out = (
        f"{name} {100 * r['predicted_5ms']:.0f} / {100 * r['predicted_2ms']:.0f} % of "
        f"{r['transitions']} over {r['duration']} s"
        + (" (falls)" if r["fell_mujoco"] else "")
        + f" {r['causes']}"
    )
    if "horizon_agrees" in r:
        verdict = "agrees" if r["horizon_agrees"] else "DIFFERS"
        out += f", horizon {verdict} over {r['horizon_s']} s ({r['horizon_gap_ms']} ms)"
    if "family" in r:
        f = r["family"]
        out += ", design family " + " / ".join(
            f"{100 * f[f'predicted_{t}ms']:.0f} % [{100 * f[f'predicted_{t}ms_ci95'][0]:.0f}, "
            f"{100 * f[f'predicted_{t}ms_ci95'][1]:.0f}]"
            for t in (5, 2)
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, metavar="NAME")
    ap.add_argument("--setting", action="append", default=None, metavar="TEXT")
    ap.add_argument("--horizon", action="store_true", help="also the horizon comparison")
    ap.add_argument("--family", type=int, default=0, metavar="N", help="also N design variants")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    names = a.case or list(validate.MOTION_CASES)
    validate.check_inputs(names)
    chosen = {k: v for k, v in SETTINGS.items() if not a.setting or any(t in k for t in a.setting)}
    if not chosen or a.family < 0:
        ap.error(f"no setting matches {a.setting}" if not chosen else "--family must be >= 0")
    base = load_model()
    for label, kw in chosen.items():
        row = measure(contact_model(base, **kw), names, a.horizon, a.family)
        if a.json:
            print(json.dumps(dict(setting=label, **row)), flush=True)
            continue
        cells = [cell(n, r) for n, r in row.items() if n != "drop_edge_soft"]
        d = row["drop_edge_soft"]
        drop = f"drop_edge_soft {'same modes' if d['same_modes'] else 'modes differ'}, {d['max_gap_ms']} ms"
        print(f"{label}: {'; '.join(cells)}; {drop}", flush=True)


if __name__ == "__main__":
    main()

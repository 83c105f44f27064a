"""The rigid model's shadowing of MuJoCo at other contact settings, and the soft-gain drop's
whole run: what the misses of docs/validation.md depend on.

    python research/shadow_contact_settings.py [--case NAME ...] [--json]

For each contact setting of :data:`SETTINGS` (friction coefficient, solref damping ratio, time
constant and timestep; both engines read the friction, only MuJoCo the rest):

- ``tiltbot validate --shadow`` of the corrected motions (default: stepover and walk; the
  hybrid engine restarted from MuJoCo's run at that setting): transitions, MuJoCo's run time
  and whether it fell, the shares within 5 and 2 ms, the misses by cause;
- ``tiltbot validate --case drop_edge_soft --whole-run``: whether the two engines go through
  the same modes and the largest gap between their transitions.

One line per setting (``--json``: one object). About 10 minutes on one core.
"""

import argparse
import json

from tiltbot_mj import load_model
from tiltbot_mj.model.mjcf import set_contact
from tiltbot_mj.studies import shadow, validate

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
}


def measure(model, names) -> dict:
    """Shadowing of the corrected ``names`` and the soft-gain drop's whole run in ``model``."""
    row = {}
    cases = [shadow.ShadowCase(n, True) for n in names]
    for r in shadow.shadow(model, cases)["scenarios"]:
        row[r["case"]] = dict(
            transitions=len(r["transitions"]),
            duration=round(r["duration"], 3),
            fell_mujoco=r["fell_mujoco"],
            predicted_5ms=round(r["predicted_5ms"], 3),
            predicted_2ms=round(r["predicted_2ms"], 3),
            causes=r["causes"],
        )
    v = validate.validate(model, ["drop_edge_soft"], use_horizon=False)["scenarios"][0]
    row["drop_edge_soft"] = dict(
        same_modes=v["same_modes"],
        modes_mujoco=v["modes_mujoco"],
        max_gap_ms=round(1e3 * v["max_transition_gap_s"], 2),
    )
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, metavar="NAME")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    names = a.case or list(validate.MOTION_CASES)
    validate.check_inputs(names)
    base = load_model()
    for label, kw in SETTINGS.items():
        row = measure(set_contact(base, **kw), names)
        if a.json:
            print(json.dumps(dict(setting=label, **row)), flush=True)
            continue
        cells = [
            f"{n} {100 * r['predicted_5ms']:.0f} / {100 * r['predicted_2ms']:.0f} % of "
            f"{r['transitions']} over {r['duration']} s"
            + (" (falls)" if r["fell_mujoco"] else "")
            + f" {r['causes']}"
            for n, r in row.items()
            if n != "drop_edge_soft"
        ]
        d = row["drop_edge_soft"]
        drop = f"drop_edge_soft {'same modes' if d['same_modes'] else 'modes differ'}, {d['max_gap_ms']} ms"
        print(f"{label}: {'; '.join(cells)}; {drop}", flush=True)


if __name__ == "__main__":
    main()

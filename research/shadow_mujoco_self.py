"""How well MuJoCo predicts itself: shadowing with MuJoCo at other contact settings in place of the
rigid model, the yardstick for the rigid model's shadowing rates (docs/validation.md).

    python research/shadow_mujoco_self.py [--case NAME ...] [--json]

The table of docs/validation.md: per motion case, the rates of
:func:`tiltbot_mj.studies.shadow_self.rates` (``tiltbot validate --shadow --baseline S`` gives
one of its columns) for MuJoCo restarted at the reference's own settings (``same``: only the
restart, a fresh ``MjData`` and controller), with the contact time constant halved and doubled
(2 and 8 ms against the default 4 ms) and with half the timestep (0.5 ms). About 50 s for the
four motion cases on two cores.
"""

import argparse
import json

from tiltbot_mj import load_model
from tiltbot_mj.model.mjcf import set_contact
from tiltbot_mj.studies import shadow, shadow_self, validate

VARIANTS = {
    "same": {},
    "timeconst 2 ms": {"timeconst": 0.002},
    "timeconst 8 ms": {"timeconst": 0.008},
    "timestep 0.5 ms": {"timestep": 0.0005},
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, metavar="NAME")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    base = load_model()
    for sc in shadow.cases(a.case or list(validate.MOTION_CASES)):
        case = shadow.load_case(base, sc)
        mj = validate.run_mujoco(base, case)
        row = {"case": case.name}
        for name, kw in VARIANTS.items():
            r = shadow_self.rates(set_contact(base, **kw), case, mj)
            row[name] = {k: round(r[k], 3) for k in ("predicted_5ms", "predicted_2ms")}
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

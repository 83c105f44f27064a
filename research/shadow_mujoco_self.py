"""How well MuJoCo predicts itself: shadowing with MuJoCo at other contact settings in place of the
rigid model, the yardstick for the rigid model's shadowing rates.

    python research/shadow_mujoco_self.py [--case NAME ...] [--json]

``tiltbot validate --shadow`` restarts the hybrid engine from MuJoCo's state before each of
MuJoCo's (filtered) transitions and asks whether it predicts the same next mode within 2 and 5
ms. Here the predictor is MuJoCo itself, restarted from the same rows with the same rules
(:func:`tiltbot_mj.studies.shadow.restart_row`, ``prediction``, the filtered sequences with
``against=``, each restarted run filtered behind the reference's rows before its restart): at
the reference's own settings (``same``: only the restart, a fresh ``MjData`` without the
solver's warm start), with the contact time constant halved and doubled (2 and 8 ms against the
default 4 ms) and with half the timestep (0.5 ms). A rate that MuJoCo does not reach against
itself when only its contact's stiffness changes is a bound on what a rigid model can be asked.
About 50 s for the four motion cases on two cores.
"""

import argparse
import json

import mujoco
import numpy as np

from tiltbot_mj import hybrid, load_model
from tiltbot_mj.model.mjcf import set_contact
from tiltbot_mj.sim import rollout
from tiltbot_mj.studies import shadow, validate

VARIANTS = {
    "same": {},
    "timeconst 2 ms": {"timeconst": 0.002},
    "timeconst 8 ms": {"timeconst": 0.008},
    "timestep 0.5 ms": {"timestep": 0.0005},
}


def predict(model, case, mj, segs, i, lead=shadow.LEAD_S, control_dt=0.001):
    """MuJoCo (``model``) restarted before transition ``i`` of the reference run ``mj``:
    ``(t, z)`` of its predicted transition or None (:func:`shadow.prediction`)."""
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    t_i, z_from = segs[i][0], segs[i - 1][1]
    k0 = shadow.restart_row(t, z, segs, i, lead)
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = mj["q"][k0], mj["qd"][k0]
    torque = case.make_torque()
    if hasattr(torque, "held_foot"):
        torque.held_foot = shadow._held_foot(z[: k0 + 1])
    ctrl = torque if hasattr(torque, "step") else validate._TorqueLaw(torque)
    t_end = t_i + shadow.WINDOW_S + validate.DOUBLE_SUPPORT_S + control_dt
    n = max(2, int(round((t_end - t[k0]) / control_dt)) + 1)
    sites = [model.site(e).id for e in hybrid.EDGE_NAMES]
    run = rollout.closed_loop(
        model,
        d,
        ctrl,
        t[k0] + np.arange(n) * control_dt,
        nstep=max(1, int(round(control_dt / model.opt.timestep))),
        probes={"edge_z": ((4,), lambda d: d.site_xpos[sites, 2])},
    )
    log = run.log
    # filtered with the reference's rows before the restart in front, so that a mode the restart
    # starts inside (a double support shorter than DOUBLE_SUPPORT_S from the restart on) is read
    # as it is in the reference; identical physics then gives the reference's own sequence
    t_c = np.concatenate([t[:k0], log.t])
    z_c = np.concatenate([z[:k0], log.z.astype(int)])
    e_c = np.concatenate([np.asarray(mj["edge_z"])[:k0], run.probes["edge_z"]])
    segs_c = validate.segments(t_c, z_c, edge_z=e_c, against=segs)
    j = max(k for k, sg in enumerate(segs_c) if sg[0] <= t[k0] + 1e-9)
    segs_p = [(float(t[k0]), segs_c[j][1]), *segs_c[j + 1 :]]
    return shadow.prediction(segs_p, z_from, t_i)


def self_shadow(base, case) -> dict:
    """Rates within 2 and 5 ms of each predictor of :data:`VARIANTS` for ``case``."""
    mj = validate.run_mujoco(base, case)
    segs = validate.segments(np.asarray(mj["t"]), np.asarray(mj["z"]), edge_z=mj["edge_z"])
    out = {"case": case.name, "transitions": len(segs) - 1}
    for name, kw in VARIANTS.items():
        model = set_contact(base, **kw) if kw else base
        hits = {2.0: 0, 5.0: 0}
        for i in range(1, len(segs)):
            pred = predict(model, case, mj, segs, i)
            for tol in hits:
                ok = pred is not None and pred[1] == segs[i][1]
                hits[tol] += ok and abs(pred[0] - segs[i][0]) * 1e3 <= tol
        n = max(len(segs) - 1, 1)
        out[name] = {f"predicted_{tol:g}ms": round(k / n, 3) for tol, k in hits.items()}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, metavar="NAME")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    base = load_model()
    for sc in shadow.cases(a.case or list(validate.MOTION_CASES)):
        row = self_shadow(base, shadow.load_case(base, sc))
        if a.json:
            print(json.dumps(row), flush=True)
            continue
        cells = ", ".join(
            f"{k} {100 * v['predicted_5ms']:.0f} / {100 * v['predicted_2ms']:.0f} %"
            for k, v in row.items()
            if isinstance(v, dict)
        )
        print(f"{row['case']}: {row['transitions']} transitions; within 5 / 2 ms: {cells}")


if __name__ == "__main__":
    main()

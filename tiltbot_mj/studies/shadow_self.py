"""MuJoCo shadowing itself: the yardstick of the rigid model's shadowing rates
(``tiltbot validate --shadow --baseline S``).

:mod:`tiltbot_mj.studies.shadow` restarts the hybrid engine from MuJoCo's rows before each of
MuJoCo's filtered transitions and asks whether it predicts the same next mode within 2 and 5 ms.
Here the predictor is MuJoCo itself at another contact setting (its ``solref`` time constant
``S``), restarted from the same rows by the same rules (:func:`shadow.restart_row`, a fresh
torque law told the held foot, :func:`shadow.prediction`, the filtered sequence with
``against=`` the reference's). The rate MuJoCo reaches against itself when only its contact's
stiffness changes says how much of a miss is the contact model's own spread rather than the
rigid model's error.

Each restarted run is filtered behind the reference's rows before its restart (module
docstring of :mod:`tiltbot_mj.studies.validate`: flicker and a touchdown's short double support
are read from a run's history), so that a mode the restart starts inside is read as it is in
the reference: restarted at the reference's own settings, identical physics gives the
reference's own sequence.

Assumption: the restart state is MuJoCo's ``(qpos, qvel)``; the solver's warm start and the
controller's internal state start fresh, as for the hybrid engine's restarts. ``starts`` gives
other restart states instead, e.g. the rigid model's: MuJoCo's rows projected onto the mode's
contact constraints (its edges on the floor, no velocity into it; a restarted hybrid run's
first row), which keep none of the soft contact's penetration.
"""

from __future__ import annotations

import numpy as np

from tiltbot_mj.studies import shadow, validate


def rigid_starts(runs) -> list:
    """The rigid model's restart states ``[(q, qd)]`` ((8,), (8,)) of a shadowing's restarted
    hybrid runs (``shadow.shadow_case(...)["_runs"][1]``): their first rows, MuJoCo's rows
    projected onto the contact constraints; the ``starts`` of :func:`rates`."""
    return [(tr.q[0], tr.qd[0]) for tr in runs]


def predict(model, case, mj: dict, segs, i: int, lead=shadow.LEAD_S, control_dt=0.001, start=None):
    """MuJoCo ``model`` restarted before transition ``i`` of the reference run ``mj``
    (:func:`validate.run_mujoco`, filtered into ``segs``; the restart of
    :func:`shadow.restart`): ``(t, z)`` of its predicted transition, or None
    (:func:`shadow.prediction`). ``start = (q, qd)`` ((8,), (8,)): the restart state instead
    of MuJoCo's row."""
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    k0, torque, duration = shadow.restart(case, t, z, segs, i, lead, control_dt)
    q0, qd0 = (mj["q"][k0], mj["qd"][k0]) if start is None else start
    run = validate.run_mujoco(model, case, control_dt, restart=(q0, qd0, t[k0], duration, torque))
    t_c = np.concatenate([t[:k0], run["t"]])
    z_c = np.concatenate([z[:k0], run["z"]])
    e_c = np.concatenate([np.asarray(mj["edge_z"])[:k0], run["edge_z"]])
    segs_c = validate.segments(t_c, z_c, edge_z=e_c, against=segs)
    j = max(k for k, sg in enumerate(segs_c) if sg[0] <= t[k0] + 1e-9)
    return shadow.prediction(
        [(float(t[k0]), segs_c[j][1]), *segs_c[j + 1 :]], segs[i - 1][1], segs[i][0]
    )


def rates(model, case, mj: dict, lead=shadow.LEAD_S, control_dt=0.001, starts=None) -> dict:
    """The shares of the reference run's (``mj``) filtered transitions that MuJoCo ``model``
    predicts (same next mode) within 2 and 5 ms: ``{"timeconst": s, "timestep": s,
    "predicted_2ms", "predicted_5ms"}`` (NaN without transitions). ``starts``: one restart
    state ``(q, qd)`` per transition, in order (:func:`predict`), e.g. the first rows of the
    hybrid runs of ``shadow.shadow_case``; default MuJoCo's rows."""
    segs = validate.segments(np.asarray(mj["t"]), np.asarray(mj["z"]), edge_z=mj["edge_z"])
    if starts is not None and len(starts) != len(segs) - 1:
        raise ValueError(f"starts: {len(starts)} states for {len(segs) - 1} transitions")
    hits = {tol: 0 for tol in shadow.HIT_MS}
    for i in range(1, len(segs)):
        start = None if starts is None else starts[i - 1]
        pred = predict(model, case, mj, segs, i, lead, control_dt, start)
        for tol in hits:
            ok = pred is not None and pred[1] == segs[i][1]
            hits[tol] += bool(ok and abs(pred[0] - segs[i][0]) * 1e3 <= tol)
    n = len(segs) - 1
    out = {"timeconst": float(model.geom_solref[0, 0]), "timestep": float(model.opt.timestep)}
    for tol, k in hits.items():
        out[f"predicted_{tol:g}ms"] = k / n if n else float("nan")
    return out


__all__ = ["predict", "rates", "rigid_starts"]

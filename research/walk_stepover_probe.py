"""A walk of repeated stepovers: does a gait without planned tilts shadow better than the walk?

    python research/walk_stepover_probe.py [--swing-time 2.47 3.5] [--steps 4]
    python research/walk_stepover_probe.py --mirror [SCENARIO ...]
    python research/walk_stepover_probe.py --settings [--swing-time 2.47]

docs/validation.md ("The walk's design") found that no design near the shipped walk meets
issue 17's shadowing targets, its misses being the planned tilts' grazing touches and releases.
This probe tries the other kind of gait that the stepover suggests: each step is the stepover's
swing (``motions.stepover_poses`` of ``designs.STEPOVER_POSES``: the swing foot passes over the
stance foot through the stretched pose, hovers ``hover`` m above its landing spot, comes down
pressed ``press`` m into its plan, the weight shifts in double support and the old foot lifts),
the next step its ``swap``, so that the only planned transitions are a flat touchdown and a flat
lift of the other foot. Legs are half cosines (``--swing-time`` shared by the four swing legs,
0.24 s descent, the shift over two legs of ``--shift-time / 2``, a lift of 0.33 s); the filter
acts in every stable contact (margin and error threshold of the stepover).

For each swing time it prints one JSON line: per engine whether the corrected and the
uncorrected walk fall, the raw mode changes per step of the corrected walk (each step on its
stance foot, the first on the reference foot), and the shadowing of the corrected walk (shares
within 5 / 2 ms, misses by cause; ``shadow.shadow_case``). About 10 s per swing time.

``--mirror`` asks the same of a shipped gait (default ``walk``) whose second step is the
``swap`` of its first: each foot does what the other did a step before, so a plant that treats
the feet alike has as many raw transitions of each kind on one foot as on the other (z 1, 2, 3
of the reference foot against 4, 5, 6 of the opposite one). It prints, per engine, each
transition ``a -> b`` with its count and the count of its mirror image.

``--settings`` runs the corrected stepover walk in MuJoCo at each of :data:`SETTINGS` and prints
its raw mode changes per step (the opposite foot's chatter against the reference foot's).
"""

import argparse
import json

import mujoco
import numpy as np

from tiltbot_mj import load_model, motions
from tiltbot_mj.motions import designs
from tiltbot_mj.motions.stepover import standing_pose, swap
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import shadow, validate

DESCENT_S, LIFT_S, T_START = 0.24, 0.33, 0.2


def walk_dict(swing_time: float, shift_time: float, steps: int, correction: bool = True) -> dict:
    """The stepover walk's scenario dict (module docstring); poses from ``STEPOVER_POSES``."""
    pp = designs.STEPOVER_POSES
    P = motions.stepover_poses(
        step=pp["step"], lift=pp["lift"], press=pp["press"], swing_lams=(pp["swing_lam"],),
        n_shift=2,
    )  # fmt: skip
    hover = standing_pose(pp["step"], pp["hover"], com_x=0.0, guess=P["land"])
    one = [P["start"], *P["swing"], hover, P["land"], *P["shift"]]
    n_sw = len(P["swing"]) + 1
    dur = [swing_time / n_sw] * n_sw + [DESCENT_S, shift_time / 2, shift_time / 2, LIFT_S]
    assert np.allclose(swap(P["end"]), one[0])  # the step's end is the next step's start
    poses = one + [swap(b) for b in one] + [one[0]]
    return {
        "name": "walk_stepover",
        "description": "A walk of repeated stepovers",
        "sim": {"duration": round(T_START + steps * sum(dur), 3)},
        "initial": {"q0": [0.0, 0.0, 0.0, *map(float, one[0])], "place": "ref_flat"},
        "control": {
            "correction": correction,
            "margin": designs.STEPOVER_MARGIN,
            "double_support": "com",
            "error_threshold": designs.STEPOVER_ERROR_THRESHOLD,
        },
        "trajectory": {
            "poses": [list(map(float, b)) for b in poses],
            "durations": [float(x) for x in dur + dur],
            "loop_from": 0,
            "t_start": T_START,
        },
    }


def changes_per_step(log, step_s: float, steps: int) -> list:
    """Raw mode changes of ``log`` (``RolloutLog.modes``) in each step (``step_s`` s from
    ``T_START``)."""
    at = np.array([t for t, _ in log.modes()[1:]])
    k = np.floor((at - T_START) / step_s).astype(int)
    return [int(np.count_nonzero(k == i)) for i in range(steps)]


def swing_error(log, traj, step_s: float, swing_time: float, steps: int) -> list:
    """Largest |beta - beta_d| (rad) in each step's swing (its first ``swing_time`` s)."""
    t, q = np.asarray(log.t), np.asarray(log.q)
    err = np.abs(q[:, 3:] - np.array([traj(tt)[0] for tt in t])).max(axis=1)
    out = []
    for k in range(steps):
        t0 = T_START + k * step_s
        sel = (t >= t0) & (t < t0 + swing_time)
        out.append(float(f"{err[sel].max():.3g}") if sel.any() else None)
    return out


def probe(swing_time: float, shift_time: float, steps: int) -> dict:
    m = load_model()
    d = walk_dict(swing_time, shift_time, steps)
    sc = scenario.from_dict(d)
    step_s = sum(d["trajectory"]["durations"]) / 2
    row = {"swing_time": swing_time, "shift_time": shift_time, "steps": steps}
    for engine in ("mujoco", "hybrid"):
        log = rollout.run(m, sc, engine=engine)
        row[f"fell_{engine}"] = bool(log.fell)
        row[f"changes_per_step_{engine}"] = changes_per_step(log, step_s, steps)
        row[f"swing_error_{engine}"] = swing_error(
            log, sc.trajectory_obj(), step_s, swing_time, steps
        )
        off = rollout.run(m, scenario.from_dict(walk_dict(swing_time, shift_time, steps, False)),
                          engine=engine)  # fmt: skip
        row[f"fell_uncorrected_{engine}"] = bool(off.fell)
    case = validate.load_case(m, scenario.from_dict(d))
    r = shadow.shadow_case(m, case, control_dt=validate.control_step(m))
    row.update(
        transitions=len(r["transitions"]),
        predicted_5ms=round(r["predicted_5ms"], 4),
        predicted_2ms=round(r["predicted_2ms"], 4),
        causes=r["causes"],
    )
    return row


def _opt(**kw):
    def f(m):
        for k, v in kw.items():
            setattr(m.opt, k, v)

    return f


def _solimp(*v):
    def f(m):
        m.geom_solimp[:, : len(v)] = v

    return f


# name: ([sim] overrides, a change of the loaded model)
SETTINGS = {
    "defaults": ({}, None),
    "step 0.5 ms": ({"timestep": 0.0005}, None),
    "timeconst 2 ms": ({"contact_timeconst": 0.002}, None),
    "tolerance 1e-15, 1000 iterations": ({}, _opt(tolerance=1e-15, iterations=1000)),
    "CG solver": ({}, _opt(solver=mujoco.mjtSolver.mjSOL_CG)),
    "pyramidal cone": ({}, _opt(cone=mujoco.mjtCone.mjCONE_PYRAMIDAL)),
    "noslip 10": ({}, _opt(noslip_iterations=10)),
    "no warm start": ({}, _opt(disableflags=int(mujoco.mjtDisableBit.mjDSBL_WARMSTART))),
    "solimp 0.99 0.99": ({}, _solimp(0.99, 0.99)),
    "solimp 0.9 0.95 1 mm": ({}, _solimp(0.9, 0.95, 0.001)),
}


def settings_rows(swing_time: float, shift_time: float, steps: int):
    """``(name, changes per step)`` of the corrected stepover walk in MuJoCo per setting."""
    for name, (sim, change) in SETTINGS.items():
        m = load_model()
        if change is not None:
            change(m)
        d = walk_dict(swing_time, shift_time, steps)
        d["sim"].update(sim)
        log = rollout.run(m, scenario.from_dict(d), engine="mujoco")
        step_s = sum(d["trajectory"]["durations"]) / 2
        yield name, changes_per_step(log, step_s, steps)


MIRROR = {-1: -1, 0: 0, 1: 4, 2: 5, 3: 6, 4: 1, 5: 2, 6: 3}  # the same mode on the other foot


def _mirror(pair: tuple) -> tuple:
    return MIRROR[pair[0]], MIRROR[pair[1]]


def _reference_side(pair: tuple) -> bool:
    """Whether the transition ``(a, b)`` is the reference foot's side of its mirror pair: from
    a mode of the reference foot, or from flight / double support into one (or into the other)."""
    a, b = pair
    return a in (1, 2, 3) or (a in (-1, 0) and b in (-1, 0, 1, 2, 3))


def mirror_table(z) -> dict:
    """``{"a->b": [count, count of its mirror image]}`` of the raw transitions of the mode
    sequence ``z``, each pair keyed by its reference-foot side."""
    pairs = list(zip(z[:-1], z[1:]))
    keys = sorted({p if _reference_side(p) else _mirror(p) for p in pairs})
    return {f"{a}->{b}": [pairs.count((a, b)), pairs.count(_mirror((a, b)))] for a, b in keys}


def mirror_counts(name: str) -> dict:
    """Per engine the :func:`mirror_table` of the scenario ``name``'s run (module docstring)."""
    m = load_model()
    out = {"scenario": name}
    for engine in ("hybrid", "mujoco"):
        log = rollout.run(m, scenario.load(name), engine=engine)
        out[engine] = mirror_table([zz for _, zz in log.modes()])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--swing-time", type=float, nargs="+", default=[2.47, 3.5])
    ap.add_argument("--shift-time", type=float, default=1.59)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--mirror", nargs="*", metavar="SCENARIO", default=None)
    ap.add_argument("--settings", action="store_true")
    a = ap.parse_args(argv)
    if a.mirror is not None:
        for name in a.mirror or ["walk"]:
            try:
                scenario.load(name)
            except (OSError, ValueError) as e:
                ap.error(f"--mirror {name}: {e}")
            print(json.dumps(mirror_counts(name)), flush=True)
        return
    if a.steps < 2 or a.shift_time <= 0 or min(a.swing_time) <= 0:
        ap.error("--steps must be at least 2, --swing-time and --shift-time positive seconds")
    for st in a.swing_time:
        if a.settings:
            for name, counts in settings_rows(st, a.shift_time, a.steps):
                print(json.dumps({"swing_time": st, "setting": name, "changes_per_step": counts}))
            continue
        print(json.dumps(probe(st, a.shift_time, a.steps)), flush=True)


if __name__ == "__main__":
    main()

"""MuJoCo's contact constraint without the velocity-product term: why the feet differ.

    python research/contact_bias_probe.py [--swing-time 2.47]
    python research/contact_bias_probe.py --mirror [SCENARIO ...]
    python research/contact_bias_probe.py --shadow [CASE ...] [--timeconst S] [--dampratio R] [--mu M]
    python research/contact_bias_probe.py --family N [--seed S] [SCENARIO ...]

research/walk_stepover_probe.py found that MuJoCo treats the two feet differently and the
rigid model does not. The cause is in MuJoCo's constraint model: a contact row asks for the
reference acceleration ``aref = -b J qd - k r`` of ``J qacc``, the acceleration of the contact
point *without* the velocity-product term ``Jdot qd`` (the point's acceleration is
``J qacc + Jdot qd``). The reference foot is the root of the tree (slide x, slide z, hinge):
its points are linear in ``(xi, eta)`` and, flat, the term vanishes. The opposite foot is the
end of the five-hinge chain: flat and still, its points carry the chain's centripetal terms,
which the soft contact absorbs as if they were a load (the foot sinks or rises until the
spring balances them, over the contact's slow mode: ``tau_slow = 1 / 34 s`` at the model's
time constant 4 ms and damping ratio 2). The rigid model has no such load.

The probe adds the term back: between ``mj_step1`` and ``mj_step2`` each contact row's
``efc_aref`` is lowered by its ``Jdot qd`` (``mj_jacDot`` at the contact point of the foot,
projected on the contact frame; the floor does not move), so that the contact point's whole
acceleration follows the reference (with MuJoCo's impedance ``d``:
``J qacc + Jdot qd = (1 - d) (J qacc0 + Jdot qd) + d aref``). The package's compiled loop calls
MuJoCo's C ``mj_step1`` directly, so the probe runs the loop's Python row (the same calls in the
same order, the same log bit for bit) with ``mujoco.mj_step1`` wrapped.

Modes (each prints JSON lines, "with": the term added, "without": MuJoCo as it is):

- default: the term's normal component at each foot's contacts over MuJoCo's run of each
  scenario (default the shipped walk; mean, 99th percentile, largest, m/s^2), and the
  stepover walk of walk_stepover_probe.py with and without it: raw mode changes per step and
  the swing's largest tracking error. About 30 s.
- ``--mirror``: a two-step gait's raw transitions against their mirror images (z 1, 2, 3 of the
  reference foot against 4, 5, 6), in MuJoCo with and without the term. About 15 s.
- ``--shadow``: ``shadow.shadow_case`` of each case (default the corrected walk, the corrected
  stepover and the soft-gain drop) with and without the term, at the model's contact settings
  or those given. About 30 s.
- ``--family N``: the paper's result (``robustness.success``) of N variants of the target
  family in MuJoCo, corrected and uncorrected, with and without the term (default the stepover
  and the walk). About 2 minutes per 10 variants and scenario.
"""

import argparse
import contextlib
import json
import sys
from unittest import mock

import mujoco
import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.model.mjcf import set_contact
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import robustness, shadow, validate

sys.path.insert(0, __file__.rsplit("/", 1)[0])  # the neighbouring probe, when run from the root
import walk_stepover_probe as walk_probe  # noqa: E402

FEET = ("foot_ref", "foot_opp")


def velocity_product_rows(m: mujoco.MjModel, d: mujoco.MjData) -> tuple:
    """``(rows, normal)``: ``rows`` (nefc,) the term ``Jdot qd`` of each contact row (contact
    frame: normal, then tangents, m/s^2), ``normal`` ``[(foot index, normal component)]`` of each
    contact of a foot. Position and velocity stages must have run (``mj_step1``)."""
    rows = np.zeros(d.nefc)
    jacp = np.zeros((3, m.nv))
    foot_bodies = [m.body(f).id for f in FEET]
    normal = []
    for i in range(d.ncon):
        c = d.contact[i]
        if c.efc_address < 0:  # excluded contact: no rows
            continue
        acc, foot = np.zeros(3), -1
        for sign, g in ((-1.0, c.geom1), (1.0, c.geom2)):  # the rows are body2 - body1
            b = m.geom_bodyid[g]
            if b == 0:
                continue
            mujoco.mj_jacDot(m, d, jacp, None, c.pos, b)
            acc += sign * (jacp @ d.qvel)
            if b in foot_bodies:
                foot = foot_bodies.index(b)
        a = c.frame.reshape(3, 3) @ acc
        rows[c.efc_address : c.efc_address + c.dim] = a[: c.dim]
        if foot >= 0:
            normal.append((foot, float(a[0])))
    return rows, normal


@contextlib.contextmanager
def mujoco_loop(add_term: bool, record: list | None = None):
    """Within it, MuJoCo's closed loop runs its Python row, with the term added to every
    contact row's reference acceleration if ``add_term``; ``record`` collects each step's
    ``[(foot, normal term)]``."""
    step1 = mujoco.mj_step1

    def wrapped(m, d):
        step1(m, d)
        if d.nefc:
            rows, normal = velocity_product_rows(m, d)
            if record is not None:
                record.extend(normal)
            if add_term:
                d.efc_aref[:] -= rows

    with (
        mock.patch.object(mujoco, "mj_step1", wrapped),
        mock.patch.object(rollout._CompiledRow, "of", staticmethod(lambda *a, **k: None)),
    ):
        yield


def _label(add_term: bool) -> str:
    return "with" if add_term else "without"


def term_size(name: str = "walk") -> dict:
    """The normal term's size at each foot's contacts over ``name``'s MuJoCo run."""
    rec = []
    with mujoco_loop(False, rec):
        rollout.run(load_model(), scenario.load(name), engine="mujoco")
    out = {"scenario": name}
    for foot, label in enumerate(FEET):
        a = np.abs([x for f, x in rec if f == foot])
        out[label] = {
            "samples": int(len(a)),  # one per contact and step
            "mean": float(f"{a.mean():.3g}"),
            "p99": float(f"{np.percentile(a, 99):.3g}"),
            "max": float(f"{a.max():.3g}"),
        }
    return out


def stepover_walk(swing_time: float, shift_time: float = 1.59, steps: int = 4) -> dict:
    """walk_stepover_probe's walk in MuJoCo with and without the term: changes per step and the
    swing's tracking error per step."""
    d = walk_probe.walk_dict(swing_time, shift_time, steps)
    sc = scenario.from_dict(d)
    step_s = sum(d["trajectory"]["durations"]) / 2
    out = {"swing_time": swing_time}
    for add in (False, True):
        with mujoco_loop(add):
            log = rollout.run(load_model(), sc, engine="mujoco")
        out[_label(add)] = {
            "fell": bool(log.fell),
            "changes_per_step": walk_probe.changes_per_step(log, step_s, steps),
            "swing_error": walk_probe.swing_error(
                log, sc.trajectory_obj(), step_s, swing_time, steps
            ),
        }
    return out


def mirror(name: str) -> dict:
    """walk_stepover_probe's mirror counts of ``name`` in MuJoCo, with and without the term."""
    out = {"scenario": name}
    for add in (False, True):
        with mujoco_loop(add):
            log = rollout.run(load_model(), scenario.load(name))
        out[_label(add)] = walk_probe.mirror_table([zz for _, zz in log.modes()])
    return out


def shadow_rows(names, **contact):
    """``shadow.shadow_case`` of each case with and without the term (JSON-ready rows)."""
    m = set_contact(load_model(), **contact)
    for name in names:
        sc = shadow.ShadowCase(name, True if name in validate.MOTION_CASES else None)
        for add in (False, True):
            with mujoco_loop(add):
                r = shadow.shadow_case(
                    m, shadow.load_case(m, sc), control_dt=validate.control_step(m)
                )
            yield {
                "case": r["case"],
                "term": _label(add),
                **{k: v for k, v in contact.items() if v is not None},
                "transitions": len(r["transitions"]),
                "predicted_5ms": round(r["predicted_5ms"], 4),
                "predicted_2ms": round(r["predicted_2ms"], 4),
                "causes": r["causes"],
                "fell_mujoco": r["fell_mujoco"],
            }


def family_rows(names, count: int, seed: int):
    """The paper's result over ``count`` target-family variants per scenario, correction and
    term (rates with their 95 % Wilson intervals)."""
    fam = robustness.family("target")
    for name in names:
        jobs, _ = robustness.make_runs(name, fam, count, seed)
        for add in (False, True):
            with mujoco_loop(add):
                rows = [robustness.run_variant(j) for j in jobs]
            for corr in (True, False):
                k = sum(r["success"] for r in rows if r["correction"] == corr)
                yield {
                    "scenario": name,
                    "term": _label(add),
                    "correction": corr,
                    "success": f"{k}/{count}",
                    "ci95": [round(x, 3) for x in robustness.wilson(k, count)],
                }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help="cases (--shadow), scenarios")
    ap.add_argument("--swing-time", type=float, default=2.47)
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--mirror", action="store_true")
    group.add_argument("--shadow", action="store_true")
    group.add_argument("--family", type=int, metavar="N")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeconst", type=float)
    ap.add_argument("--dampratio", type=float)
    ap.add_argument("--mu", type=float)
    a = ap.parse_args(argv)
    contact = dict(timeconst=a.timeconst, dampratio=a.dampratio, mu=a.mu)
    if any(v is not None for v in contact.values()) and not a.shadow:
        ap.error("--timeconst, --dampratio and --mu go with --shadow")
    if a.family is not None and a.family < 1:
        ap.error(f"--family must be a positive number of variants, got {a.family}")
    if a.shadow:
        names = a.names or ["walk", "stepover", "drop_edge_soft"]
        try:
            validate.check_inputs(names, **contact)
        except ValueError as e:
            ap.error(str(e))
        for row in shadow_rows(names, **contact):
            print(json.dumps(row), flush=True)
        return
    names = a.names or (["stepover", "walk"] if a.family is not None else ["walk"])
    for name in names:
        try:
            scenario.load(name)
        except (OSError, ValueError) as e:
            ap.error(f"{name}: {e}")
    if a.mirror:
        rows = (mirror(n) for n in names)
    elif a.family is not None:
        rows = family_rows(names, a.family, a.seed)
    else:
        if a.swing_time <= 0:
            ap.error("--swing-time must be positive seconds")
        rows = [*(term_size(n) for n in names), stepover_walk(a.swing_time)]
    for row in rows:
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

"""MuJoCo's contact modes read with a hysteresis on the edges' height, against the rigid model.

    python research/classifier_hysteresis.py log [--h 0 1e-4] [--cases stepover walk ...]
    python research/classifier_hysteresis.py control [--h 0 1e-4]

The shipped classifier reads forces only (``tiltbot_mj.contact.classifier``): an edge whose
contact carries no force does not touch, even while MuJoCo's soft contact still has it inside
the floor. The reading measured here keeps an edge touching while it touched at the previous
row and its height is at most ``h`` (m) above the floor, with or without force.

``log``: the reading applied to MuJoCo's logged modes only (:func:`relabel`, after the run:
the MuJoCo runs, and what their controller reads, stay the same), then ``tiltbot validate``'s
comparison of every case in ``--cases`` (default: stepover, walk, walk_flightless; each up to
MuJoCo's horizon, read the same way) and shadowing of the corrected stepover and walk (the
share of MuJoCo's transitions the rigid model predicts within 5 ms); ``h`` = ``nan`` is the
force reading. ``control``: the reading in the classifier the controller reads too (a
``ContactClassifier`` that keeps the state), the stepover with and without correction.
docs/validation.md ("Force-less penetration in the classifier") has the figures.
"""

import argparse
import math

import mujoco
import numpy as np

from tiltbot_mj import hybrid, load_model
from tiltbot_mj.contact import classifier as contact
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import shadow, validate

EDGES_OF = ((0, 1), (2, 3))  # (reference, opposite) foot -> its edges in hybrid.EDGE_NAMES


def _feet(z: int) -> tuple:
    return ("flat", "flat") if z == DOUBLE_SUPPORT else contact.Z_FEET[int(z)]


def _touching(state: str, pair, x) -> set:
    a, b = pair
    left, right = (a, b) if x[a] <= x[b] else (b, a)
    return {"flat": {a, b}, "left": {left}, "right": {right}}.get(state, set())


def _state(edges: set, pair, x) -> str:
    if len(edges) == 2:
        return "flat"
    if not edges:
        return "none"
    a, b = pair
    return "left" if next(iter(edges)) == (a if x[a] <= x[b] else b) else "right"


def hold(states, prev: list, x, hz, h: float) -> tuple:
    """One reading with the hysteresis: ``(feet, touching)``.

    ``states``: the force reading's (reference, opposite) foot states; ``prev``: each foot's
    touching edges at the previous reading (sets of indices into ``hybrid.EDGE_NAMES``);
    ``x``, ``hz`` (4,): the edges' world x and z. An edge touches when the force reading says
    so, or when it touched before and is at most ``h`` above the floor."""
    feet, touching = [], []
    for foot, pair in enumerate(EDGES_OF):
        now = _touching(states[foot], pair, x) | {e for e in prev[foot] if hz[e] <= h}
        touching.append(now)
        feet.append(_state(now, pair, x))
    return tuple(feet), touching


def relabel(z, edge_x, edge_z, h: float) -> np.ndarray:
    """The modes ``z`` (N,) read with the hysteresis (:func:`hold`) row by row.

    ``edge_x``, ``edge_z`` (N, 4): the edges' world x and z (``hybrid.EDGE_NAMES``) of the
    state each mode was read in. Double support (-1) counts both feet flat."""
    z = np.asarray(z).copy()
    if not math.isfinite(h):
        return z
    prev = [set(), set()]
    for k in range(len(z)):
        feet, prev = hold(_feet(z[k]), prev, edge_x[k], edge_z[k], h)
        zk = contact.mode_from_feet(*feet)
        z[k] = DOUBLE_SUPPORT if zk is None else zk
    return z


def _after_step(model, mj: dict):
    """World x and z of the edges in the state each row's mode was read in (the next row's)."""
    d = mujoco.MjData(model)
    sites = [model.site(n).id for n in hybrid.EDGE_NAMES]
    q = np.vstack([mj["q"][1:], mj["q"][-1:]])
    xz = np.empty((len(q), 4, 2))
    for k, qk in enumerate(q):
        d.qpos[:] = qk
        mujoco.mj_kinematics(model, d)
        xz[k] = d.site_xpos[sites][:, [0, 2]]
    return xz[:, :, 0], xz[:, :, 1]


def log_stage(h: float, cases) -> None:
    original = validate.run_mujoco

    def run_mujoco(model, case, control_dt=0.001):
        mj = original(model, case, control_dt)
        mj["z"] = relabel(mj["z"], *_after_step(model, mj), h)
        return mj

    validate.run_mujoco = run_mujoco  # shadow calls it through validate too
    try:
        names = [c if c in validate.ALL_CASES else scenario.load(c) for c in cases]
        for r in validate.validate(names=names)["scenarios"]:
            g = r["max_transition_gap_s"]
            gap = "-" if g is None or not math.isfinite(g) else f"{g * 1e3:.1f} ms"
            print(
                f"h={h:g} {r['name']}: agrees {r['agrees']} over {r['window_s']:.3f} s, "
                f"MuJoCo {r['modes_mujoco']} rigid {r['modes_hybrid']}, largest gap {gap}"
            )
        model = load_model()
        for name in ("stepover_hopping", "walk"):
            sc = shadow.ShadowCase(name, True)
            try:
                res = shadow.shadow_case(model, shadow.load_case(model, sc))
            except ValueError as e:  # a restart the rigid model cannot take (a raised foot)
                print(f"h={h:g} shadow {sc.label}: no restart possible ({e})")
                continue
            print(
                f"h={h:g} shadow {sc.label}: {len(res['transitions'])} transitions, "
                f"{res['predicted_5ms']:.0%} within 5 ms, {res['predicted_2ms']:.0%} within 2 ms"
            )
    finally:
        validate.run_mujoco = original


class HysteresisClassifier(contact.ContactClassifier):
    """The classifier with the hysteresis (module docstring), its state kept between calls."""

    H = 0.0

    def classify(self, data):
        cs = super().classify(data)
        sites = [s for pair in self.edge_sites for s in pair]
        xz = data.site_xpos[sites]
        h = -math.inf if cs.ground_contact else self.H  # a fall is read as it is
        feet, self._prev = hold(
            (cs.ref, cs.opp), getattr(self, "_prev", [set(), set()]), xz[:, 0], xz[:, 2], h
        )
        return self._states[(*feet, cs.ground_contact)]


def control_stage(h: float) -> None:
    HysteresisClassifier.H = h
    original = rollout.ContactClassifier
    rollout.ContactClassifier = HysteresisClassifier
    try:
        model = load_model()
        for corr in (True, False):
            log = rollout.run(
                model,
                scenario.load("stepover_hopping", [f"control.correction={str(corr).lower()}"]),
            )
            fall = f"falls at {log.fall_time:.3f} s" if log.fell else "no fall"
            print(f"h={h:g} stepover, correction {corr}: {fall}, final mode {int(log.z[-1])}")
    finally:
        rollout.ContactClassifier = original


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("log", "control"))
    ap.add_argument("--h", type=float, nargs="+", default=[math.nan, 0.0, 1e-4])
    ap.add_argument("--cases", nargs="+", default=["stepover_hopping", "walk", "walk_flightless"])
    a = ap.parse_args(argv)
    for h in a.h:
        if a.stage == "log":
            log_stage(h, a.cases)
        elif math.isfinite(h):
            control_stage(h)


if __name__ == "__main__":
    main()

"""MuJoCo's contact modes read with a hysteresis on the edges' height, against the rigid model.

    python research/classifier_hysteresis.py log [--h 0 1e-4] [--cases stepover walk ...]
    python research/classifier_hysteresis.py control [--h 0 1e-4]
    python research/classifier_hysteresis.py bounce [--gap 0 0.015 0.025] [--h 3e-4] [--velocity-term]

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
``bounce``: a reading that looks ahead, applied to MuJoCo's logged modes only: an edge that
leaves the force reading's contact and touches again within ``--gap`` s, never more than ``h``
above the floor in between, is read as touching throughout (:func:`fill_bounces`; the edges are
those the shipped classifier itself read, kept by :class:`RecordingClassifier`, so that double
support keeps its edges). A bouncing release is then dated at MuJoCo's last bounce, not its
first. Shadowing of ``--cases`` (default: the corrected walk and stepover) at each gap; gap 0 is
the shipped reading. ``--velocity-term`` runs MuJoCo with the velocity-product term added to
its contact rows (``contact_bias_probe.py``).
docs/validation.md ("Force-less penetration in the classifier") has the figures.
"""

import argparse
import contextlib
import math
import sys
from unittest import mock

import mujoco
import numpy as np

from tiltbot_mj import hybrid, load_model
from tiltbot_mj.contact import classifier as contact
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.model.mjcf import set_contact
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


class RecordingClassifier(contact.ContactClassifier):
    """The shipped classifier, keeping each reading's touching edges ``(4,)`` (bool,
    ``hybrid.EDGE_NAMES``) and the edges' world x and z ``(4, 2)`` (m) in ``readings``."""

    readings: list = []

    def classify(self, data):
        cs = super().classify(data)
        sites = [s for pair in self.edge_sites for s in pair]
        xz = data.site_xpos[sites][:, [0, 2]].copy()
        on = np.zeros(4, bool)
        for state, pair in zip((cs.ref, cs.opp), EDGES_OF):
            on[list(_touching(state, pair, xz[:, 0]))] = True
        RecordingClassifier.readings.append((on, xz))
        return cs


def fill_bounces(on, edge_z, dt: float, gap: float, h: float) -> np.ndarray:
    """``on`` (N, 4) touching edges with each gap shorter than ``gap`` s between two touches,
    the edge at most ``h`` m above the floor throughout (``edge_z`` (N, 4)), filled; rows
    ``dt`` s apart."""
    on = np.array(on, bool)
    for e in range(on.shape[1]):
        change = np.flatnonzero(np.diff(on[:, e].astype(int))) + 1
        bounds = np.concatenate([[0], change, [len(on)]])
        for s, t in zip(bounds[:-1], bounds[1:]):
            inner = s > 0 and t < len(on) and not on[s, e]
            if inner and (t - s) * dt < gap and np.all(edge_z[s:t, e] <= h):
                on[s:t, e] = True
    return on


def modes_of(on, edge_x) -> np.ndarray:
    """The modes z (N,) of touching edges ``on`` (N, 4) with the edges' world x (N, 4)."""
    z = np.empty(len(on), int)
    for k, (row, x) in enumerate(zip(on, edge_x)):
        feet = [_state({e for e in pair if row[e]}, pair, x) for pair in EDGES_OF]
        zk = contact.mode_from_feet(*feet)
        z[k] = DOUBLE_SUPPORT if zk is None else zk
    return z


def bounce_stage(gap: float, h: float, cases, velocity_term: bool, settings: dict) -> None:
    """Shadowing of ``cases`` with MuJoCo's modes read by :func:`fill_bounces`; the restarts
    keep the force reading's rows (a raised foot cannot start in double support)."""
    original_run, original_segments = validate.run_mujoco, validate.segments
    read = {}  # id of a run's raw modes -> (raw, read with the bounces filled)

    def run_mujoco(model, case, control_dt=0.001, **kw):
        RecordingClassifier.readings = []
        with mock.patch.object(rollout, "ContactClassifier", RecordingClassifier):
            mj = original_run(model, case, control_dt, **kw)
        rows = RecordingClassifier.readings[1 : len(mj["t"]) + 1]  # the first: the start's mode
        on = np.array([r[0] for r in rows])
        xz = np.array([r[1] for r in rows])
        read[id(mj["z"])] = (
            mj["z"],
            modes_of(fill_bounces(on, xz[..., 1], control_dt, gap, h), xz[..., 0]),
        )
        return mj

    def segments(t, z, **kw):
        raw, filled = read.get(id(z), (None, None))
        return original_segments(t, filled if raw is z else z, **kw)

    if velocity_term:
        sys.path.insert(0, __file__.rsplit("/", 1)[0])  # the neighbouring probe
        import contact_bias_probe

        loop = contact_bias_probe.mujoco_loop(True)
    else:
        loop = contextlib.nullcontext()
    model = set_contact(load_model(), **settings)
    label = "".join(f" {k} {v:g}" for k, v in settings.items() if v is not None)
    with (
        loop,
        mock.patch.object(validate, "run_mujoco", run_mujoco),
        mock.patch.object(validate, "segments", segments),
    ):
        for name in cases:
            sc = shadow.ShadowCase(name, None if name in validate.CASE_NAMES else True)
            res = shadow.shadow_case(model, shadow.load_case(model, sc))
            causes = ", ".join(f"{k} {v}" for k, v in res["causes"].items()) or "-"
            print(
                f"gap={gap * 1e3:g} ms h={h * 1e3:g} mm{' +term' if velocity_term else ''}{label} "
                f"{sc.label}: {len(res['transitions'])} transitions, "
                f"{res['predicted_5ms']:.1%} within 5 ms, {res['predicted_2ms']:.1%} within "
                f"2 ms; misses: {causes}",
                flush=True,
            )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("log", "control", "bounce"))
    ap.add_argument("--h", type=float, nargs="+", default=None)
    ap.add_argument("--cases", nargs="+", default=None)
    ap.add_argument("--gap", type=float, nargs="+", default=[0.0, 0.015, 0.025])
    ap.add_argument("--velocity-term", action="store_true")
    for flag in ("--timeconst", "--dampratio", "--mu"):  # MuJoCo's contact (mu: both engines)
        ap.add_argument(flag, type=float)
    a = ap.parse_args(argv)
    if a.stage == "bounce":
        if not all(math.isfinite(g) and g >= 0 for g in a.gap + (a.h or [])):
            ap.error("--gap and --h must be finite and >= 0 for bounce, e.g. --gap 0.025 --h 3e-4")
        if any(
            v is not None and not (math.isfinite(v) and v > 0)
            for v in (a.timeconst, a.dampratio, a.mu)
        ):
            ap.error("--timeconst, --dampratio and --mu must be positive numbers")
        for name in a.cases or ():
            if name not in validate.CASE_NAMES:
                try:
                    scenario.load(name)
                except ValueError as e:
                    ap.error(str(e))
        for h in a.h or [3e-4]:
            for gap in a.gap:
                settings = dict(timeconst=a.timeconst, dampratio=a.dampratio, mu=a.mu)
                bounce_stage(gap, h, a.cases or ["walk", "stepover"], a.velocity_term, settings)
        return
    if a.velocity_term or any(v is not None for v in (a.timeconst, a.dampratio, a.mu)):
        ap.error("--velocity-term, --timeconst, --dampratio and --mu go with the bounce stage")
    a.cases = a.cases or ["stepover_hopping", "walk", "walk_flightless"]
    for h in a.h or [math.nan, 0.0, 1e-4]:
        if a.stage == "log":
            log_stage(h, a.cases)
        elif math.isfinite(h):
            control_stage(h)


if __name__ == "__main__":
    main()

"""The walking gait (paper sec. 3.3): key poses of a tilting walk and its trajectory table.

One step, described from the stance foot X (the reference foot of the step) with the swing foot
Y (the opposite foot); world (x, z), m; angles CCW, rad; walking towards +x (docs/conventions.md):

1. ``start``  X flat at the origin, Y flat, lifted ``lift`` above the ground, ``back`` behind X
              (sole centre at x = -back); the COM at x = ``com_start`` over X's sole.
2. ``mid``    Y carried over X (sole centre at (0, ``lift_mid``)), the COM still over X.
   Legs 1 -> 2 -> 3 are the *stable* swing: X stands flat (z = 2), the ZMP filter may act.
3. ``reach``  The landing shape: the shape the robot has when X is tilted by ``tilt`` (< 0:
              about its right edge, the toe) on its toe edge at world x = l_f/2 and Y is flat
              on the ground with its sole centre ``step`` ahead of X's (world x = step), the
              COM then at world x ``com_land``. Reached with X still flat, this shape has its
              COM beyond X's toe edge, so the robot rolls over that edge (z = 1, the intended
              tilt) and, the shape being held (leg 3 -> 3, ``tilt_time``), Y touches the ground
              flat exactly when X has turned by ``tilt``. The filter is kept off from the
              end of ``mid`` until Y stands (it would otherwise fight the intended tilt).
4. ``shift``  Both feet where they are (X on its toe edge at ``tilt``, Y flat), the COM moved
              over Y's sole, ``com_shift`` from its centre (double support, weight shift).
5. ``end``    ``swap(start)``: X lifted ``lift`` and flat, ``back`` behind Y, the COM over Y
              (Y now stands flat, z = 5, the filter may act again).

The second step is ``swap`` of the first (:func:`tiltbot_mj.motions.swap`: the same shape
described from the other foot; it keeps the walking direction), so the joint trajectory is
periodic with two steps, each foot doing the same thing, and the stance foot alternates.

Assumptions: the feet do not collide with each other (the model's robot geoms touch only the
floor), so Y may pass through X's place; a key pose is reached with zero joint velocity
(half-cosine legs), the robot moves as a rigid shape about X's toe while the shape is held
(the controller holds the joints; the tilt is a free rotation of the whole robot).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tiltbot_mj.contact.modes import MIN_STANCE, stance_runs
from tiltbot_mj.motions.stepover import H_FOOT, L_FOOT, pose, swap, to_toml

LEGS_PER_STEP = 6
# Leg indices (within one step) in which the ZMP filter may act: the swing with X flat (legs
# 0, 1: start -> pass -> mid), its reach (leg 2: mid -> reach, where the plan's ZMP passes X's
# toe and the filter holds it), the landing (leg 4) and the lift of X with Y standing (leg 5:
# shift -> end). Off in leg 3 (the held tilt).
STABLE_LEGS = (0, 1, 2, 4, 5)
# Leg indices (within one step) in which the tilt recovery acts (control.recovery_legs): the
# start of the swing with X flat (leg 0: start -> pass), where the plan keeps X's ZMP inside
# the foot and a tilt of X is never wanted. Not in the legs where the plan's ZMP leaves the
# foot (2 and 5, which the filter corrects) or in the tilt and the landing (3, 4): there the
# recovery took successes away. With leg 1 too the corrected walk did as well in MuJoCo, but
# its hybrid orbit tilts within 1e-14 s of a control instant, which the stroboscopic map
# cannot differentiate across (docs/motions.md).
FLAT_LEGS = (0,)

# Start guess of the key-pose solver: a zig-zag with the knees and the hip up, swing foot
# behind (a standing pose of tiltbot_mj.motions).
_GUESS = np.array([-1.157, 1.4348, 2.0912, -0.1907, 0.9589])
# Start guess of the other branch: both knees bent forward, the swing knee clearly so.
KNEE_FORWARD = (-1.104, 1.458, 2.267, -0.667, 1.188)


def _check_finite(name, *values):
    for v in values:
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)):
            raise ValueError(f"{name} must be finite numbers, got {values}; pass finite floats")


def solve_pose(ref_q, swing_sole, swing_angle: float, com_x: float, guess=None) -> np.ndarray:
    """Joint angles beta (5,) that put the opposite foot at a given place.

    Args:
      ref_q: (3,) the reference foot's ``(xi, eta, alpha)``: world sole centre (m) and angle.
      swing_sole: (2,) world (x, z) of the opposite foot's sole centre, m.
      swing_angle: the opposite foot's angle to the ground (0: flat, sole down), rad.
      com_x: world x of the robot's centre of mass, m.
      guess: (5,) start and tie-break: of the one-parameter family of solutions (4 equations,
        5 joints) the one nearest to it (Euclidean in beta) is returned.

    Returns:
      (5,) beta, rad. Raises ``ValueError`` if the residual stays above 0.01 mm (out of reach).
    """
    from scipy.optimize import least_squares

    ref_q = np.asarray(ref_q, float)
    target = np.asarray(swing_sole, float)
    if ref_q.shape != (3,) or target.shape != (2,):
        raise ValueError(
            f"ref_q must be (3,) and swing_sole (2,), got {ref_q.shape}, "
            f"{target.shape}; pass (xi, eta, alpha) and (x, z)"
        )
    _check_finite("swing_angle, com_x", float(swing_angle), float(com_x))
    g = _GUESS if guess is None else np.asarray(guess, float)

    def eqs(b):
        P = pose(np.concatenate([ref_q, b]))
        return np.array(
            [
                P.opp_sole[0] - target[0],
                P.opp_sole[1] - target[1],
                0.2 * math.remainder(P.opp_angle - swing_angle, 2 * math.pi),
                P.com[0] - com_x,
            ]
        )

    # Nearest solution: exact equations (heavily weighted) plus a small pull towards guess.
    best = None
    for w in (1e-2, 1e-3, 1e-4, 0.0):
        x0 = g if best is None else best
        sol = least_squares(
            lambda b: np.concatenate([1e3 * eqs(b), w * (b - g)]),
            x0,
            xtol=1e-14,
            ftol=1e-14,
            gtol=1e-14,
            max_nfev=2000,
        )
        best = sol.x
    if np.abs(eqs(best)).max() > 1e-5:
        raise ValueError(
            f"no pose with the swing foot at {tuple(target)}, angle "
            f"{swing_angle}, COM x {com_x}; bring the feet closer"
        )
    return best


def toe_pivot_ref(tilt: float) -> np.ndarray:
    """``(xi, eta, alpha)`` (3,) of the reference foot tilted by ``tilt`` (rad, < 0: CW) about
    its right (+x) sole edge, the edge at world (l_f/2, 0)."""
    c, s = math.cos(tilt), math.sin(tilt)
    toe = np.array([L_FOOT / 2, 0.0])
    centre = toe - np.array([L_FOOT / 2 * c, L_FOOT / 2 * s])
    return np.array([centre[0], centre[1], tilt])


@dataclasses.dataclass(frozen=True)
class WalkParams:
    """Design parameters of one step (module docstring), SI units.

    Attributes:
      step: distance of the sole centres at landing (Y ahead of X), m.
      back: distance of the lifted foot behind the stance foot at a step's start, m.
      com_start: world x of the COM at a step's start (X's sole centre at 0), m. The feet
        carry 58 % of the mass, so with Y behind the COM lies behind X's centre.
      com_shift: world x of the COM after the weight shift, relative to Y's sole centre, m.
      lift: height of the lifted foot at a step's start, m.
      lift_pass: height of the swing foot half-way between its start and the stance foot, m.
      lift_mid: height of the swing foot when it passes over the stance foot, m.
      tilt: tilt angle of the stance foot about its toe edge at landing, rad (< 0).
      com_land: world x of the COM at landing (X's sole centre at x = 0 before the tilt), m.
      swing_time, reach_time, tilt_time, shift_time, lift_time: leg durations, s (the swing
        from ``start`` over ``pass`` to ``mid`` takes two legs of ``swing_time / 2``).
      time_scale: all durations multiplied by this (the sweep's step-duration knob).
      start_guess: (5,) start of the solver for the ``start`` pose, or None (``_GUESS``). It
        picks the branch of the inverse kinematics that every other pose continues on:
        ``KNEE_FORWARD`` keeps the swing knee bent forward through the swing (with the
        default the swing knee passes through the stretched leg in the leg mid -> reach,
        and the swing heel dips 20 mm below the ground; docs/motions.md).
    """

    step: float = 0.22
    back: float = 0.18
    com_start: float = -0.03
    com_shift: float = -0.04
    lift: float = 0.03
    lift_pass: float = 0.06
    lift_mid: float = 0.05
    tilt: float = -0.25
    com_land: float = 0.14
    swing_time: float = 0.25
    reach_time: float = 0.25
    tilt_time: float = 0.25
    shift_time: float = 0.15
    lift_time: float = 0.15
    time_scale: float = 1.0
    start_guess: tuple | None = None

    def durations(self) -> list[float]:
        """The LEGS_PER_STEP leg durations of one step, s."""
        d = [
            self.swing_time / 2,
            self.swing_time / 2,
            self.reach_time,
            self.tilt_time,
            self.shift_time,
            self.lift_time,
        ]
        return [self.time_scale * x for x in d]

    def step_time(self) -> float:
        return float(sum(self.durations()))


def _continued(spec0, spec1, guess, n: int = 12) -> np.ndarray:
    """:func:`solve_pose` for ``spec1 = (ref_q, swing_sole, swing_angle, com_x)`` by
    continuation from ``spec0`` (whose solution is near ``guess``) in ``n`` stages, so that
    the solution stays on the branch of ``guess`` (knees on the same side)."""
    b = np.asarray(guess, float)
    for lam in np.linspace(0.0, 1.0, n + 1)[1:]:
        ref, sole, ang, com = (
            np.asarray(a0, float) + lam * (np.asarray(a1, float) - np.asarray(a0, float))
            for a0, a1 in zip(spec0, spec1)
        )
        b = solve_pose(ref, sole, float(ang), float(com), guess=b)
    return b


def step_poses(p: WalkParams) -> dict[str, np.ndarray]:
    """Key poses (each (5,), rad) of one step from :class:`WalkParams` (module docstring).

    Each pose is found by continuation (:func:`_continued`) from a neighbour, so that
    neighbouring poses lie on one branch of the inverse kinematics."""
    flat = np.zeros(3)
    s_start = (flat, [-p.back, p.lift], 0.0, p.com_start)
    start = solve_pose(*s_start, guess=p.start_guess)
    s_pass = (flat, [-p.back / 2, p.lift_pass], 0.0, p.com_start / 2)
    pas = _continued(s_start, s_pass, start)
    s_mid = (flat, [0.0, p.lift_mid], 0.0, 0.0)
    mid = _continued(s_pass, s_mid, pas)
    # reach and shift by continuation backwards from the end pose (the start seen from Y),
    # so that the stance phase on Y and the next step share one branch; the swing leg passes
    # the stance leg in the leg mid -> reach.
    end = swap(start)
    e = pose(np.concatenate([flat, end]))
    s_end = (flat, e.opp_sole, e.opp_angle, e.com[0])
    ref = toe_pivot_ref(p.tilt)
    s_shift = (ref, [p.step, 0.0], 0.0, p.step + p.com_shift)
    shift = _continued(s_end, s_shift, end)
    s_reach = (ref, [p.step, 0.0], 0.0, p.com_land)
    reach = _continued(s_shift, s_reach, shift)
    return {"start": start, "pass": pas, "mid": mid, "reach": reach, "shift": shift, "end": end}


def _unwrap(b, prev) -> np.ndarray:
    """``b`` (5,) plus the multiples of 2 pi per joint that bring it nearest to ``prev``."""
    return b + 2 * math.pi * np.round((prev - b) / (2 * math.pi))


def cycle_poses(p: WalkParams) -> np.ndarray:
    """(2 * LEGS_PER_STEP + 1, 5) key poses of the two-step cycle: one step, then its swap;
    the last row equals the first (``loop_from = 0``).

    Joint angles are unwrapped along the cycle (each pose moved by multiples of 2 pi to the
    one before it), so that no leg turns a joint by a full revolution: the swing foot passes
    the stance foot with the hip folding through beta3 = pi (link 3 passes link 2, as a swing
    leg passes the stance leg; assumption: the links do not collide with each other, true of
    the model, whose robot geoms touch only the floor).
    """
    s = step_poses(p)
    one = [s["start"]]
    for b in (s["pass"], s["mid"], s["reach"], s["reach"], s["shift"]):
        one.append(_unwrap(b, one[-1]))
    end = _unwrap(s["end"], one[-1])
    off = end - swap(one[0])
    two = [swap(b) + off for b in one]
    last = _unwrap(s["start"], swap(one[-1]) + off)
    if not np.allclose(last, one[0], atol=1e-9):
        raise ValueError(
            "the gait's two-step cycle does not close (a joint turns by a full "
            "revolution per cycle); choose other design parameters"
        )
    return np.array(one + two + [one[0]])


def reach_com_margin(p: WalkParams) -> float:
    """How far (m) the COM of the ``reach`` shape lies beyond X's toe edge when X stands flat:
    positive means the robot rolls over the edge by itself (statics)."""
    b = step_poses(p)["reach"]
    return float(pose(np.concatenate([[0, 0, 0], b])).com[0] - L_FOOT / 2)


def reach_heel_clearance(p: WalkParams) -> float:
    """How far (m) the swing foot's lowest sole edge lies above the ground in the ``reach``
    shape with X still flat. The roll over X's toe that the design intends (module docstring)
    comes before Y's touchdown only if this is clearly positive; about
    ``(step - l_f) sin(-tilt)``, the heel of Y being ``step - l_f`` ahead of X's toe. At or
    below 0 the plan itself puts Y on the ground while X stands flat (docs/motions.md)."""
    b = step_poses(p)["reach"]
    return float(pose(np.concatenate([[0, 0, 0], b])).opp_edges[:, 1].min())


def real_steps(t, z, min_stance: float = MIN_STANCE) -> int:
    """Steps in a mode sequence: changes of the stance foot between single-foot stances that
    last at least ``min_stance`` s (a touchdown of the swing foot followed by a stance on it;
    brief rocks onto the other foot during a weight shift are not steps). ``t``, ``z``: (N,),
    evenly spaced rows of a rollout log (z 1..3: reference foot, 4..6: opposite foot).
    The count of :meth:`tiltbot_mj.sim.log.RolloutLog.stance_changes`."""
    return max(len(stance_runs(t, z, min_stance)[0]) - 1, 0)


def touchdown_times(t, z, min_stance: float = MIN_STANCE) -> np.ndarray:
    """Start times (s) of the stance runs counted by :func:`real_steps` (each a new stance
    foot): (n,) ."""
    return stance_runs(t, z, min_stance)[0]


def scenario_dict(
    p: WalkParams,
    steps: int = 22,
    t_start: float = 0.2,
    correction=True,
    margin: float = 0.02,
    error_threshold: float | None = None,
    leg_resolution: float | None = None,
    recovery: bool = True,
) -> dict:
    """The walk scenario (a dict for :func:`tiltbot_mj.sim.scenario.from_dict`);
    ``error_threshold`` None: the controller's default; ``recovery``: the tilt recovery in
    the legs :data:`FLAT_LEGS` of each step. ``leg_resolution`` (s): each leg
    duration rounded to a multiple of it (0.001: whole 1 ms control steps, so that the period
    is a whole number of them, as the stroboscopic map of :mod:`tiltbot_mj.studies.stroboscopic` needs);
    None: the durations as designed."""
    poses = cycle_poses(p)
    dur = p.durations() * 2
    if leg_resolution is not None:
        if not (isinstance(leg_resolution, (int, float)) and leg_resolution > 0):
            raise ValueError(
                f"leg_resolution must be a positive number of seconds, got {leg_resolution!r}"
            )
        dur = [round(round(x / leg_resolution) * leg_resolution, 9) for x in dur]
    legs = [k for k in STABLE_LEGS] + [k + LEGS_PER_STEP for k in STABLE_LEGS]
    flat = [k for k in FLAT_LEGS] + [k + LEGS_PER_STEP for k in FLAT_LEGS]
    return {
        "name": "walk",
        "description": (
            "Tilting walk: the swing foot is carried forward, the robot rolls over "
            "the stance foot's toe edge, lands flat, shifts its weight; the stance "
            "foot alternates every step"
        ),
        "sim": {"duration": round(t_start + steps * sum(dur[:LEGS_PER_STEP]), 3)},
        "initial": {"q0": [0.0, 0.0, 0.0, *map(float, poses[0])], "place": "ref_flat"},
        "control": {
            "correction": correction,
            "margin": margin,
            "double_support": "com",
            "correction_legs": sorted(legs),
            "error_threshold": error_threshold,
            "recovery_legs": sorted(flat) if recovery else None,
        },
        "trajectory": {
            "poses": [list(map(float, b)) for b in poses],
            "durations": [float(x) for x in dur],
            "loop_from": 0,
            "t_start": float(t_start),
        },
    }


__all__ = [
    "WalkParams",
    "solve_pose",
    "toe_pivot_ref",
    "step_poses",
    "cycle_poses",
    "reach_com_margin",
    "reach_heel_clearance",
    "scenario_dict",
    "real_steps",
    "touchdown_times",
    "MIN_STANCE",
    "STABLE_LEGS",
    "FLAT_LEGS",
    "LEGS_PER_STEP",
    "to_toml",
    "H_FOOT",
]

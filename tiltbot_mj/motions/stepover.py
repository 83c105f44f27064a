"""Stepover and walking motions (paper sec. 3.1, 3.3): key poses, their design, and what a
rollout log says about the motion (landing, tilt alternations, steps, progress).

Geometry (docs/conventions.md; world (x, z), angles CCW): ``R(th)(x, z) = (x cos th - z sin th,
x sin th + z cos th)``; link i has angle ``theta_i = alpha + beta_1 + ... + beta_i`` and runs
from ``P_i`` to ``P_(i+1) = P_i + R(theta_i)(0, l)``; ``P_1 = (xi, eta) + R(alpha)(0, h_f)``.
The opposite foot's sole centre is ``P_5 + R(theta_4 + beta_5)(0, h_f)`` and its angle
``phi = theta_4 + beta_5 + pi`` (0: flat, sole down).

Role swap. The same robot shape described from the other foot has the joint angles
``swap(beta) = -(beta_5, beta_4, beta_3, beta_2, beta_1)`` (a chain traversed backwards has
its relative angles negated); mirroring the world in x negates all angles. A gait whose second
step is ``swap`` of its first is periodic after two steps, each foot doing the same thing.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tiltbot_mj.contact.modes import DOUBLE_SUPPORT

# Paper constants (docs/conventions.md), SI units.
L_LINK = 0.205
L_FOOT = 0.2
H_FOOT = 0.00706
M_LINK = 0.107
M_FOOT = 0.299
M_TOTAL = 4 * M_LINK + 2 * M_FOOT


def _rot(th, x, z):
    c, s = np.cos(th), np.sin(th)
    return np.stack([x * c - z * s, x * s + z * c], axis=-1)


def _q(q) -> np.ndarray:
    try:
        a = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"q must be an array of 8 numbers, got {type(q).__name__}") from None
    if a.shape != (8,):
        raise ValueError(
            f"q must have shape (8,) = (xi, eta, alpha, beta1..beta5), got "
            f"{a.shape}; pass one configuration"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError("q must be finite; check the configuration for NaN or inf")
    return a


@dataclasses.dataclass(frozen=True)
class Pose:
    """Points of one configuration, world (x, z), m.

    Attributes:
      ref_sole, opp_sole: (2,) sole centres; ref_angle, opp_angle: the feet's angles (0: flat,
      sole down), rad; joints: (6, 2) P_1 (ref ankle) .. P_5 (opp ankle) and P_3 = hip at [2];
      com: (2,) centre of mass of the whole robot; opp_edges, ref_edges: (2, 2) the sole
      edges (local -x, +x).
    """

    ref_sole: np.ndarray
    opp_sole: np.ndarray
    ref_angle: float
    opp_angle: float
    joints: np.ndarray
    com: np.ndarray
    ref_edges: np.ndarray
    opp_edges: np.ndarray


def pose(q) -> Pose:
    """Forward kinematics of ``q = (xi, eta, alpha, beta1..beta5)`` (8,) (module docstring)."""
    q = _q(q)
    s0 = q[:2]
    alpha = q[2]
    th = alpha + np.cumsum(q[3:7])  # theta_1..theta_4
    p = np.zeros((5, 2))
    p[0] = s0 + _rot(alpha, 0.0, H_FOOT)
    for i in range(4):
        p[i + 1] = p[i] + _rot(th[i], 0.0, L_LINK)
    tf = th[3] + q[7]
    opp = p[4] + _rot(tf, 0.0, H_FOOT)
    com = M_FOOT * (s0 + _rot(alpha, 0.0, H_FOOT / 2)) + M_FOOT * (p[4] + _rot(tf, 0.0, H_FOOT / 2))
    for i in range(4):
        com = com + M_LINK * (p[i] + _rot(th[i], 0.0, L_LINK / 2))
    com = com / M_TOTAL
    phi = tf + math.pi
    e = np.array([-L_FOOT / 2, L_FOOT / 2])
    ref_edges = s0 + _rot(alpha, e, np.zeros(2))
    opp_edges = opp + _rot(phi, e, np.zeros(2))
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi  # noqa: E731
    return Pose(s0.copy(), opp, float(wrap(alpha)), float(wrap(phi)), p, com, ref_edges, opp_edges)


def swap(beta) -> np.ndarray:
    """Joint angles (5,) of the same shape seen from the other foot (module docstring)."""
    b = np.asarray(beta, dtype=float)
    if b.shape != (5,):
        raise ValueError(f"beta must have shape (5,), got {b.shape}")
    return -b[::-1].copy()


# --------------------------------------------------------------------------------------------
# key-pose design (inverse kinematics by least squares; pure)

# Start guess of a standing pose: a bent zig-zag with the swing foot left of the stance foot.
_GUESS = np.array([-1.157, 1.4348, 2.0912, -0.1907, 0.9589])


def standing_pose(swing_x: float, swing_z: float, com_x: float = 0.0, guess=None) -> np.ndarray:
    """Joint angles (5,) with the reference foot flat at the origin and the opposite foot flat
    (sole down) with its sole centre at world ``(swing_x, swing_z)`` and the robot's COM at
    world x ``com_x`` (m).

    Four equations for five joints: of all solutions the one closest to ``guess`` (Euclidean
    in beta) is taken (SLSQP). Raises ``ValueError`` if none is found (residual above 0.1 mm).
    """
    from scipy.optimize import minimize

    g = _GUESS if guess is None else np.asarray(guess, float)

    def eqs(b):
        P = pose(np.concatenate([[0.0, 0.0, 0.0], b]))
        return np.array(
            [
                P.opp_sole[0] - swing_x,
                P.opp_sole[1] - swing_z,
                P.com[0] - com_x,
                0.1 * math.remainder(P.opp_angle, 2 * math.pi),
            ]
        )

    sol = minimize(
        lambda b: float((b - g) @ (b - g)),
        g,
        jac=lambda b: 2 * (b - g),
        constraints=[{"type": "eq", "fun": eqs}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    if np.abs(eqs(sol.x)).max() > 1e-4:
        raise ValueError(
            f"no standing pose with the swing foot at ({swing_x}, {swing_z}) and "
            f"the COM at x = {com_x}; bring the feet closer"
        )
    return sol.x


def balanced_scaling(beta, lam: float, com_x: float = 0.0) -> np.ndarray:
    """``lam * beta`` with the stance ankle ``beta_1`` re-chosen so that the COM stays at world
    x ``com_x`` over the reference foot standing flat at the origin (lam in [0, 1]): a pose
    between ``beta`` and the stretched one (all zero)."""
    from scipy.optimize import brentq

    b = lam * np.asarray(beta, float)

    def f(b1):
        bb = b.copy()
        bb[0] = b1
        return pose(np.concatenate([[0.0, 0.0, 0.0], bb])).com[0] - com_x

    lo, hi = b[0] - 1.0, b[0] + 1.0
    try:
        b[0] = brentq(f, lo, hi, xtol=1e-12)
    except ValueError:
        raise ValueError(f"no balanced pose at lam = {lam}; lower the bend of beta") from None
    return b


def stepover_poses(
    step: float = 0.16,
    lift: float = 0.015,
    press: float = 0.005,
    swing_lams=(0.5,),
    com_start: float = 0.0,
    n_shift: int = 3,
) -> dict[str, np.ndarray]:
    """Key poses (each (5,), rad) of a stepover from the reference foot onto the opposite one.

    Frame: the reference foot flat at the origin. ``start``: the swing (opposite) foot flat,
    ``lift`` m above the ground, ``step`` m left of the stance foot, the COM at x = com_start;
    ``swing``: balanced intermediate poses (:func:`balanced_scaling`) down to the stretched
    pose (all zero) and their mirror images after it; ``land``: the mirror image of the start
    but with the swing foot ``press`` m below the ground (so it does touch down) at x =
    ``+step``, the COM still over the reference foot; ``shift``: both feet where they landed,
    the COM moved over the new stance foot (a weight shift in double support); ``end``: the
    old stance foot lifted by ``lift`` (``swap(start)``: the start seen from the new stance
    foot). Assumption: the feet do not collide with each other (true of the model: robot geoms
    touch only the floor), so the feet may overlap in x.
    """
    start = standing_pose(-step, lift, com_x=com_start)
    pre = [balanced_scaling(start, lam, com_start) for lam in swing_lams]
    swing = pre + [np.zeros(5)] + [-p for p in reversed(pre)]
    land = standing_pose(step, -press, com_x=-com_start, guess=-start)
    # the weight shift by continuation (feet fixed, the COM moved in n_shift stages), so that
    # consecutive key poses are close and the half-cosine legs nearly keep the feet in place
    shift = []
    g = land
    for c in np.linspace(-com_start, step, n_shift + 1)[1:]:
        g = standing_pose(step, -press, com_x=c, guess=g)
        shift.append(g)
    end = swap(start)
    return {"start": start, "swing": swing, "land": land, "shift": shift, "end": end}


def dynamic_stepover_poses(
    step: float = 0.12,
    lift: float = 0.013,
    press: float = 0.002,
    swing_lam: float = 0.7,
    n_shift: int = 2,
    lam_tall: float = 0.76,
    a_hip: float = 0.09,
    a_knee: float = -0.29,
    hover: float | None = 0.015,
) -> dict:
    """Key poses (each (5,), rad) of the dynamic stepover of ``scenarios/stepover.toml``.

    The swing of :func:`stepover_poses` (one balanced pose at ``swing_lam`` on either side of
    the stretched pose, the landing ``press`` m below the ground, a weight shift of
    ``n_shift`` stages in double support). ``hover`` (unless None): the swing foot flat
    ``hover`` m above its landing spot, the COM over the stance foot, the pose before the
    landing, so that the swing foot comes down nearly vertically and lands flat (a foot that
    arrives sliding on one edge makes a grazing touch: the rigid contact holds it, MuJoCo's
    soft contact sends it back up, docs/validation.md). Then, on the new stance
    foot: ``end`` lifts the
    old foot by ``lift`` (COM over the new foot); ``tall`` rises towards the stretched pose
    (:func:`balanced_scaling` of that pose by ``lam_tall``, seen from the new foot: 1 keeps
    it, 0 is stretched); ``osc`` is the pair ``tall +- d`` with ``d = (0, -a_knee, a_hip,
    a_knee, 0)`` in the new stance foot's joint order (``swap``), the post-landing swing of
    the old foot and the upper body that the scenario repeats (a cosine). Statically every
    key pose keeps the COM over the stance foot; dynamically the repeated swing pushes the
    ZMP past the new foot's edges, which only the ZMP filter prevents (paper sec. 3.2).
    """
    P = stepover_poses(step=step, lift=lift, press=press, swing_lams=(swing_lam,), n_shift=n_shift)
    base = standing_pose(-step, lift, com_x=0.0)  # in the new stance foot's frame
    tall = balanced_scaling(base, lam_tall, 0.0)
    d = np.array([0.0, -a_knee, a_hip, a_knee, 0.0])
    if hover is not None:
        P["hover"] = standing_pose(step, hover, com_x=0.0, guess=P["land"])
    P["end"] = swap(base)
    P["tall"] = swap(tall)
    P["osc"] = [swap(tall + d), swap(tall - d)]
    return P


def dynamic_stepover_table(
    poses: dict,
    swing_time: float = 2.39,
    shift_time: float = 0.31,
    lift_time: float = 0.14,
    rise_time: float = 0.2,
    osc_time: float = 0.71,
    t_start: float = 0.2,
    descent_time: float = 0.2,
    shift_weights: tuple | None = None,
    osc_weights: tuple = (0.5, 1.0, 1.0),
) -> dict:
    """The ``[trajectory]`` table of :func:`dynamic_stepover_poses`: swing legs sharing
    ``swing_time`` (ending at ``hover`` when the poses have it, then the descent onto the
    landing pose in ``descent_time``), shift legs sharing ``shift_time`` (in the proportions
    ``shift_weights``, one per shift pose; default equal), the lift, the rise, then the swing
    ``tall -> osc[0] -> osc[1] -> osc[0]`` (legs of ``osc_time`` times ``osc_weights``: by
    default a half leg from ``tall``, then full ones), the last two repeated for ever
    (``loop_from``). Times in s."""
    hover = "hover" in poses
    legs = [poses["start"], *poses["swing"], poses["hover"] if hover else poses["land"]]
    n_sw = len(legs) - 1
    shift = list(poses["shift"])
    allp = (
        legs
        + ([poses["land"]] if hover else [])
        + shift
        + [poses["end"], poses["tall"], poses["osc"][0], poses["osc"][1], poses["osc"][0]]
    )
    w = [1.0] * len(shift) if shift_weights is None else [float(x) for x in shift_weights]
    if len(w) != len(shift) or len(osc_weights) != 3:
        raise ValueError(
            f"shift_weights needs {len(shift)} numbers (one per shift pose) and osc_weights 3, "
            f"got {len(w)} and {len(osc_weights)}"
        )
    dur = (
        [swing_time / n_sw] * n_sw
        + ([descent_time] if hover else [])
        + [shift_time * x / sum(w) for x in w]
        + [lift_time, rise_time]
        + [osc_time * float(x) for x in osc_weights]
    )
    return {
        "poses": [list(map(float, p)) for p in allp],
        "durations": [float(x) for x in dur],
        "t_start": float(t_start),
        "loop_from": len(allp) - 3,
    }


# --------------------------------------------------------------------------------------------
# reading a log (pure: arrays of a RolloutLog in, numbers out)


def tilt_alternations(z, foot: str = "opp") -> int:
    """How often the tilted side of one foot alternates, left <-> right, in the mode sequence
    ``z`` (N,) (flat, flight and double support in between are skipped): for ``"opp"`` the
    changes between z = 4 and z = 6, for ``"ref"`` between z = 1 and z = 3."""
    z = np.asarray(z)
    a, b = (4, 6) if foot == "opp" else (1, 3)
    seq = z[(z == a) | (z == b)]
    return int(np.count_nonzero(np.diff(seq) != 0)) if seq.size else 0


def landing_time(t, z) -> float:
    """Time (s) of the first touchdown of the opposite foot (first row with it touching:
    double support or z = 4..6) after the start; NaN if it never lands. ``t``, ``z``: (N,)."""
    z = np.asarray(z)
    idx = np.flatnonzero((z == DOUBLE_SUPPORT) | (z >= 4))
    return float(np.asarray(t)[idx[0]]) if idx.size else math.nan


# --------------------------------------------------------------------------------------------
# scenario files


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "inf" if v == math.inf else repr(round(v, 6) if abs(v) > 1e-12 else 0.0)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        items = [_toml_value(x) for x in v]
        if v and isinstance(v[0], (list, tuple, np.ndarray)):
            return "[\n  " + ",\n  ".join(items) + ",\n]"
        return "[" + ", ".join(items) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(data: dict, comment: str = "") -> str:
    """A scenario dict (as :func:`tiltbot_mj.sim.scenario.from_dict` takes it) as TOML text;
    ``None`` values are left out (they mean the default)."""
    lines = [f"# {c}" if c else "#" for c in comment.splitlines()] if comment else []
    for k, v in data.items():
        if not isinstance(v, dict) and v is not None:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"]
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(lines) + "\n"

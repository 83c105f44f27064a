"""What a joint plan asks of the ground: the contact force and ZMP of exact tracking.

A key-pose plan (:class:`tiltbot_mj.control.trajectories.CosineBlendTrajectory`) prescribes
``beta_d(t)``; whether a stance foot can carry it is a question of dynamics, which the plan's
kinematics do not answer. With the stance foot held flat and still (its three flat-foot
constraints, eq. (4): sole centre fixed, sole angle 0) and the joints following the plan exactly
(``beta = beta_d``, ``beta_dot = beta_dot_d``, ``beta_ddot = beta_ddot_d``), the unactuated rows
of the equations of motion give the contact wrench, affine in the joint accelerations: the
coefficients of the paper's eq. (7), computed by :class:`tiltbot_mj.control.zmp_filter.ZmpFilter`
(the ZMP filter's own prediction). Evaluated at the plan's accelerations they give

- ``f_y``: the vertical force the foot must carry, N. ``f_y <= 0`` means the plan itself asks
  the ground to pull: a take-off is planned (the foot leaves the ground whatever the contact
  model).
- ``zmp``: where the ground's reaction must act, world x relative to the sole centre, m. Beyond
  ``+-half_foot`` the plan needs a moment a flat foot cannot give: the foot tilts about that
  edge unless the ZMP filter (sec. 3.2) changes the accelerations.

Assumptions, where they are used: the other foot carries nothing (single support; in double
support the figures describe the stance foot alone carrying everything); tracking is exact
(the computed-torque law of sec. 3.1 achieves it while the foot stays flat); the stance foot's
place on the floor does not matter (gravity is uniform, the floor flat), so the foot is put at
the origin; half-cosine legs have their largest accelerations at the key poses (the
acceleration jumps there), so a leg's extremes are sampled at its ends too.

Frames: world (x, z), angles CCW in the x-z plane (docs/conventions.md); ``stance`` 0 is the
reference foot, 1 the opposite foot.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from tiltbot_mj.control.zmp_filter import ZmpFilter

STANCES = (0, 1)
STANCE_NAMES = ("ref", "opp")
_SOLES = ("ref_sole", "opp_sole")
_SAMPLES_PER_LEG = 41
# How far (m) the other foot's lowest sole edge must be above the floor for a leg to count as
# single support in :meth:`Planner.stance` (below it: both feet down, double support).
STANCE_CLEARANCE = 0.005


@dataclasses.dataclass(frozen=True)
class PlannedContact:
    """The stance foot's load along a plan (module docstring).

    Attributes:
      t: (N,) times, s.
      f_y: (N,) vertical ground force on the stance foot, N.
      zmp: (N,) ZMP, world x relative to the stance sole centre, m (NaN where ``f_y <= 0``).
      weight: the robot's weight ``M g``, N.
      half_foot: half the sole's length, m (the flat foot's ZMP must lie in ``+-half_foot``).
      f_x: (N,) horizontal ground force on the stance foot (world +x), N.
    """

    t: np.ndarray
    f_y: np.ndarray
    zmp: np.ndarray
    weight: float
    half_foot: float
    f_x: np.ndarray

    def load(self) -> np.ndarray:
        """(N,) ``f_y / (M g)``: 1 at rest, 0 at the edge of a take-off."""
        return self.f_y / self.weight

    def friction(self) -> np.ndarray:
        """(N,) ``|f_x| / f_y``: the least friction coefficient with which the sole does not
        slide (Coulomb); ``inf`` where the foot is unloaded (``f_y <= 0``)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.f_y > 0, np.abs(self.f_x) / self.f_y, np.inf)


class Planner:
    """Evaluates :class:`PlannedContact` for a model (one ``MjData`` reused; not thread-safe).

    Args:
      model: a compiled tiltbot model (docs/model.md): its masses, inertias and sole sites.
    """

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self.filter = ZmpFilter(model, margin=0.0)
        self._soles = tuple(model.site(n).id for n in _SOLES)
        self.weight = float(np.sum(model.body_mass) * np.linalg.norm(model.opt.gravity))
        d = self.data
        self.set_state(np.zeros(5), np.zeros(5), 0)
        e = [d.site_xpos[i] for i in self.filter.sites.edges[0]]
        self.half_foot = 0.5 * float(np.linalg.norm(e[1] - e[0]))

    def set_state(self, beta, beta_dot, stance: int) -> mujoco.MjData:
        """Put the robot in joint state ``(beta, beta_dot)`` (each (5,), rad, rad/s) with foot
        ``stance`` flat at the world origin and still; returns the (forwarded) ``MjData``."""
        if stance not in STANCES:
            raise ValueError(
                f"stance must be 0 (reference foot) or 1 (opposite foot), got {stance!r}"
            )
        beta, beta_dot = (np.asarray(a, dtype=float) for a in (beta, beta_dot))
        if beta.shape != (5,) or beta_dot.shape != (5,):
            raise ValueError(
                f"beta and beta_dot must have shape (5,), got {beta.shape} and "
                f"{beta_dot.shape}; pass the five joint angles and rates"
            )
        m, d = self.model, self.data
        site = self._soles[stance]
        # qpos = (x slide, z slide, hinge alpha, beta1..beta5) of the base on the reference foot
        d.qpos[:] = 0.0
        d.qpos[3:] = beta
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        # the whole robot turns with alpha, so alpha = -(the foot's angle at alpha = 0) flattens it
        R = d.site_xmat[site].reshape(3, 3)
        d.qpos[2] = -np.arctan2(R[2, 0], R[0, 0])
        mujoco.mj_kinematics(m, d)
        d.qpos[:2] -= d.site_xpos[site][[0, 2]]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, site)
        J = np.vstack([jp[0], jp[2], jr[1]])  # sole centre x, z velocity and its angle rate
        d.qvel[3:] = beta_dot
        d.qvel[:3] = np.linalg.solve(J[:, :3], -J[:, 3:] @ beta_dot)
        mujoco.mj_forward(m, d)
        return d

    def stance(self, beta) -> str:
        """Which foot pose ``beta`` (5,) stands on: ``"ref"`` if, with the reference foot flat on
        the floor, the opposite foot's lowest edge is more than :data:`STANCE_CLEARANCE` above
        it; ``"opp"`` the same the other way round; ``"both"`` otherwise (double support, or
        a foot on the floor but tilted)."""
        for stance, name in zip(STANCES, STANCE_NAMES):
            d = self.set_state(beta, np.zeros(5), stance)
            other = self.filter.sites.edges[1 - stance]
            if min(d.site_xpos[i][2] for i in other) > STANCE_CLEARANCE:
                return name
        return "both"

    def contact(self, trajectory, t, stance: int) -> PlannedContact:
        """The stance foot's :class:`PlannedContact` at the times ``t`` ((N,), s) of a plan
        (any callable ``t -> (beta, beta_dot, beta_ddot)``, each (5,))."""
        t = np.asarray(t, float).reshape(-1)
        f_x, f_y, zmp = np.empty(len(t)), np.empty(len(t)), np.empty(len(t))
        for i, ti in enumerate(t):
            b, bd, bdd = trajectory(float(ti))
            d = self.set_state(b, bd, stance)
            c = self.filter.coefficients(d, stance=stance)
            f_y[i] = c.normal_force(bdd)
            zmp[i] = c.zmp(bdd) - d.site_xpos[self._soles[stance]][0]
            L, l0 = self.filter.wrench(d, stance)
            f_x[i] = L[0] @ bdd + l0[0]
        return PlannedContact(t, f_y, zmp, self.weight, self.half_foot, f_x)


def leg_times(trajectory, samples: int = _SAMPLES_PER_LEG) -> list[np.ndarray]:
    """Sample times (s) of each leg of a key-pose plan, its ends included: a list of K arrays
    of ``samples`` times. The ends are moved 1 us inside the leg, so that each belongs to it
    (the acceleration jumps at a key pose). One cycle of a periodic plan."""
    times = trajectory.t_start + np.concatenate([[0.0], np.cumsum(trajectory.durations)])
    eps = 1e-6
    return [np.linspace(a + eps, b - eps, samples) for a, b in zip(times[:-1], times[1:])]


def leg_series(
    model: mujoco.MjModel, trajectory, samples: int = _SAMPLES_PER_LEG
) -> list[tuple[str, dict]]:
    """Per leg of a key-pose plan (:func:`leg_times`): ``(stance, {"ref": PlannedContact,
    "opp": PlannedContact})``, ``stance`` being :meth:`Planner.stance` at the leg's middle
    (``"ref"``, ``"opp"`` or ``"both"``) and each :class:`PlannedContact` that foot held flat."""
    planner = Planner(model)
    out = []
    for ts in leg_times(trajectory, samples):
        stance = planner.stance(trajectory(float(ts[len(ts) // 2]))[0])
        feet = {n: planner.contact(trajectory, ts, s) for s, n in zip(STANCES, STANCE_NAMES)}
        out.append((stance, feet))
    return out


def leg_table(model: mujoco.MjModel, trajectory, samples: int = _SAMPLES_PER_LEG) -> list[dict]:
    """Per leg of a key-pose plan and per stance foot: the least load ``f_y / (M g)`` and the
    ZMP's range relative to the sole centre (m), with ``take_off`` (least load <= 0) and
    ``tilt`` (the ZMP beyond a sole edge where the foot is loaded): :func:`table_of` the
    plan's :func:`leg_series`."""
    return table_of(leg_series(model, trajectory, samples))


def table_of(series: list[tuple[str, dict]], mu: float | None = None) -> list[dict]:
    """The rows of :func:`leg_table` from a plan's :func:`leg_series`: one dict per leg with
    ``leg``, ``t0``, ``t1`` (s), ``stance`` (``"ref"``, ``"opp"`` or ``"both"``) and, for
    ``"ref"`` and ``"opp"`` (the foot standing), ``{"min_load", "zmp_min", "zmp_max",
    "friction", "take_off", "tilt"}``; ``friction`` is the largest ``|f_x| / f_y`` where the foot
    is loaded (the least friction coefficient that holds it; NaN if never loaded). With the
    floor's friction coefficient ``mu`` each also gets ``slip``: ``friction > mu`` (the sole
    slides unless the floor grips harder)."""
    rows = []
    for k, (stance, feet) in enumerate(series):
        ts = feet["ref"].t
        row = {"leg": k, "t0": round(float(ts[0]), 6), "t1": round(float(ts[-1]), 6)}
        row["stance"] = stance
        for name, pc in feet.items():
            loaded = pc.f_y > 0
            z = pc.zmp[loaded]
            lo = float(z.min()) if z.size else float("nan")
            hi = float(z.max()) if z.size else float("nan")
            need = pc.friction()[loaded]
            row[name] = {
                "min_load": float(pc.load().min()),
                "zmp_min": lo,
                "zmp_max": hi,
                "friction": float(need.max()) if need.size else float("nan"),
                "take_off": bool(not loaded.all()),
                "tilt": bool(z.size and (lo < -pc.half_foot or hi > pc.half_foot)),
            }
            if mu is not None:
                row[name]["slip"] = bool(need.size and need.max() > mu)
        rows.append(row)
    return rows


def least_load(rows: list[dict]) -> float:
    """The least load ``f_y / (M g)`` that the legs of :func:`leg_table` ``rows`` ask of the foot
    they stand on, legs in double support (``stance == "both"``) left out; ``inf`` without
    single-support legs. At or below 0: a take-off is planned."""
    loads = [r[r["stance"]]["min_load"] for r in rows if r["stance"] != "both"]
    return float(min(loads)) if loads else float("inf")


__all__ = [
    "PlannedContact",
    "Planner",
    "leg_times",
    "leg_series",
    "leg_table",
    "table_of",
    "least_load",
    "STANCES",
    "STANCE_NAMES",
]

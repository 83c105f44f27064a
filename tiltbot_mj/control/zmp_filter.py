"""The ZMP prediction and the ZMP filter of the paper (section 3.2, eqs. (7)-(10)).

ZMP prediction, eq. (7). With the stance foot held (its 3 flat-foot constraints: world x, z
velocity of its sole centre and its CCW angle rate, see :mod:`tiltbot_mj.control.controller`),
the unactuated rows of the equations of motion give the constraint forces ``lam`` affine in the
joint accelerations ``beta_dd``, independent of the torques::

    a   = -Jc_a^-1 (Jc_b beta_dd + Jcdot qd)
    lam = Jc_a^-T (M_aa a + M_ab beta_dd + bias_a) = L beta_dd + l_0

``f_y = lam[1]`` is the vertical force and ``mu_z = lam[2] + s_x lam[1] - s_z lam[0]`` the CCW
moment of the contact wrench about the world origin (``s`` the sole centre), so that the ZMP on
the ground z = 0 is ``p_zmp = mu_z / f_y`` as in (7) (:class:`ZmpCoefficients`).

ZMP filter, eqs. (8)-(10), with the typo of (9) fixed (docs/conventions.md): on the violated bound
``b`` (``b_lower`` = b_* or ``b_upper`` = b^*), ``A beta_dd = rhs`` with
``A_i = mu_z,i - b f_y,i`` and ``rhs = b f_y,0 - mu_z,0``; the correction closest to the nominal
``beta_dd_n`` is ``beta_dd_c = A^# rhs + (I - A^# A) beta_dd_n``, ``A^# = A^T / (A A^T)``.
The "ankle" variant solves the same equation with only the stance ankle's acceleration free.

Unloading (decided here; the paper is silent). If the nominal accelerations give a predicted
normal force ``f_y <= 0`` the ZMP is undefined and (8)-(9) lose their meaning: ``mu_z = b f_y``
with ``f_y <= 0`` puts a formal ZMP on the bound while the foot still leaves the ground. Such a
command is a take-off, a transition the paper governs by ``f_y`` alone (section 2.3; its stepover
has a ballistic phase). The filter therefore passes the nominal accelerations unchanged
(``active`` False, predicted ZMP NaN) and leaves the take-off to happen. The same applies when
a correction would itself unload the foot, or when the free joints cannot move the ZMP
(``A`` restricted to them is zero).

``min_load`` (a share of the robot's weight, default 0) raises that threshold: the filter acts
only while the predicted normal force exceeds ``min_load * M g``. Held on its bound while the
load fades to zero, the ZMP stays inside the sole and both edges unload together, so that the
take-off is a simultaneous release of two edges, which a rigid and a soft contact resolve
differently (the rigid foot tilts onto one edge first, MuJoCo's lifts flat; docs/validation.md).
Below ``min_load`` the nominal accelerations take the ZMP to the edge first: the foot tilts, then
takes off from that edge.

Implementation: the formulas are compiled once, in :mod:`tiltbot_mj.control._kernels`
(``stance_coefficients``, ``foot_bounds``, ``predicted_zmp``, ``correct``), which the
controller's per-step kernel uses too; :class:`ZmpFilter` validates its arguments and calls them.

Ground, frames: the ground is z = 0; all points are world (x, z); angles and moments are CCW in
the x-z plane (about world -y, the axis of every hinge).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import mujoco
import numpy as np

from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.control import _kernels
from tiltbot_mj.model.mjcf import check_model

NQ = 8
NU = 5
VARIANTS = ("all", "ankle")
_ANKLES = (0, 4)  # the stance ankle's joint index (beta1 / beta5) for the ref / opp foot


def _array(name: str, value, shape: tuple) -> np.ndarray:
    """``value`` as a finite float array of ``shape``; one-line TypeError / ValueError."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be an array of numbers of shape {shape}, got {type(value).__name__}"
        ) from None
    if a.shape != shape:
        raise ValueError(
            f"{name} must have shape {shape}, got {a.shape}; pass {name} for the "
            "8 coordinates (xi, eta, alpha, beta1..beta5) or 5 joints as documented"
        )
    # a finite a.a has no NaN or inf in a (it is only the quick test: huge finite values
    # overflow it and get the elementwise one)
    if not (math.isfinite(a.dot(a)) or np.isfinite(a).all()):
        raise ValueError(f"{name} must be finite, got NaN or inf; check the state or the model")
    return a


class FootSites(NamedTuple):
    """Site ids of the feet: ``sole`` (ref, opp) sole centres, ``edges`` ((ref neg, ref pos),
    (opp neg, opp pos)) sole edges at the foot's local -x / +x ends."""

    sole: tuple[int, int]
    edges: tuple[tuple[int, int], tuple[int, int]]

    @classmethod
    def of(cls, model: mujoco.MjModel) -> FootSites:
        return cls(
            (model.site("ref_sole").id, model.site("opp_sole").id),
            (
                (model.site("ref_edge_neg").id, model.site("ref_edge_pos").id),
                (model.site("opp_edge_neg").id, model.site("opp_edge_pos").id),
            ),
        )


class ZmpCoefficients(NamedTuple):
    """Eq. (7): ``p_zmp = (mu_z0 + mu_zi . beta_dd) / (f_y0 + f_yi . beta_dd)``.

    Attributes:
      f_y0: vertical ground force at ``beta_dd = 0``, N.
      f_yi: (5,) its sensitivities to the joint accelerations, N s^2/rad.
      mu_z0: CCW moment of the ground reaction about the world origin at ``beta_dd = 0``, N m.
      mu_zi: (5,) its sensitivities, N m s^2/rad.
    """

    f_y0: float
    f_yi: np.ndarray
    mu_z0: float
    mu_zi: np.ndarray

    def normal_force(self, beta_dd: np.ndarray) -> float:
        """Predicted vertical force on the stance foot, N, for joint accelerations (5,)."""
        bdd = _array("beta_dd", beta_dd, (NU,))
        return float(_kernels.call(_kernels.affine, float(self.f_y0), self._vec(self.f_yi), bdd))

    def zmp(self, beta_dd: np.ndarray) -> float:
        """Predicted ZMP (world x, m) for (5,) joint accelerations; NaN if ``f_y <= 0``."""
        bdd = _array("beta_dd", beta_dd, (NU,))
        return float(
            _kernels.call(
                _kernels.predicted_zmp,
                float(self.f_y0),
                self._vec(self.f_yi),
                float(self.mu_z0),
                self._vec(self.mu_zi),
                bdd,
            )
        )

    @staticmethod
    def _vec(a) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=float)


@dataclasses.dataclass(frozen=True)
class Correction:
    """Outcome of :meth:`ZmpFilter.correct_full`.

    Attributes:
      beta_dd: (5,) the accelerations to command, rad/s^2.
      active: the nominal accelerations were replaced.
      bound: the bound the ZMP was put on (world x, m), NaN if not active.
      zmp_nominal: predicted ZMP of the nominal accelerations, NaN if undefined.
      unloading: the nominal (or corrected) accelerations give ``f_y <= min_load * M g``.
    """

    beta_dd: np.ndarray
    active: bool
    bound: float
    zmp_nominal: float
    unloading: bool


def _stance_index(stance) -> int:
    if stance in ("ref", 0):
        return 0
    if stance in ("opp", 1):
        return 1
    raise ValueError(f"stance must be 'ref', 'opp' or None, got {stance!r}")


def _check_data(data) -> None:
    if not isinstance(data, mujoco.MjData):
        raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")


class ZmpFilter:
    """The paper's corrective controller, eqs. (7)-(10), for either foot standing.

    Args:
      model: a compiled tiltbot model.
      margin: distance (m) of the security interval [b_*, b^*] inside the stance foot's edges,
        ``0 <= margin < foot length / 2``.
      variant: ``"all"`` (minimum-norm change of all five joint accelerations, eq. (10)) or
        ``"ankle"`` (only the stance ankle: beta1 when the reference foot stands, beta5 when the
        opposite one does).
      min_load: the filter acts only while the predicted normal force exceeds this share of the
        robot's weight, ``0 <= min_load < 1`` (module docstring, "Unloading").

    ``margin``, ``variant`` and ``min_load`` may be set later (validated the same way); a
    :class:`~tiltbot_mj.control.Controller` using this filter follows the change from its next
    step on.

    Every method reads ``data`` as left by ``mj_forward`` or ``mj_step1`` (kinematics, the mass
    matrix and ``qfrc_bias`` current). ``stance`` is ``"ref"``, ``"opp"`` or ``None``: with
    ``None`` the contacts of ``data`` are classified (this needs the constraint forces, i.e.
    ``mj_forward`` or ``mj_step``, not ``mj_step1``) and in flight or double support there is no
    stance foot: ``bounds`` gives NaNs, ``predict`` NaN and ``correct`` passes the nominal
    accelerations through.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        margin: float = 0.02,
        variant: str = "all",
        min_load: float = 0.0,
    ):
        check_model(model)
        self.model = model
        self.sites = FootSites.of(model)
        self._half_foot = 0.5 * float(
            np.linalg.norm(model.site("ref_edge_pos").pos - model.site("ref_edge_neg").pos)
        )
        # N: the robot's weight M g (the world body has no mass)
        self._weight = float(model.body_mass.sum() * np.linalg.norm(model.opt.gravity))
        self.revision = 0  # counts the changes of the settings (a controller repacks)
        self.margin = margin
        self.variant = variant
        self.min_load = min_load
        self._classifier = None
        self._M = np.zeros((NQ, NQ))

    def _checked(self, name, value):
        if name == "variant":
            if value not in VARIANTS:
                raise ValueError(f"variant must be one of {VARIANTS}, got {value!r}")
            return value
        if name == "min_load":
            try:
                share = float(value)
            except (TypeError, ValueError):
                raise TypeError(
                    f"min_load must be a number (a share of the weight), got {type(value).__name__}"
                ) from None
            if not (math.isfinite(share) and 0.0 <= share < 1.0):
                raise ValueError(f"min_load must be in [0, 1) (a share of the weight), got {value}")
            return share
        try:
            margin = float(value)
        except (TypeError, ValueError):
            raise TypeError(f"margin must be a number (m), got {type(value).__name__}") from None
        half = self._half_foot
        if not (math.isfinite(margin) and 0.0 <= margin < half):
            raise ValueError(f"margin must be in [0, {half:g}) m (half the foot), got {value}")
        return margin

    # Settings a controller packs for its kernel: setting one (validated) counts a revision.
    def _setting(name, doc):  # noqa: N805 (a helper of the class body)
        attr = "_" + name

        def get(self):
            return getattr(self, attr)

        def set_(self, value):
            setattr(self, attr, self._checked(name, value))
            self.revision += 1

        return property(get, set_, doc=doc)

    margin = _setting("margin", "Distance (m) of [b_*, b^*] inside the stance foot's edges.")
    variant = _setting("variant", '``"all"`` or ``"ankle"``: the joints the correction may change.')
    min_load = _setting("min_load", "Share of the weight below which the filter does not act.")
    del _setting

    @property
    def f_min(self) -> float:
        """The least predicted normal force (N) at which the filter acts: ``min_load * M g``."""
        return self._min_load * self._weight

    def selection(self, foot: int) -> int:
        """The joint the correction may change with ``foot`` (0 ref / 1 opp) standing, or
        ``_kernels.NO_SELECTION`` (all five)."""
        return _kernels.NO_SELECTION if self._variant == "all" else _ANKLES[foot]

    # -- internal paths (validated arguments; M current) --

    def _coefficients(self, data, foot: int, M: np.ndarray) -> ZmpCoefficients:
        f_yi = np.empty(NU)
        mu_zi = np.empty(NU)
        held = self._held(data, foot, M)
        f_y0, mu_z0 = _kernels.call(_kernels.stance_coefficients, *held, f_yi, mu_zi)
        return ZmpCoefficients(float(f_y0), f_yi, float(mu_z0), mu_zi)

    def _held(self, data, foot: int, M: np.ndarray) -> tuple:
        """The held-foot kernels' leading arguments (``stance_coefficients``,
        ``stance_wrench``): the foot, its sole site, ``M`` and ``data``'s arrays."""
        sole = self.sites.sole[foot]
        return foot, sole, M, data.qfrc_bias, data.qvel, data.xanchor, data.site_xpos

    def _bounds(self, data, foot: int) -> tuple[float, float]:
        i0, i1 = self.sites.edges[foot]
        lo, hi = _kernels.call(_kernels.foot_bounds, data.site_xpos, i0, i1, self._margin)
        return float(lo), float(hi)

    def _foot(self, data, stance) -> int | None:
        if stance is not None:
            return _stance_index(stance)
        if self._classifier is None:
            self._classifier = ContactClassifier(self.model)
        s = self._classifier.classify(data).stance
        return None if s is None else _stance_index(s)

    def _prepare(self, data):
        _check_data(data)
        mujoco.mj_fullM(self.model, data, self._M)
        return self._M

    # -- public API --

    def bounds(self, data: mujoco.MjData, stance=None) -> tuple[float, float]:
        """``(b_lower, b_upper)``: world x of the stance foot's edges moved ``margin`` inwards."""
        _check_data(data)
        foot = self._foot(data, stance)
        if foot is None:
            return math.nan, math.nan
        return self._bounds(data, foot)

    def wrench(self, data: mujoco.MjData, stance) -> tuple[np.ndarray, np.ndarray]:
        """The held stance foot's contact wrench, affine in the joint accelerations:
        ``lam = L @ beta_dd + l0`` with ``lam = (f_x, f_y, mu)``, the ground's force on the
        foot (world x and z, N) and its CCW moment about the sole centre (N m), the foot held
        flat as in :meth:`coefficients` (whose ``f_y`` is row 1). Returns ``(L (3, 5), l0
        (3,))``. ``stance``: ``"ref"``/``"opp"`` or 0/1."""
        if stance is None:
            raise ValueError("wrench needs the held foot: stance 'ref' or 'opp' (0 or 1)")
        M = self._prepare(data)
        foot = _stance_index(stance)
        L, l0 = np.empty((3, NU)), np.empty(3)
        _kernels.call(_kernels.stance_wrench, *self._held(data, foot, M), L, l0)
        return L, l0

    def coefficients(self, data: mujoco.MjData, stance=None) -> ZmpCoefficients | None:
        """Eq. (7) coefficients with the stance foot held; ``None`` without a stance foot."""
        M = self._prepare(data)
        foot = self._foot(data, stance)
        if foot is None:
            return None
        return self._coefficients(data, foot, M)

    def predict(self, data: mujoco.MjData, beta_dd: np.ndarray, stance=None) -> float:
        """ZMP (world x, m) that joint accelerations (5,) would give with the stance foot held.

        NaN if they unload the foot (predicted ``f_y <= 0``) or without a stance foot.
        """
        bdd = _array("beta_dd", beta_dd, (NU,))
        coef = self.coefficients(data, stance)
        return math.nan if coef is None else coef.zmp(bdd)

    def correct_full(
        self, data: mujoco.MjData, beta_dd_nominal: np.ndarray, stance=None
    ) -> Correction:
        """Like :meth:`correct`, returning the whole :class:`Correction`."""
        bn = _array("beta_dd_nominal", beta_dd_nominal, (NU,))
        M = self._prepare(data)
        foot = self._foot(data, stance)
        if foot is None:
            return Correction(bn, False, math.nan, math.nan, False)
        c = self._coefficients(data, foot, M)
        b_lower, b_upper = self._bounds(data, foot)
        v = np.empty(NU)
        active, bound, p_n, unloading = _kernels.call(
            _kernels.correct,
            c.f_y0,
            c.f_yi,
            c.mu_z0,
            c.mu_zi,
            bn,
            b_lower,
            b_upper,
            self.selection(foot),
            self.f_min,
            v,
        )
        return Correction(
            v if active else bn, bool(active), float(bound), float(p_n), bool(unloading)
        )

    def correct(
        self, data: mujoco.MjData, beta_dd_nominal: np.ndarray, stance=None
    ) -> tuple[np.ndarray, bool]:
        """``(beta_dd, active)``: the nominal accelerations (5,), or if their ZMP leaves
        [b_*, b^*] the minimum-norm ones that put it on the violated bound (eq. (10))."""
        c = self.correct_full(data, beta_dd_nominal, stance)
        return c.beta_dd, c.active


__all__ = ["ZmpFilter", "ZmpCoefficients", "Correction", "FootSites", "VARIANTS"]

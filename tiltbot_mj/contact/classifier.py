"""Contact modes: each foot's state from MuJoCo's contacts, and the robot's mode z.

Foot states (docs/conventions.md): ``"none"``, ``"flat"``, ``"left"``, ``"right"``; "left" is the
sole edge with the smaller world x at the moment of contact. The robot's mode ``z`` follows the
conventions' table:

====  ==============  ==============
z     reference foot  opposite foot
====  ==============  ==============
0     none            none
1     right           none
2     flat            none
3     left            none
4     none            right
5     none            flat
6     none            left
====  ==============  ==============

Both feet touching is outside the paper's seven modes: ``z`` is then ``None`` and the two foot
states tell what it is.

How a foot's state is read: every active foot-floor contact whose normal force exceeds
``force_threshold`` is assigned to the sole edge it is nearest to, by the sign of its position
along the foot's local x axis (MuJoCo puts up to two corner contacts on each edge of a box, one
per side in y). Contacts on both edges mean flat; contacts on one edge mean tilted about it.
Contacts of the foot's top face (a foot turned over), of a link's capsule or of a knee's or the
hip's disc (``FALL_GEOMS``, the shapes of ``FallGeometry``) are ``ground_contact`` (a fall),
not a foot state. A foot tilted about one edge is "left" when that edge's world x is smaller
than the other edge's, else "right".

The rules are evaluated by one compiled kernel (:func:`tiltbot_mj.contact._kernels.classify_code`);
a readable Python reference of them lives in the tests (tests/reference_contact.py).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from tiltbot_mj.contact import _kernels
from tiltbot_mj.model.mjcf import FALL_GEOMS, check_model

FOOT_STATES = ("none", "flat", "left", "right")

_Z_TABLE = {
    ("none", "none"): 0,
    ("right", "none"): 1,
    ("flat", "none"): 2,
    ("left", "none"): 3,
    ("none", "right"): 4,
    ("none", "flat"): 5,
    ("none", "left"): 6,
}

# Feet states for each z (the inverse of the table above).
Z_FEET = {z: feet for feet, z in _Z_TABLE.items()}


def mode_from_feet(ref: str, opp: str) -> int | None:
    """The mode z for the two foot states, ``None`` when both feet touch (double support)."""
    if ref not in FOOT_STATES or opp not in FOOT_STATES:
        raise ValueError(f"foot states must be one of {FOOT_STATES}, got {ref!r}, {opp!r}")
    return _Z_TABLE.get((ref, opp))


@dataclasses.dataclass(frozen=True)
class ContactState:
    """Contact situation of the robot.

    Attributes:
      z: the paper's mode 0..6, or ``None`` when both feet touch the ground.
      ref, opp: state of the reference and the opposite foot, one of ``FOOT_STATES``.
      ground_contact: a link, a knee's or the hip's disc, or a foot's top face touches the floor
        (the robot has fallen).
    """

    z: int | None
    ref: str
    opp: str
    ground_contact: bool = False

    @property
    def stance(self) -> str | None:
        """``"ref"`` or ``"opp"``: the one foot in contact, ``None`` in flight or double support."""
        if self.z is None or self.z == 0:
            return None
        return "ref" if self.z <= 3 else "opp"


class ContactClassifier:
    """Classifies contacts of one model; ids are looked up once (use it in loops).

    Args:
      model: a compiled tiltbot model.
      force_threshold: contacts whose normal force (N) is at or below this are ignored; the
        default is 1e-3 of the robot's weight.
    """

    def __init__(self, model: mujoco.MjModel, force_threshold: float | None = None):
        check_model(model)
        self.model = model
        self.floor = model.geom("floor").id
        self.foot_geoms = (model.geom("foot_ref").id, model.geom("foot_opp").id)
        self.foot_bodies = (model.body("foot_ref").id, model.body("foot_opp").id)
        # the fall test's geoms (links' capsules, knee and hip discs: FallGeometry)
        self.link_geoms = tuple(model.geom(n).id for n in FALL_GEOMS)
        self.edge_sites = tuple(
            (model.site(f"{p}_edge_neg").id, model.site(f"{p}_edge_pos").id) for p in ("ref", "opp")
        )
        weight = float(np.sum(model.body_mass) * np.linalg.norm(model.opt.gravity))
        self.force_threshold = 1e-3 * weight if force_threshold is None else float(force_threshold)
        # Half the foot's height: a contact above it in the foot frame is on the top face.
        self.sole_tolerance = float(model.body_pos[model.body("link1").id][2]) / 2
        self._elliptic = model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        self._force6 = np.zeros(6)
        # geom id -> 0 reference foot, 1 opposite foot, 2 link, -1 anything else
        self._geom_kind = np.full(model.ngeom, -1, dtype=np.int64)
        self._geom_kind[list(self.foot_geoms)] = (0, 1)
        self._geom_kind[list(self.link_geoms)] = 2
        # the 32 possible results, built once (ContactState is immutable)
        self._states = {
            (r, o, g): ContactState(z=_Z_TABLE.get((r, o)), ref=r, opp=o, ground_contact=g)
            for r in FOOT_STATES
            for o in FOOT_STATES
            for g in (False, True)
        }
        # the same states by the kernel's code (state_ref * 4 + state_opp) * 2 + ground
        self._by_code = tuple(
            self._states[(r, o, g)] for r in FOOT_STATES for o in FOOT_STATES for g in (False, True)
        )
        self._cls = np.concatenate(
            (
                [self.floor, *self.foot_bodies, *self.edge_sites[0], *self.edge_sites[1]],
                self._geom_kind,
            )
        ).astype(np.int64)
        self._views = None

    def normal_forces(self, data: mujoco.MjData) -> np.ndarray:
        """Normal force (N) of each of the ``data.ncon`` contacts, shape ``(ncon,)``."""
        n = data.ncon
        if n == 0:
            return np.zeros(0)
        adr = data.contact.efc_address[:n]
        out = np.zeros(n)
        if self._elliptic:
            ok = adr >= 0
            out[ok] = data.efc_force[adr[ok]]
            return out
        for i in range(n):
            if adr[i] >= 0:
                mujoco.mj_contactForce(self.model, data, i, self._force6)
                out[i] = self._force6[0]
        return out

    def classify(self, data: mujoco.MjData) -> ContactState:
        """The contact state of ``data`` (after ``mj_forward`` or ``mj_step``), decided by the
        compiled :func:`tiltbot_mj.contact._kernels.classify_code` (the rules of the module
        docstring). With an elliptic cone (the model's) the kernel reads the normal forces from
        ``efc_force``; with a pyramidal one they come from :meth:`normal_forces`."""
        n = data.ncon
        if n == 0:
            return self._states[("none", "none", False)]
        views = self._views
        if views is None or views[0] is not data:
            views = self._bind(data)
        con = data.contact
        if self._elliptic:
            adr, force = con.efc_address, data.efc_force
        else:  # contact i's normal force at index i (0 for an inactive contact)
            adr, force = np.arange(n, dtype=con.efc_address.dtype), self.normal_forces(data)
        args = (
            con.geom,
            adr,
            force,
            con.pos,
            views[1],
            views[2],
            views[3],
            self._cls,
            self.force_threshold,
            self.sole_tolerance,
        )
        try:
            code = _kernels.classify_code(*args)
        except _kernels.CACHE_ERRORS:  # the compiled-code cache failed: compile in memory
            _kernels.disable_cache()
            code = _kernels.classify_code(*args)
        return self._by_code[code]

    def _bind(self, data):
        if not isinstance(data, mujoco.MjData):
            raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")
        self._views = (data, data.xpos, data.xmat, data.site_xpos)
        return self._views


def classify(
    model: mujoco.MjModel, data: mujoco.MjData, force_threshold: float | None = None
) -> ContactState:
    """Contact state of the robot in ``data``: ``s.z`` in 0..6 or ``None``, ``s.ref``, ``s.opp``.

    A convenience wrapper around :class:`ContactClassifier`; in a loop, build the classifier once.
    """
    return ContactClassifier(model, force_threshold).classify(data)

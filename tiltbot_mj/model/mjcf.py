"""The MuJoCo model: loading, names and the physical parameters it carries.

Conventions (``docs/conventions.md``): ``q = (xi, eta, alpha, beta1..beta5)`` is ``qpos[0:8]`` and
``qvel[0:8]``; ``ctrl[0:5]`` drives ``beta1..beta5``; the edge sites are ordered
``ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos``.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import pathlib

import mujoco
import numpy as np

from tiltbot_mj.model import paths

JOINT_NAMES = ("xi", "eta", "alpha", "beta1", "beta2", "beta3", "beta4", "beta5")
LINK_NAMES = ("link1", "link2", "link3", "link4")
FOOT_BODIES = ("foot_ref", "foot_opp")
EDGE_SITES = ("ref_edge_neg", "ref_edge_pos", "opp_edge_neg", "opp_edge_pos")
# Collision geoms whose touch of the floor is a fall: the links' capsules and the discs of the
# knees and the hip (joints 2..4), each as large as it is drawn.
JOINT_DISCS = ("joint2", "joint3", "joint4")
FALL_GEOMS = LINK_NAMES + JOINT_DISCS
NQ = 8
NU = 5

# Paper defaults (section 2): used when no model is given.
PAPER_LINK_LENGTH = 0.205
PAPER_LINK_MASS = 0.107
PAPER_FOOT_LENGTH = 0.2
PAPER_FOOT_HEIGHT = 0.00706
PAPER_FOOT_MASS = 0.299
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class Params:
    """Planar parameters of the robot (SI units).

    Attributes:
      link_length, link_mass, link_com, link_inertia: per link, all four equal; ``link_com`` is
        the distance of the centre of mass from the proximal joint along the link, and
        ``link_inertia`` the moment about the hinge axis through the centre of mass.
      foot_length, foot_height, foot_mass, foot_com, foot_inertia: per foot; ``foot_com`` is the
        height of the centre of mass above the sole centre.
      gravity: magnitude of g, pointing to world -z.
    """

    link_length: float = PAPER_LINK_LENGTH
    link_mass: float = PAPER_LINK_MASS
    link_com: float = PAPER_LINK_LENGTH / 2
    link_inertia: float = PAPER_LINK_MASS * PAPER_LINK_LENGTH**2 / 12
    foot_length: float = PAPER_FOOT_LENGTH
    foot_height: float = PAPER_FOOT_HEIGHT
    foot_mass: float = PAPER_FOOT_MASS
    foot_com: float = PAPER_FOOT_HEIGHT / 2
    foot_inertia: float = PAPER_FOOT_MASS * (PAPER_FOOT_LENGTH**2 + PAPER_FOOT_HEIGHT**2) / 12
    gravity: float = GRAVITY

    @property
    def total_mass(self) -> float:
        return 4 * self.link_mass + 2 * self.foot_mass

    @classmethod
    def from_mjmodel(cls, model: mujoco.MjModel) -> Params:
        """Read the planar parameters from a compiled tiltbot model (one source of truth)."""
        check_model(model)
        b = {n: model.body(n).id for n in ("foot_ref", "link1", "link2", "foot_opp")}
        # Link length: distance between consecutive joint frames (link2 sits at link1's tip).
        link_length = float(np.linalg.norm(model.body_pos[b["link2"]]))
        # Foot length: distance between the two edge sites; height: ankle above the sole.
        e0 = model.site("ref_edge_neg").pos
        e1 = model.site("ref_edge_pos").pos
        foot_length = float(np.linalg.norm(e1 - e0))
        foot_height = float(model.body_pos[b["link1"]][2])
        return cls(
            link_length=link_length,
            link_mass=float(model.body_mass[b["link1"]]),
            link_com=float(model.body_ipos[b["link1"]][2]),
            link_inertia=float(_inertia_about_minus_y(model, b["link1"])),
            foot_length=foot_length,
            foot_height=foot_height,
            foot_mass=float(model.body_mass[b["foot_ref"]]),
            foot_com=float(model.body_ipos[b["foot_ref"]][2]),
            foot_inertia=float(_inertia_about_minus_y(model, b["foot_ref"])),
            gravity=float(-model.opt.gravity[2]),
        )


@dataclasses.dataclass(frozen=True)
class FallGeometry:
    """The robot's body as the fall test sees it: points on the links with a radius each.

    A fall is a point coming within its radius of the floor (the point's height <= radius),
    or a foot's top face touching it. Each point is ``(link, s, radius)``: ``link`` 0..3 is
    link1..link4, ``s`` the distance (m) from the link's proximal joint (ankle 1, knee 1, hip,
    knee 2) along it, ``radius`` (m). A straight capsule is its two end points (its lowest
    point is always an end), a disc about the hinge axis is one point at the joint (in the
    plane it is a sphere). The default is the shipped model's: 11 mm discs at the knees and
    the hip, 7 mm capsules over links 2 and 3 and over the knee halves of links 1 and 4. The
    ankle halves are left out: there a link lying flat sits 0.06 mm above a flat sole, and
    MuJoCo's soft contact presses a sole up to about 2 mm into the floor at a landing, which
    would read as a fall in MuJoCo only. A straight link's lowest point is an end, so the
    knee-half capsule touches first only with its ankle below the sole's height (a foot turned
    over, itself a fall).

    ``from_mjmodel`` reads the same points from the model's geoms ``FALL_GEOMS`` (capsules
    and spheres), so MuJoCo's contacts and the hybrid engine's fall events test one shape.
    """

    points: tuple = (
        (0, 0.1025, 0.007),
        (1, 0.0, 0.011),
        (2, 0.0, 0.011),
        (3, 0.0, 0.011),
        (3, 0.1025, 0.007),
    )

    @classmethod
    def from_mjmodel(cls, model: mujoco.MjModel) -> FallGeometry:
        """The points of the geoms ``FALL_GEOMS`` of a compiled tiltbot (a capsule: its two
        ends; a sphere: its centre), a point shared by two links (a joint) counted once with
        the larger radius. ValueError for a fall geom of another type or off its link's axis."""
        check_model(model)
        length = float(np.linalg.norm(model.body_pos[model.body("link2").id]))
        best: dict[tuple[int, float], float] = {}
        for name in FALL_GEOMS:
            g = model.geom(name)
            link = LINK_NAMES.index(model.body(int(g.bodyid[0])).name)
            pos, size = np.asarray(g.pos, float), np.asarray(g.size, float)
            if int(g.type[0]) == mujoco.mjtGeom.mjGEOM_SPHERE:
                ends = [pos]
            elif int(g.type[0]) == mujoco.mjtGeom.mjGEOM_CAPSULE:
                axis = np.zeros(3)
                mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), np.asarray(g.quat, float))
                ends = [pos - size[1] * axis, pos + size[1] * axis]
            else:
                raise ValueError(
                    f"fall geom {name} must be a sphere or a capsule; fix the model's geom {name}"
                )
            for p in ends:
                if abs(p[0]) > 1e-9 or abs(p[1]) > 1e-9:
                    raise ValueError(
                        f"fall geom {name} is off its link's axis; put it on the local z axis"
                    )
                k, s = link, round(float(p[2]), 12)
                if abs(s - length) < 1e-9 and k < 3:  # the distal joint: the next link's s = 0
                    k, s = k + 1, 0.0
                best[(k, s)] = max(best.get((k, s), 0.0), float(size[0]))
        return cls(points=tuple((k, s, r) for (k, s), r in sorted(best.items())))

    def clearances(self, joint_z, link_length: float) -> list:
        """Height minus radius of each point (m), from the heights ``joint_z`` (5,) of the
        joints 1..5 (world z, the sole's floor at 0)."""
        out = []
        for k, s, r in self.points:
            f = s / link_length
            out.append(joint_z[k] + f * (joint_z[k + 1] - joint_z[k]) - r)
        return out


def set_contact(
    model: mujoco.MjModel,
    timestep: float | None = None,
    timeconst: float | None = None,
    *,
    dampratio: float | None = None,
    mu: float | None = None,
) -> mujoco.MjModel:
    """A copy of ``model`` with other contact settings (``None``: keep the model's).

    Args:
      timestep: the physics step ``opt.timestep``, s.
      timeconst, dampratio: MuJoCo's contact ``solref`` (time constant, s; damping ratio) of
        every geom; MuJoCo mixes the two geoms' values of a contact, so setting all of them
        sets the contact's.
      mu: the sliding friction coefficient of every geom; MuJoCo takes the larger of a
        contact's two, so this is the floor-sole coefficient (the hybrid engine reads it with
        ``tiltbot_mj.hybrid.friction_of``).

    Raises ``ValueError`` for a time constant below two physics steps, which MuJoCo would
    silently raise to that (its ``refsafe``).
    """
    m = copy.deepcopy(model)
    if timestep is not None:
        m.opt.timestep = float(timestep)
    if timeconst is not None:
        if timeconst < 2 * m.opt.timestep * (1 - 1e-9):
            raise ValueError(
                f"contact time constant {timeconst:g} s is below two physics steps "
                f"(2 x {m.opt.timestep:g} s), where MuJoCo would raise it silently; "
                f"use sim.contact_timeconst >= {2 * m.opt.timestep:g} or a smaller sim.timestep"
            )
        m.geom_solref[:, 0] = float(timeconst)
    if dampratio is not None:
        m.geom_solref[:, 1] = float(dampratio)
    if mu is not None:
        m.geom_friction[:, 0] = float(mu)
    return m


def contact_settings(model: mujoco.MjModel) -> dict:
    """MuJoCo's settings of :func:`set_contact` in ``model``, as the comparisons' JSON rows
    state them: ``mujoco_timestep`` (s), ``mujoco_timeconst`` (s) and ``mujoco_dampratio``
    (the first geom's solref; :func:`set_contact` sets every geom's)."""
    return dict(
        mujoco_timestep=float(model.opt.timestep),
        mujoco_timeconst=float(model.geom_solref[0, 0]),
        mujoco_dampratio=float(model.geom_solref[0, 1]),
    )


def _inertia_about_minus_y(model: mujoco.MjModel, body: int) -> float:
    """Moment of inertia of ``body`` about the world y axis through its centre of mass."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[body])
    rot = rot.reshape(3, 3)
    inertia = rot @ np.diag(model.body_inertia[body]) @ rot.T
    return inertia[1, 1]


def check_model(model: mujoco.MjModel) -> None:
    """Raise ``ValueError`` unless ``model`` is a tiltbot (joints, bodies, sites, motors)."""
    names = tuple(model.joint(i).name for i in range(model.njnt))
    if model.nq != NQ or model.nv != NQ or names != JOINT_NAMES:
        raise ValueError(
            f"model is not a tiltbot: expected joints {', '.join(JOINT_NAMES)} "
            f"(nq = nv = 8), found {', '.join(names) or 'none'}; pass models/tiltbot.xml "
            "or a model built from it"
        )
    for kind, want, count, getter in (
        ("site", EDGE_SITES, model.nsite, model.site),
        ("body", FOOT_BODIES + LINK_NAMES, model.nbody, model.body),
    ):
        have = {getter(i).name for i in range(count)}
        missing = [w for w in want if w not in have]
        if missing:
            raise ValueError(
                f"model is not a tiltbot: missing {kind}s {', '.join(missing)}; "
                "pass models/tiltbot.xml or a model built from it"
            )
    have = {model.geom(i).name for i in range(model.ngeom)}
    missing = [w for w in ("floor",) + FOOT_BODIES + FALL_GEOMS if w not in have]
    if missing:
        raise ValueError(
            f"model is not a tiltbot: missing geoms {', '.join(missing)}; "
            "pass models/tiltbot.xml or a model built from it"
        )
    if model.nu != NU:
        raise ValueError(
            f"model is not a tiltbot: expected 5 motors for beta1..beta5, found {model.nu}; "
            "pass models/tiltbot.xml or a model built from it"
        )


def load_model(path: str | os.PathLike | None = None) -> mujoco.MjModel:
    """Compile the tiltbot MJCF (default: the packaged ``models/tiltbot.xml``).

    Raises ``ValueError`` with a one-line message for a missing, unreadable or invalid file,
    or for a valid MJCF of another robot.
    """
    p = pathlib.Path(path) if path is not None else paths.default_model_path()
    if not p.exists():
        raise ValueError(f"model file {p} does not exist; pass the path of a tiltbot MJCF")
    if not p.is_file():
        raise ValueError(f"model path {p} is not a file; pass the path of a tiltbot MJCF")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"model file {p} cannot be read ({exc.__class__.__name__}); "
            "check its permissions and encoding"
        ) from None
    if not text.lstrip().startswith("<"):
        raise ValueError(f"model file {p} is not XML; pass an MJCF file such as models/tiltbot.xml")
    try:
        model = mujoco.MjModel.from_xml_path(str(p))
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise ValueError(f"MuJoCo rejected {p}: {msg}") from None
    check_model(model)
    return model

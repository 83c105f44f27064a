"""The MuJoCo model: loading, names and the physical parameters it carries.

Conventions (``docs/conventions.md``): ``q = (xi, eta, alpha, beta1..beta5)`` is ``qpos[0:8]`` and
``qvel[0:8]``; ``ctrl[0:5]`` drives ``beta1..beta5``; the edge sites are ordered
``ref_edge_neg, ref_edge_pos, opp_edge_neg, opp_edge_pos``.
"""

from __future__ import annotations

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

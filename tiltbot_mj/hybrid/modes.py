"""Contact modes of the hybrid model: the paper's seven single-foot modes and double support.

A :class:`Mode` names the contact state and where its contacts are held: a tilted foot holds
its tilting edge (2 constraint rows), a flat foot its neg edge and its angle (3 rows), flight
none; double support (an extension outside the paper's seven modes, logged as z = -1, as
MuJoCo's contact classifier reports it) stacks one tilted or flat part of each foot (4 to 6
rows, reference foot first). Edges are indexed 0..3 in the order of ``EDGE_NAMES``; foot ``f``
owns edges ``2f`` and ``2f + 1``. Edge positions ``e`` are world (x, z), (4, 2).

Everything here is pure: modes are frozen values, built from edge positions and foot angles.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from tiltbot_mj.contact.classifier import mode_from_feet
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT

EDGE_NAMES = ("ref_edge_neg", "ref_edge_pos", "opp_edge_neg", "opp_edge_pos")
FLIGHT, TILTED, FLAT, DOUBLE = "flight", "tilted", "flat", "double"
NCON = {FLIGHT: 0, TILTED: 2, FLAT: 3}  # constraint rows of a sticking single-foot mode


@dataclasses.dataclass(frozen=True)
class Mode:
    """A contact mode with its anchor.

    Attributes:
      kind: ``"flight"``, ``"tilted"``, ``"flat"`` (one foot in contact: the paper's seven
        modes) or ``"double"`` (both feet in contact: double support, an extension).
      foot: 0 (reference), 1 (opposite), -1 in flight and double support.
      point: index 0..3 of the constrained edge (the tilting edge; the neg edge when flat).
      anchor: (2,) world (x, z) where that edge is held (z = 0: on the ground).
      angle: the flat foot's angle target (a multiple of 2 pi); NaN otherwise.
      z: the paper's mode number 0..6; -1 (``DOUBLE_SUPPORT``) in double support.
      settled: entered by the Zeno rule (force thresholds ``settle_force``, see the module).
      parts: in double support the two single-foot modes (reference foot first), each
        ``"tilted"`` or ``"flat"``; their constraints are stacked in this order (4 to 6
        rows); empty otherwise.
      slip: friction state of a single-foot contact: 0 sticking (the contact point is held:
        x and z rows), +1 / -1 sliding towards world +x / -x (only the z row; the tangential
        force is ``-slip * mu * f_z``, Coulomb). The mode number z does not depend on it.
    """

    kind: str
    foot: int = -1
    point: int = -1
    anchor: tuple = (math.nan, math.nan)
    angle: float = math.nan
    z: int = 0
    settled: bool = False
    parts: tuple = ()
    slip: int = 0

    @property
    def sliding(self) -> bool:
        """Some contact of this mode slides (``slip`` != 0 here or in a part)."""
        if self.kind == DOUBLE:
            return any(p.slip for p in self.parts)
        return self.slip != 0

    @property
    def edges(self) -> tuple[int, ...]:
        """Edge indices in contact."""
        if self.kind == FLAT:
            return (2 * self.foot, 2 * self.foot + 1)
        if self.kind == TILTED:
            return (self.point,)
        if self.kind == DOUBLE:
            return self.parts[0].edges + self.parts[1].edges
        return ()

    @property
    def ncon(self) -> int:
        """Number of constraint rows (a sliding contact has no tangential row)."""
        if self.kind == DOUBLE:
            return self.parts[0].ncon + self.parts[1].ncon
        return NCON[self.kind] - (self.slip != 0)

    @property
    def nforce(self) -> int:
        """Length of the force vector ``lam`` in the full layout (tilted (f_x, f_z), flat
        (f_x, f_z, couple), stacked in double support), sliding or not."""
        if self.kind == DOUBLE:
            return NCON[self.parts[0].kind] + NCON[self.parts[1].kind]
        return NCON[self.kind]

    def part(self, foot: int):
        """The single-foot mode of ``foot`` within this mode (None if it is not in contact)."""
        if self.kind == DOUBLE:
            return self.parts[foot]
        if self.kind in (TILTED, FLAT) and self.foot == foot:
            return self
        return None


FLIGHT_MODE = Mode(FLIGHT)


def parts_of(mode: Mode) -> tuple:
    """The single-foot modes of ``mode``: () in flight, (mode,) for one foot, its parts in
    double support."""
    if mode.kind == DOUBLE:
        return mode.parts
    if mode.kind == FLIGHT:
        return ()
    return (mode,)


def with_part(mode: Mode, part: Mode) -> Mode:
    """``mode`` with its single-foot mode of ``part.foot`` replaced by ``part``."""
    if mode.kind != DOUBLE:
        return part
    a, b = mode.parts
    parts = (part, b) if part.foot == a.foot else (a, part)
    return dataclasses.replace(mode, parts=parts)


def with_slip(part: Mode, slip: int) -> Mode:
    """The single-foot mode ``part`` with friction state ``slip`` (0, +1, -1)."""
    return dataclasses.replace(part, slip=slip)


def stick(part: Mode, edge_xz) -> Mode:
    """A sticking copy of the single-foot mode ``part``, held where its edge is now."""
    if part.slip == 0:
        return part
    return dataclasses.replace(part, slip=0, anchor=(float(edge_xz[part.point][0]), 0.0))


def make_double(a: Mode, b: Mode, settled=False) -> Mode:
    """Double support from two single-foot modes of different feet (any order).

    Extension of the paper's seven modes (which have at most one foot in contact): both
    feet's constraints hold together (flat: 3 rows, tilted: 2 rows), z = -1 as in
    :mod:`tiltbot_mj.sim.log` and MuJoCo's contact classifier.
    """
    if a.foot == b.foot or a.kind not in (TILTED, FLAT) or b.kind not in (TILTED, FLAT):
        raise ValueError("double support needs one tilted or flat mode of each foot")
    a, b = (a, b) if a.foot == 0 else (b, a)
    a, b = dataclasses.replace(a, settled=False), dataclasses.replace(b, settled=False)
    return Mode(DOUBLE, z=DOUBLE_SUPPORT, settled=settled, parts=(a, b))


def combine(parts, settled=False) -> Mode:
    """The mode of a list of 0, 1 or 2 single-foot modes (of different feet)."""
    if not parts:
        return FLIGHT_MODE
    if len(parts) == 1:
        return dataclasses.replace(parts[0], settled=False)
    return make_double(parts[0], parts[1], settled)


def make_tilted(edge: int, edge_xz: np.ndarray) -> Mode:
    """Tilted about ``edge``; left/right from the world x order of the foot's two edges now."""
    foot = edge // 2
    other = edge ^ 1
    side = "left" if edge_xz[edge, 0] < edge_xz[other, 0] else "right"
    feet = (side, "none") if foot == 0 else ("none", side)
    return Mode(TILTED, foot, edge, (float(edge_xz[edge, 0]), 0.0), math.nan, mode_from_feet(*feet))


def make_flat(foot: int, edge_xz: np.ndarray, foot_angle: float, settled=False) -> Mode:
    """Flat on ``foot``, held at its neg edge's current x and the nearest multiple of 2 pi."""
    feet = ("flat", "none") if foot == 0 else ("none", "flat")
    target = 2 * math.pi * round(foot_angle / (2 * math.pi))
    return Mode(
        FLAT,
        foot,
        2 * foot,
        (float(edge_xz[2 * foot, 0]), 0.0),
        target,
        mode_from_feet(*feet),
        settled,
    )


def mode_from_edges(on, edge_xz: np.ndarray, foot_angles) -> Mode:
    """The mode whose contact edges are ``on`` (4,) bool, anchored at the edge positions
    ``edge_xz`` (4, 2) and foot angles (2,): both edges of a foot flat, one tilted."""
    parts = []
    for f in (0, 1):
        i, j = 2 * f, 2 * f + 1
        if on[i] and on[j]:
            parts.append(make_flat(f, edge_xz, float(foot_angles[f])))
        elif on[i] or on[j]:
            parts.append(make_tilted(i if on[i] else j, edge_xz))
    return combine(parts)


def mode_of_number(z: int, edge_xz: np.ndarray, foot_angles) -> Mode:
    """The single-foot or flight :class:`Mode` of number ``z`` (0..6), anchored at the edge
    positions ``edge_xz`` (4, 2); a tilted mode's edge (left/right) is picked by the world x
    order of the foot's edges."""
    if z == 0:
        return FLIGHT_MODE
    foot = 0 if z <= 3 else 1
    if z in (2, 5):
        return make_flat(foot, edge_xz, float(foot_angles[foot]))
    left = z in (3, 6)
    i, j = 2 * foot, 2 * foot + 1
    neg_is_left = edge_xz[i, 0] < edge_xz[j, 0]
    edge = i if neg_is_left == left else j
    return make_tilted(edge, edge_xz)


def release(mode: Mode, ks, edge_xz: np.ndarray) -> tuple[Mode, str]:
    """``(new mode, kind)`` after the contact edges ``ks`` leave the ground (smoothly).

    A flat foot that keeps one edge tilts about it (``"tilt"``); a foot that keeps no edge
    leaves the contact (``"lift_off"``): double support becomes the other foot's single-foot
    mode, a single-foot mode becomes flight. A settled double support that stays double keeps
    its Zeno thresholds.
    """
    parts, lost = [], False
    for f in (0, 1):
        p = mode.part(f)
        if p is None:
            continue
        keep = [k for k in p.edges if k not in ks]
        if len(keep) == len(p.edges):
            parts.append(p)
        elif keep:  # a sliding flat foot tilts about its other edge, still sliding
            parts.append(with_slip(make_tilted(keep[0], edge_xz), p.slip))
        else:
            lost = True
    new = combine(parts, settled=mode.settled and mode.kind == DOUBLE)
    return new, ("lift_off" if lost else "tilt")


def slip_variants(mode: Mode, slip_on: bool):
    """``mode`` sticking, then (``slip_on``) with its contacts sliding: each combination of
    slip directions, fewer sliding contacts first."""
    yield mode
    if not slip_on:
        return
    ps = parts_of(mode)
    combos = sorted(
        (c for c in itertools.product((0, -1, 1), repeat=len(ps)) if any(c)),
        key=lambda c: sum(1 for s in c if s),
    )
    for combo in combos:
        m = mode
        for part, s in zip(ps, combo):
            m = with_part(m, with_slip(part, s))
        yield m


def part_force(f, part: Mode):
    """(f_x, f_z) of the ground on the single-foot mode ``part`` (its edges summed), from the
    edge forces ``f`` (4, 2)."""
    ks = part.edges
    return sum(f[k, 0] for k in ks), sum(f[k, 1] for k in ks)

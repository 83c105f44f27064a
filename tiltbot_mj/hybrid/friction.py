"""Coulomb friction of the hybrid model's contacts (option ``slip``, on when ``mu`` is given).

A contact sticks while its force is inside the cone |f_x| <= mu f_z; when the sticking force
reaches the cone the contact slides (its tangential row is dropped and f_x = -s mu f_z acts
against the slip direction s = +-1), and it sticks again when its slip velocity returns to 0
with a sticking force inside the cone (events ``slip`` / ``stick``; the mode number z does not
change). The paper assumes friction always holds: that is ``slip=False`` (or ``mu=None``).

Why sliding is the default: every lift-off with a tangential force leaves the cone just
before its normal force reaches 0 (f_z -> 0 while f_x does not), and with both feet down the
sticking closed chain can need a pulling normal force where no sticking solution exists (the
friction paradox); MuJoCo's feet slide there, and a sticking model chattered without end.
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj.hybrid.dynamics import ContactDynamics, ForceCache, edge_forces
from tiltbot_mj.hybrid.modes import TILTED, Mode, part_force, parts_of, stick, with_part, with_slip
from tiltbot_mj.hybrid.options import HybridOptions
from tiltbot_mj.hybrid.record import RunRecord

_F64 = np.dtype(np.float64)


class Coulomb:
    """Friction switches of one run.

    Args:
      am: the rigid-body model (``edge_positions``).
      dyn, forces: the contact dynamics and the run's force cache.
      opt: the simulator's options; record: the run's events.

    Attributes:
      slip_on: contacts may slide; mu: the friction coefficient (``inf`` without friction).
      muted: feet whose friction event fired without a switch in this control interval (no
        friction event of theirs until the next interval).
    """

    def __init__(
        self, am, dyn: ContactDynamics, forces: ForceCache, opt: HybridOptions, record: RunRecord
    ):
        self.am, self.dyn, self.forces, self.opt, self.record = am, dyn, forces, opt, record
        self.slip_on = opt.slip_on
        self.mu = opt.friction
        self.muted: set = set()

    def slip_velocity(self, part: Mode, q, qd) -> float:
        """World x velocity (m/s) of a single-foot mode's contact point (the same for both
        edges of a flat foot)."""
        p = part.point
        ej = np.fromiter(self.dyn.fn.edge_jacobians(q.tolist()), _F64, 64)
        return float(ej[16 * p : 16 * p + 8] @ qd)

    def cone_slip(self, fx, fz, forced=False) -> int:
        """Slip direction (+-1) a sticking contact with force (f_x, f_z) takes: against its
        force if that leaves the cone (``mu f_z - |f_x| < -force_slack``, or at once when
        ``forced``) while it is loaded; 0 if it keeps sticking."""
        if fz > 0 and (forced or self.mu * fz - abs(fx) < -self.opt.force_slack):
            return -1 if fx > 0 else 1
        return 0

    def sliding_start(self, mode: Mode, q, qd) -> Mode:
        """The initial mode with sliding friction on: a contact whose point moves along the
        ground faster than ``stick_vtol`` in ``qd0`` slides that way (else sticks)."""
        if not self.slip_on:
            return mode
        for part in parts_of(mode):
            v = self.slip_velocity(part, q, qd)
            if abs(v) > self.opt.stick_vtol:
                mode = with_part(mode, with_slip(part, 1 if v > 0 else -1))
        return mode

    def slide_outside_cone(self, mode: Mode, f) -> Mode:
        """``mode`` with each sticking contact whose force in ``f`` (4, 2) leaves the cone
        sliding against it (``mode`` itself if none does)."""
        slid = mode
        for part in parts_of(mode):
            s = self.cone_slip(*part_force(f, part))
            if s:
                slid = with_part(slid, with_slip(part, s))
        return slid

    def step(self, t, mode: Mode, q, qd, tau, foot=None) -> Mode:
        """One Coulomb friction step: the new mode, or ``mode`` itself if nothing changes.

        A sticking contact whose force leaves the cone (``mu f_z - |f_x| < -force_slack``)
        starts to slide against its force (slip = -sign f_x, so f_x is continuous); a sliding
        contact at rest (slip velocity, signed, <= ``stick_vtol``) sticks if its sticking
        force is inside the cone, else slides the way that force cannot hold. ``foot``: the
        foot whose friction event fired; its switch is made without the thresholds (a sliding
        contact whose velocity reversed and cannot stick slides the other way, friction
        against the new velocity). Logged as events ``slip`` / ``stick`` (z unchanged).
        """
        if not self.slip_on:
            return mode
        _, _, f = self.forces(mode, q, qd, tau)
        for part in parts_of(mode):
            if part.kind == TILTED and part.settled:
                continue  # a kept pulling contact (Zeno rule): released by its normal force
            forced = part.foot == foot
            if part.slip == 0:
                fx, fz = part_force(f, part)
                s = self.cone_slip(fx, fz, forced)
                if s:
                    self.record.event(
                        t, mode.z, mode.z, "slip", foot=part.foot, slip=s, ratio=float(abs(fx) / fz)
                    )
                    return with_part(mode, with_slip(part, s))
                continue
            new = self._unslide(t, mode, part, q, qd, tau, forced)
            if new is not None:
                return new
        return mode

    def _unslide(self, t, mode: Mode, part: Mode, q, qd, tau, forced):
        """The switch of the sliding contact ``part`` at rest: sticking if its sticking force
        is inside the cone, else sliding against that force (after a reversal of the slip
        velocity, ``forced``: against that velocity); None if nothing changes."""
        v = self.slip_velocity(part, q, qd)
        if not forced and part.slip * v > self.opt.stick_vtol:
            return None
        stuck = with_part(mode, stick(part, self.am.edge_positions(q)))
        _, _, f2 = self.forces(stuck, q, qd, tau)
        fx2, fz2 = part_force(f2, part)
        if self.mu * fz2 - abs(fx2) >= -self.opt.force_slack:
            self.record.event(t, mode.z, mode.z, "stick", foot=part.foot, v=v)
            return stuck
        s = -part.slip if forced else (-1 if fx2 > 0 else 1)
        if s == part.slip:
            return None  # still sliding the same way (just after its start)
        self.record.event(
            t,
            mode.z,
            mode.z,
            "slip",
            foot=part.foot,
            slip=s,
            ratio=float(abs(fx2) / fz2) if fz2 > 0 else math.inf,
        )
        return with_part(mode, with_slip(part, s))

    def impulse_consistent(self, mode: Mode, q, qd_plus, Lam, T_minus) -> bool:
        """Coulomb at the impulse level for the impact onto ``mode``: sticking impulses inside
        the cone, sliding contacts moving the way they slide after it (to ``release_vtol``),
        and no kinetic energy gained (``T_minus``: before the impact)."""
        F = edge_forces(mode, self.dyn.fn.edge_positions(q.tolist()), Lam)
        for part in parts_of(mode):
            lx, lz = part_force(F, part)
            if part.slip == 0:
                if abs(lx) > self.mu * lz + 1e-12 * (1.0 + abs(lz)):
                    return False
            elif part.slip * self.slip_velocity(part, q, qd_plus) < -self.opt.release_vtol:
                return False
        return not (mode.sliding and self.am.kinetic_energy(q, qd_plus) > T_minus * (1 + 1e-12))

"""Touchdowns of the hybrid model: the choice of the new mode and its plastic impact.

Impact map (Grizzle et al. 2001, :meth:`ContactDynamics.impact`): a plastic impact onto the
new mode's constraints, with the new stance foot alone in contact first (a swing foot landing
releases the old stance foot, as in the paper). Choice of the new mode, first consistent
candidate wins (consistent: no normal impulse pulls on the ground, i.e. every normal impulse
>= 0; with sliding friction also every impulse inside the friction cone; each candidate is
tried sticking first, then with its contacts sliding, Lam_x = -s mu Lam_z, consistent if each
slides the way it moves after the impact and no kinetic energy is gained):

- a tilted foot whose free edge lands: flat on that foot; else (the old edge's impulse would
  pull) tilted about the landing edge (the foot rocks over);
- another foot (or any foot in flight) lands with both edges: flat; else tilted about the edge
  that approaches faster, then about the other; with one edge: tilted about it;
- only if the other foot is in contact (extension): after these single-foot candidates, double
  support of each of them with the other foot's contact, and, for a flat other foot, with each
  of its edges alone. A candidate that releases edges of the other foot is consistent only if
  those edges leave the ground (normal velocity after the impact >= -``release_vtol``; else
  they would penetrate at once: the paper's map applied where it is not consistent is what
  made the stepover chatter). These candidates are first tried with the force condition as
  well (just after the impact no contact force of the candidate below -``force_slack`` and no
  released edge at rest accelerating into the ground), then without it; so the paper's
  exchange of stance feet is kept wherever it is consistent;
- if no candidate is consistent (with friction assumed to hold the impact LCP need not have a
  solution; the real foot would slide) the first one is used, or, if the other foot is in
  contact, the first double support, settled (see Zeno); the impact is flagged
  ``consistent=False`` in its event and ``inconsistent_impact`` in ``traj.warnings``.

Zeno / chattering: two impacts of the same foot, or impacts of the two feet in turn, closer
than ``zeno_dt`` settle (a plastic impact onto the settled mode, event ``kind="zeno_settle"``):
in double support of the landing foot's first candidate and the other foot's contact if the
other foot is in contact (feet that alternate every few microseconds, each impact releasing the
other foot, end in double support), else the landing foot alone (flat if both of its edges are
down). An edge that lifts off and lands again within ``zeno_dt`` keeps its tilted contact,
flagged ``pulling_contact`` in ``traj.warnings``, until its normal force is positive again.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tiltbot_mj.hybrid.dynamics import ContactDynamics, edge_forces, generalized_torque
from tiltbot_mj.hybrid.friction import Coulomb
from tiltbot_mj.hybrid.modes import (
    DOUBLE,
    EDGE_NAMES,
    FLAT,
    TILTED,
    Mode,
    make_double,
    make_flat,
    make_tilted,
    slip_variants,
    stick,
)
from tiltbot_mj.hybrid.options import HybridOptions
from tiltbot_mj.hybrid.record import RunRecord

_EMPTY = np.zeros(0)


@dataclasses.dataclass
class Landing:
    """The state at a touchdown and its candidate modes.

    Attributes:
      q, qd: (8,) state just before the impact; J4: (4, 2, 8) edge Jacobians at q.
      foot: the landing foot; held: the other foot's contact (sticking), or None.
      cands: candidate modes in the order they are tried (single foot, then double support).
      T_minus: kinetic energy before the impact, J; tau_full: S tau (8,), the held torque.
    """

    q: np.ndarray
    qd: np.ndarray
    J4: np.ndarray
    foot: int
    held: Mode | None
    cands: list
    T_minus: float
    tau_full: np.ndarray

    @property
    def held_edges(self) -> tuple:
        return self.held.edges if self.held is not None else ()


class Touchdown:
    """The impacts of one run (it keeps each foot's last impact time for the Zeno rule).

    Args:
      am: the rigid-body model; dyn: its contact dynamics; coulomb: the run's friction;
      opt: options; record: the run's events and warnings.
    """

    def __init__(
        self, am, dyn: ContactDynamics, coulomb: Coulomb, opt: HybridOptions, record: RunRecord
    ):
        self.am, self.dyn, self.coulomb, self.opt, self.record = am, dyn, coulomb, opt, record
        self.last_impact = {0: -float("inf"), 1: -float("inf")}

    def __call__(self, t, mode: Mode, q, qd, touching, tau):
        """Impact when the edges ``touching`` land in ``mode``; returns (mode, q, qd)."""
        ld = self.landing(mode, q, qd, touching, tau)
        foot, other = ld.foot, 1 - ld.foot
        zeno = t - self.last_impact[foot] < self.opt.zeno_dt
        # Zeno rule for alternating feet: the other foot, still in contact, had its own
        # impact less than zeno_dt ago -> settle into double support with both.
        zeno_alt = ld.held is not None and t - self.last_impact[other] < self.opt.zeno_dt
        self.last_impact[foot] = t
        if zeno_alt or zeno:
            chosen, qd_plus, Lam, consistent = self._settle(t, ld)
            kind = "zeno_settle"
        else:
            found = self._search(ld)
            if found is None:
                chosen, qd_plus, Lam = self._fallback(t, ld, touching)
                consistent = False
            else:
                (chosen, qd_plus, Lam), consistent = found, True
            kind = "touchdown"
        T_plus = self.am.kinetic_energy(q, qd_plus)
        self.record.event(
            t,
            mode.z,
            chosen.z,
            kind,
            impulse=Lam.tolist(),
            energy_lost=float(ld.T_minus - T_plus),
            consistent=consistent,
            edges=[EDGE_NAMES[k] for k in touching],
        )
        q, qd_plus = self.dyn.project(chosen, q, qd_plus)
        return chosen, q, qd_plus

    def landing(self, mode: Mode, q, qd, touching, tau) -> Landing:
        """The :class:`Landing` of the edges ``touching`` (of one foot) in ``mode``."""
        am, opt = self.am, self.opt
        e = am.edge_positions(q)
        J4 = am.edge_jacobians(q)
        vz = np.einsum("kij,j->ki", J4, qd)[:, 1]
        foot = touching[0] // 2
        other = 1 - foot
        both = all(e[k, 1] <= opt.touch_tol + opt.touch_slack for k in (2 * foot, 2 * foot + 1))
        ang = float(am.foot_angles(q)[foot])
        own, held = mode.part(foot), mode.part(other)
        if held is not None:
            # the impact is plastic and sticking at every contact (the paper's map); a sliding
            # contact of the other foot is held where it is, and may slide again after
            held = stick(held, e)
        if own is not None and own.kind == TILTED:
            cands = [make_flat(foot, e, ang), make_tilted(own.point ^ 1, e)]
        elif both:
            i, j = 2 * foot, 2 * foot + 1
            first, second = (i, j) if vz[i] <= vz[j] else (j, i)
            cands = [make_flat(foot, e, ang), make_tilted(first, e), make_tilted(second, e)]
        else:
            cands = [make_tilted(touching[0], e)]
        if held is not None:
            others = [held]
            if held.kind == FLAT:
                others += [make_tilted(2 * other, e), make_tilted(2 * other + 1, e)]
            cands = cands + [make_double(c, o) for c in cands for o in others]
        return Landing(
            q, qd, J4, foot, held, cands, am.kinetic_energy(q, qd), generalized_torque(tau)
        )

    def _settle(self, t, ld: Landing):
        """The Zeno rule: ``(mode, qd_plus, Lam, consistent)`` of the settled impact."""
        if ld.held is not None:  # the other foot is in contact: settle in double support
            chosen = make_double(ld.cands[0], ld.held, settled=True)
            self.dyn.check_rank(t, chosen, ld.q)
        else:
            chosen = dataclasses.replace(ld.cands[0], settled=True)
        qd_plus, Lam = self.dyn.impact(chosen, ld.q, ld.qd)
        consistent = self.consistent(ld, chosen, qd_plus, Lam)
        if chosen.kind == TILTED:
            self.record.warn(
                t,
                "pulling_contact",
                f"{EDGE_NAMES[chosen.point]} lifts off and lands again within zeno_dt: with "
                f"friction holding the edge would have to pull (the real foot would slide); "
                f"contact kept until it pushes again",
            )
        return chosen, qd_plus, Lam, consistent

    def _search(self, ld: Landing):
        """``(mode, qd_plus, Lam)`` of the first consistent candidate, or None.

        With the other foot in contact, a candidate must also be consistent at the force
        level (else it would switch again at once: chatter); failing that, the first candidate
        consistent at the impulse level."""
        dyn = self.dyn
        passes = (True, False) if ld.held is not None else (False,)
        for forces in passes:
            for c0 in ld.cands:
                if c0.kind == DOUBLE and dyn.constraint_rank(c0, ld.q)[0] < c0.ncon:
                    continue  # a singular closed chain: not a usable contact set
                for c in slip_variants(c0, self.coulomb.slip_on):
                    try:
                        qd_plus, Lam = dyn.impact(c, ld.q, ld.qd, friction=True)
                    except np.linalg.LinAlgError:
                        continue
                    if self.consistent(ld, c, qd_plus, Lam, forces):
                        return c, qd_plus, Lam
        return None

    def _fallback(self, t, ld: Landing, touching):
        """``(mode, qd_plus, Lam)`` when no candidate is consistent (with friction holding,
        the impact LCP need not have a solution: the real foot would slide). Single foot: the
        paper's candidate. Other foot in contact: keep both feet down (settled double support,
        as a kept pulling contact), since releasing a foot that moves into the ground only
        starts a chatter of impacts."""
        doubles = [
            c
            for c in ld.cands
            if c.kind == DOUBLE and self.dyn.constraint_rank(c, ld.q)[0] == c.ncon
        ]
        chosen = dataclasses.replace(doubles[0], settled=True) if doubles else ld.cands[0]
        qd_plus, Lam = self.dyn.impact(chosen, ld.q, ld.qd)
        self.record.warn(
            t,
            "inconsistent_impact",
            f"no mode without a pulling impulse for edges "
            f"{[EDGE_NAMES[k] for k in touching]}; used z = {chosen.z}",
        )
        return chosen, qd_plus, Lam

    def consistent(self, ld: Landing, c: Mode, qd_plus, Lam, forces=False) -> bool:
        """Impulse LCP of the impact onto ``c``: no pulling impulse, no released edge of the
        other foot moving down (Coulomb at the impulse level with sliding friction). With
        ``forces`` also the force LCP just after the impact (:meth:`_forces_consistent`)."""
        q = ld.q
        if np.any(self.dyn.normal_values(c, q, Lam) < 0):
            return False
        if self.coulomb.slip_on and not self.coulomb.impulse_consistent(
            c, q, qd_plus, Lam, ld.T_minus
        ):
            return False
        released = [k for k in ld.held_edges if k not in c.edges]
        v = np.einsum("kj,j->k", ld.J4[released, 1, :], qd_plus) if released else _EMPTY
        if np.any(v < -self.opt.release_vtol):
            return False
        return not forces or self._forces_consistent(ld, c, qd_plus, released, v)

    def _forces_consistent(self, ld: Landing, c: Mode, qd_plus, released, v) -> bool:
        """The force LCP just after the impact onto ``c``: no contact force below
        -force_slack (sticking contacts outside the cone sliding first), no released edge at
        rest (normal velocity ``v`` <= release_vtol) accelerating down."""
        dyn = self.dyn
        ql, qdl = ld.q.tolist(), qd_plus.tolist()
        qdd, lam = dyn.solve(c, ql, qdl, ld.tau_full)
        f = edge_forces(c, dyn.fn.edge_positions(ql), lam)
        for _ in range(2 if self.coulomb.slip_on else 0):
            # sticking contacts outside the cone slide (force level, Coulomb)
            slid = self.coulomb.slide_outside_cone(c, f)
            if slid is c:
                break
            c = slid
            qdd, lam = dyn.solve(c, ql, qdl, ld.tau_full)
            f = edge_forces(c, dyn.fn.edge_positions(ql), lam)
        if np.any(f[list(c.edges), 1] < -self.opt.force_slack):
            return False
        rest = [k for k, vk in zip(released, v) if vk <= self.opt.release_vtol]
        if rest:
            eb = dyn.fn.edge_bias(ql, qdl)
            a = [ld.J4[k, 1] @ qdd + eb[2 * k + 1] for k in rest]
            if min(a) < 0:
                return False
        return True

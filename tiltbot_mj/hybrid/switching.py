"""Smooth switches of the contact state where the mode's forces are not consistent.

After an impact, and at the start of every control interval (the torque changes there), the
mode's forces are checked: the contact edge with the most negative normal force leaves the
ground (a flat foot tilts about its other edge, a tilted foot lifts off), and the forces are
solved again (an active-set step per edge). With sliding friction, when that simple step would
release an edge that then accelerates into the ground, the contact state is chosen by
enumeration instead (:meth:`SmoothSwitch.lcp`: the contact LCP with Coulomb friction, kept
edges first, then fewest sliding contacts). In a settled mode (Zeno rule) the release of an
edge needs a force below ``-settle_force`` instead of ``-force_slack``; a settled tilted
contact (a kept pulling contact) is kept until its normal force is positive again.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from tiltbot_mj._compile import call
from tiltbot_mj.hybrid import _event_kernels
from tiltbot_mj.hybrid.dynamics import (
    NQ,
    ContactDynamics,
    ForceCache,
    cached,
    edge_forces,
    generalized_torque,
    zmp,
)
from tiltbot_mj.hybrid.friction import Coulomb
from tiltbot_mj.hybrid.modes import (
    DOUBLE,
    EDGE_NAMES,
    FLAT,
    FLIGHT,
    TILTED,
    Mode,
    combine,
    make_tilted,
    part_force,
    parts_of,
    release,
    stick,
    with_slip,
)
from tiltbot_mj.hybrid.options import HybridOptions
from tiltbot_mj.hybrid.record import RunRecord

_F64 = np.dtype(np.float64)


class SmoothSwitch:
    """The active-set step and the contact LCP of one run (see the module).

    Args:
      am: the rigid-body model (``edge_positions``); dyn, forces: the contact dynamics and the
      run's force cache; coulomb: the run's friction switches; opt: options; record: events.
    """

    def __init__(
        self,
        am,
        dyn: ContactDynamics,
        forces: ForceCache,
        coulomb: Coulomb,
        opt: HybridOptions,
        record: RunRecord,
    ):
        self.am, self.dyn, self.forces, self.coulomb = am, dyn, forces, coulomb
        self.opt, self.record = opt, record
        self._fixed = (None, None)  # (mode, (t, q, qd, tau)) last found consistent as it was
        self._specs: dict = {}  # per mode: the parts' Zeno flags and the release threshold
        self._cfg = np.array(
            [float(coulomb.slip_on), coulomb.mu, opt.force_slack, opt.stick_vtol], float
        )

    def consistent(self, t, mode: Mode, q, qd, tau) -> Mode:
        """Re-pick smoothly while the mode's forces are inconsistent: release the edge with
        the most negative normal force and solve again (a flat foot tilts about its other
        edge, a tilted foot lifts off); with sliding friction, a sticking contact outside the
        cone starts to slide and a sliding contact at rest sticks again if it can
        (:meth:`Coulomb.step`). At most 8 steps.

        A mode found consistent unchanged is remembered with its arguments: the same call
        again (the run loop's check, then its control interval's, at one instant) returns it
        without solving again (the test is deterministic in its arguments)."""
        key = (t, q.tobytes(), qd.tobytes(), tau.tobytes())
        if self._fixed[0] is mode and self._fixed[1] == key:
            return mode
        if self._as_is(mode, q, qd, tau):
            self._fixed = (mode, key)
            return mode
        new = self._consistent(t, mode, q, qd, tau)
        self._fixed = (mode, key) if new is mode else (None, None)
        return new

    def _as_is(self, mode: Mode, q, qd, tau) -> bool:
        """The common case of the check, compiled (``hybrid._event_kernels.consistent_as_is``, the
        analytic model): True if :meth:`_consistent` would keep ``mode`` as it is; the forces
        it solved for enter the force cache. False: run the check in Python."""
        dyn = self.dyn
        if mode.kind == FLIGHT or dyn.fn.coef is None:
            return False
        settled, thr = cached(self._specs, mode, self._as_is_spec)
        out = np.empty(2 * NQ + 6)
        f = np.zeros((4, 2))
        args = (q, qd, generalized_torque(tau), dyn.fn.coef, dyn.parts(mode), settled, dyn.ja,
                float(dyn.mu), thr, self._cfg, out, f)  # fmt: skip
        try:
            ok = call(_event_kernels.consistent_as_is, *args)
        except np.linalg.LinAlgError:
            return False  # the Python check raises it with its message
        k = mode.ncon
        self.forces.prime(mode, q, qd, tau, out[NQ : 2 * NQ].copy(),
                          dyn.expand(mode, out[2 * NQ : 2 * NQ + k].copy()), f)  # fmt: skip
        return bool(ok)

    def as_is_args(self, mode: Mode):
        """``(settled, thr, cfg)``: the arguments of ``_event_kernels.consistent_as_is`` that say how
        :meth:`consistent` tests ``mode`` (its parts' Zeno flags, the release threshold, the
        friction settings); for a loop that runs the test compiled (``hybrid.quiet``)."""
        settled, thr = cached(self._specs, mode, self._as_is_spec)
        return settled, thr, self._cfg

    def _as_is_spec(self, mode: Mode):
        """The parts' Zeno flags and the mode's (int64 (n + 1,)) and the release threshold."""
        settled = [int(p.settled) for p in parts_of(mode)] + [int(mode.settled)]
        thr = -self.opt.settle_force if mode.settled else -self.opt.force_slack
        return np.array(settled, np.int64), float(thr)

    def _consistent(self, t, mode: Mode, q, qd, tau) -> Mode:
        for _ in range(8):
            if mode.kind == FLIGHT:
                return mode
            _, lam, f = self.forces(mode, q, qd, tau)
            thr = -self.opt.settle_force if mode.settled else -self.opt.force_slack
            if mode.kind == TILTED and mode.settled:
                # a kept pulling contact: released once it pushes again
                if f[mode.point, 1] > 0:
                    mode = dataclasses.replace(mode, settled=False)
                return mode
            edges = mode.edges
            worst = edges[0]
            for k in edges[1:]:
                if f[k, 1] <= f[worst, 1]:
                    worst = k
            if f[worst, 1] >= thr:
                new = self.coulomb.step(t, mode, q, qd, tau)
                if new is mode:
                    return mode
                mode = new
                continue
            if self.coulomb.slip_on:
                new = self.lcp(mode, q, qd, tau, thr)
                if new is not None:
                    self._switch_event(t, mode, new, q, lam)
                    return new
            new, kind = release(mode, (worst,), self.am.edge_positions(q))
            self.record.event(
                t,
                mode.z,
                new.z,
                kind,
                zmp=zmp(mode, self.am.edge_positions(q), lam),
                edges=[EDGE_NAMES[worst]],
            )
            mode = new
        return mode

    def _switch_event(self, t, mode: Mode, new: Mode, q, lam):
        """The event of a switch from ``mode`` to ``new`` chosen by :meth:`lcp`."""
        lost = [k for k in mode.edges if k not in new.edges]
        kind = (
            (
                "lift_off"
                if any(new.part(fo) is None for fo in (0, 1) if mode.part(fo) is not None)
                else "tilt"
            )
            if lost
            else "slip"
        )
        self.record.event(
            t,
            mode.z,
            new.z,
            kind,
            zmp=zmp(mode, self.am.edge_positions(q), lam),
            edges=[EDGE_NAMES[k] for k in lost],
            slip=[p.slip for p in parts_of(new)],
        )

    def lcp(self, mode: Mode, q, qd, tau, thr):
        """The first force-consistent contact state reachable from ``mode`` at ``(q, qd)``,
        or None (the contact LCP with Coulomb friction, solved by enumeration).

        Candidates: the mode's contact edges kept, or released (a flat foot tilting about
        either edge, a foot lifting off), fewest released edges first; for each, the friction
        states of its contacts (a contact moving tangentially slides the way it moves; one at
        rest sticks or slides either way), fewest sliding contacts first. Consistent: normal
        forces >= ``thr``, sticking forces inside the cone, a sliding contact at rest
        accelerating the way it slides, and every released edge accelerating off the ground.
        Used when the simple active-set step (release the most negative normal force) would
        release an edge that then moves into the ground (with sticking friction such states
        need not have a solution: the friction paradox of the closed chain)."""
        e = self.am.edge_positions(q)
        ql, qdl = q.tolist(), qd.tolist()
        ej = np.fromiter(self.dyn.fn.edge_jacobians(ql), _F64, 64).reshape(4, 2, NQ)
        eb = np.asarray(self.dyn.fn.edge_bias(ql, qdl), float).reshape(4, 2)
        vtol = self.opt.stick_vtol
        tau_full = generalized_torque(tau)
        for kept in _kept_sets(mode, e):
            released = [k for k in mode.edges if not any(k in p.edges for p in kept)]
            frics = [_velocity_slips(float(ej[p.point, 0] @ qd), vtol) for p in kept]
            for slips in sorted(itertools.product(*frics), key=lambda c: sum(1 for s in c if s)):
                parts = [with_slip(stick(p, e) if s == 0 else p, s) for p, s in zip(kept, slips)]
                cand = combine(
                    parts, settled=mode.settled and mode.kind == DOUBLE and len(parts) == 2
                )
                if self._admissible(cand, q, qd, tau_full, thr, released, ej, eb):
                    return cand
        return None

    def _admissible(self, cand: Mode, q, qd, tau_full, thr, released, ej, eb) -> bool:
        """The LCP's conditions for the candidate ``cand`` (see :meth:`lcp`); ``ej`` (4, 2, 8)
        and ``eb`` (4, 2) are the edge Jacobians and Jdot qd at ``(q, qd)``."""
        dyn, vtol = self.dyn, self.opt.stick_vtol
        ql, qdl = q.tolist(), qd.tolist()
        if cand.kind == DOUBLE and dyn.constraint_rank(cand, q)[0] < cand.ncon:
            return False
        try:
            qdd, lam = dyn.solve(cand, ql, qdl, tau_full)
        except np.linalg.LinAlgError:
            return False
        f = edge_forces(cand, dyn.fn.edge_positions(ql), lam)
        if any(f[k, 1] < thr for k in cand.edges):
            return False
        ok = True
        for p in parts_of(cand):
            fx, fz = part_force(f, p)
            if p.slip == 0:
                ok = self.coulomb.mu * fz - abs(fx) >= -self.opt.force_slack
            elif abs(float(ej[p.point, 0] @ qd)) <= vtol:
                ok = p.slip * (ej[p.point, 0] @ qdd + eb[p.point, 0]) >= 0
            if not ok:
                break
        if ok and released:
            ok = min(ej[k, 1] @ qdd + eb[k, 1] for k in released) >= 0
        return bool(ok)


def _kept_sets(mode: Mode, e):
    """The LCP's sets of kept single-foot contacts (non-empty), most kept edges first: each
    part of ``mode`` kept, tilted about either edge (a flat foot, keeping its slip state), or
    released; edge positions ``e`` (4, 2)."""
    options = []
    for part in parts_of(mode):
        opts = [part]
        if part.kind == FLAT:
            i, j = 2 * part.foot, 2 * part.foot + 1
            opts += [with_slip(make_tilted(k, e), part.slip) for k in (i, j)]
        opts.append(None)
        options.append(opts)
    combos = sorted(
        itertools.product(*options),
        key=lambda c: sum(len(p.edges) for p in c if p is not None),
        reverse=True,
    )
    for combo in combos:
        kept = [p for p in combo if p is not None]
        if kept:  # flight needs no forces; the event loop finds it by itself
            yield kept


def _velocity_slips(v: float, vtol: float) -> list:
    """The friction states a contact with tangential velocity ``v`` may take: the way it moves
    if faster than ``vtol``, else sticking or sliding either way."""
    return [int(np.sign(v))] if abs(v) > vtol else [0, -1, 1]

"""Event surfaces of one mode: the transitions s_ij = 0 of the hybrid model as event functions.

Each event function of a state y = (q, qd) (16,) falls through 0 at its surface:

- ``touchdown`` (index: the edge 0..3): the height of an edge that is not in contact (a swing
  foot landing, a tilted foot rolling down flat, a landing from flight);
- ``force`` (the edge): the normal force of a contact edge. For a flat foot the wrench is two
  normal forces at its edges, so "the ZMP reaches the pos edge" is exactly "n_neg reaches 0"
  (flat -> tilted); for a tilted foot it is the lift-off;
- ``fall`` (the index into ``FlatFunctions.fall_heights``): a point of the model's
  ``FallGeometry`` (a knee's or the hip's disc, an end of a link's capsule) comes within its
  radius of the floor, or a corner of a foot's top face reaches it, offset by ``fall_height``
  (a capsule is straight, so it reaches the floor first at one of its ends); terminal;
- ``friction`` (the foot; sliding friction on): a sticking contact reaching the cone
  (mu f_z - |f_x|) or a sliding one coming to rest (slip * v_x);
- ``cone`` (friction assumed to hold, ``mu`` given): mu f_z - |f_x|, both directions, not
  terminal (only reported).

An edge or force that sits at 0 at the start of a segment (just after a smooth switch) would
trigger its own event again at once; such event functions are offset by a slack
(``touch_slack`` m, ``force_slack`` N; ``stick_vtol / 100`` m/s for a slip velocity), i.e. the
transition surface is moved by that much. Only the events that can fire in the mode are set
up (no touchdown of an edge in contact, no force event in flight, no fall event of a point
already down).
"""

from __future__ import annotations

import numpy as np

from tiltbot_mj.hybrid.dynamics import NQ, ModeFlow, edge_forces
from tiltbot_mj.hybrid.friction import Coulomb
from tiltbot_mj.hybrid.modes import DOUBLE, FLIGHT, TILTED, part_force, parts_of
from tiltbot_mj.hybrid.options import HybridOptions

_F64 = np.dtype(np.float64)
_fromiter = np.fromiter


def _offset(g0: float, slack: float) -> float:
    """Offset of an event function that starts at ``g0``: moves its surface ``slack`` below
    a start at (or below) ``slack``, 0 otherwise."""
    return (slack - min(g0, 0.0)) if g0 < slack else 0.0


class EventSurfaces:
    """The event functions of ``mode`` for one segment, evaluated together.

    Args:
      flow: the mode's vector field (its cached KKT solve gives the forces at y).
      q, qd: (8,) the segment's start; f0: (4, 2) edge forces there.
      opt: options; coulomb: the run's friction (``slip_on``, ``mu``, ``muted`` feet).

    Attributes:
      kinds, index: (n,) lists, the kind and the edge / point / foot of each event function;
      terminal (n,) bool, direction (n,) (-1: falling crossings only, 0: both), as solve_ivp's.
    """

    def __init__(self, flow: ModeFlow, q, qd, f0, opt: HybridOptions, coulomb: Coulomb):
        self.flow, self.mode = flow, flow.mode
        self.fn = coulomb.dyn.fn
        mode = self.mode
        self.kinds, self.index = [], []
        h0 = self.fn.edge_positions(q.tolist())
        self.touch = [
            (k, _offset(h0[2 * k + 1], opt.touch_slack)) for k in range(4) if k not in mode.edges
        ]
        self._add("touchdown", [k for k, _ in self.touch])
        self.force = []
        if mode.kind != FLIGHT and not (mode.kind == TILTED and mode.settled):
            base = opt.settle_force if mode.settled else 0.0
            self.force = [(k, base + _offset(f0[k, 1] + base, opt.force_slack)) for k in mode.edges]
        self._add("force", [k for k, _ in self.force])
        fh0 = self.fn.fall_heights(q.tolist(), h0)
        self.fh_min = opt.fall_height
        self.falls = [k for k in range(len(fh0)) if fh0[k] - self.fh_min > 0]
        self._add("fall", self.falls)
        self.fric = self._friction_surfaces(q, qd, f0, opt, coulomb)
        self._add("friction", [part.foot for part, _ in self.fric])
        self.cone_on = opt.mu is not None and mode.kind != FLIGHT and not coulomb.slip_on
        self.mu_cone = float(opt.mu) if self.cone_on else 0.0
        if self.cone_on:
            self._add("cone", [-1])
        self.terminal = np.array([kind != "cone" for kind in self.kinds], bool)
        self.direction = np.array([0.0 if kind == "cone" else -1.0 for kind in self.kinds])
        self.need_forces = bool(self.force) or self.cone_on or bool(self.fric)
        self.need_vel = any(part.slip for part, _ in self.fric)
        self.mu_f = coulomb.mu
        self.double = mode.kind == DOUBLE
        self._key = None
        self._val = None

    def _add(self, kind, indices):
        self.kinds += [kind] * len(indices)
        self.index += list(indices)

    def _friction_surfaces(self, q, qd, f0, opt, coulomb):
        """(part, offset) of each friction event: a sliding contact's signed slip velocity, a
        sticking one's cone margin."""
        mode, fric = self.mode, []
        if not coulomb.slip_on or mode.kind == FLIGHT:
            return fric
        for part in parts_of(mode):
            if (part.kind == TILTED and part.settled) or part.foot in coulomb.muted:
                continue
            if part.slip:
                g0 = part.slip * coulomb.slip_velocity(part, q, qd)
                slack = opt.stick_vtol * 1e-2
            else:
                fx, fz = part_force(f0, part)
                g0 = coulomb.mu * fz - abs(fx)
                slack = opt.force_slack
            fric.append((part, _offset(g0, slack)))
        return fric

    def __len__(self):
        return len(self.kinds)

    def values(self, t, y) -> np.ndarray:
        """All event values at y, (n,) (each falls through 0 at its surface); cached on y."""
        key = y.tobytes()
        if key == self._key:
            return self._val
        fn = self.fn
        if self.need_forces:
            _, lam, ql = self.flow.evaluate(y)
        else:
            ql = y[:NQ].tolist()
        e = fn.edge_positions(ql)
        g = [e[2 * k + 1] + d for k, d in self.touch]
        if self.need_forces:
            f = edge_forces(self.mode, e, lam)
            g += [f[k, 1] + d for k, d in self.force]
        if self.falls:
            fh = fn.fall_heights(ql, e)
            g += [fh[k] - self.fh_min for k in self.falls]
        if self.fric:
            g += self._friction_values(ql, y, f)
        if self.cone_on:
            g.append(self._cone_margin(f))
        out = np.array(g)
        self._key, self._val = key, out
        return out

    def _friction_values(self, ql, y, f) -> list:
        """The friction event values at y (edge forces ``f`` (4, 2))."""
        out = []
        if self.need_vel:
            ej = _fromiter(self.fn.edge_jacobians(ql), _F64, 64)
            qdv = y[NQ:]
        for part, d in self.fric:
            if part.slip:
                p16 = 16 * part.point
                out.append(part.slip * float(ej[p16 : p16 + 8] @ qdv) + d)
            else:
                ks = part.edges
                fx = sum(f[k, 0] for k in ks)
                fz = sum(f[k, 1] for k in ks)
                out.append(self.mu_f * fz - abs(fx) + d)
        return out

    def _cone_margin(self, f) -> float:
        """mu f_z - |f_x| of the mode's contact (the smaller of the feet's in double support;
        each foot's force in its own cone)."""
        mu = self.mu_cone
        if self.double:
            return min(
                mu * (f[0, 1] + f[1, 1]) - abs(f[0, 0] + f[1, 0]),
                mu * (f[2, 1] + f[3, 1]) - abs(f[2, 0] + f[3, 0]),
            )
        fx, fz = f.sum(axis=0)
        return mu * fz - abs(fx)

    def value(self, i, t, y) -> float:
        """Event i alone at y (the same value as ``values(t, y)[i]``; a touchdown or fall
        needs no contact forces)."""
        n_touch, n_force = len(self.touch), len(self.force)
        if i < n_touch:
            k, d = self.touch[i]
            return self.fn.edge_positions(y[:NQ].tolist())[2 * k + 1] + d
        j = i - n_touch
        if j >= n_force and j - n_force < len(self.falls):
            return self.fn.fall_heights(y[:NQ].tolist())[self.falls[j - n_force]] - self.fh_min
        return self.values(t, y)[i]

    def cone(self, t, y) -> float:
        """The cone event's value at y (the last event)."""
        return float(self.values(t, y)[-1])

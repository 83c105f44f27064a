"""Constrained dynamics of one contact mode (the paper's eq. 4) and its plastic impact map.

Per mode, with J_c (k, 8) the mode's constraint rows ("this point does not move"):

    M(q) qdd + bias(q, qd) = S^T tau + J_c^T lam,      J_c qdd + Jdot_c qd = 0,

solved together as one KKT system for ``qdd`` (8,) and ``lam``. A tilted foot constrains its
tilting edge (2 rows, ``lam`` = the edge force (f_x, f_z)); a flat foot its neg edge (2 rows)
and its angle (1 row, ``lam[2]`` = a couple on the foot, CCW positive); flight has none;
double support stacks both feet's rows (reference foot first). A sliding contact (slip s) has
only its normal row, and its tangential force ``-s mu f_z`` enters the matrix (Coulomb), so the
KKT matrix is not symmetric then. The KKT matrix is nonsingular iff J_c has full row rank
(:meth:`ContactDynamics.constraint_rank`).

Plastic impact (Grizzle et al. 2001) onto a mode's constraints:

    [M  -J^T] [qd+]   [M qd-]
    [J    0 ] [Lam] = [  0  ].

States are plain lists of 8 floats (``ql``, ``qdl``) on the hot paths, (8,) arrays elsewhere;
points are world (x, z); forces on the edges (4, 2) world (f_x, f_z), N.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dposv as _dposv

from tiltbot_mj.hybrid.modes import DOUBLE, FLAT, FLIGHT, NCON, TILTED, Mode, parts_of
from tiltbot_mj.hybrid.record import SimulationStop
from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.model.mjcf import PAPER_LINK_LENGTH, FallGeometry

NQ = 8
NU = 5

_F64 = np.dtype(np.float64)
_fromiter = np.fromiter
_EMPTY = np.zeros(0)


class FlatFunctions:
    """The rigid-body functions of a model on plain lists of floats, returning flat sequences.

    For :class:`tiltbot_mj.analytic.AnalyticModel` these are its generated straight-line
    functions (no input checks: the simulator checks q0, qd0 and the torque once, and the
    integrator rejects a step with a non-finite state). Any other model with the same public
    interface (e.g. :class:`tiltbot_mj.model.mjdynamics.MujocoDynamics`) is wrapped.

    Attributes (callables): ``mass_matrix(ql)`` (64,) row-major M, ``bias(ql, qdl)`` (8,),
    ``edge_positions(ql)`` (8,) edges (4, 2) flat, ``edge_jacobians(ql)`` (64,) (4, 2, 8) flat,
    ``edge_bias(ql, qdl)`` (8,) edge Jdot qd (4, 2) flat, ``foot_angles(ql)`` (2,),
    ``joint_positions(ql)`` (10,) joints (5, 2) flat, ``kinetic_energy(ql, qdl)``,
    ``potential_energy(ql)`` (floats).
    """

    def __init__(self, am, foot_height: float):
        self.foot_height = foot_height
        # the fall test's points: the rigid-body model's own, else the shipped model's
        self.fall = getattr(am, "fall", None) or FallGeometry()
        self.link_length = float(getattr(am.params, "link_length", PAPER_LINK_LENGTH))
        if type(am) is AnalyticModel:
            self.mass_matrix, self.bias = am._mass_matrix, am._bias
            self.edge_positions, self.edge_jacobians = am._edge_positions, am._edge_jacobians
            self.edge_bias, self.foot_angles = am._edge_bias, am._foot_angles
            self.joint_positions = am._joint_positions
            self.kinetic_energy, self.potential_energy = am._kinetic_energy, am._potential_energy
            return

        def flat(fn):
            return lambda *a: np.asarray(fn(*(np.asarray(x, float) for x in a)), float).ravel()

        self.mass_matrix, self.bias = flat(am.mass_matrix), flat(am.bias)
        self.edge_positions, self.edge_jacobians = flat(am.edge_positions), flat(am.edge_jacobians)
        self.edge_bias, self.foot_angles = flat(am.edge_bias), flat(am.foot_angles)
        self.joint_positions = flat(am.joint_positions)
        self.kinetic_energy = lambda q, qd: am.kinetic_energy(
            np.asarray(q, float), np.asarray(qd, float)
        )
        self.potential_energy = lambda q: am.potential_energy(np.asarray(q, float))

    def fall_heights(self, ql, e=None) -> list:
        """Clearances (m) of the fall test at the list ``ql``: each point of the model's
        ``FallGeometry`` (height minus radius), then the four top corners of the feet (height);
        ``len(self.fall.points) + 4`` floats (edge positions ``e`` flat if known). A fall is one
        of them reaching 0."""
        jp = self.joint_positions(ql)
        if e is None:
            e = self.edge_positions(ql)
        a0, a1 = self.foot_angles(ql)
        h = self.foot_height
        # A top corner is the sole edge + R(foot angle) (0, h_f); its z is + h cos(angle).
        c0, c1 = h * math.cos(a0), h * math.cos(a1)
        out = self.fall.clearances(jp[1::2], self.link_length)
        out += [e[1] + c0, e[3] + c0, e[5] + c1, e[7] + c1]
        return out


def generalized_torque(tau) -> np.ndarray:
    """S tau (8,): the joint torques (5,) on beta1..beta5."""
    tau_full = np.zeros(NQ)
    tau_full[3:] = tau
    return tau_full


def edge_forces(mode: Mode, e, lam, f=None) -> np.ndarray:
    """Ground force on each edge, world (f_x, f_z), (4, 2), from the multipliers ``lam`` (full
    layout) at the edge positions ``e`` given flat (8,). For a flat foot the wrench (f_x, f_z,
    couple) is two normal forces at its edges, ``n_pos = couple / (x_pos - x_neg)``,
    ``n_neg = f_z - n_pos``, and f_x is split in proportion to them."""
    if f is None:
        f = np.zeros((4, 2))
    if mode.kind == TILTED:
        f[mode.point] = lam
    elif mode.kind == FLAT:
        i, j = 2 * mode.foot, 2 * mode.foot + 1
        n_pos = lam[2] / (e[2 * j] - e[2 * i])
        n_neg = lam[1] - n_pos
        fz = lam[1]
        share = 0.5 if abs(fz) < 1e-300 else n_neg / fz
        f[i] = (lam[0] * share, n_neg)
        f[j] = (lam[0] * (1 - share), n_pos)
    elif mode.kind == DOUBLE:
        a, b = mode.parts
        k = a.nforce
        edge_forces(a, e, lam[:k], f)
        edge_forces(b, e, lam[k:], f)
    return f


def zmp(mode: Mode, e: np.ndarray, lam) -> float:
    """World x of the ZMP for the multipliers ``lam`` at the edge positions ``e`` (4, 2) (NaN
    in flight or without load). In double support: the centre of the normal edge forces of
    both feet, ``sum(x_k n_k) / sum(n_k)`` (all contact edges are at z = 0)."""
    if mode.kind == FLIGHT:
        return math.nan
    if mode.kind == TILTED:
        return float(e[mode.point, 0])
    if mode.kind == DOUBLE:
        f = edge_forces(mode, e.ravel().tolist(), lam)
        n = f[:, 1]
        if n.sum() <= 0:
            return math.nan
        return float(n @ e[:, 0] / n.sum())
    if lam[1] <= 0:
        return math.nan
    return float(e[mode.point, 0] + lam[2] / lam[1])


class ContactDynamics:
    """Constraints, KKT solve and impact map of the modes of one robot.

    Args:
      fn: the model's :class:`FlatFunctions`.
      foot_angle_jacobians: (2, 8), constant (the foot angles are linear in q).
      mu: friction coefficient of sliding contacts (``inf``: they never slide).
    """

    def __init__(self, fn: FlatFunctions, foot_angle_jacobians, mu: float):
        self.fn = fn
        self.ja = np.asarray(foot_angle_jacobians, float)
        self.mu = mu

    # ------------------------------------------------------------------ constraints
    def constraints(self, mode: Mode, q, qd=None):
        """(J_c (k, 8), Jdot_c qd (k,) or None without ``qd``) of ``mode`` (k = 0, 2 or 3; 4,
        5 or 6 in double support: the parts' rows stacked, reference foot first)."""
        if mode.kind == FLIGHT:
            return np.zeros((0, NQ)), np.zeros(0)
        if mode.kind == DOUBLE:
            (Ja, ba), (Jb, bb) = (self.constraints(m, q, qd) for m in mode.parts)
            return np.vstack([Ja, Jb]), (None if qd is None else np.concatenate([ba, bb]))
        ql = np.asarray(q, float).tolist()
        p = mode.point
        J = _fromiter(self.fn.edge_jacobians(ql), _F64, 64)[16 * p : 16 * p + 16].reshape(2, NQ)
        b = None
        if qd is not None:
            eb = self.fn.edge_bias(ql, np.asarray(qd, float).tolist())
            b = np.array([eb[2 * p], eb[2 * p + 1]])
        if mode.slip:  # sliding: only the normal row
            J = J[1:]
            if b is not None:
                b = b[1:]
        if mode.kind == FLAT:
            J = np.vstack([J, self.ja[mode.foot]])
            if b is not None:
                b = np.append(b, 0.0)  # the foot angle is linear in q
        return J, b

    def violation(self, mode: Mode, q) -> np.ndarray:
        """Position constraint violation of ``mode``, (k,)."""
        if mode.kind == FLIGHT:
            return np.zeros(0)
        if mode.kind == DOUBLE:
            return np.concatenate([self.violation(m, q) for m in mode.parts])
        ql = np.asarray(q, float).tolist()
        e = self.fn.edge_positions(ql)
        p = mode.point
        c = (
            [e[2 * p + 1] - mode.anchor[1]]
            if mode.slip
            else [e[2 * p] - mode.anchor[0], e[2 * p + 1] - mode.anchor[1]]
        )
        if mode.kind == FLAT:
            c.append(self.fn.foot_angles(ql)[mode.foot] - mode.angle)
        return np.array(c)

    def constraint_rank(self, mode: Mode, q) -> tuple[int, float]:
        """``(rank, smallest singular value)`` of the mode's constraint Jacobian J_c (k, 8);
        rank tolerance: singular values below ``1e-8`` times the largest."""
        J, _ = self.constraints(mode, q)
        if J.shape[0] == 0:
            return 0, math.inf
        s = np.linalg.svd(J, compute_uv=False)
        return int(np.sum(s > 1e-8 * s[0])), float(s[-1])

    def check_rank(self, t, mode: Mode, q):
        """:class:`SimulationStop` (naming the time) if a double support's J_c lacks full
        row rank."""
        if mode.kind != DOUBLE:
            return
        r, smin = self.constraint_rank(mode, q)
        if r < mode.ncon:
            raise SimulationStop(
                f"double support constraints lose rank at t = {t:.6f} s ({r} of {mode.ncon} "
                f"independent rows, smallest singular value {smin:.2e}): the closed chain "
                "between the feet is singular; the KKT system has no unique solution there"
            )

    # ------------------------------------------------------------------ KKT system
    def mass(self, ql) -> np.ndarray:
        """M (8, 8) at the list ``ql``."""
        M = _fromiter(self.fn.mass_matrix(ql), _F64, 64)
        M.shape = (NQ, NQ)
        return M

    def kkt_matrix(self, mode: Mode, ql, M, friction=True) -> np.ndarray:
        """[[M, -W], [J, 0]] of ``mode`` at the list ``ql``, (8 + k, 8 + k) (a fresh array).

        J (k, 8) are the constraint rows; W (8, k) maps the multipliers to generalized forces:
        W = J^T for sticking contacts, and for a sliding one (slip s) its normal column is
        ``(J_z - s mu J_x)^T`` (Coulomb: f_x = -s mu f_z). ``friction=False``: W = J^T
        throughout (the frictionless M-orthogonal projection used against drift).
        """
        if mode.kind != DOUBLE and not mode.slip:
            # one sticking foot (the hot path): as few numpy calls as possible
            k = NCON[mode.kind]
            K = np.zeros((NQ + k, NQ + k))
            K[:NQ, :NQ] = M
            p = mode.point
            J = _fromiter(self.fn.edge_jacobians(ql), _F64, 64)[16 * p : 16 * p + 16]
            J.shape = (2, NQ)
            K[NQ : NQ + 2, :NQ] = J
            K[:NQ, NQ : NQ + 2] = -J.T
            if k == 3:
                ja = self.ja[mode.foot]
                K[NQ + 2, :NQ] = ja
                K[:NQ, NQ + 2] = -ja
            return K
        k = mode.ncon
        K = np.zeros((NQ + k, NQ + k))
        K[:NQ, :NQ] = M
        ej = _fromiter(self.fn.edge_jacobians(ql), _F64, 64)
        mu = self.mu
        r = NQ
        for part in parts_of(mode):
            p = part.point
            J = ej[16 * p : 16 * p + 16]
            J.shape = (2, NQ)
            if part.slip:
                K[r, :NQ] = J[1]
                K[:NQ, r] = -(J[1] - part.slip * mu * J[0]) if friction else -J[1]
                r += 1
            else:
                K[r : r + 2, :NQ] = J
                K[:NQ, r : r + 2] = -J.T
                r += 2
            if part.kind == FLAT:
                ja = self.ja[part.foot]
                K[r, :NQ] = ja
                K[:NQ, r] = -ja
                r += 1
        return K

    def expand(self, mode: Mode, x, mu=None) -> np.ndarray:
        """Multipliers ``x`` (k,) of ``mode``'s rows in the full force layout (``nforce``,):
        a sliding contact's tangential force ``-slip * mu * f_z`` inserted before its f_z
        (``mu`` default: the dynamics')."""
        if not mode.sliding:
            return x
        mu = self.mu if mu is None else mu
        out, r = [], 0
        for part in parts_of(mode):
            if part.slip:
                out += [-part.slip * mu * x[r], x[r]]
                r += 1
            else:
                out += [x[r], x[r + 1]]
                r += 2
            if part.kind == FLAT:
                out.append(x[r])
                r += 1
        return np.array(out)

    def _constraint_rhs(self, mode: Mode, eb, rhs):
        """The rows -Jdot_c qd of the KKT right-hand side ``rhs`` (from the edge bias ``eb``
        flat (8,)); the foot angle rows are 0 (the foot angle is linear in q)."""
        if mode.kind == DOUBLE or mode.slip:
            r = NQ
            for part in parts_of(mode):
                p2 = 2 * part.point
                if not part.slip:
                    rhs[r] = -eb[p2]
                    r += 1
                rhs[r] = -eb[p2 + 1]
                r += 1
                if part.kind == FLAT:
                    rhs[r] = 0.0
                    r += 1
        else:
            p2 = 2 * mode.point
            rhs[NQ] = -eb[p2]
            rhs[NQ + 1] = -eb[p2 + 1]
            if mode.kind == FLAT:
                rhs[NQ + 2] = 0.0

    def solve(self, mode: Mode, ql, qdl, tau_full):
        """KKT solve of eq. (4) on plain lists ``ql``, ``qdl`` (8 floats each) with the
        generalized torque ``tau_full`` = S tau (8,): ``(qdd (8,), lam (nforce,))``, ``lam``
        in the full layout (see ``Mode.nforce``; a sliding contact's f_x = -slip mu f_z).

        Flight: Cholesky solve of M qdd = S tau - bias. Contact: one LU solve of the
        (8 + k)-square KKT system (LAPACK gesv, the routine behind numpy.linalg.solve).
        Raises numpy.linalg.LinAlgError if the matrix is singular.
        """
        fn = self.fn
        M = _fromiter(fn.mass_matrix(ql), _F64, 64)
        M.shape = (NQ, NQ)
        if mode.kind == FLIGHT:
            r = tau_full - _fromiter(fn.bias(ql, qdl), _F64, NQ)
            _, x, info = _dposv(M, r)
            if info:
                raise np.linalg.LinAlgError("mass matrix not positive definite")
            return x, _EMPTY
        K = self.kkt_matrix(mode, ql, M)
        eb = fn.edge_bias(ql, qdl)
        rhs = np.empty(NQ + mode.ncon)
        rhs[:NQ] = tau_full
        rhs[:NQ] -= _fromiter(fn.bias(ql, qdl), _F64, NQ)
        self._constraint_rhs(mode, eb, rhs)
        _, _, x, info = _dgesv(K, rhs)
        if info:
            raise np.linalg.LinAlgError("singular KKT matrix")
        return x[:NQ], self.expand(mode, x[NQ:])

    # ------------------------------------------------------------------ impacts
    def impact(self, mode: Mode, q, qd_minus, friction=False):
        """(qd_plus, Lam) of the plastic impact onto ``mode`` (Lam in the full layout).

        Sticking contacts lose their whole velocity (the paper's plastic impact). A sliding
        contact loses its normal velocity only; with ``friction`` its tangential impulse is
        ``-slip * mu * Lam_z`` (Coulomb), else none (the frictionless M-orthogonal projection
        that :meth:`project` uses against drift)."""
        if mode.kind == FLIGHT:
            return qd_minus.copy(), np.zeros(0)
        ql = np.asarray(q, float).tolist()
        M = self.mass(ql)
        K = self.kkt_matrix(mode, ql, M, friction=friction)
        rhs = np.zeros(NQ + mode.ncon)
        rhs[:NQ] = M @ qd_minus
        _, _, sol, info = _dgesv(K, rhs)
        if info:
            raise np.linalg.LinAlgError("singular impact matrix")
        return sol[:NQ], self.expand(mode, sol[NQ:], mu=None if friction else 0.0)

    def normal_values(self, mode: Mode, q, lam) -> np.ndarray:
        """Normal components of a force or impulse ``lam`` at the mode's contact edges."""
        if mode.kind == FLIGHT:
            return np.zeros(0)
        f = edge_forces(mode, self.fn.edge_positions(np.asarray(q, float).tolist()), lam)
        return f[list(mode.edges), 1]

    def project(self, mode: Mode, q, qd):
        """Project ``(q, qd)`` onto the mode's position constraints (Newton steps in the
        metric of M) and velocity constraints (the M-orthogonal projection)."""
        if mode.kind == FLIGHT:
            return q, qd
        q = q.copy()
        for _ in range(6):
            c = self.violation(mode, q)
            if np.max(np.abs(c)) < 1e-14:
                break
            M = self.mass(q.tolist())
            J, _ = self.constraints(mode, q)
            MiJt = np.linalg.solve(M, J.T)
            q = q - MiJt @ np.linalg.solve(J @ MiJt, c)
        qd_plus, _ = self.impact(mode, q, qd)
        return q, qd_plus


class ForceCache:
    """``(qdd, lam, edge forces (4, 2))`` of a mode at ``(q, qd, tau)`` (arrays), with a
    one-entry cache on the state and torque."""

    def __init__(self, dyn: ContactDynamics):
        self.dyn = dyn
        self._key = None
        self._val = None

    def __call__(self, mode: Mode, q, qd, tau):
        key = (mode, q.tobytes(), qd.tobytes(), tau.tobytes())
        if key == self._key:
            return self._val
        ql = q.tolist()
        qdd, lam = self.dyn.solve(mode, ql, qd.tolist(), generalized_torque(tau))
        f = edge_forces(mode, self.dyn.fn.edge_positions(ql), lam)
        self._key, self._val = key, (qdd, lam, f)
        return self._val


class ModeFlow:
    """The vector field ``y' = (qd, qdd)`` of one mode under a held torque, y = (q, qd) (16,);
    :meth:`evaluate` caches the KKT solve on y (one solve serves the right-hand side and all
    event functions)."""

    def __init__(self, dyn: ContactDynamics, mode: Mode, tau_full):
        self.solve, self.mode, self.tau_full = dyn.solve, mode, tau_full
        self._key = None
        self._val = None

    def prime(self, y, qdd, lam):
        """Enter a known solution ``(qdd, lam)`` at ``y`` into the cache."""
        dy = np.empty(2 * NQ)
        dy[:NQ] = y[NQ:]
        dy[NQ:] = qdd
        self._key, self._val = y.tobytes(), (dy, lam, y[:NQ].tolist())

    def evaluate(self, y):
        """``(y' (16,), lam, q as a list)`` at y."""
        key = y.tobytes()
        if key == self._key:
            return self._val
        yl = y.tolist()
        ql, qdl = yl[:NQ], yl[NQ:]
        qdd, lam = self.solve(self.mode, ql, qdl, self.tau_full)
        dy = np.empty(2 * NQ)
        dy[:NQ] = y[NQ:]
        dy[NQ:] = qdd
        val = (dy, lam, ql)
        self._key, self._val = key, val
        return val

    def __call__(self, t, y):
        return self.evaluate(y)[0]

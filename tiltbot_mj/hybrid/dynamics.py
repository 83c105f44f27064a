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

from tiltbot_mj._compile import call
from tiltbot_mj.hybrid import _kernels
from tiltbot_mj.hybrid.modes import DOUBLE, FLAT, FLIGHT, TILTED, Mode, parts_of
from tiltbot_mj.hybrid.record import SimulationStop
from tiltbot_mj.model._generated import analytic_kernels as _ak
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
        # the compiled analytic functions' coefficients (None: evaluate the functions here)
        self.coef = am._coef if type(am) is AnalyticModel else None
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

    def energy(self, q, qd) -> float:
        """Kinetic plus potential energy (J) at the arrays ``q``, ``qd`` (8,) (the compiled
        functions for the analytic model: the same numbers as the generated ones)."""
        if self.coef is not None:
            return float(_ak.kinetic_energy(q, qd, self.coef)) + float(
                _ak.potential_energy(q, self.coef)
            )
        ql = q.tolist()
        return float(self.kinetic_energy(ql, qd.tolist())) + float(self.potential_energy(ql))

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
        num = den = 0.0  # summed in edge order (as the compiled rows, hybrid._rows)
        for k in range(4):
            num += f[k, 1] * e[k, 0]
            den += f[k, 1]
        if den <= 0:
            return math.nan
        return float(num / den)
    if lam[1] <= 0:
        return math.nan
    return float(e[mode.point, 0] + lam[2] / lam[1])


def cached(cache: dict, mode: Mode, make):
    """``make(mode)``, kept in ``cache`` (at most 512 modes: the anchors differ from touchdown to
    touchdown)."""
    v = cache.get(mode)
    if v is None:
        if len(cache) > 512:
            cache.clear()
        v = cache[mode] = make(mode)
    return v


def _part_rows(mode: Mode) -> np.ndarray:
    code = {TILTED: _kernels.TILTED_CODE, FLAT: _kernels.FLAT_CODE}
    rows = [[code[m.kind], m.point, m.foot, m.slip] for m in parts_of(mode)]
    return np.array(rows, np.int64).reshape(-1, 4)


def _anchor_rows(mode: Mode) -> np.ndarray:
    rows = [[m.anchor[0], m.anchor[1], m.angle] for m in parts_of(mode)]
    return np.array(rows, float).reshape(-1, 3)


class ContactDynamics:
    """Constraints, KKT solve and impact map of the modes of one robot.

    Args:
      fn: the model's :class:`FlatFunctions`.
      foot_angle_jacobians: (2, 8), constant (the foot angles are linear in q).
      mu: friction coefficient of sliding contacts (``inf``: they never slide).
    """

    def __init__(self, fn: FlatFunctions, foot_angle_jacobians, mu: float):
        self.fn = fn
        self.ja = np.ascontiguousarray(foot_angle_jacobians, float)
        self.mu = mu
        self._parts: dict = {}
        self._anchors: dict = {}

    def parts(self, mode: Mode) -> np.ndarray:
        """The mode's parts as the compiled kernels take them (``hybrid._kernels``): int64
        (n, 4) rows ``(kind, point, foot, slip)``, kind 1 tilted, 2 flat (cached)."""
        return cached(self._parts, mode, _part_rows)

    def anchors(self, mode: Mode) -> np.ndarray:
        """The parts' held points and flat angles, float (n, 3) rows (x, z, angle) (cached)."""
        return cached(self._anchors, mode, _anchor_rows)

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
        rank tolerance: singular values below ``1e-8`` times the largest (compiled for the
        analytic model: ``hybrid._kernels.constraint_svals``)."""
        if mode.kind == FLIGHT:
            return 0, math.inf
        if self.fn.coef is not None:
            q = np.ascontiguousarray(q, float)
            s = call(_kernels.constraint_svals, q, self.fn.coef, self.parts(mode), self.ja)
        else:
            s = np.linalg.svd(self.constraints(mode, q)[0], compute_uv=False)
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
        """[[M, -W], [J, 0]] of ``mode`` at the list ``ql``, (8 + k, 8 + k) (a fresh array;
        assembled by the compiled :func:`tiltbot_mj.hybrid._kernels.assemble`).

        J (k, 8) are the constraint rows; W (8, k) maps the multipliers to generalized forces:
        W = J^T for sticking contacts, and for a sliding one (slip s) its normal column is
        ``(J_z - s mu J_x)^T`` (Coulomb: f_x = -s mu f_z). ``friction=False``: W = J^T
        throughout (the frictionless M-orthogonal projection used against drift).
        """
        parts = self.parts(mode)
        K = np.zeros((NQ + mode.ncon, NQ + mode.ncon))
        args = (
            np.ascontiguousarray(M, float).ravel(),
            _fromiter(self.fn.edge_jacobians(ql), _F64, 64),
            parts,
            self.ja,
            float(self.mu),
            bool(friction),
            K,
        )
        call(_kernels.assemble, *args)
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

    def solve(self, mode: Mode, ql, qdl, tau_full):
        """KKT solve of eq. (4) at ``ql``, ``qdl`` (8 floats each, lists or arrays) with the
        generalized torque ``tau_full`` = S tau (8,): ``(qdd (8,), lam (nforce,))``, ``lam``
        in the full layout (see ``Mode.nforce``; a sliding contact's f_x = -slip mu f_z).

        One LU solve with partial pivoting of the (8 + k)-square KKT system (in flight k = 0:
        M qdd = S tau - bias), by the compiled
        :func:`tiltbot_mj.hybrid._kernels.contact_rhs` for the analytic model (its compiled
        functions), else :func:`~tiltbot_mj.hybrid._kernels.kkt_solve` on the model's functions
        (in flight then a Cholesky solve). Raises numpy.linalg.LinAlgError if the matrix is
        singular.
        """
        dy, lam = self.flow(mode, ql, qdl, tau_full)
        return dy[NQ:].copy(), lam

    def flow(self, mode: Mode, q, qd, tau_full):
        """``(y' (16,), lam (nforce,))`` of y = (q, qd) in ``mode`` (:meth:`solve`); ``y'`` is a
        fresh array."""
        fn = self.fn
        if mode.kind == FLIGHT and fn.coef is None:
            ql, qdl = list(q), list(qd)
            M = _fromiter(fn.mass_matrix(ql), _F64, 64)
            M.shape = (NQ, NQ)
            r = tau_full - _fromiter(fn.bias(ql, qdl), _F64, NQ)
            _, x, info = _dposv(M, r)
            if info:
                raise np.linalg.LinAlgError("mass matrix not positive definite")
            dy = np.empty(2 * NQ)
            dy[:NQ] = qd
            dy[NQ:] = x
            return dy, _EMPTY
        out = np.empty(2 * NQ + 6)
        parts = self.parts(mode)
        k = call(self._kernel, q, qd, tau_full, parts, out)
        if mode.kind == FLIGHT:
            return out[: 2 * NQ], _EMPTY
        return out[: 2 * NQ], self.expand(mode, out[2 * NQ : 2 * NQ + k])

    def _kernel(self, q, qd, tau_full, parts, out) -> int:
        fn = self.fn
        if fn.coef is not None:
            return _kernels.contact_rhs(
                np.asarray(q, _F64),
                np.asarray(qd, _F64),
                tau_full,
                fn.coef,
                parts,
                self.ja,
                float(self.mu),
                out,
            )
        ql, qdl = list(q), list(qd)
        out[:NQ] = qd
        return _kernels.kkt_solve(
            _fromiter(fn.mass_matrix(ql), _F64, 64),
            _fromiter(fn.bias(ql, qdl), _F64, NQ),
            _fromiter(fn.edge_jacobians(ql), _F64, 64),
            _fromiter(fn.edge_bias(ql, qdl), _F64, NQ),
            tau_full,
            parts,
            self.ja,
            float(self.mu),
            out,
        )

    # ------------------------------------------------------------------ impacts
    def impact(self, mode: Mode, q, qd_minus, friction=False):
        """(qd_plus, Lam) of the plastic impact onto ``mode`` (Lam in the full layout).

        Sticking contacts lose their whole velocity (the paper's plastic impact). A sliding
        contact loses its normal velocity only; with ``friction`` its tangential impulse is
        ``-slip * mu * Lam_z`` (Coulomb), else none (the frictionless M-orthogonal projection
        that :meth:`project` uses against drift)."""
        if mode.kind == FLIGHT:
            return qd_minus.copy(), np.zeros(0)
        mu_out = None if friction else 0.0
        if self.fn.coef is not None:  # the analytic model: one compiled call
            out = np.empty(NQ + 6)
            args = (
                np.asarray(q, _F64),
                np.asarray(qd_minus, _F64),
                self.fn.coef,
                self.parts(mode),
                self.ja,
                float(self.mu),
                bool(friction),
                out,
            )
            try:
                k = call(_kernels.impact_solve, *args)
            except np.linalg.LinAlgError:
                raise np.linalg.LinAlgError("singular impact matrix") from None
            if k < 0:
                return np.full(NQ, np.nan), np.full(mode.nforce, np.nan)
            return out[:NQ].copy(), self.expand(mode, out[NQ : NQ + k].copy(), mu=mu_out)
        ql = np.asarray(q, float).tolist()
        M = self.mass(ql)
        K = self.kkt_matrix(mode, ql, M, friction=friction)
        rhs = np.zeros(NQ + mode.ncon)
        rhs[:NQ] = M @ qd_minus
        _, _, sol, info = _dgesv(K, rhs)
        if info:
            raise np.linalg.LinAlgError("singular impact matrix")
        return sol[:NQ], self.expand(mode, sol[NQ:], mu=mu_out)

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
        if self.fn.coef is not None:  # the common case, q on the constraints: one call
            out = np.empty(NQ + 6)
            args = (q, qd, self.fn.coef, self.parts(mode), self.anchors(mode), self.ja,
                    float(self.mu), out)  # fmt: skip
            try:
                k = call(_kernels.project_as_is, *args)
            except np.linalg.LinAlgError:
                raise np.linalg.LinAlgError("singular impact matrix") from None
            if k != -2:
                return q.copy(), (out[:NQ].copy() if k >= 0 else np.full(NQ, np.nan))
        return self._project_newton(mode, q, qd)

    def _project_newton(self, mode: Mode, q, qd):
        """:meth:`project` in Python: up to 6 Newton steps, then the velocity projection."""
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

    @staticmethod
    def key(mode: Mode, q, qd, tau) -> tuple:
        """The cache key of a mode at ``(q, qd, tau)``."""
        return (mode, q.tobytes(), qd.tobytes(), tau.tobytes())

    def __call__(self, mode: Mode, q, qd, tau):
        key = self.key(mode, q, qd, tau)
        if key == self._key:
            return self._val
        ql = q.tolist()
        qdd, lam = self.dyn.solve(mode, ql, qd.tolist(), generalized_torque(tau))
        f = edge_forces(mode, self.dyn.fn.edge_positions(ql), lam)
        self._key, self._val = key, (qdd, lam, f)
        return self._val

    def prime(self, mode: Mode, q, qd, tau, qdd, lam, f) -> None:
        """Enter ``(qdd, lam, f)`` computed elsewhere (the same numbers) for ``(q, qd, tau)``."""
        self._key, self._val = self.key(mode, q, qd, tau), (qdd, lam, f)


class ModeFlow:
    """The vector field ``y' = (qd, qdd)`` of one mode under a held torque, y = (q, qd) (16,);
    :meth:`evaluate` caches the KKT solve on y (one solve serves the right-hand side and all
    event functions)."""

    def __init__(self, dyn: ContactDynamics, mode: Mode, tau_full):
        self.dyn, self.mode, self.tau_full = dyn, mode, tau_full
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
        dy, lam = self.dyn.flow(self.mode, y[:NQ], y[NQ:], self.tau_full)
        val = (dy, lam, y[:NQ].tolist())
        self._key, self._val = key, val
        return val

    def __call__(self, t, y):
        return self.evaluate(y)[0]

    def compiled_step(self, tab, rtol, atol):
        """The Runge-Kutta step of this flow as one compiled call
        (:func:`tiltbot_mj.hybrid._kernels.rk_step`), for :func:`~tiltbot_mj.hybrid.integrator.
        integrate`'s ``step``; ``None`` for a model without compiled functions.
        The multipliers at the new state enter the cache (the event functions read them)."""
        dyn, mode = self.dyn, self.mode
        if dyn.fn.coef is None:
            return None
        parts, coef, ja, mu = dyn.parts(mode), dyn.fn.coef, dyn.ja, float(dyn.mu)
        n, tau_full = tab.n, np.ascontiguousarray(self.tau_full, float)
        if tab.dop:
            E, E3, E5 = _EMPTY, tab.E3, tab.E5
        else:
            E, E3, E5 = tab.E, _EMPTY, _EMPTY
        k = mode.ncon
        args = (tab.A2, tab.B, tab.C, n, tab.exponent, E, E3, E5, tab.dop, float(rtol),
                float(atol), tau_full, coef, parts, ja, mu)  # fmt: skip

        def step(t, y, f, h_abs, t1, snap, K):
            K[0] = f
            y_new = np.empty(2 * NQ)
            out = np.empty(2 * NQ + 6)
            ok, t_new, h, h_next = call(
                _kernels.rk_step, t, y, h_abs, t1, snap, K, *args, y_new, out
            )
            if not ok:
                return None
            f_new = K[n].copy()
            self._key = y_new.tobytes()
            self._val = (
                f_new,
                dyn.expand(mode, out[2 * NQ : 2 * NQ + k].copy()),
                y_new[:NQ].tolist(),
            )
            return t_new, y_new, f_new, h, h_next

        return step

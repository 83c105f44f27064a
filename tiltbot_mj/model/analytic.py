"""The analytic Euler-Lagrange model of the flying tilting robot (paper section 2.2, eq. (1)).

``M(q) qdd + N(q, qd) + G(q) = tau`` with ``q = (xi, eta, alpha, beta1..beta5)`` (docs/conventions.md)
and ``tau = (0, 0, 0, tau1..tau5)``, plus the kinematics the hybrid model needs: the four sole
edges (positions, Jacobians, Jdot qd), sole centres, foot angles, joint points, the total centre
of mass, and the energies. All positions are world (x, z) with x horizontal and z up; angles
are counter-clockwise in the x-z plane.

The equations are derived symbolically by ``scripts/derive_analytic.py`` and evaluated by the
straight-line code it writes to ``tiltbot_mj/_generated/analytic_code.py``; nothing here calls
sympy or MuJoCo (``from_mjmodel`` only reads parameters from a compiled model).

Modelling assumptions (written out where the equations are derived, in the script): rigid
planar bodies; both feet equal, the opposite one turned by pi about its ankle; ankles at the
centre of the foot's top face; no motor inertia, friction or damping; gravity along -z.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tiltbot_mj.model import _kernels
from tiltbot_mj.model._generated import analytic_code, analytic_kernels
from tiltbot_mj.model.mjcf import NU, FallGeometry, Params

__all__ = ["AnalyticModel"]

_isfinite = math.isfinite
_F64 = np.dtype(np.float64)
_fromiter = np.fromiter
_empty = np.empty
_mass_matrix_into, _bias_into = _kernels.mass_matrix_into, _kernels.bias_into
_gravity_into, _CACHE_ERRORS = _kernels.gravity_into, _kernels.CACHE_ERRORS


def _vector(x, name: str, n: int, what: str) -> list[float]:
    """``x`` as a list of ``n`` finite floats, else a one-line ValueError / TypeError."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == (n,):
        values = x.tolist()
    else:
        if isinstance(x, (str, bytes)) or np.iscomplexobj(x):
            raise TypeError(f"{name} must be real numbers {what}; got {type(x).__name__}")
        try:
            arr = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be real numbers {what}; got {type(x).__name__}") from None
        if arr.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},) {what}; got shape {arr.shape}")
        values = arr.tolist()
    total = sum(values)
    if total - total != 0.0:  # cheap screen: nan or inf somewhere (or a sum that overflows)
        for v in values:
            if not _isfinite(v):
                raise ValueError(
                    f"{name} must be finite {what}; "
                    f"got {np.array2string(np.asarray(values), max_line_width=10**6)}"
                )
    return values


def _f64(x, name: str, n: int, what: str) -> np.ndarray:
    """``x`` as a float64 (n,) array for the compiled kernels (checked like :func:`_vector`
    unless it is one already: the kernels test finiteness)."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == (n,):
        return x
    return np.array(_vector(x, name, n, what))


def _retry(kernel, *args) -> bool:
    """``kernel(*args)`` again after a compiled-code cache error, compiled in memory."""
    _kernels.disable_cache()
    return kernel(*args)


def _array(values, shape):
    """Float64 array of ``shape`` from a flat tuple of generated values."""
    a = _fromiter(values, _F64, len(values))
    a.shape = shape
    return a


_Q = "= (xi, eta, alpha, beta1..beta5) [m, m, rad x 6]"
_QD = "= d/dt (xi, eta, alpha, beta1..beta5) [m/s, m/s, rad/s x 6]"
_TAU = "= joint torques (tau1..tau5) on beta1..beta5 [N m]"


class AnalyticModel:
    """Flight dynamics and kinematics of the tilting robot for one parameter set.

    Args:
      params: physical parameters (``tiltbot_mj.model.Params``); default the paper's.
      fall: the body's points for the fall test (``tiltbot_mj.model.FallGeometry``); default
        the shipped model's.

    Every method takes ``q`` (8,) = (xi, eta, alpha, beta1..beta5) and, where it needs one,
    ``qd`` (8,) its time derivative; both finite, else ``ValueError``. Results are fresh numpy
    float64 arrays (or floats) in world coordinates (x, z), SI units.
    """

    def __init__(self, params: Params | None = None, fall: FallGeometry | None = None):
        if params is None:
            params = Params()
        if fall is None:
            fall = FallGeometry()
        if not isinstance(fall, FallGeometry):
            raise TypeError(
                f"fall must be a tiltbot_mj.model.FallGeometry; got {type(fall).__name__}"
            )
        self.fall = fall
        if not isinstance(params, Params):
            raise TypeError(
                f"params must be a tiltbot_mj.model.Params; got {type(params).__name__}"
            )
        values = dataclasses.asdict(params)
        for key, v in values.items():
            if not (isinstance(v, (int, float)) and _isfinite(v) and v >= 0):
                raise ValueError(f"parameter {key} must be a finite non-negative number; got {v!r}")
        self.params = params
        f = analytic_code.make(**{k: float(values[k]) for k in analytic_code.PARAM_NAMES})
        # the coefficients of the compiled twin of the generated code (model.kernel_source)
        self._coef = analytic_kernels.coefficients(
            **{k: float(values[k]) for k in analytic_code.PARAM_NAMES}
        )
        self._mass_matrix = f["mass_matrix"]
        self._bias = f["bias"]
        self._gravity = f["gravity"]
        self._edge_positions = f["edge_positions"]
        self._edge_jacobians = f["edge_jacobians"]
        self._edge_bias = f["edge_bias"]
        self._sole_centres = f["sole_centres"]
        self._foot_angles = f["foot_angles"]
        self._joint_positions = f["joint_positions"]
        self._com = f["com"]
        self._com_jacobian = f["com_jacobian"]
        self._kinetic_energy = f["kinetic_energy"]
        self._potential_energy = f["potential_energy"]
        self._foot_angle_jacobians = np.array(f["foot_angle_jacobians"](), dtype=float).reshape(
            2, 8
        )

    @classmethod
    def from_mjmodel(cls, model) -> AnalyticModel:
        """Analytic model with the parameters and the fall geometry of a compiled tiltbot
        ``mujoco.MjModel``."""
        return cls(Params.from_mjmodel(model), FallGeometry.from_mjmodel(model))

    def __repr__(self) -> str:
        return f"AnalyticModel({self.params!r})"

    # -- dynamics ------------------------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """Mass matrix M(q), (8, 8), symmetric positive definite (MuJoCo's ``mj_fullM``)."""
        qa = _f64(q, "q", 8, _Q)
        out = _empty((8, 8))
        try:
            ok = _mass_matrix_into(qa, self._coef, out)
        except _CACHE_ERRORS:
            ok = _retry(_mass_matrix_into, qa, self._coef, out)
        if not ok:
            _vector(q, "q", 8, _Q)  # raises the one-line error naming the non-finite input
        return out

    def bias(self, q, qd) -> np.ndarray:
        """N(q, qd) + G(q), (8,): Coriolis, centrifugal and gravity terms of eq. (1), with the
        sign of MuJoCo's ``qfrc_bias`` (M qdd + bias = tau)."""
        qa, qda = _f64(q, "q", 8, _Q), _f64(qd, "qd", 8, _QD)
        out = _empty(8)
        try:
            ok = _bias_into(qa, qda, self._coef, out)
        except _CACHE_ERRORS:
            ok = _retry(_bias_into, qa, qda, self._coef, out)
        if not ok:
            _vector(q, "q", 8, _Q)
            _vector(qd, "qd", 8, _QD)
        return out

    def gravity(self, q) -> np.ndarray:
        """G(q) = dV/dq, (8,) (generalized gravity force with the sign of ``qfrc_bias``)."""
        qa = _f64(q, "q", 8, _Q)
        out = _empty(8)
        try:
            ok = _gravity_into(qa, self._coef, out)
        except _CACHE_ERRORS:
            ok = _retry(_gravity_into, qa, self._coef, out)
        if not ok:
            _vector(q, "q", 8, _Q)
        return out

    def dynamics(self, q, qd, tau5) -> np.ndarray:
        """Flight (z = 0) accelerations qdd, (8,): M qdd = (0, 0, 0, tau1..tau5) - bias."""
        m = self.mass_matrix(q)
        rhs = -self.bias(q, qd)
        rhs[3:] += _vector(tau5, "tau5", NU, _TAU)
        return np.linalg.solve(m, rhs)

    def kinetic_energy(self, q, qd) -> float:
        """U = sum 1/2 m |v_com|^2 + 1/2 I omega^2 [J] (from body velocities, not from M)."""
        return float(self._kinetic_energy(_vector(q, "q", 8, _Q), _vector(qd, "qd", 8, _QD)))

    def potential_energy(self, q) -> float:
        """V = g sum m z_com [J], zero at ground level z = 0."""
        return float(self._potential_energy(_vector(q, "q", 8, _Q)))

    # -- kinematics ----------------------------------------------------------------------------
    def edge_positions(self, q) -> np.ndarray:
        """World (x, z) of the sole edges, (4, 2): ref_edge_neg, ref_edge_pos, opp_edge_neg,
        opp_edge_pos (the sites of models/tiltbot.xml)."""
        return _array(self._edge_positions(_vector(q, "q", 8, _Q)), (4, 2))

    def edge_jacobians(self, q) -> np.ndarray:
        """d(edge x, z)/dq, (4, 2, 8), edges in the order of ``edge_positions``."""
        return _array(self._edge_jacobians(_vector(q, "q", 8, _Q)), (4, 2, 8))

    def edge_bias(self, q, qd) -> np.ndarray:
        """Jdot qd of each edge point, (4, 2): edge acceleration = J qdd + Jdot qd."""
        return _array(self._edge_bias(_vector(q, "q", 8, _Q), _vector(qd, "qd", 8, _QD)), (4, 2))

    def sole_centres(self, q) -> np.ndarray:
        """World (x, z) of the reference and opposite sole centres, (2, 2)."""
        return _array(self._sole_centres(_vector(q, "q", 8, _Q)), (2, 2))

    def foot_angles(self, q) -> np.ndarray:
        """Foot frame angles (alpha, phi), (2,), phi = alpha + beta1 + ... + beta5 + pi
        (not wrapped). Each foot's local +x points along R(angle)(1, 0)."""
        return _fromiter(self._foot_angles(_vector(q, "q", 8, _Q)), _F64, 2)

    def foot_angle_jacobians(self) -> np.ndarray:
        """d(alpha, phi)/dq, (2, 8) (constant)."""
        return self._foot_angle_jacobians.copy()

    def joint_positions(self, q) -> np.ndarray:
        """World (x, z) of the joints A1 (beta1), knee (beta2), hip (beta3), knee (beta4),
        A2 (beta5), (5, 2)."""
        return _array(self._joint_positions(_vector(q, "q", 8, _Q)), (5, 2))

    def com(self, q) -> np.ndarray:
        """World (x, z) of the robot's total centre of mass, (2,)."""
        return _fromiter(self._com(_vector(q, "q", 8, _Q)), _F64, 2)

    def com_jacobian(self, q) -> np.ndarray:
        """d(com x, z)/dq, (2, 8)."""
        return _array(self._com_jacobian(_vector(q, "q", 8, _Q)), (2, 8))

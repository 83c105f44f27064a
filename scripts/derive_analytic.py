"""Derive the analytic flight model of the tilting robot and write it as straight-line code.

    python scripts/derive_analytic.py            # (re)write tiltbot_mj/model/_generated/analytic_code.py
    python scripts/derive_analytic.py --check    # exit 1 if the committed file differs

What is derived (sympy, symbolic in the physical parameters of ``tiltbot_mj.model.Params``):

* the Lagrangian L = U - V of the flying robot (8 free generalized coordinates, paper eq. (1)),
  the Euler-Lagrange equations d/dt dL/dqd - dL/dq = tau written as M(q) qdd + N(q, qd) + G(q);
* the kinematics of the four sole edges (world x, z), their Jacobians and Jdot qd;
* the two sole centres and foot angles, the five joint points (A1, knee, hip, knee, A2), the
  total centre of mass and its Jacobian, the kinetic and the potential energy.

Geometry (CONVENTIONS.md and models/tiltbot.xml). Angles are counter-clockwise in the x-z
plane, R(th)(x, z) = (x cos th - z sin th, x sin th + z cos th). With q = (xi, eta, alpha,
beta1..beta5) the absolute angles are

    theta0 = alpha,  theta_i = alpha + beta1 + ... + beta_i  (i = 1..5),

theta1..theta4 the link angles and theta5 = theta4 + beta5 the direction from the opposite
ankle A2 to its sole; that foot's frame angle is phi = theta5 + pi. The derivation works in the
absolute coordinates p = (xi, eta, theta0..theta5) = T q, where T is constant (identity on
xi, eta; lower-triangular ones on the angles). Because T is constant the Lagrangian in q is the
one in p with pd = T qd, and exactly

    M(q) = T^T M_p(p) T,   N(q, qd) + G(q) = T^T (N_p(p, pd) + G_p(p)),   J_q = J_p T,
    Jdot_q qd = Jdot_p pd.

In p every mass-matrix entry is a single cos(theta_a - theta_b) or cos/sin(theta_a) term, so
the generated code is short; the products with T are emitted as running (suffix) sums.

Modelling assumptions (those of CONVENTIONS.md, used where marked below):
  A1  rigid planar bodies; the robot moves in the x-z plane only (no out-of-plane terms);
  A2  both feet are equal (one set of foot parameters) and the opposite foot is the reference
      foot turned by pi about the ankle axis, as in models/tiltbot.xml;
  A3  the ankle sits at the centre of the foot's top face, a height foot_height above the sole;
  A4  link centre of mass on the link axis at link_com from its proximal joint, foot centre of
      mass above the sole centre at foot_com; inertias are about the centre of mass;
  A5  no motor inertia, friction or damping (motors neglected, as in the paper);
  A6  gravity of magnitude g along world -z; potential energy zero at z = 0.

The output is deterministic (sympy's cse on a fixed expression order, sorted constants), so the
``--check`` comparison is byte-exact for a given sympy version.
"""

from __future__ import annotations

import argparse
import difflib
import importlib.util
import pathlib
import sys

import sympy as sp
from sympy.printing.str import StrPrinter
from sympy.simplify.fu import TR10i

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUTPUT = ROOT / "tiltbot_mj" / "model" / "_generated" / "analytic_code.py"

# ---------------------------------------------------------------------------------------------
# Symbols
# ---------------------------------------------------------------------------------------------
PARAM_NAMES = (
    "link_length",
    "link_mass",
    "link_com",
    "link_inertia",
    "foot_length",
    "foot_height",
    "foot_mass",
    "foot_com",
    "foot_inertia",
    "gravity",
)
PARAMS = sp.symbols(PARAM_NAMES, positive=True)
(l, m_l, c_l, I_l, l_f, h_f, m_f, c_f, I_f, g) = PARAMS
PARAM_SET = set(PARAMS)

Q_NAMES = ("xi", "eta", "alpha", "beta1", "beta2", "beta3", "beta4", "beta5")
Q = sp.symbols(Q_NAMES, real=True)
QD = sp.symbols(tuple(n + "_d" for n in Q_NAMES), real=True)
# absolute coordinates p = (xi, eta, theta0..theta5) and their rates
TH = sp.symbols(tuple(f"theta{i}" for i in range(6)), real=True)
THD = sp.symbols(tuple(f"theta{i}_d" for i in range(6)), real=True)
P = (Q[0], Q[1]) + TH
PD = (QD[0], QD[1]) + THD
PDD = sp.symbols(tuple(f"pdd{i}" for i in range(8)), real=True)
NP = 8


def rot(th, x, z):
    """R(th)(x, z) as a sympy 2-vector (world x, z)."""
    return sp.Matrix([x * sp.cos(th) - z * sp.sin(th), x * sp.sin(th) + z * sp.cos(th)])


# ---------------------------------------------------------------------------------------------
# Geometry in absolute coordinates p
# ---------------------------------------------------------------------------------------------
BASE = sp.Matrix([Q[0], Q[1]])  # reference sole centre (xi, eta)
A1 = BASE + rot(TH[0], 0, h_f)  # A3: ankle on the top face
JOINTS = [A1]  # P_1 .. P_5 = A1, knee, hip, knee, A2
for i in range(1, 5):
    JOINTS.append(JOINTS[-1] + rot(TH[i], 0, l))
A2 = JOINTS[4]
SOLE_OPP = A2 + rot(TH[5], 0, h_f)  # A2, A3: opposite sole centre
PHI = TH[5] + sp.pi  # opposite foot frame angle
SOLES = [BASE, SOLE_OPP]
# edges: sole centre + R(foot angle)(-+foot_length/2, 0), order of EDGE_SITES
EDGES = [
    BASE + rot(TH[0], -l_f / 2, 0),
    BASE + rot(TH[0], l_f / 2, 0),
    SOLE_OPP + rot(PHI, -l_f / 2, 0),
    SOLE_OPP + rot(PHI, l_f / 2, 0),
]

# bodies: (centre of mass, index of its absolute angle in TH, mass, inertia about the COM); A4
BODIES = [(BASE + rot(TH[0], 0, c_f), 0, m_f, I_f)]
for i in range(1, 5):
    BODIES.append((JOINTS[i - 1] + rot(TH[i], 0, c_l), i, m_l, I_l))
BODIES.append((A2 + rot(TH[5], 0, h_f - c_f), 5, m_f, I_f))  # A2: foot turned by pi
TOTAL_MASS = sum(b[2] for b in BODIES)
COM = sum((b[2] * b[0] for b in BODIES), sp.zeros(2, 1)) / TOTAL_MASS


def jac_p(vec):
    """Jacobian d vec / d p of a 2-vector (2, 8)."""
    return vec.jacobian(sp.Matrix(P))


def jdot_pd(vec):
    """Jdot_p pd = d/dt (J_p pd) at fixed pd of a 2-vector (2,)."""
    v = jac_p(vec) * sp.Matrix(PD)
    return sp.Matrix([sum(sp.diff(v[r], P[k]) * PD[k] for k in range(NP)) for r in range(2)])


def compact(expr):
    """Canonical short form of a trigonometric polynomial: sin^2 -> 1 - cos^2, expand, then
    products of sin/cos into sin/cos of angle differences (exact identities)."""
    expr = sp.expand(expr).subs({sp.sin(t) ** 2: 1 - sp.cos(t) ** 2 for t in TH})
    return TR10i(sp.expand(expr))


# ---------------------------------------------------------------------------------------------
# Lagrangian and Euler-Lagrange equations (paper eq. (1)) in p
# ---------------------------------------------------------------------------------------------
def derive_dynamics():
    """Return (M_p (8x8), N_p (8,), G_p (8,), U, V) in absolute coordinates."""
    # U = sum 1/2 m |v_com|^2 + 1/2 I omega^2 with v_com = J_p pd (A1, A5); M_p = d^2U/dpd^2
    m_p = sp.zeros(NP, NP)
    for com, k, m, inertia in BODIES:
        jv = jac_p(com)
        m_p += m * jv.T * jv
        m_p[2 + k, 2 + k] += inertia
    m_p = m_p.applyfunc(compact)
    pd = sp.Matrix(PD)
    U = sp.Rational(1, 2) * (pd.T * m_p * pd)[0, 0]
    V = g * sum(m * com[1] for com, _, m, _ in BODIES)  # A6
    L = U - V
    # Euler-Lagrange: E_i = d/dt dL/dpd_i - dL/dp_i, d/dt by the chain rule in (p, pd, pdd)
    eqs = []
    for i in range(NP):
        dl_dpd = sp.diff(L, PD[i])
        ddt = sum(
            sp.diff(dl_dpd, P[k]) * PD[k] + sp.diff(dl_dpd, PD[k]) * PDD[k] for k in range(NP)
        )
        eqs.append(sp.expand(ddt - sp.diff(L, P[i])))
    zero_pd = {s: 0 for s in PD + PDD}
    m_el = sp.Matrix(NP, NP, lambda i, k: sp.diff(eqs[i], PDD[k]))
    g_p = [compact(e.subs(zero_pd)) for e in eqs]
    n_p = [
        compact(eqs[i] - sum(m_el[i, k] * PDD[k] for k in range(NP)) - g_p[i]) for i in range(NP)
    ]
    # self-checks: the mass matrix read off the E-L equations is M_p, and N_p is the
    # Christoffel form N_i = sum_jk 1/2 (dM_ij/dp_k + dM_ik/dp_j - dM_jk/dp_i) pd_j pd_k
    assert all(sp.expand(e) == 0 for e in (m_el - m_p)), "E-L mass matrix differs from M_p"
    for i in range(NP):
        chris = sum(
            sp.Rational(1, 2)
            * (sp.diff(m_p[i, j], P[k]) + sp.diff(m_p[i, k], P[j]) - sp.diff(m_p[j, k], P[i]))
            * PD[j]
            * PD[k]
            for j in range(NP)
            for k in range(NP)
        )
        assert sp.expand(compact(chris) - n_p[i]) == 0, f"Christoffel form differs in row {i}"
    assert all(sp.expand(gi - sp.diff(V, P[i])) == 0 for i, gi in enumerate(g_p))
    return m_p, n_p, g_p, U, V


# ---------------------------------------------------------------------------------------------
# Code generation
# ---------------------------------------------------------------------------------------------
class _Printer(StrPrinter):
    """Python source for float arithmetic: x*x for squares, floats for rationals."""

    def _print_Pow(self, expr):
        base, e = expr.as_base_exp()
        if e == 2:
            b = self._print(base)
            return f"{b}*{b}" if base.is_Symbol else f"({b})*({b})"
        if e == -1:
            return f"1/{self.parenthesize(base, 100)}"
        return super()._print_Pow(expr)

    def _print_Rational(self, expr):
        return repr(float(expr))

    def _print_Half(self, expr):
        return "0.5"


_PRINT = _Printer().doprint


class Constants:
    """Registry of parameter-only coefficients, hoisted out of the evaluation functions.

    A first pass (``mapping is None``) only collects the coefficients; ``finalize`` then names
    them k0, k1, ... in sorted order, and a second pass writes the expressions with them.
    """

    def __init__(self):
        self.keys: set[sp.Expr] = set()
        self.mapping: dict[sp.Expr, sp.Symbol] | None = None

    def coefficient(self, coeff):
        """sympy factor standing for coeff: a number, k_i or -k_i."""
        if not coeff.free_symbols:
            return coeff
        key = sp.factor(coeff)
        sign = 1
        if key.could_extract_minus_sign():
            key, sign = sp.factor(-key), -1
        if self.mapping is None:
            self.keys.add(key)
            return sign * key
        return sign * self.mapping[key]

    def hoist(self, expr):
        """Write expr as sum_i coeff_i * monomial_i in the state atoms (sin, cos, q, qd)."""
        expr = sp.expand(expr)
        if not (expr.free_symbols - PARAM_SET):
            return self.coefficient(expr)
        funcs = sorted(expr.atoms(sp.Function), key=sp.default_sort_key)
        dummies = {f: sp.Dummy() for f in funcs}
        bare = sorted(
            expr.subs(dummies).free_symbols - PARAM_SET - set(dummies.values()),
            key=sp.default_sort_key,
        )
        gens = funcs + bare
        poly = sp.Poly(expr, *gens)
        terms = []
        for monom, coeff in sorted(poly.as_dict(native=False).items()):
            mono = sp.Mul(*[gen**e for gen, e in zip(gens, monom)])
            terms.append(self.coefficient(coeff) * mono)
        return sp.Add(*terms)

    def finalize(self):
        """Name the coefficients k0, k1, ... (sorted); return the (symbol, expression) list."""
        keys = sorted(self.keys, key=sp.default_sort_key)
        self.mapping = {key: sp.Symbol(f"k{i}") for i, key in enumerate(keys)}
        return [(self.mapping[key], key) for key in keys]


class Function:
    """One generated evaluation function."""

    def __init__(self, name, doc, args, outputs, post=None, returns_tuple=True):
        self.name, self.doc, self.args = name, doc, args
        self.outputs = outputs  # list of sympy expressions in p (before hoisting)
        self.post = post  # callable(list of atoms) -> (assignments, outputs)
        self.returns_tuple = returns_tuple


def _suffix_rows(rows, ncols, first=None):
    """Columns of J_q = J_p T from rows of J_p: angle column j = sum_{a >= j} column a.

    ``first[r]`` is the first column needed of row r (default 2: all angle columns).
    """
    assigns, out = [], []
    counter = iter(range(10**6))
    for r, row in enumerate(rows):
        new = list(row)
        for j in range(ncols - 2, max(1, (first or {}).get(r, 2) - 1), -1):
            e = new[j] + new[j + 1]
            if e.is_Atom:
                new[j] = e
            else:
                s = sp.Symbol(f"s{next(counter)}")
                assigns.append((s, e))
                new[j] = s
        out.append(new)
    return assigns, out


def post_vector(atoms):
    """T^T applied to a vector of 8 p-components."""
    assigns, (row,) = _suffix_rows([atoms], NP)
    return assigns, row


def post_rows(n_rows):
    def post(atoms):
        rows = [atoms[r * NP : (r + 1) * NP] for r in range(n_rows)]
        assigns, out = _suffix_rows(rows, NP)
        return assigns, [e for row in out for e in row]

    return post


def post_mass_matrix(atoms):
    """T^T M_p T from the upper triangle of M_p (row-major, 36 atoms); full 8x8 out."""
    a = [[None] * NP for _ in range(NP)]
    it = iter(atoms)
    for i in range(NP):
        for j in range(i, NP):
            a[i][j] = a[j][i] = next(it)
    # S = M_p T (row suffix sums, all rows), R = T^T S (column suffix sums, upper triangle)
    assigns_s, s = _suffix_rows(a, NP, first={i: i for i in range(2, NP)})
    # R[i][j] = sum_{b >= i} S[b][j] (i >= 2); R is symmetric, so R[i+1][i] = R[i][i+1]
    r = [[None] * NP for _ in range(NP)]
    assigns_r = []
    for i in range(NP - 1, -1, -1):
        for j in range(NP - 1, i - 1, -1):
            if i < 2 or i == NP - 1:
                r[i][j] = s[i][j]
                continue
            e = s[i][j] + (r[i + 1][j] if j > i else r[i][i + 1])
            if e.is_Atom:
                r[i][j] = e
            else:
                sym = sp.Symbol(f"r{i}_{j}")
                assigns_r.append((sym, e))
                r[i][j] = sym
    out = [r[min(i, j)][max(i, j)] for i in range(NP) for j in range(NP)]
    return assigns_s + assigns_r, out


def _angle_lines(expr_symbols, args):
    """Lines computing theta_i (and theta_i_d) from q (and qd), as far as needed."""
    lines = []
    for names, base, beta, want in ((TH, Q[2], Q[3:], "q"), (THD, QD[2], QD[3:], "qd")):
        if want not in args:
            continue
        used = [i for i, t in enumerate(names) if t in expr_symbols]
        if not used:
            continue
        lines.append(f"{names[0]} = {base}")
        for i in range(1, max(used) + 1):
            lines.append(f"{names[i]} = {names[i - 1]} + {beta[i - 1]}")
    return lines


# delta_a_b = theta_b - theta_a = beta_{a+1} + ... + beta_b (a < b); adjacent ones are a beta
DELTA = {
    (a, b): (Q[2 + b] if b == a + 1 else sp.Symbol(f"delta{a}_{b}"))
    for a in range(6)
    for b in range(a + 1, 6)
}


def _use_deltas(expr):
    """sin/cos(theta_a - theta_b) -> sin/cos(+-delta): one subtraction (or none) per pair."""

    def sub(f):
        for (a, b), d in DELTA.items():
            if f.args[0] == TH[b] - TH[a]:
                return f.func(d)
            if f.args[0] == TH[a] - TH[b]:
                return f.func(-d)
        return f

    return expr.replace(lambda x: isinstance(x, (sp.sin, sp.cos)), sub)


def _delta_lines(expr_symbols):
    return [
        f"{d} = theta{b} - theta{a}"
        for (a, b), d in DELTA.items()
        if b > a + 1 and d in expr_symbols
    ]


def _unpack(symbols, needed):
    names = [str(s) if s in needed else "_" for s in symbols]
    return ", ".join(names)


def emit_function(fn: Function, consts: Constants) -> list[str]:
    hoisted = [_use_deltas(consts.hoist(e)) for e in fn.outputs]
    repl, reduced = sp.cse(hoisted, symbols=sp.numbered_symbols("x"), order="canonical")
    body = [f"{s} = {_PRINT(e)}" for s, e in repl]
    atoms, out_assign = [], []
    for i, e in enumerate(reduced):
        if e.is_Atom or fn.post is None:
            atoms.append(e)
        else:
            sym = sp.Symbol(f"a{i}")
            out_assign.append((sym, e))
            atoms.append(sym)
    body += [f"{s} = {_PRINT(e)}" for s, e in out_assign]
    outputs = atoms
    if fn.post is not None:
        post_assign, outputs = fn.post(atoms)
        body += [f"{s} = {_PRINT(e)}" for s, e in post_assign]
    all_syms = set()
    for e in hoisted:
        all_syms |= e.free_symbols
    for (a, b), d in DELTA.items():
        if d in all_syms and b > a + 1:
            all_syms |= {TH[a], TH[b]}
    header = []
    for arg, names, rates in (("q", Q, TH), ("qd", QD, THD)):
        if arg not in fn.args:
            continue
        needed = all_syms & set(names)
        if all_syms & set(rates):
            top = max(i for i, t in enumerate(rates) if t in all_syms)
            needed |= set(names[2 : 3 + top])
        header.append(f"{_unpack(names, needed)} = {arg}")
    header += _angle_lines(all_syms, fn.args) + _delta_lines(all_syms)
    sig = ", ".join(fn.args)
    lines = [f"    def {fn.name}({sig}):", f'        """{fn.doc}"""']
    lines += ["        " + ln for ln in header + body]
    if fn.returns_tuple:
        ret = ", ".join(repr(float(e)) if e.is_Number else _PRINT(e) for e in outputs)
        lines.append(f"        return ({ret},)")
    else:
        (single,) = outputs
        lines.append(f"        return {_PRINT(single)}")
    return lines


def functions():
    """The evaluation functions, in the order they appear in the generated module."""
    m_p, n_p, g_p, U, V = derive_dynamics()
    upper = [m_p[i, j] for i in range(NP) for j in range(i, NP)]
    edge_j = [jac_p(e) for e in EDGES]
    com_j = jac_p(COM)
    flat = lambda mats: [m[r, c] for m in mats for r in range(m.rows) for c in range(m.cols)]
    # kinetic energy straight from the body velocities (not via M): sum 1/2 m |v|^2 + 1/2 I w^2
    u_direct = 0
    for com, k, m, inertia in BODIES:
        v = jac_p(com) * sp.Matrix(PD)
        u_direct += sp.Rational(1, 2) * (m * (v[0] ** 2 + v[1] ** 2) + inertia * THD[k] ** 2)
    assert sp.expand(compact(u_direct) - compact(U)) == 0
    # foot angles in q: alpha and phi = alpha + beta1 + ... + beta5 + pi
    foot_j = [
        sp.Matrix([[Q[2]]]).jacobian(sp.Matrix(Q)),
        sp.Matrix([[sum(Q[2:]) + sp.pi]]).jacobian(sp.Matrix(Q)),
    ]
    return [
        Function(
            "mass_matrix", "M(q), (8, 8) row-major as a 64-tuple.", ["q"], upper, post_mass_matrix
        ),
        Function(
            "bias",
            "N(q, qd) + G(q) as an 8-tuple (MuJoCo's qfrc_bias).",
            ["q", "qd"],
            [n + gg for n, gg in zip(n_p, g_p)],
            post_vector,
        ),
        Function("gravity", "G(q) = dV/dq as an 8-tuple.", ["q"], g_p, post_vector),
        Function(
            "edge_positions", "World (x, z) of the 4 edges, (4, 2) row-major.", ["q"], flat(EDGES)
        ),
        Function(
            "edge_jacobians",
            "d(edge x, z)/dq, (4, 2, 8) row-major.",
            ["q"],
            flat(edge_j),
            post_rows(8),
        ),
        Function(
            "edge_bias",
            "Jdot qd of the 4 edges, (4, 2) row-major.",
            ["q", "qd"],
            flat([jdot_pd(e) for e in EDGES]),
        ),
        Function(
            "sole_centres",
            "World (x, z) of the 2 sole centres, (2, 2) row-major.",
            ["q"],
            flat(SOLES),
        ),
        Function("foot_angles", "(alpha, phi), phi = alpha + sum(beta) + pi.", ["q"], [TH[0], PHI]),
        Function("foot_angle_jacobians", "d(alpha, phi)/dq, (2, 8) row-major.", [], flat(foot_j)),
        Function(
            "joint_positions",
            "World (x, z) of A1, knee, hip, knee, A2; (5, 2).",
            ["q"],
            flat(JOINTS),
        ),
        Function("com", "World (x, z) of the total centre of mass.", ["q"], flat([COM])),
        Function(
            "com_jacobian", "d(com x, z)/dq, (2, 8) row-major.", ["q"], flat([com_j]), post_rows(2)
        ),
        Function(
            "kinetic_energy",
            "U = sum 1/2 m |v|^2 + 1/2 I w^2 in the rates (not via M).",
            ["q", "qd"],
            [compact(u_direct)],
            returns_tuple=False,
        ),
        Function("potential_energy", "V(q) = g sum m z_com.", ["q"], [V], returns_tuple=False),
    ]


HEADER = '''\
# Generated by scripts/derive_analytic.py -- do not edit; change the script and rerun it.
# `python scripts/derive_analytic.py --check` fails when this file and a fresh derivation differ.
# Derived with sympy {sympy_version} (cse output, hence this text, can change with sympy's version).
"""Straight-line code of the tilting robot's flight model (paper eq. (1)) and kinematics.

``make(**params)`` returns a dict of plain Python functions of ``q`` and ``qd`` (sequences of 8
floats: xi, eta, alpha, beta1..beta5 and their rates) that return flat tuples of floats in
row-major order; ``tiltbot_mj.analytic.AnalyticModel`` wraps them in numpy arrays. World frame
x horizontal, z up, angles counter-clockwise in the x-z plane. Inside, theta0 = alpha and
theta_i = alpha + beta1 + ... + beta_i are the absolute angles; the ``k`` names are
parameter-only coefficients computed once in ``make``.
"""

from math import cos, pi, sin

PARAM_NAMES = {param_names!r}


def make({param_sig}):
    """Functions for one parameter set (SI units, names of tiltbot_mj.model.Params)."""
'''


def generate() -> str:
    fns = functions()
    consts = Constants()
    for fn in fns:  # first pass: collect every coefficient
        for e in fn.outputs:
            consts.hoist(e)
    const_assign = consts.finalize()
    c_repl, c_red = sp.cse(
        [e for _, e in const_assign], symbols=sp.numbered_symbols("c"), order="canonical"
    )
    lines = [
        HEADER.format(
            param_names=PARAM_NAMES, param_sig=", ".join(PARAM_NAMES), sympy_version=sp.__version__
        ).rstrip()
    ]
    lines += [f"    {s} = {_PRINT(e)}" for s, e in c_repl]
    lines += [f"    {k} = {_PRINT(e)}" for (k, _), e in zip(const_assign, c_red)]
    for fn in fns:
        lines.append("")
        lines += emit_function(fn, consts)
    names = ", ".join(f'"{fn.name}": {fn.name}' for fn in fns)
    lines += ["", f"    return {{{names}}}", ""]
    return "\n".join(lines)


def _kernel_source():
    """``tiltbot_mj.model.kernel_source.kernel_source``, loaded from its file (it needs nothing
    else of the package, which imports the files written here)."""
    path = ROOT / "tiltbot_mj" / "model" / "kernel_source.py"
    spec = importlib.util.spec_from_file_location("_kernel_source", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.kernel_source


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--check", action="store_true", help="compare with the committed file instead of writing it"
    )
    ap.add_argument("--output", type=pathlib.Path, default=OUTPUT)
    args = ap.parse_args(argv)
    text = generate()
    # the compiled twin of the code, beside it (tiltbot_mj.model.kernel_source)
    outputs = {
        args.output: text,
        args.output.with_name("analytic_kernels.py"): _kernel_source()(text),
    }
    if args.check:
        status = 0
        for path, new in outputs.items():
            old = path.read_text() if path.exists() else ""
            if old != new:
                diff = difflib.unified_diff(
                    old.splitlines(), new.splitlines(), "committed", "derived", lineterm="", n=1
                )
                sys.stdout.write("\n".join(list(diff)[:40]) + "\n")
                print(
                    f"{path} differs from a fresh derivation (sympy {sp.__version__}); "
                    "run python scripts/derive_analytic.py",
                    file=sys.stderr,
                )
                status = 1
            else:
                print(f"{path} matches a fresh derivation")
        return status
    args.output.parent.mkdir(parents=True, exist_ok=True)
    init = args.output.parent / "__init__.py"
    if not init.exists():
        init.write_text('"""Code generated by scripts/derive_analytic.py."""\n')
    for path, new in outputs.items():
        path.write_text(new)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Property-based tests (hypothesis) that the rest of the suite does not already make.

Already elsewhere, not repeated here: M symmetric positive definite on 200 seeded states and
zero-torque energy conservation (``test_analytic``); the private impact map ``_impact`` as the
plastic projection (``test_hybrid``); ``correct_zmp`` reaching the bound with the minimum norm
against ``numpy.linalg.lstsq`` on the KKT system, and unchanged inside (``test_control``);
NaN / infinite / negative / non-numeric values of the float keys (``test_scenario``).

Added: M over hypothesis-drawn configurations and its translation invariance; the
work-energy balance in flight with joint torques; the public ``HybridSimulator.impact`` for
every mode number, checked against the edge velocities computed independently; bad values of
every type for every settable scenario key, drawn from the schema itself.
"""

import dataclasses
import math
import typing

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from tiltbot_mj import hybrid
from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.sim import scenario

AM = AnalyticModel()
SIM = hybrid.HybridSimulator(AM)

angle = st.floats(-3 * math.pi, 3 * math.pi, allow_nan=False)
position = st.floats(-5.0, 5.0, allow_nan=False)
speed = st.floats(-8.0, 8.0, allow_nan=False)
configurations = st.tuples(position, position, *[angle] * 6).map(np.array)
velocities = st.lists(speed, min_size=8, max_size=8).map(np.array)


# ----------------------------------------------------------------------------- analytic model


@settings(max_examples=200, deadline=None)
@given(q=configurations, shift=st.tuples(position, position))
def test_mass_matrix_spd_and_translation_invariant(q, shift):
    m = AM.mass_matrix(q)
    np.testing.assert_array_equal(m, m.T)
    assert np.linalg.eigvalsh(m).min() > 0
    # The kinetic energy cannot depend on where the robot is: M(q) is independent of (xi, eta).
    q2 = q.copy()
    q2[:2] += shift
    np.testing.assert_allclose(AM.mass_matrix(q2), m, rtol=0, atol=1e-12 * np.abs(m).max())


@settings(max_examples=25, deadline=None)
@given(
    q=configurations,
    qd=velocities,
    tau=st.lists(st.floats(-0.5, 0.5, allow_nan=False), min_size=5, max_size=5).map(np.array),
)
def test_work_energy_balance_in_flight(q, qd, tau):
    """Flight with constant joint torques over 50 ms: the change of U + V equals the work
    tau . (beta(T) - beta(0)) of the motors (integrated as an extra state, independent of the
    energies); with tau = 0 this is the conservation of energy."""

    def rhs(_, y):
        qdd = AM.dynamics(y[:8], y[8:16], tau)
        return np.concatenate([y[8:16], qdd, [tau @ y[11:16]]])

    sol = solve_ivp(
        rhs, (0.0, 0.05), np.concatenate([q, qd, [0.0]]), method="DOP853", rtol=1e-11, atol=1e-12
    )
    assert sol.success
    y0, y1 = sol.y[:, 0], sol.y[:, -1]

    def energy(y):
        return AM.kinetic_energy(y[:8], y[8:16]) + AM.potential_energy(y[:8])

    work = y1[16]
    np.testing.assert_allclose(work, tau @ (y1[3:8] - y0[3:8]), rtol=0, atol=1e-9)
    scale = 1.0 + AM.kinetic_energy(q, qd) + abs(work)
    assert energy(y1) - energy(y0) == pytest.approx(work, abs=1e-8 * scale)


# ----------------------------------------------------------------------------- impact map


def _held_edges(q, z):
    """Edge indices (0..3, EDGE_SITES order) whose velocity mode z sets to zero: both edges
    of the foot when flat, the world-left or world-right one when tilted (CONVENTIONS.md)."""
    foot = 0 if z <= 3 else 1
    i, j = 2 * foot, 2 * foot + 1
    if z in (2, 5):
        return [i, j]
    e = AM.edge_positions(q)
    left, right = (i, j) if e[i, 0] < e[j, 0] else (j, i)
    return [left] if z in (3, 6) else [right]


@settings(max_examples=150, deadline=None)
@given(q=configurations, qd=velocities, z=st.integers(1, 6))
def test_public_impact_removes_constraint_velocity_and_never_adds_energy(q, qd, z):
    qd_plus = SIM.impact(q, qd, z)
    jac = AM.edge_jacobians(q)
    scale = 1.0 + np.abs(qd).max()
    for k in _held_edges(q, z):
        np.testing.assert_allclose(jac[k] @ qd_plus, 0.0, atol=1e-9 * scale)
    t_minus, t_plus = AM.kinetic_energy(q, qd), AM.kinetic_energy(q, qd_plus)
    assert t_plus <= t_minus * (1 + 1e-12) + 1e-14
    # Plastic: a second impact onto the same constraints changes nothing.
    np.testing.assert_allclose(SIM.impact(q, qd_plus, z), qd_plus, atol=1e-9 * scale)
    # Energy lost = kinetic energy of the velocity jump (M-orthogonal projection).
    dq = qd - qd_plus
    lost = 0.5 * dq @ AM.mass_matrix(q) @ dq
    assert t_minus - t_plus == pytest.approx(lost, abs=1e-9 * (1 + t_minus))
    # Flight (z = 0) is no impact at all.
    np.testing.assert_array_equal(SIM.impact(q, qd, 0), qd)


# ----------------------------------------------------------------------------- config parser


def _schema(cls=scenario.Scenario, prefix=""):
    """``{dotted key: (field, type)}`` of every settable scalar/array key."""
    out = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal"):
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(_schema(tp, prefix + f.name + "."))
        else:
            out[prefix + f.name] = (f, tp)
    return out


def _bad_values(field, tp) -> list[str]:
    """``--set`` texts that the schema of ``field`` must reject, chosen from its type and
    metadata alone (so a new key gets its own bad values)."""
    args = typing.get_args(tp)
    base = [a for a in args if a is not type(None)] if args else [tp]
    meta = field.metadata
    if list in base and meta.get("shape"):
        bad = ['"text"', "true", "[[1], [2, 3]]"]
        for shape in meta["shape"]:
            dims = [2 if d is None else d for d in shape]
            nan = "nan"
            for d in reversed(dims):
                nan = "[" + ", ".join([nan] * d) + "]"
            bad.append(nan)  # right shape, not finite
        if not any(len(s) == 1 for s in meta["shape"]):
            bad.append("[1, 2, 3]")
        return bad
    if bool in base:
        return ["1", '"yes"', "[true]"]
    if float in base:
        bad = ['"text"', "true", "nan", "-inf", "[1, 2]"]
        if meta.get("positive"):
            bad += ["0", "-1.5"]
        if meta.get("nonneg"):
            bad += ["-1e-6"]
        return bad
    if int in base:
        return ["1.5", '"a"', "true"]
    if str in base:
        return ['"nosuch-choice"', "1"] if meta.get("choices") else ["1", "[1]", "true"]
    return []


SCHEMA = _schema()
CASES = [(k, v) for k, (f, tp) in SCHEMA.items() for v in _bad_values(f, tp)]


def test_every_key_has_bad_values():
    """The generator covers the schema (a key of a new kind would be skipped silently)."""
    assert {k for k, _ in CASES} == set(SCHEMA)


@settings(max_examples=200, deadline=None)
@given(case=st.sampled_from(CASES))
def test_random_bad_value_for_random_key_is_rejected_naming_it(case):
    key, value = case
    with pytest.raises(ValueError) as exc:
        scenario.load("stand", [f"{key}={value}"])
    msg = str(exc.value)
    assert key in msg and "\n" not in msg, (key, value, msg)


@settings(max_examples=60, deadline=None)
@given(
    key=st.sampled_from(sorted(SCHEMA)),
    junk=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8),
)
def test_unknown_keys_rejected_with_the_known_ones(key, junk):
    """A misspelt last component of any key (or a key inside a non-section) is refused."""
    parts = key.split(".")
    bad = ".".join(parts[:-1] + [parts[-1] + "_" + junk])
    with pytest.raises(ValueError, match="unknown --set key") as exc:
        scenario.load("stand", [f"{bad}=1"])
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="not a section"):
        scenario.load("stand", [f"{key}.{junk}=1"])

"""The tilt recovery (tiltbot_mj.control.controller, "Tilt recovery") in closed loop.

A robot standing still on the reference foot starts tilted on one of its edges. With the
recovery the foot's tilt obeys ``phi'' = -K_P,r (phi - phi_t) - K_D,r phi'`` until it lands
flat, so it follows the closed form of that critically damped equation; without it the foot
comes down later, by gravity alone. The recovery is part of the correction and acts only in
its legs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltbot_mj.control import controller as C
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario as S

POSE = [0.25, -0.4, 0.45, -0.4, 0.2]
OVERSHOOT = 0.02  # rad, the recovery's aim past flat (restated from its docstring)


def tilted_start(alpha0, recovery_legs=None, correction=True, legs=(2.0,), **control):
    """Standing still on the reference foot, tilted by ``alpha0`` on the edge that touches
    (alpha0 > 0: the left edge, z = 3), the filter never switched off by the control error."""
    poses = [POSE] * (len(legs) + 1)
    return S.from_dict(
        dict(
            name="tilted",
            sim=dict(duration=1.2),
            initial=dict(q0=[0.0, 0.0, alpha0, *POSE], place="lowest_edge"),
            control=dict(
                correction=correction, recovery_legs=recovery_legs, error_threshold=1e6, **control
            ),
            trajectory=dict(poses=poses, durations=list(legs)),
        )
    )


def closed_form(t, phi0, phi_t, kp, kd):
    """phi(t) of phi'' = -kp (phi - phi_t) - kd phi' from rest, critically damped (kd^2 = 4 kp)."""
    w = math.sqrt(kp)
    assert kd == pytest.approx(2 * w)
    return phi_t + (phi0 - phi_t) * (1 + w * t) * np.exp(-w * t)


def landing(log):
    """Time of the first flat mode (z = 2)."""
    return float(log.t[np.flatnonzero(np.asarray(log.z) == 2)[0]])


GAINS = dict(recovery_kp=100.0, recovery_kd=20.0)  # slower than the default: never scaled back


@pytest.mark.parametrize("alpha0", [0.15, -0.25])
@pytest.mark.parametrize("engine", ["hybrid", "mujoco"])
def test_recovered_tilt_follows_the_closed_form_and_lands(model, engine, alpha0):
    log = rollout.run(model, tilted_start(alpha0, recovery_legs=[0], **GAINS), engine=engine)
    free = rollout.run(model, tilted_start(alpha0), engine=engine)
    phi_t = -OVERSHOOT if alpha0 > 0 else OVERSHOOT  # past flat, towards the lifted edge
    tt = np.linspace(0.0, 2.0, 200001)
    phi = closed_form(tt, alpha0, phi_t, GAINS["recovery_kp"], GAINS["recovery_kd"])
    t_land = tt[np.flatnonzero(np.sign(phi) != np.sign(alpha0))[0]]
    assert not log.fell and np.asarray(log.z)[-1] == 2
    tilted = (log.t < landing(log)) & (np.asarray(log.z) == (3 if alpha0 > 0 else 1))
    assert tilted[1:].any()
    err = np.abs(log.q[tilted, 2] - np.interp(log.t[tilted], tt, phi))
    # rigid contact: within 0.5 %, the controller holding its torques for 1 ms; MuJoCo's soft
    # contact turns the foot about a point 0.1-1 mm inside the floor (within 5 %)
    assert err.max() < (5e-3 if engine == "hybrid" else 5e-2) * abs(alpha0 - phi_t)
    assert abs(landing(log) - t_land) < (0.003 if engine == "hybrid" else 0.015)
    # gravity alone brings the foot down much later
    assert landing(free) > landing(log) + 0.1


@pytest.mark.parametrize("engine", ["hybrid", "mujoco"])
def test_default_recovery_is_scaled_back_and_keeps_the_edge_down(model, engine):
    """At the default gains a 0.3 rad tilt asks for more than the edge's load allows: the
    foot comes down later than the closed form says, but on its edge all the way (no flight,
    no other edge), and still well before gravity alone brings it down."""
    log = rollout.run(model, tilted_start(-0.3, recovery_legs=[0]), engine=engine)
    free = rollout.run(model, tilted_start(-0.3), engine=engine)
    tt = np.linspace(0.0, 2.0, 200001)
    phi = closed_form(tt, -0.3, OVERSHOOT, C.RECOVERY_KP, C.RECOVERY_KD)
    z = np.asarray(log.z)
    t_land = landing(log)
    assert set(z[(log.t > 0.0) & (log.t < t_land)]) == {1}
    assert tt[np.flatnonzero(phi > 0)[0]] + 0.05 < t_land < landing(free) - 0.2
    assert not log.fell and z[-1] == 2


def test_recovery_is_part_of_the_correction_and_keeps_to_its_legs(model):
    base = rollout.run(model, tilted_start(0.15, correction=False), engine="hybrid")
    off = rollout.run(
        model, tilted_start(0.15, recovery_legs=[0], correction=False), engine="hybrid"
    )
    assert np.array_equal(base.q, off.q)  # without the correction the legs change nothing

    legs = (0.2, 1.0)  # the recovery only in leg 1, from t = 0.2 s
    late = rollout.run(model, tilted_start(0.15, recovery_legs=[1], legs=legs), engine="hybrid")
    free = rollout.run(model, tilted_start(0.15, legs=legs), engine="hybrid")
    before = late.t < 0.2
    np.testing.assert_array_equal(late.q[before], free.q[before])
    assert landing(free) > landing(late) + 0.3 > 0.5  # it acts from leg 1 on


def test_recovery_settings_are_checked(model):
    traj = tilted_start(0.1).trajectory_obj()
    with pytest.raises(ValueError, match="recovery_legs must be non-negative integers"):
        C.Controller(model, traj, recovery_legs=[0.5])
    with pytest.raises(ValueError, match="recovery_kp must be positive"):
        C.Controller(model, traj, recovery_legs=[0], recovery_kp=0.0)
    with pytest.raises(TypeError, match="recovery_legs needs a key-pose trajectory"):
        C.Controller(model, S.load("stand").trajectory_obj(), recovery_legs=[0])

"""The tilt recovery of :class:`tiltbot_mj.control.Controller`, this package's extension of the
paper's correction (its ZMP filter prevents a tilt; this undoes one).

Where the plan has the stance foot flat but it has tilted anyway (a landing on one edge, a push), the ZMP
sits on the touching edge and the filter, which acts in z = 2 and 5, has nothing to hold. In
the legs listed in ``recovery_legs``, in a single-support tilted mode (z = 1, 3, 4, 6), the
controller then asks the foot's tilt ``phi`` (the world angle of the line from its left to its
right edge, 0 flat) for ``phi'' = -K_P,r (phi - phi_t) - K_D,r phi'``, ``phi_t`` the flat pose
passed by 0.02 rad towards the lifted edge, so that the foot lands flat at a small rate. Under
the edge constraints ``phi''`` is affine in the joint accelerations, ``phi'' = th_0 + th_i .
beta_dd`` (the k = 2 solve of :mod:`tiltbot_mj.control.controller`); the commanded
accelerations are the ones closest to the nominal that satisfy it,
``v = v_n + th_i (phi''_d - th_0 - th_i . v_n) / (th_i . th_i)``: the pseudoinverse of one row,
as in the filter's (10). A correction that would take more than half
of the edge's vertical force (as the nominal gives it) away is scaled back to that, so that the
foot stays on its edge; nominal accelerations that unload the edge (a take-off) pass unchanged.
It acts only with ``correction`` on and ``||e||`` under the threshold.

Gains, limits and their choice: docs/control.md ("Tilt recovery"). The law is compiled in
:mod:`tiltbot_mj.control._recovery_kernels` (called by the controller's per-step kernel);
tests/control/test_recovery.py checks it in closed loop against the closed form of the
equation above, in both engines.

Ground, frames: the ground is z = 0; all points are world (x, z); angles are CCW in the x-z
plane (about world -y, the axis of every hinge).
"""

from __future__ import annotations

import math

# Gains of the tilt recovery on the foot's tilt phi (module docstring): critically damped with
# a time constant of 1 / 40 s. Over the stepover's robustness family (480 MuJoCo variants,
# docs/motions.md) the corrected stepover failed in 1 variant with these, in 4 at 1 / 20 s and
# in 18-20 at 1 / 7 to 1 / 14 s.
RECOVERY_KP = 1600.0  # 1/s^2
RECOVERY_KD = 80.0  # 1/s


def recovery_gain(name: str, value) -> float:
    """``value`` as a positive finite gain; one-line TypeError / ValueError naming ``name``."""
    try:
        g = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number") from None
    if not (math.isfinite(g) and g > 0):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return g


__all__ = ["RECOVERY_KP", "RECOVERY_KD", "recovery_gain"]

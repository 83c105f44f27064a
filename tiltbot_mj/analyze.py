"""Periodic-orbit analysis of a gait: Poincare return map, fixed point, Floquet multipliers.

``tiltbot analyze walk [--json] [--eps E] [--cycles N]``

The closed loop (MuJoCo, computed torque and ZMP filter following a periodic key-pose
trajectory of period ``T``) is a time-periodic system, so its Poincare map is taken at a fixed
trajectory phase: the section is ``t = t_start + k T`` (the start of a cycle), where the
reference foot stands flat after its touchdown one cycle (two steps) earlier and the other foot
is lifted behind it. The return map ``P`` takes the state there to the state one period later.

Reduced coordinates (10,): ``x = (beta1..beta5, beta1'..beta5')``. Left out: ``xi`` (the
translation along the ground is neutral: the dynamics do not depend on it), and ``eta``,
``alpha`` with their rates and ``xi'``, which the stance foot's flat contact fixes at the
section (sole on the ground, no slip: ``eta = alpha = 0`` and ``xi' = eta' = alpha' = 0`` up to
MuJoCo's soft-contact penetration). Assumption: at the section the reference foot is in flat
contact (z = 2); :func:`return_map` checks this and raises otherwise. A state ``x`` is lifted
to the full ``(q, qd)`` with ``xi``, ``eta``, ``alpha`` of the fixed point's contact and zero
base velocities.

Floquet multipliers: the eigenvalues of the Jacobian ``dP/dx`` at the fixed point, by central
finite differences (:func:`fd_jacobian`). The fixed point is found by simulating ``cycles``
periods from the scenario's start and then refined by Newton steps on ``P(x) - x`` (kept only
if they shrink the residual). The gait is stable when all ``|lambda| < 1``.
"""

from __future__ import annotations

import json
import math
import typing

import mujoco
import numpy as np

HELP = "Poincare map of a periodic gait: fixed point and Floquet multipliers"


def fd_jacobian(f: typing.Callable[[np.ndarray], np.ndarray], x, eps: float = 1e-5
                ) -> np.ndarray:
    """Jacobian ``(m, n)`` of ``f: (n,) -> (m,)`` at ``x`` (n,) by central differences
    ``(f(x + eps e_i) - f(x - eps e_i)) / (2 eps)``; exact for affine ``f``, error O(eps^2)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError(f"x must be a finite 1-d array, got shape {x.shape}; pass the state")
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise ValueError(f"eps must be a positive finite number, got {eps!r}")
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((np.asarray(f(x + e), float) - np.asarray(f(x - e), float)) / (2 * eps))
    return np.stack(cols, axis=1)


def floquet_multipliers(J: np.ndarray) -> np.ndarray:
    """Eigenvalues (n,) complex of the return map's Jacobian ``J`` (n, n), by decreasing
    modulus."""
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != J.shape[1] or not np.all(np.isfinite(J)):
        raise ValueError(f"J must be a finite square matrix, got shape {J.shape}")
    lam = np.linalg.eigvals(J)
    return lam[np.argsort(-np.abs(lam), kind="stable")]


class ReturnMap:
    """The Poincare map of a periodic key-pose scenario in MuJoCo (module docstring).

    Args:
      model: a compiled tiltbot model.
      scenario: a scenario whose trajectory is periodic (``trajectory.loop_from`` set).

    Attributes:
      period: T, s; t0: the section phase ``t_start + loop start``, s; dt: control step, s.
    """

    def __init__(self, model: mujoco.MjModel, scenario):
        from tiltbot_mj import rollout
        self.scenario = scenario
        self.m, self.dt, self.nstep = rollout.prepare_model(model, scenario)
        traj = scenario.trajectory_obj()
        period = traj.period() if hasattr(traj, "period") else math.inf
        if not math.isfinite(period):
            raise ValueError("the scenario's trajectory is not periodic; set "
                             "trajectory.loop_from for a gait")
        self.period = float(period)
        self.t0 = float(traj._times[traj.loop_from]) if hasattr(traj, "_times") else 0.0
        self.steps_per_period = int(round(self.period / self.dt))
        self.base = None  # (xi, eta, alpha) used to lift reduced states

    def simulate(self, q, qd, t_begin: float, n_steps: int):
        """Deterministic closed loop from ``(q, qd)`` (each (8,)) at time ``t_begin`` for
        ``n_steps`` control steps (the loop of :mod:`tiltbot_mj.rollout`, without logging).
        Returns ``(q, qd, z, fell)``: the state (8,), (8,) and mode at ``t_begin + n dt``."""
        from tiltbot_mj import rollout
        from tiltbot_mj.contact import ContactClassifier
        m = self.m
        d = mujoco.MjData(m)
        d.qpos[:] = q
        d.qvel[:] = qd
        ctrl = rollout.make_controller(m, self.scenario)
        cls = ContactClassifier(m)
        d.time = t_begin
        mujoco.mj_forward(m, d)
        z_prev = cls.classify(d).z
        z_end = z_prev
        for k in range(n_steps):
            t = t_begin + k * self.dt
            d.time = t
            mujoco.mj_step1(m, d)
            d.ctrl[:] = ctrl.step(t, d, z_prev)
            mujoco.mj_step2(m, d)          # contact data of t stay in d (as in rollout)
            mujoco.mj_rnePostConstraint(m, d)
            cs = cls.classify(d)
            if cs.ground_contact:
                return d.qpos.copy(), d.qvel.copy(), cs.z, True
            z_prev = cs.z
            for _ in range(self.nstep - 1):
                mujoco.mj_step(m, d)
        d.time = t_begin + n_steps * self.dt
        mujoco.mj_forward(m, d)
        z_end = cls.classify(d).z
        return d.qpos.copy(), d.qvel.copy(), z_end, False

    def lift(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Full ``(q, qd)`` (8,), (8,) of a reduced state ``x`` (10,) (module docstring)."""
        x = np.asarray(x, float)
        if x.shape != (10,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x must be 10 finite numbers (beta, beta'), got {x.shape}")
        q = np.concatenate([self.base, x[:5]])
        qd = np.concatenate([np.zeros(3), x[5:]])
        return q, qd

    def __call__(self, x) -> np.ndarray:
        """``P(x)`` (10,): the reduced state one period after the section state ``x``."""
        q, qd = self.lift(x)
        q1, qd1, z, fell = self.simulate(q, qd, self.t0, self.steps_per_period)
        if fell:
            raise ValueError("the robot fell within one period of the return map; the gait "
                             "is not periodic here (try a smaller --eps)")
        if z != 2:
            raise ValueError(f"at the section the reference foot is not flat (z = {z}); the "
                             "reduced coordinates assume z = 2")
        return np.concatenate([q1[3:], qd1[3:]])


def find_fixed_point(rm: ReturnMap, cycles: int = 6, seed: int = 0):
    """Simulate ``cycles`` periods from the scenario's initial state; returns ``(x, q, qd,
    history)``: the reduced state (10,) and the full state at the last section, and the
    reduced states (cycles + 1, 10) at every section."""
    from tiltbot_mj import rollout
    q0, qd0 = rollout.initial_state(rm.m, rm.scenario, seed)
    if rm.scenario.initial.place == "ref_flat" and rm.scenario.initial.clearance == 0.0:
        q0[1] -= rollout.STAND_SINK
    q, qd, z, fell = rm.simulate(q0, qd0, 0.0, int(round(rm.t0 / rm.dt)))
    hist = [np.concatenate([q[3:], qd[3:]])]
    for _ in range(cycles):
        q, qd, z, fell = rm.simulate(q, qd, rm.t0, rm.steps_per_period)
        if fell:
            raise ValueError("the gait fell before it converged; it has no stable periodic "
                             "orbit with these settings")
        hist.append(np.concatenate([q[3:], qd[3:]]))
    return hist[-1], q, qd, np.array(hist)


def analyze(model, scenario, eps: float = 1e-5, cycles: int = 6, newton: int = 2) -> dict:
    """Fixed point and Floquet multipliers of the scenario's gait (module docstring).

    Returns a dict: ``fixed_point`` (10,) list, ``coordinates`` (their names),
    ``floquet_multipliers`` [[re, im], ...], ``moduli``, ``stable`` (all |lambda| < 1),
    ``residual`` (``|P(x*) - x*|``), ``period``, ``section_time``, ``eps``, ``cycles``.
    """
    rm = ReturnMap(model, scenario)
    x, q, qd, hist = find_fixed_point(rm, cycles)
    # the contact's base coordinates (xi, eta, alpha) at the section, kept fixed
    rm.base = q[:3].copy()
    rm.base[0] = 0.0  # xi is neutral
    res = np.linalg.norm(rm(x) - x)
    J = fd_jacobian(rm, x, eps)
    for _ in range(newton):
        try:
            x_new = x - np.linalg.solve(J - np.eye(10), rm(x) - x)
            r_new = np.linalg.norm(rm(x_new) - x_new)
        except (np.linalg.LinAlgError, ValueError):
            break
        if not r_new < res:
            break
        x, res = x_new, r_new
        J = fd_jacobian(rm, x, eps)
    lam = floquet_multipliers(J)
    names = [f"beta{i}" for i in range(1, 6)] + [f"beta{i}_dot" for i in range(1, 6)]
    return {
        "scenario": scenario.name,
        "coordinates": names,
        "fixed_point": [float(v) for v in x],
        "floquet_multipliers": [[float(v.real), float(v.imag)] for v in lam],
        "moduli": [float(abs(v)) for v in lam],
        "stable": bool(np.all(np.abs(lam) < 1.0)),
        "residual": float(res),
        "period": rm.period,
        "section_time": rm.t0,
        "eps": eps,
        "cycles": cycles,
        "convergence": [float(np.linalg.norm(h1 - h0)) for h0, h1 in zip(hist[:-1], hist[1:])],
    }


# ----------------------------------------------------------------------------- command line

def add_arguments(p) -> None:
    from tiltbot_mj.cli import _int, _positive_float
    p.add_argument("scenario", metavar="SCENARIO", help="a periodic gait scenario, e.g. walk")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--eps", type=_positive_float("--eps"), default=1e-5, metavar="E",
                   help="finite-difference step in the reduced coordinates (default 1e-5)")
    p.add_argument("--cycles", type=_int("--cycles"), default=6, metavar="N",
                   help="periods simulated towards the fixed point before refining (default 6)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario key (as for `tiltbot run`)")


def main(args) -> int:
    from tiltbot_mj import cli
    from tiltbot_mj import scenario as scn
    from tiltbot_mj.model import load_model
    try:
        sc = scn.load(args.scenario, list(args.set or []))
        model = load_model(sc.sim.model)
        out = analyze(model, sc, eps=args.eps, cycles=args.cycles)
    except ValueError as exc:
        raise cli.BadInput(str(exc)) from None
    if args.json:
        print(json.dumps(out))
        return cli.EXIT_OK
    print(f"{sc.name}: period {out['period']:.3f} s, section at t = t_start + k T "
          f"({out['section_time']:.3f} s), residual |P(x*) - x*| = {out['residual']:.2e}")
    print("fixed point (" + ", ".join(out["coordinates"]) + "):")
    print("  " + " ".join(f"{v:+.4f}" for v in out["fixed_point"]))
    print("Floquet multipliers (|lambda|):")
    for (re, im), mod in zip(out["floquet_multipliers"], out["moduli"]):
        print(f"  {re:+.3e} {im:+.3e}j   |{mod:.3e}|")
    print("stable" if out["stable"] else "not stable (some |lambda| >= 1)")
    return cli.EXIT_OK


def _register() -> None:
    """Register ``analyze`` with the ``tiltbot`` command line (``cli.PLUGINS`` imports us)."""
    from tiltbot_mj import cli
    cli.command("analyze", help=HELP, arguments=add_arguments)(main)


_register()

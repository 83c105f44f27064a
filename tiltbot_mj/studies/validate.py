"""Cross-validation of the hybrid simulator against MuJoCo (``tiltbot validate [--json]``).

Each validation case is one initial state ``(q0, qd0)`` and one torque law
``torque(t, q, qd, z) -> (5,)`` (a fresh instance per engine), run

- in MuJoCo by the rollout's closed loop (:func:`tiltbot_mj.sim.rollout.closed_loop`: row k
  is the state at t_k with the forces under tau_k, the mode z_k and the measured ZMP of the
  stance foot; a plain torque law gets ``(t_k, q_k, qd_k, z_(k-1))``);
- in :func:`tiltbot_mj.hybrid.simulate` on the analytic model (or, while it is missing, on
  :class:`tiltbot_mj.mjdynamics.MujocoDynamics`, reported as ``"dynamics"``).

Compared per case: the mode sequences, the transition times (largest gap between matched
transitions), RMS differences of q, of alpha and of the ZMP (where both define it), and the
final energies.

Comparison rule: MuJoCo's modes shorter than ``FLICKER_S`` (3 ms) are contact flicker, and its
double support shorter than ``DOUBLE_SUPPORT_S`` (20 ms) at a touchdown is the paper's instant
exchange of stance feet; the same rules filter the hybrid's exact mode sequence (it has double
support too, z = -1). One exception (``against`` of :func:`segments` and
:func:`hybrid_segments`): a run shorter than ``FLICKER_S`` that the other run shows too (the
same mode starting within ``TRANSITION_TOL_S``) is the same event and is kept: a foot that slaps
flat and tilts back at once is a zero-length touch in the rigid model, which MuJoCo's soft
contact stretches over about one contact time constant. Double support keeps its own rule.

Cases: the scenario files ``flight``, ``drop_flat``, ``drop_edge``, ``tilt_push`` and the
soft-gain drop ``drop_edge_soft`` (``SOFT_CASE``, its PD law :func:`joint_pd`) (``CASE_NAMES``),
and the motions ``stepover`` and ``walk`` (``MOTION_CASES``, as the scenario files have them)
with their ``control.Controller`` (one per engine; it reads only the state and z); any other
scenario by name or file, as its file has it. ``CASE_DURATIONS``: run times that differ from
the scenario file's (and why).

Compared window: each case is compared up to MuJoCo's *reproducibility horizon*
(:func:`horizon`): the first time at which MuJoCo rerun with its contact time constant halved
or doubled, or its timestep halved, disagrees with itself by the agreement tolerances. Past it
the soft contact's parameters decide the motion, not the rigid-body physics both engines share:
the basic cases reproduce over their whole run (the soft-gain drop up to its second landing,
0.253 s), the motions up to a contact event (docs/validation.md). ``use_horizon=False``
(``--whole-run``) compares the whole run. The controller runs every :func:`control_step` in
both engines (every 2 ms at a 2 ms step).

Transition times: the hybrid's are exact event times; MuJoCo's row times, a touchdown located
between rows by the landing edge's height (:func:`segments`).
Command line: ``tiltbot validate`` (:mod:`tiltbot_mj.studies.validate_cli`; ``--shadow``:
:mod:`tiltbot_mj.studies.shadow`). Bad input is one line on stderr and exit status 2.
"""

from __future__ import annotations

import dataclasses
import math
import time
import types
import typing

import mujoco
import numpy as np

from tiltbot_mj import hybrid
from tiltbot_mj.contact.modes import DOUBLE_SUPPORT
from tiltbot_mj.model.mjcf import contact_settings, set_contact

FLICKER_S = 0.003  # MuJoCo modes shorter than this are contact flicker
DOUBLE_SUPPORT_S = 0.020  # MuJoCo double support shorter than this is an exchange of stance


# ============================================================================ cases

CASE_NAMES = ("flight", "drop_flat", "drop_edge", "drop_edge_soft", "tilt_push")
MOTION_CASES = ("stepover", "walk")  # the paper's motions (scenario files tuned elsewhere)
ALL_CASES = CASE_NAMES + MOTION_CASES
# Compared durations (s) of cases run shorter than their scenario file, and why: in tilt_push
# the foot rolls back onto its sole (~0.69 s) and rocks onto its other edge, where the rigid
# plastic impact leaves a faster rocking than MuJoCo's soft contact (alpha rate -3.0 against
# -2.2 rad/s; alpha 0.05 rad apart within 70 ms, modes and transition times still agreeing).
# Up to 0.69 s the case tests what it is for: the tilt onset as the ZMP leaves the sole.
CASE_DURATIONS = {"tilt_push": 0.69}

# Tolerances of the agreement (issue 5), also used for MuJoCo against itself.
ALPHA_TOL = 0.01  # rad, |alpha_mujoco - alpha_other|
TRANSITION_TOL_S = 0.005  # s, matched transition times
# the rows of both engines kept by ``validate(..., traces=True)`` and written to traces.npz
TRACE_FIELDS = ("t", "q", "z", "zmp")
DEFAULT_OUT = "runs/validate"

# MuJoCo's own reproducibility (the *horizon*, module docstring): MuJoCo run again with these
# changes, judged by the same tolerances (ALPHA_TOL, TRANSITION_TOL_S). Beyond the first
# disagreement the motion depends on the contact model's parameters (grazing touches, a ZMP
# lingering on an edge, near-flat landings; ``python research/stepover_divergence.py``).
HORIZON_VARIANTS = (("timeconst", 0.5), ("timeconst", 2.0), ("timestep", 0.5))


@dataclasses.dataclass
class Case:
    """A validation case: initial state (8,) + (8,), duration (s), torque-law factory.

    ``make_torque()`` returns a fresh law per run: a controller with ``step(t, data, z)`` and
    ``last`` (``control.Controller``; MuJoCo runs it as a rollout does), or a plain
    ``torque(t, q, qd, z) -> (5,)``."""

    name: str
    description: str
    q0: np.ndarray
    qd0: np.ndarray
    duration: float
    make_torque: typing.Callable[[], typing.Callable]


# drop_edge_soft: the drop of scenario drop_edge with straight legs under a joint PD law of soft
# gains (kp N m/rad, kd N m s/rad, about the initial joint angles) instead of the computed-torque
# controller: the legs flex at the impacts, and the foot slaps flat twice and tilts back at once
# before it settles flat and rocks onto its other edge.
SOFT_CASE = ("drop_edge", ["initial.q0=[0, 0, 0.15, 0, 0, 0, 0, 0]"])
SOFT_GAINS = (30.0, 0.1)


def joint_pd(beta_ref, kp: float, kd: float):
    """The torque law ``tau = kp (beta_ref - beta) - kd beta_dot`` (5,), N m, of joint
    angles ``beta = q[3:]`` (rad) about ``beta_ref`` (5,), as ``torque(t, q, qd, z)``."""
    beta_ref = np.array(beta_ref, float)

    def torque(t, q, qd, z):
        return kp * (beta_ref - q[3:]) - kd * qd[3:]

    return torque


def load_case(model: mujoco.MjModel, name, duration: float | None = None) -> Case:
    """The case of scenario ``name`` (``scenarios/NAME.toml``, or a ``scenario.Scenario``):
    its resolved initial state (placement applied, seed 0) and a fresh ``control.Controller``
    per call of ``make_torque`` (the same law drives both engines); ``"drop_edge_soft"``: the
    scenario ``SOFT_CASE`` with the law :func:`joint_pd` of ``SOFT_GAINS``."""
    from tiltbot_mj.control.controller import Controller
    from tiltbot_mj.sim import rollout, scenario

    if name == "drop_edge_soft":
        sc = scenario.load(*SOFT_CASE)
        q0, qd0 = rollout.initial_state(model, sc, seed=0)
        beta = q0[3:].copy()
        dur = float(sc.sim.duration if duration is None else duration)
        return Case(
            name,
            "drop_edge with straight legs under soft joint PD gains (kp 30 N m/rad, kd 0.1)",
            q0,
            qd0,
            dur,
            lambda: joint_pd(beta, *SOFT_GAINS),
        )
    sc = scenario.load(name) if isinstance(name, str) else name
    q0, qd0 = rollout.initial_state(model, sc, seed=0)
    traj = sc.trajectory_obj()
    kw = sc.controller_kwargs()
    return Case(
        name if isinstance(name, str) else sc.name,
        sc.description,
        q0,
        qd0,
        float(sc.sim.duration if duration is None else duration),
        lambda: Controller(model, traj, **kw),
    )


# ============================================================================ MuJoCo side


class _TorqueLaw:
    """A plain torque law ``torque(t, q, qd, z)`` in the controller interface of
    :func:`tiltbot_mj.sim.rollout.closed_loop` (``step(t, data, z)``, ``last``); ``z`` is
    passed as -1 in double support."""

    _NO_INFO = types.SimpleNamespace(
        filter_active=False, bounds=(math.nan, math.nan), saturated=False
    )

    def __init__(self, torque):
        self.torque = torque
        self.last = self._NO_INFO

    def step(self, t, data, z):
        return self.torque(
            t, data.qpos.copy(), data.qvel.copy(), DOUBLE_SUPPORT if z is None else z
        )


def run_mujoco(
    model: mujoco.MjModel, case: Case, control_dt: float = 0.001, *, restart=None
) -> dict:
    """Run ``case`` in MuJoCo (:func:`tiltbot_mj.sim.rollout.closed_loop`, its measured ZMP);
    rows every ``control_dt`` (a multiple of the timestep). ``restart = (q, qd, t0, duration,
    torque)`` runs from that state and clock time for that long with that torque law instead
    of the case's start (a shadowing restart, :mod:`tiltbot_mj.studies.shadow_self`).

    Returns dict of arrays: t (N,), q, qd (N, 8), tau (N, 5), z (N,) (-1: double support),
    zmp (N,) (NaN without a stance foot), energy (N,), edge_z (N, 4) (world z of the sole
    edges ``hybrid.EDGE_NAMES`` at q_k, m: where :func:`segments` locates touchdowns), and
    ``fell``. A divergence ends the rows before it.
    """
    from tiltbot_mj.sim import rollout

    m = model
    d = mujoco.MjData(m)
    nstep = int(round(control_dt / m.opt.timestep))
    if nstep < 1 or abs(nstep * m.opt.timestep - control_dt) > 1e-9:  # rows on the clock
        raise ValueError(f"control step {control_dt:g} s is no multiple of {m.opt.timestep:g} s")
    q0, qd0, t0, duration, torque = restart or (case.q0, case.qd0, 0.0, case.duration, None)
    d.qpos[:], d.qvel[:] = q0, qd0
    torque = case.make_torque() if torque is None else torque
    ctrl = torque if hasattr(torque, "step") else _TorqueLaw(torque)
    n = int(round(duration / control_dt)) + 1
    edge_sites = [m.site(e).id for e in hybrid.EDGE_NAMES]
    M = np.zeros((8, 8))

    def energy(d):
        mujoco.mj_fullM(m, d, M)
        return 0.5 * d.qvel @ M @ d.qvel + float(
            np.sum(m.body_mass * d.xipos[:, 2]) * -m.opt.gravity[2]
        )

    run = rollout.closed_loop(
        m,
        d,
        ctrl,
        t0 + np.arange(n) * control_dt,
        nstep=nstep,
        probes={"energy": ((), energy), "edge_z": ((4,), lambda d: d.site_xpos[edge_sites, 2])},
    )
    log = run.log
    return dict(
        t=log.t,
        q=log.q,
        qd=log.qd,
        tau=log.tau,
        z=log.z.astype(int),
        zmp=log.zmp,
        **run.probes,
        fell=log.fell,
    )


# ============================================================================ comparison


def segments(
    t,
    z,
    *,
    flicker=FLICKER_S,
    double_support=DOUBLE_SUPPORT_S,
    edge_z=None,
    against=None,
    tol=TRANSITION_TOL_S,
):
    """Mode sequence ``[(t_start, z), ...]`` of a sampled run with short runs removed.

    A run of one mode shorter than ``flicker`` s, or of double support (z = -1) shorter than
    ``double_support`` s, is merged into the mode that follows it (which thus starts at the
    short run's start: the time the contact situation began to change).

    ``edge_z`` (N, 4), optional: the sole edges' heights on the same rows (``run_mujoco``).
    A mode that starts at row k is otherwise known only to lie in (t_(k-1), t_k], and ``t_k``
    is up to one row late; when an edge goes from above the ground at row k-1 to on or below
    it at row k, the mode change is that edge's touchdown and its start is the time the edge
    crosses height 0, linear between the two rows (the earliest such edge). Touchdowns are
    thus located as the hybrid simulator locates them (an edge reaching the ground); other
    changes (a tilt, a lift-off) keep the row time.

    ``against`` (optional): the other run's filtered sequence in a comparison; a run shorter
    than ``flicker`` (not double support) of a mode that ``against`` has starting within
    ``tol`` s of it is kept (module docstring).
    """
    t, z = np.asarray(t, float), np.asarray(z, int)
    if len(t) == 0:
        return []
    dt = t[1] - t[0] if len(t) > 1 else 0.0
    change = np.flatnonzero(np.diff(z) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(z)]])
    ez = None if edge_z is None else np.asarray(edge_z, float)
    runs = [
        (_touchdown_time(t, ez, s), int(z[s]), float((e - s) * dt)) for s, e in zip(starts, ends)
    ]
    return _filter_runs(runs, flicker, double_support, _shown(runs, against, flicker, tol))


def _touchdown_time(t, edge_z, k) -> float:
    """Start time of a mode that begins at row ``k``: the earliest crossing of height 0 by an
    edge that is above the ground at row k-1 and on or below it at row k (``segments``), else
    ``t[k]``."""
    if edge_z is None or k == 0:
        return float(t[k])
    a, b = edge_z[k - 1], edge_z[k]
    down = (a > 0.0) & (b <= 0.0)
    if not down.any():
        return float(t[k])
    frac = np.min(a[down] / (a[down] - b[down]))
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def _shown(runs, against, flicker, tol) -> frozenset:
    """Indices of the runs ``(t_start, z, duration)`` shorter than ``flicker`` (not double
    support) whose mode ``against`` (a filtered sequence ``[(t_start, z), ...]``) has starting
    within ``tol`` s of them."""
    if not against:
        return frozenset()
    return frozenset(
        i
        for i, (ts, zz, dur) in enumerate(runs)
        if dur < flicker
        and zz != DOUBLE_SUPPORT
        and any(zm == zz and abs(tm - ts) <= tol for tm, zm in against)
    )


def _filter_runs(runs, flicker, double_support, keep=frozenset()):
    """``[(t_start, z), ...]`` from runs ``(t_start, z, duration)``: runs shorter than
    ``flicker`` (double support: ``double_support``) merge into the mode that follows, except
    the runs whose indices are in ``keep``."""
    out = []
    pending = None
    for i, (ts, zz, dur) in enumerate(runs):
        last = i == len(runs) - 1
        short = i not in keep and dur < (double_support if zz == DOUBLE_SUPPORT else flicker)
        if short and not last:
            if pending is None:
                pending = ts
            continue
        start = ts if pending is None else pending
        pending = None
        if out and out[-1][1] == zz:
            continue
        out.append((start, zz))
    return out


def hybrid_segments(
    traj, *, flicker=FLICKER_S, double_support=DOUBLE_SUPPORT_S, against=None, continues=None
):
    """Mode sequence of a hybrid run from its exact event times, with the same filter as
    :func:`segments` (runs shorter than ``flicker``, double support shorter than
    ``double_support``, merged into the mode that follows; ``against``: as there, the short
    runs the other run shows are kept, e.g. a zero-length touch). ``continues = (z, t)``: the
    run was restarted in mode z, begun at t s; its first run of z (within ``flicker`` of its
    start) counts its length from t."""
    seq = [(float(a), int(b)) for a, b in traj.modes()]
    end = float(traj.t[-1]) if len(traj.t) else 0.0
    runs = [
        (ts, zz, (seq[i + 1][0] if i + 1 < len(seq) else end) - ts)
        for i, (ts, zz) in enumerate(seq)
    ]
    for k, (ts, zz, dur) in enumerate(runs if continues is not None else ()):
        if zz == continues[0] and ts - runs[0][0] <= flicker:
            runs[k] = (ts, zz, dur + max(ts - float(continues[1]), 0.0))
            break
    keep = _shown(runs, against, flicker, TRANSITION_TOL_S)
    return _filter_runs(runs, flicker, double_support, keep)


def _rms(a):
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def _matched(s_a, s_b, window):
    """The leading segments of two filtered mode sequences that must match: every segment
    that starts before ``window`` s in either (``None``: all), the same count from both."""
    if window is None:
        return s_a, s_b
    n = max(sum(1 for t, _ in s_a if t < window), sum(1 for t, _ in s_b if t < window))
    return s_a[:n], s_b[:n]


def divergence_time(
    a: dict, b: dict, *, alpha_tol=ALPHA_TOL, transition_tol=TRANSITION_TOL_S
) -> float:
    """First time (s) at which two sampled runs on the same grid disagree, ``inf`` if never.

    ``a``, ``b``: dicts with ``t`` (N,), ``q`` (N, 8), ``z`` (N,) and optionally ``edge_z``
    (N, 4) (as from :func:`run_mujoco`; touchdowns are then located between rows, as in
    :func:`segments`).
    They disagree at the first sample where |alpha_a - alpha_b| > ``alpha_tol`` (rad), or at
    the first transition of their filtered mode sequences (:func:`segments`) that differs in
    its mode or by more than ``transition_tol`` s in its time (the earlier of the two times);
    when one run stops earlier (a fall) the comparison ends with it.
    """
    n = min(len(a["t"]), len(b["t"]))
    t = np.asarray(a["t"][:n], float)
    bad = np.flatnonzero(np.abs(np.asarray(a["q"][:n, 2]) - np.asarray(b["q"][:n, 2])) > alpha_tol)
    t_alpha = float(t[bad[0]]) if bad.size else math.inf
    ez = [None if "edge_z" not in r else r["edge_z"][:n] for r in (a, b)]
    f_a, f_b = (segments(t, r["z"][:n], edge_z=e) for r, e in zip((a, b), ez))
    s_a = segments(t, a["z"][:n], edge_z=ez[0], against=f_b, tol=transition_tol)
    s_b = segments(t, b["z"][:n], edge_z=ez[1], against=f_a, tol=transition_tol)
    t_mode = math.inf
    for k in range(1, max(len(s_a), len(s_b))):
        if k >= len(s_a) or k >= len(s_b):
            t_mode = (s_b if k >= len(s_a) else s_a)[k][0]
            break
        (ta, za), (tb, zb) = s_a[k], s_b[k]
        if za != zb or abs(ta - tb) > transition_tol:
            t_mode = min(ta, tb)
            break
    return min(t_alpha, t_mode)


def horizon(
    model: mujoco.MjModel,
    case: Case,
    base: dict,
    control_dt: float = 0.001,
    variants=HORIZON_VARIANTS,
) -> tuple:
    """``(t, variant)``: MuJoCo's reproducibility horizon of ``case`` (``HORIZON_VARIANTS``).

    ``base`` is the run of ``case`` in ``model`` (:func:`run_mujoco`); each variant reruns it
    with the model's solref time constant or timestep multiplied by a factor, and the horizon
    is the earliest :func:`divergence_time` against ``base`` (``inf`` and ``None`` when every
    variant agrees over the whole run). ``variant`` names it, e.g. ``"timeconst x0.5"``. A time
    constant variant below two physics steps, which MuJoCo would raise silently (at a 2 ms time
    constant and a 1 ms step: the halved one), is left out.
    """
    best, label = math.inf, None
    for what, factor in variants:
        if what == "timeconst":
            tc = float(model.geom_solref[0, 0]) * factor
            if tc < 2 * float(model.opt.timestep) - 1e-12:
                continue
            m = set_contact(model, timeconst=tc)
        else:
            ts = float(model.opt.timestep) * factor
            m = set_contact(model, timestep=ts)
            if abs(control_dt / ts - round(control_dt / ts)) > 1e-9:
                continue
        t = divergence_time(base, run_mujoco(m, case, control_dt))
        if t < best:
            best, label = t, f"{what} x{factor:g}"
    return best, label


def compare(mj: dict, traj, window: float | None = None) -> dict:
    """Agreement metrics of a MuJoCo run (``run_mujoco``) and a hybrid trajectory.

    ``window`` (s, optional): compare only up to this time. The transitions that must match
    are those starting before it in either engine (so a transition just before the window's
    end in one engine is matched with the other's just after it: both runs should extend
    ``TRANSITION_TOL_S`` or more past the window); q, alpha and the ZMP are compared on the
    rows with t <= window, and ``fell`` means a fall within the window. ``agrees``: the
    same modes, transitions within ``TRANSITION_TOL_S`` and alpha within ``ALPHA_TOL`` RMS.
    """
    ez = mj.get("edge_z")
    s_mj, s_hy = segments(mj["t"], mj["z"], edge_z=ez), hybrid_segments(traj)
    s_mj, s_hy = _matched(
        segments(mj["t"], mj["z"], edge_z=ez, against=s_hy),
        hybrid_segments(traj, against=s_mj),
        window,
    )
    modes_mj = [z for _, z in s_mj]
    modes_hy = [z for _, z in s_hy]
    same = modes_mj == modes_hy
    pairs = zip(s_mj[1:], s_hy[1:])
    gap = max((abs(a[0] - b[0]) for a, b in pairs), default=0.0) if same else math.nan
    n = min(len(mj["t"]), len(traj.t))
    if window is not None:
        n = min(n, int(np.searchsorted(np.asarray(mj["t"]), window + 1e-9)))
    dq = mj["q"][:n] - traj.q[:n]
    both = np.isfinite(mj["zmp"][:n]) & np.isfinite(traj.zmp[:n])
    t_w = math.inf if window is None else window + 1e-9
    return dict(
        modes_mujoco=modes_mj,
        modes_hybrid=modes_hy,
        same_modes=same,
        transitions_mujoco=[round(t, 6) for t, _ in s_mj[1:]],
        transitions_hybrid=[round(t, 6) for t, _ in s_hy[1:]],
        max_transition_gap_s=gap,
        alpha_rms=_rms(dq[:, 2]),
        q_rms=_rms(dq),
        q_rms_per_coordinate=[_rms(c) for c in dq.T],
        zmp_rms=_rms(mj["zmp"][:n][both] - traj.zmp[:n][both]),
        energy_mujoco_final=float(mj["energy"][n - 1]),
        energy_hybrid_final=float(traj.energy[n - 1]),
        fell_mujoco=bool(mj["fell"]) and float(mj["t"][-1]) <= t_w,
        fell_hybrid=bool(traj.fell) and float(traj.fall_time) <= t_w,
        rows_compared=int(n),
        agrees=bool(same and gap <= TRANSITION_TOL_S and _rms(dq[:, 2]) <= ALPHA_TOL),
    )


def dynamics_model(model):
    """``(am, name)``: the analytic model, or MuJoCo's CRB while ``analytic`` is missing."""
    try:
        return hybrid.analytic_model(model), "analytic"
    except ImportError:
        from tiltbot_mj.model.mjdynamics import MujocoDynamics

        return MujocoDynamics(model), "mujoco-crb"


def validate(
    model=None,
    names=None,
    *,
    timestep=None,
    timeconst=None,
    mu=None,
    control_dt=None,
    dampratio=None,
    am=None,
    hybrid_options=None,
    durations=None,
    use_horizon=True,
    traces=False,
) -> dict:
    """Run the cases ``names`` (default: ``ALL_CASES``) in both engines and compare them.

    Args:
      model: compiled tiltbot model (default: the packaged one).
      names: case names (``ALL_CASES``) or ``scenario.Scenario`` objects.
      timestep, timeconst, dampratio: MuJoCo's step and contact solref (default: model's).
      mu: the floor-sole friction coefficient of both engines (default: the model's).
      control_dt: the controller's step in both engines, s (default :func:`control_step`).
      am: rigid-body model for the hybrid engine (default: :func:`dynamics_model`).
      durations: optional ``{name: seconds}`` overriding the scenarios' durations.
      use_horizon: compare each case up to MuJoCo's reproducibility horizon (:func:`horizon`)
        when it ends before the case; ``False`` compares the whole run.
      traces: also return both engines' rows, under ``"traces"``: ``{name: {"mujoco": {...},
        "hybrid": {...}}}``, each with t (N,), q (N, 8), z (N,) and zmp (N,) (world x, m).
    Raises:
      ValueError: an unknown case name, a non-positive or non-finite timestep, time constant,
        damping ratio, control step or friction coefficient.
    Returns:
      ``{"scenarios": [{"name", "modes_mujoco", "modes_hybrid", "max_transition_gap_s",
      "alpha_rms", "q_rms", "zmp_rms", "energy_mujoco_final", "energy_hybrid_final",
      "duration_s", "window_s", "horizon_s", "horizon_variant", ...}]}``; ``window_s`` is the
      compared time (the duration, or the horizon when it is shorter), ``horizon_s`` is
      ``inf`` when MuJoCo reproduces the whole run; ``agrees`` as in :func:`compare`.
    """
    names = list(ALL_CASES) if names is None else list(names)
    named = [n for n in names if isinstance(n, str)]
    check_inputs(named, timestep, timeconst, control_dt, mu, dampratio)
    from tiltbot_mj.model.mjcf import load_model

    model = load_model() if model is None else model
    dyn = "given"
    if am is None:
        am, dyn = dynamics_model(model)
    m = set_contact(model, timestep=timestep, timeconst=timeconst, dampratio=dampratio, mu=mu)
    control_dt = control_step(m, control_dt)
    opts = dict(mu=hybrid.friction_of(m), **(hybrid_options or {}))
    out, kept = [], {}
    for name in names:
        key = name if isinstance(name, str) else name.name
        c = load_case(model, name, {**CASE_DURATIONS, **(durations or {})}.get(key))
        w0 = time.perf_counter()
        mj = run_mujoco(m, c, control_dt)
        w1 = time.perf_counter()
        t_h, variant = horizon(m, c, mj, control_dt) if use_horizon else (math.inf, None)
        window = t_h if t_h < c.duration else None
        t_end = c.duration if window is None else window + 2 * TRANSITION_TOL_S + control_dt
        t_run = min(c.duration, t_end)
        w2 = time.perf_counter()
        traj = hybrid.simulate(
            am, c.q0, c.qd0, c.make_torque(), t_run, control_dt=control_dt, **opts
        )
        w3 = time.perf_counter()
        row = dict(name=c.name, description=c.description, **compare(mj, traj, window))
        row.update(
            duration_s=c.duration,
            window_s=c.duration if window is None else window,
            horizon_s=t_h,
            horizon_variant=variant,
            hybrid_error=traj.error,
            hybrid_events=len(traj.events),
            hybrid_warnings=[w["kind"] for w in traj.warnings],
            wall_mujoco_s=w1 - w0,
            wall_horizon_s=w2 - w1,
            wall_hybrid_s=w3 - w2,
            dynamics=dyn,
            **contact_settings(m),
            mu=opts["mu"],
        )
        out.append(row)
        if traces:
            kept[c.name] = {
                "mujoco": {k: np.asarray(mj[k]) for k in TRACE_FIELDS},
                "hybrid": {k: np.asarray(getattr(traj, k)) for k in TRACE_FIELDS},
            }
    return {"scenarios": out, "traces": kept} if traces else {"scenarios": out}


def control_step(model: mujoco.MjModel, control_dt: float | None = None) -> float:
    """The controller's step, s: ``control_dt``, else 1 ms or the timestep if longer."""
    return float(control_dt) if control_dt is not None else max(0.001, float(model.opt.timestep))


def check_inputs(
    names, timestep=None, timeconst=None, control_dt=0.001, mu=None, dampratio=None
) -> None:
    """Raise ValueError (one line naming the problem and the fix) for a name neither a case nor
    a scenario that loads, a timestep, time constant or control step that is no positive finite
    number of seconds, or a friction coefficient ``mu`` or damping ratio not positive and finite."""
    from tiltbot_mj.sim import scenario

    for n in (n for n in names if n not in ALL_CASES):
        try:
            scenario.load(n)  # a scenario by name or file
        except ValueError as exc:
            raise ValueError(
                f"unknown case {n!r}: not one of {', '.join(ALL_CASES)}, and {exc}"
            ) from None
    for label, v, unit in (
        ("--timestep", timestep, " of seconds"),
        ("--timeconst", timeconst, " of seconds"),
        ("control_dt", control_dt, " of seconds"),
        ("--mu", mu, " (the floor-sole friction coefficient)"),
        ("--dampratio", dampratio, " (MuJoCo's contact damping ratio)"),
    ):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{label} must be a positive number{unit}, got {v!r}")

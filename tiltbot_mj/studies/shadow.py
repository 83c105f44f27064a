"""Shadowing: the hybrid model restarted along MuJoCo's run before each of its transitions
(``tiltbot validate --shadow``).

A free-running comparison of the two engines (:func:`tiltbot_mj.studies.validate.validate`) can
hold them to each other only up to MuJoCo's reproducibility horizon: past it small differences
grow and the runs part. Shadowing asks a local question at every contact event of a whole run:
started from MuJoCo's state shortly before one of MuJoCo's transitions, does the rigid model
predict the same next mode at the same time?

For each transition of MuJoCo's filtered mode sequence (:func:`validate.segments`: flicker
under ``FLICKER_S`` dropped, double support under ``DOUBLE_SUPPORT_S`` read as the exchange of
stance feet; touchdowns located between rows by the landing edge's height) at ``t_mujoco``
from ``z_from`` to ``z_to``:

1. the restart row is the first row at or after ``max(t_mujoco - lead, t_previous)`` whose
   raw MuJoCo mode is ``z_from`` (the previous transition, when it is nearer than the lead,
   may start with flicker or an exchange of feet: the restart waits for the mode itself);
2. the hybrid engine starts there from MuJoCo's ``(q, qd)`` in ``z_from`` (projected onto its
   constraints), at MuJoCo's clock, with a fresh instance of the case's torque law; a
   controller is told the foot MuJoCo's controller holds in double support
   (``Controller.held_foot``);
3. it runs to ``t_mujoco + WINDOW_S + DOUBLE_SUPPORT_S`` (so that a double support it
   predicts can be filtered by the same rule), and its prediction is the first transition of
   its filtered mode sequence that starts by ``t_mujoco + WINDOW_S``: ``z_hybrid`` and
   ``gap_ms = (t_hybrid - t_mujoco)`` in ms; ``None`` when it predicts none in the window.

A transition is *predicted* within 2 (5) ms when ``z_hybrid == z_to`` and ``|gap| <= 2 (5)`` ms.
A miss gets a cause read from the two runs' states (:mod:`tiltbot_mj.studies.shadow_causes`).

Assumption (the restart state): MuJoCo's soft contact leaves a loaded edge up to about a
millimetre inside the floor; the hybrid engine projects the state onto the constraints of
``z_from`` (edges on the floor, their velocities zero), a change of the state of that order.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tiltbot_mj import hybrid
from tiltbot_mj.model.mjcf import contact_settings
from tiltbot_mj.studies import validate
from tiltbot_mj.studies.shadow_causes import (  # noqa: F401 (names of this module as well)
    CAUSES,
    EDGE_NAMES,
    GRAZE_SPEED,
    NEAR_M,
    TOUCH_M,
    contact_edges,
    miss_cause,
)

LEAD_S = 0.020  # default lead of a restart before MuJoCo's transition, s
WINDOW_S = 0.025  # a hybrid transition later than this after MuJoCo's is no prediction, s
HIT_MS = (2.0, 5.0)  # the two agreement tolerances reported, ms


@dataclasses.dataclass(frozen=True)
class ShadowCase:
    """One shadowed case: a scenario name and whether the ZMP filter acts (``None``: as in its
    file). ``label`` names it in the output, e.g. ``"stepover"`` or ``"stepover (no
    correction)"``."""

    name: str
    correction: bool | None = None

    @property
    def label(self) -> str:
        return self.name if self.correction is not False else f"{self.name} (no correction)"


def cases(names=None) -> list[ShadowCase]:
    """The shadowed cases of ``names`` (default: every validation case): the basic cases and any
    other scenario (by name or file) as in their files, the motions (``validate.MOTION_CASES``)
    with and without correction; a :class:`ShadowCase` as it is (any scenario, e.g.
    ``ShadowCase("stepover_hopping", False)``)."""
    out = []
    for n in validate.ALL_CASES if names is None else names:
        if isinstance(n, ShadowCase):
            out.append(n)
        elif n in validate.MOTION_CASES:
            out += [ShadowCase(n, True), ShadowCase(n, False)]
        else:
            out.append(ShadowCase(n))
    return out


def load_case(model, sc: ShadowCase) -> validate.Case:
    """The :class:`validate.Case` of ``sc`` over its scenario's whole duration."""
    from tiltbot_mj.sim import scenario

    if sc.correction is None:  # a basic case, by name (drop_edge_soft has no file of its own)
        case = validate.load_case(model, sc.name)
    else:
        overrides = [f"control.correction={str(sc.correction).lower()}"]
        case = validate.load_case(model, scenario.load(sc.name, overrides))
    return dataclasses.replace(case, name=sc.label)


def restart_row(t, z, segs, i, lead) -> int:
    """Row of the restart before transition ``i`` of ``segs`` (module docstring, step 1).

    ``t``, ``z`` (N,): MuJoCo's rows and raw modes; ``segs``: their filtered sequence."""
    t_i, z_from, t_prev = segs[i][0], segs[i - 1][1], segs[i - 1][0]
    t_start = max(t_i - lead, t_prev)
    k0 = int(np.searchsorted(t, t_start - 1e-9))
    k_i = int(np.searchsorted(t, t_i - 1e-9))
    same = np.flatnonzero(z[k0:k_i] == z_from)
    return k0 + int(same[0]) if same.size else min(k0, len(t) - 1)


def restart(case, t, z, segs, i: int, lead=LEAD_S, control_dt=0.001) -> tuple:
    """``(k0, torque, duration)`` of the restart before transition ``i`` (module docstring):
    its row in MuJoCo's run (``t``, ``z``: rows and raw modes; ``segs``: their filtered
    sequence), a fresh torque law of ``case`` told the foot MuJoCo's controller holds, and how
    long to run (s) so that a prediction by ``t_i + WINDOW_S`` can be filtered."""
    k0 = restart_row(t, z, segs, i, lead)
    torque = case.make_torque()
    if hasattr(torque, "held_foot"):
        torque.held_foot = _held_foot(z[: k0 + 1])
    t_end = segs[i][0] + WINDOW_S + validate.DOUBLE_SUPPORT_S + control_dt
    return k0, torque, max(t_end - t[k0], control_dt)


def _held_foot(z_rows) -> int:
    """The last single-support stance foot of raw modes ``z_rows`` (0 before any)."""
    single = [int(v) for v in z_rows if v in range(1, 7)]
    return 0 if not single else (0 if single[-1] <= 3 else 1)


def prediction(segs_h, z_from, t_mujoco, window=WINDOW_S):
    """``(t, z)`` of the hybrid's predicted transition, or ``None`` (module docstring, step 3).

    ``segs_h``: the restarted run's filtered sequence; a first segment in a mode other than
    ``z_from`` (the hybrid switched at once) is a transition at the restart."""
    if segs_h and segs_h[0][1] != z_from:
        return segs_h[0]
    if len(segs_h) > 1 and segs_h[1][0] <= t_mujoco + window + 1e-12:
        return segs_h[1]
    return None


def shadow_case(
    model, case: validate.Case, *, am=None, lead=LEAD_S, control_dt=0.001, hybrid_options=None
) -> dict:
    """Shadow ``case`` (a :class:`validate.Case`) along its whole MuJoCo run.

    Returns ``{"case", "duration", "lead_s", "transitions": [...], "predicted_2ms",
    "predicted_5ms", "misses", "fell_mujoco"}`` with the settings of the run (MuJoCo's
    ``contact_settings`` and the friction ``mu`` of both engines; the JSON object of
    ``validate --shadow``) and,
    under the key ``"_runs"`` (dropped from the JSON), MuJoCo's run and each restart's hybrid
    run for the plots. Each transition: ``t_mujoco`` (s), ``z_from``, ``z_to``, ``z_hybrid``
    (``None``: no transition in the window), ``gap_ms`` (``None`` with it), ``t_restart`` (s),
    ``hit_2ms``, ``hit_5ms``, ``cause`` (``""`` for a hit).
    """
    if not (isinstance(lead, (int, float)) and math.isfinite(lead) and lead > 0):
        raise ValueError(f"--lead must be a positive number of seconds, got {lead!r}")
    am = validate.dynamics_model(model)[0] if am is None else am
    opts = dict(mu=hybrid.friction_of(model), **(hybrid_options or {}))
    mj = validate.run_mujoco(model, case, control_dt)
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    segs = validate.segments(t, z, edge_z=mj["edge_z"])
    records, runs = [], []
    for i in range(1, len(segs)):
        t_i, z_to = segs[i]
        z_from = segs[i - 1][1]
        k0, torque, duration = restart(case, t, z, segs, i, lead, control_dt)
        traj = hybrid.simulate(
            am,
            mj["q"][k0],
            mj["qd"][k0],
            torque,
            duration,
            control_dt=control_dt,
            z0=z_from,
            t0=float(t[k0]),
            **opts,
        )
        # the restarted run continues MuJoCo's z_from, which began at the previous transition
        segs_h = validate.hybrid_segments(traj, against=segs, continues=segs[i - 1][::-1])
        pred = prediction(segs_h, z_from, t_i)
        gap = None if pred is None else (pred[0] - t_i) * 1e3
        rec = dict(
            t_mujoco=round(float(t_i), 6),
            z_from=int(z_from),
            z_to=int(z_to),
            z_hybrid=None if pred is None else int(pred[1]),
            gap_ms=None if gap is None else round(gap, 3),
            t_restart=round(float(t[k0]), 6),
        )
        for tol in HIT_MS:
            rec[f"hit_{tol:g}ms"] = bool(pred is not None and pred[1] == z_to and abs(gap) <= tol)
        k_i = int(np.searchsorted(t, t_i - 1e-9))
        rec["cause"] = (
            ""
            if rec["hit_5ms"]
            else miss_cause(rec, mj, k_i, am, traj, window=WINDOW_S, tolerance_ms=HIT_MS[1])
        )
        records.append(rec)
        runs.append(traj)
    n = len(records)
    return {
        "case": case.name,
        "duration": float(t[-1]) if len(t) else 0.0,
        "lead_s": float(lead),
        "transitions": records,
        "predicted_2ms": sum(r["hit_2ms"] for r in records) / n if n else math.nan,
        "predicted_5ms": sum(r["hit_5ms"] for r in records) / n if n else math.nan,
        "misses": sum(not r["hit_5ms"] for r in records),
        "causes": cause_counts(records),
        "fell_mujoco": bool(mj["fell"]),
        **contact_settings(model),
        "mu": opts["mu"],
        "_runs": (mj, runs),
    }


def cause_counts(records) -> dict:
    """``{cause: count}`` of the misses among transition ``records``, in the order of ``CAUSES``."""
    kinds = [r["cause"].split(":")[0] for r in records]
    return {kind: kinds.count(kind) for kind in CAUSES if kind in kinds}


def shadow(
    model=None,
    names=None,
    *,
    lead=LEAD_S,
    timestep=None,
    timeconst=None,
    mu=None,
    am=None,
    hybrid_options=None,
    baseline=None,
    dampratio=None,
    baseline_start="mujoco",
) -> dict:
    """Shadow the cases of ``names`` (:func:`cases`; default every validation case) in
    ``model`` (default: the packaged one) with its ``timestep``, contact ``timeconst`` and
    ``dampratio`` (MuJoCo's) and friction ``mu`` (both engines) changed when given, the
    controller every :func:`validate.control_step`: ``{"scenarios": [shadow_case(...), ...]}``.
    With ``baseline`` (a contact time constant, s) each case also gets ``"baseline"``: the
    rates of MuJoCo at that time constant as the predictor
    (:func:`tiltbot_mj.studies.shadow_self.rates`), restarted from MuJoCo's rows
    (``baseline_start="mujoco"``) or from the rigid model's restart states (``"rigid"``: the
    rows projected onto the contact constraints, the first rows of the hybrid runs), with
    ``"start"`` saying which."""
    from tiltbot_mj.model.mjcf import load_model, set_contact
    from tiltbot_mj.studies import shadow_self

    named = [n for n in names or () if isinstance(n, str)]
    validate.check_inputs(named, timestep, timeconst, mu=mu, dampratio=dampratio)
    model = load_model() if model is None else model
    model = set_contact(model, timestep=timestep, timeconst=timeconst, dampratio=dampratio, mu=mu)
    if baseline_start not in ("mujoco", "rigid"):
        raise ValueError(f"baseline_start must be 'mujoco' or 'rigid', got {baseline_start!r}")
    if baseline is not None:
        validate.check_inputs([], None, baseline)
        model_b = set_contact(model, timeconst=baseline)
    am = validate.dynamics_model(model)[0] if am is None else am
    cdt = validate.control_step(model)
    out = []
    for sc in cases(names):
        case = load_case(model, sc)
        r = shadow_case(
            model, case, am=am, lead=lead, control_dt=cdt, hybrid_options=hybrid_options
        )
        if baseline is not None:
            mj, runs = r["_runs"]
            starts = shadow_self.rigid_starts(runs) if baseline_start == "rigid" else None
            r["baseline"] = dict(
                shadow_self.rates(model_b, case, mj, lead=lead, control_dt=cdt, starts=starts),
                start=baseline_start,
            )
        out.append(r)
    return {"scenarios": out}


def public(res: dict) -> dict:
    """``res`` without the runs kept for the plots (the JSON of ``validate --shadow``)."""
    return {"scenarios": [{k: v for k, v in r.items() if k != "_runs"} for r in res["scenarios"]]}


def _baseline_text(b: dict, rate) -> str:
    start = " from the rigid model's start" if b.get("start") == "rigid" else ""
    return (
        f"; MuJoCo at {b['timeconst'] * 1e3:g} ms{start} as the predictor: "
        f"{rate(b['predicted_5ms'])}, {rate(b['predicted_2ms'])}"
    )


def report_lines(res: dict) -> list[str]:
    """The human output: one line per case, then one per miss."""
    out = []
    for r in res["scenarios"]:
        n = len(r["transitions"])
        rate = lambda f: "-" if n == 0 else f"{f * 100:.0f} %"
        out.append(
            f"{r['case']:26s} {n:3d} transitions over {r['duration']:.3f} s: "
            f"{rate(r['predicted_5ms'])} within 5 ms, {rate(r['predicted_2ms'])} within 2 ms"
            + (", MuJoCo falls" if r["fell_mujoco"] else "")
            + (_baseline_text(r["baseline"], rate) if "baseline" in r else "")
        )
        for x in r["transitions"]:
            if x["hit_5ms"]:
                continue
            said = "none" if x["z_hybrid"] is None else f"{x['z_hybrid']} at {x['gap_ms']:+.1f} ms"
            out.append(
                f"{'':4s}miss t = {x['t_mujoco']:.3f} s {x['z_from']} -> {x['z_to']}: hybrid "
                f"{said} ({x['cause']})"
            )
    return out


def check_args(args, names) -> None:
    """ValueError (one line) for options of ``validate --shadow`` that cannot be run: a lead
    that is not a positive number of seconds, a ``--baseline`` time constant that is not
    positive or is below two physics steps, ``--baseline-start`` without ``--baseline``,
    ``--whole-run`` (shadowing always covers the whole run), a ``--plot`` directory that is a
    file or already holds a plot of these cases (nothing is overwritten)."""
    if args.lead is not None and not (math.isfinite(args.lead) and args.lead > 0):
        raise ValueError(f"--lead must be a positive number of seconds, got {args.lead!r}")
    if args.baseline is not None and not (math.isfinite(args.baseline) and args.baseline > 0):
        raise ValueError(
            f"--baseline must be a positive contact time constant in s, got {args.baseline!r}"
        )
    if args.baseline_start is not None and args.baseline is None:
        raise ValueError("--baseline-start belongs to --baseline; add --baseline S or drop it")
    if args.baseline is not None:
        from tiltbot_mj.model.mjcf import load_model, set_contact

        m = set_contact(load_model(), timestep=args.timestep)
        if args.baseline < 2 * m.opt.timestep * (1 - 1e-9):
            raise ValueError(
                f"--baseline {args.baseline:g} s is below two physics steps (2 x "
                f"{m.opt.timestep:g} s); use --baseline >= {2 * m.opt.timestep:g} or a smaller "
                "--timestep"
            )
    if args.whole_run:
        raise ValueError("--whole-run does not apply to --shadow, which always covers whole runs")
    if args.variants is None and any(
        getattr(args, k) is not None for k in ("seed", "family", "percent")
    ):
        raise ValueError("--seed, --family and --percent belong to --variants; add it or drop them")
    if args.variants is not None:
        from tiltbot_mj.studies import shadow_family

        if args.plot is not None or args.baseline is not None:
            raise ValueError("--plot and --baseline draw one run; drop them or --variants")
        fam = family_args(args)["family"]
        drawn = list(validate.MOTION_CASES) if args.case is None else names
        shadow_family.check_inputs(drawn, fam, args.timestep, args.timeconst, args.mu)
    if args.plot is not None:
        import pathlib

        from tiltbot_mj.studies.shadow_outputs import plot_name

        out = pathlib.Path(args.plot)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--plot {out}: not a directory; name a directory for the plots")
        taken = [
            out / plot_name(sc.label) for sc in cases(names) if (out / plot_name(sc.label)).exists()
        ]
        if taken:
            raise ValueError(
                f"--plot {out}: {taken[0].name} exists; remove it or name another directory"
            )


def family_args(args) -> dict:
    """``seed``, ``family`` and ``percent`` of ``--variants`` (defaults 0, target, 2 %)."""
    return dict(
        seed=0 if args.seed is None else args.seed,
        family="target" if args.family is None else args.family,
        percent=2.0 if args.percent is None else args.percent,
    )


def run(args, names) -> int:
    """``tiltbot validate --shadow``: shadow the cases, print one line per case and its misses
    (or ``--json``), write ``--plot`` timelines; returns 0."""
    import json
    import pathlib

    from tiltbot_mj.sim.io import json_safe

    check_args(args, names)
    if args.variants is not None:
        from tiltbot_mj.studies import shadow_family

        return shadow_family.run(args, names)
    res = shadow(
        names=names,
        lead=LEAD_S if args.lead is None else args.lead,
        timestep=args.timestep,
        timeconst=args.timeconst,
        mu=args.mu,
        baseline=args.baseline,
        dampratio=args.dampratio,
        baseline_start=args.baseline_start or "mujoco",
    )
    if args.plot is not None:
        from tiltbot_mj.studies.shadow_outputs import write_plots

        write_plots(pathlib.Path(args.plot), res)
    if args.json:
        print(json.dumps(json_safe(public(res)), indent=1))
    else:
        print("\n".join(report_lines(res)))
    return 0


def add_arguments(p) -> None:
    """The options of ``tiltbot validate`` that belong to shadowing."""
    p.add_argument(
        "--shadow",
        action="store_true",
        help="restart the hybrid engine from MuJoCo's state before each of MuJoCo's "
        "transitions of the whole run and report what it predicts (the motions with and "
        "without correction)",
    )
    p.add_argument(
        "--lead",
        type=float,
        metavar="S",
        help="with --shadow: restart this long before each transition, s (default 0.02)",
    )
    p.add_argument(
        "--baseline",
        type=float,
        metavar="S",
        help="with --shadow: also restart MuJoCo itself, at contact time constant S, as the "
        "predictor (the yardstick of the rigid model's rates)",
    )
    p.add_argument(
        "--baseline-start",
        choices=("mujoco", "rigid"),
        help="with --baseline: restart MuJoCo from its own rows (default) or from the rigid "
        "model's restart states (its rows projected onto the contact constraints)",
    )
    from tiltbot_mj.studies import cmdline, robustness

    p.add_argument(
        "--variants",
        type=cmdline.integer("--variants"),
        metavar="N",
        help="with --shadow: shadow N variants of each case (default: the motions) drawn as "
        "tiltbot robustness draws them, and give the pooled shares with 95 %% intervals",
    )
    p.add_argument(
        "--seed",
        type=cmdline.integer("--seed", positive=False),
        metavar="S",
        help="with --variants: seed of the draws (default 0)",
    )
    p.add_argument(
        "--family",
        choices=robustness.FAMILIES,
        help="with --variants: the keys drawn (default target)",
    )
    p.add_argument(
        "--percent",
        type=cmdline.positive_float("--percent"),
        metavar="P",
        help="with --variants: design perturbations of +-P %% (default 2)",
    )
    p.add_argument(
        "--plot",
        metavar="DIR",
        help="with --shadow: write shadow_CASE.png timelines (hits and misses, alpha around "
        "each miss) into DIR",
    )

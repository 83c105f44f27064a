"""Shadowing over a family of variants (``tiltbot validate --shadow --variants N``): the shares
of MuJoCo's transitions that the rigid model predicts, as rates over drawn variants of a case
with their 95 % intervals instead of the figures of one run.

Each variant is drawn as ``tiltbot robustness`` draws it (:class:`robustness.Family`:
``design`` the tempo and the joint amplitudes within +-P %, ``contact`` MuJoCo's contact time
constant, the friction coefficient of both engines and the physics step, ``target`` both; the
same seed gives the same variants as a robustness study) and shadowed over its whole run
(:func:`tiltbot_mj.studies.shadow.shadow_case`). A variant's drawn scenario keys enter its
scenario (``trajectory.*``, ``sim.duration`` scaled with the tempo); its ``sim.timestep``,
``sim.contact_timeconst`` and ``sim.mu`` enter the model of both engines (the hybrid engine
reads the friction from it); the controller runs every 1 ms (the family's ``sim.control_dt``).

The pooled share of a case is ``sum(k_i) / sum(n_i)`` over its variants (``k_i`` of the
``n_i`` transitions of variant ``i`` predicted). Its interval (:func:`pooled_interval`) allows
for the transitions of one run not being independent (a periodic gait repeats its misses every
cycle): it is the wider of the Wilson score interval of the pooled counts and the
cluster-robust interval of the ratio with the variants as clusters.
"""

from __future__ import annotations

import math

import numpy as np

from tiltbot_mj.studies import robustness, shadow, validate

CONTACT_KEYS = {"sim.timestep": "timestep", "sim.contact_timeconst": "timeconst", "sim.mu": "mu"}
# the settings a variant's run states (shadow.shadow_case), kept per variant
SETTINGS = ("mujoco_timestep", "mujoco_timeconst", "mujoco_dampratio", "mu")


def pooled_interval(k, n, z: float = robustness.Z95) -> tuple[float, float]:
    """95 % interval ``(lo, hi)`` of the pooled share ``sum(k) / sum(n)``.

    Args:
      k, n: (N,) hits and transitions of each of N runs (clusters).

    The cluster-robust interval is ``p +- t_{N-1} * se`` with ``se**2 = N / (N - 1) *
    sum((k_i - p n_i)**2) / sum(n_i)**2`` (the linearised variance of a ratio estimator, the
    runs drawn independently); it is widened to the Wilson interval of ``sum(k)`` in
    ``sum(n)``, the width for independent transitions (which it may undercut when the runs
    happen to agree, e.g. all of them hit everything). Clipped to [0, 1]; ``(nan, nan)`` when
    there is no transition, the Wilson interval alone for one run.
    """
    from scipy import stats

    k, n = np.asarray(k, float), np.asarray(n, float)
    if k.shape != n.shape or k.ndim != 1 or np.any(k < 0) or np.any(k > n):
        raise ValueError(f"k and n must be (N,) counts with 0 <= k <= n, got {k} and {n}")
    total = float(n.sum())
    if total == 0:
        return math.nan, math.nan
    lo, hi = robustness.wilson(int(k.sum()), int(total), z)
    if len(n) < 2:
        return lo, hi
    p = k.sum() / total
    se = math.sqrt(len(n) / (len(n) - 1) * float(np.sum((k - p * n) ** 2))) / total
    half = float(stats.t.ppf(stats.norm.cdf(z), len(n) - 1)) * se
    return max(0.0, min(lo, p - half)), min(1.0, max(hi, p + half))


def variants(fam: robustness.Family, count: int, seed: int, base_duration: float) -> list:
    """``[(values, assignments)]`` of the ``count`` variants of ``seed``: the drawn keys
    ``{key: value}`` and the scenario's ``--set`` assignments (:func:`robustness.
    variant_assignments`, the same draws)."""
    values = fam.draw(count, seed)[0]
    sets = robustness.variant_assignments(fam, count, seed, base_duration)
    return [(v, a) for v, (a, _) in zip(values, sets)]


def variant_case(model, sc: shadow.ShadowCase, values: dict, assignments) -> tuple:
    """``(model, case)`` of one variant of ``sc``: the model with the drawn contact keys
    (``CONTACT_KEYS``) and the :class:`validate.Case` of its scenario."""
    from tiltbot_mj.model.mjcf import set_contact
    from tiltbot_mj.sim import scenario

    m = set_contact(
        model, **{arg: values[key] for key, arg in CONTACT_KEYS.items() if key in values}
    )
    over = list(assignments)
    if sc.correction is not None:
        over.append(f"control.correction={str(sc.correction).lower()}")
    return m, validate.load_case(m, scenario.load(sc.name, over))


def _share(k: int, n: int) -> float:
    return k / n if n else math.nan


def shadow_family(
    names=None,
    count: int = 20,
    seed: int = 0,
    *,
    family: str = "target",
    percent: float = 2.0,
    lead: float = shadow.LEAD_S,
    model=None,
    timestep=None,
    timeconst=None,
    mu=None,
    dampratio=None,
    progress=None,
) -> dict:
    """Shadow ``count`` variants of each case of ``names`` (:func:`shadow.cases`; default the
    motions with and without correction) drawn from ``family`` with ``seed``.

    Returns ``{"scenarios": [...]}``, per case: ``case``, ``family`` (its name, ``percent``,
    ``seed``, the drawn keys), ``duration`` (s, MuJoCo's runs together), ``lead_s``,
    ``transitions`` (every variant's records of :func:`shadow.shadow_case`, each with its
    ``variant``), ``predicted_2ms`` and ``predicted_5ms`` (pooled) with ``..._ci95``,
    ``misses``, ``causes``, ``fell_mujoco_variants`` and ``variants`` (per variant its index,
    drawn ``values``, ``duration``, ``transitions`` (a count), shares, ``misses``, ``causes``,
    ``fell_mujoco`` and the run's :data:`SETTINGS`). ``progress(text)`` is called after each
    variant when given.
    """
    from tiltbot_mj.model.mjcf import load_model, set_contact
    from tiltbot_mj.sim import scenario

    fam = robustness.family(family, percent)
    named = list(validate.MOTION_CASES) if names is None else list(names)
    check_inputs(named, family, timestep, timeconst, mu, dampratio)
    base = set_contact(
        load_model() if model is None else model,
        timestep=timestep,
        timeconst=timeconst,
        dampratio=dampratio,
        mu=mu,
    )
    am = validate.dynamics_model(base)[0]
    out = []
    for sc in shadow.cases(named):
        draws = variants(fam, count, seed, scenario.load(sc.name).sim.duration)
        records, per = [], []
        for i, (values, assignments) in enumerate(draws):
            m, case = variant_case(base, sc, values, assignments)
            r = shadow.shadow_case(m, case, am=am, lead=lead, control_dt=validate.control_step(m))
            recs = r["transitions"]
            records += [dict(variant=i, **x) for x in recs]
            per.append(
                dict(
                    variant=i,
                    values=values,
                    duration=r["duration"],
                    transitions=len(recs),
                    predicted_2ms=r["predicted_2ms"],
                    predicted_5ms=r["predicted_5ms"],
                    misses=r["misses"],
                    causes=r["causes"],
                    fell_mujoco=r["fell_mujoco"],
                    **{k: r[k] for k in SETTINGS},
                )
            )
            if progress is not None:
                progress(f"{sc.label} variant {i + 1}/{count}")
        n = [v["transitions"] for v in per]
        row = dict(
            case=sc.label,
            family=dict(name=family, percent=float(percent), seed=int(seed), keys=fam.keys),
            duration=float(sum(v["duration"] for v in per)),
            lead_s=float(lead),
            transitions=records,
        )
        for tol in shadow.HIT_MS:
            k = [
                sum(x[f"hit_{tol:g}ms"] for x in records if x["variant"] == i) for i in range(count)
            ]
            row[f"predicted_{tol:g}ms"] = _share(sum(k), sum(n))
            row[f"predicted_{tol:g}ms_ci95"] = list(pooled_interval(k, n))
        row["misses"] = sum(not x["hit_5ms"] for x in records)
        row["causes"] = shadow.cause_counts(records)
        row["fell_mujoco_variants"] = sum(v["fell_mujoco"] for v in per)
        row["variants"] = per
        out.append(row)
    return {"scenarios": out}


def check_inputs(names, family, timestep=None, timeconst=None, mu=None, dampratio=None) -> None:
    """ValueError (one line) for cases that cannot be drawn (``drop_edge_soft`` is a torque law,
    no scenario; a scenario without the family's keys, e.g. the design family's tempo on a
    drop) or a global setting that the family draws per variant."""
    if "drop_edge_soft" in names or any(
        getattr(n, "name", None) == "drop_edge_soft" for n in names
    ):
        raise ValueError(
            "--variants draws scenario keys and drop_edge_soft is no scenario; "
            "drop --case drop_edge_soft or --variants"
        )
    from tiltbot_mj.sim import scenario

    named = [n for n in names if isinstance(n, str)]
    validate.check_inputs(named, timestep, timeconst, mu=mu, dampratio=dampratio)
    fam = robustness.family(family)
    drawn = fam.keys
    for n in names:
        name = getattr(n, "name", n)
        try:
            base = scenario.load(name)
            scenario.load(name, variants(fam, 1, 0, base.sim.duration)[0][1])
        except ValueError as exc:
            raise ValueError(
                f"--family {family} cannot vary {name}: {exc}; choose another --family or case"
            ) from None
    for flag, v, key in (
        ("--timestep", timestep, "sim.timestep"),
        ("--timeconst", timeconst, "sim.contact_timeconst"),
        ("--mu", mu, "sim.mu"),
    ):
        if v is not None and key in drawn:
            raise ValueError(
                f"{flag} is drawn per variant by --family {family}; drop {flag} or use "
                "--family design"
            )


def report_lines(res: dict) -> list[str]:
    """The human output: per case its pooled shares with their intervals, the spread over the
    variants, how many fell in MuJoCo and the misses by cause."""

    def pct(f):
        return "-" if f != f else f"{100 * f:.0f} %"

    def span(xs):
        return pct(xs[0]) if min(xs) == max(xs) else f"{pct(min(xs))}..{pct(max(xs))}"

    def ci(c):
        return "" if c[0] != c[0] else f" [{100 * c[0]:.0f}, {100 * c[1]:.0f}]"

    out = []
    for r in res["scenarios"]:
        f, per = r["family"], r["variants"]
        pm = "" if f["name"] == "contact" else f", +-{f['percent']:g} %"
        spread = [[v[f"predicted_{t:g}ms"] for v in per if v["transitions"]] for t in (5.0, 2.0)]
        out.append(
            f"{r['case']:26s} {len(per)} variants ({f['name']} family{pm}, seed "
            f"{f['seed']}), {len(r['transitions'])} transitions over {r['duration']:.1f} s: "
            f"{pct(r['predicted_5ms'])}{ci(r['predicted_5ms_ci95'])} within 5 ms, "
            f"{pct(r['predicted_2ms'])}{ci(r['predicted_2ms_ci95'])} within 2 ms"
        )
        if spread[0]:
            out.append(
                f"{'':4s}per variant {span(spread[0])} within 5 ms, {span(spread[1])} within 2 ms; "
                "MuJoCo falls in "
                f"{r['fell_mujoco_variants']} of {len(per)}"
            )
        if r["causes"]:
            causes = ", ".join(f"{k} {c}" for k, c in r["causes"].items())
            out.append(f"{'':4s}misses by cause: {causes}")
    return out


def run(args, names) -> int:
    """``tiltbot validate --shadow --variants N``: shadow the variants, print the pooled shares
    per case (or ``--json``; a progress line on a terminal); returns 0. ``args`` are checked
    by :func:`tiltbot_mj.studies.shadow.check_args`."""
    import json
    import sys

    from tiltbot_mj.sim.io import json_safe
    from tiltbot_mj.studies import cmdline

    def progress(text):
        print(f"\r{text}", end="", file=sys.stderr, flush=True)

    tty = cmdline.is_tty()
    res = shadow_family(
        names=None if args.case is None else names,
        count=args.variants,
        **shadow.family_args(args),
        lead=shadow.LEAD_S if args.lead is None else args.lead,
        timestep=args.timestep,
        timeconst=args.timeconst,
        mu=args.mu,
        dampratio=args.dampratio,
        progress=progress if tty else None,
    )
    if tty:
        print("\r\033[K", end="", file=sys.stderr)
    print(json.dumps(json_safe(res), indent=1) if args.json else "\n".join(report_lines(res)))
    return 0

"""Periodic-orbit analysis of a gait: Poincare return map, fixed point, Floquet multipliers.

``tiltbot analyze walk [--engine hybrid|mujoco] [--json] [--eps E] [--cycles N] [--phase S]``

Default: the hybrid engine (:mod:`tiltbot_mj.hybrid`) with a stroboscopic section. The MuJoCo
engine with the touchdown section (below) is kept for comparison; its finite differences do
not converge (measured), so it is not the default.

Modules: :mod:`tiltbot_mj.studies.stroboscopic` (the hybrid engine's map and its section
coordinates), :mod:`tiltbot_mj.studies.touchdown` (MuJoCo's map), and
:mod:`tiltbot_mj.studies.floquet` (finite-difference Jacobians that step around the map's
jumps, multipliers and their convergence, Newton steps to the fixed point). This module holds
:func:`analyze` and the command.

Stroboscopic section (``engine="hybrid"``). The closed loop (computed torque and ZMP filter,
:class:`tiltbot_mj.control.Controller`, following a periodic key-pose trajectory of period
``T``) is cut once per period at the fixed clock times ``t_k = t_loop + phase + k T``; the
return map ``P`` takes the state at ``t_k`` to the state at ``t_(k+1)``.

Why this section and not the touchdown the issue names. The controller is driven by the
clock (the reference ``beta_d(t)``, the filter's legs ``trajectory.leg_at(t)``) and samples the
state every ``control_dt`` (zero-order hold). Cutting at a fixed clock time on that grid is
therefore exact (no interpolation, no section condition to solve) and the map is as smooth as
the flow over one period: smooth as long as the perturbation keeps the same event structure,
i.e. the same sequence of events and the same mode at every control instant (an event
crossing a control instant changes the law the controller applies during that step: a jump
of the map, not a modelling error). A touchdown section would add the touchdown time as a
state and an interpolation between control steps; it contains the same information (the
touchdown time of the stroboscopic map's orbit is a smooth function of its state).

Meaning of the multipliers for this clock-driven computed-torque gait. While a foot stands
flat and the filter is off, the computed-torque law makes every joint error ``e = beta -
beta_d(t)`` decay like a critically damped pair (``K_P = 400``, ``K_D = 40``: ``(1 + 20 t)
exp(-20 t)``) towards a reference fixed to the clock, whatever the state was. So most
multipliers are ~0 (the actuated coordinates contract through the PD gains over the flat
phases; numerically they come out at 1e-6 and below, at the level of the finite-difference
noise). A perturbation survives a period only through what the flat phases do not reset: the
unactuated tilt ``alpha`` in the tilting phases (a free rotation about a sole edge, whose
duration and end depend on the state), the timing of the contact transitions (touchdown,
tilt onset, lift-off), and the ZMP filter (while it holds the ZMP at a bound, one direction
of the joint accelerations follows the ZMP condition instead of the PD law). The non-zero
multipliers belong to these; their eigenvectors (in ``(beta, beta_dot)``) say which. All
``|lambda| < 1`` means the periodic walk is (locally) asymptotically stable; the multipliers
do not depend on the section's phase or coordinates (up to numerical error).

Finite differences: central, with step ``eps`` (rad and rad/s), one-sided or with a reduced
step where a perturbed run changes the event structure; ``converged``: the moduli at ``eps``
and at ``eps / 4`` agree (:mod:`tiltbot_mj.studies.floquet`).

Measured (walk.toml, hybrid engine, ``tiltbot analyze walk --json``): the corrected walk
settles onto a period-1 orbit about four cycles after the standing start (section residuals
0.57, 0.24, 1.3e-4, 4.5e-5, 4.1e-9, 3.9e-13, 2.2e-13); the default section is that of the
seventh cycle (``cycles = HYBRID_CYCLES = 6``), its phase the middle of the longest flat
stance of the reference foot (0.487 s). There the residual is 2.2e-13 before and 9.5e-15 after
a chord-Newton step; one multiplier is 9.2e-5 (mostly the stance ankle rate beta1_dot), the
other nine are below 2.4e-8 (below 3.7e-8 at ``eps / 4``): stable. They are ~0 because the orbit
resets each period: the joints contract through the PD gains and the flat stance at the
section leaves no free tilt. (An earlier gait, with a 5 cm margin, had one converged
multiplier of 9.42, the ankle rate carried from step to step by unplanned heel tilts, and
never settled.)

Touchdown section (``engine="mujoco"``, :class:`tiltbot_mj.studies.touchdown.ReturnMap`): the
MuJoCo closed loop cut where the opposite sole comes down through a height ``H``; its
multipliers do not converge as ``eps`` shrinks (MuJoCo's return map is not smooth at these
scales), so it establishes nothing about stability; ``converged`` reports that.

Fixed point: simulate ``cycles`` periods from the scenario's start (as ``tiltbot run``), take
the section state there, then chord-Newton steps on ``P(x) - x`` with the finite-difference
Jacobian of the start (kept only if they shrink the residual); the multipliers are those of the
Jacobian evaluated again at the last point, whose residual ``|P(x) - x|`` is reported.
"""

from __future__ import annotations

import json

from tiltbot_mj.studies import stroboscopic, touchdown
from tiltbot_mj.studies.floquet import (  # noqa: F401  (the analysis' names, in one place)
    CONVERGENCE_ATOL,
    CONVERGENCE_RTOL,
    MAX_HALVINGS,
    GaitFell,
    fd_jacobian,
    floquet_multipliers,
    moduli_agree,
    structured_jacobian,
)
from tiltbot_mj.studies.stroboscopic import (  # noqa: F401
    HYBRID_CYCLES,
    PHASE,
    STROBE_NAMES,
    StroboscopicMap,
    analyze_hybrid,
    flat_stance_phase,
    loop_start,
    with_duration,
)
from tiltbot_mj.studies.touchdown import (  # noqa: F401
    ARM_HEIGHT,
    FREE,
    NAMES,
    SECTION_HEIGHT,
    ReturnMap,
    analyze_mujoco,
    find_fixed_point,
)

HELP = "Poincare map of a periodic gait: fixed point and Floquet multipliers"
ENGINES = ("hybrid", "mujoco")
DEFAULT_EPS = {"hybrid": stroboscopic.EPS, "mujoco": touchdown.EPS}


def analyze(
    model,
    scenario,
    engine: str = "hybrid",
    eps: float | None = None,
    cycles: int | None = None,
    **options,
) -> dict:
    """Fixed point and Floquet multipliers of the scenario's gait (module docstring):
    :func:`analyze_hybrid` (default; stroboscopic section) or :func:`analyze_mujoco`
    (touchdown section). ``eps`` and ``cycles`` default per engine (:data:`DEFAULT_EPS`;
    :data:`HYBRID_CYCLES` and 6 cycles)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    if eps is None:
        eps = DEFAULT_EPS[engine]
    if engine == "hybrid":
        return analyze_hybrid(
            model, scenario, eps=eps, cycles=HYBRID_CYCLES if cycles is None else cycles, **options
        )
    return analyze_mujoco(
        model, scenario, eps=eps, cycles=6 if cycles is None else cycles, **options
    )


# ----------------------------------------------------------------------------- command line


def add_arguments(p) -> None:
    """Options of ``tiltbot analyze``."""
    from tiltbot_mj.studies.cmdline import integer as _int
    from tiltbot_mj.studies.cmdline import positive_float as _positive_float

    p.add_argument("scenario", metavar="SCENARIO", help="a periodic gait scenario, e.g. walk")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="hybrid",
        help="hybrid (default: stroboscopic section, converging differences) or "
        "mujoco (touchdown section; its differences do not converge)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--eps",
        type=_positive_float("--eps"),
        default=None,
        metavar="E",
        help="finite-difference step in the section coordinates (default "
        + ", ".join(f"{k} {v:g}" for k, v in DEFAULT_EPS.items())
        + ")",
    )
    p.add_argument(
        "--cycles",
        type=_int("--cycles", positive=False),
        default=None,
        metavar="N",
        help="cycles simulated towards the fixed point before refining (default "
        f"hybrid {HYBRID_CYCLES}, mujoco 6)",
    )
    p.add_argument(
        "--newton",
        type=_int("--newton", positive=False),
        default=2,
        metavar="N",
        help="Newton steps on P(x) - x, each kept only if it lowers the residual (default 2)",
    )
    p.add_argument(
        "--phase",
        type=_positive_float("--phase"),
        default=PHASE,
        metavar="S",
        help="hybrid: section time after the cycle start, s (default: the middle "
        "of the longest flat stance of the reference foot in that cycle)",
    )
    p.add_argument(
        "--height",
        type=_positive_float("--height"),
        default=SECTION_HEIGHT,
        metavar="H",
        help="mujoco: section at the opposite sole centre at this "
        f"height, m (default {SECTION_HEIGHT})",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario key (as for `tiltbot run`)",
    )


def main(args) -> int:
    """Run ``tiltbot analyze``; bad input is :class:`tiltbot_mj.studies.cmdline.BadInput`."""
    from tiltbot_mj.model.mjcf import load_model
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.studies import cmdline

    try:
        sc = scn.load(args.scenario, list(args.set or []))
        model = load_model(sc.sim.model)
        opts = dict(newton=args.newton)
        if args.engine == "hybrid":
            opts["phase"] = args.phase
        else:
            opts["height"] = args.height
        out = analyze(model, sc, engine=args.engine, eps=args.eps, cycles=args.cycles, **opts)
    except ValueError as exc:
        raise cmdline.BadInput(str(exc)) from None
    if args.json:
        print(json.dumps(out))
        return cmdline.EXIT_OK
    print(
        f"{sc.name} ({out['engine']}): period {out['period']:.3f} s, section: "
        f"{out['section']}, residual |P(x*) - x*| = {out['residual']:.2e}"
    )
    print("fixed point:")
    for k, v in zip(out["coordinates"], out["fixed_point"]):
        print(f"  {k:10s} {v:+.5f}")
    print(f"Floquet multipliers (eps {out['eps']:g}; |lambda| at eps/4 beside):")
    for (re, im), mod, m4 in zip(out["floquet_multipliers"], out["moduli"], out["moduli_eps4"]):
        print(f"  {re:+.3e} {im:+.3e}j   |{mod:.3e}|   |{m4:.3e}|")
    print(
        "converged (eps and eps/4 agree)"
        if out["converged"]
        else "NOT converged: the multipliers at eps and eps/4 differ; stability not shown"
    )
    print("stable" if out["stable"] else "not stable (some |lambda| >= 1, or not converged)")
    return cmdline.EXIT_OK

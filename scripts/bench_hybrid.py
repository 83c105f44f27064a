"""Real-time factor of the hybrid simulator beside MuJoCo's on the same scenarios.

    python scripts/bench_hybrid.py [--repeats 1] [--scenario NAME ...] [--method DOP853]
                                   [--profile NAME]

For each scenario (``scenarios/NAME.toml``; the stepover run for 5 s, as in issue 5) both
engines run the scenario's closed loop through ``tiltbot_mj.rollout.run(model, scenario,
engine=...)`` with the scenario's controller, in the same process. Reported per engine: wall
time (best of ``--repeats``), real-time factor RTF = simulated time / wall time (> 1: faster
than real time), integrator steps and events of the hybrid run, and the final mode of both.
The controller's own cost (called once per control step) is part of both engines' time.

``--method`` / ``--rtol`` / ``--atol`` pass integrator options to the hybrid engine (default:
its own defaults). A run that ends early (a fall, or an error such as the event limit) is
timed up to its last row: RTF = simulated time reached / wall time, with the reason printed.

``--profile NAME`` runs the hybrid engine on one scenario under cProfile and prints the 25
most expensive functions (cumulative time) instead of the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import cProfile
import platform
import pstats
import sys
import time

import numpy as np

import tiltbot_mj
from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario

SCENARIOS = ("drop_edge", "tilt_push", "stand", "stepover", "walk")
DURATIONS = {"stepover": 5.0}  # issue 5: a 5 s stepover faster than real time


def load(name: str):
    """The scenario ``name`` with the benchmark's duration (the ``--set sim.duration=``
    override of the command line)."""
    over = [f"sim.duration={DURATIONS[name]}"] if name in DURATIONS else []
    return scenario.load(name, over)


def run_once(model, sc, engine, options=None):
    t0 = time.perf_counter()
    try:
        if engine == "hybrid" and options:
            from tiltbot_mj.hybrid import simulator as hybrid
            q0, qd0 = rollout.initial_state(model, sc, seed=0)
            m, _, _ = rollout.prepare_model(model, sc)
            ctrl = rollout.make_controller(m, sc)
            resolved = dataclasses.replace(sc, initial=dataclasses.replace(
                sc.initial, q0=q0.tolist(), qd0=qd0.tolist(), place="as_given", clearance=0.0,
                noise=0.0, noise_qd=0.0))
            log = hybrid.rollout(m, resolved, ctrl, **options)
            if log.incomplete:
                raise rollout.SimulationDiverged(log.error, log)
        else:
            log = rollout.run(model, sc, engine=engine)
        err = ""
    except rollout.SimulationDiverged as exc:
        log, err = exc.log, str(exc)
    return time.perf_counter() - t0, log, err


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1, help="runs per engine; best is reported")
    ap.add_argument("--scenario", action="append", help="only this scenario (repeatable)")
    ap.add_argument("--profile", help="profile the hybrid engine on this scenario")
    ap.add_argument("--method", help="hybrid integrator (DOP853, RK45, RK23, or a solve_ivp one)")
    ap.add_argument("--rtol", type=float, help="hybrid relative tolerance")
    ap.add_argument("--atol", type=float, help="hybrid absolute tolerance")
    args = ap.parse_args(argv)
    options = {k: getattr(args, k) for k in ("method", "rtol", "atol")
               if getattr(args, k) is not None}
    model = tiltbot_mj.load_model()

    if args.profile:
        sc = load(args.profile)
        run_once(model, sc, "hybrid", options)  # warm-up (imports, first calls)
        prof = cProfile.Profile()
        prof.enable()
        wall, log, err = run_once(model, sc, "hybrid", options)
        prof.disable()
        print(f"{args.profile}: {sc.sim.duration:g} s simulated in {wall:.2f} s "
              f"(RTF {sc.sim.duration / wall:.2f}; profiler overhead included) {err}")
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
        return 0

    print(f"# python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.processor() or platform.machine()}; hybrid options {options or 'default'}")
    print(f"{'scenario':10s} {'sim s':>6s} | {'hybrid wall s':>13s} {'RTF':>7s} {'steps':>6s} "
          f"{'events':>6s} {'z_end':>5s} | {'mujoco wall s':>13s} {'RTF':>7s} {'z_end':>5s}")
    names = args.scenario or SCENARIOS
    ok = True
    for name in names:
        sc = load(name)
        dur = float(sc.sim.duration)
        res = {}
        for engine in ("hybrid", "mujoco"):
            best = None
            for _ in range(max(1, args.repeats)):
                wall, log, err = run_once(model, sc, engine, options)
                if best is None or wall < best[0]:
                    best = (wall, log, err)
            res[engine] = best
        (wh, lh, eh), (wm, lm, em) = res["hybrid"], res["mujoco"]
        simh = float(lh.t[-1]) if len(lh.t) else 0.0
        simm = float(lm.t[-1]) if len(lm.t) else 0.0
        print(f"{name:10s} {dur:6.2f} | {wh:13.3f} {simh / wh:7.2f} {lh.steps:6d} "
              f"{len(lh.events or []):6d} {int(lh.z[-1]):5d} | {wm:13.3f} {simm / wm:7.2f} "
              f"{int(lm.z[-1]):5d}")
        for eng, e, lg in (("hybrid", eh, lh), ("mujoco", em, lm)):
            if e:
                print(f"  {eng}: ended at t = {float(lg.t[-1]):.3f} s: {e}")
            elif lg.fell:
                print(f"  {eng}: fell at t = {lg.fall_time:.3f} s")
        if name == "stepover" and simh / wh <= 1.0:
            ok = False
    if not ok:
        print("the hybrid stepover is slower than real time", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

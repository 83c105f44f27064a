"""Convergence of the walk's Floquet multipliers over the finite-difference step.

    python research/analyze_convergence.py [--eps 1e-3,1e-4,...] [--cycles 4] [--phase 0.13]

Hybrid engine, stroboscopic section (tiltbot_mj.analyze): from the section state after
``--cycles`` periods of the scenario's own rollout, the Jacobian of the return map by
structure-keeping differences (tiltbot_mj.analyze.structured_jacobian) at each eps; prints the
moduli per eps, the kinds of difference used, and the largest relative change of the Jacobian
between neighbouring eps. A measurement, not a test.
"""

import argparse
import time

import numpy as np

from tiltbot_mj import load_model
from tiltbot_mj.sim import rollout, scenario
from tiltbot_mj.studies import analyze, stroboscopic


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default="walk")
    p.add_argument("--eps", default="1e-3,2.5e-4,1e-4,2.5e-5,1e-5,2.5e-6,1e-6,2.5e-7,1e-7")
    p.add_argument("--cycles", type=int, default=analyze.HYBRID_CYCLES)
    p.add_argument("--phase", type=float, default=analyze.PHASE)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--x", help="start from this .npy section state instead of the rollout")
    a = p.parse_args()
    m = load_model()
    sc = scenario.load(a.scenario, a.set)
    sm = analyze.StroboscopicMap(m, sc, a.phase, cycle=a.cycles)
    if a.x:
        x = np.load(a.x)
    else:
        log = rollout.run(m, stroboscopic.with_duration(sc, sm.t_s + 0.01), engine="hybrid")
        k = int(round(sm.t_s / sm.dt))
        x = np.concatenate([log.q[k, 3:], log.qd[k, 3:]])
    fx, s0 = sm.evaluate(x)
    print(f"section t_s = {sm.t_s:.3f} s, |P(x) - x| = {np.linalg.norm(fx - x):.3e}")
    prev = None
    for eps in [float(v) for v in a.eps.split(",")]:
        t0 = time.perf_counter()
        J, kinds = analyze.structured_jacobian(sm.evaluate, x, eps, s0, 2)
        ok = np.all(np.isfinite(J))
        lam = analyze.floquet_multipliers(J) if ok else np.full(10, np.nan)
        kc = {k: kinds.count(k) for k in sorted(set(kinds))}
        ch = (np.abs(J - prev).max() / np.abs(J).max()) if prev is not None and ok else np.nan
        print(
            f"eps {eps:.1e}  |lambda| "
            + " ".join(f"{v:.3e}" for v in np.abs(lam)[:4])
            + f"  dJ/J {ch:.1e}  {kc}  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        prev = J if ok else None


if __name__ == "__main__":
    main()

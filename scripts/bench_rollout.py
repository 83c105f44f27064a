"""Cost of the rollout loop per physics step beside a bare ``mj_step`` loop.

Usage: python scripts/bench_rollout.py [SCENARIO] [--repeat 3]

Three timings over the same number of physics steps of the same model and timestep:
  bare       ``mj_step`` with ctrl held at zero;
  loop       ``tiltbot_mj.rollout.run`` with a controller that returns zeros (the loop itself:
             mj_step1/mj_step2, mj_rnePostConstraint, classification, measured ZMP, logging);
  closed     ``tiltbot_mj.rollout.run`` with the scenario's Controller (the full closed loop).
Goal (issue 7): closed <= 3x bare per physics step.
"""

import argparse
import time
import types

import tiltbot_mj
import mujoco
import numpy as np

from tiltbot_mj.sim import rollout
from tiltbot_mj.sim import scenario


class _Zero:
    """Controller stand-in that applies no torque (isolates the loop's own cost)."""

    def __init__(self):
        self.last = types.SimpleNamespace(filter_active=False, saturated=False,
                                          bounds=np.full(2, np.nan))
        self._tau = np.zeros(5)

    def step(self, t, data, z):
        return self._tau


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="stand")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    model = tiltbot_mj.load_model()
    sc = scenario.load(a.scenario)
    m, cdt, nstep = rollout.prepare_model(model, sc)

    def bare(steps):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = rollout.initial_state(m, sc)
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        return time.perf_counter() - t0

    def loop(controller):
        log = rollout.run(model, sc, controller=controller)
        return log.sim_wall_s, max(log.steps, 1)

    closed = min((loop(None) for _ in range(a.repeat)), key=lambda r: r[0])
    steps = closed[1]
    zero = min((loop(_Zero()) for _ in range(a.repeat)), key=lambda r: r[0])
    tb = min(bare(steps) for _ in range(a.repeat))
    per = lambda s, n: 1e6 * s / n  # noqa: E731
    print(f"{a.scenario}: timestep {m.opt.timestep:g} s, control_dt {cdt:g} s")
    print(f"bare mj_step:      {per(tb, steps):7.1f} us/step ({steps} steps)")
    print(f"loop, zero torque: {per(*zero):7.1f} us/step  ratio {per(*zero) / per(tb, steps):.2f}"
          f"  ({zero[1]} steps; a fall ends it early)")
    print(f"closed loop:       {per(*closed):7.1f} us/step  ratio {per(*closed) / per(tb, steps):.2f}"
          f"  (goal <= 3)")
    print(f"real-time factor of the closed loop: {steps * m.opt.timestep / closed[0]:.1f}x")


if __name__ == "__main__":
    main()

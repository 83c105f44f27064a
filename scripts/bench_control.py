"""Cost of the closed loop per physics step, beside a bare mj_step loop of the same model.

The closed loop is what a rollout does at each control step: mj_step1, Controller.step
(computed torque + ZMP filter), mj_step2, mj_rnePostConstraint, contact classification and the
measured ZMP; between control steps the torque is held and the physics runs on with
mj_step(nstep = N - 1). The robot stands on the reference foot and sways (filter active part of
the time), as in the ``stand`` scenario.

    python scripts/bench_control.py [--steps 20000] [--every 1 2 5 10]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import tiltbot_mj
from tiltbot_mj.contact.classifier import ContactClassifier
from tiltbot_mj.control.controller import Controller
from tiltbot_mj.control.trajectories import CosineTrajectory
from tiltbot_mj.contact.zmp import ZmpMeter

OFFSET = np.array([0.0, 0.2, -0.4, 0.2, 0.0])
AMPLITUDE = np.array([0.0, 0.0, 0.08, 0.0, 0.0])


def initial(model, data):
    mujoco.mj_resetData(model, data)
    data.qpos[3:] = OFFSET + AMPLITUDE
    data.qpos[1] = -2.5e-4
    mujoco.mj_forward(model, data)


def bare(model, data, steps):
    initial(model, data)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / steps


def closed(model, data, steps, every):
    initial(model, data)
    traj = CosineTrajectory(OFFSET, AMPLITUDE, 2.0, 0.0, t_start=0.1)
    ctrl = Controller(model, traj)
    classifier = ContactClassifier(model)
    meter = ZmpMeter(model, classifier)
    z = classifier.classify(data).z
    step1, step2, post = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_rnePostConstraint
    mj_step = mujoco.mj_step
    rest = every - 1
    ctrl_buf = data.ctrl
    active = 0
    n = steps // every
    t0 = time.perf_counter()
    for _ in range(n):
        step1(model, data)
        ctrl_buf[:] = ctrl.step(data.time, data, z)
        step2(model, data)
        post(model, data)
        state = classifier.classify(data)
        z = state.z
        meter.measure(data, state)
        active += ctrl.last.filter_active
        if rest:
            mj_step(model, data, rest)
    dt = (time.perf_counter() - t0) / (n * every)
    return dt, active / n, z


def parts(model, data, calls=5000):
    """Per-call cost (s) of the pieces of one control step, on a standing state."""
    initial(model, data)
    for _ in range(200):
        mujoco.mj_step(model, data)
    traj = CosineTrajectory(OFFSET, AMPLITUDE, 2.0, 0.0)
    ctrl = Controller(model, traj)
    classifier = ContactClassifier(model)
    meter = ZmpMeter(model, classifier)
    state = classifier.classify(data)
    items = {
        "trajectory(t)": lambda: traj(0.3),
        "Controller.step (z = 2, incl. trajectory)": lambda: ctrl.step(0.3, data, 2),
        "ContactClassifier.classify": lambda: classifier.classify(data),
        "mj_rnePostConstraint": lambda: mujoco.mj_rnePostConstraint(model, data),
        "ZmpMeter.measure (given the state)": lambda: meter.measure(data, state),
    }
    out = {}
    for name, fn in items.items():
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out[name] = (time.perf_counter() - t0) / calls
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="physics steps per measurement")
    ap.add_argument("--every", type=int, nargs="+", default=[1, 2, 5, 10],
                    help="control every N physics steps")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = ap.parse_args()
    model = tiltbot_mj.load_model()
    data = mujoco.MjData(model)
    print(f"mujoco {mujoco.__version__}, timestep {model.opt.timestep * 1e3:g} ms, "
          f"{args.steps} physics steps, best of {args.repeat}")
    t_bare = min(bare(model, data, args.steps) for _ in range(args.repeat))
    print(f"bare mj_step loop:                 {t_bare * 1e6:7.2f} us / physics step")
    for name, t in parts(model, data).items():
        print(f"  part: {name:43s} {t * 1e6:7.2f} us / call")
    for every in args.every:
        runs = [closed(model, data, args.steps, every) for _ in range(args.repeat)]
        t, frac, z = min(runs, key=lambda r: r[0])
        print(f"closed loop, control every {every:2d}:     {t * 1e6:7.2f} us / physics step  "
              f"ratio {t / t_bare:5.2f}x  (filter active {frac:.0%} of control steps, "
              f"final z = {z})")


if __name__ == "__main__":
    main()

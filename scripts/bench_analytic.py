"""Cost of one mass matrix + bias (M, N + G) evaluation: analytic model beside MuJoCo.

    python scripts/bench_analytic.py [--calls 20000] [--repeats 5]

Measured in one run on the same random states, best of ``--repeats`` passes (microseconds
per call, each call starting from a new state (q, qd)):

  analytic            am.mass_matrix(q) + am.bias(q, qd)  (input checks and numpy output)
  mujoco minimal      qpos/qvel <- state; mj_kinematics, mj_comPos, mj_crb, mj_fullM,
                      mj_comVel, mj_rne(flg_acc=0): the cheapest MuJoCo 4 sequence that gives
                      the dense M and qfrc_bias (checked equal to mj_forward's below)
  mujoco fwdPos+Vel   qpos/qvel <- state; mj_fwdPosition, mj_fwdVelocity, mj_fullM (includes
                      collision detection and the constraint set-up that a step needs)
  mujoco forward      qpos/qvel <- state; mj_forward, mj_fullM (the whole forward pass)
"""

from __future__ import annotations

import argparse
import platform
import time

import mujoco
import numpy as np

import tiltbot_mj
from tiltbot_mj.model.analytic import AnalyticModel


def best_us(fn, states, repeats):
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for q, qd in states:
            fn(q, qd)
        best = min(best, (time.perf_counter() - t0) / len(states))
    return best * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="states per pass")
    ap.add_argument("--repeats", type=int, default=5, help="passes; the best one is reported")
    args = ap.parse_args(argv)

    model = tiltbot_mj.load_model()
    data = mujoco.MjData(model)
    am = AnalyticModel.from_mjmodel(model)
    rng = np.random.default_rng(0)
    qs = rng.uniform(-np.pi, np.pi, (args.calls, 8))
    qds = rng.uniform(-10, 10, (args.calls, 8))
    states = list(zip(qs, qds))          # rows are float64 arrays of shape (8,)
    full = np.zeros((8, 8))
    bias = np.zeros(8)

    def analytic(q, qd):
        am.mass_matrix(q)
        am.bias(q, qd)

    def mj_minimal(q, qd):
        data.qpos[:] = q
        data.qvel[:] = qd
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_crb(model, data)
        mujoco.mj_fullM(model, data, full)
        mujoco.mj_comVel(model, data)
        mujoco.mj_rne(model, data, 0, bias)

    def mj_fwd_pos_vel(q, qd):
        data.qpos[:] = q
        data.qvel[:] = qd
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fwdVelocity(model, data)
        mujoco.mj_fullM(model, data, full)

    def mj_forward(q, qd):
        data.qpos[:] = q
        data.qvel[:] = qd
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)

    # the sequences compute the same numbers (and the analytic model agrees with them)
    ref = mujoco.MjData(model)
    for q, qd in states[:50]:
        ref.qpos[:], ref.qvel[:] = q, qd
        mujoco.mj_forward(model, ref)
        m_ref = np.zeros((8, 8))
        mujoco.mj_fullM(model, ref, m_ref)
        mj_minimal(q, qd)
        assert np.array_equal(full, m_ref) and np.array_equal(bias, ref.qfrc_bias)
        assert np.allclose(am.mass_matrix(q), m_ref, rtol=0, atol=1e-12)
        assert np.allclose(am.bias(q, qd), ref.qfrc_bias, rtol=0, atol=1e-10)

    rows = [("analytic (mass_matrix + bias)", best_us(analytic, states, args.repeats)),
            ("mujoco minimal (kin, comPos, crb, fullM, comVel, rne)",
             best_us(mj_minimal, states, args.repeats)),
            ("mujoco fwdPosition + fwdVelocity + fullM",
             best_us(mj_fwd_pos_vel, states, args.repeats)),
            ("mujoco forward + fullM", best_us(mj_forward, states, args.repeats))]
    t_analytic = rows[0][1]
    print(f"M + N + G per call, best of {args.repeats} x {args.calls} states "
          f"({platform.python_implementation()} {platform.python_version()}, "
          f"mujoco {mujoco.__version__}, {platform.machine()})")
    for name, us in rows:
        print(f"  {name:<56s} {us:7.2f} us   analytic / this = {t_analytic / us:5.2f}")
    print(f"  goal <= 10 us for the analytic model: {'met' if t_analytic <= 10 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

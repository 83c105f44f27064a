"""``tiltbot bench`` (:mod:`tiltbot_mj.studies.bench`) with the row that needs the environments:
the dm_control walk task's overhead per ``env.step`` beside dm_control's own walker."""

from __future__ import annotations

import numpy as np

from tiltbot_mj.studies import bench as _bench
from tiltbot_mj.studies.bench_targets import best_pair

HELP = _bench.HELP
add_arguments = _bench.add_arguments
ACTION_FRACTION = 0.2  # random actions in 20 % of each task's torque range (no blow-up)


def main(args) -> int:
    """``tiltbot bench``: every section, the environments' row included."""
    return _bench.main(args, env_row=row_env_overhead)


def _env_runs(env, physics_steps: int, n: int, seed: int):
    """``(stepped, bare)``: ``n`` steps of random actions (``ACTION_FRACTION`` of the range)
    through ``env.step``, and the same actions replayed through bare ``mj_step``
    (``physics_steps`` per action) from the same start."""
    import mujoco

    spec = env.action_spec()
    rng = np.random.default_rng(seed)
    actions = ACTION_FRACTION * rng.uniform(spec.minimum, spec.maximum, (n,) + spec.shape)
    env.reset()
    phys = env.physics
    m, d = phys.model.ptr, phys.data.ptr
    q0, qd0 = d.qpos.copy(), d.qvel.copy()

    def stepped():
        env.reset()
        d.qpos[:], d.qvel[:] = q0, qd0
        for a in actions:
            env.step(a)

    def bare():
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = q0, qd0
        mujoco.mj_forward(m, d)
        for a in actions:
            d.ctrl[:] = a
            mujoco.mj_step(m, d, physics_steps)

    return stepped, bare


def row_env_overhead(quick: bool) -> dict:
    """Overhead per ``env.step`` of our walk task beside dm_control's walker walk."""
    from dm_control import suite

    from tiltbot_mj.apps import env as tenv

    n = 200 if quick else 2000
    ours = tenv.load("walk")
    walker = suite.load("walker", "walk", task_kwargs={"random": 0})
    runs, best = {}, {}
    for name, e in (("tiltbot_walk", ours), ("walker_walk", walker)):
        sub = int(round(e.control_timestep() / e.physics.model.opt.timestep))
        runs[name] = (sub, *_env_runs(e, sub, n, 0))
        best[name] = (float("inf"), float("inf"))
    for _ in range(3):  # the two tasks alternately, so that a burst of load hits both alike
        for name, (_, stepped, bare) in runs.items():
            t_env, t_bare = best_pair(stepped, bare, 1)
            best[name] = (min(best[name][0], t_env), min(best[name][1], t_bare))
    rows = {}
    for name, (t_env, t_bare) in best.items():
        rows[name] = {
            "step_us": t_env / n * 1e6,
            "physics_us": t_bare / n * 1e6,
            "overhead_us": (t_env - t_bare) / n * 1e6,
            "physics_steps": runs[name][0],
        }
    rows["ratio"] = rows["tiltbot_walk"]["overhead_us"] / rows["walker_walk"]["overhead_us"]
    rows["steps"] = n
    return rows

"""Stepover designs scored over the robustness family, with and without correction, per engine.

    python research/stepover_family.py DESIGNS_JSON [--variants K] [--seed S]
                                       [--engines mujoco,hybrid] [--workers 2]
    python research/stepover_family.py --random N --scale F [--design-seed D] ...

``DESIGNS_JSON``: a list of ``[pose_params, time_params]`` pairs, each updating
``tiltbot_mj.motions.designs.STEPOVER_POSES`` / ``STEPOVER_TIMES`` (``[{}, {}]`` is the
shipped design). ``--random N --scale F``: N designs with the post-landing parameters
(``shift_time``, ``rise_time``, ``lift_time``, ``osc_time``, ``lam_tall``, ``a_hip``,
``a_knee``, ``press``) moved by uniform factors in ``1 +- F`` (the first one is the shipped
design). Each design runs over K variants of ``tiltbot robustness``'s ``target`` family
(``studies.robustness.family``, seeded by ``--seed``: the same variants for every design)
in each engine, with and without correction; success is the stepover's rule (``stand-new``:
flat on the new foot over the last 0.5 s, no fall). One JSON line per design:
``{"design": [pose, time], "mujoco": [successes with, successes without], ...}`` out of K.
A run that diverges or raises counts as a failure.
"""

import argparse
import copy
import json
import multiprocessing

import numpy as np

POST_LANDING_TIMES = ("shift_time", "rise_time", "lift_time", "osc_time")
POST_LANDING_POSES = ("lam_tall", "a_hip", "a_knee", "press")


def run_one(job) -> bool:
    """One variant of one design in one engine: did it succeed?"""
    from tiltbot_mj.model import load_model
    from tiltbot_mj.sim import rollout
    from tiltbot_mj.sim import scenario as scn
    from tiltbot_mj.studies.robustness import success

    data, assignments, seed, correction, engine = job
    d = copy.deepcopy(data)
    for a in [*assignments, f"control.correction={'true' if correction else 'false'}"]:
        scn.apply_override(d, a)
    try:
        log = rollout.run(load_model(), scn.from_dict(d), seed=seed, engine=engine)
    except (rollout.SimulationDiverged, ValueError):
        return False
    return bool(success(log, "stand-new"))


def random_designs(n: int, scale: float, seed: int) -> list:
    """The shipped design, then ``n - 1`` with the post-landing parameters moved."""
    from tiltbot_mj.motions import designs

    rng = np.random.default_rng(seed)
    out = [[{}, {}]]
    for _ in range(n - 1):
        time = {
            k: round(designs.STEPOVER_HOPPING["times"][k] * (1 + scale * rng.uniform(-1, 1)), 4)
            for k in POST_LANDING_TIMES
        }
        pose = {
            k: round(designs.STEPOVER_HOPPING["poses"][k] * (1 + scale * rng.uniform(-1, 1)), 4)
            for k in POST_LANDING_POSES
        }
        out.append([pose, time])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("designs", nargs="?", help="JSON list of [pose_params, time_params]")
    ap.add_argument("--random", type=int, help="N random post-landing designs")
    ap.add_argument("--scale", type=float, default=0.12)
    ap.add_argument("--design-seed", type=int, default=1)
    ap.add_argument("--variants", type=int, default=20)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--engines", default="mujoco,hybrid")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    if (a.designs is None) == (a.random is None):
        ap.error("give DESIGNS_JSON or --random N")

    from tiltbot_mj.motions import designs
    from tiltbot_mj.studies import robustness

    specs = json.loads(a.designs) if a.designs else random_designs(a.random, a.scale, a.design_seed)
    fam = robustness.family("target", 2.0)
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        for pose, time in specs:
            data = designs.stepover_dict(pose, time, design=designs.STEPOVER_HOPPING)
            variants = robustness.variant_assignments(
                fam, a.variants, a.seed, data["sim"]["duration"]
            )
            row = {"design": [pose, time], "variants": a.variants, "seed": a.seed}
            for engine in a.engines.split(","):
                jobs = [(data, v, s, c, engine) for v, s in variants for c in (True, False)]
                ok = pool.map(run_one, jobs)
                row[engine] = [
                    sum(o for o, j in zip(ok, jobs) if j[3]),
                    sum(o for o, j in zip(ok, jobs) if not j[3]),
                ]
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

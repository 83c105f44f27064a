"""Stepover designs after the landing that plan no take-off, and whether the filter's contrast
survives them (docs/motions.md, "What a plan asks of the ground").

    python research/stepover_tail_search.py [--n 200] [--seed 1] [--workers 2]

Each design is the hopping stepover shipped before (``scenarios/stepover_hopping.toml``) with the legs 5-11 (the weight
shift, the old foot's lift and rise, its swing; legs 10 and 11 the same duration) drawn from
``BOX``, the swing's key poses 10 and 11 moved away from pose 9 by the factor ``A`` and the
filter's margin drawn too. Its plan is read first (:mod:`tiltbot_mj.motions.feasibility`, the
opposite foot held, legs 7-11); a design whose least load there is below ``MIN_LOAD`` of the
weight is not simulated. The others run at the model's defaults in both engines, with and
without correction. Prints one JSON line per design (``kept``: stands on the new foot with
correction and not without, in both engines, with no flight longer than 10 ms after 2.9 s in
the corrected runs) and a summary. About 4 minutes on two cores.
"""

import argparse
import collections
import json
import multiprocessing

import numpy as np

BOX = {
    "5": (0.15, 0.35),
    "6": (0.12, 0.35),
    "7": (0.12, 0.30),
    "8": (0.2, 0.5),
    "9": (0.25, 0.6),
    "10": (0.4, 1.0),
    "A": (0.8, 2.5),
    "margin": (0.015, 0.03),
}
MIN_LOAD = 0.3  # the least load (of the weight) in legs 7-11 of a simulated design
_MODEL = None


def overrides(p: dict) -> list[str]:
    """The ``--set`` assignments of design ``p`` (module docstring)."""
    from tiltbot_mj.sim import scenario

    base = scenario.load("stepover_hopping")
    poses = np.array(base.trajectory.poses, float)
    dur = list(base.trajectory.durations)
    for k in ("5", "6", "7", "8", "9"):
        dur[int(k)] = p[k]
    dur[10] = dur[11] = p["10"]
    for k in (10, 11):
        poses[k] = poses[9] + p["A"] * (poses[k] - poses[9])
    poses[12] = poses[10]
    duration = 0.2 + sum(dur[:10]) + 1.38
    return [
        f"trajectory.durations={dur}",
        f"trajectory.poses={poses.tolist()}",
        f"sim.duration={duration:.3f}",
        f"control.margin={p['margin']}",
    ]


def evaluate(p: dict) -> dict:
    """The plan's least load in legs 7-11 and, above ``MIN_LOAD``, the four runs."""
    global _MODEL
    from tiltbot_mj import load_model
    from tiltbot_mj.motions import feasibility
    from tiltbot_mj.sim import rollout, scenario

    if _MODEL is None:
        _MODEL = load_model()
    ov = overrides(p)
    sc = scenario.load("stepover_hopping", ov)
    rows = feasibility.leg_table(_MODEL, sc.trajectory_obj(), samples=41)[7:12]
    out = {"least_load": round(min(r["opp"]["min_load"] for r in rows), 3)}
    if out["least_load"] < MIN_LOAD:
        return out
    for engine in ("mujoco", "hybrid"):
        for corr in (True, False):
            s = scenario.load("stepover_hopping", ov + [f"control.correction={str(corr).lower()}"])
            log = rollout.run(_MODEL, s, engine=engine)
            t, z = np.asarray(log.t), np.asarray(log.z)
            key = f"{engine}/{'corr' if corr else 'no-corr'}"
            out[key] = f"fell {log.fall_time:.2f}" if log.fell else f"z{int(z[-1])}"
            out[key + "/flight_s"] = round(float(np.sum(z[t > 2.9] == 0) * (t[1] - t[0])), 3)
    stands = [
        out[f"{e}/corr"] == "z5" and out[f"{e}/corr/flight_s"] < 0.01 for e in ("mujoco", "hybrid")
    ]
    fails = [out[f"{e}/no-corr"] != "z5" for e in ("mujoco", "hybrid")]
    out["kept"] = all(stands) and all(fails)
    return out


def _job(p):
    return p, evaluate(p)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    draws = [{k: round(float(rng.uniform(*v)), 4) for k, v in BOX.items()} for _ in range(a.n)]
    counts = collections.Counter()
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        for p, r in pool.imap(_job, draws):
            print(json.dumps({"params": p, **r}), flush=True)
            counts["simulated" if "kept" in r else "take-off planned"] += 1
            counts["kept"] += bool(r.get("kept"))
    print(dict(counts), flush=True)


if __name__ == "__main__":
    main()

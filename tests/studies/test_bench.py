"""Smoke test of ``tiltbot bench --json --quick`` (no timing asserts: speed is for the bench)."""

import json
import subprocess
import sys

import pytest

SECTIONS = (
    "machine",
    "closed_loop",
    "analytic",
    "hybrid",
    "control",
    "engines",
    "render",
    "sweep",
    "targets",
    "goals",
)


@pytest.mark.slow
def test_bench_quick_json_runs_and_prints_every_section():
    out = subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", "bench", "--json", "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert set(SECTIONS) <= set(r)
    for name in SECTIONS[1:-1]:
        assert not (set(r[name]) == {"error"}), (name, r[name])
    cl = r["closed_loop"]
    for key in (
        "ratio",
        "steps_per_s",
        "bare_steps_per_s",
        "realtime_factor",
        "closed_us_per_step",
        "bare_us_per_step",
    ):
        assert cl[key] > 0, key
    # The bare loop ran as many physics steps as the closed loop: one step per timestep.
    assert cl["physics_steps"] == round(cl["simulated_s"] / cl["timestep"])
    assert abs(cl["ratio"] - cl["closed_us_per_step"] / cl["bare_us_per_step"]) < 1e-9 * cl["ratio"]
    assert cl["loop_us_per_step"] > 0
    assert abs(cl["loop_ratio"] - cl["loop_us_per_step"] / cl["bare_us_per_step"]) < 1e-9
    if r["analytic"]["available"]:
        assert r["analytic"]["agree"] is True  # both sides computed the same M and N + G
        assert r["analytic"]["mujoco_forward_us"] > 0 and r["analytic"]["mujoco_fwd_pos_vel_us"] > 0
    ctl = r["control"]
    assert set(ctl["parts_us"]) == {
        "trajectory",
        "controller_step",
        "classify",
        "rne_post_constraint",
        "zmp_measure",
    }
    assert set(ctl["every"]) == {"1", "2", "5", "10"}
    for v in ctl["every"].values():
        assert abs(v["ratio"] - v["us_per_step"] / ctl["bare_us_per_step"]) < 1e-9 * v["ratio"]
        assert 0.0 <= v["filter_active"] <= 1.0
    for row in r["engines"].values():
        for engine in ("hybrid", "mujoco"):
            e = row[engine]
            assert e["simulated_s"] <= row["duration_s"] + 1e-9 and e["wall_s"] > 0
    sw = r["sweep"]
    assert abs(sw["speedup"] - sw["elapsed_s_1"] / sw["elapsed_s_2"]) < 1e-9 * sw["speedup"]
    assert set(r["goals"]) == {"closed_loop_ratio", "stepover_realtime_factor", "sweep_speedup"}
    t = r["targets"]
    assert set(t) == {
        "hybrid_walk",
        "analyze_walk",
        "analytic",
        "closed_loop",
        "env_overhead",
        "sweep",
    }
    hw = t["hybrid_walk"]
    assert abs(hw["ratio"] - hw["hybrid_s"] / hw["bare_s"]) < 1e-9 * hw["ratio"]
    assert hw["target"] is (hw["ratio"] <= 10.0)
    assert t["analytic"]["agree"] is True  # Pinocchio and the analytic model: the same M, N + G
    assert t["closed_loop"]["ratio"] == cl["ratio"]
    env = t["env_overhead"]
    for task in ("tiltbot_walk", "walker_walk"):
        e = env[task]
        assert abs(e["overhead_us"] - (e["step_us"] - e["physics_us"])) < 1e-6 * e["step_us"]
    assert env["tiltbot_walk"]["physics_steps"] == 5 and env["walker_walk"]["physics_steps"] == 10
    assert abs(t["sweep"]["ratio"] - t["sweep"]["elapsed_s_1"] / t["sweep"]["elapsed_s_2"]) < 1e-9
    sw = t["sweep"]
    assert sw["machine_ratio"] > 0  # the machine's own scaling, measured in the same rounds
    assert abs(sw["of_machine"] - sw["ratio"] / sw["machine_ratio"]) < 1e-9 * sw["of_machine"]

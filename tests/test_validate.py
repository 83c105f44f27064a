"""MuJoCo vs hybrid agreement on the validation scenarios (issue 5's acceptance criteria).

Tolerances: the mode sequences must be identical after removing MuJoCo's contact flicker
(< 3 ms) and short double support (< 20 ms); transitions within 5 ms (MuJoCo's soft contact,
time constant 4 ms, and its 1 ms sampling shift a touchdown by a few ms); alpha within
0.01 rad RMS (the soft contact's sub-millimetre penetration over a 0.2 m foot gives ~1e-3 rad,
and MuJoCo's first-order integrator another ~1e-3 rad over a flight).
"""

import math

import numpy as np
import pytest

import tiltbot_mj
from tiltbot_mj import validate


@pytest.fixture(scope="module")
def results():
    # The contact-transition cases (the motions have their own test below).
    return {r["name"]: r for r in validate.validate(tiltbot_mj.load_model(),
                                                    validate.CASE_NAMES)["scenarios"]}


@pytest.mark.parametrize("name", validate.CASE_NAMES)
def test_engines_agree(results, name):
    r = results[name]
    assert r["hybrid_error"] == ""
    assert r["modes_mujoco"] == r["modes_hybrid"], (r["transitions_mujoco"],
                                                    r["transitions_hybrid"])
    assert r["max_transition_gap_s"] <= 0.005
    assert r["alpha_rms"] <= 0.01
    assert r["fell_mujoco"] == r["fell_hybrid"]


def test_cases_contain_their_transitions(results):
    # Each case exercises what it is for (so an agreement cannot come from doing nothing).
    assert results["flight"]["modes_hybrid"] == [0]
    assert results["drop_flat"]["modes_hybrid"][:2] == [0, 2]
    assert results["drop_edge"]["modes_hybrid"][:2] == [0, 3]
    assert results["tilt_push"]["modes_hybrid"][:2] == [2, 3]


def test_segments_filters_flicker_and_short_double_support():
    t = [i * 0.001 for i in range(40)]
    z = [0] * 10 + [3] * 2 + [0] * 3 + [-1] * 10 + [5] * 15
    # [3]*2 is flicker (2 ms), the 10 ms double support an exchange: both merge forward.
    # The 3 ms flight after the flicker is kept but merges with the flight before it.
    seg = validate.segments(t, z)
    assert [zz for _, zz in seg] == [0, 5] and seg[1][0] == pytest.approx(0.015)
    assert [zz for _, zz in validate.segments(t, z, flicker=0, double_support=0)] == \
        [0, 3, 0, -1, 5]


def test_main_json(capsys):
    assert validate.main(["--json", "--case", "flight"]) == 0
    out = capsys.readouterr().out
    import json
    row = json.loads(out)["scenarios"][0]
    for key in ("name", "modes_mujoco", "modes_hybrid", "max_transition_gap_s", "alpha_rms",
                "q_rms", "zmp_rms", "energy_mujoco_final", "energy_hybrid_final"):
        assert key in row


def test_hybrid_segments_use_the_same_filter_as_mujoco():
    # A hybrid run with an exchange of stance feet through 5 ms of double support and a
    # 30 ms double support later: the first merges into the next mode, the second stays.
    class Traj:
        t = [i * 0.001 for i in range(201)]

        def modes(self):
            return [[0.0, 2], [0.050, -1], [0.055, 5], [0.100, -1], [0.130, 2]]

    seg = validate.hybrid_segments(Traj())
    assert [z for _, z in seg] == [2, 5, -1, 2]
    assert seg[1][0] == pytest.approx(0.050) and seg[2][0] == pytest.approx(0.100)
    assert [z for _, z in validate.hybrid_segments(Traj(), double_support=0)] == [2, -1, 5, -1, 2]


def test_motion_cases_run_in_both_engines():
    # The stepover and the walk (scenario files tuned elsewhere) go through the harness:
    # both engines run them and the comparison is reported (agreement is measured, not
    # asserted here, since the motions are still being tuned).
    res = validate.validate(tiltbot_mj.load_model(), ["stepover", "walk"],
                            durations={"stepover": 3.0, "walk": 1.5})
    rows = {r["name"]: r for r in res["scenarios"]}
    assert set(rows) == {"stepover", "walk"}
    for r in rows.values():
        assert r["hybrid_error"] == "", r["hybrid_error"]
        assert r["modes_mujoco"][0] == r["modes_hybrid"][0] == 2  # both start on the ref foot
        assert r["rows_compared"] > 1000 and math.isfinite(r["alpha_rms"])


def test_stepover_agrees_over_its_comparison_window():
    # The stepover up to its landing on the new foot (validate.CASE_DURATIONS): the swing
    # foot's grazing touch, the tilt about the reference foot's left edge and the flight. At
    # the landing MuJoCo's sole first touches flat for a few ms (its penetration relaxing)
    # where the rigid model lands on the left edge directly, and from there the engines part
    # (validate.py; scripts/stepover_divergence.py).
    model = tiltbot_mj.load_model()
    am, _ = validate.dynamics_model(model)
    window = validate.CASE_DURATIONS["stepover"]
    res = validate.validate(model, ["stepover"], am=am)["scenarios"][0]
    assert res["rows_compared"] == int(round(window / 0.001)) + 1
    assert res["hybrid_error"] == ""
    assert res["modes_hybrid"][-2:] == [3, 0]  # the window holds the tilt and the flight
    assert res["modes_mujoco"] == res["modes_hybrid"], (res["transitions_mujoco"],
                                                        res["transitions_hybrid"])
    gaps = np.abs(np.subtract(res["transitions_mujoco"], res["transitions_hybrid"]))
    # the tilt onset and the lift-off within the 5 ms; the grazing touch (its start
    # and end) within 15 ms: MuJoCo's heel touches within 3 ms of the rigid model's but
    # bounces 0.3 mm off its soft contact and comes down with both edges ~12 ms later
    assert np.all(gaps[:2] <= 0.015) and np.all(gaps[2:] <= 0.005), gaps
    assert res["alpha_rms"] <= 0.01
    assert not res["fell_mujoco"] and not res["fell_hybrid"]
    # the window ends in the flight, before the landing on the new foot
    tr = res["transitions_hybrid"]
    assert tr[-1] < window and res["modes_hybrid"][-1] == 0


def _cli(*args):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "tiltbot_mj", "validate", *args],
                          capture_output=True, text=True, timeout=120)


def test_command_line_json():
    p = _cli("--json", "--case", "drop_flat")
    assert p.returncode == 0, p.stderr
    import json
    rows = json.loads(p.stdout)["scenarios"]
    assert [r["name"] for r in rows] == ["drop_flat"]
    r = rows[0]
    for key in ("name", "modes_mujoco", "modes_hybrid", "max_transition_gap_s", "alpha_rms"):
        assert key in r
    # The two engines, independently: a drop lands flat in both.
    assert r["modes_mujoco"] == r["modes_hybrid"] == [0, 2]


@pytest.mark.parametrize("args, word", [(("--case", "nope"), "unknown case"),
                                        (("--timestep", "0"), "--timestep"),
                                        (("--timestep", "-0.001"), "--timestep"),
                                        (("--timeconst", "nan"), "--timeconst"),
                                        (("--timestep", "abc"), "--timestep")])
def test_command_line_bad_input(args, word):
    p = _cli(*args)
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], p.stderr

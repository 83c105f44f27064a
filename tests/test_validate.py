"""MuJoCo vs hybrid agreement on the validation scenarios (issue 5's acceptance criteria).

Tolerances: the mode sequences must be identical after removing MuJoCo's contact flicker
(< 3 ms) and short double support (< 20 ms); transitions within 5 ms (MuJoCo's soft contact,
time constant 4 ms, and its 1 ms sampling shift a touchdown by a few ms); alpha within
0.01 rad RMS (the soft contact's sub-millimetre penetration over a 0.2 m foot gives ~1e-3 rad,
and MuJoCo's first-order integrator another ~1e-3 rad over a flight).
"""

import math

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


def _is_subsequence(short, long):
    it = iter(long)
    return all(any(x == y for y in it) for x in short)


def test_stepover_agrees_over_its_comparison_window():
    # The stepover up to its second touchdown (validate.CASE_DURATIONS: from there the closed
    # chain of both feet has no unique Coulomb solution and MuJoCo disagrees with itself across
    # timestep, solref and friction by more than the tolerance; scripts/stepover_divergence.py).
    # The window holds the dynamic part of the motion: the tilt about the left edge, the flight
    # and the landing on the new foot's edge.
    model = tiltbot_mj.load_model()
    am, _ = validate.dynamics_model(model)
    window = validate.CASE_DURATIONS["stepover"]
    assert 2.795 < window < 2.806  # after the edge landing, before the second touchdown
    # The stiffest stable MuJoCo contact at 1 ms (time constant 2 timesteps) is the nearest
    # to rigid: there the sequences are identical.
    stiff = validate.validate(model, ["stepover"], timeconst=0.002, am=am)["scenarios"][0]
    assert stiff["rows_compared"] == int(round(window / 0.001)) + 1
    assert stiff["hybrid_error"] == ""
    assert stiff["modes_hybrid"] == [2, 3, 0, 6]
    assert stiff["modes_mujoco"] == stiff["modes_hybrid"], (stiff["transitions_mujoco"],
                                                            stiff["transitions_hybrid"])
    assert stiff["max_transition_gap_s"] <= 0.005
    assert stiff["alpha_rms"] <= 0.01
    # With the model's softer default contact (4 ms) alpha agrees as well; MuJoCo only adds
    # modes of its own (a grazing touch held by the 0.3 mm penetration, a flat landing held
    # while the landed edge's penetration relaxes), the hybrid's sequence is inside its own.
    soft = validate.validate(model, ["stepover"], am=am)["scenarios"][0]
    assert soft["alpha_rms"] <= 0.01
    assert _is_subsequence(soft["modes_hybrid"], soft["modes_mujoco"])
    assert not soft["fell_mujoco"] and not soft["fell_hybrid"]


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

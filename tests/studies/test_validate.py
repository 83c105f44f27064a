"""MuJoCo vs hybrid agreement on the validation scenarios (the agreement criteria of docs/validation.md).

Tolerances: the mode sequences must be identical after removing MuJoCo's contact flicker
(< 3 ms) and short double support (< 20 ms); transitions within 5 ms (MuJoCo's soft contact,
time constant 4 ms, shifts a transition by a few ms; its touchdowns are located between the
1 ms rows by the edge heights); alpha within
0.01 rad RMS (the soft contact's sub-millimetre penetration over a 0.2 m foot gives ~1e-3 rad,
and MuJoCo's first-order integrator another ~1e-3 rad over a flight).
"""

import math

import numpy as np
import pytest

import tiltbot_mj
from tiltbot_mj.sim import scenario
from tiltbot_mj.studies import validate


@pytest.fixture(scope="module")
def results():
    # The contact-transition cases (the motions have their own test below).
    return {
        r["name"]: r
        for r in validate.validate(tiltbot_mj.load_model(), validate.CASE_NAMES)["scenarios"]
    }


@pytest.mark.slow
@pytest.mark.parametrize("name", validate.CASE_NAMES)
def test_engines_agree(results, name):
    r = results[name]
    assert r["hybrid_error"] == ""
    assert r["modes_mujoco"] == r["modes_hybrid"], (
        r["transitions_mujoco"],
        r["transitions_hybrid"],
    )
    assert r["max_transition_gap_s"] <= 0.005
    assert r["alpha_rms"] <= 0.01
    assert r["fell_mujoco"] == r["fell_hybrid"]


@pytest.mark.slow
def test_cases_contain_their_transitions(results):
    # Each case exercises what it is for (so an agreement cannot come from doing nothing); a
    # pin of the cases' designed transitions (the first modes each case is built to reach).
    assert results["flight"]["modes_hybrid"] == [0]
    assert results["drop_flat"]["modes_hybrid"][:2] == [0, 2]
    assert results["drop_edge"]["modes_hybrid"][:2] == [0, 3]
    assert results["tilt_push"]["modes_hybrid"][:2] == [2, 3]
    # the soft-gain drop: lands on its left edge, slaps flat and tilts back at once, bounces
    # up (flight) and lands on the edge again, all inside MuJoCo's horizon
    assert results["drop_edge_soft"]["modes_hybrid"][:6] == [0, 3, 2, 3, 0, 3]


def test_segments_filters_flicker_and_short_double_support():
    t = [i * 0.001 for i in range(40)]
    z = [0] * 10 + [3] * 2 + [0] * 3 + [-1] * 10 + [5] * 15
    # [3]*2 is flicker (2 ms), the 10 ms double support an exchange: both merge forward.
    # The 3 ms flight after the flicker is kept but merges with the flight before it.
    seg = validate.segments(t, z)
    assert [zz for _, zz in seg] == [0, 5] and seg[1][0] == pytest.approx(0.015)
    assert [zz for _, zz in validate.segments(t, z, flicker=0, double_support=0)] == [
        0,
        3,
        0,
        -1,
        5,
    ]


def test_segments_locate_a_touchdown_between_rows():
    # An edge coming down at 0.6 m/s reaches the ground at t_c = 12.4 ms, between rows 12 and
    # 13: the mode starting at row 13 (the touchdown) starts at t_c, from the edge heights
    # alone (linear, so exact here); a mode change without an edge crossing (the lift-off at
    # row 36, after 23 ms of double support, the edge rising again) keeps its row time.
    t = np.arange(40) * 0.001
    t_c = 0.0124
    h = np.where(t < 0.036, 0.6 * (t_c - t), 0.001)
    edge_z = np.column_stack([np.full(40, -1e-4), np.full(40, 0.05), h, np.full(40, 0.05)])
    z = np.where(h <= 0, -1, 2)
    z[36:] = 2
    seg = validate.segments(t, z, edge_z=edge_z)
    assert [zz for _, zz in seg] == [2, -1, 2]
    assert seg[1][0] == pytest.approx(t_c, abs=1e-12) and seg[2][0] == t[36]
    # without the heights the touchdown is known to the row only: t[13], 0.6 ms late
    assert validate.segments(t, z)[1][0] == t[13]
    # an edge that is already down (the stance foot's, -0.1 mm) never counts as landing
    assert validate.segments(t, np.full(40, 2), edge_z=edge_z) == [(0.0, 2)]


def test_main_json(capsys):
    import argparse

    parser = argparse.ArgumentParser()
    from tiltbot_mj.studies import validate_cli

    validate_cli.add_arguments(parser)
    assert validate_cli.main(parser.parse_args(["--json", "--case", "flight"])) == 0
    out = capsys.readouterr().out
    import json

    row = json.loads(out)["scenarios"][0]
    for key in (
        "name",
        "modes_mujoco",
        "modes_hybrid",
        "max_transition_gap_s",
        "alpha_rms",
        "q_rms",
        "zmp_rms",
        "energy_mujoco_final",
        "energy_hybrid_final",
    ):
        assert key in row


def test_a_short_run_that_the_other_run_shows_is_kept():
    # A foot slapping flat (z = 2) and tilting back at once: MuJoCo holds the flat mode for
    # 2 ms (as at a 2 ms contact time constant), the rigid run for no time at all. Alone, each
    # filter drops it as flicker; against a run that shows the same mode within 5 ms it is
    # kept, in both engines; 6 ms away, or a mode the other run does not show, it stays
    # flicker; a short double support keeps its own rule (an exchange of feet).
    t = np.arange(100) * 0.001
    z = np.full(100, 3)
    z[40:42] = 2
    z[70:72] = 0
    z[80:82] = -1

    class Traj:
        t = list(np.arange(100) * 0.001)

        def modes(self):
            return [[0.0, 3], [0.0435, 2], [0.0435, 3], [0.0805, -1], [0.0805, 3]]

    def modes(seg):
        return [zz for _, zz in seg]

    assert modes(validate.segments(t, z)) == modes(validate.hybrid_segments(Traj())) == [3]
    rigid = validate.hybrid_segments(Traj(), flicker=0, double_support=0)
    seg = validate.segments(t, z, against=rigid)
    assert modes(seg) == [3, 2, 3] and seg[1][0] == pytest.approx(0.040)
    seg_h = validate.hybrid_segments(Traj(), against=validate.segments(t, z, flicker=0))
    assert modes(seg_h) == [3, 2, 3] and seg_h[1][0] == seg_h[2][0] == pytest.approx(0.0435)
    far = [(0.0, 3), (0.0465, 2), (0.0465, 3)]
    assert modes(validate.segments(t, z, against=far)) == [3]
    assert modes(validate.segments(t, z, against=[(0.0, 3), (0.071, 0), (0.081, -1)])) == [3, 0, 3]


def test_the_rigid_slap_is_kept_where_mujoco_shows_it():
    # The soft-gain drop's first 0.15 s in both engines: the rigid foot slaps flat for no
    # time (a touchdown and the release at the same instant), MuJoCo's for about one contact
    # time constant (4 ms); compared, both sequences have it, 2.5 ms apart at most.
    model = tiltbot_mj.load_model()
    case = validate.load_case(model, "drop_edge_soft", 0.15)
    mj = validate.run_mujoco(model, case)
    traj = tiltbot_mj.hybrid.simulate(
        validate.dynamics_model(model)[0],
        case.q0,
        case.qd0,
        case.make_torque(),
        case.duration,
        control_dt=0.001,
        mu=tiltbot_mj.hybrid.friction_of(model),
    )
    s_mj = validate.segments(mj["t"], mj["z"], edge_z=mj["edge_z"])
    assert [z for _, z in s_mj] == [0, 3, 2, 3] and 0.003 <= s_mj[3][0] - s_mj[2][0] <= 0.006
    assert [z for _, z in validate.hybrid_segments(traj)] == [0, 3]
    s_hy = validate.hybrid_segments(traj, against=s_mj)
    assert [z for _, z in s_hy] == [0, 3, 2, 3] and s_hy[2][0] == s_hy[3][0]
    r = validate.compare(mj, traj)
    assert r["same_modes"] and r["max_transition_gap_s"] <= 0.0025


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


def test_a_restarted_run_counts_its_first_mode_from_where_it_began():
    # A run restarted 10 ms before its double support ends (shadowing's restart): seen from the
    # restart the double support is 10 ms long and would read as an exchange of feet, merged
    # into the next mode from the restart on; begun 40 ms before the restart, it is 50 ms of
    # double support and ends where the run says.
    class Traj:
        t = [1.0 + i * 0.001 for i in range(61)]

        def modes(self):
            return [[1.0, -1], [1.010, 5]]

    assert validate.hybrid_segments(Traj()) == [(1.0, 5)]
    seg = validate.hybrid_segments(Traj(), continues=(-1, 0.96))
    assert seg == [(1.0, -1), (pytest.approx(1.010), 5)]

    # a flicker-short first run likewise: 1 ms seen, 31 ms in all
    class Quick(Traj):
        def modes(self):
            return [[1.0, 5], [1.001, 6]]

    assert [z for _, z in validate.hybrid_segments(Quick())] == [6]
    assert [z for _, z in validate.hybrid_segments(Quick(), continues=(5, 0.97))] == [5, 6]

    # the engine's own zero-length start in another mode is a blip merged into the mode that
    # follows; the continued mode is the first run of that mode (a 19 ms run of 2 here, which
    # lengthening the blip instead would keep apart as [1, 2, 6])
    class Blip(Traj):
        def modes(self):
            return [[1.0, 1], [1.0, 1], [1.00002, 2], [1.019, 6]]

    assert [z for _, z in validate.hybrid_segments(Blip(), continues=(2, 0.9))] == [2, 6]
    assert [z for _, z in validate.hybrid_segments(Blip())] == [2, 6]


@pytest.mark.slow
def test_basic_cases_are_compared_over_their_whole_run(results):
    # MuJoCo reproduces itself over each basic case (HORIZON_VARIANTS), so no case is cut;
    # but for the soft-gain drop: at its second landing, 4 ms later with a doubled contact
    # time constant, alpha parts by 0.015 rad during the fast roll-down.
    assert 0.2 < results["drop_edge_soft"]["horizon_s"] < results["drop_edge_soft"]["duration_s"]
    for r in (r for name, r in results.items() if name != "drop_edge_soft"):
        assert r["horizon_s"] == math.inf and r["horizon_variant"] is None
        assert r["window_s"] == r["duration_s"]
        assert r["rows_compared"] == int(round(r["duration_s"] / 0.001)) + 1


def _run(t, alpha, z):
    q = np.zeros((len(t), 8))
    q[:, 2] = alpha
    return {"t": np.asarray(t), "q": q, "z": np.asarray(z)}


def test_divergence_time_finds_the_first_disagreement():
    t = np.arange(1001) * 0.001
    z = np.where(t < 0.4, 2, 3)
    a = _run(t, 0.0, z)
    assert validate.divergence_time(a, _run(t, 0.0, z)) == math.inf
    # alpha leaves the tolerance between two samples (a ramp reaching 0.01 rad at 0.7005 s)
    ramp = np.clip(t - 0.5005, 0, None) * 0.05
    assert validate.divergence_time(a, _run(t, ramp, z)) == pytest.approx(0.701)
    # the tilt 4 ms later is within the tolerance, 8 ms later it is not
    assert validate.divergence_time(a, _run(t, 0.0, np.where(t < 0.404, 2, 3))) == math.inf
    assert validate.divergence_time(a, _run(t, 0.0, np.where(t < 0.408, 2, 3))) == pytest.approx(
        0.4
    )
    # another mode, or a transition the other run does not have
    assert validate.divergence_time(a, _run(t, 0.0, np.where(t < 0.4, 2, 1))) == pytest.approx(0.4)
    assert validate.divergence_time(a, _run(t, 0.0, np.full(len(t), 2))) == pytest.approx(0.4)
    # a 2 ms flicker is not a disagreement
    zf = z.copy()
    zf[(t > 0.6) & (t < 0.602)] = 0
    assert validate.divergence_time(a, _run(t, 0.0, zf)) == math.inf


def test_compare_matches_transitions_across_the_window_end():
    class Traj:
        t = np.arange(301) * 0.001
        q = np.zeros((301, 8))
        zmp = np.full(301, np.nan)
        energy = np.zeros(301)
        fell, fall_time = False, math.nan

        def modes(self):
            return [[0.0, 2], [0.198, 3]]

    t = Traj.t
    mj = dict(
        t=t,
        q=np.zeros((301, 8)),
        z=np.where(t < 0.201, 2, 3),
        zmp=Traj.zmp,
        energy=Traj.energy,
        fell=False,
    )
    # the hybrid's tilt 2 ms before the window's end, MuJoCo's 1 ms after it: matched
    r = validate.compare(mj, Traj(), window=0.2)
    assert r["modes_mujoco"] == r["modes_hybrid"] == [2, 3] and r["agrees"]
    assert r["max_transition_gap_s"] == pytest.approx(0.003)
    assert r["rows_compared"] == 201
    # without a window: the same; with the window before both, neither counts
    assert validate.compare(mj, Traj())["modes_hybrid"] == [2, 3]
    assert validate.compare(mj, Traj(), window=0.1)["modes_mujoco"] == [2]


@pytest.fixture(scope="module")
def motions():
    model = tiltbot_mj.load_model()
    return model, {
        r["name"]: r for r in validate.validate(model, list(validate.MOTION_CASES))["scenarios"]
    }


@pytest.mark.slow
def test_motion_windows_end_where_mujoco_disagrees_with_itself(motions):
    # Each motion is compared up to MuJoCo's reproducibility horizon. Check the claim on the
    # raw runs: up to the window MuJoCo and its named variant have the same filtered modes
    # (transitions within 5 ms) and alpha within 0.01 rad; 15 ms past it they do not.
    model, rows = motions
    for name, r in rows.items():
        w = r["window_s"]
        assert 0.5 < w < r["duration_s"], name
        what, factor = r["horizon_variant"].split(" x")
        case = validate.load_case(model, name, w + 0.015)
        base = validate.run_mujoco(model, case)
        ref = {
            "timeconst": dict(timeconst=model.geom_solref[0, 0] * float(factor)),
            "timestep": dict(timestep=model.opt.timestep * float(factor)),
        }[what]
        other = validate.run_mujoco(validate.set_contact(model, **ref), case)
        k = int(round(w / 0.001))
        assert np.max(np.abs(base["q"][:k, 2] - other["q"][:k, 2])) <= 0.01
        sa = validate.segments(base["t"], base["z"], edge_z=base["edge_z"])
        sb = validate.segments(other["t"], other["z"], edge_z=other["edge_z"])
        before = [[s for s in seq if s[0] < w - 0.005] for seq in (sa, sb)]
        assert [z for _, z in before[0]] == [z for _, z in before[1]]
        assert all(abs(x[0] - y[0]) <= 0.005 for x, y in zip(*before))
        apart = (
            [z for _, z in sa] != [z for _, z in sb]
            or any(abs(x[0] - y[0]) > 0.005 for x, y in zip(sa, sb))
            or np.max(np.abs(base["q"][:, 2] - other["q"][:, 2])) > 0.01
        )
        assert apart, name


@pytest.mark.slow
def test_motions_in_both_engines_over_their_windows(motions):
    # Both engines run the stepover and the walk; within the windows they agree by the same
    # criteria as the basic cases: the same filtered modes, transitions within 5 ms, alpha
    # within 0.01 rad RMS, no fall.
    _, rows = motions
    for name, r in rows.items():
        assert r["hybrid_error"] == "", r["hybrid_error"]
        assert r["modes_mujoco"] == r["modes_hybrid"], (
            name,
            r["transitions_mujoco"],
            r["transitions_hybrid"],
        )
        assert r["max_transition_gap_s"] <= 0.005, (
            name,
            r["transitions_mujoco"],
            r["transitions_hybrid"],
        )
        assert r["alpha_rms"] <= 0.01
        assert not r["fell_mujoco"] and not r["fell_hybrid"]
        assert r["agrees"]
    # Pins (regression, not physics): the exact mode sequences of the shipped designs inside
    # their windows, so that a design or contact-setting change that moves them is noticed and
    # re-judged. The stepover's window covers the swing foot's landing (double support, -1),
    # the old foot's lift (5), the new foot's tilt onto its left edge (6) and its take-off (0);
    # the walk's the exchange of stance feet (the swing foot's heel, z = 6), its roll-down (5)
    # and the toe tilt (4)
    assert rows["stepover"]["modes_hybrid"] == [2, -1, 5, 6, 0]
    assert rows["walk"]["modes_hybrid"] == [2, 6, 5, 4]


@pytest.mark.slow  # the stepover in both engines
@pytest.mark.parametrize("correction", [True, False])
def test_the_stepover_has_the_same_modes_in_both_engines_over_its_whole_run(correction):
    # Issue 16's target: at the model's defaults the shipped stepover goes through the same
    # filtered modes in both engines over its whole run (no horizon), with and without
    # correction, its transitions within 10 ms; with correction both stand, without it both
    # fall.
    sc = scenario.load("stepover", [f"control.correction={str(correction).lower()}"])
    (r,) = validate.validate(names=[sc], use_horizon=False)["scenarios"]
    assert r["window_s"] == pytest.approx(r["duration_s"])
    both = (r["transitions_mujoco"], r["transitions_hybrid"])
    assert r["modes_mujoco"] == r["modes_hybrid"], both
    assert r["max_transition_gap_s"] <= 0.010, both
    assert r["fell_mujoco"] == r["fell_hybrid"] == (not correction)
    # the landing, the old foot's lift, the new foot's tilt, the take-off and its landing
    assert len(r["modes_mujoco"]) >= 6


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", "validate", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.slow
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


@pytest.mark.slow
def test_the_shortest_time_constant_leaves_out_the_variant_mujoco_cannot_take(monkeypatch):
    """At a 2 ms time constant and a 1 ms step the horizon's halved time constant (1 ms) would be
    below two physics steps: that variant is left out, the others run, and the command line
    compares the case."""
    p = _cli("--json", "--case", "drop_flat", "--timeconst", "0.002")
    assert p.returncode == 0, p.stderr
    import json

    r = json.loads(p.stdout)["scenarios"][0]
    assert r["mujoco_timeconst"] == 0.002 and r["modes_mujoco"] == r["modes_hybrid"] == [0, 2]
    model = validate.set_contact(tiltbot_mj.load_model(), timeconst=0.002)
    case = validate.load_case(model, "drop_flat")
    base = validate.run_mujoco(model, case)
    ran = []
    original = validate.run_mujoco

    def counting(m, c, control_dt=0.001):
        ran.append((float(m.geom_solref[0, 0]), float(m.opt.timestep)))
        return original(m, c, control_dt)

    monkeypatch.setattr(validate, "run_mujoco", counting)
    _, label = validate.horizon(model, case, base)
    assert ran == [(0.004, 0.001), (0.002, 0.0005)]  # doubled time constant, halved step
    assert label != "timeconst x0.5"


def test_a_longer_timestep_runs_the_controller_at_that_step():
    """At a 2 ms step the controller runs every 2 ms (``control_step``), so that each row is
    at its own clock time: the flight's rows lie on the 1 ms run's at the same times (MuJoCo's
    first-order integrator parts them by ~1e-3); a control step that is no whole number of
    timesteps, which would put 2 ms of physics on a 1 ms clock, is an error."""
    model = tiltbot_mj.load_model()
    coarse = validate.set_contact(model, timestep=0.002)
    assert validate.control_step(coarse) == 0.002 and validate.control_step(model) == 0.001
    case = validate.load_case(model, "flight")
    fine = validate.run_mujoco(model, case, validate.control_step(model))
    run = validate.run_mujoco(coarse, case, validate.control_step(coarse))
    assert np.allclose(np.diff(run["t"]), 0.002)
    k = np.searchsorted(fine["t"], run["t"] - 1e-9)
    assert np.abs(run["q"] - fine["q"][k]).max() < 0.01
    with pytest.raises(ValueError, match="no multiple"):
        validate.run_mujoco(coarse, case, 0.001)
    r = validate.validate(model, ["flight"], timestep=0.002)["scenarios"][0]
    assert r["agrees"] and r["q_rms"] < 0.01


def test_a_friction_coefficient_reaches_both_engines():
    """``mu`` sets the floor-sole friction of MuJoCo and of the rigid model alike: at 0.2 the
    pushed foot slides further back in both, its mode sequence is not the one at the model's
    1.0, and the two engines still agree (were it MuJoCo's alone, the rigid model would keep
    the sticking foot's sequence)."""
    model = tiltbot_mj.load_model()
    res = {mu: validate.validate(model, ["tilt_push"], mu=mu, traces=True) for mu in (None, 0.2)}
    base, low = (res[mu]["scenarios"][0] for mu in (None, 0.2))
    assert base["mu"] == pytest.approx(1.0) and low["mu"] == pytest.approx(0.2)
    for engine in ("mujoco", "hybrid"):  # the foot slides back further (xi, m) in both
        xi = {mu: res[mu]["traces"]["tilt_push"][engine]["q"][:, 0].min() for mu in res}
        assert xi[0.2] < xi[None] - 1e-3, (engine, xi)
    assert low["modes_mujoco"] != base["modes_mujoco"]
    assert low["agrees"] and low["modes_mujoco"] == low["modes_hybrid"]


def test_a_damping_ratio_reaches_mujoco_alone():
    """``dampratio`` sets MuJoCo's contact solref damping ratio and nothing of the rigid model:
    a spring-damper overshoots only when under-damped, so at 0.5 MuJoCo's flat landing bounces
    (the sole centre rises above the floor, the foot leaves it again) where at the model's
    ratio it stays down, while the hybrid run is the same bit for bit; shadowing passes it on
    (the bounce's transitions are shadowed too)."""
    from tiltbot_mj.studies import shadow

    model = tiltbot_mj.load_model()
    res = {
        dr: validate.validate(model, ["drop_flat"], dampratio=dr, traces=True, use_horizon=False)
        for dr in (None, 0.5)
    }
    rows = {dr: r["scenarios"][0] for dr, r in res.items()}
    assert rows[None]["mujoco_dampratio"] == float(model.geom_solref[0, 1]) > 1
    assert rows[0.5]["mujoco_dampratio"] == 0.5
    traces = {dr: r["traces"]["drop_flat"] for dr, r in res.items()}
    assert np.array_equal(traces[None]["hybrid"]["q"], traces[0.5]["hybrid"]["q"])
    for dr, tr in traces.items():
        eta, z = tr["mujoco"]["q"][:, 1], tr["mujoco"]["z"]
        after = eta[np.argmax(z == 2) + 5 :]  # the sole centre's height after the touchdown
        if dr is None:
            assert after.max() <= 0 and rows[dr]["modes_mujoco"] == [0, 2]
        else:
            assert after.max() > 5e-4 and rows[dr]["modes_mujoco"][:3] == [0, 2, 0]
    assert rows[0.5]["modes_hybrid"] == rows[None]["modes_hybrid"] == [0, 2]
    shadowed = {
        dr: shadow.shadow(model, ["drop_flat"], dampratio=dr)["scenarios"][0] for dr in (None, 0.5)
    }
    n = {dr: len(r["transitions"]) for dr, r in shadowed.items()}
    assert n[None] == 1 and n[0.5] > 3, n
    assert shadowed[0.5]["mujoco_dampratio"] == 0.5


@pytest.mark.parametrize(
    "args, word",
    [
        (("--case", "nope"), "unknown case"),
        (("--dampratio", "0"), "--dampratio"),
        (("--shadow", "--dampratio", "-1"), "--dampratio"),
        (("--shadow", "--variants", "1", "--dampratio", "nan"), "--dampratio"),
        (("--timestep", "0"), "--timestep"),
        (("--timestep", "-0.001"), "--timestep"),
        (("--timeconst", "nan"), "--timeconst"),
        (("--timestep", "abc"), "--timestep"),
        (("--mu", "0"), "--mu"),
        (("--shadow", "--mu", "-1"), "--mu"),
    ],
)
def test_command_line_bad_input(args, word, capsys):
    """In-process; the real interpreter's exit status and stderr in the test below."""
    from tiltbot_mj.apps import cli

    rc = cli.main(["validate", *args])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], err


def test_command_line_bad_input_through_the_interpreter():
    p = _cli("--timestep", "0")
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--timestep" in lines[0], p.stderr

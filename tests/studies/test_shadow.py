"""Shadowing (``tiltbot validate --shadow``): the hybrid engine restarted from MuJoCo's state
before each of MuJoCo's transitions.

The references are independent of the shadowing code: MuJoCo's own run filtered by
``validate.segments`` (one record per transition), the rigid model with a changed foot (its
predictions must then miss), and a time-shifted torque law for the hybrid engine's clock.
"""

import dataclasses
import json
import re

import numpy as np
import pytest
from cli_helpers import run_cli, snapshot

import tiltbot_mj
from tiltbot_mj import hybrid
from tiltbot_mj.contact.classifier import Z_FEET
from tiltbot_mj.control.controller import Controller
from tiltbot_mj.model.analytic import AnalyticModel
from tiltbot_mj.model.mjcf import FallGeometry, Params
from tiltbot_mj.studies import shadow, shadow_outputs, validate

EDGE_RE = r"(?:ref|opp)_edge_(?:neg|pos)"


@pytest.fixture(scope="module")
def model():
    return tiltbot_mj.load_model()


@pytest.fixture(scope="module")
def drop_edge(model):
    """The drop onto an edge: MuJoCo's run and the shadowing of it."""
    case = shadow.load_case(model, shadow.ShadowCase("drop_edge"))
    return validate.run_mujoco(model, case), shadow.shadow_case(model, case)


def test_one_record_per_filtered_transition_and_all_hit(drop_edge):
    mj, res = drop_edge
    segs = validate.segments(mj["t"], mj["z"], edge_z=mj["edge_z"])
    recs = res["transitions"]
    assert [(r["z_from"], r["z_to"]) for r in recs] == [
        (a[1], b[1]) for a, b in zip(segs, segs[1:])
    ]
    assert [r["t_mujoco"] for r in recs] == pytest.approx([t for t, _ in segs[1:]], abs=1e-6)
    assert len(recs) >= 2  # the touchdown on the edge and the roll-down
    for r in recs:
        assert r["z_hybrid"] == r["z_to"] and abs(r["gap_ms"]) <= 2.0, r
        assert r["hit_2ms"] and r["hit_5ms"] and r["cause"] == ""
        assert r["t_restart"] < r["t_mujoco"] <= r["t_restart"] + shadow.LEAD_S + 1e-9
    assert res["predicted_2ms"] == res["predicted_5ms"] == 1.0
    assert res["misses"] == 0 and res["causes"] == {}


def test_a_changed_rigid_model_misses(model, drop_edge):
    """A foot half as long again in the hybrid engine only: every prediction misses (the
    tilted foot's edge is lower, the roll-down longer), each with a cause."""
    p = Params.from_mjmodel(model)
    am = AnalyticModel(
        dataclasses.replace(p, foot_length=1.5 * p.foot_length), FallGeometry.from_mjmodel(model)
    )
    case = shadow.load_case(model, shadow.ShadowCase("drop_edge"))
    res = shadow.shadow_case(model, case, am=am)
    assert len(res["transitions"]) == len(drop_edge[1]["transitions"])
    assert res["predicted_5ms"] == 0.0
    for r in res["transitions"]:
        assert not r["hit_5ms"] and r["cause"].split(":")[0] in shadow.CAUSES, r
    assert sum(res["causes"].values()) == res["misses"] == len(res["transitions"])


def test_contact_edges_of_each_mode():
    # reference foot tilted so that its +x edge has the smaller world x (turned over in x):
    # "left" is then the +x edge (conventions: left is the smaller world x)
    e = np.array([[0.1, 0.0], [-0.1, 0.0], [0.5, 0.3], [0.7, 0.3]])
    assert shadow.contact_edges(0, e) == frozenset()
    assert shadow.contact_edges(2, e) == {0, 1}
    assert shadow.contact_edges(3, e) == {1}
    assert shadow.contact_edges(1, e) == {0}
    assert shadow.contact_edges(6, e) == {2}
    assert shadow.contact_edges(4, e) == {3}
    assert shadow.contact_edges(5, e) == {2, 3}
    low = e.copy()
    low[2:, 1] = 0.0005
    assert shadow.contact_edges(-1, low) == {0, 1, 2, 3}


def test_prediction_rules():
    # the first filtered transition within the window; a different first mode: at the restart
    assert shadow.prediction([(1.0, 2), (1.01, 3)], 2, 1.005) == (1.01, 3)
    assert shadow.prediction([(1.0, 2), (1.04, 3)], 2, 1.005) is None
    assert shadow.prediction([(1.0, 3), (1.01, 2)], 2, 1.005) == (1.0, 3)
    assert shadow.prediction([(1.0, 2)], 2, 1.005) is None


def test_restart_waits_for_the_mode_after_the_previous_transition():
    t = np.arange(40) * 0.001
    z = np.array([2] * 10 + [-1] * 5 + [5] * 25)  # exchange of feet at 10 ms, 5 from 15 ms
    segs = [(0.0, 2), (0.010, 5), (0.035, 4)]
    assert shadow.restart_row(t, z, segs, 2, lead=0.030) == 15  # not the double support rows
    assert shadow.restart_row(t, z, segs, 2, lead=0.010) == 25
    assert shadow.restart_row(t, z, segs, 1, lead=0.005) == 5


def test_hybrid_clock_t0_equals_a_shifted_torque_law(model):
    """simulate(..., t0) calls the law at t0 + k dt: the same run as a law shifted by t0."""
    am = hybrid.analytic_model(model)
    case = validate.load_case(model, "drop_edge")
    t0 = 0.8

    def law(t, q, qd, z):
        return np.sin(7.0 * t) * np.ones(5) - 2.0 * q[3:] - 0.1 * qd[3:]

    a = hybrid.simulate(am, case.q0, case.qd0, law, 0.2, t0=t0)
    b = hybrid.simulate(am, case.q0, case.qd0, lambda t, q, qd, z: law(t + t0, q, qd, z), 0.2)
    np.testing.assert_allclose(a.t, b.t + t0, atol=1e-12)
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)
    assert [e["t"] for e in a.events] == pytest.approx([e["t"] + t0 for e in b.events], abs=1e-9)
    assert a.modes()[0][0] == pytest.approx(t0)


def test_controller_held_foot(model):
    case = validate.load_case(model, "walk")
    ctrl = case.make_torque()
    assert isinstance(ctrl, Controller) and ctrl.held_foot == 0
    ctrl(0.0, case.q0, case.qd0, 5)  # a single-support stance on the opposite foot
    assert ctrl.held_foot == 1
    ctrl.held_foot = 0
    assert ctrl.held_foot == 0
    with pytest.raises(ValueError, match="held_foot"):
        ctrl.held_foot = 2


def test_cli_json_schema_and_plot(tmp_path, capsys):
    out = tmp_path / "plots"
    rc, text, err = run_cli(
        ["validate", "--shadow", "--case", "drop_edge", "--json", "--plot", out], capsys
    )
    assert rc == 0, err
    res = json.loads(text)
    (r,) = res["scenarios"]
    assert r["case"] == "drop_edge" and r["duration"] > 0 and r["lead_s"] == shadow.LEAD_S
    m = tiltbot_mj.load_model()  # the settings of the run: the packaged model's
    assert (r["mujoco_timestep"], r["mujoco_timeconst"], r["mujoco_dampratio"]) == (
        m.opt.timestep,
        *m.geom_solref[0],
    )
    assert r["mu"] == max(m.geom("floor").friction[0], m.geom("foot_ref").friction[0])
    for x in r["transitions"]:
        assert set(x) >= {"t_mujoco", "z_from", "z_to", "z_hybrid", "gap_ms", "cause"}
        assert x["z_from"] in range(-1, 7) and x["z_to"] in range(-1, 7)
        assert (x["z_hybrid"] is None) == (x["gap_ms"] is None)
    n = len(r["transitions"])
    assert r["predicted_2ms"] == sum(x["hit_2ms"] for x in r["transitions"]) / n
    assert r["predicted_5ms"] == sum(x["hit_5ms"] for x in r["transitions"]) / n
    png = out / shadow_outputs.plot_name("drop_edge")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a second run into the same directory is refused before anything runs or is overwritten
    before = snapshot(out)
    rc, _, err = run_cli(["validate", "--shadow", "--case", "drop_edge", "--plot", out], capsys)
    assert rc == 2 and "exists" in err and err.count("\n") == 1
    assert snapshot(out) == before


@pytest.mark.parametrize(
    "args, words",
    [
        (["--lead", "0.01"], "--shadow"),
        (["--plot", "x"], "--shadow"),
        (["--shadow", "--lead", "0"], "--lead"),
        (["--shadow", "--lead", "nan"], "--lead"),
        (["--shadow", "--whole-run"], "--whole-run"),
        (["--shadow", "--case", "nope"], "unknown case"),
        (["--shadow", "--case", "nope.toml"], "does not exist"),
        (["--baseline", "0.002"], "--shadow"),
        (["--shadow", "--baseline", "-1"], "--baseline must be a positive"),
        (["--shadow", "--baseline", "0.001"], "below two physics steps"),
        (["--baseline-start", "rigid"], "--shadow"),
        (["--shadow", "--baseline-start", "rigid"], "--baseline-start belongs to --baseline"),
    ],
)
def test_cli_bad_input(args, words, capsys):
    rc, out, err = run_cli(["validate", *args], capsys)
    assert rc == 2 and words in err and err.count("\n") == 1 and out == ""


def test_a_scenario_file_is_shadowed_as_its_case_is(tmp_path, capsys):
    """``--case`` takes any scenario by name or file: a copy of ``drop_edge``'s file under
    another name gives the same transitions as the case, shadowed and compared within the
    horizon, and a file that does not parse is bad input before anything runs."""
    from tiltbot_mj.model import paths

    f = tmp_path / "my_drop.toml"
    f.write_text((paths.scenarios_dir() / "drop_edge.toml").read_text())
    rows = {}
    for case in ("drop_edge", str(f)):
        rc, text, err = run_cli(["validate", "--shadow", "--case", case, "--json"], capsys)
        assert rc == 0, err
        (rows[case],) = json.loads(text)["scenarios"]
    assert rows[str(f)]["case"] == str(f) and rows[str(f)]["transitions"]
    assert rows[str(f)]["transitions"] == rows["drop_edge"]["transitions"]
    both = validate.validate(names=["drop_edge", str(f)])["scenarios"]  # the horizon comparison
    assert both[1]["name"] == str(f) and both[1]["agrees"]
    for k in ("modes_mujoco", "modes_hybrid", "transitions_mujoco", "transitions_hybrid"):
        assert both[1][k] == both[0][k]
    bad = tmp_path / "bad.toml"
    bad.write_text("sim = [")
    rc, out, err = run_cli(["validate", "--shadow", "--case", str(bad)], capsys)
    assert rc == 2 and "not valid TOML" in err and err.count("\n") == 1 and out == ""


def test_cli_plot_path_is_a_file(tmp_path, capsys):
    f = tmp_path / "f.png"
    f.write_bytes(b"keep")
    rc, _, err = run_cli(["validate", "--shadow", "--case", "drop_edge", "--plot", f], capsys)
    assert rc == 2 and "not a directory" in err and f.read_bytes() == b"keep"


def test_plot_names():
    assert shadow_outputs.plot_name("stepover (no correction)") == (
        "shadow_stepover_no-correction.png"
    )
    assert shadow_outputs.plot_name("drop_edge") == "shadow_drop_edge.png"
    assert [c.label for c in shadow.cases(["walk"])] == ["walk", "walk (no correction)"]


def check_light_edge(x: dict, tr, mj: dict, model) -> None:
    """A *slow tilt onset* read from the rigid side, checked on the runs: the rigid edge it
    names carries the load it gives at MuJoCo's transition (and that share of its foot's
    load), the rigid model predicts the release late or not at all, and MuJoCo's edge is out
    of contact in its new mode."""
    name = re.search(EDGE_RE, x["cause"]).group(0)
    edge = shadow.EDGE_NAMES.index(name)
    load = float(re.search(r"carries ([\d.]+) N", x["cause"]).group(1))
    share = float(re.search(r"\((\d+) % of", x["cause"]).group(1))
    row = min(int(np.searchsorted(tr.t, x["t_mujoco"])), len(tr.t) - 1)
    lam = np.asarray(tr.lam[row])[:, 1]
    assert lam[edge] == pytest.approx(load, abs=0.005) and load > 0
    assert 100 * load / (lam[2 * (edge // 2)] + lam[2 * (edge // 2) + 1]) == pytest.approx(
        share, abs=0.5
    )
    assert x["z_hybrid"] is None or x["gap_ms"] > shadow.HIT_MS[1]
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    k = int(np.searchsorted(t, x["t_mujoco"] - 1e-9))
    k_to = k + int(np.flatnonzero(z[k:] == x["z_to"])[0])
    e = AnalyticModel(Params.from_mjmodel(model)).edge_positions(mj["q"][k_to])
    assert edge not in shadow.contact_edges(x["z_to"], e)


@pytest.fixture(scope="module")
def stepover_shadow(model):
    """The whole hopping stepover (``stepover_hopping``, the design shipped before, whose misses
    are of every kind the causes name), with and without correction, shadowed (about 5 s)."""
    return shadow.shadow(model, [shadow.ShadowCase("stepover_hopping", c) for c in (True, False)])


@pytest.mark.slow
def test_stepover_misses_carry_causes_that_the_states_bear_out(stepover_shadow, model):
    """Each miss's cause is checked on the runs themselves: in a near-simultaneous landing both
    named edges reach the floor in MuJoCo within the time it names (or are within 1 mm); a
    rocking impact ends in the rigid model on one edge (a tilt) where MuJoCo is flat; a
    soft-contact release leaves an edge below the floor; every hit has no cause."""
    seen = set()
    for r in stepover_shadow["scenarios"]:
        mj, runs = r["_runs"]
        t = np.asarray(mj["t"])
        assert r["misses"] == sum(not x["hit_5ms"] for x in r["transitions"]) > 0
        for x, tr in zip(r["transitions"], runs):
            kind = x["cause"].split(":")[0]
            if x["hit_5ms"]:
                assert x["cause"] == ""
                continue
            seen.add(kind)
            assert kind in shadow.CAUSES, x
            k = int(np.searchsorted(t, x["t_mujoco"] - 1e-9))
            if kind == "near-simultaneous edges" and " apart in MuJoCo" in x["cause"]:
                # "A and B land N ms apart": both reach the floor within N ms (+ a row)
                detail = x["cause"].split(": ")[1]
                a, b = (
                    shadow.EDGE_NAMES.index(n) for n in detail.split(" land ")[0].split(" and ")
                )
                n_ms = int(detail.split(" land ")[1].split(" ms")[0])
                rows = slice(k, k + n_ms + 2)
                assert np.min(mj["edge_z"][rows, a]) <= 0 and np.min(mj["edge_z"][rows, b]) <= 0
            elif kind == "near-simultaneous edges":  # "A lands with B within 1 mm"
                names = x["cause"].split(": ")[1].split(" within")[0].split(" lands with ")
                a, b = (shadow.EDGE_NAMES.index(n) for n in names)
                assert abs(mj["edge_z"][k, a] - mj["edge_z"][k, b]) < shadow.NEAR_M
            elif kind == "rocking impact":
                # "the rigid landing of A at v m/s releases B, which MuJoCo keeps down": B is
                # A's foot's other edge, and MuJoCo's new mode has that foot flat
                a, b = (shadow.EDGE_NAMES.index(n) for n in re.findall(EDGE_RE, x["cause"]))
                assert a // 2 == b // 2 and a != b
                later = np.flatnonzero(np.asarray(mj["z"])[k:] == x["z_to"])
                k_to = k + int(later[0])
                if x["z_to"] == -1:
                    assert mj["edge_z"][k_to, b] <= shadow.TOUCH_M
                else:
                    assert Z_FEET[x["z_to"]][b // 2] == "flat"
            elif kind == "soft-contact release" and "lets it go" in x["cause"]:
                # "A lands at v m/s and MuJoCo lets it go d mm inside the floor": A is out of
                # contact in MuJoCo's new mode, that deep, and in contact in the rigid one's
                a = shadow.EDGE_NAMES.index(re.search(EDGE_RE, x["cause"]).group(0))
                depth = float(re.search(r"([\d.]+) mm inside", x["cause"]).group(1))
                k_to = k + int(np.flatnonzero(np.asarray(mj["z"])[k:] == x["z_to"])[0])
                e = AnalyticModel(Params.from_mjmodel(model)).edge_positions(mj["q"][k_to])
                assert a not in shadow.contact_edges(x["z_to"], e)
                assert a in shadow.contact_edges(x["z_hybrid"], e)
                assert -mj["edge_z"][k_to, a] * 1e3 == pytest.approx(depth, abs=0.006)
            elif kind == "soft-contact release":
                assert np.min(mj["edge_z"][k : k + 25]) < 0
            elif x["cause"].startswith("slow tilt onset: MuJoCo's"):
                check_light_edge(x, tr, mj, model)
            # the restarted run starts where MuJoCo's row is
            np.testing.assert_allclose(tr.t[0], x["t_restart"], atol=1e-9)
    assert seen  # the stepover's landing after the hop is missed (docs/validation.md)
    # every miss of the corrected stepover is explained by the states (none is left to the
    # fallbacks "no transition" or "other mode")
    corrected = stepover_shadow["scenarios"][0]["transitions"]
    assert not [x for x in corrected if x["cause"].split(":")[0] in ("no transition", "other mode")]


@pytest.mark.slow
def test_plot_of_a_case_with_misses(stepover_shadow, tmp_path):
    """The plot's panels around the misses are drawn (a PNG per case, not overwritten)."""
    paths = shadow_outputs.write_plots(tmp_path, stepover_shadow)
    assert [p.name for p in paths] == [
        "shadow_stepover_hopping.png",
        "shadow_stepover_hopping_no-correction.png",
    ]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    lines = shadow.report_lines(stepover_shadow)
    assert lines[0].startswith("stepover_hopping ") and any(" miss t = " in s for s in lines)


def test_mujoco_restarted_at_its_own_settings_predicts_its_own_run(model):
    """The yardstick's restart machinery: MuJoCo restarted from its own rows at its own
    settings has the reference's physics, so it predicts every filtered transition at its
    time, also those out of a double support that a restart starts inside (the uncorrected
    stepover has three; read without the reference's history, a restart there sees a double
    support shorter than DOUBLE_SUPPORT_S and predicts the exchange of feet at the restart;
    the hopping stepover, the design shipped before)."""
    from tiltbot_mj.model.mjcf import set_contact
    from tiltbot_mj.studies import shadow_self

    case = shadow.load_case(model, shadow.ShadowCase("stepover_hopping", False))
    mj = validate.run_mujoco(model, case)
    segs = validate.segments(mj["t"], mj["z"], edge_z=mj["edge_z"])
    from_ds = [i for i in range(1, len(segs)) if segs[i - 1][1] == -1]
    assert from_ds
    for i in from_ds:
        assert shadow_self.predict(model, case, mj, segs, i) == pytest.approx(segs[i], abs=1e-9)
    same = shadow_self.rates(model, case, mj)
    assert same["predicted_2ms"] == same["predicted_5ms"] == 1.0
    assert same["timeconst"] == pytest.approx(float(model.geom_solref[0, 0]))
    soft = shadow_self.rates(set_contact(model, timeconst=0.008), case, mj)
    assert soft["timeconst"] == pytest.approx(0.008) and soft["predicted_2ms"] < 1.0


def test_mujoco_restarted_from_another_state_lands_when_free_fall_says(model):
    """``start`` replaces the restart row: the flat drop restarted 2 mm higher than MuJoCo's
    row (same velocity, legs held) lands when free fall from there says, and the pose of
    MuJoCo's row lands at the reference's time."""
    from tiltbot_mj.studies import shadow_self

    case = shadow.load_case(model, shadow.ShadowCase("drop_flat"))
    mj = validate.run_mujoco(model, case)
    t = np.asarray(mj["t"])
    segs = validate.segments(t, mj["z"], edge_z=mj["edge_z"])
    assert [z for _, z in segs] == [0, 2]
    k0 = shadow.restart_row(t, mj["z"], segs, 1, shadow.LEAD_S)
    q, qd = mj["q"][k0].copy(), mj["qd"][k0].copy()
    own = shadow_self.predict(model, case, mj, segs, 1, start=(q, qd))
    assert own == pytest.approx(segs[1], abs=1e-9)
    g, v = -float(model.opt.gravity[2]), -float(qd[1])  # falling at v > 0 (eta is z)
    fall = v * (segs[1][0] - t[k0]) + 0.5 * g * (segs[1][0] - t[k0]) ** 2  # to the touchdown
    raised = q.copy()
    raised[1] += 0.002
    pred = shadow_self.predict(model, case, mj, segs, 1, start=(raised, qd))
    tau = (-v + np.sqrt(v * v + 2 * g * (fall + 0.002))) / g
    assert pred[1] == 2 and pred[0] == pytest.approx(t[k0] + tau, abs=2e-4)
    assert pred[0] - segs[1][0] > 2e-3  # a change the tolerance would see


def test_cli_baseline_in_json_and_lines(capsys):
    args = ["validate", "--shadow", "--case", "drop_edge", "--baseline", "0.004"]
    rc, out, _ = run_cli([*args, "--json"], capsys)
    (case,) = json.loads(out)["scenarios"]
    b = case["baseline"]
    assert rc == 0 and set(b) == {
        "timeconst",
        "timestep",
        "predicted_2ms",
        "predicted_5ms",
        "start",
    }
    assert b["timeconst"] == pytest.approx(0.004) and b["predicted_5ms"] == 1.0
    assert b["start"] == "mujoco"
    rc, out, _ = run_cli(args, capsys)
    assert rc == 0 and "MuJoCo at 4 ms as the predictor: 100 %, 100 %" in out
    rc, out, _ = run_cli(["validate", "--shadow", "--case", "drop_edge", "--json"], capsys)
    assert "baseline" not in json.loads(out)["scenarios"][0]


def test_cli_baseline_from_the_rigid_start(capsys):
    """``--baseline-start rigid``: MuJoCo restarted from the rigid model's start states. The
    flat drop's one transition is its landing from flight, where the rigid start is MuJoCo's
    own row (flight has no constraint to project onto), so MuJoCo at its own time constant
    predicts its own landing; on the tilted drop the restart out of the tilt starts flat on
    the edge without MuJoCo's penetration, and the line says where MuJoCo started."""
    args = ["validate", "--shadow", "--baseline", "0.004", "--baseline-start", "rigid"]
    rc, out, _ = run_cli([*args, "--case", "drop_flat", "--json"], capsys)
    b = json.loads(out)["scenarios"][0]["baseline"]
    assert rc == 0 and b["start"] == "rigid" and b["predicted_2ms"] == 1.0
    rc, out, _ = run_cli([*args, "--case", "drop_edge"], capsys)
    assert rc == 0 and "MuJoCo at 4 ms from the rigid model's start as the predictor" in out


def test_walk_misses_carry_causes_that_the_states_bear_out(model):
    """The corrected walk's first cycle (2.8 s). Every miss has a cause read from the states
    (none is left to "no transition" or "other mode"), and the causes are checked on the runs:
    - where MuJoCo's stance edge bounces off the floor before it leaves, MuJoCo's raw mode
      returns to z_from after the transition, the rigid edge still carries the load the cause
      names, and the rigid lift-off comes within 10 ms of MuJoCo's last return;
    - where an edge the rigid model keeps leaves MuJoCo's contact and comes back, it comes
      back within the time named, no higher than named, and the rigid edge carries the load;
    - a light edge let go at the filter's bound: :func:`check_light_edge`."""
    from tiltbot_mj.motions import designs
    from tiltbot_mj.sim import scenario

    # the walk shipped before, without its tilt recovery (lift in 0.22 s): its first 2.8 s have
    # a miss of each kind (the shipped walk has no edge that leaves and comes back)
    d = designs.walk_dict(design=designs.WALK_SLOW_LIFT, recovery=False)
    d["sim"]["duration"] = 2.8
    sc = scenario.from_dict(d)
    case = dataclasses.replace(validate.load_case(model, sc), name="walk")
    res = shadow.shadow_case(model, case)
    mj, runs = res["_runs"]
    t, z = np.asarray(mj["t"]), np.asarray(mj["z"])
    dt = t[1] - t[0]
    am = AnalyticModel(Params.from_mjmodel(model))
    misses = [(r, traj) for r, traj in zip(res["transitions"], runs) if not r["hit_5ms"]]
    kinds = {r["cause"].split(":")[0] for r, _ in misses}
    assert kinds and not kinds & {"no transition", "other mode"}, kinds
    seen = set()
    for r, traj in misses:
        k = int(np.searchsorted(t, r["t_mujoco"] - 1e-9))
        row = min(int(np.searchsorted(traj.t, r["t_mujoco"])), len(traj.t) - 1)
        if r["cause"].startswith("slow tilt onset: MuJoCo's"):
            check_light_edge(r, traj, mj, model)
            seen.add("light edge")
        elif " bounces back " in r["cause"]:
            edge = shadow.EDGE_NAMES.index(re.search(EDGE_RE, r["cause"]).group(0))
            window = z[k : int(np.searchsorted(t, r["t_mujoco"] + shadow.WINDOW_S))]
            back = np.flatnonzero(window == r["z_from"])
            assert back.size, r
            load = float(re.search(r"carries ([\d.]+) N", r["cause"]).group(1))
            assert traj.lam[row][edge][1] == pytest.approx(load, abs=0.05) and load > 0
            if r["z_hybrid"] is not None:
                last = r["t_mujoco"] + back[-1] * dt
                assert abs(r["t_mujoco"] + r["gap_ms"] / 1e3 - last) <= 0.010, r
            seen.add("bounces back")
        elif " and comes back" in r["cause"]:
            edge = shadow.EDGE_NAMES.index(re.search(EDGE_RE, r["cause"]).group(0))
            off_ms = int(re.search(r"for (\d+) ms", r["cause"]).group(1))
            rise = float(re.search(r"at most ([\d.]+) mm", r["cause"]).group(1))
            load = float(re.search(r"with ([\d.]+) N", r["cause"]).group(1))
            assert traj.lam[row][edge][1] == pytest.approx(load, abs=0.05) and load > 0
            k_to = k + int(np.flatnonzero(z[k:] == r["z_to"])[0])
            k_back = k_to + int(round(off_ms * 1e-3 / dt))
            assert edge not in shadow.contact_edges(int(z[k_to]), am.edge_positions(mj["q"][k_to]))
            e_back = am.edge_positions(mj["q"][k_back])
            assert edge in shadow.contact_edges(int(z[k_back]), e_back)
            assert np.max(mj["edge_z"][k_to:k_back, edge]) * 1e3 <= rise + 0.005
            assert edge in shadow.contact_edges(r["z_hybrid"], am.edge_positions(mj["q"][k_to]))
            seen.add("comes back")
    assert seen == {"light edge", "bounces back", "comes back"}, seen


def test_a_strike_that_tips_the_stance_foot_is_named(model):
    """The shipped corrected walk's first 3.2 s: at 3.11 s the opposite foot's edge strikes
    while the reference foot stands flat with its ZMP on the filter's bound, and MuJoCo's
    reference foot tips off its light edge where the rigid one stays flat. The cause is checked
    on the runs: the striking edge is of the other foot, reaches MuJoCo's floor from above at
    the speed named and stays in it for the time named; the tipped edge is down before and off
    in MuJoCo's new mode, its partner on; in the rigid run both edges of the stance foot carry a
    load at MuJoCo's transition, the named one the load and share given."""
    case = dataclasses.replace(
        shadow.load_case(model, shadow.ShadowCase("walk", True)), duration=3.2
    )
    res = shadow.shadow_case(model, case)
    mj, runs = res["_runs"]
    t, z, ez = np.asarray(mj["t"]), np.asarray(mj["z"]), mj["edge_z"]
    dt = t[1] - t[0]
    am = AnalyticModel(Params.from_mjmodel(model))
    strikes = [(r, tr) for r, tr in zip(res["transitions"], runs) if "tipping strike" in r["cause"]]
    assert strikes, res["causes"]
    for r, tr in strikes:
        j, o = (shadow.EDGE_NAMES.index(n) for n in re.findall(EDGE_RE, r["cause"]))
        assert j // 2 != o // 2
        speed = float(re.search(r"at ([\d.]+) m/s", r["cause"]).group(1))
        touch = int(re.search(r"for (\d+) ms", r["cause"]).group(1))
        load = float(re.search(r"carries ([\d.]+) N", r["cause"]).group(1))
        share = float(re.search(r"\((\d+) % of", r["cause"]).group(1))
        k = int(np.searchsorted(t, r["t_mujoco"] - 1e-9))
        assert ez[k - 1, j] > 0 >= ez[k, j] and speed >= shadow.GRAZE_SPEED
        assert abs(ez[k - 1, j] - ez[k - 2, j]) / dt == pytest.approx(speed, abs=0.006)
        assert np.all(ez[k : k + touch, j] <= 0) and ez[k + touch, j] > 0
        k_to = k + int(np.flatnonzero(z[k:] == r["z_to"])[0])
        assert o in shadow.contact_edges(r["z_from"], am.edge_positions(mj["q"][k - 1]))
        after = shadow.contact_edges(r["z_to"], am.edge_positions(mj["q"][k_to]))
        assert o not in after and o ^ 1 in after
        row = min(int(np.searchsorted(tr.t, r["t_mujoco"])), len(tr.t) - 1)
        lam = np.asarray(tr.lam[row])[:, 1]
        assert lam[o] == pytest.approx(load, abs=0.005) and lam[o ^ 1] > 0
        assert 100 * lam[o] / (lam[o] + lam[o ^ 1]) == pytest.approx(share, abs=0.5)

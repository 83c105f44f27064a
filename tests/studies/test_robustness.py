"""``tiltbot robustness``: the family's seeded draws, the success rules, Wilson intervals (against
scipy's), the engines' agreement, and the command end to end (outputs, resume, bad input)."""

import json
import sys

import numpy as np
import pytest
from scipy.stats import binomtest

from tiltbot_mj.apps import cli
from tiltbot_mj.sim import scenario
from tiltbot_mj.sim.log import RolloutLog
from tiltbot_mj.studies import robustness as rb


def _log(z, dt=0.001, fell=False, incomplete=False) -> RolloutLog:
    n = len(z)
    return RolloutLog(
        t=np.arange(n) * dt,
        q=np.zeros((n, 8)),
        qd=np.zeros((n, 8)),
        tau=np.zeros((n, 5)),
        z=np.asarray(z, np.int64),
        zmp=np.full(n, np.nan),
        zmp_bounds=np.full((n, 2), np.nan),
        filter_active=np.zeros(n, bool),
        fell=fell,
        incomplete=incomplete,
    )


@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (28, 30), (1, 1), (57, 200)])
def test_wilson_interval_is_scipys(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert rb.wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_family_draws_are_seeded_and_inside_their_ranges():
    fam = rb.family("target", 2.0)
    a, sa = fam.draw(40, 7)
    b, sb = fam.draw(40, 7)
    c, _ = fam.draw(40, 8)
    assert a == b and sa == sb and a != c
    for v in a:
        assert 0.98 <= v["trajectory.time_scale"] <= 1.02
        assert 0.98 <= v["trajectory.amplitude_scale"] <= 1.02
        assert 0.002 <= v["sim.contact_timeconst"] <= 0.008
        assert 0.7 <= v["sim.mu"] <= 2.0
        assert v["sim.timestep"] in (0.0005, 0.001)
    assert {v["sim.timestep"] for v in a} == {0.0005, 0.001}  # both drawn in 40
    assert len(set(sa)) == 40  # a noise seed each
    assert "sim.control_dt=0.001" in fam.fixed
    design = rb.family("design", 5.0)
    assert design.keys == ["trajectory.time_scale", "trajectory.amplitude_scale"]
    assert design.ranges[0][1:] == pytest.approx((0.95, 1.05))


def test_params_add_or_replace_ranges():
    fam = rb.with_params(
        rb.family("design"), ["trajectory.time_scale=0.9:1.1", "control.kp=300:500"]
    )
    assert dict((k, (lo, hi)) for k, lo, hi in fam.ranges) == {
        "trajectory.time_scale": (0.9, 1.1),
        "trajectory.amplitude_scale": (0.98, 1.02),
        "control.kp": (300.0, 500.0),
    }
    with pytest.raises(ValueError, match="without N"):
        rb.with_params(fam, ["control.kp=1:2:3"])


def test_success_rules_on_made_up_logs():
    # stepover: starts on the reference foot (z 2), ends flat on the other (z 5)
    ok = [2] * 500 + [-1] * 50 + [5] * 600
    assert rb.success(_log(ok), "stand-new")
    flicker = ok[:-300] + [4, 4] + [5] * 298  # 2 ms of tilt: flicker, ignored
    assert rb.success(_log(flicker), "stand-new")
    tilt = ok[:-300] + [4] * 5 + [5] * 295  # 5 ms of tilt in the last 0.5 s: not standing
    assert not rb.success(_log(tilt), "stand-new")
    assert not rb.success(_log([2] * 1200), "stand-new")  # never left the first foot
    assert not rb.success(_log(ok, fell=True), "stand-new")
    assert not rb.success(_log(ok, incomplete=True), "stand-new")
    # the same from the opposite foot: flat on the reference foot at the end
    assert rb.success(_log([5] * 500 + [2] * 600), "stand-new")
    # steps: stance changes of at least 0.15 s each
    walk = ([2] * 300 + [5] * 300) * 3  # five changes
    assert rb.success(_log(walk), "steps:5") and not rb.success(_log(walk), "steps:6")
    assert rb.success(_log([2] * 10), "upright")
    assert not rb.success(_log([2] * 10, fell=True), "upright")
    for bad in ("steps:0", "steps:x", "stand"):
        with pytest.raises(ValueError, match="--success"):
            rb.check_rule(bad)
    assert rb.default_rule("stepover") == "stand-new"
    assert rb.default_rule("walk") == "steps:20"
    assert rb.default_rule("stand") == "upright"


def test_agreement_counts_variants_with_the_same_outcome():
    rows = []
    outcomes = {0: (True, True), 1: (True, False), 2: (False, False), 3: (False, True)}
    for v, (m, h) in outcomes.items():
        rows.append({"variant": v, "engine": "mujoco", "correction": True, "success": m})
        rows.append({"variant": v, "engine": "hybrid", "correction": True, "success": h})
    s = rb.summarize(rows)
    by = {(r["engine"], r["correction"]): r for r in s["rates"]}
    assert by["mujoco", True]["k"] == 2 and by["hybrid", True]["k"] == 2
    (agree,) = s["agreement"]
    assert (agree["k"], agree["n"]) == (2, 4)
    assert agree["ci95"] == pytest.approx(list(rb.wilson(2, 4)))


def test_split_counts_each_side_of_the_line():
    """``split_summary``: the variants on either side of a drawn key's value, counted here by
    hand; the sides add up to the whole study, and a side's agreement uses its variants only."""
    rng = np.random.default_rng(4)
    rows = []
    for v in range(20):
        mu = float(rng.uniform(0.7, 2.0))
        for e in ("mujoco", "hybrid"):
            ok = bool(rng.random() < (0.9 if mu < 1.2 else 0.4))
            rows.append(
                {"variant": v, "engine": e, "correction": True, "success": ok, "sim.mu": mu}
            )
    sp = rb.split_summary(rows, "sim.mu", 1.2)
    assert (sp["key"], sp["at"]) == ("sim.mu", 1.2)
    whole = rb.summarize(rows)
    for i, r in enumerate(whole["rates"]):
        parts = [sp[side]["rates"][i] for side in ("below", "above")]
        assert sum(p["k"] for p in parts) == r["k"] and sum(p["n"] for p in parts) == r["n"]
    for side, keep in (("below", lambda m: m < 1.2), ("above", lambda m: m >= 1.2)):
        sel = [r for r in rows if keep(r["sim.mu"])]
        assert sp[side]["variants"] == len({r["variant"] for r in sel})
        m = [r["success"] for r in sel if r["engine"] == "mujoco"]
        assert sp[side]["rates"][1]["k"] == sum(m)  # rates sorted: hybrid, then mujoco
        by = {}
        for r in sel:
            by.setdefault(r["variant"], set()).add(r["success"])
        assert sp[side]["agreement"][0]["k"] == sum(len(o) == 1 for o in by.values())


def test_split_names_a_drawn_key_and_a_number():
    fam = rb.family("target")
    assert rb.parse_split("sim.mu=1.014", fam) == ("sim.mu", 1.014)
    for bad in ("sim.mu", "control.kp=400", "sim.mu=x", "sim.mu=nan"):
        with pytest.raises(ValueError, match="a drawn key of the family"):
            rb.parse_split(bad, fam)


def test_jobs_scale_the_duration_with_the_tempo():
    jobs, rule = rb.make_runs("walk", rb.family("design"), 3, seed=1, engines=("mujoco",))
    assert rule == "steps:20" and len(jobs) == 6
    base = scenario.load("walk").sim.duration
    for j in jobs:
        sc = scenario.from_dict(j["data"])
        ts = j["values"]["trajectory.time_scale"]
        assert sc.sim.duration == pytest.approx(base * ts)
        assert sc.trajectory.time_scale == pytest.approx(ts)
        assert sc.control.correction is j["correction"]
    assert [j["correction"] for j in jobs] == [True, False] * 3
    assert len({j["hash"] for j in jobs}) == 6


@pytest.mark.slow
def test_command_end_to_end_resumes_and_is_reproducible(tmp_path, capsys):
    """Two variants (contact settings) of a short stand in both engines, correction on: every
    run a row, the
    JSON summary consistent with the table, the same study resumed from its journal, and the
    same seed giving the same table in another directory."""
    args = [
        "robustness",
        "stand",
        "--variants",
        "2",
        "--seed",
        "3",
        "--engine",
        "both",
        "--correction",
        "on",
        "--family",
        "contact",
        "--set",
        "sim.duration=0.3",
        "--workers",
        "1",
        "--json",
        "--quiet",
    ]
    out = tmp_path / "a"
    assert cli.main([*args, "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    table = (out / "robustness.csv").read_text().splitlines()
    assert len(table) == 1 + 4
    header = table[0].split(",")
    rows = [dict(zip(header, line.split(","))) for line in table[1:]]
    assert {(r["variant"], r["engine"]) for r in rows} == {
        (v, e) for v in "01" for e in ("mujoco", "hybrid")
    }
    ok = {
        e: sum(r["success"] == "true" for r in rows if r["engine"] == e)
        for e in ("mujoco", "hybrid")
    }
    assert {r["engine"]: r["k"] for r in summary["rates"]} == ok
    assert summary["agreement"][0]["n"] == 2
    assert "split" not in summary
    assert cli.main([*args, "--out", str(out), "--split", "sim.mu=1.3"]) == 0  # resumed
    split = json.loads(capsys.readouterr().out)["split"]
    below = [r for r in rows if float(r["sim.mu"]) < 1.3]
    assert split["below"]["variants"] + split["above"]["variants"] == 2
    assert sum(r["n"] for r in split["below"]["rates"]) == len(below)
    for f in ("robustness.json", "robustness.png", "robustness.parquet", "journal.jsonl"):
        assert (out / f).stat().st_size > 0
    assert cli.main([*args, "--out", str(out)]) == 0  # resumed: nothing rerun
    capsys.readouterr()
    assert json.loads((out / "robustness.json").read_text())["resumed"] == 4
    other = tmp_path / "b"
    assert cli.main([*args, "--out", str(other)]) == 0
    capsys.readouterr()

    def cols(path):  # the table without the wall time
        lines = [line.split(",") for line in (path / "robustness.csv").read_text().splitlines()]
        i = lines[0].index("wall_s")
        return [line[:i] + line[i + 1 :] for line in lines]

    assert cols(out) == cols(other)


def test_shipped_stepover_meets_its_rule_only_with_correction(model):
    """The paper's result at the shipped settings: with the filter the stepover ends flat on
    the new foot, without it it does not (MuJoCo)."""
    from tiltbot_mj.sim import rollout

    on = rollout.run(model, scenario.load("stepover"))
    off = rollout.run(model, scenario.load("stepover", ["control.correction=false"]))
    assert rb.success(on, "stand-new") and not rb.success(off, "stand-new")


@pytest.mark.slow
def test_shipped_stepover_keeps_the_contrast_over_a_fresh_family(tmp_path, capsys):
    """The robust stepover over 12 variants of the target family (a seed no design study used):
    with correction it succeeds in 11 or more in each engine, without it fails in 10 or more,
    and the engines agree on 10 or more outcomes each way (the design before the robust tuning
    succeeded in about 70 % in MuJoCo: 8 of 12 expected)."""
    args = ["robustness", "stepover", "--variants", "12", "--seed", "101", "--engine", "both"]
    out = tmp_path / "study"
    assert cli.main([*args, "--workers", "1", "--json", "--quiet", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    k = {(r["engine"], r["correction"]): r["k"] for r in summary["rates"]}
    for engine in ("mujoco", "hybrid"):
        assert k[engine, True] >= 11, k
        assert 12 - k[engine, False] >= 10, k
    assert all(a["k"] >= 10 and a["n"] == 12 for a in summary["agreement"]), summary["agreement"]


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--variants", "0"], "--variants must be positive"),
        (["--success", "stand"], "--success 'stand'"),
        (["--param", "control.kp=1:2:3"], "without N"),
        (["--percent", "-1"], "--percent must be positive"),
        (["--family", "nope"], "invalid choice"),
        (["--family", "design", "--set", "sim.mu=0"], "sim.mu must be positive"),
        # a key the family draws would replace the set value without a word
        (["--set", "sim.contact_timeconst=0.003"], "--set sim.contact_timeconst: the family"),
        (["--family", "contact", "--set", "sim.mu=1.5"], "--set sim.mu: the family"),
        (["--split", "sim.muu=1"], "--split 'sim.muu=1'"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, extra, words):
    out = tmp_path / "out"
    rc = cli.main(["robustness", "stand", "--variants", "1", "--out", str(out), *extra])
    stdout, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2 and stdout == "" and len(lines) == 1 and words in lines[0], err
    assert not out.exists()


@pytest.mark.parametrize("command", ["robustness", "sweep"])
def test_dask_scheduler_without_distributed_names_the_extra(command, tmp_path, monkeypatch, capsys):
    """Without dask.distributed installed (``None`` in sys.modules makes its import fail),
    ``--dask-scheduler`` is bad input naming the extra, before anything is written."""
    monkeypatch.setitem(sys.modules, "distributed", None)
    out = tmp_path / "out"
    argv = [command, "stand", "--dask-scheduler", "tcp://127.0.0.1:1", "--out", str(out)]
    if command == "sweep":
        argv += ["--param", "control.kp=300:400:2"]
    rc = cli.main(argv)
    _, err = capsys.readouterr()
    assert rc == 2 and "pip install 'tiltbot_mj[cluster]'" in err and len(err.splitlines()) == 1
    assert not out.exists()

"""tiltbot tune: CMA-ES over a scenario's trajectory parameters.

The objective is checked on logs built by hand (each term against its definition); the search
is checked end to end: a stepover perturbed so that it falls even with the ZMP filter is
recovered by ``tiltbot tune`` within a stated budget for several seeds (the budget has a
margin over the seeds measured, so that the test does not hang on one seed's random stream),
the written file loads and runs, and the same seed writes the same bytes (one worker and two).
The flags: --goal, --set, --force, --sigma, and a diverged rollout (penalty; exit 3 when no
rollout completes).
"""

import math

import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.apps import cli
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.sim import scenario as S
from tiltbot_mj.sim.log import RolloutLog
from tiltbot_mj.sim.rollout import run
from tiltbot_mj.studies import tune

# the rise onto the taller pose after the lift (make_motions): the leg from poses[loop_from - 2]
# (the old foot lifted) to poses[loop_from - 1] (the taller pose)
RISE_INDEX = S.read_toml(S.find("stepover"))["trajectory"]["loop_from"] - 2
RISE = f"trajectory.durations[{RISE_INDEX}]"
# Regression pin (rollouts), with a margin over CMA-ES's random stream: over seeds 0..7 the
# first working candidate of this recovery came at rollout 2, 3, 10, 7, 3, 4, 9, 3 (measured
# when the test was written); twice the worst of those.
RECOVERY_BUDGET = 20
RECOVERY_SEEDS = (1, 2, 3)


def _log(z, zmp=None, fell=False, tau=0.0):
    n = len(z)
    zmp = np.zeros(n) if zmp is None else np.asarray(zmp, float)
    return RolloutLog(
        t=np.arange(n) * 0.1,
        q=np.zeros((n, 8)),
        qd=np.zeros((n, 8)),
        tau=np.full((n, 5), tau),
        z=np.asarray(z),
        zmp=zmp,
        filter_active=np.zeros(n, bool),
        zmp_bounds=np.tile([-0.08, 0.08], (n, 1)),
        fell=fell,
    )


def test_objective_terms_follow_their_definitions():
    J, terms = tune.objective(_log([2, 2, 2, 2, 2, 2]), "stand")
    assert terms["zmp_margin"] == pytest.approx(1.0)  # ZMP at the centre of the foot
    assert J == pytest.approx(0.0)
    zmp = np.full(6, 0.05)  # half way to the edge
    J, terms = tune.objective(_log([2] * 6, zmp, tau=1.0), "stand")
    assert terms["zmp_margin"] == pytest.approx(0.5)
    assert terms["effort"] == pytest.approx(5.0)  # 5 joints at 1 N m
    assert J == pytest.approx(0.5 + 0.1 * 5.0)
    J, terms = tune.objective(_log([2, 2, 3, 3, 3, 3], fell=True), "stand", duration=1.0)
    assert terms["fell"] == 1.0 and terms["final_unstable"] == 1.0
    assert terms["off_mode"] == pytest.approx(1.0)  # every row after the settle time, missing too
    # a stepover that never lands
    J, terms = tune.objective(_log([2] * 6), "stepover")
    assert terms["not_landed"] == 1.0


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    out = str(tmp_path / "t.toml")
    for args in (
        ["--budget", "0"],
        ["--param", "trajectory.nope[0]"],
        ["--param", "trajectory.durations[99]"],
        ["--param", f"{RISE}=0.5:0.1"],
        ["--param", f"{RISE}=a:b"],
        ["--param", f"{RISE}=0.3:0.5"],
    ):
        assert cli.main(["tune", "stepover", "--out", out, "--quiet", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("tiltbot: error:") and "\n" not in err
    assert not (tmp_path / "t.toml").exists()


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """The stepover with the rise after the lift made 5x faster (0.08 s)."""
    d = S.read_toml(S.find("stepover"))
    d["trajectory"]["durations"][RISE_INDEX] = 0.08
    p = tmp_path_factory.mktemp("tune") / "stepover_fast_rise.toml"
    p.write_text(motions.to_toml(d))
    return p


@pytest.mark.slow  # 80 stepover rollouts
@pytest.mark.parametrize("seed", RECOVERY_SEEDS)
def test_tune_recovers_a_perturbed_stepover(perturbed, tmp_path, capsys, seed):
    model = load_model()
    start = run(model, S.load(str(perturbed)))
    assert start.fell  # it falls, even with the filter
    out = tmp_path / "a.toml"
    args = [
        "tune",
        str(perturbed),
        "--param",
        f"{RISE}=0.05:0.5",
        "--budget",
        str(RECOVERY_BUDGET),
        "--seed",
        str(seed),
    ]
    assert cli.main([*args, "--out", str(out)]) == 0
    line = capsys.readouterr().out
    assert "objective" in line and str(out) in line
    sc = S.load(str(out))  # the written file loads ...
    log = run(model, sc)  # ... and runs: a working stepover
    t_land = motions.landing_time(log.t, log.z)
    assert not log.fell and log.z[-1] == 5 and math.isfinite(t_land)
    assert tune.landed_other_side(log)
    if seed != RECOVERY_SEEDS[0]:
        return
    # same seed, two workers: the same file, byte for byte; no overwrite without --force
    out2 = tmp_path / "b.toml"
    assert cli.main([*args, "--out", str(out2), "--workers", "2", "--quiet"]) == 0
    assert out2.read_bytes() == out.read_bytes()
    assert cli.main([*args, "--out", str(out2), "--quiet"]) == 2


# ----------------------------------------------------------------------------- flags

SHORT_STAND = ["--set", "sim.duration=0.3"]


def _objectives(path) -> tuple[float, float]:
    """The start's and the best objective that the written file's header reports."""
    import re

    m = re.search(r"objective ([-+.\deE]+) -> ([-+.\deE]+)", path.read_text())
    return float(m[1]), float(m[2])


def test_goal_selects_the_objective(tmp_path, capsys):
    """--budget 1 scores the start only; --goal decides which objective scores it: the
    header's number is tune.objective of that rollout under the chosen goal (the stand never
    lands on the other side, so the stepover goal adds the not-landed term)."""
    sc = S.load("stand", ["sim.duration=0.3"])
    log = run(load_model(), sc)
    want = {g: tune.objective(log, g, duration=0.3)[0] for g in tune.GOALS}
    assert want["stepover"] >= want["stand"] + 4.0
    for goal in (None, "stand", "stepover"):
        out = tmp_path / f"{goal}.toml"
        argv = ["tune", "stand", *SHORT_STAND, "--budget", "1", "--out", str(out), "--quiet"]
        assert cli.main(argv + (["--goal", goal] if goal else [])) == 0
        start, best = _objectives(out)
        assert start == best == pytest.approx(want[goal or "stand"], rel=1e-5)
        assert f"goal {goal or 'stand'}" in out.read_text()


def test_set_changes_the_tuned_scenario_and_force_overwrites(tmp_path, capsys):
    out = tmp_path / "t.toml"
    argv = ["tune", "stand", *SHORT_STAND, "--budget", "1", "--out", str(out), "--quiet"]
    assert cli.main([*argv, "--set", "control.kp=321"]) == 0
    assert S.load(str(out)).control.kp == 321.0
    first = out.read_bytes()
    assert cli.main([*argv, "--set", "control.kp=432"]) == 2  # exists: refused, untouched
    assert "--force" in capsys.readouterr().err and out.read_bytes() == first
    assert cli.main([*argv, "--set", "control.kp=432", "--force"]) == 0
    assert S.load(str(out)).control.kp == 432.0


def test_sigma_is_the_first_generations_spread(monkeypatch, tmp_path):
    """--sigma F: CMA-ES's first generation scatters around the start with a standard
    deviation of F times each range. The rollouts are replaced by a cheap cost that records
    the candidates (the search, not the robot, is under test here)."""
    # the stand's frequency 0.5 Hz and amplitude[2] 0.05 rad in the middle of their ranges
    # (away from the bounds, where cma folds the samples back)
    keys = ["trajectory.frequency=0:1", "trajectory.amplitude[2]=0:0.1"]
    data = S.load("stand").to_dict()
    u0 = np.array([data["trajectory"]["frequency"], data["trajectory"]["amplitude"][2] / 0.1])
    assert u0 == pytest.approx([0.5, 0.5])
    popsize = 4 + int(3 * math.log(2))
    spread = {}
    for sigma in (0.02, 0.2):
        seen = []

        def fake(job, seen=seen):
            x = np.array([v for _, v in job[1]])
            seen.append(x)
            return float(np.sum((x - [0.7, 0.07]) ** 2))

        monkeypatch.setattr(tune, "_evaluate", fake)
        out = tmp_path / f"s{sigma}.toml"
        argv = [
            "tune",
            "stand",
            "--budget",
            "41",
            "--seed",
            "3",
            "--sigma",
            str(sigma),
            "--out",
            str(out),
            "--quiet",
        ]
        for k in keys:
            argv += ["--param", k]
        assert cli.main(argv) == 0
        assert len(seen) == 41
        u = np.array(seen[1 : 1 + popsize]) / [1.0, 0.1]  # the first generation, unit cube
        spread[sigma] = float(np.sqrt(np.mean((u - u0) ** 2)))
    # 12 draws of a normal with std sigma: their RMS is within a factor 2 of sigma but for a
    # probability of 0.4 % (chi-square, 12 degrees of freedom); the seed fixes the draws
    for sigma, rms in spread.items():
        assert 0.5 * sigma < rms < 2 * sigma, spread


def test_a_diverging_candidate_is_penalised_and_never_chosen(monkeypatch, tmp_path, capsys):
    """A range of control.kp that reaches gains at which the stand diverges: those rollouts
    score DIVERGED_COST (each is checked to diverge when run directly), the search goes on,
    exit 0, and the written gain runs without diverging."""
    scored = []
    real = tune._evaluate

    def recording(job):
        f = real(job)
        scored.append((job[1][0][1], f))
        return f

    monkeypatch.setattr(tune, "_evaluate", recording)
    out = tmp_path / "kp.toml"
    assert (
        cli.main(
            [
                "tune",
                "stand",
                *SHORT_STAND,
                "--param",
                "control.kp=100:1e9",
                "--budget",
                "9",
                "--seed",
                "1",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    model = load_model()
    diverged = [kp for kp, f in scored if f == tune.DIVERGED_COST]
    assert diverged, scored
    from tiltbot_mj.sim.rollout import SimulationDiverged

    for kp in diverged[:2]:
        with pytest.raises(SimulationDiverged):
            run(model, S.load("stand", ["sim.duration=0.3", f"control.kp={kp!r}"]))
    start, best = _objectives(out)
    assert best <= start < tune.DIVERGED_COST
    assert not run(model, S.load(str(out))).incomplete


def test_no_completed_rollout_exits_3_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "t.toml"
    rc = cli.main(
        [
            "tune",
            "stand",
            "--set",
            "control.kp=1e9",
            *SHORT_STAND,
            "--budget",
            "3",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 3, err
    assert err.startswith("tiltbot: error:") and "\n" not in err and "diverged" in err
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- --robust


def test_robust_objective_adds_the_contrast_to_the_plain_objective(model):
    """Over one unperturbed variant the robust cost is the plain objective of the corrected run
    plus CONTRAST_WEIGHT when the uncorrected run succeeds too: a short stand stands either
    way (+4), the shipped stepover falls without the filter (+0)."""
    from tiltbot_mj.studies import robustness

    for name, sets, contrast in (
        ("stand", ["sim.duration=0.3"], tune.CONTRAST_WEIGHT),
        ("stepover", [], 0.0),
    ):
        sc = S.load(name, sets)
        data = sc.to_dict()
        on = run(model, sc)
        off = run(model, S.load(name, [*sets, "control.correction=false"]))
        goal = "stepover" if name == "stepover" else "stand"
        rule = "stand-new" if goal == "stepover" else "upright"
        assert robustness.success(off, rule) == (contrast > 0)
        want = tune.objective(on, goal, duration=sc.sim.duration)[0] + contrast
        got = tune.robust_objective(data, [], goal, [([], 0)], ("mujoco",))
        assert got == pytest.approx(want, rel=1e-12)


def test_robust_tuning_scores_every_candidate_on_the_same_variants(monkeypatch, tmp_path):
    """Common random numbers: every candidate of one tuning sees the same K variants (drawn
    from --seed), another seed draws others."""
    calls = []

    def fake(data, values, goal, variants, engines):
        calls.append((tuple(tuple(a) for a, _ in variants), tuple(s for _, s in variants)))
        return float(sum(v for _, v in values)) / 1e3  # below DIVERGED_COST

    monkeypatch.setattr(tune, "robust_objective", fake)
    for seed in (1, 2):
        out = tmp_path / f"r{seed}.toml"
        argv = ["tune", "stand", "--robust", "3", "--family", "contact", "--budget", "5"]
        argv += ["--param", "control.kp=300:500", "--seed", str(seed), "--out", str(out)]
        assert cli.main([*argv, "--quiet"]) == 0
    first, second = calls[:5], calls[5:]
    assert len(first) == len(second) == 5
    assert len(set(first)) == 1 and len(set(second)) == 1 and first[0] != second[0]
    assignments, seeds = first[0]
    assert len(assignments) == 3 and len(set(seeds)) == 3
    assert all("sim.control_dt=0.001" in a for a in assignments)


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--robust", "2", "--param", "trajectory.time_scale"], "also drawn by the family"),
        (["--engine", "both"], "apply only with --robust"),
        (["--robust", "0"], "--robust must be positive"),
    ],
)
def test_robust_bad_input_exits_2(tmp_path, capsys, extra, words):
    out = tmp_path / "t.toml"
    rc = cli.main(["tune", "stepover", "--budget", "2", "--out", str(out), *extra])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1 and words in err, err
    assert not out.exists()


def test_min_load_steers_the_search_to_a_plan_without_take_off(monkeypatch, tmp_path):
    """With every rollout scored alike, --min-load is the only signal: the search slows the
    hopping stepover's second weight-shift and rise legs until no single-support leg asks for
    less than 0.3 M g (read back from the written plan by tiltbot_mj.motions.feasibility)."""
    monkeypatch.setattr(tune, "objective", lambda log, *a, **k: (0.0, {}))
    model = load_model()
    start = tune.least_load(model, S.load("stepover_hopping"))
    assert start < 0  # the hopping stepover plans take-offs (docs/motions.md)
    assert tune.plan_penalty(model, S.load("stepover_hopping"), 0.3) == pytest.approx(
        tune.PLAN_WEIGHT * (0.3 - start)
    )
    out = tmp_path / "feasible.toml"
    argv = ["tune", "stepover_hopping", "--min-load", "0.3", "--budget", "40", "--seed", "2"]
    argv += ["--param", "trajectory.durations[6]=0.1:0.6"]
    argv += ["--param", "trajectory.durations[8]=0.1:0.6", "--out", str(out), "--quiet"]
    argv += ["--set", "sim.duration=3.2"]
    assert cli.main(argv) == 0
    tuned = S.load(str(out))
    assert tune.least_load(model, tuned) >= 0.3
    assert tune.plan_penalty(model, tuned, 0.3) == 0.0
    assert "least single-support load 0.3 M g" in out.read_text()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["stepover", "--min-load", "2"], "--min-load must be a share of the weight"),
        (["stand", "--min-load", "0"], "--min-load reads a key-pose plan"),
    ],
)
def test_min_load_bad_input(tmp_path, capsys, argv, words):
    out = tmp_path / "x.toml"
    assert cli.main(["tune", *argv, "--budget", "2", "--out", str(out), "--quiet"]) == 2
    assert words in capsys.readouterr().err and not out.exists()

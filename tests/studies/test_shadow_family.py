"""Shadowing over a family of variants (``tiltbot validate --shadow --variants N``).

References: a variant drawn from the contact family is shadowed as ``shadow.shadow`` shadows
the case at the drawn settings (another path to the same model); the pooled interval is
checked by its coverage over simulated clustered data, where the Wilson interval alone falls
short, and against the normal interval it reduces to for runs of one transition each.
"""

import json
import math

import numpy as np
import pytest
from cli_helpers import run_cli
from scipy import stats

import tiltbot_mj
from tiltbot_mj.sim import scenario
from tiltbot_mj.studies import robustness, shadow, shadow_family, validate


@pytest.fixture(scope="module")
def model():
    return tiltbot_mj.load_model()


def test_the_pooled_interval_covers_clustered_shares():
    """Runs whose own shares differ (a share per run drawn from a Beta law, 40 transitions
    each): over 1500 simulated studies of 12 runs the interval holds the true share about 95 %
    of the time, where the Wilson interval of the pooled counts, which takes the transitions as
    independent, holds it far less often."""
    rng = np.random.default_rng(3)
    a, b, runs, per_run = 3.0, 1.0, 12, 40
    truth = a / (a + b)
    hit_pooled = hit_wilson = 0
    trials = 1500
    for _ in range(trials):
        n = np.full(runs, per_run)
        k = rng.binomial(per_run, rng.beta(a, b, runs))
        lo, hi = shadow_family.pooled_interval(k, n)
        hit_pooled += lo <= truth <= hi
        wl, wh = robustness.wilson(int(k.sum()), int(n.sum()))
        hit_wilson += wl <= truth <= wh
    assert 0.92 <= hit_pooled / trials <= 0.99
    assert hit_wilson / trials < 0.75


def test_the_pooled_interval_of_single_transitions_is_the_normal_one():
    """Runs of one transition each: the cluster-robust half width is the closed form
    ``t_{N-1} sqrt(p (1 - p) / (N - 1))``, widened to the Wilson interval where that is wider;
    runs that all agree give the Wilson interval; no transition gives nan."""
    k = np.array([1] * 14 + [0] * 6)
    p, N = 0.7, 20
    half = stats.t.ppf(0.975, N - 1) * math.sqrt(p * (1 - p) / (N - 1))
    wl, wh = robustness.wilson(14, 20)
    lo, hi = shadow_family.pooled_interval(k, np.ones(N))
    assert lo == pytest.approx(min(p - half, wl), abs=1e-12)
    assert hi == pytest.approx(max(p + half, wh), abs=1e-12)
    assert shadow_family.pooled_interval([6, 6, 6], [6, 6, 6]) == robustness.wilson(18, 18)
    assert all(math.isnan(x) for x in shadow_family.pooled_interval([0, 0], [0, 0]))
    with pytest.raises(ValueError, match="0 <= k <= n"):
        shadow_family.pooled_interval([3], [2])


def test_a_contact_variant_is_shadowed_at_its_drawn_settings(model):
    """The first variant of the contact family shadows ``drop_edge`` as ``shadow.shadow`` does
    at the drawn time constant, friction and step: the same records. (A variant that left the
    model's contact as it was would give the defaults' records: they differ here.)"""
    fam = robustness.family("contact")
    res = shadow_family.shadow_family(["drop_edge"], 2, seed=4, family="contact", model=model)
    (row,) = res["scenarios"]
    v0 = row["variants"][0]["values"]
    direct = shadow.shadow(
        model,
        ["drop_edge"],
        timestep=v0["sim.timestep"],
        timeconst=v0["sim.contact_timeconst"],
        mu=v0["sim.mu"],
    )["scenarios"][0]["transitions"]
    mine = [{k: x[k] for k in x if k != "variant"} for x in row["transitions"] if x["variant"] == 0]
    assert mine == direct
    defaults = shadow.shadow(model, ["drop_edge"])["scenarios"][0]["transitions"]
    assert [x["t_mujoco"] for x in defaults] != [x["t_mujoco"] for x in direct]
    assert set(v0) == set(fam.keys)
    # each variant states the settings its run had: the drawn ones, the model's damping ratio
    for v in row["variants"]:
        got = (v["mujoco_timestep"], v["mujoco_timeconst"], v["mu"], v["mujoco_dampratio"])
        want = (v["values"]["sim.timestep"], v["values"]["sim.contact_timeconst"])
        assert got == (*want, v["values"]["sim.mu"], float(model.geom_solref[0, 1]))
    # the pooled shares are the hits of all variants over all their transitions
    n = len(row["transitions"])
    assert row["predicted_5ms"] == sum(x["hit_5ms"] for x in row["transitions"]) / n
    assert sum(v["transitions"] for v in row["variants"]) == n


def test_a_design_variant_reaches_its_scenario(model):
    """A design-family variant of the stepover runs with its drawn tempo and amplitudes, and
    its duration scaled with the tempo."""
    fam = robustness.family("design", 4.0)
    base = scenario.load("stepover").sim.duration
    (values, assignments), _ = shadow_family.variants(fam, 2, 7, base)
    m, case = shadow_family.variant_case(
        model, shadow.ShadowCase("stepover", False), values, assignments
    )
    assert case.duration == pytest.approx(base * values["trajectory.time_scale"])
    assert abs(values["trajectory.time_scale"] - 1) > 1e-4
    assert m.opt.timestep == model.opt.timestep  # the design family leaves the contact alone
    sc = scenario.load("stepover", assignments)
    assert sc.trajectory.time_scale == values["trajectory.time_scale"]
    assert sc.trajectory.amplitude_scale == values["trajectory.amplitude_scale"]


def test_cli_variants_json_is_reproducible(capsys):
    args = ["validate", "--shadow", "--case", "drop_edge", "--variants", "2", "--family"]
    rc, text, err = run_cli([*args, "contact", "--seed", "5", "--json"], capsys)
    assert rc == 0, err
    (r,) = json.loads(text)["scenarios"]
    assert r["case"] == "drop_edge" and r["family"]["name"] == "contact" and len(r["variants"]) == 2
    assert {x["variant"] for x in r["transitions"]} == {0, 1}
    for key in ("predicted_2ms_ci95", "predicted_5ms_ci95"):
        lo, hi = r[key]
        assert 0 <= lo <= r[key[:-5]] <= hi <= 1
    rc, again, _ = run_cli([*args, "contact", "--seed", "5", "--json"], capsys)
    assert rc == 0 and again == text
    rc, human, err = run_cli([*args, "contact", "--seed", "5"], capsys)
    assert rc == 0 and "2 variants (contact family, seed 5)" in human and "within 5 ms" in human


@pytest.mark.parametrize(
    "args, words",
    [
        (["--variants", "2"], "--shadow"),
        (["--shadow", "--seed", "3"], "--variants"),
        (["--shadow", "--variants", "0"], "--variants must be positive"),
        (["--shadow", "--variants", "2", "--plot", "x"], "--plot"),
        (["--shadow", "--variants", "2", "--baseline", "0.004"], "--baseline"),
        (["--shadow", "--variants", "2", "--mu", "2"], "--mu is drawn"),
        (["--shadow", "--variants", "2", "--case", "drop_edge_soft"], "no scenario"),
        (["--shadow", "--variants", "2", "--family", "nope"], "--family"),
        (
            ["--shadow", "--variants", "2", "--case", "drop_edge", "--family", "design"],
            "cannot vary",
        ),
    ],
)
def test_cli_variants_bad_input(args, words, capsys):
    rc, out, err = run_cli(["validate", *args], capsys)
    assert rc == 2 and words in err and err.count("\n") == 1 and out == ""


def test_a_restart_in_double_support_is_not_read_as_an_exchange_of_feet(model):
    """Variant 0 of the stepover's design family (seed 1): restarted 20 ms before MuJoCo lifts
    the old foot, the rigid run lifts it a few ms early, so that the double support it shows
    after the restart is shorter than the 20 ms of an exchange of feet. Counted from where the
    double support began (after the landing), the lift is predicted within 5 ms; counted from
    the restart, the run would read as lifting at once, 20 ms early."""
    fam = robustness.family("design")
    (values, assignments), *_ = shadow_family.variants(
        fam, 1, 1, scenario.load("stepover").sim.duration
    )
    m, case = shadow_family.variant_case(
        model, shadow.ShadowCase("stepover", True), values, assignments
    )
    r = shadow.shadow_case(m, case)
    i = next(k for k, x in enumerate(r["transitions"]) if x["z_from"] == -1)
    rec, traj = r["transitions"][i], r["_runs"][1][i]
    assert rec["z_to"] == 5 and rec["t_mujoco"] - rec["t_restart"] == pytest.approx(0.020)
    assert rec["z_hybrid"] == 5 and abs(rec["gap_ms"]) <= 5 and rec["hit_5ms"]
    from_restart = validate.hybrid_segments(traj)
    assert from_restart[0] == (pytest.approx(rec["t_restart"]), 5)

"""tiltbot tune: CMA-ES over a scenario's trajectory parameters.

The objective is checked on logs built by hand (each term against its definition); the search
is checked end to end: a stepover perturbed so that it falls even with the ZMP filter is
recovered by ``tiltbot tune`` within a small stated budget, the written file loads and runs,
and the same seed writes the same bytes (with one worker and with two).
"""

import math

import numpy as np
import pytest

from tiltbot_mj import load_model
from tiltbot_mj.apps import cli
from tiltbot_mj.motions import stepover as motions
from tiltbot_mj.studies import tune
from tiltbot_mj.sim import scenario as S
from tiltbot_mj.sim.log import RolloutLog
from tiltbot_mj.sim.rollout import run

# the rise onto the taller pose after the lift (make_motions): the leg from poses[loop_from - 2]
# (the old foot lifted) to poses[loop_from - 1] (the taller pose)
RISE_INDEX = S.read_toml(S.find("stepover"))["trajectory"]["loop_from"] - 2
RISE = f"trajectory.durations[{RISE_INDEX}]"
RECOVERY_BUDGET = 10               # rollouts


def _log(z, zmp=None, fell=False, tau=0.0):
    n = len(z)
    zmp = np.zeros(n) if zmp is None else np.asarray(zmp, float)
    return RolloutLog(t=np.arange(n) * 0.1, q=np.zeros((n, 8)), qd=np.zeros((n, 8)),
                      tau=np.full((n, 5), tau), z=np.asarray(z), zmp=zmp,
                      filter_active=np.zeros(n, bool),
                      zmp_bounds=np.tile([-0.08, 0.08], (n, 1)), fell=fell)


def test_objective_terms_follow_their_definitions():
    J, terms = tune.objective(_log([2, 2, 2, 2, 2, 2]), "stand")
    assert terms["zmp_margin"] == pytest.approx(1.0)   # ZMP at the centre of the foot
    assert J == pytest.approx(0.0)
    zmp = np.full(6, 0.05)                             # half way to the edge
    J, terms = tune.objective(_log([2] * 6, zmp, tau=1.0), "stand")
    assert terms["zmp_margin"] == pytest.approx(0.5)
    assert terms["effort"] == pytest.approx(5.0)       # 5 joints at 1 N m
    assert J == pytest.approx(0.5 + 0.1 * 5.0)
    J, terms = tune.objective(_log([2, 2, 3, 3, 3, 3], fell=True), "stand", duration=1.0)
    assert terms["fell"] == 1.0 and terms["final_unstable"] == 1.0
    assert terms["off_mode"] == pytest.approx(1.0)    # every row after the settle time, missing too
    # a stepover that never lands
    J, terms = tune.objective(_log([2] * 6), "stepover")
    assert terms["not_landed"] == 1.0


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    out = str(tmp_path / "t.toml")
    for args in (["--budget", "0"], ["--param", "trajectory.nope[0]"],
                 ["--param", "trajectory.durations[99]"], ["--param", f"{RISE}=0.5:0.1"],
                 ["--param", f"{RISE}=a:b"], ["--param", f"{RISE}=0.3:0.5"]):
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


def test_tune_recovers_a_perturbed_stepover(perturbed, tmp_path, capsys):
    model = load_model()
    start = run(model, S.load(str(perturbed)))
    assert start.fell                                    # it falls, even with the filter
    out = tmp_path / "a.toml"
    args = ["tune", str(perturbed), "--param", f"{RISE}=0.05:0.5", "--budget",
            str(RECOVERY_BUDGET), "--seed", "1"]
    assert cli.main([*args, "--out", str(out)]) == 0
    line = capsys.readouterr().out
    assert "objective" in line and str(out) in line
    sc = S.load(str(out))                                # the written file loads ...
    log = run(model, sc)                                 # ... and runs: a working stepover
    t_land = motions.landing_time(log.t, log.z)
    assert not log.fell and log.z[-1] == 5 and math.isfinite(t_land)
    assert tune.landed_other_side(log)
    # same seed, two workers: the same file, byte for byte; no overwrite without --force
    out2 = tmp_path / "b.toml"
    assert cli.main([*args, "--out", str(out2), "--workers", "2", "--quiet"]) == 0
    assert out2.read_bytes() == out.read_bytes()
    assert cli.main([*args, "--out", str(out2), "--quiet"]) == 2

"""Diverging simulations (exit 3, log kept and marked incomplete), an interrupted sweep (real
signals; finished rows kept and resumed), and reproducibility of both engines.

The MuJoCo engine's divergence by a large gain is tested in ``test_cli``; here: MuJoCo's own
warning (a non-finite control), both failures of the hybrid engine (step-size collapse, too
many events), and that nothing but the one error line reaches stderr.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from cli_helpers import default_signals, run_cli

from tiltbot_mj import hybrid
from tiltbot_mj.sim import io
from tiltbot_mj.studies import sweep

REPO = pathlib.Path(__file__).resolve().parents[2]


def _diverged(out: pathlib.Path, err: str, rows_max: int) -> dict:
    """Check the exit-3 contract on ``out`` and the stderr text; return the summary."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert " t = " in lines[0] and "mode" in lines[0] and "z = " in lines[0], lines[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["incomplete"] is True and summary["error"] in lines[0]
    log = io.read_npz(out / "log.npz")
    assert 0 < log["t"].size == summary["rows"] < rows_max
    for k in ("q", "qd", "tau"):
        assert np.all(np.isfinite(log[k])), k  # no NaN rows reported as a result
    assert summary["simulated_time"] == pytest.approx(float(log["t"][-1]))
    return summary


@pytest.mark.slow  # a fresh interpreter per engine
@pytest.mark.parametrize("engine", ["mujoco", "hybrid"])
def test_non_finite_torque_exit_3_one_line(engine, tmp_path):
    """kp = 1e308 makes the torque overflow to inf at the first error: MuJoCo warns (bad
    ctrl), the hybrid integrator's step size collapses. A real process, so that anything
    MuJoCo prints or numpy warns would show on stderr; its log file must not appear."""
    out = tmp_path / "o"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tiltbot_mj",
            "run",
            "stand",
            "--engine",
            engine,
            "--duration",
            "0.2",
            "--set",
            "control.kp=1e308",
            "--out",
            str(out),
            "--quiet",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert p.returncode == 3, p.stderr
    summary = _diverged(out, p.stderr, 201)
    assert summary["engine"] == engine
    word = "bad ctrl" if engine == "mujoco" else "step size"
    assert word in summary["error"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["o"]  # no MUJOCO_LOG.TXT


def test_hybrid_too_many_events_exit_3(tmp_path, capsys, monkeypatch):
    """The hybrid engine's event limit (Zeno not caught) stops the run at the first touchdown
    of a drop when the limit is 0; the rows of the flight before it are kept."""
    simulate = hybrid.simulate
    monkeypatch.setattr(hybrid, "simulate", lambda *a, **k: simulate(*a, **k, max_events=0))
    out = tmp_path / "o"
    rc, _, err = run_cli(
        ["run", "drop_flat", "--engine", "hybrid", "--duration", "0.15", "--out", out, "--quiet"],
        capsys,
    )
    assert rc == 3, err
    summary = _diverged(out, err, 151)
    assert "more than 0 events" in summary["error"]
    # The drop from 3 cm lands after sqrt(2 h / g) = 78 ms: the log ends there, in flight.
    t_touch = np.sqrt(2 * 0.03 / 9.81)
    assert summary["simulated_time"] == pytest.approx(t_touch, abs=2e-3)
    assert set(io.read_npz(out / "log.npz")["z"].tolist()) == {0}


# ----------------------------------------------------------------------------- sweep signals

# Four jobs of 8 s of standing each (about a second of computing apiece, several on a busy
# machine): once the first job's journal line is there, the next one is far from done.
SWEEP_PARAM = "control.kp=300:600:4"
SWEEP_SETS = ["sim.duration=8.0"]
SWEEP_ARGS = ["stand", "--param", SWEEP_PARAM, "--workers", "1", "--set", *SWEEP_SETS, "--quiet"]


@pytest.mark.slow  # a sweep process and its resume
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_sweep_keeps_rows_and_resumes(sig, tmp_path):
    out = tmp_path / "s"
    journal = out / sweep.JOURNAL
    p = subprocess.Popen(
        [sys.executable, "-m", "tiltbot_mj", "sweep", *SWEEP_ARGS, "--out", str(out)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_signals,
    )
    deadline = time.monotonic() + 300
    # ready: one job finished (the pool runs), the other three to go
    while not (journal.exists() and journal.read_text().count("\n") >= 1):
        assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
        time.sleep(0.02)
    p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 128 + sig, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    lines = journal.read_text().splitlines()
    kept = {json.loads(x)["row"]["job"]: json.loads(x)["row"]["wall_s"] for x in lines}
    assert 1 <= len(kept) < 4  # finished rows kept, whole lines only; not all jobs ran
    names = {x.name for x in out.iterdir()}
    assert not any(n.startswith(io.TMP_PREFIX) for n in names)
    assert "results.csv" not in names  # written only when all jobs are done
    # Resume: the journal's jobs are not rerun (same wall_s), the rest are, 4 rows in all.
    res = sweep.run_sweep(
        "stand", [sweep.parse_param(SWEEP_PARAM)], out, overrides=SWEEP_SETS, workers=1
    )
    assert res.resumed == len(kept)
    assert [r["job"] for r in res.rows] == list(range(4))
    for r in res.rows:
        if r["job"] in kept:
            assert r["wall_s"] == kept[r["job"]]
    with open(out / "results.csv") as f:
        assert len(f.read().splitlines()) == 5


# ----------------------------------------------------------------------------- reproducibility


def _arrays(path):
    return io.read_npz(path / "log.npz")


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["mujoco", "hybrid"])
def test_same_command_twice_bit_identical_both_engines(engine, tmp_path, capsys):
    """Same command twice: identical bytes in every log array; another --seed changes the
    log only when the scenario has noise (the seed is the only source of randomness)."""
    base = ["run", "drop_edge", "--engine", engine, "--duration", "0.1", "--quiet"]
    noisy = ["--set", "initial.noise=0.02", "--set", "initial.noise_qd=0.1"]

    def run(name, *extra):
        rc, _, err = run_cli([*base, *extra, "--out", tmp_path / name], capsys)
        assert rc == 0, err
        return _arrays(tmp_path / name)

    a, b = run("a", "--seed", "5", *noisy), run("b", "--seed", "5", *noisy)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k
    c = run("c", "--seed", "6", *noisy)
    assert a["q"].tobytes() != c["q"].tobytes()
    # Without noise the seed has no effect, and the default seed is reproducible too.
    d, e, f = run("d", "--seed", "5"), run("e", "--seed", "6"), run("f")
    for k in d:
        assert d[k].tobytes() == e[k].tobytes() == f[k].tobytes(), k

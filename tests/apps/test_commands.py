"""Every ``tiltbot`` command and every flag that changes what it does, each by a visible effect
on its outputs: the flag's own promise checked against an independent expectation (a closed
form, a direct library call, a scaling law), not against numbers copied from a run.

Areas: ``--version``; ``run --no-correction`` and ``--model``; ``analyze`` (Newton refinement,
the converged/stable verdict, ``--json``, ``--engine mujoco``, its flags and bad input);
``sweep --random/--seed``, ``--engine hybrid``, ``--dask-scheduler`` (a live cluster and an
address where nothing listens), ``--force``, incomplete rows (exit 3); ``tune --goal``,
``--sigma``, ``--set``, ``--force``, a diverged rollout (penalty, and exit 3 when none
completes); ``validate --whole-run``, ``--timestep``/``--timeconst``, its text table;
``bench``'s table; and real SIGINT/SIGTERM in ``tune --out`` and while ``run --render`` writes
its video.
"""

import importlib.metadata
import json
import math
import pathlib
import re
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest
from test_cli import REPO, error_lines, interrupt_mid_run, run_cli, run_proc, snapshot

from tiltbot_mj.model import paths
from tiltbot_mj.sim import io, rollout, scenario
from tiltbot_mj.studies import sweep
from tiltbot_mj.studies.bench_targets import ROWS


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("tiltbot: error: "), lines[0]
    return lines[0]


# ----------------------------------------------------------------------------- --version


def test_version_prints_the_installed_version():
    p = run_proc(["--version"])
    assert p.returncode == 0 and p.stderr == ""
    assert p.stdout.strip() == f"tiltbot {importlib.metadata.version('tiltbot_mj')}"


# ----------------------------------------------------------------------------- run


@pytest.mark.slow
def test_no_correction_leaves_the_filter_inactive(tmp_path, capsys):
    """The walk's first second needs the ZMP filter (it acts in some control steps); with
    --no-correction it never acts, and --no-correction is --set control.correction=false."""
    base = ["run", "walk", "--duration", "1.0", "--quiet"]
    on, off, setf = (tmp_path / n for n in ("on", "off", "set"))
    assert run_cli([*base, "--out", on], capsys)[0] == 0
    assert run_cli([*base, "--no-correction", "--out", off], capsys)[0] == 0
    assert run_cli([*base, "--set", "control.correction=false", "--out", setf], capsys)[0] == 0
    a, b, c = (io.read_npz(d / "log.npz") for d in (on, off, setf))
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (on, off))
    assert a["filter_active"].any() and sa["correction"] is True
    assert sa["filter_active_fraction"] == pytest.approx(a["filter_active"].mean())
    assert not b["filter_active"].any() and sb["correction"] is False
    assert sb["filter_active_fraction"] == 0.0
    assert a["tau"].tobytes() != b["tau"].tobytes()  # the filter changed the torques
    for k in b:
        assert b[k].tobytes() == c[k].tobytes(), k


def _heavy_model(path: pathlib.Path) -> pathlib.Path:
    """A copy of models/tiltbot.xml with every body's mass and inertia doubled."""
    xml = paths.default_model_path().read_text()

    def double(m):
        inertia = " ".join(repr(2 * float(v)) for v in m.group(2).split())
        return f'mass="{2 * float(m.group(1))!r}" diaginertia="{inertia}"'

    heavy, n = re.subn(r'mass="([^"]+)" diaginertia="([^"]+)"', double, xml)
    assert n == 6  # two feet, four links
    path.write_text(heavy)
    return path


@pytest.mark.slow
def test_model_path_is_the_model_simulated(tmp_path, capsys):
    """Doubling every mass and inertia scales M(q), the bias and the contact forces by 2: the
    same motion needs twice the torques. So with --model HEAVY the log's q stays (to rounding)
    and its tau doubles; with the flag ignored tau would stay the same."""
    heavy = _heavy_model(tmp_path / "heavy.xml")
    base = ["run", "walk", "--duration", "0.5", "--quiet"]
    assert run_cli([*base, "--out", tmp_path / "a"], capsys)[0] == 0
    assert run_cli([*base, "--model", heavy, "--out", tmp_path / "b"], capsys)[0] == 0
    a, b = io.read_npz(tmp_path / "a" / "log.npz"), io.read_npz(tmp_path / "b" / "log.npz")
    assert np.abs(a["tau"]).max() > 0.5
    np.testing.assert_allclose(b["q"], a["q"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(b["tau"], 2 * a["tau"], rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- sweep

QUICK = ["--set", "sim.duration=0.05", "--workers", "1", "--quiet"]


def _results(out: pathlib.Path) -> list[dict]:
    import csv

    with open(out / "results.csv") as f:
        return list(csv.DictReader(f))


def _num(cell: str) -> float:
    return math.nan if cell == "" else float(cell)


@pytest.mark.slow
def test_sweep_random_sets_are_k_draws_repeated_by_their_seed(tmp_path, capsys):
    """--random K --seed S: K rows, each value inside [LO, HI]; the same seed again is the
    same sweep (every job found in the journal, none rerun); another seed other values."""
    argv = [
        "sweep",
        "stand",
        "--param",
        "control.kp=200:600",
        "--param",
        "trajectory.amplitude[2]=0.05:0.15",
        "--random",
        "3",
        *QUICK,
    ]
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli([*argv, "--seed", "1", "--out", a], capsys)[0] == 0
    rows = _results(a)
    assert [int(r["job"]) for r in rows] == [0, 1, 2]
    kp = [float(r["control.kp"]) for r in rows]
    amp = [float(r["trajectory.amplitude[2]"]) for r in rows]
    assert all(200 <= v <= 600 for v in kp) and all(0.05 <= v <= 0.15 for v in amp)
    assert len(set(kp)) == 3 and len(set(amp)) == 3
    before = (a / "results.csv").read_bytes()
    rc, out, _ = run_cli([*argv[:-1], "--seed", "1", "--out", a], capsys)  # not --quiet
    assert rc == 0 and "3 jobs (3 from the journal)" in out
    assert json.loads((a / "sweep.json").read_text())["resumed"] == 3
    assert (a / "results.csv").read_bytes() == before
    assert run_cli([*argv, "--seed", "2", "--out", b], capsys)[0] == 0
    kp2 = [float(r["control.kp"]) for r in _results(b)]
    assert len(kp2) == 3 and not set(kp2) & set(kp)


def test_sweep_engine_hybrid_runs_the_hybrid_engine(tmp_path, capsys, model):
    """--engine hybrid: each row holds the metrics of that job's hybrid rollout (run here
    directly), which differ from the MuJoCo rollout's."""
    out = tmp_path / "h"
    argv = [
        "sweep",
        "drop_edge",
        "--param",
        "control.kp=300:500:2",
        "--engine",
        "hybrid",
        "--set",
        "sim.duration=0.1",
        "--workers",
        "1",
        "--quiet",
        "--out",
        out,
    ]
    assert run_cli(argv, capsys)[0] == 0
    assert json.loads((out / "sweep.json").read_text())["engine"] == "hybrid"
    for row in _results(out):
        sc = scenario.load("drop_edge", ["sim.duration=0.1", f"control.kp={row['control.kp']}"])
        hyb = sweep.metrics(model, rollout.run(model, sc, engine="hybrid"))
        mj = sweep.metrics(model, rollout.run(model, sc, engine="mujoco"))
        assert float(row["distance"]) == pytest.approx(hyb["distance"], rel=1e-12, abs=1e-15)
        assert _num(row["zmp_margin"]) == pytest.approx(hyb["zmp_margin"], rel=1e-12, nan_ok=True)
        assert hyb["distance"] != mj["distance"]


def test_sweep_on_a_dask_cluster_from_the_command_line(tmp_path, capsys, model):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "d"
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        addr = cluster.scheduler_address
        argv = [
            "sweep",
            "stand",
            "--param",
            "control.kp=300:500:2",
            "--set",
            "sim.duration=0.05",
            "--dask-scheduler",
            addr,
            "--quiet",
            "--out",
            out,
        ]
        assert run_cli(argv, capsys)[0] == 0
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["dask_scheduler"] == addr and meta["workers"] == 2  # the cluster's threads
    for row in _results(out):
        sc = scenario.load("stand", ["sim.duration=0.05", f"control.kp={row['control.kp']}"])
        direct = sweep.metrics(model, rollout.run(model, sc))
        assert float(row["distance"]) == pytest.approx(direct["distance"], rel=1e-12, abs=1e-15)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # dask's 10 s connect timeout in a fresh interpreter
def test_sweep_to_an_address_where_nothing_listens_is_bad_input(tmp_path):
    """A port on loopback with nothing listening: exit 2 after dask's connect timeout, one
    line naming the address, nothing written (not even the output directory)."""
    pytest.importorskip("distributed")
    addr = f"tcp://127.0.0.1:{_free_port()}"
    before = snapshot(tmp_path)
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tiltbot_mj",
            "sweep",
            "stand",
            "--param",
            "control.kp=300:400:2",
            "--set",
            "sim.duration=0.05",
            "--dask-scheduler",
            addr,
            "--out",
            str(tmp_path / "s"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert p.returncode == 2, p.stderr
    line = _one_error_line(p.stderr)
    assert addr in line and "--dask-scheduler" in line
    assert p.stdout == "" and snapshot(tmp_path) == before


@pytest.mark.slow
def test_sweep_force_discards_the_journal_of_another_sweep(tmp_path, capsys):
    out = tmp_path / "s"
    first = ["sweep", "stand", "--param", "control.kp=300:400:2", *QUICK, "--out", out]
    other = ["sweep", "stand", "--param", "control.kd=30:50:2", *QUICK, "--out", out]
    assert run_cli(first, capsys)[0] == 0
    journal = (out / sweep.JOURNAL).read_text()
    rc, _, err = run_cli(other, capsys)
    assert rc == 2 and "--force" in _one_error_line(err)
    assert (out / sweep.JOURNAL).read_text() == journal  # refused: untouched
    assert run_cli([*other, "--force"], capsys)[0] == 0
    ids = {json.loads(x)["sweep"] for x in (out / sweep.JOURNAL).read_text().splitlines()}
    old_ids = {json.loads(x)["sweep"] for x in journal.splitlines()}
    assert len(ids) == 1 and not ids & old_ids  # only the new sweep's lines
    rows = _results(out)
    assert [float(r["control.kd"]) for r in rows] == [30.0, 50.0]
    assert "control.kp" not in rows[0]


@pytest.mark.slow
def test_sweep_with_a_diverging_job_exits_3_and_writes_every_output(tmp_path, capsys):
    """control.kp = 1e9 makes the stand diverge (as `tiltbot run` shows with exit 3): that
    job's row is incomplete, the other is not, every output is written, exit 3, one line."""
    out = tmp_path / "s"
    rc, _, err = run_cli(
        [
            "sweep",
            "stand",
            "--param",
            "control.kp=400:1e9:2",
            "--set",
            "sim.duration=0.2",
            "--workers",
            "1",
            "--quiet",
            "--out",
            out,
        ],
        capsys,
    )
    assert rc == 3, err
    line = _one_error_line(err)
    assert "1 of 2 jobs diverged" in line
    assert {p.name for p in out.iterdir()} == set(sweep.OUTPUTS) | {sweep.JOURNAL}
    rows = _results(out)
    assert [r["incomplete"] for r in rows] == ["false", "true"]
    # the same rollout through `tiltbot run` diverges too
    rc, _, _ = run_cli(
        [
            "run",
            "stand",
            "--set",
            "control.kp=1e9",
            "--duration",
            "0.2",
            "--quiet",
            "--out",
            tmp_path / "r",
        ],
        capsys,
    )
    assert rc == 3


# ----------------------------------------------------------------------------- signals

SIGNALS = [signal.SIGINT, signal.SIGTERM]


def _signal_word(sig) -> str:
    return "SIGINT" if sig == signal.SIGINT else "SIGTERM"


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
def test_signal_during_tune_writes_no_file(tmp_path, sig):
    """A real signal while CMA-ES runs its rollouts (the bar has counted some of the 200):
    exit 130/143, one error line, and no tuned file, not even a temporary one."""
    out = tmp_path / "t.toml"
    rc, text, _ = interrupt_mid_run(["tune", "stepover", "--budget", "200", "--out", out], sig)
    assert rc == 128 + sig, text
    lines = error_lines(text)
    assert len(lines) == 1 and _signal_word(sig) in lines[0] and "Traceback" not in text
    assert list(tmp_path.iterdir()) == []


# the video's bar ("video: ...| n/total [") past its first frame
VIDEO_MID_RUN = r"video:\s*\d+%\|[^|]*\|\s*(?P<n>[1-9]\d*)/(?P<total>\d+) \["


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
def test_signal_while_the_video_is_written_keeps_the_finished_files(tmp_path, sig):
    """A real signal while ``run --render`` encodes its video (its bar has counted frames,
    short of the 601 of 20 s at 30 fps): the log, CSV and plots written before it are
    complete, the video and the summary (written after it) are absent, no temporary file."""
    out = tmp_path / "o"
    rc, text, m = interrupt_mid_run(
        ["run", "stand", "--duration", "20", "--render", "--out", out], sig, pattern=VIDEO_MID_RUN
    )
    assert int(m["total"]) == 601
    assert rc == 128 + sig, text
    lines = error_lines(text)
    assert len(lines) == 1 and _signal_word(sig) in lines[0] and "Traceback" not in text
    names = {p.name for p in out.iterdir()}
    assert names == {"log.npz", "log.csv", "plot.png", "snapshots.png"}, names
    log = io.read_npz(out / "log.npz")
    assert log["t"].shape == (20001,) and log["t"][-1] == pytest.approx(20.0)
    with open(out / "log.csv") as f:
        assert sum(1 for _ in f) == 20002
    from PIL import Image

    for png in ("plot.png", "snapshots.png"):
        Image.open(out / png).load()


# ----------------------------------------------------------------------------- analyze


def _analyze_json(*args) -> dict:
    p = subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", "analyze", *args, "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=3600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def walk_analysis():
    return _analyze_json("walk")


@pytest.mark.slow  # minutes: two Jacobians of ten columns plus Newton steps
def test_analyze_walk_finds_a_converged_stable_fixed_point(walk_analysis, model):
    """``tiltbot analyze walk --json``: Newton's steps shrink the residual of the approach to
    a small one, and the fixed point is checked by evaluating the return map there afresh;
    the verdict follows from the multipliers it reports."""
    from tiltbot_mj.studies import stroboscopic

    r = walk_analysis
    assert r["engine"] == "hybrid" and r["converged"] is True and r["stable"] is True
    assert r["residual"] < 1e-9
    assert r["newton"] and r["newton"][-1][1] == r["residual"]  # refined by Newton
    # Newton shrinks the approach's residual a thousandfold, or down to round-off (1e-13)
    assert r["residual"] < r["approach"][-1]
    assert r["residual"] < max(1e-3 * r["approach"][-1], 1e-13)
    # the verdict from the numbers: |lambda| < 1, and the moduli at eps and eps/4 agree
    lam = np.array(r["floquet_multipliers"])
    moduli = np.hypot(lam[:, 0], lam[:, 1])
    np.testing.assert_allclose(moduli, r["moduli"], rtol=1e-12, atol=0)
    assert moduli.max() < 1.0
    # (the finite differences' noise is ~1e-7 of the Jacobian's unit scale)
    np.testing.assert_allclose(r["moduli_eps4"][0], moduli[0], rtol=1e-3, atol=1e-6)
    # P(x*) = x*: one period of the hybrid closed loop from the reported fixed point
    sc = scenario.load("walk")
    sm = stroboscopic.StroboscopicMap(model, sc, r["phase"], cycle=r["cycles"])
    x = np.array(r["fixed_point"])
    fx, _ = sm.evaluate(x)
    assert np.linalg.norm(fx - x) < 1e-8


@pytest.mark.slow
def test_analyze_text_shows_the_result(walk_analysis, monkeypatch, capsys):
    """Without --json: the same result as lines (the computation replaced by its result)."""
    from tiltbot_mj.studies import analyze

    monkeypatch.setattr(analyze, "analyze", lambda *a, **k: walk_analysis)
    rc, out, err = run_cli(["analyze", "walk"], capsys)
    assert rc == 0 and err == ""
    assert f"residual |P(x*) - x*| = {walk_analysis['residual']:.2e}" in out
    assert out.count("|   |") == len(walk_analysis["moduli"])  # one line per multiplier
    assert "converged (eps and eps/4 agree)" in out and out.rstrip().endswith("stable")


def test_analyze_flags_reach_the_analysis(monkeypatch, capsys):
    """Each flag is handed to the analysis (which is replaced by a recorder here)."""
    from tiltbot_mj.studies import analyze

    seen = {}

    def record(model, sc, engine, eps, cycles, **opts):
        seen.update(engine=engine, eps=eps, cycles=cycles, kp=sc.control.kp, **opts)
        raise ValueError("recorded")

    monkeypatch.setattr(analyze, "analyze", record)
    rc, _, err = run_cli(
        [
            "analyze",
            "walk",
            "--eps",
            "1e-5",
            "--cycles",
            "3",
            "--newton",
            "1",
            "--phase",
            "0.25",
            "--set",
            "control.kp=350",
        ],
        capsys,
    )
    assert rc == 2 and "recorded" in err
    assert seen == dict(engine="hybrid", eps=1e-5, cycles=3, newton=1, phase=0.25, kp=350.0)
    seen.clear()
    run_cli(["analyze", "walk", "--engine", "mujoco", "--height", "0.01"], capsys)
    assert seen == dict(
        engine="mujoco",
        eps=None,
        cycles=None,
        newton=2,
        height=0.01,
        kp=scenario.load("walk").control.kp,
    )


@pytest.mark.slow
def test_analyze_mujoco_engine_runs_to_a_result():
    """--engine mujoco (touchdown section): twelve multipliers of the free coordinates, a
    verdict that needs convergence, and the section at the default height."""
    r = _analyze_json("walk", "--engine", "mujoco", "--newton", "0")
    assert r["engine"] == "mujoco" and "touchdown" in r["section"]
    assert r["section_height"] == 0.005 and r["eps"] == 1e-2
    assert len(r["moduli"]) == len(r["free"]) == 12 and len(r["fixed_point"]) == 13
    assert np.all(np.isfinite(r["moduli"])) and math.isfinite(r["residual"])
    assert (not r["stable"]) or r["converged"]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["nosuch"], "unknown scenario"),
        (["drop_flat"], "not periodic"),
        (["walk", "--eps", "0"], "--eps must be positive"),
        (["walk", "--eps", "nan"], "--eps must be finite"),
        (["walk", "--cycles", "x"], "--cycles must be an integer"),
        (["walk", "--cycles", "-1"], "cycles must be a non-negative integer"),
        (["walk", "--newton", "1.5"], "--newton must be an integer"),
        (["walk", "--phase", "0"], "--phase must be positive"),
        (["walk", "--height", "-0.01"], "--height must be positive"),
        (["walk", "--set", "control.nosuch=1"], "unknown --set key"),
        (["walk", "--engine", "bullet"], "invalid choice"),
    ],
)
def test_analyze_bad_input(argv, words, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(["analyze", *argv], capsys)
    assert rc == 2 and out == ""
    assert words in _one_error_line(err)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- validate


def _validate(*args) -> dict:
    p = subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", "validate", *args, "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=1800,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    (row,) = json.loads(p.stdout)["scenarios"]
    return row


@pytest.mark.slow  # two validations in fresh interpreters
def test_validate_finer_mujoco_settings_approach_the_rigid_model():
    """--timestep and --timeconst set MuJoCo's step and contact time constant (echoed), and
    a finer step with a stiffer contact brings MuJoCo's drop closer to the rigid model's:
    the touchdown gap and the q difference shrink. The rigid touchdown is the free fall's
    sqrt(2 h / g) from 3 cm."""
    coarse = _validate("--case", "drop_flat")
    fine = _validate("--case", "drop_flat", "--timestep", "0.0005", "--timeconst", "0.002")
    assert (coarse["mujoco_timestep"], coarse["mujoco_timeconst"]) == (0.001, 0.004)
    assert (fine["mujoco_timestep"], fine["mujoco_timeconst"]) == (0.0005, 0.002)
    assert fine["transitions_hybrid"][0] == pytest.approx(math.sqrt(2 * 0.03 / 9.81), abs=1e-4)
    assert fine["max_transition_gap_s"] < coarse["max_transition_gap_s"]
    assert fine["q_rms"] < coarse["q_rms"]


def test_validate_text_table_shows_each_case(monkeypatch, capsys, model):
    """The table (no --json): one line per case with the verdict, both mode sequences and
    the numbers of the result (a real validation, then printed)."""
    from tiltbot_mj.studies import validate

    res = validate.validate(model, ["drop_flat"])
    monkeypatch.setattr(validate, "validate", lambda *a, **k: res)
    rc, out, err = run_cli(["validate", "--case", "drop_flat"], capsys)
    assert rc == 0 and err == ""
    (r,) = res["scenarios"]
    line = next(ln for ln in out.splitlines() if ln.startswith("drop_flat"))
    assert ("agrees" if r["agrees"] else "DIFFERS") in line
    assert f"mujoco {r['modes_mujoco']} hybrid {r['modes_hybrid']}" in line
    assert f"gap {r['max_transition_gap_s'] * 1e3:.2f} ms" in line
    assert f"alpha rms {r['alpha_rms']:.2e} rad" in line


@pytest.mark.slow  # the stepover in both engines
def test_validate_whole_run_compares_the_whole_motion():
    r = _validate("--case", "stepover", "--whole-run")
    assert r["window_s"] == pytest.approx(r["duration_s"])


# ----------------------------------------------------------------------------- bench


@pytest.mark.slow  # a quick bench still runs every section
def test_bench_prints_its_table():
    p = subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", "bench", "--quick"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=1800,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    lines = p.stdout.strip().splitlines()
    assert lines[0].startswith("tiltbot bench (quick;")
    targets = lines.index("  targets:")
    sections, rows = lines[:targets], lines[targets + 1 :]
    for words in ("closed loop (", "M + N + G", "hybrid simulator", "render ", "sweep of "):
        (line,) = [ln for ln in sections if ln.strip().startswith(words.split()[0])]
        assert words in line or "failed" in line or "not available" in line, line
    target_rows = [ln for ln in rows if ln.startswith("    ")]
    names = [ln.split(":")[0].strip() for ln in target_rows]
    assert names == list(ROWS)  # every row of the targets, in order (their contract: test_bench)
    for ln in target_rows:  # a verdict, or why the row was not measured
        assert re.search(r"target (met|NOT met), goal (met|NOT met)$", ln) or (
            ln.startswith("    analyze_walk: not run with --quick")
        ), ln
    goals = [ln for ln in lines if ln.strip().startswith("goal ")]
    assert len(goals) == 3 and all(re.search(r"\((met|NOT met|not measured)\)", g) for g in goals)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "argv, words",
    [
        (["scenarios", "--nosuch"], "unrecognized arguments"),
        (["run", "stand", "--engine", "bullet"], "unknown engine"),
        (["validate", "--case", "nosuch"], "unknown case"),
        (["validate", "--timeconst", "0"], "--timeconst must be a positive"),
        (["analyze", "walk", "--eps", "-1"], "--eps must be positive"),
        (["tune", "stand", "--sigma", "0"], "--sigma must be in (0, 1]"),
        (["tune", "stand", "--sigma", "nan"], "--sigma must be in (0, 1]"),
        (["tune", "stand", "--workers", "0"], "--workers must be positive"),
        (["tune", "stand", "--goal", "fly"], "invalid choice"),
        (["tune", "stand", "--set", "control.kp=abc"], "control.kp must be a number"),
        (["tune", "stand", "--out", "nodir/t.toml"], "does not exist"),
        (["sweep", "stand", "--param", "control.kp=1:2", "--workers", "1"], "has no N"),
        (
            [
                "sweep",
                "stand",
                "--param",
                "control.kp=1:2:2",
                "--dask-scheduler",
                "nonsense://x",
                "--workers",
                "1",
            ],
            "--dask-scheduler",
        ),
        (["bench", "--quick", "--nosuch"], "unrecognized arguments"),
    ],
)
def test_every_command_rejects_bad_input(argv, words, tmp_path, monkeypatch, capsys):
    """Exit 2, one line naming the problem, nothing on stdout, nothing written."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(argv, capsys)
    assert rc == 2 and out == "", err
    assert words in _one_error_line(err)
    assert list(tmp_path.iterdir()) == []

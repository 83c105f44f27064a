"""Bad input from the command line and to the library.

Command line (``tiltbot run`` and ``tiltbot sweep``, plus ``bench``'s parser): exit status 2,
exactly one line on stderr naming the problem and the fix, no traceback, nothing on stdout, and
nothing written anywhere (the test runs in an empty working directory and compares every file
below it before and after). The cases of ``test_cli._bad_cases`` are reused here, one test
each, and extended by the cases that list does not hold. Library: one-line ``ValueError`` /
``TypeError`` naming the argument, for wrong shapes, non-numbers and non-finite arrays.
"""

import os
import pathlib
import subprocess
import sys
import tempfile

import mujoco
import numpy as np
import pytest
from test_cli import _bad_cases, run_cli, snapshot

from tiltbot_mj import hybrid
from tiltbot_mj.control import controller as control
from tiltbot_mj.control.trajectories import CosineBlendTrajectory, CosineTrajectory
from tiltbot_mj.model import paths
from tiltbot_mj.model.analytic import AnalyticModel

REPO = pathlib.Path(__file__).resolve().parents[2]
SWEEP = ["--param", "control.kp=300:400:2", "--workers", "1", "--quiet"]


def _files(tmp: pathlib.Path) -> dict:
    """Input files of the extra cases, written into ``tmp``."""
    fifo = tmp / "fifo.xml"
    os.mkfifo(fifo)  # is_file() is False: reading it would block
    (tmp / "latin1.toml").write_bytes(b'name = "caf\xe9"\n')
    (tmp / "bad.toml").write_text("[sim\nduration = 1\n")
    (tmp / "notxml.xml").write_text("not xml at all\n")
    (tmp / "afile").write_text("x")
    # A valid MJCF with the tiltbot's joints, bodies and motors but one edge site missing.
    xml = paths.default_model_path().read_text()
    start = xml.index('<site name="opp_edge_pos"')
    (tmp / "nosite.xml").write_text(xml[:start] + xml[xml.index("/>", start) + 2 :])
    (tmp / "relmodel.toml").write_text('[sim]\nduration = 0.1\nmodel = "nosuch.xml"\n')
    return dict(fifo=fifo, tmp=tmp)


# (id, argv after the command with {tmp} for the case directory, words in the message)
RUN_EXTRA = [
    (
        "recovery-leg-fraction",
        ["stepover", "--set", "control.recovery_legs=[9.5]"],
        "recovery_legs must be non-negative integers",
    ),
    (
        "correction-leg-fraction",
        ["walk", "--set", "control.correction_legs=[1.5]"],
        "correction_legs must be non-negative integers",
    ),
    (
        "recovery-kp-zero",
        ["stepover", "--set", "control.recovery_kp=0"],
        "control.recovery_kp must be positive",
    ),
    (
        "recovery-without-legs",
        ["stand", "--set", "control.recovery_legs=[0]"],
        "recovery_legs needs a key-pose trajectory",
    ),
    ("model-fifo", ["stand", "--model", "{tmp}/fifo.xml"], "is not a file"),
    ("model-missing-site", ["stand", "--model", "{tmp}/nosite.xml"], "missing sites opp_edge_pos"),
    ("model-via-set", ["stand", "--set", "sim.model={tmp}/notxml.xml"], "is not XML"),
    ("model-relative-to-scenario", ["{tmp}/relmodel.toml"], "nosuch.xml does not exist"),
    ("scenario-not-utf8", ["{tmp}/latin1.toml"], "is not UTF-8"),
    ("scenario-file-missing", ["{tmp}/missing.toml"], "does not exist"),
    ("duration-nan", ["stand", "--duration", "nan"], "--duration must be finite"),
    ("duration-inf", ["stand", "--duration", "inf"], "--duration must be finite"),
    ("duration-text", ["stand", "--duration", "long"], "--duration must be a number"),
    (
        "set-duration-overflow",
        ["stand", "--set", "sim.duration=1e400"],
        "sim.duration must be finite",
    ),
    (
        "set-duration-string",
        ["stand", "--set", 'sim.duration="1"'],
        "sim.duration must be a number",
    ),
    ("set-duration-zero", ["stand", "--set", "sim.duration=0"], "sim.duration must be positive"),
    ("set-timestep-nan", ["stand", "--set", "sim.timestep=nan"], "sim.timestep must be finite"),
    ("set-timestep-too-big", ["stand", "--set", "sim.timestep=0.002"], "exceeds 1 ms"),
    (
        "set-control-dt-nan",
        ["stand", "--set", "sim.control_dt=nan"],
        "sim.control_dt must be finite",
    ),
    ("set-kp-minus-inf", ["stand", "--set", "control.kp=-inf"], "control.kp must be finite"),
    ("set-torque-limit-zero", ["stand", "--set", "control.torque_limit=0"], "must be positive"),
    (
        "set-q0-text-element",
        ["stand", "--set", 'initial.q0=[0,0,0,0,0,0,0,"a"]'],
        "initial.q0 must be (8,)",
    ),
    (
        "set-q0-inf",
        ["stand", "--set", "initial.q0=[0,0,0,0,0,0,0,inf]"],
        "initial.q0 must be finite",
    ),
    ("set-bool-as-number", ["stand", "--set", "control.correction=0"], "must be true or false"),
    ("set-name-number", ["stand", "--set", "name=1"], "name must be a string"),
    ("set-int-as-float", ["stand", "--set", "trajectory.loop_from=1.5"], "must be an integer"),
    ("set-no-equals", ["stand", "--set", "control.kp"], "is not KEY=VALUE"),
    ("set-section", ["stand", "--set", "control=1"], "names a section"),
    ("set-unknown-section", ["stand", "--set", "nosuch.kp=1"], "unknown --set key"),
    ("fps-nan", ["stand", "--fps", "nan"], "--fps must be an integer"),
    ("fps-zero-render", ["stand", "--render", "--fps", "0"], "--fps must be positive"),
    ("width-3841", ["stand", "--render", "--width", "3841"], "larger than 3840x2160"),
    ("width-odd", ["stand", "--render", "--width", "641"], "odd side"),
    ("engine-empty", ["stand", "--engine", ""], "unknown engine"),
    ("out-unwritable", ["stand", "--out", "/proc/tiltbot-out"], "is not writable"),
    ("unknown-option", ["stand", "--nosuch"], "unrecognized arguments"),
]

SWEEP_CASES = [
    ("unknown-scenario", ["nosuch", *SWEEP], "unknown scenario"),
    ("malformed-toml", ["{tmp}/bad.toml", *SWEEP], "not valid TOML"),
    ("unknown-set-key", ["stand", *SWEEP, "--set", "control.nosuch=1"], "unknown --set key"),
    ("set-wrong-type", ["stand", *SWEEP, "--set", "control.kd=abc"], "control.kd must be a number"),
    ("set-nan", ["stand", *SWEEP, "--set", "control.kd=nan"], "control.kd must be finite"),
    ("duration-zero", ["stand", *SWEEP, "--set", "sim.duration=0"], "must be positive"),
    ("timestep-negative", ["stand", *SWEEP, "--set", "sim.timestep=-1"], "must be positive"),
    ("timestep-too-big", ["stand", *SWEEP, "--set", "sim.timestep=0.002"], "exceeds 1 ms"),
    ("engine", ["stand", *SWEEP, "--engine", "bullet"], "invalid choice"),
    ("model-missing", ["stand", *SWEEP, "--set", "sim.model={tmp}/missing.xml"], "does not exist"),
    ("model-not-xml", ["stand", *SWEEP, "--set", "sim.model={tmp}/notxml.xml"], "is not XML"),
    ("model-fifo", ["stand", *SWEEP, "--set", "sim.model={tmp}/fifo.xml"], "is not a file"),
    (
        "model-other-robot",
        ["stand", *SWEEP, "--set", "sim.model={tmp}/nosite.xml"],
        "not a tiltbot",
    ),
    ("out-under-a-file", ["stand", *SWEEP, "--out", "{tmp}/afile/sub"], "is not a directory"),
    ("out-is-a-file", ["stand", *SWEEP, "--out", "{tmp}/afile"], "not a directory"),
    ("out-unwritable", ["stand", *SWEEP, "--out", "/proc/tiltbot-sweep"], "is not writable"),
    ("param-nan", ["stand", "--param", "control.kp=1:nan:2", "--workers", "1"], "finite"),
    ("param-unknown-key", ["stand", "--param", "control.nope=1:2:2", "--workers", "1"], "unknown"),
    (
        "param-value-rejected",
        ["stand", "--param", "control.kp=-3:1:2", "--workers", "1"],
        "control.kp must be positive",
    ),
    ("workers-zero", ["stand", *SWEEP, "--workers", "0"], "--workers must be a positive"),
    ("random-zero", ["stand", *SWEEP, "--random", "0"], "--random must be a positive"),
    ("random-text", ["stand", *SWEEP, "--random", "x"], "invalid int value"),
]


def _reused_ids() -> list[str]:
    with tempfile.TemporaryDirectory() as d:
        return [f"{i}-{words}" for i, (_, words) in enumerate(_bad_cases(pathlib.Path(d)))]


def _check(argv, words, tmp_path, monkeypatch, capsys, out_default=True):
    """Run ``tiltbot ARGV`` in ``tmp_path`` (the working directory); check the contract."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    if out_default and "--out" not in argv:
        argv = [*argv, "--out", out]
    before = snapshot(tmp_path)
    rc, stdout, err = run_cli(argv, capsys)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("tiltbot: error: ") and words in lines[0], lines[0]
    assert "Traceback" not in err and stdout == ""
    assert not out.exists()
    assert snapshot(tmp_path) == before  # nothing written, not even MuJoCo's log file


@pytest.mark.parametrize("index", range(len(_reused_ids())), ids=_reused_ids())
def test_run_bad_input_from_test_cli(index, tmp_path, monkeypatch, capsys):
    extra, words = _bad_cases(tmp_path)[index]
    _check(["run", *extra, "--quiet"], words, tmp_path, monkeypatch, capsys)


def _fill(argv, tmp):
    return [a.replace("{tmp}", str(tmp)) for a in argv]


@pytest.mark.parametrize("argv, words", [c[1:] for c in RUN_EXTRA], ids=[c[0] for c in RUN_EXTRA])
def test_run_bad_input(argv, words, tmp_path, monkeypatch, capsys):
    _files(tmp_path)
    _check(["run", *_fill(argv, tmp_path), "--quiet"], words, tmp_path, monkeypatch, capsys)


@pytest.mark.parametrize(
    "argv, words", [c[1:] for c in SWEEP_CASES], ids=[c[0] for c in SWEEP_CASES]
)
def test_sweep_bad_input(argv, words, tmp_path, monkeypatch, capsys):
    _files(tmp_path)
    _check(["sweep", *_fill(argv, tmp_path)], words, tmp_path, monkeypatch, capsys)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["bench", "--nosuch"], "unrecognized arguments"),
        (["nosuch"], "invalid choice"),
        ([], "required"),
    ],
)
def test_other_commands_bad_input(argv, words, tmp_path, monkeypatch, capsys):
    _check(argv, words, tmp_path, monkeypatch, capsys, out_default=False)


def test_existing_output_directory_is_left_unchanged(tmp_path, monkeypatch, capsys):
    """Bad input with an existing (non-empty) output directory and --force: untouched."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "log.npz").write_bytes(b"an earlier run")
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    for argv in (
        ["run", "stand", "--set", "control.kp=nan"],
        ["sweep", "stand", *SWEEP, "--set", "control.kp=nan"],
    ):
        rc, _, err = run_cli([*argv, "--out", out, "--force"], capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1
        assert snapshot(tmp_path) == before


@pytest.mark.slow  # a fresh interpreter per case
@pytest.mark.parametrize(
    "command, argv, words",
    [
        ("run", ["stand", "--model", "{tmp}/fifo.xml"], "is not a file"),
        ("run", ["{tmp}/latin1.toml"], "is not UTF-8"),
        ("sweep", ["stand", *SWEEP, "--set", "sim.model={tmp}/nosite.xml"], "not a tiltbot"),
        ("sweep", ["stand", *SWEEP, "--out", "{tmp}/afile/sub"], "is not a directory"),
    ],
)
def test_bad_input_through_the_interpreter(command, argv, words, tmp_path):
    """The same contract from a real ``python -m tiltbot_mj`` process (no traceback at all)."""
    _files(tmp_path)
    argv = _fill(argv, tmp_path)
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    before = snapshot(tmp_path)
    p = subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", command, *argv],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and p.stdout == ""
    assert snapshot(tmp_path) == before


# ----------------------------------------------------------------------------- library


def _lib_cases(model):
    am = AnalyticModel()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    traj = CosineTrajectory(np.zeros(5), np.zeros(5), 1.0, 0.0)
    ctrl = control.Controller(model, traj)
    zf = control.ZmpFilter(model)
    z5, z8 = np.zeros(5), np.zeros(8)
    nan5, nan8 = np.full(5, np.nan), np.full(8, np.nan)
    blend = CosineBlendTrajectory(np.zeros((2, 5)), [1.0])
    return [
        # AnalyticModel
        ("am-q-shape", lambda: am.mass_matrix(np.zeros(7)), ValueError, "q must have shape (8,)"),
        ("am-qd-nan", lambda: am.bias(z8, nan8), ValueError, "qd must be finite"),
        (
            "am-tau-inf",
            lambda: am.dynamics(z8, z8, np.full(5, np.inf)),
            ValueError,
            "tau5 must be finite",
        ),
        ("am-tau-text", lambda: am.dynamics(z8, z8, "abcde"), TypeError, "tau5 must be real"),
        (
            "am-ke-shape",
            lambda: am.kinetic_energy(z8, np.zeros(9)),
            ValueError,
            "qd must have shape (8,)",
        ),
        # ZmpFilter
        (
            "zf-shape",
            lambda: zf.correct(data, np.zeros(4)),
            ValueError,
            "beta_dd_nominal must have shape (5,)",
        ),
        ("zf-nan", lambda: zf.correct(data, nan5), ValueError, "beta_dd_nominal must be finite"),
        ("zf-text", lambda: zf.correct(data, "abcde"), TypeError, "beta_dd_nominal must be"),
        (
            "zf-predict-inf",
            lambda: zf.predict(data, np.full(5, np.inf)),
            ValueError,
            "beta_dd must be finite",
        ),
        ("zf-data", lambda: zf.correct("data", z5), TypeError, "data must be a mujoco.MjData"),
        ("zf-margin-nan", lambda: control.ZmpFilter(model, margin=np.nan), ValueError, "margin"),
        ("zf-margin-text", lambda: control.ZmpFilter(model, margin="a"), TypeError, "margin"),
        # Controller
        ("ctrl-q-shape", lambda: ctrl(0.0, np.zeros(7), z8, 2), ValueError, "q must have shape"),
        ("ctrl-qd-nan", lambda: ctrl(0.0, z8, nan8, 2), ValueError, "qd must be finite"),
        ("ctrl-q-text", lambda: ctrl(0.0, "abcdefgh", z8, 2), TypeError, "q must be an array"),
        ("ctrl-t-nan", lambda: ctrl(np.nan, z8, z8, 2), ValueError, "t must be finite"),
        ("ctrl-step-t-inf", lambda: ctrl.step(np.inf, data, 2), ValueError, "t must be finite"),
        ("ctrl-kp-nan", lambda: control.Controller(model, traj, kp=np.nan), ValueError, "kp must"),
        (
            "ctrl-kp-shape",
            lambda: control.Controller(model, traj, kp=np.ones(4)),
            ValueError,
            "kp must",
        ),
        ("ctrl-kd-text", lambda: control.Controller(model, traj, kd="a"), TypeError, "kd must"),
        (
            "ctrl-limit-nan",
            lambda: control.Controller(model, traj, torque_limit=np.nan),
            ValueError,
            "torque_limit",
        ),
        # CosineTrajectory (and the key-pose form)
        (
            "traj-offset-shape",
            lambda: CosineTrajectory(np.zeros(4), z5, 1.0, 0.0),
            ValueError,
            "offset must be 5",
        ),
        (
            "traj-offset-nan",
            lambda: CosineTrajectory(nan5, z5, 1.0, 0.0),
            ValueError,
            "offset must be 5 finite",
        ),
        (
            "traj-offset-text",
            lambda: CosineTrajectory("abcde", z5, 1.0, 0.0),
            TypeError,
            "offset must be numbers",
        ),
        (
            "traj-amp-ragged",
            lambda: CosineTrajectory(z5, [[1, 2], [3]], 1.0, 0.0),
            ValueError,
            "amplitude must be a rectangular array",
        ),
        (
            "traj-amp-shape",
            lambda: CosineTrajectory(z5, np.zeros(3), 1.0, 0.0),
            ValueError,
            "amplitude must have shape",
        ),
        (
            "traj-freq-nan",
            lambda: CosineTrajectory(z5, z5, np.nan, 0.0),
            ValueError,
            "frequency must be finite",
        ),
        (
            "traj-phase-none",
            lambda: CosineTrajectory(z5, z5, 1.0, None),
            TypeError,
            "phase must be numbers",
        ),
        (
            "traj-t-start-text",
            lambda: CosineTrajectory(z5, z5, 1.0, 0.0, t_start="a"),
            TypeError,
            "t_start must be a real number",
        ),
        (
            "traj-t-start-nan",
            lambda: CosineTrajectory(z5, z5, 1.0, 0.0, t_start=np.nan),
            ValueError,
            "finite t_start",
        ),
        ("traj-call-nan", lambda: traj(np.nan), ValueError, "t must be finite"),
        ("traj-call-array", lambda: traj(np.zeros(3)), TypeError, "t must be a real number"),
        ("blend-call-inf", lambda: blend(np.inf), ValueError, "t must be finite"),
        (
            "blend-poses-shape",
            lambda: CosineBlendTrajectory(np.zeros((2, 4)), [1.0]),
            ValueError,
            "poses must have shape",
        ),
        # hybrid.simulate
        (
            "hyb-q0-shape",
            lambda: hybrid.simulate(am, np.zeros(7), z8, None, 0.1),
            ValueError,
            "q0 must have shape (8,)",
        ),
        (
            "hyb-qd0-nan",
            lambda: hybrid.simulate(am, z8, nan8, None, 0.1),
            ValueError,
            "qd0 must be finite",
        ),
        (
            "hyb-q0-text",
            lambda: hybrid.simulate(am, "abcdefgh", z8, None, 0.1),
            TypeError,
            "q0 must be an array",
        ),
        (
            "hyb-duration-nan",
            lambda: hybrid.simulate(am, z8, z8, None, np.nan),
            ValueError,
            "duration must be a positive finite",
        ),
        (
            "hyb-control-dt",
            lambda: hybrid.simulate(am, z8, z8, None, 0.1, control_dt=-1.0),
            ValueError,
            "control_dt must be in",
        ),
        (
            "hyb-torque-shape",
            lambda: hybrid.simulate(am, z8, z8, lambda t, q, qd, z: z8[:4], 0.1),
            ValueError,
            "must return 5 numbers",
        ),
        (
            "hyb-z0",
            lambda: hybrid.simulate(am, z8, z8, None, 0.1, z0=9),
            ValueError,
            "z must be a mode number",
        ),
    ]


_LIB_IDS = [c[0] for c in _lib_cases(__import__("tiltbot_mj").load_model())]


@pytest.mark.parametrize("index", range(len(_LIB_IDS)), ids=_LIB_IDS)
def test_library_bad_input(index, model):
    _, call, exc, words = _lib_cases(model)[index]
    with pytest.raises(exc) as info:
        call()
    msg = str(info.value)
    assert type(info.value) is exc  # not a subclass raised from deep inside numpy
    assert words in msg and "\n" not in msg, msg

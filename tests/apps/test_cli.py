"""The `tiltbot` command line: outputs, bad input (exit 2, one line, nothing written),
--force, interruption, reproducibility, divergence (exit 3)."""

import csv
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from cli_helpers import default_signals, run_cli, snapshot  # noqa: F401  (also imported from here)

from tiltbot_mj.apps import cli
from tiltbot_mj.sim import io

REPO = pathlib.Path(__file__).resolve().parents[2]
SHORT = ["--duration", "0.2", "--quiet"]


def run_proc(args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "tiltbot_mj", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
        **kw,
    )


class TtyProcess:
    """``python -m tiltbot_mj ARGS`` on a pseudo-terminal (so it shows its progress bars), its
    output collected by a thread; :meth:`wait_for` blocks until a pattern appears in it."""

    def __init__(self, args, cwd=REPO):
        import pty
        import threading

        master, slave = pty.openpty()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tiltbot_mj", *map(str, args)],
            cwd=cwd,
            stdin=slave,
            stdout=slave,
            stderr=slave,
            preexec_fn=default_signals,
        )
        os.close(slave)
        self._master = master
        self._chunks = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        while True:
            try:
                data = os.read(self._master, 4096)
            except OSError:
                break
            if not data:
                break
            self._chunks.append(data)

    @property
    def text(self) -> str:
        return b"".join(self._chunks).decode(errors="replace")

    def wait_for(self, pattern: str, timeout: float = 300.0) -> re.Match:
        """The first match of ``pattern`` in the output; fails if the process ends first."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            m = rx.search(self.text)
            if m:
                return m
            assert self.proc.poll() is None, f"exited {self.proc.returncode}: {self.text[-2000:]}"
            assert time.monotonic() < deadline, f"no {pattern!r} in {self.text[-2000:]!r}"
            time.sleep(0.02)

    def finish(self, timeout: float = 300.0) -> tuple[int, str]:
        """Wait for the exit; (exit status, everything it printed, bars stripped of ANSI)."""
        rc = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=10)
        os.close(self._master)
        return rc, re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", self.text)


# a tqdm bar that has counted n of total units with 0 < n < total: the loop runs
BAR_MID_RUN = r"\|\s*(?P<n>[1-9]\d*)/(?P<total>\d+) \["


def interrupt_mid_run(args, sig, pattern=BAR_MID_RUN, cwd=REPO):
    """Start ``tiltbot ARGS`` on a terminal, wait until its output proves that its loop is
    running (``pattern``; by default a progress bar past 0 and short of its total), send
    ``sig``; returns (exit status, output, the readiness match)."""
    p = TtyProcess(args, cwd=cwd)
    m = p.wait_for(pattern)
    if "n" in m.groupdict():
        assert int(m["n"]) < int(m["total"]), m.group(0)
    p.proc.send_signal(sig)
    rc, text = p.finish()
    return rc, text, m


def error_lines(text: str) -> list[str]:
    """The ``tiltbot: error:`` lines of a terminal's output (bars and notes aside)."""
    return [
        ln.strip()
        for ln in text.replace("\r", "\n").splitlines()
        if ln.strip().startswith("tiltbot: error:")
    ]


def test_run_stand_end_to_end(tmp_path, capsys):
    out = tmp_path / "stand"
    rc, stdout, err = run_cli(["run", "stand", "--duration", "0.3", "--out", out], capsys)
    assert rc == 0, err
    assert "outputs in" in stdout
    files = {p.name for p in out.iterdir()}
    assert files == {"log.npz", "log.csv", "summary.json", "plot.png", "snapshots.png"}
    log = io.read_npz(out / "log.npz")
    n = 301
    expect = {
        "t": (n,),
        "q": (n, 8),
        "qd": (n, 8),
        "tau": (n, 5),
        "z": (n,),
        "zmp": (n,),
        "filter_active": (n,),
        "zmp_bounds": (n, 2),
    }
    for k, shape in expect.items():
        assert log[k].shape == shape, k
    assert np.all(np.diff(log["t"]) <= 1e-3 + 1e-12)
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "engine",
        "correction",
        "duration",
        "timestep",
        "control_dt",
        "steps",
        "sim_wall_s",
        "fell",
        "fall_time",
        "modes",
        "stance_changes",
        "final_z",
        "distance",
        "seed",
        "incomplete",
        "error",
    ):
        assert key in summary, key
    assert summary["scenario"] == "stand" and summary["engine"] == "mujoco"
    assert summary["steps"] == n - 1 and summary["duration"] == 0.3
    assert summary["modes"] == [[0.0, 2]] and summary["final_z"] == 2
    assert summary["incomplete"] is False and summary["fell"] is False
    with open(out / "log.csv") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) - 1 == n
    header = rows[0]
    # The CSV holds the same numbers as the npz.
    col = header.index("q_alpha")
    assert np.allclose([float(r[col]) for r in rows[1:]], log["q"][:, 2], rtol=0, atol=0)
    assert [int(r[header.index("z")]) for r in rows[1:]] == log["z"].tolist()
    for png in ("plot.png", "snapshots.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scenarios_lists_every_file(capsys):
    rc, stdout, _ = run_cli(["scenarios"], capsys)
    assert rc == 0
    lines = stdout.strip().splitlines()
    names = [ln.split()[0] for ln in lines]
    assert names == sorted(p.stem for p in (REPO / "scenarios").glob("*.toml"))
    assert all(len(ln.split(None, 1)) == 2 for ln in lines)  # each has a description


def test_help_explains_every_option():
    p = run_proc(["run", "--help"])
    assert p.returncode == 0
    for opt in (
        "--engine",
        "--no-correction",
        "--duration",
        "--set",
        "--seed",
        "--out",
        "--force",
        "--render",
        "--fps",
        "--width",
        "--height",
        "--model",
        "--quiet",
    ):
        assert opt in p.stdout


def _write(tmp_path, name, data, mode="w"):
    p = tmp_path / name
    if isinstance(data, bytes):
        p.write_bytes(data)
    else:
        p.write_text(data)
    return p


def _bad_cases(tmp_path):
    bad_toml = _write(tmp_path, "bad.toml", "[sim\nduration = 1\n")
    not_xml = _write(tmp_path, "model.txt", "this is not xml\n")
    rejected = _write(
        tmp_path,
        "rejected.xml",
        "<mujoco><worldbody><body><geom type='nosuch'/></body></worldbody></mujoco>",
    )
    other = _write(
        tmp_path,
        "other.xml",
        "<mujoco><worldbody><body><joint type='hinge'/>"
        "<geom size='0.1'/></body></worldbody></mujoco>",
    )
    binary = _write(tmp_path, "binary.xml", b"\xff\xfe\x00<mujoco>\x80\x81")
    a_file = _write(tmp_path, "plainfile", "x")
    return [
        (["nosuch"], "unknown scenario"),
        ([bad_toml], "not valid TOML"),
        (["stand", "--set", "control.nosuch=1"], "unknown --set key"),
        (["stand", "--set", "control.kp=abc"], "must be a number"),
        (["stand", "--set", "control.kp=nan"], "must be finite"),
        (["stand", "--set", "sim.duration=inf"], "must be finite"),
        (["stand", "--duration", "0"], "must be positive"),
        (["stand", "--duration", "-1"], "must be positive"),
        (["stand", "--set", "sim.timestep=0"], "must be positive"),
        (["stand", "--set", "sim.timestep=-0.001"], "must be positive"),
        (["stand", "--fps", "0"], "must be positive"),
        (["stand", "--width", "0"], "must be positive"),
        (["stand", "--height", "-4"], "must be positive"),
        (["stand", "--render", "--width", "4000", "--height", "2160"], "larger than 3840x2160"),
        (["stand", "--render", "--width", "3840", "--height", "2162"], "larger than 3840x2160"),
        (["stand", "--engine", "bullet"], "unknown engine"),
        (["stand", "--model", tmp_path / "missing.xml"], "does not exist"),
        (["stand", "--model", tmp_path], "is not a file"),
        (["stand", "--model", binary], "cannot be read"),
        (["stand", "--model", not_xml], "is not XML"),
        (["stand", "--model", rejected], "MuJoCo rejected"),
        (["stand", "--model", other], "not a tiltbot"),
        (["stand", "--out", a_file / "sub"], "is not a directory"),
        (["stand", "--out", a_file], "not a directory"),
        (["stand", "--seed", "x"], "--seed must be an integer"),
    ]


def test_bad_input_exit_2_one_line_nothing_written(tmp_path, capsys):
    for extra, words in _bad_cases(tmp_path):
        out = tmp_path / "out"
        before = snapshot(tmp_path)
        args = ["run", *extra]
        if "--out" not in extra:
            args += ["--out", out]
        rc, stdout, err = run_cli(args + ["--quiet"], capsys)
        assert rc == 2, (extra, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1, (extra, err)
        assert words in lines[0], (extra, lines[0])
        assert "Traceback" not in err and stdout == ""
        assert not out.exists(), extra
        assert snapshot(tmp_path) == before, extra


@pytest.mark.slow  # three fresh interpreters
def test_bad_input_from_the_real_command_line(tmp_path):
    """The same contract through the console entry point (no traceback, exit 2)."""
    for extra in (
        ["nosuch"],
        ["stand", "--set", "control.kp=nan"],
        ["stand", "--model", tmp_path / "missing.xml"],
    ):
        p = run_proc(["run", *extra, "--out", tmp_path / "o"])
        assert p.returncode == 2
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
        assert not (tmp_path / "o").exists()


def test_a_reader_that_leaves_early_gets_no_traceback():
    """``tiltbot ... | head``: the output's reader closes the pipe before the command writes;
    the command ends with SIGPIPE's status and a quiet stderr."""
    cmd = [sys.executable, "-m", "tiltbot_mj", "validate", "--shadow", "--case", "drop_flat"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader is gone before the first line is written
    _, err = p.communicate(timeout=600)
    assert p.returncode == 128 + signal.SIGPIPE, err
    assert b"Traceback" not in err and b"BrokenPipe" not in err


@pytest.mark.slow
def test_existing_output_not_overwritten_without_force(tmp_path, capsys):
    out = tmp_path / "o"
    rc, _, _ = run_cli(["run", "stand", "--out", out, *SHORT], capsys)
    assert rc == 0
    first = snapshot(out)
    rc, _, err = run_cli(["run", "stand", "--out", out, "--duration", "0.1", "--quiet"], capsys)
    assert rc == 2 and "--force" in err
    assert snapshot(out) == first
    # With --force the files are replaced (a shorter run: fewer rows).
    (out / "video.mp4").write_bytes(b"stale")  # an output of an earlier run not remade now
    rc, _, _ = run_cli(
        ["run", "stand", "--out", out, "--duration", "0.1", "--quiet", "--force"], capsys
    )
    assert rc == 0
    assert io.read_npz(out / "log.npz")["t"].shape == (101,)
    assert not (out / "video.mp4").exists()
    # An empty existing directory needs no --force.
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run_cli(["run", "stand", "--out", empty, *SHORT], capsys)[0] == 0


@pytest.mark.slow
def test_same_command_twice_bit_identical(tmp_path, capsys):
    args = [
        "run",
        "drop_edge",
        "--duration",
        "0.2",
        "--quiet",
        "--seed",
        "7",
        "--set",
        "initial.noise=0.02",
    ]
    assert run_cli(args + ["--out", tmp_path / "a"], capsys)[0] == 0
    assert run_cli(args + ["--out", tmp_path / "b"], capsys)[0] == 0
    a, b = io.read_npz(tmp_path / "a" / "log.npz"), io.read_npz(tmp_path / "b" / "log.npz")
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
        assert a[k].dtype == b[k].dtype
    assert (tmp_path / "a" / "log.csv").read_bytes() == (tmp_path / "b" / "log.csv").read_bytes()
    assert (
        run_cli(
            args[:-4] + ["--seed", "8", "--set", "initial.noise=0.02", "--out", tmp_path / "c"],
            capsys,
        )[0]
        == 0
    )
    c = io.read_npz(tmp_path / "c" / "log.npz")
    assert a["q"].tobytes() != c["q"].tobytes()


def test_divergence_exit_3_log_kept_incomplete(tmp_path, capsys):
    out = tmp_path / "div"
    rc, _, err = run_cli(["run", "stand", "--set", "control.kp=1e9", "--out", out, *SHORT], capsys)
    assert rc == 3
    line = err.strip().splitlines()
    assert len(line) == 1 and "diverged at t = " in line[0] and "mode" in line[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["incomplete"] is True and "diverged at t = " in summary["error"]
    log = io.read_npz(out / "log.npz")
    assert 0 < log["t"].size < 201
    assert np.all(np.isfinite(log["q"])) and np.all(np.isfinite(log["tau"]))


def _check_complete_or_none(out: pathlib.Path):
    """Every file present is complete and loadable; no temporary file is left."""
    if not out.exists():
        return set()
    names = {p.name for p in out.iterdir()}
    assert not any(n.startswith(io.TMP_PREFIX) for n in names), names
    if "log.npz" in names:
        io.read_npz(out / "log.npz")["q"]
    if "summary.json" in names:
        json.loads((out / "summary.json").read_text())
    for png in ("plot.png", "snapshots.png"):
        if png in names:
            from PIL import Image

            Image.open(out / png).load()
    return names


@pytest.mark.slow  # a fresh interpreter per signal
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_simulation_leaves_nothing(tmp_path, sig):
    """A real signal while the simulation runs: the progress bar on a terminal proves the
    loop started (200 s of simulated time: it is far from done), then the signal."""
    out = tmp_path / "o"
    rc, text, m = interrupt_mid_run(["run", "stand", "--duration", "200", "--out", out], sig)
    assert int(m["n"]) < int(m["total"]) // 2
    assert rc == 128 + sig, text
    assert _check_complete_or_none(out) == set()  # interrupted in the simulation: nothing
    lines = error_lines(text)
    assert len(lines) == 1 and "Traceback" not in text, text
    assert ("SIGINT" if sig == signal.SIGINT else "SIGTERM") in lines[0]


@pytest.mark.parametrize("exc", [KeyboardInterrupt, cli.Interrupted(signal.SIGTERM)])
def test_interrupt_while_writing_keeps_finished_files(tmp_path, capsys, monkeypatch, exc):
    """Interrupted between two files: finished files complete, the unfinished one absent."""

    def boom(*a, **k):
        raise exc

    monkeypatch.setattr(io, "write_csv", boom)
    out = tmp_path / "o"
    rc, _, err = run_cli(["run", "stand", "--out", out, *SHORT], capsys)
    assert rc in (130, 143)
    names = _check_complete_or_none(out)
    assert names == {"log.npz"}


def test_interrupt_inside_a_file_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "x.npz"
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow  # three fresh interpreters
def test_progress_bar_only_on_a_terminal(tmp_path):
    """Pipes: no bar, no notes (stderr empty). A pseudo-terminal: tqdm's bar; --quiet: none."""
    import pty

    p = run_proc(["run", "stand", "--duration", "0.2", "--out", tmp_path / "a"])
    assert p.returncode == 0 and p.stderr == ""
    assert len(p.stdout.strip().splitlines()) == 1

    def on_tty(extra, out):
        master, slave = pty.openpty()
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tiltbot_mj",
                "run",
                "stand",
                "--duration",
                "2",
                "--out",
                str(out),
                *extra,
            ],
            cwd=REPO,
            stdin=slave,
            stdout=slave,
            stderr=slave,
        )
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:
                break
            if not data:
                break
            chunks.append(data)
        proc.wait(timeout=60)
        os.close(master)
        return proc.returncode, b"".join(chunks).decode(errors="replace")

    rc, text = on_tty([], tmp_path / "b")
    assert rc == 0 and "step" in text and "%|" in text
    rc, text = on_tty(["--quiet"], tmp_path / "c")
    assert rc == 0 and text.strip() == ""


def test_ref_flat_placement_never_starts_a_foot_below_the_ground():
    # Noise on beta can put the other foot below the ground when the reference foot is placed
    # flat; the placement then raises the whole robot so that its lowest edge is on the ground,
    # and both engines start from it (the hybrid engine refuses a penetrating start).
    from tiltbot_mj import hybrid, load_model
    from tiltbot_mj.sim import rollout, scenario

    model = load_model()
    am = hybrid.analytic_model(model)
    raised = 0
    for seed in range(40):
        sc = scenario.load("stepover", ["initial.noise=0.04"])
        q0, _ = rollout.initial_state(model, sc, seed)
        e = am.edge_positions(q0)
        assert e[:, 1].min() >= -1e-12
        assert e[0, 1] == pytest.approx(e[1, 1], abs=1e-12)  # the reference foot is flat
        raised += e[0, 1] > 1e-9
    assert raised > 0  # some seeds would have started the other foot in the ground


def test_signals_wait_until_a_deferred_block_ends():
    """Calls into a library with bare ``except:`` clauses (cma) run in ``deferred_signals``:
    a signal received inside raises only when the block has ended, in the caller, where the
    command turns it into its exit status; outside such blocks it raises at once."""
    from tiltbot_mj.studies import cmdline

    # SIGINT as in a terminal (a suite run from a background job starts with it ignored)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        for sig, exc in ((signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, cmdline.Interrupted)):
            reached = []
            with pytest.raises(exc):
                with cmdline.signals_raise():
                    with cmdline.deferred_signals():
                        try:  # what a bare except would do to it
                            os.kill(os.getpid(), sig)
                            time.sleep(0.2)  # the handler runs here
                            reached.append("end of block")
                        except BaseException:
                            reached.append("swallowed")
                    reached.append("after block")  # not reached: the signal raises first
            assert reached == ["end of block"]
            with pytest.raises(exc):  # outside a deferred block: at once
                with cmdline.signals_raise():
                    os.kill(os.getpid(), sig)
                    time.sleep(0.2)
                    reached.append("not reached")
            assert reached == ["end of block"]
        # an ignored SIGINT stays ignored inside signals_raise, and is restored after
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with cmdline.signals_raise():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)

"""Helpers of the command-line tests, importable from every test directory (``tests/`` is on
the path through its conftest)."""

import pathlib
import signal

from tiltbot_mj.apps import cli


def run_cli(args, capsys):
    """Run ``tiltbot ARGS`` in-process; returns (exit status, stdout, stderr)."""
    rc = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def snapshot(path: pathlib.Path):
    """Names and bytes of every file below ``path`` (None if it does not exist)."""
    if not path.exists():
        return None
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


def default_signals():
    """``preexec_fn`` of a child that a test interrupts: SIGINT and SIGTERM at their defaults,
    as in a terminal. A shell without job control starts background jobs with SIGINT ignored
    and children inherit that, so a suite run from such a job would otherwise send a SIGINT
    that the child never sees."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

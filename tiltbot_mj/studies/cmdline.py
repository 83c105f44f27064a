"""What every ``tiltbot`` command shares: exit statuses, bad input, argument types, progress.

Exit status: 0 success (a fall is a result, not an error), 2 bad input (one line on stderr, no
traceback, nothing written), 3 the simulation diverged (log kept, ``summary.json`` says
``"incomplete": true``), 130/143 interrupted by SIGINT/SIGTERM (complete files or none).

Each command module (``tiltbot_mj.studies.*``, the ``run`` command of
:mod:`tiltbot_mj.apps.cli`) raises :class:`BadInput` for bad input; the command line prints it.
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import signal
import sys

EXIT_OK, EXIT_BAD_INPUT, EXIT_DIVERGED = 0, 2, 3


class BadInput(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class Interrupted(BaseException):
    """SIGTERM received (SIGINT raises KeyboardInterrupt)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def err(msg: str) -> None:
    print(f"tiltbot: error: {' '.join(str(msg).split())}", file=sys.stderr)


def note(msg: str, quiet: bool) -> None:
    if not quiet:
        print(f"tiltbot: note: {msg}", file=sys.stderr)


def is_tty() -> bool:
    return sys.stderr.isatty() and sys.stdout.isatty()


class Progress:
    """tqdm bar on a terminal; nothing otherwise or with --quiet. Called as ``(done, total)``."""

    def __init__(self, desc: str, quiet: bool, unit: str):
        self.bar = None
        if not quiet and is_tty():
            from tqdm import tqdm

            # A terminal that reports a 0 x 0 size (a fresh pseudo-terminal) makes tqdm hide
            # its bar; shutil falls back to 80 x 24 then.
            size = shutil.get_terminal_size((80, 24))
            self.bar = tqdm(
                total=1, desc=desc, unit=unit, leave=False, ncols=size.columns, nrows=size.lines
            )

    def __call__(self, done: int, total: int) -> None:
        if self.bar is not None:
            self.bar.total = total
            self.bar.n = done
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def positive_float(name):
    def conv(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not v == v or v in (float("inf"), float("-inf")):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {text!r}")
        return v

    return conv


def integer(name, positive=True):
    def conv(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if positive and v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {text!r}")
        return v

    return conv


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message):
        raise BadInput(f"{message}; see `{self.prog} --help`")


_DEFERRING = [0]  # depth of deferred_signals blocks
_PENDING: list = []  # signals received inside them


def _raise(signum: int):
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)


def _on_signal(signum, frame):
    if _DEFERRING[0]:
        _PENDING.append(signum)
        return
    _raise(signum)


@contextlib.contextmanager
def signals_raise():
    """SIGTERM raises :class:`Interrupted`, SIGINT KeyboardInterrupt (an ignored SIGINT stays
    ignored); inside :func:`deferred_signals` blocks they wait for the block's end."""
    _PENDING.clear()
    old_term = signal.signal(signal.SIGTERM, _on_signal)
    old_int = signal.getsignal(signal.SIGINT)
    if old_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_signal)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, old_int)
        _PENDING.clear()


@contextlib.contextmanager
def deferred_signals():
    """Inside :func:`signals_raise`: a SIGINT or SIGTERM received while the block runs raises
    when it ends, not inside it. For calls into a library that would swallow the exception
    (cma's bare ``except:`` clauses, some around ``eval``: a KeyboardInterrupt out of an
    ``eval`` also makes Python exit by SIGINT at the end, whatever the exit status)."""
    _DEFERRING[0] += 1
    try:
        yield
    finally:
        _DEFERRING[0] -= 1
        if not _DEFERRING[0] and _PENDING:
            signum = _PENDING[-1]
            _PENDING.clear()
            _raise(signum)

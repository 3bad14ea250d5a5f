"""Ctrl-C and SIGTERM, honoured from a program's first instruction to its last.

:func:`install` (the first thing the command-line programs do) replaces Python's
default SIGINT handler, which raises KeyboardInterrupt wherever the main thread happens
to be (inside a garbage-collector callback of JAX the exception is swallowed, and the run
goes on), by one that only records the request.  The programs look at
:func:`requested` at safe points: the training loop after every chunk (it then writes a
checkpoint and stops), the command line between its phases.  SIGTERM, what a cluster
scheduler sends before SIGKILL, is treated the same way.  A second signal ends the
process at once (``os._exit``), like a kill: a run resumes from its last checkpoint.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys

SIGNALS = ("SIGINT", "SIGTERM")
EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}
_requested: list[str] = []
_installed: list[dict] = []


class Stopped(Exception):
    """A signal was received; the program stops here (see :data:`EXIT_CODES`)."""

    def __init__(self, name: str):
        super().__init__(f"stopped by {describe(name)}")
        self.name = name

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.name]


class Interrupted(Exception):
    """A run stopped early (Ctrl-C, SIGTERM, a budget); its checkpoint was written."""

    def __init__(self, message: str, signal: str | None = None):
        super().__init__(message)
        self.signal = signal

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.signal] if self.signal else BUDGET_EXIT


BUDGET_EXIT = 3
"""The exit code of a program stopped by its time budget (checkpoints written)."""


def describe(name: str) -> str:
    """How a user calls the signal ``name``: Ctrl-C for SIGINT."""
    return "Ctrl-C" if name == "SIGINT" else name


def _handle(signum, frame):
    name = signal.Signals(signum).name
    if _requested:
        sys.stderr.write(
            f"\ncpgjax: {name} again: stopping now (resume from the last checkpoint)\n"
        )
        sys.stderr.flush()
        os._exit(EXIT_CODES.get(name, 130))
    _requested.append(name)
    what = describe(name)
    sys.stderr.write(f"\ncpgjax: {what}: stopping at the next safe point ({what} again: now)\n")
    sys.stderr.flush()


def install() -> bool:
    """Install the handlers (main thread only; False elsewhere).  Idempotent."""
    if _installed:
        return True
    try:
        old = {s: signal.signal(getattr(signal, s), _handle) for s in SIGNALS}
    except ValueError:  # not the main thread
        return False
    _installed.append(old)
    return True


def uninstall() -> None:
    """Restore the handlers :func:`install` replaced and forget any request."""
    if _installed:
        for s, h in _installed.pop().items():
            signal.signal(getattr(signal, s), h)
    _requested.clear()


def requested() -> str | None:
    """``"SIGINT"`` or ``"SIGTERM"`` once one was received, else None."""
    return _requested[0] if _requested else None


def check() -> None:
    """Raise :class:`Stopped` if a signal was received."""
    if _requested:
        raise Stopped(_requested[0])


@contextlib.contextmanager
def handled():
    """Install the handlers for the duration (no-op where they are installed already)."""
    mine = not _installed and install()
    try:
        yield
    finally:
        if mine:
            uninstall()

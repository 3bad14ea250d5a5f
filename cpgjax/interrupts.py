"""Ctrl-C and SIGTERM, honoured from a program's first instruction to its last.

:func:`install` (the first thing the command-line programs do) replaces Python's
default SIGINT handler, which raises KeyboardInterrupt wherever the main thread happens
to be (inside a garbage-collector callback of JAX the exception is swallowed, and the run
goes on), by one that only records the request.  The programs look at
:func:`requested` at safe points: the training loop after every chunk (it then writes a
checkpoint and stops), the command line between its phases.  SIGTERM, what a cluster
scheduler sends before SIGKILL, is treated the same way.  A second signal ends the
process at once (``os._exit``), like a kill: a run resumes from its last checkpoint.

Python runs a signal handler only on the main thread, between two of its instructions: while
the main thread waits in JAX's C++ for a chunk (minutes on a small CPU) it is held back, and
Ctrl-C seemed to do nothing.  So :func:`install` also points Python's wakeup fd at a pipe
that a watcher thread reads: the C-level handler writes the signal's number there at once,
and the watcher acknowledges it (and ends the process on the second) while the chunk runs.
Whichever of the two sees a signal first acts on it, once.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
import threading

SIGNALS = ("SIGINT", "SIGTERM")
EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}
_requested: list[str] = []
_installed: list[dict] = []
_watchers: list[tuple] = []  # (thread, previous wakeup fd, its done fd, every fd)
_seen = {"handler": 0, "watcher": 0}
_lock = threading.RLock()  # a handler may run inside another on the main thread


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
    _delivered("handler", signal.Signals(signum).name)


def _delivered(observer: str, name: str) -> None:
    """One delivery of ``name``, seen by the handler or the watcher: both see every one
    (the handler later, and once for several of one signal while held back), so each
    counts what it saw, and the first to see the n-th delivery acts on it."""
    with _lock:
        _seen[observer] += 1
        other = "watcher" if observer == "handler" else "handler"
        if _seen[observer] > _seen[other]:
            _record(name)


def _record(name: str) -> None:
    """A signal arrived: the first one is a request, the second ends the process now."""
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


def _watch(signals_r: int, done_r: int, previous: int) -> None:
    """The watcher thread: act on each of :data:`SIGNALS` as its byte arrives; pass any
    other signal's byte on to the wakeup fd that was there before (an event loop's)."""
    names = {getattr(signal, s).value: s for s in SIGNALS}
    while True:
        ready, _, _ = select.select([signals_r, done_r], [], [])
        if done_r in ready:
            return
        for byte in os.read(signals_r, 64):
            if byte in names:
                _delivered("watcher", names[byte])
            elif previous >= 0:
                with contextlib.suppress(OSError):
                    os.write(previous, bytes([byte]))


def _start_watcher() -> None:
    signals_r, signals_w = os.pipe()
    done_r, done_w = os.pipe()
    os.set_blocking(signals_w, False)
    previous = signal.set_wakeup_fd(signals_w, warn_on_full_buffer=False)
    thread = threading.Thread(target=_watch, args=(signals_r, done_r, previous),
                              name="cpgjax-signals", daemon=True)  # fmt: skip
    thread.start()
    _watchers.append((thread, previous, done_w, (signals_r, signals_w, done_r, done_w)))


def _stop_watcher() -> None:
    thread, previous, done_w, fds = _watchers.pop()
    signal.set_wakeup_fd(previous)
    os.write(done_w, b"x")
    thread.join()
    for fd in fds:
        os.close(fd)


def install() -> bool:
    """Install the handlers and the watcher (main thread only; False elsewhere).  Idempotent."""
    if _installed:
        return True
    try:
        old = {s: signal.signal(getattr(signal, s), _handle) for s in SIGNALS}
    except ValueError:  # not the main thread
        return False
    _installed.append(old)
    _start_watcher()
    return True


def uninstall() -> None:
    """Restore the handlers and wakeup fd :func:`install` replaced and forget any request."""
    if _installed:
        _stop_watcher()
        for s, h in _installed.pop().items():
            signal.signal(getattr(signal, s), h)
    _requested.clear()
    _seen.update(handler=0, watcher=0)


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

"""Ctrl-C and SIGTERM while the main thread waits in C (as it does in JAX's C++ for a chunk).

The child blocks its main thread in ``pthread_mutex_lock`` on a mutex a helper thread holds
until the child's stdin is closed: a call that releases the GIL, is not cut short by a
signal, and so holds Python's own signal handlers back, as a jitted chunk does.  Nothing
here depends on timing: each wait has a bound only so that a failure ends.
"""

import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading

import pytest

from cpgjax import interrupts

CHILD = textwrap.dedent(
    """
    import ctypes, sys, threading
    from cpgjax import interrupts
    libc = ctypes.CDLL(None)
    mutex = ctypes.create_string_buffer(64)  # zeroed: PTHREAD_MUTEX_INITIALIZER
    held = threading.Event()
    def hold():
        libc.pthread_mutex_lock(mutex)
        held.set()
        sys.stdin.read()  # until the parent closes it
        libc.pthread_mutex_unlock(mutex)
    threading.Thread(target=hold, daemon=True).start()
    held.wait()
    interrupts.install()
    print("blocking", file=sys.stderr, flush=True)
    libc.pthread_mutex_lock(mutex)  # the main thread waits in C
    print("unblocked", interrupts.requested(), file=sys.stderr, flush=True)
    """
)


@pytest.fixture
def child():
    """The child, and a function that returns its next non-empty line of stderr; the child
    is killed at teardown whatever the test did."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD],
        stdin=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    lines = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x.strip()) for x in proc.stderr if x.strip()],
                     daemon=True).start()  # fmt: skip
    yield proc, lambda: lines.get(timeout=60)  # a bound, so that a failure ends
    proc.kill()
    proc.wait()


def test_a_signal_is_acknowledged_and_a_second_ends_the_process_while_blocked_in_c(child):
    proc, line = child
    assert line() == "blocking"
    proc.send_signal(signal.SIGINT)
    assert line() == "cpgjax: Ctrl-C: stopping at the next safe point (Ctrl-C again: now)"
    proc.send_signal(signal.SIGTERM)  # the main thread is still waiting: the mutex is held
    assert proc.wait(timeout=60) == interrupts.EXIT_CODES["SIGTERM"]
    assert line() == "cpgjax: SIGTERM again: stopping now (resume from the last checkpoint)"


def test_the_request_is_there_when_the_main_thread_returns(child):
    proc, line = child
    assert line() == "blocking"
    proc.send_signal(signal.SIGTERM)
    assert line() == "cpgjax: SIGTERM: stopping at the next safe point (SIGTERM again: now)"
    proc.stdin.close()  # the helper lets go of the mutex
    assert line() == "unblocked SIGTERM"  # recorded once (the watcher's), not ended
    assert proc.wait(timeout=60) == 0


def test_uninstall_gives_back_the_wakeup_fd_it_found():
    interrupts.uninstall()  # an in-process main() of another test may have installed them
    r, w = os.pipe()
    os.set_blocking(w, False)
    before = signal.set_wakeup_fd(w)
    try:
        assert interrupts.install()
        interrupts.uninstall()
        assert signal.set_wakeup_fd(w) == w  # ours again, not the watcher's pipe
        assert signal.getsignal(signal.SIGINT) is not interrupts._handle
    finally:
        signal.set_wakeup_fd(before)
        os.close(r)
        os.close(w)

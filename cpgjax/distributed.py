"""Scale out: seeds sharded over local devices, and over processes on several hosts.

Seeds are independent, so the seed axis is the one to split:

- **devices**: the trainer state's seed axis is placed on a 1-D device mesh
  (``NamedSharding(mesh, P("seeds"))``); ``jit`` partitions each generation's work
  across the devices.  The number of devices used is the largest that divides the seeds.
- **hosts**: :func:`initialize` starts JAX's distributed runtime
  (``jax.distributed.initialize``); each process trains a contiguous block of the seeds
  on its own devices, and after every chunk the metrics (and, at checkpoints, the state)
  are all-gathered; process 0 writes outputs and checkpoints.  A restart resumes every
  process from the same checkpoint (the run folder must be on a shared file system).

The ``mujoco`` CPU backend already spreads each host's batch over that host's cores;
on one host, several (virtual) CPU devices add nothing, so the CLI uses one there.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from cpgjax import fields, interrupts

ENV = {
    "coordinator": "CPGJAX_COORDINATOR",
    "num_processes": "CPGJAX_NUM_PROCESSES",
    "process_id": "CPGJAX_PROCESS_ID",
}
INIT_TIMEOUT = 60
"""Seconds a process waits for the coordinator and the others (``CPGJAX_INIT_TIMEOUT``)."""


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    prog: str = "cpgjax",
) -> bool:
    """Join a multi-process run; returns True if one was started.

    Arguments fall back to ``CPGJAX_COORDINATOR``, ``CPGJAX_NUM_PROCESSES`` and
    ``CPGJAX_PROCESS_ID``; with none given nothing happens (one process).  On a CPU,
    cross-process collectives use gloo.  A coordinator that does not answer, or processes
    that do not all join, within :func:`init_timeout` seconds: a ValueError, or (while JAX
    waits) one line ``PROG: error: ...`` and exit code 2.
    """
    coordinator = coordinator or os.environ.get(ENV["coordinator"])
    if num_processes is None and os.environ.get(ENV["num_processes"]):
        num_processes = int(os.environ[ENV["num_processes"]])
    if process_id is None and os.environ.get(ENV["process_id"]):
        process_id = int(os.environ[ENV["process_id"]])
    if coordinator is None and num_processes is None and process_id is None:
        return False
    if coordinator is None or num_processes is None or process_id is None:
        raise ValueError(
            "a multi-process run needs --coordinator, --num-processes and "
            "--process-id together (or the CPGJAX_* variables)"
        )
    fields.check_range("--num-processes", num_processes, low=1, high=65_536)
    fields.check_range("--process-id", process_id, low=0, high=num_processes - 1)
    timeout = init_timeout()
    host, port = _address(coordinator)
    started = time.monotonic()
    if process_id > 0:  # JAX aborts the process when it cannot connect: look first
        _wait_for(coordinator, host, port, timeout)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    left = max(timeout - (time.monotonic() - started), 1.0)
    message = (
        f"--num-processes={num_processes}: the other processes did not join process "
        f"{process_id} in {timeout:g} s (coordinator {coordinator}); allowed: start every "
        "process within that time (CPGJAX_INIT_TIMEOUT sets the wait)"
    )
    with _watchdog(left, message, prog):
        jax.distributed.initialize(
            coordinator,
            num_processes=num_processes,
            process_id=process_id,
            initialization_timeout=int(left) + 30,
        )
    return True


@contextlib.contextmanager
def _watchdog(seconds: float, message: str, prog: str):
    """While the main thread waits in JAX's C++ (which aborts the process, with many lines,
    when the others do not join in its timeout, and holds back Python's signal handlers):
    exit with one line and code 2 after ``seconds``, or with 130/143 on Ctrl-C/SIGTERM."""
    import select
    import signal

    signals_r, signals_w = os.pipe()
    done_r, done_w = os.pipe()
    os.set_blocking(signals_w, False)
    try:
        previous = signal.set_wakeup_fd(signals_w, warn_on_full_buffer=False)
    except ValueError:  # not the main thread: the timeout only
        previous = None

    def watch():
        ready, _, _ = select.select([signals_r, done_r], [], [], seconds)
        if done_r in ready:
            return
        if signals_r in ready:
            name = signal.Signals(os.read(signals_r, 1)[0]).name
            what = interrupts.describe(name)
            _give_up(f"interrupted ({what}) while waiting for the other processes", prog,
                     interrupts.EXIT_CODES.get(name, 130))  # fmt: skip
        _give_up(message, prog)

    thread = threading.Thread(target=watch, name="cpgjax-init-watchdog", daemon=True)
    thread.start()
    try:
        yield
    finally:
        os.write(done_w, b"x")
        thread.join()
        if previous is not None:
            signal.set_wakeup_fd(previous)
        for fd in (signals_r, signals_w, done_r, done_w):
            os.close(fd)


def _give_up(message: str, prog: str, code: int = 2) -> None:
    """Exit with one line (from the watchdog thread: the main thread is blocked in C++)."""
    sys.stderr.write(f"{prog}: error: {message}\n" if code == 2 else f"\n{prog}: {message}\n")
    sys.stderr.flush()
    os._exit(code)


def init_timeout() -> float:
    """:data:`INIT_TIMEOUT`, or ``CPGJAX_INIT_TIMEOUT`` where it is set."""
    text = os.environ.get("CPGJAX_INIT_TIMEOUT")
    if text is None:
        return INIT_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"CPGJAX_INIT_TIMEOUT={text} is not a number; allowed: seconds, 1..86400"
        ) from None
    fields.check_range("CPGJAX_INIT_TIMEOUT", value, low=1.0, high=86_400.0)
    return value


def _address(coordinator: str) -> tuple[str, int]:
    """``(host, port)`` of ``--coordinator`` (``host:port``, ``[v6]:port``)."""
    host, _, port = coordinator.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not host or not port.isdigit() or not 0 < int(port) < 65_536:
        raise ValueError(
            f"--coordinator={coordinator} is not an address; allowed: HOST:PORT of process 0 "
            "(PORT 1..65535)"
        )
    return host, int(port)


def _wait_for(coordinator: str, host: str, port: int, timeout: float) -> None:
    """Return once the coordinator accepts a connection; ValueError after ``timeout``."""
    import socket

    deadline = time.monotonic() + timeout
    while True:
        interrupts.check()
        try:
            with socket.create_connection((host, port), timeout=min(2.0, timeout)):
                return
        except OSError as e:
            why = e.strerror or str(e) or type(e).__name__
        if time.monotonic() + 0.5 > deadline:
            raise ValueError(
                f"--coordinator={coordinator} did not answer in {timeout:g} s ({why.lower()}); "
                "allowed: the HOST:PORT where process 0 runs, started within that time "
                "(CPGJAX_INIT_TIMEOUT sets the wait)"
            )
        time.sleep(0.5)


def is_main() -> bool:
    """True in process 0 (the one that writes files)."""
    return jax.process_index() == 0


def local_block(n: int) -> slice:
    """This process's contiguous block of ``n`` seeds."""
    k = jax.process_count()
    if n % k:
        raise ValueError(
            f"--seeds={n} does not split over {k} processes; allowed: a multiple of {k}"
        )
    per = n // k
    i = jax.process_index()
    return slice(i * per, (i + 1) * per)


def gather(tree):
    """Concatenate every process's leading (seed) axis; identity with one process."""
    if jax.process_count() == 1:
        return jax.tree_util.tree_map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))


def barrier(name: str) -> None:
    """Wait for every process (no-op with one)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def devices_for(n_seeds: int, requested: int | None = None) -> list:
    """Local devices to shard ``n_seeds`` over: the most (<= requested) that divide them."""
    local = jax.local_devices()
    n = len(local) if requested is None else requested
    fields.check_range("--devices", n, low=1, high=len(local))
    while n_seeds % n:
        n -= 1
    return local[:n]


def shard_seeds(tree, devices: list):
    """Place a pytree's leading (seed) axis across ``devices`` (no-op for one device)."""
    if len(devices) <= 1:
        return tree
    sharding = NamedSharding(Mesh(np.array(devices), ("seeds",)), P("seeds"))
    return jax.device_put(tree, sharding)

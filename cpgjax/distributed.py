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

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from cpgjax import fields

ENV = {
    "coordinator": "CPGJAX_COORDINATOR",
    "num_processes": "CPGJAX_NUM_PROCESSES",
    "process_id": "CPGJAX_PROCESS_ID",
}


def initialize(
    coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
) -> bool:
    """Join a multi-process run; returns True if one was started.

    Arguments fall back to ``CPGJAX_COORDINATOR``, ``CPGJAX_NUM_PROCESSES`` and
    ``CPGJAX_PROCESS_ID``; with none given nothing happens (one process).  On a CPU,
    cross-process collectives use gloo.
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
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator, num_processes=num_processes, process_id=process_id)
    return True


def process_count() -> int:
    return jax.process_count()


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

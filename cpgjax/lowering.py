"""How cpgjax's programs are lowered and compiled on the CPU: the same numbers, in less time.

JAX lowers its threefry hash (behind every ``jax.random`` call) for the CPU as a rolled
loop (a ``fori_loop`` of five steps of four rounds), and for GPUs unrolled, as one
function of the twenty rounds.  XLA's CPU compiler spends about half a second on each
rolled loop, one per random call site and per vmapped member, so the C engine's training
programs, which have hundreds, compile mostly loops.  :func:`unroll_threefry` lowers the hash
on the CPU as JAX does on GPUs: the same integer operations in the same order, so every
random bit is the same (the Random123 known-answer vectors are tested), and a training
program compiles in about half the time (the noise study's scaled-down program on a
2-core CPU: 57 s instead of 88 s, with its members traced together).

Importing this module (as :mod:`cpgjax.evaluate` does, so every training and evaluation
program) applies it once for the process: it changes no program's results, only how long
XLA takes to compile it, for any JAX code in the process.

:func:`loop_emitters` has XLA compile every CPU program of the process with its loop
emitters instead of its newer fusion emitters (``--xla_cpu_use_fusion_emitters=false`` in
``XLA_FLAGS``, unless that names the option already; with the tested jaxlib only): the
same machine arithmetic for these programs (every study's scaled-down members bit for bit,
``benchmarks/compile_time.py``; the committed fixtures resume to their exact rows), in
17-30 % less of XLA's compile time (the noise study's scaled-down program on a 2-core CPU
beside other work: 38.9 s instead of 46.9 s; its chunk in two other pairs of runs 20.5 and
22.8 s instead of 29.9 and 31.0 s).  XLA reads the flag when
JAX starts its CPU backend, so it holds where cpgjax is imported before JAX has computed
anything (what the programs do); otherwise XLA's default stays (the same numbers, a slower
compile).  GPUs ignore it.

:func:`spare_threads` sizes XLA's CPU thread pool at a few threads more than the cores this
process may use (``NPROC``, which XLA reads for it, unless set already).  A LAPACK call of a
batch (``eigh`` in CMA-ES's update, one per CMA-ES member) runs its batch on that pool and
waits for it; where as many such calls run at once as the pool has threads, every thread
waits and none is left to work (two ``eigh`` of 10 matrices 120 x 120 in one program on a
2-core CPU: the process hung within 100 calls, jaxlib 0.10.2; with two spare threads, 500
calls in 29 s).  The pool's size changes no result.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)


def unroll_threefry() -> bool:
    """Lower ``threefry2x32`` on the CPU with JAX's own unrolled rule (its GPU default).

    Returns whether it could: the rule is JAX's internal one, so another JAX version may
    not have it; then JAX's default stays (slower compiles, the same numbers).
    """
    try:
        from jax._src.random import threefry2x32 as impl
        from jax.extend.random import threefry2x32_p
        from jax.interpreters import mlir

        rule = impl._threefry2x32_lowering_rule  # the unrolled lowering, emitted out of line
    except (ImportError, AttributeError) as e:
        log.debug("threefry kept rolled on the CPU: %s", e)
        return False
    mlir.register_lowering(threefry2x32_p, rule, platform="cpu")
    return True


UNROLLED = unroll_threefry()
"""Whether threefry is lowered unrolled on the CPU in this process."""


LOOP_EMITTERS = "--xla_cpu_use_fusion_emitters=false"


def loop_emitters() -> bool:
    """Add :data:`LOOP_EMITTERS` to ``XLA_FLAGS`` (not where it names the option already),
    with the tested jaxlib only: XLA aborts the process on a flag it does not know, and
    another version may not have this one.  Returns whether XLA will read it (the tested
    jaxlib, JAX's backends not started yet)."""
    from jax._src import xla_bridge

    from cpgjax import versions

    if versions.installed("jaxlib") != versions.tested().get("jaxlib"):
        log.debug("XLA's fusion emitters kept: jaxlib is not the tested version")
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {LOOP_EMITTERS}".strip()
    started = bool(getattr(xla_bridge, "_backends", None))
    if started:
        log.debug("JAX's backends had started: XLA_FLAGS read before cpgjax was imported")
    return not started


LOOP = loop_emitters()
"""Whether this process's CPU programs compile with XLA's loop emitters."""


SPARE_THREADS = 4
"""Threads of XLA's CPU pool beyond this process's cores (:func:`spare_threads`)."""


def spare_threads() -> int:
    """Set ``NPROC`` (the size of XLA's CPU thread pool) to this process's cores plus
    :data:`SPARE_THREADS`, unless it is set already; returns the size XLA will use (where
    JAX's backends have not started yet)."""
    if "NPROC" not in os.environ:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        os.environ["NPROC"] = str((cores or 1) + SPARE_THREADS)
    return int(os.environ["NPROC"])


POOL = spare_threads()
"""The size of this process's XLA CPU thread pool."""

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

:func:`jit` compiles cpgjax's own programs (training, evaluation) with XLA's CPU loop
emitters instead of its newer fusion emitters (``xla_cpu_use_fusion_emitters``): the same
machine arithmetic for these programs (every study's scaled-down members bit for bit,
``benchmarks/compile_time.py``), in about 30 % less of XLA's compile time (the noise
study's scaled-down chunk on a 2-core CPU beside other work: 20.5 and 22.8 s instead of
29.9 and 31.0 s).  The option is one of XLA's
CPU options; on a GPU the programs compile as JAX's own.
"""

from __future__ import annotations

import functools
import logging

import jax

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


COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
"""XLA options of cpgjax's programs on the CPU (:func:`jit`)."""


class _Jit:
    """``jax.jit(fun, **kw)``, made at its first use, with :data:`COMPILER_OPTIONS` where
    JAX's default backend is the CPU (a GPU's programs compile as JAX's own): deciding at
    first use keeps importing cpgjax from starting a backend."""

    def __init__(self, fun, kw):
        self._fun, self._kw, self._jitted = fun, kw, None
        functools.update_wrapper(self, fun)

    def _made(self):
        if self._jitted is None:
            cpu = jax.default_backend() == "cpu"
            self._jitted = jax.jit(self._fun, compiler_options=COMPILER_OPTIONS if cpu else None,
                                   **self._kw)  # fmt: skip
        return self._jitted

    def __call__(self, *args, **kwargs):
        return self._made()(*args, **kwargs)

    def __getattr__(self, name):  # lower, eval_shape, clear_cache, ...
        return getattr(self._made(), name)


def jit(fun=None, **kw):
    """``jax.jit`` of cpgjax's programs (:class:`_Jit`; also as a decorator factory)."""
    if fun is None:
        return lambda f: jit(f, **kw)
    return _Jit(fun, kw)

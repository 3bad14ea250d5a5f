"""How cpgjax compiles its programs: ``jax.jit`` with the XLA options chosen for the host.

On a CPU, XLA's backend optimisation level 1 (LLVM ``-O1``) compiles cpgjax's programs in
about half the CPU time of the default level 2 and computes bit-for-bit the same numbers
(the test suite's pinned numbers hold at either level; level 0 does not keep them).  The
programs' run time is the physics', which the level does not touch.  On a GPU nothing
changes.  A run's numbers do not depend on this choice, so it is not part of its
configuration.
"""

from __future__ import annotations

import jax

CPU_OPTIONS = {"xla_backend_optimization_level": 1}
"""XLA compiler options of every cpgjax program compiled for a CPU."""


def options() -> dict | None:
    """The compiler options for the default backend (None: XLA's defaults)."""
    return dict(CPU_OPTIONS) if jax.default_backend() == "cpu" else None


def jit(fn, **kw):
    """``jax.jit(fn, **kw)`` with :func:`options` (call after the backends are set up)."""
    return jax.jit(fn, compiler_options=options(), **kw)

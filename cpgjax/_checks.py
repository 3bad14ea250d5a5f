"""Input checks shared by the modules: one-line ValueErrors naming the bad value.

Checks run only on concrete values; inside ``jit`` a traced value passes through (the
functions stay traceable) and bad numbers propagate as NaN instead.
"""

from __future__ import annotations

import jax
import numpy as np

from cpgjax import fields


def is_concrete(x) -> bool:
    """True when ``x`` holds actual numbers (not a tracer inside jit/vmap)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def check_range(name: str, value, **rule) -> None:
    """ConfigError unless every entry of a concrete ``value`` obeys ``rule``
    (:func:`cpgjax.fields.check_range`); a traced value passes."""
    if is_concrete(value):
        fields.check_range(name, value, **rule)


def check_shape(name: str, x, expected: tuple) -> None:
    """Raise ValueError unless ``x.shape`` matches ``expected`` (None matches any size)."""
    shape = tuple(np.shape(x))
    ok = len(shape) == len(expected) and all(
        e is None or e == s for e, s in zip(expected, shape, strict=True)
    )
    if not ok:
        want = "[" + ", ".join("*" if e is None else str(e) for e in expected) + "]"
        raise ValueError(f"{name} has shape {list(shape)}; expected {want}")


def check_finite(name: str, x) -> None:
    """Raise ValueError if a concrete array has a NaN or infinite entry."""
    if not is_concrete(x):
        return
    v = np.asarray(x)
    if not np.all(np.isfinite(v)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(v))[0])
        raise ValueError(
            f"{name} has a non-finite entry {float(v[idx])!r} at index {idx}; "
            "allowed: finite numbers"
        )

"""Input checks shared by the modules: one-line ValueErrors naming the bad value.

Checks run only on concrete values; inside ``jit`` a traced value passes through (the
functions stay traceable) and bad numbers propagate as NaN instead.
"""

from __future__ import annotations

import math

import jax
import numpy as np


def is_concrete(x) -> bool:
    """True when ``x`` holds actual numbers (not a tracer inside jit/vmap)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def check_range(
    name: str,
    value,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raise ValueError unless every entry of a concrete ``value`` lies in the range."""
    if not is_concrete(value):
        return
    v = np.asarray(value, dtype=float)
    lo = "(" if low_open else "["
    hi = ")" if high_open else "]"
    allowed = (
        f"{lo}{'-inf' if low is None else _fmt(low)}, {'inf' if high is None else _fmt(high)}{hi}"
    )
    bad = ~np.isfinite(v)
    if low is not None:
        bad |= (v <= low) if low_open else (v < low)
    if high is not None:
        bad |= (v >= high) if high_open else (v > high)
    if np.any(bad):
        shown = v[bad].ravel()[0] if v.ndim else float(v)
        raise ValueError(f"{name}={shown!r} is out of range; allowed: {allowed}")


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


def _fmt(x: float) -> str:
    if math.isclose(x, math.pi):
        return "pi"
    if math.isclose(x, -math.pi):
        return "-pi"
    return repr(x)

"""Protocol switches as traced values: one compiled member for members that differ only in them.

Most of the protocol switches (:class:`cpgjax.config.Protocol`) change what a member
computes, not the shapes it computes with: where the noise goes and when it starts, a new
individual's start phase, the initial clamp, the roulette rule and the mutation draw
(:data:`VALUES`).  Members that differ only in those can run as one traced member,
vmapped over a member axis, each reading its switches as boolean flags
(:func:`cpgjax.trainer.make_group`): XLA compiles that member's code once instead of once
per member, and each member computes exactly its own numbers.

A function that reads such a switch takes either its value (a string or bool: only that
branch is traced, as before) or a flag (a traced bool: True where the member has the
switch's value in :data:`VALUES`); :func:`pick` computes both branches for a flag and
selects, element by element, so either branch's numbers are exactly those it computes
alone.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

VALUES: dict[str, Any] = {
    "noise": "state",
    "noise_start": "episode",
    "start_phase": "fixed",
    "initial_clamp": True,
    "selection": "proportional",
    "mutation_draw": "replacement",
}
"""The switches that can be traced, each with the value its flag's True stands for."""


def flag(name: str, value) -> bool:
    """The flag of switch ``name`` at ``value`` (True where it is :data:`VALUES` ``[name]``)."""
    return value == VALUES[name]


def is_flag(value) -> bool:
    """Whether a switch's ``value`` is a flag (an array, traced or not) rather than a value."""
    return isinstance(value, jax.Array)


def when(value, name: str) -> bool | jax.Array:
    """A switch's ``value`` or flag as a flag: whether it is :data:`VALUES` ``[name]``."""
    return value if is_flag(value) else flag(name, value)


def pick(condition, if_true: Callable[[], Any], if_false: Callable[[], Any]):
    """``if_true()`` where ``condition`` holds, else ``if_false()`` (pytrees of one structure).

    A Python bool traces one branch only; a flag traces both and selects with
    ``jnp.where``, leaf by leaf.
    """
    if not is_flag(condition):
        return if_true() if condition else if_false()
    a, b = if_true(), if_false()
    return jax.tree_util.tree_map(lambda x, y: jnp.where(condition, x, y), a, b)

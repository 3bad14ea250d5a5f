"""Black-box optimisers of CPG-RBFN controllers, as pure ``init`` / ``step`` pairs.

Each algorithm is built by a factory that closes over its static config and returns an
:class:`Algorithm` of pure functions; it never sees the fitness function.  The caller
evaluates: ``q = ask(state, key)``, then ``tell(state, q, f)`` with
``f = fitness(q.candidates, q.key, q.set_index, q.fresh)`` (higher is better; with
``q.history`` too when the ask carries delay lines).  An
algorithm whose first state needs evaluations (the EA's initial population) says so with
``init_ask`` / ``init_tell``; one that needs a preliminary evaluation every step, whose
results its ``ask`` depends on (the EA re-evaluating its population before selection,
as the authors' code), with ``pre_ask`` / ``pre_tell``: a step is then two dependent
evaluations.  So a caller can batch the candidates of several algorithms
into one physics call per phase, the first generation's included
(:func:`cpgjax.trainer.make_group`).
:meth:`Algorithm.start` and :meth:`Algorithm.step` are the one-algorithm shorthands; all
of it is jittable and works under ``vmap`` (over seeds) and ``lax.scan`` (over generations).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

Fitness = Callable[..., jax.Array]
"""``fitness(theta[N, D], key, set_index=None, fresh=None[, history]) -> [N]`` (:class:`Ask`)."""


class Metrics(NamedTuple):
    """What one generation (EA) or epoch (PI^BB) reports."""

    best: jax.Array  # [] best fitness evaluated this generation (NaN only if all were NaN)
    mean: jax.Array  # [] mean over the finite fitnesses evaluated this generation
    evaluations: jax.Array  # [] episodes simulated this generation


class Ask(NamedTuple):
    """What one step asks to have evaluated."""

    candidates: jax.Array  # [N, D] parameters to evaluate
    key: jax.Array  # the key of their evaluation
    aux: Any = None  # what ``tell`` needs besides the fitness (the algorithm's own)
    set_index: Any = None  # [N] int CPG set each candidate keeps (None: drawn per evaluation)
    fresh: Any = None  # [N] bool: candidates never evaluated before (None: all are)
    history: Any = None  # [N, H, 2] carried delay lines, most recent last (None: zeros)
    tails: Any = None  # [N, H, 2] the delay lines the evaluation leaves: its evaluator's
    # (None: the algorithm's signal_tail computes them again from the ask)


class Algorithm(NamedTuple):
    """A pure optimiser that asks for evaluations and is told their fitness."""

    name: str
    init: Callable[[jax.Array], Any]  # key -> state (no evaluation)
    ask: Callable[[Any, jax.Array], Ask]
    tell: Callable[[Any, Ask, jax.Array], tuple[Any, Metrics]]  # (state, ask, fitness [N])
    best: Callable[[Any], jax.Array]  # state -> best flat parameters found so far
    evaluations_per_step: int
    init_ask: Callable[[Any, jax.Array], Ask] | None = None  # (state, init's key): None: none
    init_tell: Callable[[Any, Ask, jax.Array], Any] | None = None  # -> the first state
    pre_ask: Callable[[Any, jax.Array], Ask] | None = None  # (state, step's key): None: none
    pre_tell: Callable[[Any, Ask, jax.Array], Any] | None = None  # -> the state ``ask`` reads

    def start(self, key: jax.Array, fitness: Fitness) -> Any:
        """The first state, its evaluations (if any) done with ``fitness``."""
        state = self.init(key)
        if self.init_ask is None:
            return state
        q = self.init_ask(state, key)
        return self.init_tell(state, q, evaluate(fitness, q))

    def step(self, state: Any, key: jax.Array, fitness: Fitness) -> tuple[Any, Metrics]:
        """One generation: (pre-ask, evaluate, pre-tell,) ask, evaluate with ``fitness``, tell."""
        if self.pre_ask is not None:
            q = self.pre_ask(state, key)
            state = self.pre_tell(state, q, evaluate(fitness, q))
        q = self.ask(state, key)
        return self.tell(state, q, evaluate(fitness, q))


def evaluate(fitness: Fitness, q: Ask) -> jax.Array:
    """``fitness`` of what ``q`` asks for (``q.history`` passed only when it has one)."""
    if q.history is None:
        return fitness(q.candidates, q.key, q.set_index, q.fresh)
    return fitness(q.candidates, q.key, q.set_index, q.fresh, q.history)


def rank_key(f: jax.Array) -> jax.Array:
    """Fitness with NaN mapped to -inf, so NaN ranks worst."""
    return jnp.where(jnp.isnan(f), -jnp.inf, f)


def summarise(f: jax.Array) -> Metrics:
    """Best and mean of a generation's fitnesses, ignoring NaN."""
    finite = jnp.isfinite(f)
    best = jnp.max(rank_key(f))
    best = jnp.where(jnp.isneginf(best), jnp.nan, best)
    mean = jnp.sum(jnp.where(finite, f, 0.0)) / jnp.maximum(jnp.sum(finite), 1)
    mean = jnp.where(jnp.any(finite), mean, jnp.nan)
    return Metrics(best, mean, jnp.asarray(f.shape[0], jnp.int32))

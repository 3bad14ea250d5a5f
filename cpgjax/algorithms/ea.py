"""The paper's neuro-evolution (Algorithm 1, Sec. III.D; Table I).

A population of ``pop_size`` (10) individuals.  Each generation every individual is
evaluated again (fitness is noisy), ``n_children`` (10) children are made, the 20 are
merged, sorted by fitness and the best ``pop_size`` kept.  A child copies a parent drawn
by roulette-wheel selection and adds ``N(0, mutation_sigma^2)`` (sigma 0.01) to
``int(mutation_fraction * D)`` of its parameters (10%: 16 of 160, 12 of 120) picked at
random.  No crossover.

Evaluation order: parents and children are evaluated together in one batched physics
call.  The roulette therefore selects on the fitness each survivor got in the previous
generation's evaluation (the initial population is evaluated once, ``init_ask``), and the
sort uses the fresh evaluation of parents and children together.  Each generation costs
``pop_size + n_children`` episodes, as in the paper.

Roulette rule, defined for any real fitness: weights are ``f - min(f)`` over the finite
fitnesses (so negative fitness is fine and the worst finite individual has weight 0);
when every weight is 0 (all equal, or one finite individual) selection is uniform over
the finite individuals; NaN individuals are never selected (if all are NaN, uniform).
Sorting ranks NaN last and is stable (parents before children on ties).

Per-individual CPG sets (``n_sets > 0``, the authors' code): an individual draws its CPG
set when it is created (the initial population, each child) and keeps it at every
re-evaluation; the evaluation is told each candidate's set and which candidates are new.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.algorithms import Algorithm, Ask, Metrics, rank_key, summarise


@dataclasses.dataclass(frozen=True)
class EAConfig:
    """Algorithm 1's settings; the paper's values are the defaults."""

    pop_size: int = 10
    n_children: int = 10
    mutation_fraction: float = 0.1
    mutation_sigma: float = 0.01

    def __post_init__(self):
        if self.pop_size < 1:
            raise ValueError(f"pop_size={self.pop_size} is out of range; allowed: >= 1")
        if self.n_children < 1:
            raise ValueError(f"n_children={self.n_children} is out of range; allowed: >= 1")
        if not 0 < self.mutation_fraction <= 1:
            raise ValueError(
                f"mutation_fraction={self.mutation_fraction} is out of range; allowed: (0, 1]"
            )
        if not self.mutation_sigma >= 0:
            raise ValueError(f"mutation_sigma={self.mutation_sigma} is out of range; allowed: >= 0")

    def n_mutated(self, dim: int) -> int:
        """How many parameters a child mutates: ``int(fraction * dim)``, at least 1."""
        return max(1, int(self.mutation_fraction * dim))


class EAState(NamedTuple):
    population: jax.Array  # [pop_size, D], sorted best first
    fitness: jax.Array  # [pop_size] each individual's latest evaluation
    sets: jax.Array | None = None  # [pop_size] int each individual's CPG set (n_sets > 0)


def roulette_probabilities(f: jax.Array) -> jax.Array:
    """Selection probabilities for fitness ``f[P]`` (rule in the module docstring)."""
    finite = jnp.isfinite(f)
    fmin = jnp.min(jnp.where(finite, f, jnp.inf))
    w = jnp.where(finite, f - fmin, 0.0)
    total = jnp.sum(w)
    uniform = jnp.where(jnp.any(finite), finite, True).astype(f.dtype)
    w = jnp.where(total > 0, w, uniform)
    return w / jnp.sum(w)


def roulette_select(key: jax.Array, f: jax.Array, n: int) -> jax.Array:
    """Indices ``[n]`` of parents drawn with replacement by roulette wheel."""
    return jax.random.choice(key, f.shape[0], (n,), replace=True, p=roulette_probabilities(f))


def mutate(key: jax.Array, parents: jax.Array, n_mutated: int, sigma: float) -> jax.Array:
    """Add ``N(0, sigma^2)`` to ``n_mutated`` distinct random entries of each row."""
    k_pick, k_noise = jax.random.split(key)
    n, d = parents.shape
    ranks = jnp.argsort(jax.random.uniform(k_pick, (n, d)), axis=1).argsort(axis=1)
    mask = ranks < n_mutated
    return parents + jnp.where(mask, sigma * jax.random.normal(k_noise, (n, d)), 0.0)


def survivors(f: jax.Array, n: int) -> jax.Array:
    """Indices of the ``n`` fittest, best first (NaN last, stable on ties)."""
    return jnp.argsort(-rank_key(f), stable=True)[:n]


def truncate(population: jax.Array, f: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """The ``n`` fittest rows, best first (NaN last, stable on ties)."""
    order = survivors(f, n)
    return population[order], f[order]


def make(config: EAConfig, init_theta, project=lambda x: x, n_sets: int = 0) -> Algorithm:
    """Algorithm 1 over flat parameters.

    ``init_theta(key) -> [D]`` draws one random individual; ``project(theta[N, D])``
    maps parameters back into their allowed range after mutation.  ``n_sets > 0`` gives
    each individual a CPG set of its own, drawn when it is created.
    """
    p, c = config.pop_size, config.n_children

    def draw_sets(key, n):
        return jax.random.randint(jax.random.fold_in(key, 1), (n,), 0, n_sets) if n_sets else None

    def init(key: jax.Array) -> EAState:
        k_pop, _ = jax.random.split(key)
        pop = jax.vmap(init_theta)(jax.random.split(k_pop, p))
        return EAState(pop, jnp.full(p, jnp.nan, pop.dtype), draw_sets(k_pop, p))

    def init_ask(state: EAState, key: jax.Array) -> Ask:
        _, k_eval = jax.random.split(key)
        return Ask(state.population, k_eval, None, state.sets, jnp.ones(p, bool))

    def init_tell(state: EAState, q: Ask, f: jax.Array) -> EAState:
        return state._replace(fitness=f)

    def ask(state: EAState, key: jax.Array) -> Ask:
        k_sel, k_mut, k_eval = jax.random.split(key, 3)
        d = state.population.shape[1]
        idx = roulette_select(k_sel, state.fitness, c)
        children = mutate(k_mut, state.population[idx], config.n_mutated(d), config.mutation_sigma)
        children = project(children)
        sets = None if state.sets is None else jnp.concatenate([state.sets, draw_sets(k_sel, c)])
        fresh = jnp.arange(p + c) >= p
        return Ask(jnp.concatenate([state.population, children]), k_eval, None, sets, fresh)

    def tell(state: EAState, q: Ask, f: jax.Array) -> tuple[EAState, Metrics]:
        order = survivors(f, p)
        sets = None if q.set_index is None else q.set_index[order]
        return EAState(q.candidates[order], f[order], sets), summarise(f)

    def best(state: EAState) -> jax.Array:
        return state.population[0]

    return Algorithm("ea", init, ask, tell, best, p + c, init_ask, init_tell)

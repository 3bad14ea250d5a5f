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

Switches (keyword arguments of :func:`make`) where the paper's text and the authors' code
(``evolutionary/neuroevolution.py``, ``evolutionary/functions.py``) differ; every default
is the behaviour described above:

- ``selection`` (``SELECTIONS``): ``shifted``, the rule above (cpgjax), or
  ``proportional``, the authors' ``norm_fitness_of_generation`` and
  ``roulette_wheel_selection``: ``p = f / sum(f)``, ``u ~ U(0, 1)``, the parent is the
  first index whose cumulative sum of ``p`` exceeds ``u``, else index 0.  It inverts when
  every ``f < 0`` (the worst is likeliest) and for mixed signs is whatever that loop
  gives.  NaN (any non-finite fitness) is left out of the sum and the cumulative sums,
  so it is never selected; the fallback is the first finite individual (index 0 when that
  one is finite, as the authors'), index 0 when none is.  A zero sum gives IEEE infinities
  or NaN, as the authors' NumPy floats would.
- ``selection_values`` (``SELECTION_VALUES``): ``previous``, the one-call order above, or
  ``fresh``, the authors' loop: each generation first re-evaluates the current population
  (``pre_ask``/``pre_tell``, one physics call), selects parents on those fresh values,
  then evaluates only the children (a second, dependent call), merges the parents' fresh
  values with the children's, sorts and truncates.  The initial population needs no
  evaluation of its own (no ``init_ask``): the first generation's re-evaluation
  evaluates it, as new individuals.  Still ``pop_size + n_children`` episodes a
  generation; its metrics are over all of them.  The state tracks which individuals were
  ever evaluated (``evaluated``), which is the evaluation's ``fresh`` flag.
- ``mutation_draw`` (``MUTATION_DRAWS``): ``distinct``, ``int(fraction * D)`` distinct
  parameters (cpgjax), or ``replacement``, the authors' ``mutate``: ``int(fraction * D)``
  indices drawn with replacement, each draw adding its own ``N(0, sigma^2)`` sample (a
  repeated index gets the sum of its samples).
- ``signal_tail``: None, the delayed kernels read the oscillator's own pre-history
  (cpgjax); given (``signal_tail(ask) -> [N, H, 2]``, e.g.
  ``functools.partial(cpgjax.evaluate.signal_tail, config)`` under
  ``delay_line="carried"``), the authors' carried ``Delayline``: each individual keeps the
  last ``H`` signal values of its latest episode in the state (``tails``) and its next
  evaluation reads them (``Ask.history``); a new individual's line is zeros.

(Whether the initial population's learned centres are clamped is ``init_theta``'s
business: :func:`cpgjax.evaluate.init_theta`'s ``clamp``; children are always projected.)
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax import traced
from cpgjax.algorithms import Algorithm, Ask, Metrics, rank_key, summarise
from cpgjax.fields import Checked, check_value, setting


@dataclasses.dataclass(frozen=True)
class EAConfig(Checked):
    """Algorithm 1's settings; the paper's values are the defaults."""

    pop_size: int = setting(10, "population size (Algorithm 1: 10)", low=1, high=100_000)
    n_children: int = setting(10, "children made each generation (10)", low=1, high=100_000)
    mutation_fraction: float = setting(
        0.1,
        "fraction of the parameters a child mutates (the paper: 0.1)",
        low=0.0,
        high=1.0,
        low_open=True,
        aliases=("--mutation-fraction",),
    )
    mutation_sigma: float = setting(
        0.01,
        "std of the mutation noise (the paper: 0.01)",
        low=0.0,
        high=100.0,
        aliases=("--mutation-sigma",),
    )

    def n_mutated(self, dim: int) -> int:
        """How many parameters a child mutates: ``int(fraction * dim)``, at least 1."""
        return max(1, int(self.mutation_fraction * dim))


SELECTIONS = ("shifted", "proportional")
SELECTION_VALUES = ("previous", "fresh")
MUTATION_DRAWS = ("distinct", "replacement")


class EAState(NamedTuple):
    population: jax.Array  # [pop_size, D], sorted best first (by the latest sort)
    fitness: jax.Array  # [pop_size] each individual's latest evaluation
    sets: jax.Array | None = None  # [pop_size] int each individual's CPG set (n_sets > 0)
    tails: jax.Array | None = None  # [pop_size, H, 2] carried delay lines (signal_tail)
    evaluated: jax.Array | None = None  # [pop_size] bool ever evaluated (selection "fresh")


def roulette_probabilities(f: jax.Array) -> jax.Array:
    """Selection probabilities for fitness ``f[P]`` (rule in the module docstring)."""
    finite = jnp.isfinite(f)
    fmin = jnp.min(jnp.where(finite, f, jnp.inf))
    w = jnp.where(finite, f - fmin, 0.0)
    total = jnp.sum(w)
    uniform = jnp.where(jnp.any(finite), finite, True).astype(f.dtype)
    w = jnp.where(total > 0, w, uniform)
    return w / jnp.sum(w)


def proportional_index(f: jax.Array, u: jax.Array) -> jax.Array:
    """The authors' roulette for ``u[n]`` in [0, 1): indices ``[n]`` (module docstring)."""
    finite = jnp.isfinite(f)
    fz = jnp.where(finite, f, 0.0)
    cum = jnp.cumsum(jnp.where(finite, fz / jnp.sum(fz), 0.0))
    hit = cum[None, :] > u[:, None]  # [n, P]
    return jnp.where(jnp.any(hit, axis=1), jnp.argmax(hit, axis=1), jnp.argmax(finite))


def roulette_select(key: jax.Array, f: jax.Array, n: int, rule="shifted") -> jax.Array:
    """Indices ``[n]`` of parents drawn with replacement by roulette wheel (``rule``, or
    its flag: :mod:`cpgjax.traced`)."""
    return traced.pick(
        traced.when(rule, "selection"),
        lambda: proportional_index(f, jax.random.uniform(key, (n,), f.dtype)),
        lambda: jax.random.choice(key, f.shape[0], (n,), replace=True, p=roulette_probabilities(f)),
    )


def mutate(
    key: jax.Array, parents: jax.Array, n_mutated: int, sigma: float, draw="distinct"
) -> jax.Array:
    """Add ``N(0, sigma^2)`` to ``n_mutated`` random entries of each row (``draw``, or its
    flag: see top)."""
    k_pick, k_noise = jax.random.split(key)
    n, d = parents.shape

    def with_replacement():
        idx = jax.random.randint(k_pick, (n, n_mutated), 0, d)
        noise = sigma * jax.random.normal(k_noise, (n, n_mutated), parents.dtype)
        return parents.at[jnp.arange(n)[:, None], idx].add(noise)  # repeats add up

    def distinct():
        ranks = jnp.argsort(jax.random.uniform(k_pick, (n, d)), axis=1).argsort(axis=1)
        mask = ranks < n_mutated
        return parents + jnp.where(mask, sigma * jax.random.normal(k_noise, (n, d)), 0.0)

    return traced.pick(traced.when(draw, "mutation_draw"), with_replacement, distinct)


def survivors(f: jax.Array, n: int) -> jax.Array:
    """Indices of the ``n`` fittest, best first (NaN last, stable on ties)."""
    return jnp.argsort(-rank_key(f), stable=True)[:n]


def truncate(population: jax.Array, f: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """The ``n`` fittest rows, best first (NaN last, stable on ties)."""
    order = survivors(f, n)
    return population[order], f[order]


def _check(name: str, value, allowed: tuple[str, ...]) -> None:
    if not traced.is_flag(value):
        check_value(name, value, {"choices": allowed})


def make(
    config: EAConfig,
    init_theta,
    project=lambda x: x,
    n_sets: int = 0,
    *,
    selection="shifted",
    selection_values: str = "previous",
    mutation_draw="distinct",
    signal_tail=None,
) -> Algorithm:
    """Algorithm 1 over flat parameters.

    ``init_theta(key) -> [D]`` draws one random individual; ``project(theta[N, D])``
    maps parameters back into their allowed range after mutation.  ``n_sets > 0`` gives
    each individual a CPG set of its own, drawn when it is created.  ``selection``,
    ``selection_values``, ``mutation_draw`` and ``signal_tail`` (``Ask -> [N, H, 2]``,
    a carried delay line) are the switches of the module docstring (``selection`` and
    ``mutation_draw`` may be flags: :mod:`cpgjax.traced`).
    """
    _check("selection", selection, SELECTIONS)
    _check("selection_values", selection_values, SELECTION_VALUES)
    _check("mutation_draw", mutation_draw, MUTATION_DRAWS)
    p, c = config.pop_size, config.n_children
    fresh_values = selection_values == "fresh"

    def draw_sets(key, n):
        return jax.random.randint(jax.random.fold_in(key, 1), (n,), 0, n_sets) if n_sets else None

    def tail(q: Ask):
        if signal_tail is None:
            return None
        return signal_tail(q) if q.tails is None else q.tails  # the evaluator's, if told

    def init(key: jax.Array) -> EAState:
        k_pop, _ = jax.random.split(key)
        pop = jax.vmap(init_theta)(jax.random.split(k_pop, p))
        state = EAState(pop, jnp.full(p, jnp.nan, pop.dtype), draw_sets(k_pop, p))
        if signal_tail is not None:  # new individuals: empty (zero) delay lines
            q = Ask(pop, key, None, state.sets, jnp.ones(p, bool))
            shape = jax.eval_shape(signal_tail, q)
            state = state._replace(tails=jnp.zeros(shape.shape, shape.dtype))
        if fresh_values:
            state = state._replace(evaluated=jnp.zeros(p, bool))
        return state

    def init_ask(state: EAState, key: jax.Array) -> Ask:
        _, k_eval = jax.random.split(key)
        return Ask(state.population, k_eval, None, state.sets, jnp.ones(p, bool), state.tails)

    def init_tell(state: EAState, q: Ask, f: jax.Array) -> EAState:
        return state._replace(fitness=f, tails=tail(q))

    def pre_ask(state: EAState, key: jax.Array) -> Ask:
        k_pre = jax.random.fold_in(key, 3)  # distinct from ask's split(key, 3)
        return Ask(state.population, k_pre, None, state.sets, ~state.evaluated, state.tails)

    def pre_tell(state: EAState, q: Ask, f: jax.Array) -> EAState:
        return state._replace(fitness=f, tails=tail(q), evaluated=jnp.ones(p, bool))

    def ask(state: EAState, key: jax.Array) -> Ask:
        k_sel, k_mut, k_eval = jax.random.split(key, 3)
        d = state.population.shape[1]
        idx = roulette_select(k_sel, state.fitness, c, selection)
        children = mutate(
            k_mut, state.population[idx], config.n_mutated(d), config.mutation_sigma, mutation_draw
        )
        children = project(children)
        child_sets = draw_sets(k_sel, c)
        if fresh_values:  # the parents were evaluated by pre_ask: only the children now
            return Ask(children, k_eval, None, child_sets, jnp.ones(c, bool))
        sets = None if state.sets is None else jnp.concatenate([state.sets, child_sets])
        fresh = jnp.arange(p + c) >= p
        history = None
        if state.tails is not None:
            empty = jnp.zeros((c,) + state.tails.shape[1:], state.tails.dtype)
            history = jnp.concatenate([state.tails, empty])
        candidates = jnp.concatenate([state.population, children])
        return Ask(candidates, k_eval, None, sets, fresh, history)

    def tell(state: EAState, q: Ask, f: jax.Array) -> tuple[EAState, Metrics]:
        candidates, sets, tails = q.candidates, q.set_index, tail(q)
        if fresh_values:  # merge the parents' fresh values with the children's
            candidates = jnp.concatenate([state.population, candidates])
            f = jnp.concatenate([state.fitness, f])
            if sets is not None:
                sets = jnp.concatenate([state.sets, sets])
            if tails is not None:
                tails = jnp.concatenate([state.tails, tails])
        order = survivors(f, p)
        new = EAState(
            candidates[order],
            f[order],
            None if sets is None else sets[order],
            None if tails is None else tails[order],
            jnp.ones(p, bool) if fresh_values else None,
        )
        return new, summarise(f)

    def best(state: EAState) -> jax.Array:
        return state.population[0]

    if fresh_values:
        return Algorithm("ea", init, ask, tell, best, p + c, pre_ask=pre_ask, pre_tell=pre_tell)
    return Algorithm("ea", init, ask, tell, best, p + c, init_ask, init_tell)

"""evosax's evolution strategies as cpgjax algorithms: baselines beside the paper's two.

One adapter turns an evosax strategy (``init / ask / tell`` over a ``flax`` state) into
an :class:`~cpgjax.algorithms.Algorithm` over flat parameters.  evosax minimises and
cpgjax maximises, so the adapter tells evosax ``-fitness``; a NaN return (a diverged
episode) is told as the worst finite return of its generation, so it is never preferred
and never poisons the update.  The policy an evosax strategy returns is the mean of its
search distribution (as PI^BB's is its ``theta``).

Every strategy starts its mean at the network's random init (as the paper's methods do)
and its search scale at PI^BB's ``sigma0`` (0.05), so the comparison differs only in the
update rule; other settings are evosax's defaults (:class:`ESConfig`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.algorithms import Algorithm, Ask, Metrics, summarise


@dataclasses.dataclass(frozen=True)
class ESConfig:
    """Settings shared by the evosax baselines."""

    population: int = 20  # episodes per generation: Algorithm 1's budget (10 + 10 children)
    sigma0: float = 0.05  # initial search scale (PI^BB's sigma0)
    learning_rate: float = 0.05  # OpenAI-ES's Adam step and PGPE's ClipUp step

    def __post_init__(self):
        if self.population < 2 or self.population % 2:
            raise ValueError(
                f"population={self.population} is out of range; allowed: even, >= 2 "
                "(antithetic sampling)"
            )
        if not self.sigma0 > 0:
            raise ValueError(f"sigma0={self.sigma0} is out of range; allowed: > 0")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate={self.learning_rate} is out of range; allowed: > 0")


def _strategy(name: str, config: ESConfig, dim: int):
    """The evosax strategy object and its params for ``name``."""
    import optax
    from evosax import algorithms as ev
    from evosax.core import optimizer as evo_opt

    solution = jnp.zeros(dim)
    p = config.population
    if name == "open_es":
        es = ev.Open_ES(
            p,
            solution,
            optimizer=optax.adam(config.learning_rate),
            std_schedule=optax.constant_schedule(config.sigma0),
        )
        return es, es.default_params
    if name == "pgpe":
        es = ev.PGPE(
            p,
            solution,
            optimizer=evo_opt.clipup(learning_rate=config.learning_rate, max_velocity=0.1),
        )
        return es, es.default_params.replace(std_init=config.sigma0)
    cls = {"snes": ev.SNES, "sep_cma_es": ev.Sep_CMA_ES, "cma_es": ev.CMA_ES}[name]
    es = cls(p, solution)
    return es, es.default_params.replace(std_init=config.sigma0)


NAMES = ("open_es", "snes", "pgpe", "sep_cma_es", "cma_es")


class ESState(NamedTuple):
    es: object  # the evosax strategy's state (a flax dataclass pytree)


def make(name: str, config: ESConfig, init_theta, dim: int) -> Algorithm:
    """The evosax strategy ``name`` (one of :data:`NAMES`) over flat parameters ``[dim]``."""
    if name not in NAMES:
        raise ValueError(f"unknown evosax strategy {name!r}; allowed: {', '.join(NAMES)}")
    es, params = _strategy(name, config, dim)

    def init(key: jax.Array) -> ESState:
        k_mean, k_es = jax.random.split(key)
        return ESState(es.init(k_es, init_theta(k_mean), params))

    def ask(state: ESState, key: jax.Array) -> Ask:
        k_ask, k_eval = jax.random.split(key)
        candidates, es_state = es.ask(k_ask, state.es, params)
        return Ask(candidates, k_eval, (es_state, k_ask))

    def tell(state: ESState, q: Ask, f: jax.Array) -> tuple[ESState, Metrics]:
        es_state, k_ask = q.aux
        finite = jnp.isfinite(f)
        worst = jnp.min(jnp.where(finite, f, jnp.inf))
        told = jnp.where(finite, f, jnp.where(jnp.any(finite), worst, 0.0))
        new, _ = es.tell(jax.random.fold_in(k_ask, 1), q.candidates, -told, es_state, params)
        return ESState(new), summarise(f)

    def best(state: ESState) -> jax.Array:
        return state.es.mean

    return Algorithm(name, init, ask, tell, best, config.population)

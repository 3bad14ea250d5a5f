"""evosax's evolution strategies as cpgjax algorithms: baselines beside the paper's two.

One adapter turns an evosax strategy (``init / ask / tell`` over a ``flax`` state) into
an :class:`~cpgjax.algorithms.Algorithm` over flat parameters.  evosax minimises and
cpgjax maximises, so the adapter tells evosax ``-fitness``; a NaN return (a diverged
episode) is told as the worst finite return of its generation, so it is never preferred
and never poisons the update.  The policy an evosax strategy returns is the mean of its
search distribution (as PI^BB's is its ``theta``).

Every strategy starts its mean at the network's random init (as the paper's methods do)
and its search scale at PI^BB's ``sigma0`` (0.05), so the comparison differs only in the
update rule.  Each strategy has its own settings dataclass (:class:`ESConfig` and the
subclasses below), one flag per field.  Where a setting is ours, not evosax's default, its
help says so: OpenAI-ES's optimiser is Adam with step 0.05 (evosax: SGD, 1e-3) and PGPE's
ClipUp step and maximum speed are 0.05 and 0.1 (evosax: 0.01 and 0.02), so that the mean
moves on the scale of the search distribution each generation, as PI^BB's does; evosax's
own values are one flag away (``--open-es-optimizer sgd --open-es-learning-rate 0.001``,
``--pgpe-learning-rate 0.01 --pgpe-max-speed 0.02``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.algorithms import Algorithm, Ask, Metrics, summarise
from cpgjax.fields import Checked, setting


@dataclasses.dataclass(frozen=True)
class ESConfig(Checked):
    """Settings every evosax baseline has (SNES, Sep-CMA-ES and CMA-ES have no others)."""

    population: int = setting(
        20,
        "episodes per generation (20: Algorithm 1's budget, 10 + 10 children)",
        low=2,
        high=100_000,
    )
    sigma0: float = setting(
        0.05, "initial search scale (PI^BB's sigma0)", low=0.0, high=100.0, low_open=True
    )


def _antithetic_population():
    """The population of a strategy that samples antithetic pairs: even."""
    return setting(
        20, "episodes per generation (even: antithetic pairs)", low=2, high=100_000, even=True
    )


@dataclasses.dataclass(frozen=True)
class OpenESConfig(ESConfig):
    """OpenAI-ES: antithetic sampling, a gradient step by an optax optimiser."""

    population: int = _antithetic_population()
    optimizer: str = setting(
        "adam", "optimiser (ours: adam; evosax's: sgd)", choices=("adam", "sgd")
    )
    learning_rate: float = setting(
        0.05, "optimiser step (ours: 0.05; evosax's: 0.001)", low=0.0, high=10.0, low_open=True
    )


@dataclasses.dataclass(frozen=True)
class PGPEConfig(ESConfig):
    """PGPE: antithetic sampling, ClipUp steps."""

    population: int = _antithetic_population()
    learning_rate: float = setting(
        0.05, "ClipUp step (ours: 0.05; evosax's: 0.01)", low=0.0, high=10.0, low_open=True
    )
    max_speed: float = setting(
        0.1, "ClipUp maximum speed (ours: 0.1; evosax's: 0.02)", low=0.0, high=10.0, low_open=True
    )


def _strategy(name: str, config: ESConfig, dim: int):
    """The evosax strategy object and its params for ``name``."""
    import optax
    from evosax import algorithms as ev
    from evosax.core import optimizer as evo_opt

    solution = jnp.zeros(dim)
    p = config.population
    if name == "open_es":
        opt = {"adam": optax.adam, "sgd": optax.sgd}[config.optimizer](config.learning_rate)
        es = ev.Open_ES(
            p, solution, optimizer=opt, std_schedule=optax.constant_schedule(config.sigma0)
        )
        return es, es.default_params
    if name == "pgpe":
        clip = evo_opt.clipup(learning_rate=config.learning_rate, max_velocity=config.max_speed)
        es = ev.PGPE(p, solution, optimizer=clip)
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

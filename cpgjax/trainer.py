"""Training as pure JAX: ``lax.scan`` over generations, ``vmap`` over seeds.

``make_train(config)`` returns a :class:`Trainer` whose functions are all jitted:

- ``init(seeds)`` -> :class:`TrainState` for a batch of integer seeds;
- ``run_chunk(state, n)`` -> ``(state, metrics)``: ``n`` generations for every seed
  in one compiled call (the chunked runner in :mod:`cpgjax.runner` loops over these);
- ``train(seeds)`` -> ``(state, metrics)``: the whole run in one call (notebooks).

Randomness is a function of ``(seed, generation)`` only, so a run split into chunks
(or interrupted and resumed) computes exactly what one uninterrupted call computes.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import evaluate, experiments
from cpgjax.algorithms import Algorithm, Metrics, ea, pibb


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run's numbers."""

    experiment: str = "alternating_noisy"
    algorithm: str = "ea"
    generations: int | None = None  # None: the experiment's (500)
    steps: int | None = None  # None: the experiment's (1000)
    backend: str = "auto"
    ea: ea.EAConfig = ea.EAConfig()
    pibb: pibb.PIBBConfig = pibb.PIBBConfig()

    def __post_init__(self):
        exp = experiments.get(self.experiment)
        experiments.check_algorithm(self.algorithm)
        if self.generations is not None and self.generations < 1:
            raise ValueError(f"generations={self.generations} is out of range; allowed: >= 1")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"steps={self.steps} is out of range; allowed: >= 1")
        exp.eval_config(self.algorithm, steps=self.steps, backend=self.backend)

    @property
    def n_generations(self) -> int:
        return self.generations or experiments.get(self.experiment).generations

    @property
    def eval_config(self) -> evaluate.EvalConfig:
        return experiments.get(self.experiment).eval_config(
            self.algorithm, steps=self.steps, backend=self.backend
        )


class TrainState(NamedTuple):
    """Per-seed training state (every leaf has a leading seed axis when batched)."""

    alg: Any  # the algorithm's state
    key: jax.Array  # [2] uint32 raw key of the seed
    generation: jax.Array  # [] int32 generations done


def build_algorithm(config: TrainConfig) -> Algorithm:
    """The configured algorithm, closed over its fitness function."""
    ec = config.eval_config
    fitness = functools.partial(evaluate.fitness, ec)
    init_theta = functools.partial(evaluate.init_theta, config=ec)
    if config.algorithm == "ea":
        return ea.make(
            config.ea,
            fitness,
            lambda k: init_theta(k),
            project=functools.partial(evaluate.project, ec),
        )
    return pibb.make(config.pibb, fitness, lambda k: init_theta(k))


def _raw_key(seed) -> jax.Array:
    return jax.random.key_data(jax.random.key(seed))


class Trainer(NamedTuple):
    """Jitted entry points of one training configuration."""

    config: TrainConfig
    algorithm: Algorithm
    init: Any  # (seeds [S] int) -> TrainState
    run_chunk: Any  # (TrainState, n static) -> (TrainState, Metrics [S, n])
    train: Any  # (seeds [S] int) -> (TrainState, Metrics [S, G])
    best: Any  # TrainState -> [S, D] best parameters per seed


def make_train(config: TrainConfig) -> Trainer:
    """Build the jitted, seed-vmapped trainer for ``config``."""
    alg = build_algorithm(config)

    def init_one(raw_key: jax.Array) -> TrainState:
        key = jax.random.wrap_key_data(raw_key)
        return TrainState(alg.init(jax.random.fold_in(key, 0)), raw_key, jnp.int32(0))

    def step_one(state: TrainState, _) -> tuple[TrainState, Metrics]:
        key = jax.random.fold_in(
            jax.random.fold_in(jax.random.wrap_key_data(state.key), 1), state.generation
        )
        alg_state, metrics = alg.step(state.alg, key)
        return TrainState(alg_state, state.key, state.generation + 1), metrics

    def chunk_one(state: TrainState, n: int):
        return jax.lax.scan(step_one, state, None, length=n)

    @jax.jit
    def init(seeds):
        keys = jax.vmap(_raw_key)(jnp.asarray(seeds, jnp.uint32))
        return jax.vmap(init_one)(keys)

    run_chunk = jax.jit(jax.vmap(chunk_one, in_axes=(0, None)), static_argnums=1)

    def train(seeds):
        return run_chunk(init(seeds), config.n_generations)

    best = jax.jit(jax.vmap(lambda s: alg.best(s.alg)))
    return Trainer(config, alg, init, run_chunk, train, best)


def metrics_to_numpy(m: Metrics) -> dict[str, np.ndarray]:
    """Metrics pytree to a dict of NumPy arrays ``[S, n]``."""
    return {k: np.asarray(v) for k, v in m._asdict().items()}

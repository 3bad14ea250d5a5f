"""Training as pure JAX: ``lax.scan`` over generations, ``vmap`` over seeds.

``make_train(config)`` returns a :class:`Trainer` whose functions are all jitted:

- ``init(seeds)`` -> :class:`TrainState` for a batch of integer seeds in ``[0, 2**64)``;
- ``run_chunk(state, n)`` -> ``(state, metrics)``: ``n`` generations for every seed
  in one compiled call (the chunked runner in :mod:`cpgjax.runner` loops over these);
- ``train(seeds)`` -> ``(state, metrics)``: the whole run in one call (notebooks).

``make_group(configs)`` trains several configurations together, with one physics call
per generation for all of them (:class:`Group`).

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

from cpgjax import evaluate
from cpgjax.algorithms import Algorithm, Metrics, registry
from cpgjax.config import EVALUATION_SWITCHES, SEED_LIMIT, Protocol, TrainConfig
from cpgjax.fields import ConfigError, check_range

__all__ = ["Group", "TrainConfig", "TrainState", "Trainer", "make_group", "make_train"]


class TrainState(NamedTuple):
    """Per-seed training state (every leaf has a leading seed axis when batched)."""

    alg: Any  # the algorithm's state
    key: jax.Array  # [2] uint32 raw key of the seed
    generation: jax.Array  # [] int32 generations done


def essence(config: TrainConfig) -> TrainConfig:
    """``config`` with what does not change its numbers at fixed values: its experiment
    label, and every protocol switch that neither the evaluation nor its strategy reads
    (:attr:`~cpgjax.algorithms.registry.Strategy.switches`) at the paper's default.

    Members of one essence compute the same numbers for the same seeds, so a group trains
    each essence once (PI^BB under the authors' selection rule and under the paper's is one
    training); the trainer builds every member from its essence.
    """
    reads = set(EVALUATION_SWITCHES) | set(registry.get(config.strategy).switches)
    base = Protocol()
    unread = {
        f.name: getattr(base, f.name)
        for f in dataclasses.fields(Protocol)
        if f.name not in reads and getattr(config.protocol, f.name) != getattr(base, f.name)
    }
    if not unread and config.experiment == "":
        return config
    return dataclasses.replace(
        config, experiment="", protocol=dataclasses.replace(config.protocol, **unread)
    )


def distinct(configs) -> tuple[TrainConfig, ...]:
    """The essences of ``configs`` (:func:`essence`), each once, in order of first use."""
    return tuple(dict.fromkeys(essence(c) for c in configs))


def build_algorithm(config: TrainConfig) -> Algorithm:
    """The configured strategy (:mod:`cpgjax.algorithms.registry`), built from the
    configuration's essence (:func:`essence`); the trainer evaluates."""
    config = essence(config)
    ec = config.eval_config
    own_sets = config.protocol.cpg_assignment == "individual" and len(ec.cpg_sets) > 1
    p = config.protocol
    build = registry.Build(
        init_theta=functools.partial(evaluate.init_theta, config=ec, clamp=p.initial_clamp),
        project=functools.partial(evaluate.project, ec),
        n_sets=len(ec.cpg_sets) if own_sets else 0,
        dim=evaluate.dim(ec),
        protocol=p,
        signal_tail=functools.partial(evaluate.signal_tail, ec)
        if p.delay_line == "carried"
        else None,
    )
    return registry.get(config.strategy).make(config.settings, build)


def seed_keys(seeds) -> np.ndarray:
    """Raw threefry keys ``[S, 2]`` uint32 of integer seeds: ``[seed >> 32, seed & 0xffffffff]``.

    This is ``jax.random.key(seed)`` for every seed (below 2**32 with or without x64),
    computed on the host so that no seed wraps around in 32-bit arithmetic.
    """
    values = []
    for s in np.ravel(np.asarray(seeds, dtype=object)):
        if isinstance(s, float | np.floating):
            raise ConfigError("seed", s, "an integer", "of the wrong type")
        check_range("seed", int(s), low=0, high=SEED_LIMIT - 1)
        values.append(int(s))
    return np.array([[v >> 32, v & 0xFFFFFFFF] for v in values], np.uint32).reshape(-1, 2)


def _generation_key(state: TrainState) -> jax.Array:
    key = jax.random.wrap_key_data(state.key)
    return jax.random.fold_in(jax.random.fold_in(key, 1), state.generation)


class Trainer(NamedTuple):
    """Jitted entry points of one training configuration."""

    config: TrainConfig
    algorithm: Algorithm
    init_keys: Any  # (raw keys [S, 2] uint32, see seed_keys) -> TrainState
    init: Any  # (seeds [S] int) -> TrainState
    run_chunk: Any  # (TrainState, n static) -> (TrainState, Metrics [S, n])
    train: Any  # (seeds [S] int) -> (TrainState, Metrics [S, G])
    best: Any  # TrainState -> [S, D] best parameters per seed


class Group(NamedTuple):
    """Jitted entry points of several configurations trained together.

    Every function takes and returns one entry per member, in the order of ``configs``.
    """

    configs: tuple[TrainConfig, ...]
    algorithms: tuple[Algorithm, ...]
    init_keys: Any  # (raw keys [S, 2] uint32, see seed_keys) -> tuple of TrainState
    init: Any  # (seeds [S] int) -> tuple of TrainState
    run_chunk: Any  # (states, n static) -> (states, tuple of Metrics [S, n])
    train: Any  # (seeds [S] int) -> (states, tuple of Metrics [S, G])
    best: Any  # states -> tuple of [S, D]


def check_group(configs, same_generations: bool = True) -> tuple[TrainConfig, ...]:
    """``configs`` as a tuple, if they can share one physics call per generation (the
    runner also trains members of different lengths together: ``same_generations=False``)."""
    configs = tuple(configs)
    if not configs:
        raise ValueError("a training group needs at least one configuration")
    first = configs[0]
    what = ("steps", "backend", "body") + (("generations",) if same_generations else ())
    for c in configs[1:]:
        for name in what:
            a, b = getattr(c, name), getattr(first, name)
            if a != b:
                raise ValueError(
                    f"{name}={a!r} of {c.label} differs from {b!r}; "
                    "allowed: one value for every member of a group"
                )
    return configs


def check_same(configs, same) -> tuple[int, ...]:
    """``same`` (each member's index of the member whose state it shares, itself where
    none) checked against ``configs``: an earlier member that shares none and has the same
    essence (:func:`essence`); None: each member its own."""
    if same is None:
        return tuple(range(len(configs)))
    same = tuple(int(j) for j in same)
    if len(same) != len(configs):
        raise ValueError(f"same has {len(same)} entries for {len(configs)} members")
    for i, j in enumerate(same):
        if not (0 <= j <= i and same[j] == j and essence(configs[j]) == essence(configs[i])):
            raise ValueError(
                f"same[{i}]={j}: allowed: {i}, or an earlier member of the same essence "
                "that shares no other's state"
            )
    return same


def _group_functions(configs: tuple[TrainConfig, ...], same: tuple[int, ...]):
    """Unjitted per-seed ``init``, ``chunk`` and ``best`` of a group, and its algorithms.

    Each generation every member asks for its candidates, all members' episodes run in
    one batched physics call, and each member is told its own returns: exactly what
    each member's ``step`` computes alone, with one simulation instead of several.  The
    members with a ``pre_ask`` (the EA re-evaluating its population before selection)
    first have their preliminary evaluations run together in one call of their own.

    Members of one essence (:func:`essence`) compute the same numbers from the same
    state: ``init`` starts each essence once; ``chunk`` trains once each member that
    ``same`` (:func:`check_same`) says shares another's state, and returns it that one's.
    """
    essences = [essence(c) for c in configs]
    unique = tuple(dict.fromkeys(essences))
    kind = [unique.index(e) for e in essences]  # each member's essence
    algs = tuple(build_algorithm(c) for c in unique)
    ecs = tuple(c.eval_config for c in unique)
    trained = sorted(set(same))  # the members a chunk trains
    own = [trained.index(j) for j in same]  # each member's trained one

    def evaluate_together(kinds, asks):
        """Returns of the asks of members of these essences, all in one physics call, and
        the asks told what their evaluation leaves (:func:`evaluate.asked`)."""
        told = [evaluate.asked(ecs[k], q) for k, q in zip(kinds, asks, strict=True)]
        eps, asks = [e for e, _ in told], [q for _, q in told]
        batch = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *eps)
        ret = evaluate.simulate(ecs[0], batch).ret
        return jnp.split(ret, np.cumsum([q.candidates.shape[0] for q in asks])[:-1]), asks

    def init_one(raw_key: jax.Array):
        key = jax.random.fold_in(jax.random.wrap_key_data(raw_key), 0)
        states = [a.init(key) for a in algs]
        members = [i for i, a in enumerate(algs) if a.init_ask is not None]
        if members:
            rets, asks = evaluate_together(
                members, [algs[i].init_ask(states[i], key) for i in members]
            )
            for i, q, f in zip(members, asks, rets, strict=True):
                states[i] = algs[i].init_tell(states[i], q, f)
        return tuple(TrainState(states[k], raw_key, jnp.int32(0)) for k in kind)

    kinds = [kind[j] for j in trained]
    step_algs = [algs[k] for k in kinds]

    def step_all(states, _):
        keys = [_generation_key(s) for s in states]
        alg_states = [s.alg for s in states]
        pre = [i for i, a in enumerate(step_algs) if a.pre_ask is not None]
        if pre:  # the preliminary evaluations, one physics call, before anyone asks
            asks = [step_algs[i].pre_ask(alg_states[i], keys[i]) for i in pre]
            rets, asks = evaluate_together([kinds[i] for i in pre], asks)
            for i, q, f in zip(pre, asks, rets, strict=True):
                alg_states[i] = step_algs[i].pre_tell(alg_states[i], q, f)
        asks = [a.ask(s, k) for a, s, k in zip(step_algs, alg_states, keys, strict=True)]
        rets, asks = evaluate_together(kinds, asks)
        out = [
            a.tell(s, q, f) for a, s, q, f in zip(step_algs, alg_states, asks, rets, strict=True)
        ]
        new = tuple(
            TrainState(o[0], s.key, s.generation + 1) for o, s in zip(out, states, strict=True)
        )
        return new, tuple(o[1] for o in out)

    def chunk_one(states, n: int):
        mine, metrics = jax.lax.scan(step_all, tuple(states[j] for j in trained), None, length=n)
        return tuple(mine[k] for k in own), tuple(metrics[k] for k in own)

    def best_one(states):
        return tuple(algs[k].best(s.alg) for k, s in zip(kind, states, strict=True))

    return tuple(algs[k] for k in kind), init_one, chunk_one, best_one


def _jitted(init_one, chunk_one, best_one):
    """Seed-vmapped, jitted ``init_keys``, ``init``, ``run_chunk``, ``best`` of per-seed
    functions."""

    init_keys = jax.jit(jax.vmap(init_one))

    def init(seeds):
        return init_keys(seed_keys(seeds))

    run_chunk = jax.jit(jax.vmap(chunk_one, in_axes=(0, None)), static_argnums=1)
    return init_keys, init, run_chunk, jax.jit(jax.vmap(best_one))


def _whole_run(init, run_chunk, generations: int | None):
    """``train(seeds)``: every generation of members of one length in one call."""

    def train(seeds):
        if generations is None:
            raise ValueError("train() needs members of one length; the runner trains others")
        return run_chunk(init(seeds), generations)

    return train


BUILT_KEPT = 8
"""Programs a process keeps built (:func:`_once`): a second run of the same
configurations in one process (a notebook, a test suite, a study after a run) reuses the
jitted functions, so XLA does not compile them again."""

_built: dict = {}
_programs: dict = {}
"""The jitted programs, keyed by the members' :func:`program_key` (BUILT_KEPT kept):
a trainer of other lengths or labels reuses the programs of one already built."""


def _once(key, build, kept: dict = _built):
    """``build()``, or what it returned before for ``key`` (the newest BUILT_KEPT kept)."""
    try:
        hash(key)
    except TypeError:  # a configuration holding something unhashable: built every time
        return build()
    if key in kept:
        kept[key] = kept.pop(key)  # the newest again
        return kept[key]
    made = kept[key] = build()
    while len(kept) > BUILT_KEPT:
        kept.pop(next(iter(kept)))
    return made


def forget() -> None:
    """Drop the programs kept built: the next build of any configuration compiles anew."""
    _built.clear()
    _programs.clear()


def program_key(config: TrainConfig) -> TrainConfig:
    """What a member's compiled programs depend on: its :func:`essence` at any length (no
    algorithm reads the number of generations; only ``train`` does, outside the programs)."""
    return dataclasses.replace(essence(config), generations=1)


def make_group(configs, same=None) -> Group:
    """Build the jitted, seed-vmapped trainer of several configurations trained together.

    The members must share episode length, backend and body; their seeds are the same.
    On an accelerator this turns the members' sequential physics into one wider batch (the
    whole paper grid runs as one program); results equal separate runs.  ``train`` needs
    members of one length (``run_chunk`` does not: :mod:`cpgjax.runner` trains members of
    different lengths together while they overlap).  ``same`` (:func:`check_same`): the
    members whose states the caller knows to be equal to an earlier member's (the same
    essence, seeds and generation, e.g. started together), each trained once a chunk.
    """
    configs = check_group(configs, same_generations=False)
    same = check_same(configs, same)

    def programs():
        algs, init_one, chunk_one, best_one = _group_functions(configs, same)
        return algs, *_jitted(init_one, chunk_one, best_one)

    def build() -> Group:
        key = ("group", tuple(program_key(c) for c in configs), same)
        algs, init_keys, init, run_chunk, best = _once(key, programs, _programs)
        lengths = {c.generations for c in configs}
        gens = lengths.pop() if len(lengths) == 1 else None
        return Group(configs, algs, init_keys, init, run_chunk,
                     _whole_run(init, run_chunk, gens), best)  # fmt: skip

    return _once(("group", configs, same), build)


def make_train(config: TrainConfig) -> Trainer:
    """Build the jitted, seed-vmapped trainer for ``config`` (a group of one)."""

    def programs():
        (alg,), init_one, chunk_one, best_one = _group_functions((config,), (0,))

        def chunk_single(state, n: int):
            states, metrics = chunk_one((state,), n)
            return states[0], metrics[0]

        return alg, *_jitted(lambda k: init_one(k)[0], chunk_single, lambda s: best_one((s,))[0])

    def build() -> Trainer:
        alg, init_keys, init, run_chunk, best = _once(
            ("train", program_key(config)), programs, _programs
        )
        return Trainer(config, alg, init_keys, init, run_chunk,
                       _whole_run(init, run_chunk, config.generations), best)  # fmt: skip

    return _once(("train", config), build)


def metrics_to_numpy(m: Metrics) -> dict[str, np.ndarray]:
    """Metrics pytree to a dict of NumPy arrays ``[S, n]``."""
    return {k: np.asarray(v) for k, v in m._asdict().items()}

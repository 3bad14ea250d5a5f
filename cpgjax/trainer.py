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

from cpgjax import evaluate, traced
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


def structure(config: TrainConfig) -> TrainConfig:
    """``config``'s :func:`essence` with every switch that can be traced (:mod:`cpgjax.traced`)
    at the paper's default: members of one structure differ only in values, not shapes,
    and train as one traced member (:func:`make_group`)."""
    e = essence(config)
    base = Protocol()
    return dataclasses.replace(
        e, protocol=dataclasses.replace(e.protocol, **{n: getattr(base, n) for n in traced.VALUES})
    )


def structures(configs) -> tuple[TrainConfig, ...]:
    """The structures of ``configs`` (:func:`structure`), each once: how many members a
    group's programs compile."""
    return tuple(dict.fromkeys(structure(c) for c in configs))


def build_algorithm(config: TrainConfig, flags: dict | None = None) -> Algorithm:
    """The configured strategy (:mod:`cpgjax.algorithms.registry`), built from the
    configuration's essence (:func:`essence`); the trainer evaluates.  ``flags``: switches
    read as flags (:mod:`cpgjax.traced`) instead of the protocol's values."""
    config = essence(config)
    flags = flags or {}
    ec = config.eval_config
    own_sets = config.protocol.cpg_assignment == "individual" and len(ec.cpg_sets) > 1
    p = config.protocol
    clamp = flags.get("initial_clamp", p.initial_clamp)
    build = registry.Build(
        init_theta=functools.partial(evaluate.init_theta, config=ec, clamp=clamp),
        project=functools.partial(evaluate.project, ec),
        n_sets=len(ec.cpg_sets) if own_sets else 0,
        dim=evaluate.dim(ec),
        protocol=p,
        signal_tail=functools.partial(evaluate.signal_tail, ec)
        if p.delay_line == "carried"
        else None,
        flags=flags,
    )
    return registry.get(config.strategy).make(config.settings, build)


EVALUATION_FLAGS = ("noise", "noise_start", "start_phase")
"""The traced switches the evaluation reads (:func:`cpgjax.evaluate.signals`); the others
(:data:`cpgjax.traced.VALUES`) are the algorithm's and the initial parameters'."""


class _Kind(NamedTuple):
    """Members of one :func:`structure`, trained as one: plain for one member; for several,
    vmapped over a member axis with each member's differing switches as flags."""

    members: tuple[int, ...]  # indices into the list of essences it was formed from
    config: TrainConfig  # the first member's essence
    alg: Algorithm  # built from it (what every member's algorithm has and lacks)
    flags: dict | None  # switch -> [m] bool, each member's flag; None: one member

    def call(self, fn, *args, shared=()):
        """``fn(algorithm, evaluation flags, *args)`` for every member: its arguments (and
        results) with a leading member axis when stacked, but those at indices ``shared``."""
        if self.flags is None:
            return fn(self.alg, {}, *args)
        axes = (0,) + tuple(None if i in shared else 0 for i in range(len(args)))

        def one(flags, *a):
            alg = build_algorithm(self.config, flags)
            return fn(alg, {k: v for k, v in flags.items() if k in EVALUATION_FLAGS}, *a)

        return jax.vmap(one, in_axes=axes, axis_size=len(self.members))(self.flags, *args)


def _kinds(essences) -> tuple[_Kind, ...]:
    """``essences`` grouped by :func:`structure` (in order of first use), each group's
    members' differing traced switches as flags."""
    groups: dict = {}
    for i, e in enumerate(essences):
        groups.setdefault(structure(e), []).append(i)
    kinds = []
    for members in groups.values():
        config, flags = essences[members[0]], None
        if len(members) > 1:
            values = {n: [getattr(essences[i].protocol, n) for i in members] for n in traced.VALUES}
            flags = {
                n: jnp.asarray([traced.flag(n, v) for v in vs])
                for n, vs in values.items()
                if len(set(vs)) > 1
            }
        kinds.append(_Kind(tuple(members), config, build_algorithm(config), flags))
    return tuple(kinds)


def _flat(kind: _Kind, tree):
    """A kind's batch with its member axis merged into the next (the plain kind's as it is)."""
    if kind.flags is None:
        return tree
    return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)


def _unstack(kind: _Kind, tree, axis: int = 0) -> list:
    """Each member's part of a kind's result (the tree itself for a plain kind)."""
    if kind.flags is None:
        return [tree]
    take = lambda i: jax.tree_util.tree_map(lambda x: jnp.take(x, i, axis=axis), tree)  # noqa: E731
    return [take(i) for i in range(len(kind.members))]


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
    Members of one :func:`structure` are traced as one member, vmapped over a member axis
    (:class:`_Kind`): XLA compiles each structure's code once.
    """
    essences = [essence(c) for c in configs]
    unique = tuple(dict.fromkeys(essences))
    kind = [unique.index(e) for e in essences]  # each member's essence
    algs = tuple(build_algorithm(c) for c in unique)
    trained = sorted(set(same))  # the members a chunk trains
    own = [trained.index(j) for j in same]  # each member's trained one

    def evaluate_together(kinds, asks):
        """Returns of the asks of these kinds, all in one physics call, and the asks told
        what their evaluation leaves (:func:`evaluate.asked`)."""
        told = [k.call(lambda a, fl, q, k=k: evaluate.asked(k.config.eval_config, q, fl), q)
                for k, q in zip(kinds, asks, strict=True)]  # fmt: skip
        eps = [_flat(k, e) for k, (e, _) in zip(kinds, told, strict=True)]
        batch = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *eps)
        ret = evaluate.simulate(kinds[0].config.eval_config, batch).ret
        rets = jnp.split(ret, np.cumsum([e.set_index.shape[0] for e in eps])[:-1])
        rets = [r if k.flags is None else r.reshape(len(k.members), -1)
                for k, r in zip(kinds, rets, strict=True)]  # fmt: skip
        return rets, [q for _, q in told]

    def told(kinds, states, keys, asking, telling, shared=()):
        """``telling`` of the kinds whose algorithm has ``asking`` (with ``keys``, one per
        kind; ``shared=(1,)``: the same key for every member), their asks evaluated in one
        physics call; the others' states as they were."""
        which = [i for i, k in enumerate(kinds) if getattr(k.alg, asking) is not None]
        if not which:
            return states
        asks = [kinds[i].call(lambda a, fl, s, kk: getattr(a, asking)(s, kk), states[i],
                              keys[i], shared=shared) for i in which]  # fmt: skip
        rets, asks = evaluate_together([kinds[i] for i in which], asks)
        states = list(states)
        for i, q, f in zip(which, asks, rets, strict=True):
            states[i] = kinds[i].call(lambda a, fl, s, q, f: getattr(a, telling)(s, q, f),
                                      states[i], q, f)  # fmt: skip
        return states

    init_kinds = _kinds(unique)

    def init_one(raw_key: jax.Array):
        key = jax.random.fold_in(jax.random.wrap_key_data(raw_key), 0)
        states = [k.call(lambda a, fl, kk: a.init(kk), key, shared=(0,)) for k in init_kinds]
        keys = [key] * len(init_kinds)
        states = told(init_kinds, states, keys, "init_ask", "init_tell", shared=(1,))
        per = [None] * len(unique)
        for k, s in zip(init_kinds, states, strict=True):
            for i, part in zip(k.members, _unstack(k, s), strict=True):
                per[i] = part
        return tuple(TrainState(per[k], raw_key, jnp.int32(0)) for k in kind)

    step_kinds = _kinds([essences[j] for j in trained])

    def step_all(states, _):
        keys = [k.call(lambda a, fl, t: _generation_key(t), t)
                for k, t in zip(step_kinds, states, strict=True)]  # fmt: skip
        alg_states = told(step_kinds, [s.alg for s in states], keys, "pre_ask", "pre_tell")
        asks = [k.call(lambda a, fl, s, kk: a.ask(s, kk), s, kk)
                for k, s, kk in zip(step_kinds, alg_states, keys, strict=True)]  # fmt: skip
        rets, asks = evaluate_together(step_kinds, asks)
        out = [k.call(lambda a, fl, s, q, f: a.tell(s, q, f), s, q, f)
               for k, s, q, f in zip(step_kinds, alg_states, asks, rets, strict=True)]  # fmt: skip
        new = tuple(
            TrainState(o[0], s.key, s.generation + 1) for o, s in zip(out, states, strict=True)
        )
        return new, tuple(o[1] for o in out)

    def chunk_one(states, n: int):
        mine = [states[j] for j in trained]
        stacked = tuple(
            mine[k.members[0]] if k.flags is None else _stack([mine[i] for i in k.members])
            for k in step_kinds
        )
        stacked, metrics = jax.lax.scan(step_all, stacked, None, length=n)
        done, ms = [None] * len(trained), [None] * len(trained)
        for k, s, m in zip(step_kinds, stacked, metrics, strict=True):
            for i, part, mm in zip(k.members, _unstack(k, s), _unstack(k, m, axis=1),
                                   strict=True):  # fmt: skip
                done[i], ms[i] = part, mm
        return tuple(done[k] for k in own), tuple(ms[k] for k in own)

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

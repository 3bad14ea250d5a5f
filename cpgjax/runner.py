"""The chunked, resumable training loop: where purity ends.

This is NOT a pure function.  The jitted trainer (:mod:`cpgjax.trainer`) runs ``chunk``
generations of every seed per call; between calls this loop does what cannot be pure:
it reports to progress callbacks (:class:`Event`; the console bar, metrics.csv and
TensorBoard are callbacks in :mod:`cpgjax.progress`), writes checkpoints
(:mod:`cpgjax.checkpoints`) every ``checkpoint_every`` chunks and at the end, and stops
cleanly, with a checkpoint, on Ctrl-C or SIGTERM (:mod:`cpgjax.interrupts`), when
``should_stop()`` says so (a time budget) or at ``stop_after`` (tests).  Because
randomness depends only on ``(seed, generation)``, resuming from any checkpoint ends with
exactly the results of an uninterrupted run.

Members of different lengths train together while they overlap: each chunk runs the
members that are not finished yet, in one physics call per generation.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cpgjax import checkpoints, distributed, interrupts, physics
from cpgjax import trainer as trainer_lib
from cpgjax.algorithms import registry
from cpgjax.checkpoints import NoCheckpoint, RunError
from cpgjax.config import Execution, TrainConfig, fingerprint_of

log = logging.getLogger(__name__)

__all__ = ["Event", "Interrupted", "NoCheckpoint", "RunError", "RunResult", "run", "run_group"]


class Interrupted(Exception):
    """The run stopped early (Ctrl-C, SIGTERM, a budget); a checkpoint was written."""

    def __init__(self, message: str, signal: str | None = None):
        super().__init__(message)
        self.signal = signal


@dataclasses.dataclass
class RunResult:
    """A finished run of one member over several seeds."""

    config: TrainConfig
    seeds: list[int]
    best: np.ndarray  # [S, G] best fitness per generation
    mean: np.ndarray  # [S, G] mean fitness per generation
    wall: np.ndarray  # [G] wall seconds since the start, at the end of each generation
    env_steps: np.ndarray  # [G] cumulative episodes * steps per seed
    best_params: np.ndarray  # [S, D] final best parameters
    state: Any


@dataclasses.dataclass(frozen=True)
class Event:
    """What the loop tells its progress callbacks (``kind``: start, chunk, checkpoint, end)."""

    kind: str
    done: int  # generations done (of the longest member)
    total: int  # generations of the longest member
    members: tuple[TrainConfig, ...]
    seeds: list[int]
    best: np.ndarray  # [M, S, done]; NaN past a member's own end
    mean: np.ndarray  # [M, S, done]
    wall: np.ndarray  # [done] seconds since the start
    rate: float = 0.0  # env steps per second of the last chunk
    env_steps: np.ndarray | None = None  # [M, done] cumulative env steps per seed

    def member_done(self, i: int) -> int:
        return min(self.done, self.members[i].generations)


ProgressFn = Callable[[Event], None]


def env_steps(config: TrainConfig, algorithm, generations: int) -> np.ndarray:
    """Cumulative env steps per seed after each of ``generations`` generations."""
    first = registry.get(config.strategy).init_evaluations(config.settings, config.protocol)
    per = algorithm.evaluations_per_step
    return (first + per * np.arange(1, generations + 1)) * config.steps


def run(config: TrainConfig, seeds, checkpoint_dir: Path, **kw) -> RunResult:
    """Train one member for every seed (see :func:`run_group`)."""
    return run_group([config], seeds, checkpoint_dir, **kw)[0]


def run_group(
    configs,
    seeds,
    checkpoint_dir: Path,
    *,
    execution: Execution = Execution(),
    resume: bool = False,
    progress_fn: ProgressFn | None = None,
    should_stop: Callable[[], str | None] | None = None,
    stop_after: int | None = None,
    on_ready: Callable[[], None] | None = None,
    legacy_fingerprint: dict | None = None,
) -> list[RunResult]:
    """Train several members together (:func:`cpgjax.trainer.make_group`), resumably.

    One checkpoint folder holds the whole group.  The seeds are split over this run's
    processes (:mod:`cpgjax.distributed`) and each process's block over
    ``execution.devices`` local devices (default: all; one for host-callback backends).
    ``resume`` continues from the newest valid checkpoint (from generation 0 when none
    was written yet).  ``on_ready()`` is called once the checkpoint is verified, before any
    work (the CLI writes its config there: a refused resume changes nothing on disk).
    Returns one :class:`RunResult` per member, in order.
    """
    seeds = [int(s) for s in seeds]
    configs = tuple(configs)
    trainer_lib.check_group(configs, same_generations=False)
    block = distributed.local_block(len(seeds))
    local = np.asarray(seeds[block])
    devices = execution.devices
    if physics.ENGINES[configs[0].backend].host_callback:
        if devices not in (None, 1):
            raise RunError(
                f"devices={devices} shards seeds over devices, which the {configs[0].backend} "
                "backend does not use: it simulates each generation in one host call (every "
                "core, or one GPU); allowed: devices=1"
            )
        devices = 1
    devs = distributed.devices_for(len(local), devices)
    lengths = np.array([c.generations for c in configs])
    total = int(lengths.max())
    fp = fingerprint_of(configs, seeds)
    groups: dict[tuple[int, ...], trainer_lib.Group] = {}

    def group(active: tuple[int, ...]) -> trainer_lib.Group:
        if active not in groups:
            groups[active] = trainer_lib.make_group([configs[i] for i in active])
        return groups[active]

    everyone = tuple(range(len(configs)))
    full = group(everyone)
    m, s = len(configs), len(seeds)
    best = np.zeros((m, s, 0), np.float32)
    mean = np.zeros((m, s, 0), np.float32)
    wall = np.zeros((0,), np.float64)
    state = None
    if resume:
        abstract = jax.eval_shape(full.init_keys, trainer_lib.seed_keys(seeds))
        try:
            state, hist, _ = checkpoints.load(checkpoint_dir, abstract, fp, legacy_fingerprint)
        except NoCheckpoint as e:
            if distributed.is_main():
                print(f"cpgjax: {e}; starting from generation 0", flush=True)
        else:
            state = jax.tree_util.tree_map(lambda x: x[block], state)
            best, mean, wall = hist["best"], hist["mean"], hist["wall"]
            if best.shape[-1] > total:
                raise RunError(
                    f"checkpoint in {checkpoint_dir} is at generation {best.shape[-1]}, past "
                    f"the requested {total}; allowed: --generations >= {best.shape[-1]}"
                )
    if on_ready is not None:
        on_ready()
    if state is None:
        state = full.init(local)
    state = list(distributed.shard_seeds(state, devs))
    done = best.shape[-1]
    offset = float(wall[-1]) if len(wall) else 0.0
    steps = [env_steps(c, a, total) for c, a in zip(configs, full.algorithms, strict=True)]

    def event(kind: str, rate: float = 0.0) -> Event:
        return Event(
            kind, done, total, configs, seeds, best, mean, wall, rate,
            np.stack([x[:done] for x in steps]),
        )  # fmt: skip

    def report(kind: str, rate: float = 0.0) -> None:
        if progress_fn is not None and distributed.is_main():
            progress_fn(event(kind, rate))

    def checkpoint() -> None:
        meta = {"generation": int(done), "fingerprint": fp}
        everything = distributed.gather(tuple(state))
        if distributed.is_main():
            checkpoints.save(
                checkpoint_dir, everything, {"best": best, "mean": mean, "wall": wall}, meta
            )
        distributed.barrier(f"checkpoint-{done}")
        report("checkpoint")

    report("start")
    t0 = time.perf_counter()
    chunks = 0
    warned: set = set()
    with interrupts.handled():
        while done < total:
            active = tuple(i for i in everyone if lengths[i] > done)
            n = min(execution.chunk, int(lengths[list(active)].min()) - done)
            if stop_after is not None:
                n = min(n, max(stop_after - done, 1))
            t_start = time.perf_counter()
            new, ms = group(active).run_chunk(tuple(state[i] for i in active), n)
            for i, st in zip(active, new, strict=True):
                state[i] = st
            ms = [distributed.gather(trainer_lib.metrics_to_numpy(x)) for x in ms]
            t_end = time.perf_counter()
            chunk_best = np.full((m, s, n), np.nan, np.float32)
            chunk_mean = np.full((m, s, n), np.nan, np.float32)
            for i, x in zip(active, ms, strict=True):
                chunk_best[i], chunk_mean[i] = x["best"], x["mean"]
            best = np.concatenate([best, chunk_best], axis=-1)
            mean = np.concatenate([mean, chunk_mean], axis=-1)
            wall = np.concatenate([wall, np.linspace(t_start, t_end, n + 1)[1:] - t0 + offset])
            done += n
            chunks += 1
            _warn_dead(
                configs, active, ms, [seeds[block][j] for j in range(len(local))], done, n, warned
            )
            episodes = sum(full.algorithms[i].evaluations_per_step for i in active)
            rate = n * episodes * configs[0].steps * s / max(t_end - t_start, 1e-9)
            report("chunk", rate)
            stop = interrupts.requested() or (should_stop() if should_stop else None)
            if stop_after is not None and done >= stop_after and done < total:
                stop = stop or "stop_after"
            if done >= total or chunks % execution.checkpoint_every == 0 or stop:
                checkpoint()
            if stop and done < total:
                raise Interrupted(
                    f"stopped at generation {done} of {total} ({_why(stop)}); checkpoint saved",
                    stop if stop in interrupts.SIGNALS else None,
                )
    best_params = distributed.gather(full.best(tuple(state)))
    report("end")
    results = []
    for i, c in enumerate(configs):
        g = c.generations
        results.append(
            RunResult(
                c,
                seeds,
                best[i, :, :g],
                mean[i, :, :g],
                wall[:g],
                steps[i][:g],
                best_params[i],
                state[i],
            )
        )
    return results


def _why(stop: str) -> str:
    return {"SIGINT": "Ctrl-C", "SIGTERM": "SIGTERM", "stop_after": "as asked"}.get(stop, stop)


def _warn_dead(configs, active, ms, local_seeds, done, n, warned) -> None:
    for i, x in zip(active, ms, strict=True):
        dead = np.flatnonzero(np.all(np.isnan(x["best"]), axis=-1))
        if len(dead) and i not in warned:
            warned.add(i)
            log.warning(
                "%s: every episode of seed(s) %s returned NaN in generations %d-%d "
                "(diverged physics or non-finite parameters); those seeds cannot recover",
                configs[i].label,
                [local_seeds[j] for j in dead],
                done - n + 1,
                done,
            )

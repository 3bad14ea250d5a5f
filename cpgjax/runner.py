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

Several run folders can train as one program (:func:`run_parts`, what a study does):
each :class:`Part` keeps its own checkpoints and may stand at its own generation and
have its own length, and every chunk simulates all unfinished parts' episodes together,
one physics call per generation.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cpgjax import checkpoints, distributed, evaluate, interrupts, physics
from cpgjax import trainer as trainer_lib
from cpgjax import versions as versions_lib
from cpgjax.algorithms import registry
from cpgjax.checkpoints import NoCheckpoint, RunError
from cpgjax.config import Execution, TrainConfig, fingerprint_of
from cpgjax.interrupts import Interrupted

log = logging.getLogger(__name__)

__all__ = ["Event", "Interrupted", "NoCheckpoint", "Part", "RunError", "RunResult", "run",
           "run_group", "run_parts"]  # fmt: skip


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
    versions: tuple = ()  # the version records that made it (:mod:`cpgjax.versions`)


@dataclasses.dataclass(frozen=True)
class Part:
    """One run folder's share of a program: its members and where its checkpoints live."""

    checkpoint_dir: Path
    members: tuple[TrainConfig, ...]
    legacy_fingerprint: dict | None = None
    meta: dict = dataclasses.field(default_factory=dict)  # written with every checkpoint
    continued_from: dict | None = None  # its run's (config.RunConfig.continued_from)

    @property
    def generations(self) -> int:
        return self.members[0].generations


@dataclasses.dataclass(frozen=True)
class Event:
    """What the loop tells its progress callbacks.

    ``kind``: ``start``, ``chunk`` (after every chunk, all parts), ``checkpoint`` and
    ``finished`` (one part: ``part`` is its index, the arrays are its members'), ``end``.
    """

    kind: str
    done: int  # generations done: of the part, or summed over the parts
    total: int  # generations asked for: of the part, or summed over the parts
    members: tuple[TrainConfig, ...]
    seeds: list[int]
    best: np.ndarray  # [M, S, G] so far (a chunk event: the last generation's only)
    mean: np.ndarray  # [M, S, G]
    wall: np.ndarray  # [G] seconds since the part started
    rate: float = 0.0  # env steps per second of the last chunk
    env_steps: np.ndarray | None = None  # [M, G] cumulative env steps per seed
    part: int | None = None
    worlds: int = 0  # episodes a generation simulates, all seeds (0: not told)

    def member_done(self, i: int) -> int:
        return min(self.best.shape[-1], self.members[i].generations)


ProgressFn = Callable[[Event], None]


def env_steps(config: TrainConfig, algorithm, generations: int) -> np.ndarray:
    """Cumulative env steps per seed after each of ``generations`` generations."""
    first = registry.get(config.strategy).init_evaluations(config.settings, config.protocol)
    per = algorithm.evaluations_per_step
    return (first + per * np.arange(1, generations + 1)) * config.steps


def run(config: TrainConfig, seeds, checkpoint_dir: Path, **kw) -> RunResult:
    """Train one member for every seed (see :func:`run_group`)."""
    return run_group([config], seeds, checkpoint_dir, **kw)[0]


def run_group(configs, seeds, checkpoint_dir: Path, *, legacy_fingerprint=None, meta=None,
              continued_from=None, **kw):  # fmt: skip
    """Train several members together, one checkpoint folder for all (see :func:`run_parts`;
    ``meta``: more to write with every checkpoint).  One :class:`RunResult` per member."""
    part = Part(checkpoint_dir, tuple(configs), legacy_fingerprint, dict(meta or {}),
                continued_from)  # fmt: skip
    return run_parts([part], seeds, **kw)[0]


class _Track:
    """The loop's record of one part: its state, history and where it stands."""

    def __init__(self, part: Part, index: int, first: int):
        self.part, self.index, self.first = part, index, first  # members first..first+M-1
        m = len(part.members)
        self.state = None
        self.best = np.zeros((m, 0, 0), np.float32)
        self.mean = np.zeros((m, 0, 0), np.float32)
        self.wall = np.zeros((0,), np.float64)
        self.chunks = 0
        self.t0 = 0.0
        self.versions: list[dict] = []  # records that made it, each with from_generation

    @property
    def done(self) -> int:
        return self.best.shape[-1]

    @property
    def unfinished(self) -> bool:
        return self.done < self.part.generations


def run_parts(
    parts: list[Part],
    seeds,
    *,
    execution: Execution = Execution(),
    resume: bool = False,
    progress_fn: ProgressFn | None = None,
    should_stop: Callable[[], str | None] | None = None,
    stop_after: int | None = None,
    on_ready: Callable[[], None] | None = None,
    on_finished: Callable[[int, list[RunResult]], None] | None = None,
) -> list[list[RunResult]]:
    """Train every part's members together, each part resumable on its own.

    All members share episode length, backend and body, and the seeds.  The seeds are
    split over this run's processes (:mod:`cpgjax.distributed`) and each process's block
    over ``execution.devices`` local devices (default: all; one for host-callback
    backends).  ``resume`` continues each part from its newest valid checkpoint (from
    generation 0 where none was written yet).  ``on_ready()`` is called once every
    checkpoint is verified, before any work (the CLI writes its config there: a refused
    resume changes nothing on disk); ``on_finished(index, results)`` as soon as a part is
    done.  ``should_stop()`` returns a reason to stop (a time budget) or None;
    ``stop_after`` (generations) stops every part there (tests).  Returns one list of
    :class:`RunResult` per part.
    """
    program = _Program(parts, [int(s) for s in seeds], execution, progress_fn, on_finished)
    program.start(resume, on_ready, stop_after)
    with interrupts.handled():
        while program.unfinished:
            n = program.chunk(stop_after)
            stop = interrupts.requested() or (should_stop() if should_stop else None)
            if stop_after is not None and any(
                t.done >= stop_after and t.unfinished for t in program.tracks
            ):
                stop = stop or "stop_after"
            program.after_chunk(n, bool(stop))
            if stop and program.unfinished:
                where = ", ".join(f"{t.done} of {t.part.generations}" for t in program.unfinished)
                raise Interrupted(
                    f"interrupted at generation {where} ({_why(stop)}); checkpoint saved",
                    stop if stop in interrupts.SIGNALS else None,
                )
    program.report("end")
    if program.ahead is not None:
        program.ahead.join()  # no compile left running when the process ends
    return program.results


class _Program:
    """The parts of one :func:`run_parts` call: their groups, states, histories, events."""

    def __init__(self, parts, seeds, execution, progress_fn, on_finished):
        self.seeds, self.execution = seeds, execution
        self.ahead = None  # the thread compiling the final evaluation (evaluate.compile_assess)
        self.first_chunk = None  # the thread compiling the first chunk beside the init's
        self.progress_fn, self.on_finished = progress_fn, on_finished
        self.members = tuple(m for p in parts for m in p.members)
        trainer_lib.check_group(self.members, same_generations=False)
        self.tracks, first = [], 0
        for i, p in enumerate(parts):
            trainer_lib.check_group(p.members)
            self.tracks.append(_Track(p, i, first))
            first += len(p.members)
        self.block = distributed.local_block(len(seeds))
        self.local = np.asarray(seeds[self.block])
        devices = execution.devices
        if physics.ENGINES[self.members[0].backend].host_callback:
            if devices not in (None, 1):
                raise RunError(
                    f"devices={devices} shards seeds over devices, which the "
                    f"{self.members[0].backend} backend does not use: it simulates each "
                    "generation in one host call (every core, or one GPU); allowed: devices=1"
                )
            devices = 1
        self.devices = distributed.devices_for(len(self.local), devices)
        self.groups: dict[tuple, trainer_lib.Group] = {}
        self.same = tuple(range(len(self.members)))  # shared states: set by start()
        self.algorithms = self.group(tuple(range(len(self.members)))).algorithms
        self.total = sum(t.part.generations for t in self.tracks)
        self.results: list[list[RunResult] | None] = [None] * len(parts)
        self.warned: set = set()

    def group(self, active: tuple[int, ...]) -> trainer_lib.Group:
        """The compiled group of these members (built once), each state that
        :meth:`sharing` found equal to another's trained once."""
        same = self.same_among(active)
        if (active, same) not in self.groups:
            members = [self.members[i] for i in active]
            self.groups[active, same] = trainer_lib.make_group(members, same)
        return self.groups[active, same]

    def same_among(self, active: tuple[int, ...]) -> tuple[int, ...]:
        """:attr:`same` for the members ``active`` (positions among them)."""
        first: dict[int, int] = {}
        return tuple(first.setdefault(self.same[i], p) for p, i in enumerate(active))

    def sharing(self) -> tuple[int, ...]:
        """Each member's first earlier member of the same essence at the same generation
        whose state is equal to its own (a fresh one: one started with it), else itself:
        those compute the same numbers, and a chunk trains them once
        (:func:`cpgjax.trainer.make_group`'s ``same``)."""
        if jax.process_count() > 1:
            return tuple(range(len(self.members)))
        essences = [trainer_lib.essence(m) for m in self.members]
        owner = [(t, j) for t in self.tracks for j in range(len(t.part.members))]
        same: list[int] = []
        for i, (t, j) in enumerate(owner):
            same.append(i)
            for k in range(i):
                u, q = owner[k]
                if (
                    same[k] == k
                    and essences[k] == essences[i]
                    and u.done == t.done
                    and (_equal_states(u.state, q, t.state, j))
                ):
                    same[i] = k
                    break
        return tuple(same)

    @property
    def unfinished(self) -> list[_Track]:
        return [t for t in self.tracks if t.unfinished]

    def start(self, resume: bool, on_ready, stop_after: int | None = None) -> None:
        """Resume every part that can be, then start the others together (one physics call
        for all their first populations)."""
        s = len(self.seeds)
        untested = versions_lib.outside_tested()
        if untested and distributed.is_main():
            log.warning("outside the tested set (%s): %s", versions_lib.CONSTRAINTS.name,
                        ", ".join(untested))  # fmt: skip
        for t in self.tracks:
            t.best = np.zeros((len(t.part.members), s, 0), np.float32)
            t.mean = np.zeros_like(t.best)
            if resume:
                t.state = _resume(t, self.group(_indices(t)), self.seeds, self.block)
            if t.state is None:
                t.versions = versions_lib.history_after_resume([], 0, "")
        if on_ready is not None:
            on_ready()
        if jax.process_count() == 1:  # the final evaluation compiles beside the training's
            self.ahead = evaluate.compile_assess_beside(
                [m.eval_config for m in self.members], s, self.execution.eval_episodes
            )
        self.same = self.sharing()
        self.report("start")  # before the first compile: the bar says it compiles
        fresh = [t for t in self.tracks if t.state is None]
        if fresh:
            starting = self.group(tuple(i for t in fresh for i in _indices(t)))
            if jax.process_count() == 1 and len(self.devices) == 1:
                self.first_chunk = self.compile_first_chunk(starting, stop_after)
            states = starting.init(self.local)
            k = 0
            for t in fresh:
                t.state, k = states[k : k + len(t.part.members)], k + len(t.part.members)
        now = time.perf_counter()
        for t in self.tracks:
            t.state = list(distributed.shard_seeds(tuple(t.state), self.devices))
            t.t0 = now - (float(t.wall[-1]) if len(t.wall) else 0.0)
        for t in self.tracks:
            if not t.unfinished:
                self.finish(t)

    def length(self, active: list[_Track], stop_after: int | None) -> int:
        """Generations of the next chunk of the parts ``active``."""
        n = min([self.execution.chunk] + [t.part.generations - t.done for t in active])
        if stop_after is not None:
            n = min(n, max(stop_after - min(t.done for t in active), 1))
        return n

    def compile_first_chunk(self, starting: trainer_lib.Group, stop_after) -> threading.Thread:
        """Compile the first chunk's program in a thread while the initial populations'
        program compiles and runs (a second core): the states it takes are known in shape
        before they exist.  :meth:`chunk` waits for it (a failure is left to the call)."""
        active = self.unfinished
        fresh = iter(jax.eval_shape(starting.init_keys, trainer_lib.seed_keys(self.local)))
        shapes = []
        for t in active:
            for j in range(len(t.part.members)):
                shapes.append(next(fresh) if t.state is None else jax.tree_util.tree_map(
                    lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), t.state[j]))  # fmt: skip
        program = self.group(tuple(i for t in active for i in _indices(t)))
        n = self.length(active, stop_after)

        def work():
            try:
                program.run_chunk.lower(tuple(shapes), n).compile()
            except Exception as e:  # noqa: BLE001 - the first chunk raises it where it matters
                log.debug("first chunk not compiled ahead: %s", e)

        thread = threading.Thread(target=work, name="cpgjax-compile-chunk", daemon=True)
        thread.start()
        return thread

    def chunk(self, stop_after: int | None) -> int:
        """Advance every unfinished part by one chunk, in one compiled call; its length."""
        if self.first_chunk is not None:  # compiled beside the init: not compiled twice
            self.first_chunk.join()
            self.first_chunk = None
        active = self.unfinished
        n = self.length(active, stop_after)
        idx = tuple(i for t in active for i in _indices(t))
        t_start = time.perf_counter()
        new, ms = self.group(idx).run_chunk(tuple(st for t in active for st in t.state), n)
        ms = [distributed.gather(trainer_lib.metrics_to_numpy(x)) for x in ms]
        t_end = time.perf_counter()
        k = 0
        for t in active:
            mine, k = slice(k, k + len(t.part.members)), k + len(t.part.members)
            t.state = list(new[mine])
            t.best = np.concatenate([t.best, np.stack([x["best"] for x in ms[mine]])], -1)
            t.mean = np.concatenate([t.mean, np.stack([x["mean"] for x in ms[mine]])], -1)
            t.wall = np.concatenate([t.wall, np.linspace(t_start, t_end, n + 1)[1:] - t.t0])
            t.chunks += 1
            _warn_dead(t, ms[mine], list(self.local), n, self.warned)
        episodes = self.width(idx)
        steps = n * episodes * self.members[0].steps * len(self.seeds)
        self.report("chunk", rate=steps / max(t_end - t_start, 1e-9))
        self._active = active
        return n

    def width(self, idx: tuple[int, ...]) -> int:
        """Episodes a generation of the members ``idx`` simulates per seed (shared once)."""
        same = self.same_among(idx)
        return sum(self.algorithms[i].evaluations_per_step
                   for p, i in enumerate(idx) if same[p] == p)  # fmt: skip

    def after_chunk(self, n: int, stopping: bool) -> None:
        """Checkpoint the parts that are due (or all, when stopping); finish the finished."""
        for t in self._active:
            if not t.unfinished or t.chunks % self.execution.checkpoint_every == 0 or stopping:
                self.checkpoint(t)
            if not t.unfinished:
                self.finish(t)

    def report(self, kind: str, t: _Track | None = None, rate: float = 0.0) -> None:
        """Tell the progress callback (process 0 only)."""
        if self.progress_fn is None or not distributed.is_main():
            return
        if t is None:  # every member's best of its last generation so far
            done = sum(x.done for x in self.tracks)
            last = np.concatenate(
                [x.best[:, :, -1:] if x.done else np.full((*x.best.shape[:2], 1), np.nan)
                 for x in self.tracks]
            )  # fmt: skip
            active = tuple(i for x in self.unfinished for i in _indices(x))
            width = self.width(active) * len(self.seeds)
            event = Event(kind, done, self.total, self.members, self.seeds, last, last,
                          np.zeros(1), rate, worlds=width)  # fmt: skip
        else:
            steps = np.stack([self.env_steps(t, j) for j in range(len(t.part.members))])
            event = Event(kind, t.done, t.part.generations, t.part.members, self.seeds, t.best,
                          t.mean, t.wall, rate, steps, t.index)  # fmt: skip
        self.progress_fn(event)

    def env_steps(self, t: _Track, j: int) -> np.ndarray:
        return env_steps(t.part.members[j], self.algorithms[t.first + j], t.done)

    def checkpoint(self, t: _Track) -> None:
        """Write the part's checkpoint (process 0), with its fingerprint and its meta."""
        fp = fingerprint_of(t.part.members, self.seeds)
        meta = {**t.part.meta, "generation": int(t.done), "fingerprint": fp,
                "versions": t.versions}  # fmt: skip
        everything = distributed.gather(tuple(t.state))
        if distributed.is_main():
            hist = {"best": t.best, "mean": t.mean, "wall": t.wall}
            checkpoints.save(t.part.checkpoint_dir, everything, hist, meta)
        distributed.barrier(f"checkpoint-{t.index}-{t.done}")
        self.report("checkpoint", t)

    def finish(self, t: _Track) -> None:
        """The part's results; tell ``on_finished``."""
        best_params = distributed.gather(self.group(_indices(t)).best(tuple(t.state)))
        out = [
            RunResult(m, self.seeds, t.best[j], t.mean[j], t.wall, self.env_steps(t, j),
                      best_params[j], t.state[j], tuple(t.versions))
            for j, m in enumerate(t.part.members)
        ]  # fmt: skip
        self.results[t.index] = out
        self.report("finished", t)
        if self.ahead is not None and self.on_finished is not None:
            self.ahead.join()  # the final evaluation's programs, compiled once
        if self.on_finished is not None and distributed.is_main():
            self.on_finished(t.index, out)


def _indices(t: _Track) -> tuple[int, ...]:
    return tuple(range(t.first, t.first + len(t.part.members)))


def _resume(t: _Track, own: trainer_lib.Group, seeds, block):
    """The part's state from its newest valid checkpoint (None where none exists)."""
    abstract = jax.eval_shape(own.init_keys, trainer_lib.seed_keys(seeds))
    fp = fingerprint_of(t.part.members, seeds)
    directory = t.part.checkpoint_dir
    try:
        state, hist, meta = checkpoints.load(
            directory, abstract, fp, t.part.legacy_fingerprint, t.part.continued_from
        )
    except NoCheckpoint as e:
        if distributed.is_main():
            print(f"cpgjax: {e}; starting from generation 0", flush=True)
        return None
    t.best, t.mean, t.wall = hist["best"], hist["mean"], hist["wall"]
    echo = print if distributed.is_main() else (lambda *a, **k: None)
    recorded = [v for v in meta.get("versions") or [] if isinstance(v, dict)]
    t.versions = versions_lib.history_after_resume(recorded, t.done, str(directory.parent), echo)
    if t.done > t.part.generations:
        raise RunError(
            f"checkpoint in {directory} is at generation {t.done}, past the requested "
            f"{t.part.generations}; allowed: --generations >= {t.done}"
        )
    return jax.tree_util.tree_map(lambda x: x[block], state)


def _equal_states(a, i: int, b, j: int) -> bool:
    """Whether member ``i`` of the states ``a`` equals member ``j`` of ``b`` bit for bit
    (None: a part not started yet, equal to another such)."""
    if a is None or b is None:
        return a is None and b is None
    x, y = jax.tree_util.tree_leaves(a[i]), jax.tree_util.tree_leaves(b[j])
    return len(x) == len(y) and all(
        np.asarray(p).dtype == np.asarray(q).dtype and np.array_equal(np.asarray(p), np.asarray(q))
        for p, q in zip(x, y, strict=True)
    )


def _why(stop: str) -> str:
    return {"SIGINT": "Ctrl-C", "SIGTERM": "SIGTERM", "stop_after": "as asked"}.get(stop, stop)


def _warn_dead(t: _Track, ms, local_seeds, n: int, warned: set) -> None:
    for j, x in enumerate(ms):
        dead = np.flatnonzero(np.all(np.isnan(x["best"]), axis=-1))
        key = (t.index, j)
        if len(dead) and key not in warned:
            warned.add(key)
            log.warning(
                "%s: every episode of seed(s) %s returned NaN in generations %d-%d "
                "(diverged physics or non-finite parameters); those seeds cannot recover",
                t.part.members[j].label,
                [int(local_seeds[i]) for i in dead],
                t.done - n + 1,
                t.done,
            )

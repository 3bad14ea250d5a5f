"""The chunked, resumable training loop: where purity ends.

The jitted trainer runs ``chunk`` generations for every seed per call; between calls
this loop does what cannot be pure: the progress bar, Ctrl-C handling, and orbax
checkpoints (every ``checkpoint_every`` chunks, at the end, and on Ctrl-C).  A
checkpoint holds the trainer state, the metrics so far and a fingerprint of the config;
because randomness depends only on ``(seed, generation)``, resuming from any checkpoint
ends with exactly the results of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cpgjax import distributed
from cpgjax import trainer as trainer_lib
from cpgjax.algorithms import registry

log = logging.getLogger(__name__)


CALLBACK_BACKENDS = ("mujoco", "warp")
"""Backends whose physics is one host call per batch: their runs use one device."""


class RunError(Exception):
    """A run cannot start or continue (bad checkpoint, config mismatch, ...)."""


class Interrupted(Exception):
    """Ctrl-C: a checkpoint was written; ``--resume`` continues."""


@dataclasses.dataclass
class RunResult:
    """A finished (or resumed-and-finished) run of one algorithm over several seeds."""

    config: trainer_lib.TrainConfig
    seeds: list[int]
    best: np.ndarray  # [S, G] best fitness per generation
    mean: np.ndarray  # [S, G] mean fitness per generation
    wall: np.ndarray  # [G] wall seconds since the start, at the end of each generation
    env_steps: np.ndarray  # [G] cumulative episodes * steps per seed
    best_params: np.ndarray  # [S, D] final best parameters
    state: Any


def fingerprint(config: trainer_lib.TrainConfig, seeds) -> dict:
    """What must match for a checkpoint to be resumed (generations may grow)."""
    d = dataclasses.asdict(config)
    d.pop("generations")
    d["steps"] = config.eval_config.steps
    d["backend"] = trainer_lib.evaluate.physics.resolve_backend(config.backend)
    d.pop("morphology")  # by its resolved name; Half Cheetah's runs predate the field
    body = config.eval_config.morph.name
    if body != "half_cheetah":
        d["morphology"] = body
    engine = d.pop("engine")
    if d["backend"] == "mjx":  # solver settings change the numbers; warp's launch mode does not
        d["mjx"] = engine["mjx"]
    d["seeds"] = [int(s) for s in seeds]
    return json.loads(json.dumps(d))


class _CtrlC:
    """While active, the first Ctrl-C sets a flag; a second one interrupts at once."""

    def __init__(self):
        self.hit = False

    def __enter__(self):
        try:
            self._old = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread
            self._old = None
        return self

    def _handle(self, signum, frame):
        if self.hit:
            raise KeyboardInterrupt
        self.hit = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _manager(directory: Path):
    import orbax.checkpoint as ocp

    kw = {}
    if jax.process_count() > 1:  # only process 0 saves; each process restores on its own
        me = jax.process_index()
        kw["multiprocessing_options"] = ocp.options.MultiprocessingOptions(
            primary_host=me, active_processes={me}
        )
    opts = ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False, **kw)
    return ocp.CheckpointManager(directory.absolute(), options=opts)


class NoCheckpoint(RunError):
    """No complete checkpoint exists yet (the run stopped before its first one)."""


def digest(state, history: dict) -> str:
    """SHA-256 of every array of a checkpoint (dtype, shape and bytes, in tree order)."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((state, history)):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _clean_temporary(directory: Path) -> None:
    """Remove what a kill during a checkpoint write left behind (never a finished step)."""
    for p in directory.glob("*.orbax-checkpoint-tmp*"):
        log.warning("removing an unfinished checkpoint write: %s", p)
        shutil.rmtree(p, ignore_errors=True)


def save_checkpoint(directory: Path, state, history: dict, meta: dict) -> None:
    """Write one checkpoint with the digest of its arrays.

    orbax writes it atomically (temp folder, then rename); the manager keeps the two
    newest steps, and only steps that :func:`load_checkpoint` verified survive a resume,
    so the rotation never deletes the last valid one.
    """
    import orbax.checkpoint as ocp

    step = int(meta["generation"])
    mngr = _manager(directory)
    if step in mngr.all_steps():
        return
    meta = dict(meta, digest=digest(state, history))
    mngr.save(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(state),
            history=ocp.args.StandardSave(history),
            meta=ocp.args.JsonSave(meta),
        ),
    )
    mngr.wait_until_finished()
    mngr.close()


def _restore_step(mngr, step: int, abstract, fp: dict, directory: Path):
    """``(state, history, meta)`` of one step, verified against its digest."""
    import orbax.checkpoint as ocp

    meta = dict(mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])
    if meta.get("fingerprint") != fp:
        raise RunError(
            f"checkpoint in {directory} is from another configuration; "
            "use a new --out or --force to start over"
        )
    r = mngr.restore(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract),
            history=ocp.args.StandardRestore(),
        ),
    )
    history = {k: np.asarray(v) for k, v in r["history"].items()}
    if meta.get("digest") != digest(r["state"], history):
        raise ValueError("its arrays do not match the digest written with them")
    return r["state"], history, meta


def load_checkpoint(directory: Path, abstract, fp: dict) -> tuple[Any, dict, dict]:
    """The newest valid checkpoint ``(state, history, meta)``; ``abstract``: the state's shapes.

    Every step is verified against the digest written with it.  A damaged newest step is
    reported, removed and the next older one tried; :class:`NoCheckpoint` when no step
    exists, RunError when every step is damaged or one is from another configuration.
    """
    if not directory.exists():
        raise NoCheckpoint(f"no checkpoint to resume in {directory}")
    _clean_temporary(directory)
    try:
        mngr = _manager(directory)
        steps = sorted(mngr.all_steps(), reverse=True)
    except Exception as e:  # orbax raises many types for damaged folders
        raise RunError(f"checkpoints in {directory} are unreadable ({_first_line(e)})") from None
    if not steps:
        raise NoCheckpoint(f"no checkpoint to resume in {directory}")
    problems = []
    for step in steps:
        try:
            out = _restore_step(mngr, step, abstract, fp, directory)
        except RunError:
            raise
        except Exception as e:
            problems.append(f"step {step}: {_first_line(e)}")
            log.warning("checkpoint step %d in %s is damaged (%s)", step, directory, problems[-1])
            continue
        for bad in steps[: steps.index(step)]:  # newer and damaged: never resumed, never kept
            mngr.delete(bad)
        if problems:
            print(
                f"cpgjax: the newest checkpoint was damaged ({'; '.join(problems)}); "
                f"resuming from generation {step}",
                flush=True,
            )
        mngr.close()
        return out
    raise RunError(
        f"every checkpoint in {directory} is damaged ({'; '.join(problems)}); "
        "pass --force to start over"
    )


def _first_line(e: BaseException) -> str:
    return str(e).splitlines()[0][:200] if str(e) else type(e).__name__


def run(config: trainer_lib.TrainConfig, seeds, checkpoint_dir: Path, **kw) -> RunResult:
    """Train ``config`` for every seed, chunk by chunk, with checkpoints (see :func:`run_group`)."""
    return run_group([config], seeds, checkpoint_dir, **kw)[0]


def run_group(
    configs,
    seeds,
    checkpoint_dir: Path,
    *,
    resume: bool = False,
    chunk: int = 10,
    checkpoint_every: int = 5,
    progress: bool = True,
    label: str | None = None,
    stop_after: int | None = None,
    devices: int | None = None,
    on_ready=None,
) -> list[RunResult]:
    """Train several configurations together (:func:`cpgjax.trainer.make_group`).

    One checkpoint folder holds the whole group.  The seeds are split over this run's
    processes (:mod:`cpgjax.distributed`) and each process's block over ``devices``
    local devices (default: all).  ``resume`` continues from the newest valid checkpoint
    (from generation 0 when none was written yet).  ``on_ready()`` is called once the
    checkpoint is verified, before any work: the CLI writes its config there, so a
    refused resume changes nothing on disk.  ``stop_after`` (generations) simulates an
    interruption: it checkpoints and raises :class:`Interrupted` there (tests use it).
    Returns one :class:`RunResult` per configuration, in order.
    """
    seeds = [int(s) for s in seeds]
    if chunk < 1:
        raise RunError(f"chunk={chunk} is out of range; allowed: >= 1")
    configs = trainer_lib.check_group(configs)
    block = distributed.local_block(len(seeds))
    local = np.asarray(seeds[block])
    backend = trainer_lib.evaluate.physics.resolve_backend(configs[0].backend)
    if backend in CALLBACK_BACKENDS:
        if devices not in (None, 1):
            raise RunError(
                f"devices={devices} shards seeds over devices, which the {backend} backend "
                "does not use: it simulates each generation in one host call (every core, "
                "or one GPU); allowed: devices=1"
            )
        devices = 1
    devs = distributed.devices_for(len(local), devices)
    tr = trainer_lib.make_group(configs)
    total = configs[0].n_generations
    steps = configs[0].eval_config.steps
    fp = {"members": [fingerprint(c, seeds) for c in configs]}
    evals = [a.evaluations_per_step for a in tr.algorithms]
    n_members = len(configs)

    best = np.zeros((n_members, len(seeds), 0), np.float32)
    mean = np.zeros((n_members, len(seeds), 0), np.float32)
    wall = np.zeros((0,), np.float64)
    state = None
    if resume:
        abstract = jax.eval_shape(tr.init_keys, trainer_lib.seed_keys(seeds))
        try:
            state, hist, _ = load_checkpoint(checkpoint_dir, abstract, fp)
        except NoCheckpoint as e:
            if distributed.is_main():
                print(
                    f"cpgjax: {e} (the run stopped before its first); starting from generation 0",
                    flush=True,
                )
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
        state = tr.init(local)
    state = distributed.shard_seeds(state, devs)
    done = best.shape[-1]
    offset = float(wall[-1]) if len(wall) else 0.0

    def checkpoint():
        meta = {"generation": int(best.shape[-1]), "fingerprint": fp}
        hist = {"best": best, "mean": mean, "wall": wall}
        everything = distributed.gather(state)
        if distributed.is_main():
            save_checkpoint(checkpoint_dir, everything, hist, meta)
        distributed.barrier(f"checkpoint-{meta['generation']}")

    if label is None:
        label = ", ".join(f"{c.experiment}/{c.algorithm}" for c in configs)
        label = label if n_members <= 2 else f"{n_members} runs"
    bar = _bar(total, done, label, progress and distributed.is_main())
    t0 = time.perf_counter()
    chunks = 0
    warned: set = set()
    with _CtrlC() as ctrl_c:
        while done < total:
            n = min(chunk, total - done)
            if stop_after is not None:
                n = min(n, max(stop_after - done, 1))
            t_start = time.perf_counter()
            state, ms = tr.run_chunk(state, n)
            ms = [distributed.gather(trainer_lib.metrics_to_numpy(m)) for m in ms]
            t_end = time.perf_counter()
            best = np.concatenate([best, np.stack([m["best"] for m in ms])], axis=-1)
            mean = np.concatenate([mean, np.stack([m["mean"] for m in ms])], axis=-1)
            per = np.linspace(t_start, t_end, n + 1)[1:] - t0 + offset
            wall = np.concatenate([wall, per])
            done += n
            chunks += 1
            for c, m in zip(configs, ms, strict=True):
                dead = np.flatnonzero(np.all(np.isnan(m["best"]), axis=-1))
                key = (c.experiment, c.algorithm)
                if len(dead) and key not in warned:
                    warned.add(key)
                    log.warning(
                        "%s/%s: every episode of seed(s) %s returned NaN in generations %d-%d "
                        "(diverged physics or non-finite parameters); those seeds cannot recover",
                        *key,
                        [seeds[block][i] for i in dead],
                        done - n + 1,
                        done,
                    )
            rate = n * sum(evals) * steps * len(seeds) / max(t_end - t_start, 1e-9)
            bar.update(n)
            bar.set_postfix_str(
                " ".join(
                    f"{c.algorithm} {np.nanmax(m['best'][:, -1]):.0f}"
                    for c, m in zip(configs, ms, strict=True)
                )[:60]
                + f" | {rate:,.0f} steps/s"
            )
            if done >= total or chunks % checkpoint_every == 0:
                checkpoint()
            if ctrl_c.hit or (stop_after is not None and done >= stop_after and done < total):
                checkpoint()
                bar.close()
                raise Interrupted(f"stopped at generation {done} of {total}; checkpoint saved")
    bar.close()
    best_params = distributed.gather(tr.best(state))
    results = []
    for i, c in enumerate(configs):
        init_evals = registry.get(c.algorithm).init_evaluations(c)
        env_steps = (init_evals + evals[i] * np.arange(1, total + 1)) * steps
        results.append(
            RunResult(c, seeds, best[i], mean[i], wall, env_steps, best_params[i], state[i])
        )
    return results


def _bar(total: int, initial: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit="gen",
        disable=not enabled,
        dynamic_ncols=True,
        leave=True,
    )

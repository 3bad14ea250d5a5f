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
import json
import logging
import signal
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cpgjax import distributed
from cpgjax import trainer as trainer_lib

log = logging.getLogger(__name__)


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
    if d["backend"] == "mjx":  # solver settings change the numbers
        from cpgjax.physics import mjx

        d["mjx"] = dataclasses.asdict(mjx.OPTIONS)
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


def save_checkpoint(directory: Path, state, history: dict, meta: dict) -> None:
    """Write one checkpoint (orbax writes it atomically: temp folder, then rename)."""
    import orbax.checkpoint as ocp

    step = int(meta["generation"])
    mngr = _manager(directory)
    if step in mngr.all_steps():
        return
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


def load_checkpoint(directory: Path, abstract, fp: dict) -> tuple[Any, dict, dict]:
    """The latest checkpoint ``(state, history, meta)``; ``abstract`` is the state's shapes.

    RunError if it is missing, unreadable, or was written for another configuration.
    """
    import orbax.checkpoint as ocp

    if not directory.exists():
        raise RunError(f"no checkpoint to resume in {directory}")
    try:
        mngr = _manager(directory)
        step = mngr.latest_step()
        if step is None:
            raise RunError(f"no checkpoint to resume in {directory}")
        meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        if dict(meta).get("fingerprint") != fp:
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
        mngr.close()
    except RunError:
        raise
    except Exception as e:  # orbax raises many types for damaged files
        msg = str(e).splitlines()[0][:200] if str(e) else type(e).__name__
        raise RunError(f"checkpoint in {directory} is corrupted or unreadable ({msg})") from None
    return r["state"], {k: np.asarray(v) for k, v in r["history"].items()}, dict(meta)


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
) -> list[RunResult]:
    """Train several configurations together (:func:`cpgjax.trainer.make_group`).

    One checkpoint folder holds the whole group.  The seeds are split over this run's
    processes (:mod:`cpgjax.distributed`) and each process's block over ``devices``
    local devices (default: all).  ``stop_after`` (generations) simulates an
    interruption: it checkpoints and raises :class:`Interrupted` there (tests use it).
    Returns one :class:`RunResult` per configuration, in order.
    """
    seeds = [int(s) for s in seeds]
    if chunk < 1:
        raise RunError(f"chunk={chunk} is out of range; allowed: >= 1")
    configs = trainer_lib.check_group(configs)
    block = distributed.local_block(len(seeds))
    local = np.asarray(seeds[block])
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
    if not resume:
        state = tr.init(local)
    else:
        abstract = jax.eval_shape(tr.init, np.asarray(seeds))
        state, hist, _ = load_checkpoint(checkpoint_dir, abstract, fp)
        state = jax.tree_util.tree_map(lambda x: x[block], state)
        best, mean, wall = hist["best"], hist["mean"], hist["wall"]
        if best.shape[-1] > total:
            raise RunError(
                f"checkpoint in {checkpoint_dir} is at generation {best.shape[-1]}, past the "
                f"requested {total}; allowed: --generations >= {best.shape[-1]}"
            )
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
        init_evals = c.ea.pop_size if c.algorithm == "ea" else 0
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

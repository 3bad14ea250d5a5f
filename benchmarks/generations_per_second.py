"""Generations per second of each algorithm on each backend, beside the raw physics.

For every (algorithm, backend, seeds) it times ``run_chunk`` (``--gens`` generations for
every seed in one compiled call) after a warm-up call that compiles it, and prints
generations/s, env steps/s, and the ratio to the raw physics ceiling measured in the
same run on a batch of the same size (``mujoco.rollout`` from NumPy on a CPU; the bare
MJX ``episode_return`` on an accelerator).

    python benchmarks/generations_per_second.py                      # CPU: mujoco, 1 and 4 seeds
    python benchmarks/generations_per_second.py --backends mjx --seeds 1 10 100 --gens 5
"""

from __future__ import annotations

import argparse
import functools
import time

import jax
import numpy as np
import physics_throughput as pt

from cpgjax import experiments, trainer
from cpgjax import halfcheetah as hc
from cpgjax.physics import mujoco_c


def time_chunk(tr, seeds: int, gens: int, repeats: int = 1) -> tuple[float, float]:
    """(compile+first-call seconds, mean seconds of ``repeats`` timed calls of ``gens``).

    ``tr`` is a trainer or a group (:func:`cpgjax.trainer.make_group`): anything with
    ``init(seeds)`` and ``run_chunk(state, n)``.
    """
    t0 = time.perf_counter()
    state = tr.init(np.arange(seeds))
    state, m = tr.run_chunk(state, gens)
    jax.block_until_ready(m)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, m = tr.run_chunk(state, gens)
        jax.block_until_ready(m)
    return first, (time.perf_counter() - t0) / repeats


def raw_rate(config, batch: int) -> float:
    """Env steps/s of the bare physics on a batch of the same size and kind of episode.

    The episodes are the trainer's own: random-init controllers under the experiment's
    CPG sets and noise (contact-heavy gaits cost the solver more than gentle ones).
    """
    ep = pt.trainer_episodes(config.eval_config, batch)
    steps = config.eval_config.steps
    if config.backend == "mujoco":
        _, s = pt.time_call(pt.raw_rollout(ep.actions, ep.qpos0, ep.qvel0), 2)
    else:
        f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mjx"))
        _, s = pt.time_call(functools.partial(f, ep.actions, ep.qpos0, ep.qvel0), 2)
    return batch * steps / s


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--algorithms", nargs="+", default=["ea", "pibb"], choices=["ea", "pibb"])
    ap.add_argument("--backends", nargs="+", default=["mujoco"], choices=["mujoco", "mjx"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 4])
    ap.add_argument("--gens", type=int, default=10, help="generations per timed call (default 10)")
    ap.add_argument("--steps", type=int, default=1000, help="episode length (default 1000)")
    ap.add_argument("--experiment", default="alternating_noisy")
    args = ap.parse_args(argv)

    print(
        f"# JAX {jax.__version__} on {jax.devices()[0].device_kind} | C threads "
        f"{mujoco_c.num_threads()} | {args.experiment}, T={args.steps} | "
        f"{time.strftime('%Y-%m-%d')}"
    )
    print("| algorithm | backend | seeds | compile s | gen/s | env steps/s | raw steps/s | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for backend in args.backends:
        for alg in args.algorithms:
            for seeds in args.seeds:
                cfg = experiments.config(args.experiment, alg, steps=args.steps, backend=backend)
                tr = trainer.make_train(cfg)
                first, t = time_chunk(tr, seeds, args.gens)
                batch = tr.algorithm.evaluations_per_step * seeds
                rate = args.gens * batch * args.steps / t
                raw = raw_rate(cfg, batch)
                row = dict(
                    algorithm=alg,
                    backend=backend,
                    seeds=seeds,
                    compile=first - t,
                    gens_per_s=args.gens / t,
                    rate=rate,
                    raw=raw,
                    ratio=rate / raw,
                )
                rows.append(row)
                print(
                    f"| {alg} | {backend} | {seeds} | {row['compile']:.1f} | "
                    f"{row['gens_per_s']:.2f} | {rate:,.0f} | {raw:,.0f} | {row['ratio']:.2f} |",
                    flush=True,
                )
    return rows


if __name__ == "__main__":
    main()

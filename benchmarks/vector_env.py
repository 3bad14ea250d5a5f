"""Algorithm 1's generation parallelised the Gymnasium way: ``AsyncVectorEnv`` over all cores.

The 20 episodes of a generation run ``n_envs`` at a time in worker processes; the
controllers of the batch are stepped in NumPy in the main process and their actions
sent to the workers each step, as a user of the Gymnasium ecosystem would write it.

    python benchmarks/vector_env.py --generations 1
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
import reference_sequential as ref

from cpgjax import cpg


def make_envs(n: int):
    return gym.vector.AsyncVectorEnv([lambda: gym.make("HalfCheetah-v5") for _ in range(n)])


def evaluate(envs, thetas, rng, steps, noise_sigma=0.05, learn_centres=True) -> np.ndarray:
    """Returns of ``thetas`` (any number), ``envs.num_envs`` episodes at a time."""
    n_envs = envs.num_envs
    out = []
    for lo in range(0, len(thetas), n_envs):
        batch = thetas[lo : lo + n_envs]
        nets, oscs = [], []
        for t in batch:
            phi, alpha = ref.SETS[int(rng.integers(3))]
            osc = ref.SequentialCPG(phi, alpha, cpg.half_period_delay(phi, alpha), noise_sigma, rng)
            for _ in range(rng.integers(cpg.WARMUP_MIN, cpg.WARMUP_MAX + 1)):
                osc.step()
            oscs.append(osc)
            nets.append(ref.SequentialRBFN(*ref.unflatten(t, learn_centres)))
        envs.reset(seed=int(rng.integers(2**31)))
        total = np.zeros(n_envs)
        for _ in range(steps):
            acts = np.zeros((n_envs, 6), np.float32)
            for i, (net, osc) in enumerate(zip(nets, oscs, strict=True)):
                acts[i] = net(*osc.step())
            _, r, _, _, _ = envs.step(acts)
            total += r
        out.extend(total[: len(batch)])
    return np.array(out)


def run(generations: int = 1, steps: int = 1000, n_envs: int | None = None, seed: int = 0) -> dict:
    """Time ``generations`` generations of 20 episodes on ``n_envs`` worker processes."""
    n_envs = n_envs or len(os.sched_getaffinity(0))
    rng = np.random.default_rng(seed)
    envs = make_envs(n_envs)
    pop = rng.normal(-1.0, 1.0, (10, 160)).astype(np.float32)
    fit = np.zeros(10)
    try:
        t0 = time.perf_counter()
        for _ in range(generations):
            children = []
            for _ in range(10):
                child = pop[ref.roulette(fit, rng)].copy()
                idx = rng.choice(160, 16, replace=False)
                child[idx] += 0.01 * rng.standard_normal(16)
                children.append(child)
            merged = np.concatenate([pop, np.array(children)])
            f = evaluate(envs, merged, rng, steps)
            order = np.argsort(-f, kind="stable")[:10]
            pop, fit = merged[order], f[order]
        dt = time.perf_counter() - t0
    finally:
        envs.close()
    return {
        "gens_per_s": generations / dt,
        "steps_per_s": generations * 20 * steps / dt,
        "seconds": dt,
        "n_envs": n_envs,
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--generations", type=int, default=1)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--n-envs", type=int, default=None)
    a = ap.parse_args()
    print(run(a.generations, a.steps, a.n_envs))

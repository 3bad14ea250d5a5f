"""A faithful sequential baseline, in the style of the paper's original code.

Kept only as a baseline for benchmarks: a NumPy CPG and RBF network stepped one time step
at a time, Gymnasium's own ``HalfCheetah-v5`` stepped with ``env.step``, one individual
after another, running Algorithm 1's generation (10 parents re-evaluated plus 10
children, 1000 steps each).  It computes the same controller as cpgjax for the same
parameters and signal (``tests/test_reference.py`` checks that).

    python benchmarks/reference_sequential.py --generations 1
"""

from __future__ import annotations

import argparse
import collections
import time

import gymnasium as gym
import numpy as np

from cpgjax import cpg, rbfn

SETS = [cpg.PARAMETER_SETS[n] for n in cpg.SET_NAMES]


class SequentialCPG:
    """The SO(2) oscillator stepped in NumPy, with a history buffer for the delayed signal."""

    def __init__(self, phi: float, alpha: float, delay: int, noise_sigma: float, rng):
        c, s = np.cos(phi), np.sin(phi)
        self.w = alpha * np.array([[c, s], [-s, c]], np.float32)
        self.a = np.array(cpg.A0, np.float32)
        self.noise_sigma, self.rng = noise_sigma, rng
        self.history = collections.deque(maxlen=delay + 1)

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one step: (current signal, signal ``delay`` steps ago), both noisy."""
        self.a = self.w @ np.tanh(self.a)
        noisy = self.a + self.noise_sigma * self.rng.standard_normal(2).astype(np.float32)
        self.history.append(noisy)
        return noisy, self.history[0]


class SequentialRBFN:
    """The RBF network evaluated on one sample at a time."""

    def __init__(self, weights, centres, gamma=25.0, delayed_outputs=(3, 4, 5)):
        self.w = np.asarray(weights, np.float32)
        self.c = np.asarray(centres, np.float32)
        self.gamma = gamma
        self.late = np.zeros(self.w.shape[0], bool)
        self.late[list(delayed_outputs)] = True

    def __call__(self, current: np.ndarray, delayed: np.ndarray) -> np.ndarray:
        k_now = np.exp(-self.gamma * np.sum((current - self.c) ** 2, axis=1))
        k_late = np.exp(-self.gamma * np.sum((delayed - self.c) ** 2, axis=1))
        return np.where(self.late, np.tanh(self.w @ k_late), np.tanh(self.w @ k_now))


def unflatten(theta: np.ndarray, learn_centres: bool):
    """Flat parameters (cpgjax's order: weights then centres) to (weights, centres)."""
    w = theta[:120].reshape(6, 20)
    c = theta[120:].reshape(20, 2) if learn_centres else np.asarray(rbfn.fixed_centres())
    return w, c


def episode(env, theta, learn_centres, set_index, noise_sigma, rng, steps) -> float:
    """One episode, one step at a time; returns Gymnasium's summed reward."""
    phi, alpha = SETS[set_index]
    osc = SequentialCPG(phi, alpha, cpg.half_period_delay(phi, alpha), noise_sigma, rng)
    for _ in range(rng.integers(cpg.WARMUP_MIN, cpg.WARMUP_MAX + 1)):
        osc.step()
    net = SequentialRBFN(*unflatten(theta, learn_centres))
    env.reset(seed=int(rng.integers(2**31)))
    total = 0.0
    for _ in range(steps):
        _, r, _, _, _ = env.step(net(*osc.step()))
        total += r
    return total


def roulette(f: np.ndarray, rng) -> int:
    w = np.where(np.isfinite(f), f - np.nanmin(f), 0.0)
    p = w / w.sum() if w.sum() > 0 else np.full(len(f), 1 / len(f))
    return int(rng.choice(len(f), p=p))


def generation(env, pop, fit, rng, *, steps=1000, noise_sigma=0.05, learn_centres=True):
    """One generation of Algorithm 1, every episode in sequence."""
    d = pop.shape[1]
    children = []
    for _ in range(len(pop)):
        child = pop[roulette(fit, rng)].copy()
        idx = rng.choice(d, int(0.1 * d), replace=False)
        child[idx] += 0.01 * rng.standard_normal(len(idx))
        children.append(child)
    merged = np.concatenate([pop, np.array(children)])
    f = np.array(
        [
            episode(env, t, learn_centres, int(rng.integers(3)), noise_sigma, rng, steps)
            for t in merged
        ]
    )
    order = np.argsort(-np.where(np.isnan(f), -np.inf, f), kind="stable")[: len(pop)]
    return merged[order], f[order], len(merged) * steps


def run(generations: int = 1, steps: int = 1000, seed: int = 0) -> dict:
    """Time ``generations`` generations; returns gens/s and env steps/s."""
    rng = np.random.default_rng(seed)
    env = gym.make("HalfCheetah-v5")
    pop = rng.normal(-1.0, 1.0, (10, 160)).astype(np.float32)
    fit = np.zeros(10)
    t0 = time.perf_counter()
    n_steps = 0
    for _ in range(generations):
        pop, fit, n = generation(env, pop, fit, rng, steps=steps)
        n_steps += n
    dt = time.perf_counter() - t0
    return {"gens_per_s": generations / dt, "steps_per_s": n_steps / dt, "seconds": dt}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--generations", type=int, default=1)
    ap.add_argument("--steps", type=int, default=1000)
    a = ap.parse_args()
    print(run(a.generations, a.steps))

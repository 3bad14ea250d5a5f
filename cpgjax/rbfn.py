"""Radial basis function network and motor layer (paper Sec. III.B-C, Eq. 2).

Twenty Gaussian kernels ``k_j(s) = exp(-gamma ||s - c_j||^2)`` (gamma 25) read the CPG
signal; six motor outputs are ``tanh(sum_j w_kj k_j)``, no bias, 6 x 20 weights.

Delayed kernels (on by default, a switch): every kernel is evaluated on the current
signal and on the signal delayed by half a period; back-leg actions 0-2 read the current
kernels and front-leg actions 3-5 the delayed ones, which puts the legs in anti-phase.

Centres are either learned (40 more parameters, clamped to the signal's range) or fixed:
20 points of one nominal period, equidistant in time.  Random init draws weights and
learned centres from ``N(init_mean, init_std^2)`` (default ``N(-1, 1)``).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import cpg


@dataclasses.dataclass(frozen=True)
class RBFNConfig:
    """Static settings of the network."""

    n_kernels: int = 20
    gamma: float = 25.0
    n_outputs: int = 6
    learn_centres: bool = True
    delayed_kernels: bool = True
    delayed_outputs: tuple[int, ...] = (3, 4, 5)
    init_mean: float = -1.0
    init_std: float = 1.0

    def __post_init__(self):
        if self.n_kernels < 1:
            raise ValueError(f"n_kernels={self.n_kernels} is out of range; allowed: >= 1")
        if not self.gamma > 0:
            raise ValueError(f"gamma={self.gamma} is out of range; allowed: > 0")
        if self.n_outputs < 1:
            raise ValueError(f"n_outputs={self.n_outputs} is out of range; allowed: >= 1")
        bad = [i for i in self.delayed_outputs if not 0 <= i < self.n_outputs]
        if bad:
            raise ValueError(
                f"delayed_outputs {bad} out of range; allowed: 0..{self.n_outputs - 1}"
            )
        if not self.init_std >= 0:
            raise ValueError(f"init_std={self.init_std} is out of range; allowed: >= 0")


class Params(NamedTuple):
    """Learnable parameters; ``centres`` is None when the centres are fixed."""

    weights: jax.Array  # [n_outputs, n_kernels]
    centres: jax.Array | None  # [n_kernels, 2] or None


@functools.cache
def _fixed_centres_np(n_kernels: int) -> np.ndarray:
    phi, alpha = cpg.PARAMETER_SETS["nominal"]
    p = cpg.period_steps(phi, alpha)
    with jax.ensure_compile_time_eval():  # cached constant, also when first asked under jit
        traj = np.asarray(
            cpg.trajectory(jnp.float32(phi), jnp.float32(alpha), cpg.WARMUP_MIN + p + 1)
        )
    cycle = traj[cpg.WARMUP_MIN - 1 :]  # cycle[i] is a(WARMUP_MIN + i); one period from i = 1
    idx = np.round(np.linspace(1, p, n_kernels)).astype(int)
    return cycle[idx].astype(np.float32)


def fixed_centres(n_kernels: int = 20) -> jax.Array:
    """Centres on one period of the nominal limit cycle, equidistant in time, ``[n, 2]``."""
    return jnp.asarray(_fixed_centres_np(n_kernels))


@functools.cache
def centre_bound() -> float:
    """Largest signal magnitude over the paper's sets: learned centres are clamped to it."""
    bound = 0.0
    for phi, alpha in cpg.PARAMETER_SETS.values():
        with jax.ensure_compile_time_eval():
            traj = np.asarray(cpg.trajectory(jnp.float32(phi), jnp.float32(alpha), 2000))[500:]
        bound = max(bound, float(np.abs(traj).max()))
    return bound


def init(key: jax.Array, config: RBFNConfig = RBFNConfig()) -> Params:
    """Random parameters ``N(init_mean, init_std^2)`` (paper IV.B: no warm start)."""
    kw, kc = jax.random.split(key)
    weights = config.init_mean + config.init_std * jax.random.normal(
        kw, (config.n_outputs, config.n_kernels)
    )
    centres = None
    if config.learn_centres:
        centres = config.init_mean + config.init_std * jax.random.normal(kc, (config.n_kernels, 2))
        centres = jnp.clip(centres, -centre_bound(), centre_bound())
    return Params(weights, centres)


def clip_centres(params: Params) -> Params:
    """Clamp learned centres to the signal's range (no-op for fixed centres)."""
    if params.centres is None:
        return params
    b = centre_bound()
    return params._replace(centres=jnp.clip(params.centres, -b, b))


def centres_of(params: Params, config: RBFNConfig) -> jax.Array:
    """The centres in use: learned ones, or the fixed nominal-cycle ones."""
    return params.centres if params.centres is not None else fixed_centres(config.n_kernels)


def kernels(s: jax.Array, centres: jax.Array, gamma: float) -> jax.Array:
    """Gaussian kernel activations ``[..., n_kernels]`` of signal ``s[..., 2]``."""
    d2 = jnp.sum((s[..., None, :] - centres) ** 2, axis=-1)
    return jnp.exp(-gamma * d2)


def actions(params: Params, signal: cpg.Signal, config: RBFNConfig = RBFNConfig()) -> jax.Array:
    """Motor commands ``[T, n_outputs]`` in [-1, 1] for one episode's signal."""
    centres = centres_of(params, config)
    now = jnp.tanh(kernels(signal.current, centres, config.gamma) @ params.weights.T)
    if not config.delayed_kernels or not config.delayed_outputs:
        return now
    late = jnp.tanh(kernels(signal.delayed, centres, config.gamma) @ params.weights.T)
    mask = np.zeros(config.n_outputs, bool)
    mask[list(config.delayed_outputs)] = True
    return jnp.where(mask, late, now)


def num_params(config: RBFNConfig = RBFNConfig()) -> int:
    """Number of learnable parameters (120 fixed-centre, 160 learned-centre)."""
    n = config.n_outputs * config.n_kernels
    return n + (2 * config.n_kernels if config.learn_centres else 0)

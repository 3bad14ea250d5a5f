"""PI^BB, the paper's baseline (Sec. IV.A; Table I).

Each epoch draws ``n_rollouts`` (K = 10) perturbations ``eps_k ~ N(0, sigma^2 I)``,
evaluates ``theta + eps_k``, and moves ``theta`` by the probability-weighted average
``sum_k p_k eps_k`` with ``s_k = exp(h (f_k - f_min) / (f_max - f_min))`` (h = 10) and
``p_k = s_k / sum s``.  When ``f_max = f_min`` all weights are equal; NaN rollouts get
weight 0 (and if all are NaN, theta does not move).  Then ``sigma <- decay * sigma``
(sigma0 0.05, decay 0.995).  The paper's baseline uses fixed centres and random init;
a warm start is an optional initial ``theta``.  The policy PI^BB returns is ``theta``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.algorithms import Algorithm, Ask, Metrics, summarise
from cpgjax.fields import Checked, setting


@dataclasses.dataclass(frozen=True)
class PIBBConfig(Checked):
    """PI^BB settings; the paper's values are the defaults."""

    n_rollouts: int = setting(10, "rollouts per epoch, K (10)", low=1, high=100_000)
    sigma0: float = setting(0.05, "initial exploration std (0.05)", low=0.0, high=100.0)
    decay: float = setting(0.995, "sigma decay per epoch (0.995)", low=0.0, high=1.0, low_open=True)
    h: float = setting(
        10.0,
        "eliteness of the exponentiated weights (10); above 80 exp(h) overflows float32",
        low=0.0,
        high=80.0,
    )


class PIBBState(NamedTuple):
    theta: jax.Array  # [D] current mean parameters
    sigma: jax.Array  # [] exploration std


def weights(f: jax.Array, h: float) -> jax.Array:
    """PI^BB probabilities ``p_k`` for rollout fitness ``f[K]``."""
    finite = jnp.isfinite(f)
    fmin = jnp.min(jnp.where(finite, f, jnp.inf))
    fmax = jnp.max(jnp.where(finite, f, -jnp.inf))
    span = fmax - fmin
    z = jnp.where(span > 0, (f - fmin) / jnp.where(span > 0, span, 1.0), 0.0)
    s = jnp.where(finite, jnp.exp(h * z), 0.0)
    total = jnp.sum(s)
    return jnp.where(total > 0, s / jnp.where(total > 0, total, 1.0), 0.0)


def make(config: PIBBConfig, init_theta, theta0: jax.Array | None = None) -> Algorithm:
    """PI^BB over flat parameters; ``theta0`` is an optional warm start."""

    def init(key: jax.Array) -> PIBBState:
        theta = init_theta(key) if theta0 is None else jnp.asarray(theta0)
        return PIBBState(theta, jnp.asarray(config.sigma0, theta.dtype))

    def ask(state: PIBBState, key: jax.Array) -> Ask:
        k_eps, k_eval = jax.random.split(key)
        eps = state.sigma * jax.random.normal(k_eps, (config.n_rollouts, state.theta.shape[0]))
        return Ask(state.theta + eps, k_eval, eps)

    def tell(state: PIBBState, q: Ask, f: jax.Array) -> tuple[PIBBState, Metrics]:
        new = PIBBState(state.theta + weights(f, config.h) @ q.aux, state.sigma * config.decay)
        return new, summarise(f)

    def best(state: PIBBState) -> jax.Array:
        return state.theta  # the learned policy is the mean, not a lucky rollout

    return Algorithm("pibb", init, ask, tell, best, config.n_rollouts)

"""Radial basis function network and motor layer (paper Sec. III.B-C, Eq. 2).

Twenty Gaussian kernels ``k_j(s) = exp(-gamma ||s - c_j||^2)`` (gamma 25) read the CPG
signal; six motor outputs are ``tanh(sum_j w_kj k_j)``, no bias, 6 x 20 weights.

Delayed kernels (on by default, a switch): every kernel is evaluated on the current
signal and on the signal delayed by half a period; back-leg actions 0-2 read the current
kernels and front-leg actions 3-5 the delayed ones, which puts the legs in anti-phase.

Centres are either learned (40 more parameters, clamped to the signal's range) or fixed:
20 points of one nominal period, equidistant in time.  Random init draws weights and
learned centres from ``N(init_mean, init_std^2)`` (default ``N(-1, 1)``) and clamps the
centres too; ``init(..., clamp=False)`` does not (the authors' initial population: their
``set_params`` clamps only the children's centres).
"""

from __future__ import annotations

import dataclasses
import functools
import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import cpg, traced
from cpgjax.fields import Checked, ConfigError, setting


@dataclasses.dataclass(frozen=True)
class Network(Checked):
    """The network's own settings (the paper's by default)."""

    n_kernels: int = setting(20, "RBF kernels (20)", low=1, high=10_000)
    gamma: float = setting(25.0, "kernel width gamma (25)", low=0.0, high=1e6, low_open=True)
    delayed_kernels: bool = setting(
        True, "delayed kernels: the delayed actuators read the signal half a period earlier"
    )
    init_mean: float = setting(-1.0, "mean of the random init (-1)", low=-100.0, high=100.0)
    init_std: float = setting(1.0, "std of the random init (1)", low=0.0, high=100.0)
    weight_std: float | None = setting(
        None,
        "where set, the motor weights are drawn N(0, weight_std^2) and only the centres "
        "N(init_mean, init_std^2) (default: both, the paper's); bodies that fall and end "
        "their episode need small weights to stand (docs/morphologies.md)",
        low=0.0,
        high=100.0,
        added=True,
    )
    motor: str = setting(
        "sum",
        "how the motor layer sums the kernels: sum, multiply-adds in kernel order (a seed's "
        "numbers do not depend on how many seeds train with it); dot, a matrix product (runs "
        "made before the sum; their numbers depend on the batch width on a CPU)",
        choices=("sum", "dot"),
    )


@dataclasses.dataclass(frozen=True)
class RBFNConfig(Network):
    """The network of one body and strategy: its settings, outputs and whether centres learn."""

    n_outputs: int = setting(6, "motor outputs (the body's actuators)", low=1, high=10_000)
    learn_centres: bool = setting(True, "centres are learned (else fixed on the nominal cycle)")
    delayed_outputs: tuple[int, ...] = setting(
        (3, 4, 5), "actuators that read the delayed kernels (the body's gait)"
    )

    def check(self):
        bad = [i for i in self.delayed_outputs if not 0 <= i < self.n_outputs]
        if bad:
            raise ConfigError(
                "delayed_outputs", list(self.delayed_outputs), f"indices 0..{self.n_outputs - 1}"
            )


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


def init(
    key: jax.Array, config: RBFNConfig = RBFNConfig(), clamp: bool | jax.Array = True
) -> Params:
    """Random parameters ``N(init_mean, init_std^2)`` (paper IV.B: no warm start); with
    ``weight_std`` set, the motor weights ``N(0, weight_std^2)`` from the same draw.

    ``clamp`` (default, cpgjax) clamps learned centres to the signal's range; ``False``
    leaves them as drawn, as the authors' initial population (only children are clamped);
    a flag (:mod:`cpgjax.traced`) chooses per member.
    """
    kw, kc = jax.random.split(key)
    z = jax.random.normal(kw, (config.n_outputs, config.n_kernels))
    if config.weight_std is None:
        weights = config.init_mean + config.init_std * z
    else:
        weights = config.weight_std * z
    centres = None
    if config.learn_centres:
        centres = config.init_mean + config.init_std * jax.random.normal(kc, (config.n_kernels, 2))
        raw = centres
        centres = traced.pick(
            clamp, lambda: jnp.clip(raw, -centre_bound(), centre_bound()), lambda: raw
        )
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


def motor(k: jax.Array, weights: jax.Array, how: str = "sum") -> jax.Array:
    """``tanh(k @ weights.T)``: kernel activations ``[..., n_kernels]`` to ``[..., n_outputs]``.

    Written as multiply-adds in kernel order, not as a dot: on CPU, XLA hands a dot and
    the ``tanh`` after it to one YNNPACK kernel only at some batch sizes (never where
    vmap over one seed leaves a size-1 axis; elementwise ops join only from 4096
    elements), and YNNPACK's ``tanh`` rounds differently from XLA's, so a seed's actions
    (and PI^BB's whole run) depended on how many seeds trained with it.  The kernels'
    small reduction still goes to YNNPACK once one seed's candidates x steps x n_kernels
    reach 4096 (every 1000-step run); from there on all widths agreed in every case
    tried (tests/test_width.py); below it they agree unless the widths straddle it.
    """
    if how == "dot":  # the first format's numbers (Network.motor)
        return jnp.tanh(k @ weights.T)
    terms = [k[..., j, None] * weights[:, j] for j in range(k.shape[-1])]
    return jnp.tanh(functools.reduce(operator.add, terms))


def actions(params: Params, signal: cpg.Signal, config: RBFNConfig = RBFNConfig()) -> jax.Array:
    """Motor commands ``[T, n_outputs]`` in [-1, 1] for one episode's signal."""
    centres = centres_of(params, config)
    now = motor(kernels(signal.current, centres, config.gamma), params.weights, config.motor)
    if not config.delayed_kernels or not config.delayed_outputs:
        return now
    late = motor(kernels(signal.delayed, centres, config.gamma), params.weights, config.motor)
    mask = np.zeros(config.n_outputs, bool)
    mask[list(config.delayed_outputs)] = True
    return jnp.where(mask, late, now)


def num_params(config: RBFNConfig = RBFNConfig()) -> int:
    """Number of learnable parameters (120 fixed-centre, 160 learned-centre)."""
    n = config.n_outputs * config.n_kernels
    return n + (2 * config.n_kernels if config.learn_centres else 0)

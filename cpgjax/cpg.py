"""SO(2) central pattern generator (paper Sec. III.A, Eq. 1; Table II).

The oscillator is two neurons with the rotation-scaled weight matrix
``W = alpha * [[cos phi, sin phi], [-sin phi, cos phi]]`` and the update
``a(t+1) = W @ tanh(a(t))``.  The signal fed to the RBF layer is the activation ``a``
itself (pre-tanh); with ``alpha = 1.1`` its amplitude is about 0.648.

An episode starts at a random phase: the oscillator is started at ``(0.2, 0)`` and
warmed up for ``400 + U{1..400}`` steps; or, with ``fixed_phase``, at the first maximum of
``a1`` after 401 steps (how the authors' code starts a new individual's first episode).
Additive white Gaussian noise is drawn fresh every step and placed (``NOISE_PLACEMENTS``)
either on the ``signal`` only, never fed back (the paper's text: noise on the CPG input
signal), or in the oscillator ``state``, added to the activations that the next update
reads, so the phase drifts (the authors' code).

Two more readings of the authors' code (SPEC section 8), each a switch:

- ``noise_start`` (``NOISE_STARTS``): ``window`` (cpgjax's default) draws noise from
  ``max_delay`` steps before the episode, the window the delayed kernels read, so under
  state noise the noisy oscillator has already run ``max_delay`` steps when the episode
  starts and a fixed start phase scatters; ``episode`` (the authors' ``get_output``, whose
  noise begins at the episode's first output) keeps every sample before the episode's
  first one noiseless, so under state noise the first sample is the noiseless start
  (the a1 maximum under ``fixed_phase``) plus that step's noise only;
- ``history``: by default the delayed kernels of an episode's first ``delay`` steps read
  the oscillator's own pre-history; given, they read ``history[max_delay, 2]`` instead,
  the content of a carried delay line (most recent last): zeros for a new individual,
  a survivor's last signal values of its previous episode (the authors' ``Delayline``,
  which an individual keeps across episodes).

Everything here is a pure ``jax.numpy`` function of its arguments and runs under ``jit``
and ``vmap``.  The parameter sets are indexed by integer so an experiment can draw a set
per evaluation inside traced code.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import traced
from cpgjax._checks import check_range

SET_NAMES: tuple[str, ...] = ("nominal", "medium", "high")
"""Names of the paper's CPG parameter sets (Table II), in index order."""

PARAMETER_SETS: dict[str, tuple[float, float]] = {
    "nominal": (0.06 * math.pi, 1.1),
    "medium": (0.08 * math.pi, 1.1),
    "high": (0.10 * math.pi, 1.1),
}
"""``name -> (phi, alpha)`` of the paper's Table II."""

A0 = (0.2, 0.0)
WARMUP_MIN = 401
WARMUP_MAX = 800
NOISE_PLACEMENTS = ("signal", "state")
NOISE_STARTS = ("window", "episode")
_CYCLE_SEARCH = 64  # steps searched for the a1 maximum (longer than any period here)


class Signal(NamedTuple):
    """The CPG output one episode sees.

    ``delayed[t]`` is the oscillator output ``delay`` steps before ``current[t]`` (with
    the same noise sample that step had), which is what the delayed RBF kernels read.
    """

    current: jax.Array  # [T, 2]
    delayed: jax.Array  # [T, 2]


def validate(phi: float, alpha: float, noise_sigma: float = 0.0) -> None:
    """Raise ValueError for an oscillator setting outside the allowed range."""
    check_range("phi", phi, low=-math.pi, high=math.pi, low_open=True, high_open=True)
    check_range("alpha", alpha, low=0.0, low_open=True)
    check_range("noise sigma", noise_sigma, low=0.0)


def weight_matrix(phi: jax.Array, alpha: jax.Array) -> jax.Array:
    """The 2x2 SO(2) weight matrix ``alpha * R(phi)`` of Eq. 1."""
    c, s = jnp.cos(phi), jnp.sin(phi)
    return alpha * jnp.array([[c, s], [-s, c]])


def step(a: jax.Array, w: jax.Array) -> jax.Array:
    """One oscillator update ``a(t+1) = W tanh(a(t))``."""
    return w @ jnp.tanh(a)


def trajectory(phi: jax.Array, alpha: jax.Array, length: int, a0=A0) -> jax.Array:
    """Activations ``a(1) .. a(length)`` from ``a(0) = a0``, shape ``[length, 2]``."""
    w = weight_matrix(phi, alpha)

    def body(a, _):
        a = step(a, w)
        return a, a

    _, traj = jax.lax.scan(body, jnp.asarray(a0, dtype=w.dtype), None, length=length)
    return traj


@functools.cache
def period(phi: float, alpha: float = 1.1) -> float:
    """Measured period of the limit cycle in steps (mean up-crossing interval)."""
    validate(phi, alpha)
    with jax.ensure_compile_time_eval():  # cached constant, also when first asked under jit
        p = np.asarray(trajectory(jnp.float32(phi), jnp.float32(alpha), 6000))[1000:, 0]
    up = np.nonzero((p[:-1] < 0) & (p[1:] >= 0))[0]
    if len(up) < 2:
        raise ValueError(f"phi={phi}, alpha={alpha}: the oscillator does not oscillate")
    crossings = up + (-p[up]) / (p[up + 1] - p[up])
    return float(np.diff(crossings).mean())


def period_steps(phi: float, alpha: float = 1.1) -> int:
    """The period rounded to whole steps (34, 25 and 20 for the paper's sets)."""
    return int(round(period(phi, alpha)))


def half_period_delay(phi: float, alpha: float = 1.1) -> int:
    """``int(period / 2)``: the delay of the front-leg kernels (17 steps for nominal)."""
    return period_steps(phi, alpha) // 2


class SetTable(NamedTuple):
    """Arrays over parameter sets, indexed by a (traced) set index."""

    phi: jax.Array  # [n_sets]
    alpha: jax.Array  # [n_sets]
    delay: np.ndarray  # [n_sets] int32, concrete (its maximum sizes the noise window)

    @property
    def max_delay(self) -> int:
        return int(np.max(self.delay))


def set_table(names: tuple[str, ...] = SET_NAMES) -> SetTable:
    """The table of ``(phi, alpha, delay)`` for the named parameter sets."""
    unknown = [n for n in names if n not in PARAMETER_SETS]
    if unknown or not names:
        raise ValueError(
            f"unknown CPG set(s) {unknown or names!r}; allowed: {', '.join(SET_NAMES)}"
        )
    phis = [PARAMETER_SETS[n][0] for n in names]
    alphas = [PARAMETER_SETS[n][1] for n in names]
    delays = [half_period_delay(p, a) for p, a in zip(phis, alphas, strict=True)]
    return SetTable(
        jnp.asarray(phis, jnp.float32),
        jnp.asarray(alphas, jnp.float32),
        np.asarray(delays, np.int32),
    )


def _episode(
    key: jax.Array,
    traj: jax.Array,
    w: jax.Array,
    delay: jax.Array,
    length: int,
    noise_sigma: float | jax.Array,
    max_delay: int,
    noise: str | jax.Array = "signal",
    fixed_phase: bool | jax.Array = False,
    noise_start: str | jax.Array = "window",
    history: jax.Array | None = None,
) -> Signal:
    """Cut one episode out of a trajectory ``traj[i] = a(i + 1)`` from ``a(0) = A0``.

    ``w`` is the oscillator's weight matrix (state noise steps the oscillator again);
    ``noise_start`` and ``history`` are the switches of the module docstring; ``noise``
    and ``noise_start`` may be flags (:mod:`cpgjax.traced`: True for ``state``, ``episode``).
    """
    if max_delay >= WARMUP_MIN:
        raise ValueError(f"delay {max_delay} is out of range; allowed: < {WARMUP_MIN}")
    if not traced.is_flag(noise) and noise not in NOISE_PLACEMENTS:
        raise ValueError(f"noise placement {noise!r}; allowed: {', '.join(NOISE_PLACEMENTS)}")
    if not traced.is_flag(noise_start) and noise_start not in NOISE_STARTS:
        raise ValueError(f"noise start {noise_start!r}; allowed: {', '.join(NOISE_STARTS)}")
    if history is not None and history.shape != (max_delay, 2):
        raise ValueError(f"history of shape {history.shape}; allowed: ({max_delay}, 2)")
    k_warm, k_noise = jax.random.split(key)
    n_random = jax.random.randint(k_warm, (), WARMUP_MIN, WARMUP_MAX + 1)
    cycle = jax.lax.dynamic_slice_in_dim(traj[:, 0], WARMUP_MIN, _CYCLE_SEARCH)
    n_fixed = WARMUP_MIN + jnp.argmax(cycle)  # first sample a(n + 1) at the a1 maximum
    n_warm = jnp.where(fixed_phase, n_fixed, n_random)
    # window[j] = a(n_warm - max_delay + j + 1); the episode's first sample is a(n_warm + 1)
    start = n_warm - max_delay
    sigma = jnp.asarray(noise_sigma, traj.dtype)
    noise_draws = jax.random.normal(k_noise, (length + max_delay, 2), traj.dtype)
    in_state = traced.when(noise, "noise")

    def body(a, n):
        a = step(a, w) + sigma * n  # the next update reads the noisy activation
        return a, a

    def from_episode():  # noiseless before the episode's first sample
        pre = jax.lax.dynamic_slice_in_dim(traj, start, max_delay)

        def on_signal():
            ep = jax.lax.dynamic_slice_in_dim(traj, n_warm, length)
            return ep + sigma * noise_draws[max_delay:]

        ep = traced.pick(
            in_state, lambda: jax.lax.scan(body, traj[n_warm - 1], noise_draws[max_delay:])[1],
            on_signal,
        )  # fmt: skip
        return jnp.concatenate([pre, ep])

    def from_window():
        def on_signal():
            window = jax.lax.dynamic_slice_in_dim(traj, start, length + max_delay)
            return window + sigma * noise_draws  # never fed back

        return traced.pick(
            in_state, lambda: jax.lax.scan(body, traj[start - 1], noise_draws)[1], on_signal
        )

    window = traced.pick(traced.when(noise_start, "noise_start"), from_episode, from_window)
    current = window[max_delay:]
    if history is not None:  # a carried delay line replaces the oscillator's pre-history
        window = jnp.concatenate([jnp.asarray(history, window.dtype), current])
    delayed = jax.lax.dynamic_slice_in_dim(window, max_delay - delay, length)
    return Signal(current, delayed)


def signal(
    key: jax.Array,
    phi: jax.Array,
    alpha: jax.Array,
    delay: jax.Array,
    length: int,
    noise_sigma: float | jax.Array = 0.0,
    max_delay: int | None = None,
    noise: str | jax.Array = "signal",
    fixed_phase: bool | jax.Array = False,
    noise_start: str | jax.Array = "window",
    history: jax.Array | None = None,
) -> Signal:
    """The signal of one episode: warm-up (random, or ``fixed_phase``), then ``length`` steps.

    ``delay`` may be traced; ``max_delay`` (static, default ``delay``) bounds it.  ``noise``
    places the noise on the ``signal`` or in the oscillator ``state``; ``noise_start`` and
    ``history`` (``[max_delay, 2]``, a carried delay line) are the module docstring's.
    """
    if max_delay is None:
        max_delay = int(delay)
    traj = trajectory(phi, alpha, WARMUP_MAX + length)
    w = weight_matrix(phi, alpha)
    args = (noise_sigma, max_delay, noise, fixed_phase, noise_start, history)
    return _episode(key, traj, w, delay, length, *args)


def set_signal(
    key: jax.Array,
    table: SetTable,
    set_index: jax.Array,
    length: int,
    noise_sigma: float | jax.Array = 0.0,
    noise: str | jax.Array = "signal",
    fixed_phase: bool | jax.Array = False,
    noise_start: str | jax.Array = "window",
    history: jax.Array | None = None,
) -> Signal:
    """``signal`` for the parameter set ``table[set_index]``."""
    batch = batch_signal(
        key[None],
        table,
        jnp.asarray(set_index)[None],
        length,
        noise_sigma,
        noise,
        jnp.asarray(fixed_phase)[None],
        noise_start,
        None if history is None else jnp.asarray(history)[None],
    )
    return jax.tree_util.tree_map(lambda x: x[0], batch)


def batch_signal(
    keys: jax.Array,
    table: SetTable,
    set_index: jax.Array,
    length: int,
    noise_sigma: float | jax.Array = 0.0,
    noise: str | jax.Array = "signal",
    fixed_phase: jax.Array | None = None,
    noise_start: str | jax.Array = "window",
    history: jax.Array | None = None,
) -> Signal:
    """Signals for a batch of keys ``[B]`` and set indices ``[B]``: ``[B, T, 2]`` each.

    The noiseless trajectory of each set is computed once for the whole batch; episodes
    differ in their warm-up length (phase) and noise.  ``fixed_phase[B]`` (default all
    False) starts those episodes at the a1 maximum.  ``history[B, table.max_delay, 2]``
    (default None: each oscillator's own pre-history) is a carried delay line's content.
    """
    trajs = jax.vmap(lambda p, a: trajectory(p, a, WARMUP_MAX + length))(table.phi, table.alpha)
    ws = jax.vmap(weight_matrix)(table.phi, table.alpha)
    delays = jnp.asarray(table.delay)
    if fixed_phase is None:
        fixed_phase = jnp.zeros(keys.shape[:1], bool)

    def one(k, i, f, h=None):
        return _episode(
            k,
            trajs[i],
            ws[i],
            delays[i],
            length,
            noise_sigma,
            table.max_delay,
            noise,
            f,
            noise_start,
            h,
        )

    if history is None:
        return jax.vmap(one)(keys, set_index, fixed_phase)
    return jax.vmap(one)(keys, set_index, fixed_phase, history)

"""Fitness of CPG-RBFN controllers: signal, network and physics for a whole batch.

This is where the controller meets the environment (paper Sec. III.E, IV.C).  Every
evaluation draws, from its own key, its CPG parameter set (one of ``cpg_sets``, uniformly:
the alternating experiments; or the set the algorithm says the candidate keeps), its
warm-up phase (random; with ``start_phase="fixed"`` a new candidate starts at the a1
maximum), its noise (on the signal or in the oscillator state: ``noise_placement``; from
the delayed kernels' window or from the episode's first output: ``noise_start``) and
its Gymnasium reset state.  A batch of N flat parameter vectors becomes N episodes simulated in one
batched physics call.  Fitness is the episode return: higher is better.

The delayed kernels of an episode's first ``delay`` steps read (``delay_line``) the
oscillator's own pre-history (``history``, cpgjax's default) or a delay line carried by
the individual (``carried``, the authors' code): zeros for a new individual, the last
signal values of its previous episode for a survivor, passed as ``history[N, H, 2]``
(``H`` the CPG sets' largest delay; :func:`asked` returns it with an evaluation's
episodes, from the signals the evaluation uses; :func:`signal_tail` computes it again
from an ``Ask``).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

import cpgjax.lowering  # noqa: F401  (threefry unrolled, XLA_FLAGS set, before any program)
from cpgjax import cpg, physics, rbfn, traced
from cpgjax.fields import Checked, setting
from cpgjax.morphologies import HALF_CHEETAH

log = logging.getLogger(__name__)

START_PHASES = ("random", "fixed")
DELAY_LINES = ("history", "carried")


@dataclasses.dataclass(frozen=True)
class EvalConfig(Checked):
    """What one evaluation is: episode length, CPG sets, noise, network, physics, and the
    protocol switches the evaluation reads (:class:`cpgjax.config.Protocol` says which)."""

    steps: int = setting(1000, "episode length in env steps", low=1, high=1_000_000)
    cpg_sets: tuple[str, ...] = ("nominal",)
    noise_sigma: float = setting(0.0, "std of the CPG noise", low=0.0, high=10.0)
    network: rbfn.RBFNConfig = rbfn.RBFNConfig()
    backend: str = setting("mujoco", "the concrete physics backend", choices=tuple(physics.ENGINES))
    morph: physics.Morphology = HALF_CHEETAH
    noise_placement: str = setting("signal", "signal or state", choices=cpg.NOISE_PLACEMENTS)
    start_phase: str = setting("random", "a new candidate's start", choices=START_PHASES)
    engine: physics.EngineOptions = physics.EngineOptions()  # the backends' own settings
    noise_start: str = setting("window", "where the noise starts", choices=cpg.NOISE_STARTS)
    delay_line: str = setting("history", "what the delayed kernels start from", choices=DELAY_LINES)

    def check(self):
        cpg.set_table(self.cpg_sets)  # validates the names


class Outcome(NamedTuple):
    """Per-episode results of a batch."""

    ret: jax.Array  # [N] episode return (the fitness)
    velocity: jax.Array  # [N] mean forward velocity over the steps survived, m/s
    set_index: jax.Array  # [N] CPG set each episode ran on (index into cpg_sets)
    steps: jax.Array  # [N] steps survived (T unless the morphology terminates early)


def param_template(config: EvalConfig) -> rbfn.Params:
    """A parameter pytree of the right structure (zeros)."""
    return jax.tree_util.tree_map(jnp.zeros_like, rbfn.init(jax.random.key(0), config.network))


def dim(config: EvalConfig) -> int:
    """Length of the flat parameter vector (160 learned centres, 120 fixed)."""
    return rbfn.num_params(config.network)


def unravel(config: EvalConfig, theta: jax.Array) -> rbfn.Params:
    """Flat vector ``[D]`` to the network's parameter pytree."""
    _, un = ravel_pytree(param_template(config))
    return un(theta)


def ravel(params: rbfn.Params) -> jax.Array:
    """The network's parameter pytree to a flat vector ``[D]``."""
    return ravel_pytree(params)[0]


def init_theta(key: jax.Array, config: EvalConfig, clamp: bool = True) -> jax.Array:
    """Random flat parameters (the network's random init; ``clamp``: see :func:`rbfn.init`)."""
    return ravel(rbfn.init(key, config.network, clamp))


def project(config: EvalConfig, theta: jax.Array) -> jax.Array:
    """Clamp learned centres into the signal's range (flat vectors ``[..., D]``)."""
    flat = theta.reshape(-1, theta.shape[-1])
    out = jax.vmap(lambda t: ravel(rbfn.clip_centres(unravel(config, t))))(flat)
    return out.reshape(theta.shape)


class Episodes(NamedTuple):
    """The inputs of a batch of open-loop episodes."""

    actions: jax.Array  # [N, T, nu]
    qpos0: jax.Array  # [N, nq]
    qvel0: jax.Array  # [N, nv]
    set_index: jax.Array  # [N]


def history_length(config: EvalConfig) -> int:
    """``H``: the length of a carried delay line (the largest delay of the CPG sets)."""
    return cpg.set_table(config.cpg_sets).max_delay


def signals(
    config: EvalConfig,
    key: jax.Array,
    n: int,
    set_index: jax.Array | None = None,
    fresh: jax.Array | None = None,
    history: jax.Array | None = None,
    noise_sigma: jax.Array | None = None,
    flags: dict | None = None,
) -> tuple[cpg.Signal, jax.Array]:
    """The CPG signals ``[n, T, 2]`` of a batch's episodes and their set indices ``[n]``.

    What :func:`episodes` feeds the network, from the same ``key``; ``history[n, H, 2]``
    is each carried delay line (``delay_line="carried"`` only; None there: zeros);
    ``noise_sigma``: the noise's std as an input (default: the config's); ``flags``: the
    protocol switches ``noise``, ``noise_start`` and ``start_phase`` given as flags
    (:mod:`cpgjax.traced`) instead of the config's values.
    """
    flags = flags or {}
    k_set, k_sig, _ = jax.random.split(key, 3)
    table = cpg.set_table(config.cpg_sets)
    if set_index is None:
        set_index = jax.random.randint(k_set, (n,), 0, len(config.cpg_sets))
    fixed = traced.pick(
        flags.get("start_phase", config.start_phase == "fixed"),
        lambda: jnp.ones(n, bool) if fresh is None else jnp.asarray(fresh, bool),
        lambda: jnp.zeros(n, bool),
    )
    if config.delay_line == "carried":
        if history is None:
            history = jnp.zeros((n, table.max_delay, 2), jnp.float32)
    elif history is not None:
        raise ValueError("a delay-line history was given; allowed: only with delay_line=carried")
    sig = cpg.batch_signal(
        jax.random.split(k_sig, n),
        table,
        set_index,
        config.steps,
        config.noise_sigma if noise_sigma is None else noise_sigma,
        flags.get("noise", config.noise_placement),
        fixed,
        flags.get("noise_start", config.noise_start),
        history,
    )
    return sig, set_index


def _tail(config: EvalConfig, current: jax.Array, history: jax.Array | None) -> jax.Array:
    """The last ``H`` values of the signals ``current[N, T, 2]`` (most recent last),
    preceded by the line ``history`` (zeros if None) where the episode is shorter than ``H``."""
    n, h = current.shape[0], history_length(config)
    if config.steps >= h:
        return current[:, config.steps - h :]
    line = jnp.zeros((n, h, 2), current.dtype) if history is None else history
    return jnp.concatenate([line, current], axis=1)[:, -h:]


def signal_tail(config: EvalConfig, q) -> jax.Array:
    """The carried delay lines ``[N, H, 2]`` after the evaluation an ``Ask`` ``q`` asks for.

    The last ``H`` signal values the episode fed the network (most recent last), preceded
    by the line ``q.history`` (zeros if None) where the episode is shorter than ``H``;
    :func:`asked` returns the same lines from the evaluation's own signals.
    """
    sig, _ = signals(config, q.key, q.candidates.shape[0], q.set_index, q.fresh, q.history)
    return _tail(config, sig.current, q.history)


def _episodes(config, theta, key, set_index, fresh, history, noise_sigma, flags=None):
    n = theta.shape[0]
    _, _, k_reset = jax.random.split(key, 3)
    sig, set_index = signals(config, key, n, set_index, fresh, history, noise_sigma, flags)
    params = jax.vmap(lambda t: unravel(config, t))(theta)
    acts = jax.vmap(lambda p, s: rbfn.actions(p, s, config.network))(params, sig)
    qpos0, qvel0 = jax.vmap(lambda k: physics.reset_state(k, config.morph))(
        jax.random.split(k_reset, n)
    )
    return Episodes(acts, qpos0, qvel0, set_index), sig


def episodes(
    config: EvalConfig,
    theta: jax.Array,
    key: jax.Array,
    set_index: jax.Array | None = None,
    fresh: jax.Array | None = None,
    history: jax.Array | None = None,
    noise_sigma: jax.Array | None = None,
) -> Episodes:
    """Actions and initial states of ``theta[N, D]``'s episodes, fresh randomness from ``key``.

    ``set_index[N]`` forces the CPG set of each episode (by default it is drawn);
    ``fresh[N]`` marks the candidates never evaluated before (by default all), which start
    at the a1 maximum under ``start_phase="fixed"``; ``history[N, H, 2]``: the carried
    delay lines under ``delay_line="carried"`` (None: zeros, all new; see :func:`signals`).
    """
    return _episodes(config, theta, key, set_index, fresh, history, noise_sigma)[0]


def asked(config: EvalConfig, q, flags: dict | None = None):
    """The episodes an ``Ask`` ``q`` asks for, and the ask with the delay lines they leave
    (``q.tails``, under ``delay_line="carried"``: :func:`signal_tail` of the same signals,
    computed once); ``flags``: :func:`signals`'."""
    ep, sig = _episodes(config, q.candidates, q.key, q.set_index, q.fresh, q.history, None, flags)
    if config.delay_line == "carried":
        q = q._replace(tails=_tail(config, sig.current, q.history))
    return ep, q


def simulate(config: EvalConfig, ep: Episodes) -> Outcome:
    """Run a batch of episodes (of any configs sharing ``config``'s physics) in one call."""
    ret, terms = physics.episode_outcome(
        ep.actions,
        ep.qpos0,
        ep.qvel0,
        morph=config.morph,
        backend=config.backend,
        options=config.engine,
    )
    velocity = terms.disp / (terms.steps * config.morph.dt)
    return Outcome(ret, velocity, ep.set_index, terms.steps)


def rollout(
    config: EvalConfig,
    theta: jax.Array,
    key: jax.Array,
    set_index: jax.Array | None = None,
    fresh: jax.Array | None = None,
    history: jax.Array | None = None,
    noise_sigma: jax.Array | None = None,
) -> Outcome:
    """Simulate ``theta[N, D]``: one episode each (see :func:`episodes`)."""
    return simulate(config, episodes(config, theta, key, set_index, fresh, history, noise_sigma))


@functools.partial(jax.jit, static_argnums=0)
def _assessed(config: EvalConfig, theta, key, set_index, noise_sigma) -> Outcome:
    """:func:`assess`'s batch, compiled once per configuration and shape (sigma an input)."""
    return rollout(config, theta, key, set_index, noise_sigma=noise_sigma)


def _assess_layout(config: EvalConfig, seeds: int, episodes: int, sets: tuple[str, ...]):
    """:func:`assess`'s evaluation and the CPG set of each of its episodes ``[S * sets * E]``:
    trained policies at random phases, whatever the training protocol's start phase; one
    compiled program for every noise level (its sigma an input)."""
    ec = dataclasses.replace(config, cpg_sets=sets, noise_sigma=0.0, start_phase="random")
    n = len(sets)
    idx = jnp.broadcast_to(jnp.arange(n)[None, :, None], (seeds, n, episodes)).reshape(-1)
    return ec, idx


def compile_assess(config: EvalConfig, seeds: int, *, episodes: int = 5,
                   sets: tuple[str, ...] = cpg.SET_NAMES) -> None:  # fmt: skip
    """Compile :func:`assess`'s program for ``seeds`` policies ahead of the call, which then
    finds it compiled (the trainer runs this beside its own compile: a second core)."""
    ec, idx = _assess_layout(config, seeds, episodes, sets)
    if (ec, idx.shape) in _compiled:
        return
    _compiled.add((ec, idx.shape))
    theta = jax.ShapeDtypeStruct((idx.shape[0], dim(ec)), jnp.float32)
    _assessed.lower(ec, theta, jax.random.key(0), idx, jnp.float32(0.0)).compile()


_compiled: set = set()
"""The (evaluation, layout) pairs :func:`assess` compiled or began to (not compiled twice)."""


def compile_assess_beside(configs, seeds: int, episodes: int) -> threading.Thread:
    """:func:`compile_assess` of every distinct configuration, in a daemon thread (a failure
    is left to :func:`assess` itself to report, where it would happen anyway)."""

    def work():
        for c in dict.fromkeys(configs):
            try:
                compile_assess(c, seeds, episodes=episodes)
            except Exception as e:  # noqa: BLE001 - assess raises it where it matters
                log.debug("final evaluation not compiled ahead: %s", e)
                return

    thread = threading.Thread(target=work, name="cpgjax-compile-assess", daemon=True)
    thread.start()
    return thread


NOISE_LEVELS = (0.0, 0.05)
"""The noise levels of the final evaluation (:func:`assess`)."""


def assess_env_steps(config: EvalConfig, seeds: int, episodes: int = 5) -> int:
    """Env steps of :func:`assess` for ``seeds`` policies (every CPG set and noise level)."""
    return seeds * len(cpg.SET_NAMES) * episodes * len(NOISE_LEVELS) * config.steps


def assess(
    config: EvalConfig,
    thetas: jax.Array,
    key: jax.Array,
    *,
    episodes: int = 5,
    noise_levels: tuple[float, ...] = NOISE_LEVELS,
    sets: tuple[str, ...] = cpg.SET_NAMES,
) -> list[dict]:
    """Evaluate trained policies ``thetas[S, D]`` on every CPG set and noise level.

    Each (policy, set) pair runs ``episodes`` episodes with fresh warm-up, noise and
    reset; one batched physics call per noise level.  Returns one row per (set, noise):
    mean return and mean forward velocity over seeds and episodes, and per-seed means.
    """
    s, d = thetas.shape
    rows = []
    ec, idx = _assess_layout(config, s, episodes, sets)
    _compiled.add((ec, idx.shape))
    n_sets = len(sets)
    theta = jnp.broadcast_to(thetas[:, None, None], (s, n_sets, episodes, d)).reshape(-1, d)
    for j, sigma in enumerate(noise_levels):
        dataclasses.replace(ec, noise_sigma=float(sigma))  # the config's rule for a level
        out = _assessed(ec, theta, jax.random.fold_in(key, j), idx, jnp.float32(sigma))
        ret = jnp.reshape(out.ret, (s, n_sets, episodes))
        vel = jnp.reshape(out.velocity, (s, n_sets, episodes))
        for i, name in enumerate(sets):
            rows.append(
                {
                    "cpg_set": name,
                    "noise_sigma": float(sigma),
                    "mean_return": float(jnp.nanmean(ret[:, i])),
                    "mean_velocity": float(jnp.nanmean(vel[:, i])),
                    "per_seed_return": [float(x) for x in jnp.nanmean(ret[:, i], axis=-1)],
                    "per_seed_velocity": [float(x) for x in jnp.nanmean(vel[:, i], axis=-1)],
                }
            )
    return rows

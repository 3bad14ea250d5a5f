"""Physics backends: open-loop episode returns of a MuJoCo locomotion model.

A :class:`Morphology` names a MuJoCo model and the Gymnasium-style forward-locomotion
reward around it: per step ``forward_weight * dx/dt + healthy_reward * healthy -
ctrl_cost_weight * |a|^2 - contact_cost_weight * |clip(cfrc_ext)|^2``, and, where it
terminates when unhealthy, the episode ends at the first unhealthy step (that step still
counts, without its healthy reward), as Gymnasium's ``env.step`` does.

No backend keeps the trajectory.  Each returns per episode the :class:`Terms` the
return is made of: the forward displacement up to the last counted step, the sum of
squared actions, the counted and the healthy steps, and the summed contact term.  For a
morphology without per-step terms (Half Cheetah) these need only the final x; the
others are accumulated inside the simulation loop (mjx, warp) or from the C engine's
per-chunk state buffer.

Three backends compute :func:`episode_return`, all callable from inside ``jax.jit``,
``jax.vmap`` and ``lax.scan`` (one call simulates the whole batch, also under vmap):

- ``"mujoco"``: MuJoCo's C engine, ``mujoco.rollout`` on every core, behind
  ``jax.pure_callback``;
- ``"warp"``: MuJoCo Warp (MJWarp), MuJoCo's GPU engine for many parallel worlds, one
  XLA FFI call per batch of whole episodes (needs ``warp-lang``; runs slowly on a CPU);
- ``"mjx"``: MJX's pure-JAX implementation (GPUs and TPUs; latency-bound on this model);
- ``"auto"``: what was measured fastest on such a host (:func:`choose_backend`): ``warp``
  on a CUDA device when warp-lang imports, else the C engine on the host's cores.

Another morphology is another :class:`Morphology`; nothing above this layer changes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
import logging
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco

from cpgjax._checks import check_finite, check_shape
from cpgjax.fields import Checked, setting

log = logging.getLogger(__name__)

WARP_GRAPHS = ("step", "episode", "none")
WARP_DETERMINISM = ("none", "contacts", "constraint", "atomics", "all")
"""MuJoCo Warp's determinism bits (``opt.deterministic``): none, one of them, or all."""


@dataclasses.dataclass(frozen=True)
class MJXOptions(Checked):
    """``mjx`` speed settings.  ``unroll`` and ``while_linesearch`` keep the dynamics identical;
    ``iterations`` / ``ls_iterations`` below the model's change results slightly."""

    unroll: int = setting(
        1, "mjx only: unroll of the scan over environment steps", low=1, high=1000
    )
    iterations: int | None = setting(
        None,
        "mjx only: cap on the constraint solver's iterations (the model's: 100)",
        low=1,
        high=10_000,
    )
    ls_iterations: int | None = setting(
        None,
        "mjx only: line-search iterations per solver iteration (the model's: 50); "
        "fewer are much faster on a GPU and change results slightly (benchmarks/README.md)",
        low=1,
        high=10_000,
    )
    while_linesearch: bool = setting(
        True, "mjx only: the line search as a while_loop (same results, fewer steps)"
    )


@dataclasses.dataclass(frozen=True)
class WarpOptions(Checked):
    """How ``warp`` launches the episodes (captured graphs, on a GPU and on a CPU), and
    whether it runs them deterministically (no change to the numbers on a CPU)."""

    graph: str = setting(
        "step",
        "warp only: one captured graph per env step (step) or per episode (episode), or none "
        "(each kernel launched from Python); results are the same",
        choices=WARP_GRAPHS,
        numbers=False,
    )
    deterministic: str = setting(
        "none",
        "warp only: MuJoCo Warp's deterministic execution on a GPU (contacts: stable contact "
        "order; constraint: canonical constraint rows; atomics: order-invariant sums; all), "
        "so that two identical runs are identical; slower; on a CPU the same numbers either way",
        choices=WARP_DETERMINISM,
    )


@dataclasses.dataclass(frozen=True)
class EngineOptions(Checked):
    """Per-backend settings, part of an evaluation's configuration (no process-wide state)."""

    mjx: MJXOptions = setting(MJXOptions(), "MJX's settings")
    warp: WarpOptions = setting(WarpOptions(), "MuJoCo Warp's settings")


@dataclasses.dataclass(frozen=True)
class Bound:
    """``low < qpos[index] < high`` (``<=`` when ``inclusive``): one healthy condition."""

    index: int
    low: float
    high: float
    inclusive: bool = False


RESET_QVEL = ("normal", "uniform")


@dataclasses.dataclass(frozen=True)
class Morphology:
    """A MuJoCo model, its forward-locomotion reward, termination and reset distribution."""

    name: str
    xml_path: str
    frame_skip: int
    ctrl_cost_weight: float
    forward_reward_weight: float = 1.0
    reset_noise_scale: float = 0.1
    x_index: int = 0  # qpos entry whose displacement is rewarded
    gym_id: str = ""  # Gymnasium's environment of the same model and reward
    reset_qvel: str = "normal"  # qvel0 + s N(0, 1), or + U(-s, s)
    healthy_reward: float = 0.0
    healthy_bounds: tuple[Bound, ...] = ()  # healthy: every bound holds ...
    healthy_finite: bool = False  # ... and (if set) qpos and qvel are finite
    terminate_when_unhealthy: bool = False
    contact_cost_weight: float = 0.0
    contact_force_range: tuple[float, float] = (-1.0, 1.0)
    # x read from this body's xpos as Gymnasium reads it after mj_step (None: qpos[x_index]);
    # after a Runge-Kutta step that is the position of its last stage, not the new qpos
    x_body: int | None = None
    delayed_outputs: tuple[int, ...] = ()  # actuators driven half a CPG period later

    def __post_init__(self):
        if self.reset_qvel not in RESET_QVEL:
            raise ValueError(
                f"reset_qvel={self.reset_qvel!r} is unknown; allowed: {', '.join(RESET_QVEL)}"
            )
        if self.frame_skip < 1:
            raise ValueError(f"frame_skip={self.frame_skip} is out of range; allowed: >= 1")

    @property
    def per_step(self) -> bool:
        """Whether the return needs more than the final x (health or contact terms)."""
        return bool(self.healthy_bounds or self.healthy_finite or self.contact_cost_weight)

    def healthy(self, qpos, qvel, xp=jnp):
        """Healthy flags of states ``qpos [..., nq]``, ``qvel [..., nv]`` (NumPy or JAX)."""
        ok = xp.ones(qpos.shape[:-1], bool)
        for b in self.healthy_bounds:
            q = qpos[..., b.index]
            ok = ok & ((b.low <= q) & (q <= b.high) if b.inclusive else (b.low < q) & (q < b.high))
        if self.healthy_finite:
            ok = ok & xp.all(xp.isfinite(qpos), axis=-1) & xp.all(xp.isfinite(qvel), axis=-1)
        return ok

    def contact_term(self, cfrc_ext, xp=jnp):
        """``sum(clip(cfrc_ext, range)^2)`` over bodies and components ``[..., nbody, 6]``."""
        lo, hi = self.contact_force_range
        return xp.sum(xp.square(xp.clip(cfrc_ext, lo, hi)), axis=(-2, -1))

    def model(self) -> mujoco.MjModel:
        """The compiled model (cached; compile warnings go to the log, not the terminal)."""
        return _load_model(self.xml_path)

    @property
    def dt(self) -> float:
        """Seconds of simulated time per environment step."""
        return self.model().opt.timestep * self.frame_skip

    @property
    def sizes(self) -> tuple[int, int, int]:
        """``(nq, nv, nu)`` of the model."""
        m = self.model()
        return m.nq, m.nv, m.nu


@functools.cache
def _load_model(xml_path: str) -> mujoco.MjModel:
    with captured_warnings() as captured:
        model = mujoco.MjModel.from_xml_path(xml_path)
    for line in captured():
        log.info("mujoco: %s", line)
    return model


@contextlib.contextmanager
def captured_warnings():
    """Route MuJoCo's warnings (e.g. the compiler's deprecation notes) to a list.

    Without this MuJoCo prints them and appends them to ``MUJOCO_LOG.TXT`` in the
    working directory.  Yields a function returning the captured messages.
    """
    lines: list[str] = []
    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lines.append)
    try:
        yield lambda: lines
    finally:
        mujoco.set_mju_user_warning(old)


@dataclasses.dataclass(frozen=True)
class Engine:
    """One physics backend: where it lives and how it runs."""

    name: str
    module: str  # the module with ``terms(actions, qpos0, qvel0, morph, options) -> Terms``
    host_callback: bool  # one host call per batch (its runs use one device; no sharding)
    what: str


ENGINES: dict[str, Engine] = {
    e.name: e
    for e in (
        Engine("mujoco", "cpgjax.physics.mujoco_c", True, "MuJoCo C on the host's cores"),
        Engine("warp", "cpgjax.physics.warp", True, "MuJoCo Warp, GPU"),
        Engine("mjx", "cpgjax.physics.mjx", False, "MJX's JAX implementation"),
    )
}
"""The concrete backends by name; ``auto`` (:func:`resolve`) picks one of them once per run."""

BACKENDS = ("auto", *ENGINES)


def engine(name: str):
    """The module of the concrete backend ``name``; ``auto`` is :func:`resolve`'s choice for
    this host (ValueError for an unknown name)."""
    if name == "auto":
        name = resolve("auto")[0]
    if name not in ENGINES:
        raise ValueError(
            f"backend {name!r} is not a concrete backend; allowed: {', '.join(ENGINES)}"
        )
    return importlib.import_module(ENGINES[name].module)


from cpgjax.physics.gaps import fallback as fallback  # noqa: E402
from cpgjax.physics.gaps import gpu_engine_gaps as gpu_engine_gaps  # noqa: E402
from cpgjax.physics.gaps import refuse_gpu_gaps as refuse_gpu_gaps  # noqa: E402


@functools.cache
def _warp_importable() -> bool:
    try:
        from cpgjax.physics import warp  # noqa: F401
    except ImportError:
        return False
    return True


def choose_backend(platform: str | None = None, warp_importable=None) -> tuple[str, str]:
    """``(backend, reason)`` that ``auto`` picks on this host (arguments: for tests).

    On one H200 host (benchmarks/README.md) MJWarp ran the trainer's batch 12x faster
    than MJX's JAX implementation, and the host's C engine 7x faster; MJX is never
    chosen on its own.
    """
    platform = platform or jax.default_backend()
    if platform == "gpu" or platform == "cuda":
        if (warp_importable or _warp_importable)():
            return "warp", "a CUDA device and warp-lang: MuJoCo Warp is the fastest engine there"
        return "mujoco", (
            "a CUDA device but no warp-lang (pip install 'cpgjax[cuda]'): the C engine on "
            "the host's cores beats MJX's JAX implementation"
        )
    if platform == "cpu":
        return "mujoco", "no accelerator: MuJoCo's C engine on every core"
    return "mjx", f"a {platform} device: MJX's JAX implementation is the engine that runs there"


def resolve(backend: str) -> tuple[str, str]:
    """``(concrete backend, reason)`` of a backend name; ``auto``: :func:`choose_backend`.

    A run calls this once, when its configuration is built; everything below takes the
    concrete name.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "auto":
        return choose_backend()
    if backend == "warp" and not _warp_importable():
        raise ValueError(
            "backend 'warp' needs the warp-lang package (pip install 'cpgjax[cuda]'); "
            "allowed without it: auto, mujoco, mjx"
        )
    return backend, "asked for"


def reset_state(key: jax.Array, morph: Morphology) -> tuple[jax.Array, jax.Array]:
    """Gymnasium's reset: ``qpos0 + U(-s, s)``, ``qvel0 + s N(0, 1)`` (or ``+ U(-s, s)``)."""
    m = morph.model()
    kp, kv = jax.random.split(key)
    s = morph.reset_noise_scale
    qpos = jnp.asarray(m.qpos0) + jax.random.uniform(kp, (m.nq,), minval=-s, maxval=s)
    if morph.reset_qvel == "uniform":
        qvel = jax.random.uniform(kv, (m.nv,), minval=-s, maxval=s)
    else:
        qvel = s * jax.random.normal(kv, (m.nv,))
    return qpos.astype(jnp.result_type(float)), qvel.astype(jnp.result_type(float))


class Terms(NamedTuple):
    """What a backend returns per episode ``[B]``; the return is made of these."""

    disp: jax.Array  # forward displacement up to the last counted step (NaN: diverged)
    ctrl: jax.Array  # sum of squared actions over the counted steps
    steps: jax.Array  # steps counted: T, or the first unhealthy one where it terminates
    healthy: jax.Array  # counted steps that ended healthy
    contact: jax.Array  # sum over the counted steps of Morphology.contact_term


def counted_terms(disp, actions, morph: Morphology, steps=None, healthy=None, contact=None):
    """:class:`Terms` from a backend's per-episode ``disp`` (and, for a morphology with
    per-step terms, its counted ``steps``, ``healthy`` steps and ``contact`` sum): the
    squared actions are summed over the counted steps."""
    dtype = disp.dtype
    sq = actions.astype(dtype) ** 2
    if not morph.per_step:
        zero, every = jnp.zeros_like(disp), jnp.full_like(disp, sq.shape[-2])
        return Terms(disp, jnp.sum(sq, axis=(-2, -1)), every, zero, zero)
    counted = jnp.arange(sq.shape[-2]) < steps[:, None]
    ctrl = jnp.sum(jnp.where(counted[..., None], sq, 0.0), axis=(-2, -1))
    return Terms(disp, ctrl, steps, healthy, contact)


def episode_reward(terms: Terms, morph: Morphology) -> jax.Array:
    """The episode return from its :class:`Terms`."""
    ret = morph.forward_reward_weight * terms.disp / morph.dt - morph.ctrl_cost_weight * terms.ctrl
    if morph.healthy_reward:
        ret = ret + morph.healthy_reward * terms.healthy
    if morph.contact_cost_weight:
        ret = ret - morph.contact_cost_weight * terms.contact
    return ret


def episode_terms(
    actions: jax.Array,
    qpos0: jax.Array,
    qvel0: jax.Array,
    *,
    morph: Morphology,
    backend: str = "mujoco",
    options: EngineOptions = EngineOptions(),
) -> Terms:
    """The :class:`Terms` of open-loop episodes ``actions [B, T, nu]`` from ``(qpos0, qvel0)``.

    A diverged simulation comes back as a NaN displacement, never as a finite number.
    """
    nq, nv, nu = morph.sizes
    check_shape("actions", actions, (None, None, nu))
    b = actions.shape[0]
    check_shape("qpos0", qpos0, (b, nq))
    check_shape("qvel0", qvel0, (b, nv))
    check_finite("actions", actions)
    check_finite("qpos0", qpos0)
    check_finite("qvel0", qvel0)
    return engine(backend).terms(actions, qpos0, qvel0, morph, options)


def episode_outcome(
    actions: jax.Array,
    qpos0: jax.Array,
    qvel0: jax.Array,
    *,
    morph: Morphology,
    backend: str = "mujoco",
    options: EngineOptions = EngineOptions(),
) -> tuple[jax.Array, Terms]:
    """``(return [B], Terms)`` of open-loop episodes ``[B, T, nu]`` (see :func:`episode_terms`)."""
    terms = episode_terms(actions, qpos0, qvel0, morph=morph, backend=backend, options=options)
    return episode_reward(terms, morph), terms


def episode_return(
    actions: jax.Array,
    qpos0: jax.Array,
    qvel0: jax.Array,
    *,
    morph: Morphology,
    backend: str = "mujoco",
    options: EngineOptions = EngineOptions(),
) -> jax.Array:
    """Sum over T steps of the reward from ``(qpos0, qvel0)``: ``[B, T, nu] -> [B]``.

    A diverged simulation comes back as NaN, never as a finite number.
    """
    return episode_outcome(actions, qpos0, qvel0, morph=morph, backend=backend, options=options)[0]

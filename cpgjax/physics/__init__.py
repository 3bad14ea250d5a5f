"""Physics backends: open-loop episode returns of a MuJoCo locomotion model.

A :class:`Morphology` names a MuJoCo model and the Gymnasium-style forward-locomotion
reward around it (``forward_weight * dx/dt - ctrl_cost_weight * |a|^2`` per step, no
early termination).  For an open-loop controller the return only needs the final x
position and the actions, so no backend keeps per-step data.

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
import logging

import jax
import jax.numpy as jnp
import mujoco

from cpgjax._checks import check_finite, check_shape

log = logging.getLogger(__name__)

BACKENDS = ("auto", "mujoco", "warp", "mjx")


@dataclasses.dataclass(frozen=True)
class Morphology:
    """A MuJoCo model and its forward-locomotion reward and reset distribution."""

    name: str
    xml_path: str
    frame_skip: int
    ctrl_cost_weight: float
    forward_reward_weight: float = 1.0
    reset_noise_scale: float = 0.1
    x_index: int = 0  # qpos entry whose displacement is rewarded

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


def resolve_backend(backend: str) -> str:
    """The concrete backend of a backend name (``auto``: :func:`choose_backend`)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "auto":
        return choose_backend()[0]
    if backend == "warp" and not _warp_importable():
        raise ValueError(
            "backend 'warp' needs the warp-lang package (pip install 'cpgjax[cuda]'); "
            "allowed without it: auto, mujoco, mjx"
        )
    return backend


def reset_state(key: jax.Array, morph: Morphology) -> tuple[jax.Array, jax.Array]:
    """Gymnasium's reset: ``qpos0 + U(-s, s)``, ``qvel0 + s N(0, 1)`` with s the noise scale."""
    m = morph.model()
    kp, kv = jax.random.split(key)
    s = morph.reset_noise_scale
    qpos = jnp.asarray(m.qpos0) + jax.random.uniform(kp, (m.nq,), minval=-s, maxval=s)
    qvel = s * jax.random.normal(kv, (m.nv,))
    return qpos.astype(jnp.result_type(float)), qvel.astype(jnp.result_type(float))


def episode_outcome(
    actions: jax.Array,
    qpos0: jax.Array,
    qvel0: jax.Array,
    *,
    morph: Morphology,
    backend: str = "auto",
) -> tuple[jax.Array, jax.Array]:
    """``(return [B], forward displacement [B])`` of open-loop episodes ``[B, T, nu]``.

    The return is the sum over T steps of the reward from ``(qpos0, qvel0)``.  A diverged
    simulation comes back as NaN, never as a finite number.
    """
    nq, nv, nu = morph.sizes
    check_shape("actions", actions, (None, None, nu))
    b = actions.shape[0]
    check_shape("qpos0", qpos0, (b, nq))
    check_shape("qvel0", qvel0, (b, nv))
    check_finite("actions", actions)
    check_finite("qpos0", qpos0)
    check_finite("qvel0", qvel0)
    name = resolve_backend(backend)
    if name == "mujoco":
        from cpgjax.physics import mujoco_c as impl
    elif name == "warp":
        from cpgjax.physics import warp as impl
    else:
        from cpgjax.physics import mjx as impl
    disp, ctrl = impl.displacement_and_ctrl(actions, qpos0, qvel0, morph)
    ret = morph.forward_reward_weight * disp / morph.dt - morph.ctrl_cost_weight * ctrl
    return ret, disp


def episode_return(
    actions: jax.Array,
    qpos0: jax.Array,
    qvel0: jax.Array,
    *,
    morph: Morphology,
    backend: str = "auto",
) -> jax.Array:
    """Sum over T steps of the reward from ``(qpos0, qvel0)``: ``[B, T, nu] -> [B]``.

    A diverged simulation comes back as NaN, never as a finite number.
    """
    return episode_outcome(actions, qpos0, qvel0, morph=morph, backend=backend)[0]

"""The ``mjx`` backend: pure-JAX physics on mujoco-mjx, for GPUs and TPUs.

Each episode is a ``lax.scan`` over environment steps, each ``frame_skip`` MJX steps;
only the final MJX data is kept (no per-step stacking).  Batches are ``vmap``-ed, so
the same code runs a population, or many seeds' populations, on one device.

A simulation that produces a non-finite position or velocity returns NaN.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io

import jax
import jax.numpy as jnp

from cpgjax.physics import Morphology

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints when the optional warp is absent
    from mujoco import mjx


@dataclasses.dataclass(frozen=True)
class MJXOptions:
    """Speed settings.  Only ``unroll`` keeps the dynamics identical to the C model."""

    unroll: int = 1  # unroll of the scan over environment steps
    iterations: int | None = None  # solver iterations (None: the model's own)
    ls_iterations: int | None = None  # line-search iterations (None: the model's own)


OPTIONS = MJXOptions()


def set_options(options: MJXOptions) -> None:
    """Set the process-wide MJX speed options (benchmarks use this)."""
    global OPTIONS
    OPTIONS = options


@functools.cache
def _put_model(morph: Morphology, x64: bool, iterations, ls_iterations):
    m = morph.model()
    if iterations is not None or ls_iterations is not None:
        import copy

        m = copy.copy(m)
        if iterations is not None:
            m.opt.iterations = iterations
        if ls_iterations is not None:
            m.opt.ls_iterations = ls_iterations
    with jax.ensure_compile_time_eval():  # cached: must hold arrays, never tracers
        return mjx.put_model(m, impl="jax")


def model(morph: Morphology):
    """The MJX model of a morphology under the current options and precision."""
    o = OPTIONS
    return _put_model(morph, bool(jax.config.jax_enable_x64), o.iterations, o.ls_iterations)


def final_x(actions: jax.Array, qpos0: jax.Array, qvel0: jax.Array, morph: Morphology) -> jax.Array:
    """Final x position ``[B]`` of each open-loop episode."""
    mx = model(morph)
    fs, xi, unroll = morph.frame_skip, morph.x_index, OPTIONS.unroll
    dtype = jnp.result_type(float)

    def one(a, qpos, qvel):
        d = mjx.make_data(mx).replace(qpos=qpos.astype(dtype), qvel=qvel.astype(dtype))

        def env_step(d, a_t):
            d = d.replace(ctrl=a_t.astype(dtype))
            d = jax.lax.fori_loop(0, fs, lambda _, d: mjx.step(mx, d), d)
            return d, None

        d, _ = jax.lax.scan(env_step, d, a, unroll=unroll)
        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        return jnp.where(finite, d.qpos[xi], jnp.nan)

    return jax.vmap(one)(actions, qpos0, qvel0)


def displacement_and_ctrl(actions, qpos0, qvel0, morph: Morphology):
    """``(forward displacement [B], sum of squared actions [B])``."""
    x = final_x(actions, qpos0, qvel0, morph)
    ctrl = jnp.sum(actions.astype(x.dtype) ** 2, axis=(-2, -1))
    return x - qpos0[..., morph.x_index].astype(x.dtype), ctrl

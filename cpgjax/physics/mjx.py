"""The ``mjx`` backend: pure-JAX physics on mujoco-mjx, for GPUs and TPUs.

Each episode is a ``lax.scan`` over environment steps, each ``frame_skip`` MJX steps;
only the final MJX data is kept (no per-step stacking).  Batches are ``vmap``-ed, so
the same code runs a population, or many seeds' populations, on one device.

MJX's line search is a fixed-length ``lax.scan`` over a ``lax.cond``
(``_while_loop_scan`` in ``mujoco/mjx/_src/solver.py``); under ``vmap`` the cond becomes
a select, so every one of its ``ls_iterations`` runs at every solver iteration.  While
this backend traces MJX it swaps that helper for a ``lax.while_loop`` with the same
condition and cap: the same function, bit for bit (a test checks), without the idle
iterations.  The swap is made only on the mujoco-mjx versions it was tested on.

A simulation that produces a non-finite position or velocity returns NaN.
A model whose physics MJX computes otherwise than MuJoCo C (Ant) is refused
(:func:`cpgjax.physics.gpu_engine_gaps`).
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import io
import logging

import jax
import jax.numpy as jnp

from cpgjax.physics import (
    EngineOptions,
    MJXOptions,
    Morphology,
    counted_terms,
    refuse_gpu_gaps,
)

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints when the optional warp is absent
    from mujoco import mjx
    from mujoco.mjx._src import solver as _mjx_solver

log = logging.getLogger(__name__)

LINESEARCH_TESTED = ("3.17.0", "4.1.0")
"""mujoco-mjx versions whose line search the ``while_loop`` swap was checked against."""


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


def _while_loop_capped(cond_fun, body_fun, init_val, max_iter):
    """``_while_loop_scan``'s function as a ``lax.while_loop``: same steps, no idle ones."""

    def cond(carry):
        i, val = carry
        return (i < max_iter) & cond_fun(val)

    def body(carry):
        i, val = carry
        return i + 1, body_fun(val)

    return jax.lax.while_loop(cond, body, (jnp.int32(0), init_val))[1]


def _mjx_version() -> str:
    try:
        return importlib.metadata.version("mujoco-mjx")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def linesearch_swap_supported() -> bool:
    """Whether this mujoco-mjx is one the swap was tested on (warns once otherwise)."""
    version = _mjx_version()
    ok = version in LINESEARCH_TESTED and hasattr(_mjx_solver, "_while_loop_scan")
    if not ok:
        log.warning(
            "mujoco-mjx %s is not one the line-search speed-up was tested on (%s): "
            "MJX runs its own line search, unchanged and slower",
            version,
            ", ".join(LINESEARCH_TESTED),
        )
    return ok


@contextlib.contextmanager
def while_linesearch(enabled: bool = True):
    """While tracing inside this block, MJX's line search is a ``lax.while_loop``."""
    if not (enabled and linesearch_swap_supported()):
        yield
        return
    original = _mjx_solver._while_loop_scan
    _mjx_solver._while_loop_scan = _while_loop_capped
    try:
        yield
    finally:
        _mjx_solver._while_loop_scan = original


def model(morph: Morphology, options: MJXOptions = MJXOptions()):
    """The MJX model of a morphology under ``options`` and the current precision.

    ValueError for a model MJX computes otherwise than MuJoCo C (Ant: see
    :func:`cpgjax.physics.gpu_engine_gaps`).
    """
    refuse_gpu_gaps(morph, "mjx")
    o = options
    return _put_model(morph, bool(jax.config.jax_enable_x64), o.iterations, o.ls_iterations)


def _episode(mx, morph: Morphology, options: MJXOptions, a, qpos, qvel):
    """One episode's ``(x, steps, healthy, contact, ok)``, accumulated step by step."""
    fs, xi = morph.frame_skip, morph.x_index
    dtype = jnp.result_type(float)
    d = mjx.make_data(mx).replace(qpos=qpos.astype(dtype), qvel=qvel.astype(dtype))
    zero = jnp.zeros((), dtype)
    # carry: data, alive, steps, healthy steps, contact sum, x at the last counted step
    init = (d, jnp.bool_(True), zero, zero, zero, d.qpos[xi])

    def env_step(carry, a_t):
        d, alive, steps, healthy, contact, x = carry
        d = d.replace(ctrl=a_t.astype(dtype))
        d = jax.lax.fori_loop(0, fs, lambda _, d: mjx.step(mx, d), d)
        if not morph.per_step:
            return (d, alive, steps + 1, healthy, contact, d.qpos[xi]), None
        ok = morph.healthy(d.qpos, d.qvel)
        c = zero
        if morph.contact_cost_weight:
            c = morph.contact_term(mjx.rne_postconstraint(mx, d).cfrc_ext)
        x_now = d.qpos[xi] if morph.x_body is None else d.xpos[morph.x_body, xi]
        live = alive.astype(dtype)
        new = (
            d,
            alive & (ok | (not morph.terminate_when_unhealthy)),
            steps + live,
            healthy + live * ok.astype(dtype),
            contact + live * c,
            jnp.where(alive, x_now, x),
        )
        return new, None

    with while_linesearch(options.while_linesearch):
        (d, _, steps, healthy, contact, x), _ = jax.lax.scan(
            env_step, init, a, unroll=options.unroll
        )
    finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
    if morph.terminate_when_unhealthy:  # what happens after the end does not count
        finite = jnp.isfinite(x)
    return jnp.where(finite, x, jnp.nan), steps, healthy, contact


def final_x(
    actions: jax.Array,
    qpos0: jax.Array,
    qvel0: jax.Array,
    morph: Morphology,
    options: MJXOptions = MJXOptions(),
) -> jax.Array:
    """x at the last counted step ``[B]`` of each open-loop episode (NaN: diverged)."""
    mx = model(morph, options)
    return jax.vmap(lambda a, p, v: _episode(mx, morph, options, a, p, v)[0])(actions, qpos0, qvel0)


def terms(actions, qpos0, qvel0, morph: Morphology, options: EngineOptions = EngineOptions()):
    """The :class:`~cpgjax.physics.Terms` of a batch of episodes."""
    mx = model(morph, options.mjx)
    x, steps, healthy, contact = jax.vmap(
        lambda a, p, v: _episode(mx, morph, options.mjx, a, p, v)
    )(actions, qpos0, qvel0)
    disp = x - qpos0[..., morph.x_index].astype(x.dtype)
    return counted_terms(disp, actions, morph, steps, healthy, contact)

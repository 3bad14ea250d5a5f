"""The ``warp`` backend: MuJoCo Warp (MJWarp), many worlds per kernel, for GPUs.

MJWarp is MuJoCo's own engine for large batches of parallel worlds.  This backend
drives it directly, not through MJX's per-step wrapper: one XLA FFI call
(``warp.jax_callable``) simulates a whole batch of open-loop episodes and returns only
each episode's final x and its overflow flags.  Inside the call the MJWarp data of
every world stays on the device, owned by this module (:class:`Episodes`, one per
batch size, episode length and device):

1. the inputs are copied into its staging buffers and each world is reset to its
   ``(qpos0, qvel0)`` (time, warm start, activations and controls zeroed);
2. each environment step sets ``ctrl`` from the staged actions and runs ``frame_skip``
   MJWarp steps; this environment step is one captured graph (``graph="step"``,
   launched T times), or the whole episode is one graph with a device-side loop
   (``graph="episode"``, a conditional graph node): a CUDA graph on a GPU, Warp's
   recorded launch stream replayed in C++ on a CPU (same kernels, same numbers; without
   it each of the ~400 kernel launches of a step costs Python time: ``graph="none"``);
3. a final kernel writes x, or NaN for a world whose state is not finite or whose
   contact or constraint buffers overflowed.

Warp computes in float32.  Contact and constraint buffers are sized from the model
(:func:`buffer_sizes`); an overflow, which MJWarp records per world, turns that
episode into NaN and logs a warning once, so the physics never silently differs from
the C engine's.  Under ``vmap`` (over seeds, say) the call receives the whole batch,
as the C engine's callback does.  A model whose physics MJWarp computes otherwise than
the C engine (Ant, before mujoco-mjx 4.1) is refused before anything is allocated
(:func:`cpgjax.physics.gpu_engine_gaps`).
"""

import contextlib
import functools
import io
import logging
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import warp as wp

from cpgjax.physics import (
    Bound,
    EngineOptions,
    Morphology,
    WarpOptions,
    counted_terms,
    refuse_gpu_gaps,
)

wp.config.quiet = True  # no start-up banner or per-module load timings on the terminal
wp.config.log_level = wp.LOG_WARNING

with contextlib.redirect_stdout(io.StringIO()):
    import mujoco.mjx.third_party.mujoco_warp as mjw
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

log = logging.getLogger(__name__)


# Contacts a primitive pair can produce at most (MuJoCo's collision functions), keyed by
# the sorted pair of geom types; anything else gets MuJoCo's per-pair cap.
_G = mujoco.mjtGeom
_PAIR_CONTACTS = {
    (_G.mjGEOM_PLANE, _G.mjGEOM_SPHERE): 1,
    (_G.mjGEOM_PLANE, _G.mjGEOM_CAPSULE): 2,
    (_G.mjGEOM_PLANE, _G.mjGEOM_ELLIPSOID): 1,
    (_G.mjGEOM_PLANE, _G.mjGEOM_CYLINDER): 4,
    (_G.mjGEOM_PLANE, _G.mjGEOM_BOX): 4,
    (_G.mjGEOM_SPHERE, _G.mjGEOM_SPHERE): 1,
    (_G.mjGEOM_SPHERE, _G.mjGEOM_CAPSULE): 1,
    (_G.mjGEOM_CAPSULE, _G.mjGEOM_CAPSULE): 2,
}
_MAX_PAIR_CONTACTS = 50  # mjMAXCONPAIR


def _colliding_pairs(m: mujoco.MjModel) -> list[tuple[int, int]]:
    """Geom pairs MuJoCo's broadphase may pass (contype/conaffinity, parent and weld filters)."""
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    pairs = set()
    for i in range(m.ngeom):
        for j in range(i + 1, m.ngeom):
            if not (
                (m.geom_contype[i] & m.geom_conaffinity[j])
                or (m.geom_contype[j] & m.geom_conaffinity[i])
            ):
                continue
            bi, bj = m.body_weldid[m.geom_bodyid[i]], m.body_weldid[m.geom_bodyid[j]]
            if bi == bj:
                continue
            pi, pj = m.body_weldid[m.body_parentid[bi]], m.body_weldid[m.body_parentid[bj]]
            if filter_parent and bi != 0 and bj != 0 and (pi == bj or pj == bi):
                continue
            pairs.add((i, j))
    for p in range(m.npair):
        pairs.add(tuple(sorted((int(m.pair_geom1[p]), int(m.pair_geom2[p])))))
    excluded = {
        tuple(sorted((int(m.exclude_signature[e] >> 16), int(m.exclude_signature[e] & 0xFFFF))))
        for e in range(m.nexclude)
    }
    by_body = {(int(m.geom_bodyid[i]), int(m.geom_bodyid[j])): (i, j) for i, j in pairs}
    for b in excluded:
        pairs.discard(by_body.get(b, (-1, -1)))
    return sorted(pairs)


def buffer_sizes(m: mujoco.MjModel) -> tuple[int, int]:
    """``(contacts, constraint rows)`` per world that the model can need at most.

    Contacts: every pair that may collide times what its geom types can produce.
    Rows: each contact's rows (pyramidal ``2 (condim - 1)``, elliptic ``condim``), one per
    limited joint or tendon and per dof with friction loss, and the equality rows.
    """
    ncon, rows = 0, 0
    elliptic = m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    for i, j in _colliding_pairs(m):
        key = tuple(sorted((int(m.geom_type[i]), int(m.geom_type[j]))))
        n = _PAIR_CONTACTS.get(key, _MAX_PAIR_CONTACTS)
        condim = max(int(m.geom_condim[i]), int(m.geom_condim[j]))
        per = 1 if condim == 1 else (condim if elliptic else 2 * (condim - 1))
        ncon += n
        rows += n * per
    rows += int(np.sum(m.jnt_limited)) + int(np.sum(m.tendon_limited))
    rows += int(np.sum(m.dof_frictionloss > 0)) + int(np.sum(m.tendon_frictionloss > 0))
    eq_rows = {
        mujoco.mjtEq.mjEQ_CONNECT: 3,
        mujoco.mjtEq.mjEQ_WELD: 6,
        mujoco.mjtEq.mjEQ_JOINT: 1,
        mujoco.mjtEq.mjEQ_TENDON: 1,
    }
    rows += sum(eq_rows.get(int(t), 6) for t in m.eq_type)
    return max(ncon, 1), max(rows, 1)


# Overflow bits that mean the physics differs from MuJoCo C (solver iteration caps do not:
# the C engine stops at the same caps).
def _bad_overflow_mask() -> int:
    mask = int(OverflowType.ALL)
    for name in ("ITERATIONS", "LS_ITERATIONS"):
        mask &= ~int(getattr(OverflowType, name, 0))
    return mask


@wp.kernel
def reset(
    qpos0: wp.array2d(dtype=wp.float32),
    qvel0: wp.array2d(dtype=wp.float32),
    qpos: wp.array2d(dtype=wp.float32),
    qvel: wp.array2d(dtype=wp.float32),
    warmstart: wp.array2d(dtype=wp.float32),
    act: wp.array2d(dtype=wp.float32),
    ctrl: wp.array2d(dtype=wp.float32),
    time: wp.array(dtype=wp.float32),
    overflow: wp.array(dtype=wp.int32),
    counter: wp.array(dtype=wp.int32),
    cond: wp.array(dtype=wp.int32),
):
    w = wp.tid()
    for i in range(qpos.shape[1]):
        qpos[w, i] = qpos0[w, i]
    for i in range(qvel.shape[1]):
        qvel[w, i] = qvel0[w, i]
        warmstart[w, i] = 0.0
    for i in range(act.shape[1]):
        act[w, i] = 0.0
    for i in range(ctrl.shape[1]):
        ctrl[w, i] = 0.0
    time[w] = 0.0
    overflow[w] = 0
    if w == 0:
        counter[0] = 0
        cond[0] = 1


@wp.kernel
def set_ctrl(
    actions: wp.array3d(dtype=wp.float32),
    counter: wp.array(dtype=wp.int32),
    ctrl: wp.array2d(dtype=wp.float32),
):
    w, j = wp.tid()
    ctrl[w, j] = actions[w, counter[0], j]


@wp.kernel
def advance(counter: wp.array(dtype=wp.int32), cond: wp.array(dtype=wp.int32), steps: int):
    counter[0] = counter[0] + 1
    if counter[0] >= steps:
        cond[0] = 0


@wp.kernel
def finish(
    qpos: wp.array2d(dtype=wp.float32),
    qvel: wp.array2d(dtype=wp.float32),
    overflow: wp.array(dtype=wp.int32),
    x_index: int,
    bad_mask: int,
    x: wp.array(dtype=wp.float32),
    flags: wp.array(dtype=wp.int32),
):
    w = wp.tid()
    total = float(0.0)  # noqa: UP018  (warp: a dynamic variable, mutable in the loops)
    for i in range(qpos.shape[1]):
        total += qpos[w, i] * 0.0
    for i in range(qvel.shape[1]):
        total += qvel[w, i] * 0.0
    bad = overflow[w] & bad_mask
    flags[w] = bad
    if wp.isfinite(total) and bad == 0:
        x[w] = qpos[w, x_index]
    else:
        x[w] = wp.nan


@wp.kernel
def reset_terms(
    qpos0: wp.array2d(dtype=wp.float32),
    x_index: int,
    alive: wp.array(dtype=wp.int32),
    sums: wp.array2d(dtype=wp.float32),
    xk: wp.array(dtype=wp.float32),
):
    w = wp.tid()
    alive[w] = 1
    for i in range(3):
        sums[w, i] = 0.0
    xk[w] = qpos0[w, x_index]


@wp.kernel
def accumulate(
    qpos: wp.array2d(dtype=wp.float32),
    qvel: wp.array2d(dtype=wp.float32),
    cfrc_ext: wp.array2d(dtype=wp.spatial_vector),
    xpos: wp.array2d(dtype=wp.vec3),
    bound_index: wp.array(dtype=wp.int32),
    bound_low: wp.array(dtype=wp.float32),
    bound_high: wp.array(dtype=wp.float32),
    bound_inclusive: wp.array(dtype=wp.int32),
    n_bounds: int,
    flags: wp.vec4i,  # check finite, terminate, contact, x from a body's xpos
    x_index: int,
    x_body: int,
    force_low: float,
    force_high: float,
    alive: wp.array(dtype=wp.int32),
    sums: wp.array2d(dtype=wp.float32),  # steps, healthy steps, contact term
    xk: wp.array(dtype=wp.float32),
):
    w = wp.tid()
    if alive[w] == 0:
        return
    ok = int(1)  # noqa: UP018  (warp: a dynamic variable)
    for i in range(n_bounds):
        q = qpos[w, bound_index[i]]
        inside = int(0)  # noqa: UP018
        if bound_inclusive[i] != 0:
            if q >= bound_low[i] and q <= bound_high[i]:
                inside = 1
        else:
            if q > bound_low[i] and q < bound_high[i]:
                inside = 1
        ok = ok * inside
    if flags[0] != 0:
        for i in range(qpos.shape[1]):
            if not wp.isfinite(qpos[w, i]):
                ok = 0
        for i in range(qvel.shape[1]):
            if not wp.isfinite(qvel[w, i]):
                ok = 0
    c = float(0.0)  # noqa: UP018  (warp: a dynamic variable)
    if flags[2] != 0:
        for b in range(cfrc_ext.shape[1]):
            v = cfrc_ext[w, b]
            for j in range(6):
                f = wp.clamp(v[j], force_low, force_high)
                c += f * f
    sums[w, 0] = sums[w, 0] + 1.0
    sums[w, 1] = sums[w, 1] + float(ok)
    sums[w, 2] = sums[w, 2] + c
    if flags[3] != 0:
        xk[w] = xpos[w, x_body][x_index]
    else:
        xk[w] = qpos[w, x_index]
    if flags[1] != 0 and ok == 0:
        alive[w] = 0


@wp.kernel
def finish_terms(
    xk: wp.array(dtype=wp.float32),
    overflow: wp.array(dtype=wp.int32),
    bad_mask: int,
    x: wp.array(dtype=wp.float32),
    flags: wp.array(dtype=wp.int32),
):
    w = wp.tid()
    bad = overflow[w] & bad_mask
    flags[w] = bad
    if wp.isfinite(xk[w]) and bad == 0:
        x[w] = xk[w]
    else:
        x[w] = wp.nan


class Episodes:
    """MJWarp model, data and buffers for ``nworld`` episodes of ``steps`` env steps."""

    def __init__(self, morph: Morphology, nworld: int, steps: int, device, graph: str,
                 deterministic: str = "none"):  # fmt: skip
        self.morph, self.nworld, self.steps, self.device = morph, nworld, steps, device
        self.graph_kind = graph
        m = morph.model()
        ncon, njmax = buffer_sizes(m)
        with wp.ScopedDevice(device), contextlib.redirect_stdout(io.StringIO()):
            self.model = mjw.put_model(m)
            if deterministic != "none":
                self.model.opt.deterministic = determinism_bits(deterministic)
            self.data = mjw.make_data(m, nworld=nworld, naconmax=ncon * nworld, njmax=njmax)
            self.actions = wp.zeros((nworld, steps, m.nu), dtype=wp.float32)
            self.qpos0 = wp.zeros((nworld, m.nq), dtype=wp.float32)
            self.qvel0 = wp.zeros((nworld, m.nv), dtype=wp.float32)
            self.x = wp.zeros(nworld, dtype=wp.float32)
            self.flags = wp.zeros(nworld, dtype=wp.int32)
            self.counter = wp.zeros(1, dtype=wp.int32)
            self.cond = wp.zeros(1, dtype=wp.int32)
            if morph.per_step:  # the per-step terms, accumulated in the loop
                bounds = morph.healthy_bounds or (Bound(0, 0.0, 0.0),)  # warp: no empty arrays
                self.bound_index = wp.array([b.index for b in bounds], dtype=wp.int32)
                self.bound_low = wp.array([b.low for b in bounds], dtype=wp.float32)
                self.bound_high = wp.array([b.high for b in bounds], dtype=wp.float32)
                self.bound_inclusive = wp.array([int(b.inclusive) for b in bounds], dtype=wp.int32)
                self.alive = wp.zeros(nworld, dtype=wp.int32)
                self.sums = wp.zeros((nworld, 3), dtype=wp.float32)
                self.xk = wp.zeros(nworld, dtype=wp.float32)
        self.bad_mask = _bad_overflow_mask()
        self.graph = None  # the captured graph (CUDA on a GPU, Warp's replay on a CPU)

    def _reset(self):
        d = self.data
        wp.launch(
            reset,
            dim=self.nworld,
            inputs=[self.qpos0, self.qvel0, d.qpos, d.qvel, d.qacc_warmstart, d.act, d.ctrl],
            outputs=[d.time, d.overflow, self.counter, self.cond],
        )
        if self.morph.per_step:
            wp.launch(
                reset_terms,
                dim=self.nworld,
                inputs=[self.qpos0, self.morph.x_index],
                outputs=[self.alive, self.sums, self.xk],
            )

    def _env_step(self):
        d = self.data
        wp.launch(
            set_ctrl,
            dim=(self.nworld, self.model.nu),
            inputs=[self.actions, self.counter],
            outputs=[d.ctrl],
        )
        morph = self.morph
        if not morph.per_step:
            for _ in range(morph.frame_skip):
                mjw.step(self.model, d)
        else:
            for _ in range(morph.frame_skip):
                mjw.step(self.model, d)
            if morph.contact_cost_weight:
                mjw.rne_postconstraint(self.model, d)
            flags = wp.vec4i(
                int(morph.healthy_finite),
                int(morph.terminate_when_unhealthy),
                int(bool(morph.contact_cost_weight)),
                int(morph.x_body is not None),
            )
            lo, hi = morph.contact_force_range
            wp.launch(
                accumulate,
                dim=self.nworld,
                inputs=[
                    d.qpos,
                    d.qvel,
                    d.cfrc_ext,
                    d.xpos,
                    self.bound_index,
                    self.bound_low,
                    self.bound_high,
                    self.bound_inclusive,
                    len(morph.healthy_bounds),
                    flags,
                    morph.x_index,
                    morph.x_body or 0,
                    float(lo),
                    float(hi),
                ],
                outputs=[self.alive, self.sums, self.xk],
            )
        wp.launch(advance, dim=1, inputs=[self.counter, self.cond, self.steps])

    def _finish(self):
        d = self.data
        if self.morph.per_step:  # x at the last counted step; the state after it is not read
            wp.launch(
                finish_terms,
                dim=self.nworld,
                inputs=[self.xk, d.overflow, self.bad_mask],
                outputs=[self.x, self.flags],
            )
            return
        wp.launch(
            finish,
            dim=self.nworld,
            inputs=[d.qpos, d.qvel, d.overflow, self.morph.x_index, self.bad_mask],
            outputs=[self.x, self.flags],
        )

    def _episode(self):
        self._reset()
        for _ in range(self.steps):
            self._env_step()
        self._finish()

    def _capture(self, stream):
        """Warm the kernels up (module loads are not allowed in a capture), then capture."""
        self._reset()
        self._env_step()
        if stream is not None:
            wp.synchronize_stream(stream)
        with wp.ScopedCapture(device=self.device, stream=stream) as cap:
            if self.graph_kind == "episode":
                self._reset()
                wp.capture_while(self.cond, self._env_step)
                self._finish()
            else:
                self._env_step()
        self.graph = cap.graph

    def run(self, actions, qpos0, qvel0, x, sums, flags):
        """Simulate the episodes of warp arrays ``actions [N,T,nu]``, ``qpos0``, ``qvel0``.

        Writes x (at the last counted step), ``sums [N, 3]`` (steps, healthy steps, contact
        term; zeros for a morphology without per-step terms) and the overflow flags.
        """
        # a CPU capture records every launch of the process, not of one stream: one
        # simulation at a time there (Warp runs a CPU kernel on one thread anyway)
        with contextlib.nullcontext() if self.device.is_cuda else _CPU_ONE_AT_A_TIME:
            self._run(actions, qpos0, qvel0, x, sums, flags)

    def _run(self, actions, qpos0, qvel0, x, sums, flags):
        wp.copy(self.actions, actions)
        wp.copy(self.qpos0, qpos0)
        wp.copy(self.qvel0, qvel0)
        if self.graph_kind == "none":
            self._episode()
        else:
            stream = wp.get_stream(self.device) if self.device.is_cuda else None  # CPU: none
            if self.graph is None:
                self._capture(stream)
            if self.graph_kind == "episode":
                wp.capture_launch(self.graph, stream=stream)
            else:
                self._reset()
                for _ in range(self.steps):
                    wp.capture_launch(self.graph, stream=stream)
                self._finish()
        wp.copy(x, self.x)
        wp.copy(flags, self.flags)
        if self.morph.per_step:
            wp.copy(sums, self.sums)
        else:
            sums.zero_()


_EPISODES: dict[tuple, Episodes] = {}
_LOCK = threading.Lock()
_CPU_ONE_AT_A_TIME = threading.Lock()
CACHE_SIZE = 8
"""Batch shapes whose MJWarp data stay allocated (a training run uses two or three)."""


def determinism_bits(name: str) -> int:
    """MuJoCo Warp's ``opt.deterministic`` bitmask for a :data:`WARP_DETERMINISM` name
    (ValueError where this MuJoCo Warp has none: mujoco-mjx before 4.1)."""
    t = getattr(mjw, "DeterminismType", None)
    if t is None:
        if name == "none":
            return 0
        raise ValueError(
            f"warp deterministic={name!r} needs MuJoCo Warp's deterministic execution "
            "(mujoco-mjx >= 4.1); allowed here: none"
        )
    return int({"none": t.NONE, "contacts": t.CONTACTS, "constraint": t.CONSTRAINT,
                "atomics": t.ATOMICS, "all": t.ALL}[name])  # fmt: skip


def episodes(morph: Morphology, nworld: int, steps: int, device, graph: str,
             deterministic: str = "none") -> Episodes:  # fmt: skip
    """The cached :class:`Episodes` of this shape on this device (created on first use)."""
    key = (morph, nworld, steps, str(device), graph, deterministic)
    with _LOCK:
        if key not in _EPISODES:
            while len(_EPISODES) >= CACHE_SIZE:  # the oldest shape gives its memory back
                old = _EPISODES.pop(next(iter(_EPISODES)))
                wp.synchronize_device(old.device)  # after the work queued on it is done
            _EPISODES[key] = Episodes(morph, nworld, steps, device, graph, deterministic)
        return _EPISODES[key]


@functools.cache
def _callable(morph: Morphology, graph: str, deterministic: str):
    refuse_gpu_gaps(morph, "warp")  # before any MJWarp data exist (Ant: docs/morphologies.md)

    def simulate(
        actions: wp.array3d(dtype=wp.float32),
        qpos0: wp.array2d(dtype=wp.float32),
        qvel0: wp.array2d(dtype=wp.float32),
        x: wp.array(dtype=wp.float32),
        sums: wp.array2d(dtype=wp.float32),
        flags: wp.array(dtype=wp.int32),
    ):
        n, t = actions.shape[0], actions.shape[1]
        run = episodes(morph, n, t, wp.get_device(), graph, deterministic).run
        run(actions, qpos0, qvel0, x, sums, flags)

    return wp.jax_callable(
        simulate,
        num_outputs=3,
        graph_mode=wp.JaxCallableGraphMode.NONE,
        vmap_method="broadcast_all",
    )


_WARNED = threading.Event()


def _warn_overflow(flags) -> None:
    flags = np.asarray(flags)
    if np.any(flags) and not _WARNED.is_set():
        _WARNED.set()
        log.warning(
            "MJWarp contact/constraint buffers overflowed in %d episode(s) (overflow bits %s); "
            "those episodes return NaN",
            int(np.count_nonzero(flags)),
            hex(int(np.bitwise_or.reduce(flags.ravel()))),
        )


def _call(actions, qpos0, qvel0, morph: Morphology, options: WarpOptions):
    call = _callable(morph, options.graph, options.deterministic)
    f32 = jnp.float32
    n = actions.shape[:1]
    x, sums, flags = call(
        actions.astype(f32),
        qpos0.astype(f32),
        qvel0.astype(f32),
        output_dims={"x": n, "sums": (*n, 3), "flags": n},
    )
    jax.debug.callback(_warn_overflow, flags)
    return x, sums


def terms(actions, qpos0, qvel0, morph: Morphology, options: EngineOptions = EngineOptions()):
    """The :class:`~cpgjax.physics.Terms` of a batch of episodes (NaN: diverged or overflowed)."""
    dtype = jnp.result_type(float)
    x, sums = _call(actions, qpos0, qvel0, morph, options.warp)
    disp = x.astype(dtype) - qpos0[..., morph.x_index].astype(dtype)
    return counted_terms(disp, actions, morph, *(sums[:, i].astype(dtype) for i in range(3)))

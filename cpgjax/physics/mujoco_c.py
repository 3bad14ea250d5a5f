"""The ``mujoco`` backend: MuJoCo's C engine behind ``jax.pure_callback``.

``mujoco.rollout`` simulates open-loop control sequences for a whole batch of initial
states on a persistent thread pool (one thread per core).  The callback is declared with
``vmap_method="broadcast_all"``, so under ``vmap`` (over seeds, say) it still receives
the whole batch at once and one rollout call simulates every seed's population.

MuJoCo resets a simulation whose accelerations blow up; the reset shows as a final time
that is not ``T * frame_skip * timestep``, and such an episode returns NaN.
"""

from __future__ import annotations

import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from cpgjax.physics import Morphology

CHUNK = 512
"""Rollouts per call of the C engine (bounds the per-step state buffer it fills)."""


def num_threads() -> int:
    """Threads for the C engine: ``CPGJAX_THREADS`` or every core this process may use."""
    env = os.environ.get("CPGJAX_THREADS")
    if env:
        n = int(env)
        if n < 1:
            raise ValueError(f"CPGJAX_THREADS={env!r} is out of range; allowed: >= 1")
        return n
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class Simulator:
    """A thread pool, one MjData per thread and reusable buffers for one model."""

    def __init__(self, morph: Morphology, nthread: int | None = None):
        self.morph = morph
        self.model = morph.model()
        self.nthread = nthread or num_threads()
        self.pool = rollout.Rollout(nthread=self.nthread)
        self.datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(self.model, self.spec)
        template = np.zeros(self.nstate)
        mujoco.mj_getState(self.model, mujoco.MjData(self.model), template, self.spec)
        self.template = template
        self._buf: np.ndarray | None = None
        self._lock = threading.Lock()

    def initial_states(self, qpos0: np.ndarray, qvel0: np.ndarray) -> np.ndarray:
        """Full-physics state rows (time 0) for the given positions and velocities."""
        nq, nv = self.model.nq, self.model.nv
        s = np.tile(self.template, (qpos0.shape[0], 1))
        s[:, 0] = 0.0  # mjSTATE_TIME comes first, then QPOS, then QVEL
        s[:, 1 : 1 + nq] = qpos0
        s[:, 1 + nq : 1 + nq + nv] = qvel0
        return s

    def final_x(self, actions: np.ndarray, qpos0: np.ndarray, qvel0: np.ndarray) -> np.ndarray:
        """Final ``qpos[x_index]`` of each episode ``[N]`` (NaN where the sim diverged)."""
        n, t, _ = actions.shape
        fs = self.morph.frame_skip
        out = np.empty(n)
        ok = np.all(np.isfinite(actions), axis=(1, 2))
        t_end = t * fs * self.model.opt.timestep
        with self._lock:
            for lo in range(0, n, CHUNK):
                hi = min(n, lo + CHUNK)
                ctrl = np.repeat(np.nan_to_num(actions[lo:hi]), fs, axis=1)
                state = self._state_buffer(hi - lo, t * fs)
                self.pool.rollout(
                    self.model,
                    self.datas,
                    self.initial_states(qpos0[lo:hi], qvel0[lo:hi]),
                    ctrl,
                    state=state,
                )
                last = state[:, -1]
                good = np.isclose(last[:, 0], t_end) & np.all(np.isfinite(last), axis=1)
                out[lo:hi] = np.where(good, last[:, 1 + self.morph.x_index], np.nan)
        return np.where(ok, out, np.nan)

    def _state_buffer(self, n: int, nstep: int) -> np.ndarray:
        shape = (n, nstep, self.nstate)
        if self._buf is None or self._buf.shape[1:] != shape[1:] or self._buf.shape[0] < n:
            self._buf = np.empty(shape)
        return self._buf[:n]


_SIMULATORS: dict[Morphology, Simulator] = {}
_SIM_LOCK = threading.Lock()


def simulator(morph: Morphology) -> Simulator:
    """The process-wide simulator of a morphology (created on first use)."""
    with _SIM_LOCK:
        if morph not in _SIMULATORS:
            _SIMULATORS[morph] = Simulator(morph)
        return _SIMULATORS[morph]


def _host_terms(morph: Morphology, dtype, actions, qpos0, qvel0):
    actions = np.asarray(actions, np.float64)
    lead, (t, nu) = actions.shape[:-2], actions.shape[-2:]
    nq, nv = qpos0.shape[-1], qvel0.shape[-1]
    qpos0 = np.asarray(qpos0, np.float64).reshape(-1, nq)
    x = simulator(morph).final_x(
        actions.reshape(-1, t, nu), qpos0, np.asarray(qvel0, np.float64).reshape(-1, nv)
    )
    disp = (x - qpos0[:, morph.x_index]).reshape(lead)
    ctrl = np.sum(actions**2, axis=(-2, -1))
    return disp.astype(dtype), ctrl.astype(dtype)


def displacement_and_ctrl(actions, qpos0, qvel0, morph: Morphology):
    """``(forward displacement [B], sum of squared actions [B])``, from traced code.

    Both are computed on the host in float64, so the result depends only on the inputs,
    not on how XLA fused or sharded the program around the call.
    """
    dtype = jnp.result_type(float)
    out = (jax.ShapeDtypeStruct(actions.shape[:-2], dtype),) * 2

    def callback(a, qp, qv):
        return _host_terms(morph, dtype, a, qp, qv)

    return jax.pure_callback(callback, out, actions, qpos0, qvel0, vmap_method="broadcast_all")

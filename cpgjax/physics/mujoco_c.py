"""The ``mujoco`` backend: MuJoCo's C engine behind ``jax.pure_callback``.

``mujoco.rollout`` simulates open-loop control sequences for a whole batch of initial
states on a persistent thread pool (one thread per core).  The callback is declared with
``vmap_method="broadcast_all"``, so under ``vmap`` (over seeds, say) it still receives
the whole batch at once and one rollout call simulates every seed's population.

MuJoCo resets a simulation whose accelerations blow up; the reset shows as a final time
that is not ``T * frame_skip * timestep``, and such an episode returns NaN.

A body whose episode ends when it turns unhealthy (Walker2d, Ant) is simulated only until
then: each episode is rolled out in calls of ``STRIDE`` env steps, each continuing from the
exact state and solver warm start the one before left, and stops after the call in which
it ended.  The steps computed are those of one uninterrupted rollout, bit for bit.
"""

from __future__ import annotations

import concurrent.futures
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from cpgjax import fields
from cpgjax.physics import EngineOptions, Morphology, Terms

CHUNK = 512
"""Rollouts per call of the C engine at most (bounds the per-step state buffer it fills)."""
STATE_BUDGET = 2**26
"""Float64 entries of that buffer at most (512 MiB)."""
STRIDE = 50
"""Env steps per call where an episode can end early (at most STRIDE - 1 run past its end)."""


def num_threads() -> int:
    """Threads for the C engine: ``CPGJAX_THREADS`` or every core this process may use."""
    env = os.environ.get("CPGJAX_THREADS")
    if env:
        try:
            n = int(env)
        except ValueError:
            raise ValueError(f"CPGJAX_THREADS={env!r} is not an integer") from None
        fields.check_range("CPGJAX_THREADS", n, low=1, high=4096)
        return n
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class Simulator:
    """A thread pool, one MjData per thread and reusable buffers for one model.

    ``stop_ended=False`` simulates every episode to its last step, also past the step it
    ended at (the same terms at an upper bound of the cost: the cost probe's).
    """

    def __init__(self, morph: Morphology, nthread: int | None = None, stop_ended: bool = True):
        self.morph = morph
        self.stop_ended = stop_ended and morph.terminate_when_unhealthy  # see _until_ended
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
        self._workers: concurrent.futures.ThreadPoolExecutor | None = None
        self._local = threading.local()  # see _each

    def initial_states(self, qpos0: np.ndarray, qvel0: np.ndarray) -> np.ndarray:
        """Full-physics state rows (time 0) for the given positions and velocities."""
        nq, nv = self.model.nq, self.model.nv
        s = np.tile(self.template, (qpos0.shape[0], 1))
        s[:, 0] = 0.0  # mjSTATE_TIME comes first, then QPOS, then QVEL
        s[:, 1 : 1 + nq] = qpos0
        s[:, 1 + nq : 1 + nq + nv] = qvel0
        return s

    def terms(self, actions: np.ndarray, qpos0: np.ndarray, qvel0: np.ndarray) -> np.ndarray:
        """``[5, N]`` float64: the :class:`~cpgjax.physics.Terms` of each episode.

        An episode whose simulation MuJoCo had to reset (its accelerations blew up) before
        its last counted step gets a NaN displacement.
        """
        n, t, _ = actions.shape
        fs, m = self.morph.frame_skip, self.model
        out = np.empty((5, n))
        ok = np.all(np.isfinite(actions), axis=(1, 2))
        rows = max(1, min(CHUNK, STATE_BUDGET // (t * fs * self.nstate)))
        with self._lock:
            for lo in range(0, n, rows):
                hi = min(n, lo + rows)
                ctrl = np.repeat(np.nan_to_num(actions[lo:hi]), fs, axis=1)
                init = self.initial_states(qpos0[lo:hi], qvel0[lo:hi])
                state = self._state_buffer(hi - lo, t * fs)
                if self.stop_ended:
                    self._until_ended(ctrl, init, state)
                else:
                    self.pool.rollout(m, self.datas, init, ctrl, state=state)
                out[:, lo:hi] = self._chunk_terms(actions[lo:hi], init, state)
        out[0, ~ok] = np.nan
        return out

    def _each(self, fn, n: int) -> list:
        """``[fn(i, data, runner) for i in range(n)]`` on the worker threads, one episode at a time.

        Each worker has its own ``MjData`` and calling-thread rollout; MuJoCo releases the
        GIL while it steps.  A worker's exception is raised here, once every episode is done.
        """
        if self._workers is None:
            self._workers = concurrent.futures.ThreadPoolExecutor(
                self.nthread, thread_name_prefix="cpgjax-mujoco"
            )
        local = self._local

        def one(i: int):
            if not hasattr(local, "data"):
                local.data, local.runner = mujoco.MjData(self.model), rollout.Rollout(nthread=0)
            return fn(i, local.data, local.runner)

        futures = [self._workers.submit(one, i) for i in range(n)]
        concurrent.futures.wait(futures)  # all done, even where one failed: none writes later
        return [f.result() for f in futures]

    def _until_ended(self, ctrl, init, state) -> None:
        """Fill ``state`` up to the call of ``STRIDE`` env steps in which each episode ended.

        Later entries of ``state`` are left as they were: nothing reads past the step an
        episode ended at.
        """
        m, morph = self.model, self.morph
        fs, nq, nv, nsub = morph.frame_skip, m.nq, m.nv, ctrl.shape[1]

        def episode(i, d, runner) -> None:
            start, warm = init[i : i + 1], None
            for lo in range(0, nsub, STRIDE * fs):
                hi = min(nsub, lo + STRIDE * fs)
                out = state[i : i + 1, lo:hi]  # a contiguous view: MuJoCo writes into it
                runner.rollout(
                    [m],
                    [d],
                    start,
                    ctrl[i : i + 1, lo:hi],
                    state=out,
                    initial_warmstart=warm,
                    nstep=hi - lo,
                    skip_checks=True,
                )
                if d.warning.number.any():
                    # A warning froze the rollout (MuJoCo reset it); an uninterrupted rollout
                    # repeats that state to its end, and so does this one.
                    state[i, hi:] = state[i, hi - 1]
                    return
                ends = out[0, fs - 1 :: fs]
                if not morph.healthy(ends[:, 1 : 1 + nq], ends[:, 1 + nq : 1 + nq + nv], np).all():
                    return
                start, warm = state[i : i + 1, hi - 1], d.qacc_warmstart[None].copy()

        self._each(episode, ctrl.shape[0])

    def _chunk_terms(self, actions, init, state) -> np.ndarray:
        morph, m = self.morph, self.model
        n, t, _ = actions.shape
        fs, nq, nv, xi = morph.frame_skip, m.nq, m.nv, morph.x_index
        ends = state[:, fs - 1 :: fs]  # [n, T, nstate]: after each env step
        if morph.per_step:
            healthy = morph.healthy(ends[..., 1 : 1 + nq], ends[..., 1 + nq : 1 + nq + nv], np)
        else:
            healthy = np.zeros((n, t), bool)
        if morph.terminate_when_unhealthy:
            sick = ~healthy
            steps = np.where(sick.any(axis=1), np.argmax(sick, axis=1) + 1, t)
        else:
            steps = np.full(n, t)
        counted = np.arange(t)[None, :] < steps[:, None]
        rows = np.arange(n)
        last = ends[rows, steps - 1]
        good = np.isclose(last[:, 0], steps * fs * m.opt.timestep) & np.all(
            np.isfinite(last), axis=1
        )
        x, contact = last[:, 1 + xi], np.zeros(n)
        if morph.x_body is not None or morph.contact_cost_weight:
            x_body, contact = self._replayed(actions, init, state, steps)
            if morph.x_body is not None:
                x = x_body
        terms = np.empty((5, n))
        terms[0] = np.where(good, x - init[:, 1 + xi], np.nan)
        terms[1] = np.sum(np.where(counted[..., None], actions**2, 0.0), axis=(1, 2))
        terms[2] = steps
        terms[3] = np.sum(healthy & counted, axis=1)
        terms[4] = contact
        return terms

    def _replayed(self, actions, init, state, steps) -> tuple[np.ndarray, np.ndarray]:
        """``(x of x_body at the last counted step, summed contact term)``, as Gymnasium reads them.

        Gymnasium reads ``xpos`` and (after ``mj_rnePostConstraint``) ``cfrc_ext`` once
        ``mj_step`` returns: quantities of the last substep's last forward pass, which the
        state buffer does not hold.  That substep is run again here from the stored state
        it started from.  Its solver warm start is the replayed step's before it (zero for
        an episode's first), not the one the rollout had, which moves the forces by less
        than the solver's tolerance; so each episode's replay is the same on any thread.
        """
        m, morph, fs = self.model, self.morph, self.morph.frame_skip
        every = bool(morph.contact_cost_weight)  # else only the last counted step is needed

        def episode(i, d, runner) -> tuple[float, float]:
            k = int(steps[i])
            d.qacc_warmstart[:] = 0.0
            forces = np.empty((k if every else 1, *d.cfrc_ext.shape))
            for n, j in enumerate(range(k) if every else [k - 1]):
                at = fs * (j + 1) - 1  # substeps done before the last one of step j
                mujoco.mj_setState(m, d, init[i] if at == 0 else state[i, at - 1], self.spec)
                d.ctrl[:] = actions[i, j]
                mujoco.mj_step(m, d)
                if every:
                    mujoco.mj_rnePostConstraint(m, d)
                    forces[n] = d.cfrc_ext
            x = d.xpos[morph.x_body, morph.x_index] if morph.x_body is not None else 0.0
            # summed step by step, in order, as Gymnasium's episode adds its rewards
            return x, float(np.cumsum(morph.contact_term(forces, np))[-1]) if every else 0.0

        x, contact = zip(*self._each(episode, actions.shape[0]), strict=True)
        return np.array(x), np.array(contact)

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
    out = simulator(morph).terms(
        actions.reshape(-1, t, nu),
        np.asarray(qpos0, np.float64).reshape(-1, nq),
        np.asarray(qvel0, np.float64).reshape(-1, nv),
    )
    return tuple(x.reshape(lead).astype(dtype) for x in out)


def terms(
    actions, qpos0, qvel0, morph: Morphology, options: EngineOptions = EngineOptions()
) -> Terms:
    """The :class:`~cpgjax.physics.Terms` of a batch of episodes, from traced code.

    They are computed on the host in float64, so the result depends only on the inputs,
    not on how XLA fused or sharded the program around the call.  (The C engine has no
    options of its own.)
    """
    dtype = jnp.result_type(float)
    out = (jax.ShapeDtypeStruct(actions.shape[:-2], dtype),) * 5

    def callback(a, qp, qv):
        return _host_terms(morph, dtype, a, qp, qv)

    return Terms(
        *jax.pure_callback(callback, out, actions, qpos0, qvel0, vmap_method="broadcast_all")
    )

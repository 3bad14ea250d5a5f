"""What training costs on this host: the rate of each engine, where that rate comes from,
and the split of a campaign between a GPU engine and the C engine on the host's cores.

- The C engine's time grows with the work: env steps / rate.  The rate is measured here,
  in a probe of a few seconds: random-action episodes of the body at the program's width
  on every thread the C engine uses, physics only, each simulated to its last step (where
  episodes end early and training stops them there, an upper bound on the time); training
  adds the controller, the strategy and the final evaluation (:data:`C_TRAINING_SHARE`).
- MuJoCo Warp on a GPU runs one batched call per env step whose cost is about constant
  below its knee: ``WARP_CALL_S + WARP_WORLD_S * worlds`` seconds (fit to one H200,
  benchmarks/README.md: 2.14 ms at 1,200 worlds, 4.75 ms at 16,384).  A program of many
  runs therefore costs about its longest run's generations x steps x that.
- MJX and anything not measured: the figure of :data:`cpgjax.experiments.THROUGHPUT`,
  said to be assumed.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

WARP_CALL_S = 1.93e-3
WARP_WORLD_S = 1.72e-7
"""MuJoCo Warp on one GPU: seconds per env step of a batch, ``WARP_CALL_S + WARP_WORLD_S *
worlds`` (one H200, 100-step episodes of Half Cheetah, deterministic off).  Against training
(benchmarks/README.md, "Studies on one GPU host"): on the H200, 2,600 worlds trained at the
model's 2.4 s a generation in their fast stretches; on one H100, 5,000 worlds at 4.9 s
against its 2.8, and stretches of 50 generations ran 4x slower again (not yet explained),
and on another H100 2,400 worlds at 4.5 s against its 2.34, with no slow stretch; so a
projection for warp is a lower bound (about 1.9x under on an H100); a run's own pace on
the same host, printed beside it by ``--list``, is the better guide."""

C_TRAINING_SHARE = 0.85
"""The training rate over the probe's physics rate (the rest of the wall time: the
controller, the strategy, checkpoints).  Measured on an idle CPU-2 (2 threads): the
paper's nominal run at 2 seeds x 150 generations trained at 31,617 env steps/s after its
first chunk, against 36,699 probed (0.86); ``--list`` projected 289 s for it, training
took 297 s and the whole call 325 s (the final evaluation included)."""


C_ENGINE_SOURCE = (
    f"probed here (about a second of random-action episodes per body on the C engine's "
    f"threads, physics only, each to its last step: an upper bound where episodes end "
    f"early) x {C_TRAINING_SHARE} for the controller and strategy"
)
"""Where a C-engine rate of :func:`c_engine_rate` comes from, as ``--list`` says it."""


@dataclasses.dataclass(frozen=True)
class Rate:
    """An engine's env steps per second here, and where the figure comes from."""

    env_steps_per_s: float
    source: str


def probe(body: str, worlds: int, seconds: float = 2.0, threads: int | None = None) -> Rate:
    """The C engine's physics rate for ``body`` at ``worlds`` episodes per call, measured in
    about ``seconds`` of random-action episodes on this host's threads."""
    from cpgjax import morphologies
    from cpgjax.physics import mujoco_c

    morph = morphologies.get(body)
    sim = mujoco_c.Simulator(morph, nthread=threads, stop_ended=False)
    m = sim.model
    rng = np.random.default_rng(0)
    n = int(max(1, min(worlds, 64 * sim.nthread)))  # wider calls cost the same per env step
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    qpos = np.tile(m.qpos0, (n, 1))
    qvel = np.zeros((n, m.nv))
    t, spent = 8, 0.0
    while True:
        actions = rng.uniform(lo, hi, size=(n, t, m.nu))
        start = time.perf_counter()
        sim.terms(actions, qpos, qvel)
        spent = time.perf_counter() - start
        if spent >= seconds / 3 or t >= 4096:
            break
        t *= 2
    rate = n * t / spent
    return Rate(
        rate,
        f"probed here: {n} {body} episodes x {t} steps on {sim.nthread} threads in "
        f"{spent:.1f} s (physics only)",
    )


def c_engine_rate(body: str, worlds: int, threads: int | None = None) -> Rate:
    """The C engine's training rate here: the probe's physics rate x :data:`C_TRAINING_SHARE`."""
    p = probe(body, worlds, threads=threads)
    return Rate(
        p.env_steps_per_s * C_TRAINING_SHARE,
        f"{p.source}, x {C_TRAINING_SHARE} for the controller and strategy",
    )


def gpu_present() -> bool:
    """Whether JAX sees a GPU here."""
    import jax

    try:
        return bool(jax.devices("gpu"))
    except RuntimeError:
        return False


def warp_source() -> str:
    """Where MuJoCo Warp's projection comes from, said as the ``--list`` line does."""
    model = (f"generations x steps x ({WARP_CALL_S * 1e3:.2f} ms + {WARP_WORLD_S * 1e6:.3f} us "
             "x worlds), fit to one H200 (benchmarks/README.md)")  # fmt: skip
    return model + (
        "" if gpu_present() else "; this host has no GPU: on its CPU warp is far slower"
    )


def warp_seconds(generations: int, steps: int, worlds: int) -> float:
    """MuJoCo Warp's projected time on one GPU for ``generations`` of ``steps``-step
    episodes over ``worlds`` worlds per call."""
    return generations * steps * (WARP_CALL_S + WARP_WORLD_S * worlds)


@dataclasses.dataclass(frozen=True)
class Job:
    """One run as the split sees it: its env steps and width left, and where it may go."""

    key: tuple  # (study, run)
    program: tuple  # (body, steps): runs of one program share each physics call
    env_steps: int  # left, all seeds and strategies
    generations: int  # left
    worlds: int  # episodes per generation, all seeds and strategies
    engines: tuple[str, ...]  # where it may train (a run with progress stays where it is)


def engine_seconds(jobs: list[Job], engine: str, c_rate: float) -> float:
    """The projected wall time of ``jobs`` on ``engine``: programs one after another."""
    if engine == "mujoco":
        return sum(j.env_steps for j in jobs) / c_rate
    total = 0.0
    for program in {j.program for j in jobs}:
        mine = [j for j in jobs if j.program == program]
        total += warp_seconds(max(j.generations for j in mine), program[1],
                              sum(j.worlds for j in mine))  # fmt: skip
    return total


def split(jobs: list[Job], gpu: str, c_rate: float) -> dict[tuple, str]:
    """Each job's engine: the GPU engine ``gpu`` or ``mujoco`` (the host's cores), so that
    both finish at about the same time.  Every job starts where it must or on the GPU;
    then, one at a time, the move to the cores that most lowers the later finish."""
    where = {j.key: ("mujoco" if gpu not in j.engines else gpu) for j in jobs}

    def finish(w) -> float:
        return max(
            engine_seconds([j for j in jobs if w[j.key] == e], e, c_rate) for e in (gpu, "mujoco")
        )

    while True:
        now = finish(where)
        best, best_t = None, now
        for j in jobs:
            if where[j.key] == gpu and "mujoco" in j.engines:
                t = finish({**where, j.key: "mujoco"})
                if t < best_t - 1e-9:
                    best, best_t = j, t
        if best is None:
            return where
        where[best.key] = "mujoco"

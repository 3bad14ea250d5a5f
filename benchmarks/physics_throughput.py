"""Env steps per second of ``episode_return`` on each backend, beside raw ``mujoco.rollout``.

Every row simulates the same inputs: a batch of CPG-RBFN action sequences from random
controllers and Gymnasium reset states.  ``raw rollout`` is MuJoCo's batched C rollout
called directly from NumPy on the same actions and threads (the ceiling for the
``mujoco`` backend).  Compile time (first call) is reported apart from the timed calls.

    python benchmarks/physics_throughput.py                       # CPU defaults
    python benchmarks/physics_throughput.py --engines "raw mjwarp" warp mjx --batch 1200 16384

``raw mjwarp`` is MuJoCo Warp driven directly from Python (one CUDA graph per env step),
the ceiling of the ``warp`` backend as ``raw rollout`` is the ``mujoco`` backend's.

The error column compares each row's result with the C engine's on the same inputs
(float64): episode returns for the backends, the final x position for the raw rows;
the median and the largest of |a - c| / max(1, |c|) over the batch (batches up to
``--error-max-batch``).  Beside it, the same numbers for the C engine against itself with
the start state nudged by float32's resolution (1e-7): how far round-off alone carries
these gaits, the scale an engine in float32 is judged on.
"""

from __future__ import annotations

import argparse
import functools
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import cpg, physics, rbfn
from cpgjax import halfcheetah as hc
from cpgjax.physics import mujoco_c


def inputs(batch: int, steps: int):
    """Random-controller actions and reset states for a batch (same for every backend)."""
    keys = jax.random.split(jax.random.key(0), batch)
    sig = cpg.batch_signal(keys, cpg.set_table(), jnp.arange(batch) % 3, steps)
    params = jax.vmap(rbfn.init)(keys)
    acts = jax.jit(jax.vmap(rbfn.actions))(params, sig)
    qp, qv = hc.reset_state(keys)
    return jax.block_until_ready((acts, qp, qv))


def trainer_episodes(ec, batch: int):
    """The episodes of ``batch`` initial controllers of an evaluation config ``ec`` (the
    trainer's own weight draw, CPG sets and noise): an ``evaluate.episodes`` result."""
    from cpgjax import evaluate

    thetas = jax.vmap(lambda k: evaluate.init_theta(k, ec))(
        jax.random.split(jax.random.key(0), batch)
    )
    return jax.jit(lambda t, k: evaluate.episodes(ec, t, k))(thetas, jax.random.key(1))


def time_call(fn, repeats: int) -> tuple[float, float]:
    """(first-call seconds, best seconds over ``repeats`` further calls)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best


def peak_gb() -> str:
    """Peak bytes the default device has held so far, in GB ('-' where not reported)."""
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return f"{peak / 1e9:.2f}" if peak else "-"


def raw_rollout(acts, qp, qv):
    """MuJoCo's rollout straight from NumPy on the same data (no JAX in the loop)."""
    sim = mujoco_c.simulator(hc.HALF_CHEETAH)
    a, p, v = (np.asarray(x, np.float64) for x in (acts, qp, qv))
    n, t, _ = a.shape
    ctrl = np.repeat(a, hc.HALF_CHEETAH.frame_skip, axis=1)
    state = np.empty((min(n, mujoco_c.CHUNK), t * hc.HALF_CHEETAH.frame_skip, sim.nstate))
    init = sim.initial_states(p, v)

    def run():
        out = np.empty(n)
        for lo in range(0, n, mujoco_c.CHUNK):
            hi = min(n, lo + mujoco_c.CHUNK)
            sim.pool.rollout(sim.model, sim.datas, init[lo:hi], ctrl[lo:hi], state=state[: hi - lo])
            out[lo:hi] = state[: hi - lo, -1, 1]
        return out

    return run


def raw_mjwarp(acts, qp, qv, conditional: bool = True):
    """MJWarp used directly, as its own benchmarks do: no JAX, one CUDA graph of
    ``frame_skip`` steps per env step launched from Python, ctrl copied in before each.
    ``conditional=False`` turns off MuJoCo Warp's default early exit of the solver (a
    conditional node of the graph) and runs every solver iteration instead."""
    import warp as wp

    from cpgjax.physics import warp as pw

    m = hc.HALF_CHEETAH.model()
    n, t, nu = acts.shape
    ncon, njmax = pw.buffer_sizes(m)
    mw = pw.mjw.put_model(m)
    mw.opt.graph_conditional = conditional
    d = pw.mjw.make_data(m, nworld=n, naconmax=ncon * n, njmax=njmax)
    ctrl = wp.array(np.ascontiguousarray(np.swapaxes(np.asarray(acts, np.float32), 0, 1)))
    qp0, qv0 = wp.array(np.asarray(qp, np.float32)), wp.array(np.asarray(qv, np.float32))

    def substeps():
        for _ in range(hc.HALF_CHEETAH.frame_skip):
            pw.mjw.step(mw, d)

    substeps()  # load the kernels before capturing
    graph = None
    if wp.get_device().is_cuda:
        with wp.ScopedCapture() as cap:
            substeps()
        graph = cap.graph

    def run():
        wp.copy(d.qpos, qp0)
        wp.copy(d.qvel, qv0)
        d.qacc_warmstart.zero_()
        d.time.zero_()
        for k in range(t):
            wp.copy(d.ctrl, ctrl[k])
            if graph is None:
                substeps()
            else:
                wp.capture_launch(graph)
        wp.synchronize()
        return d.qpos.numpy()[:, 0]

    return run


def reference(name: str, acts, qp, qv, nudge: float = 0.0):
    """The C engine's result of the same kind as row ``name``'s (see the module doc), from
    the start state scaled by ``1 + nudge``."""
    qp = np.asarray(qp, np.float64) * (1 + nudge)
    if name.startswith("raw"):
        return raw_rollout(acts, qp, qv)()
    return np.asarray(engines()["mujoco"][1](acts, qp, qv)())


def error_text(got, want) -> str:
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    rel = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    return f"{np.median(rel):.1e} / {rel.max():.1e}"


def repeat_text(a, b) -> str:
    """Whether two calls on the same inputs gave the same numbers, bit for bit; else the
    largest relative difference and how many results differ."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if np.array_equal(a, b, equal_nan=True):
        return "yes"
    rel = np.abs(a - b) / np.maximum(1.0, np.abs(a))
    return f"no: {int(np.sum(a != b))} differ, up to {np.nanmax(rel):.1e}"


def engines() -> dict:
    """Row label -> (backend family, factory of a timed call on (acts, qp, qv))."""

    def jitted(backend, engine=physics.EngineOptions()):
        def make(acts, qp, qv):
            f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend=backend, options=engine))
            return functools.partial(f, acts, qp, qv)

        return make

    def opts(**kw):
        return physics.EngineOptions(
            mjx=physics.MJXOptions(**kw.get("mjx", {})),
            warp=physics.WarpOptions(**kw.get("warp", {})),
        )

    return {
        "raw rollout": ("mujoco", raw_rollout),
        "mujoco": ("mujoco", jitted("mujoco")),
        "raw mjwarp": ("warp", raw_mjwarp),
        "raw mjwarp, no early exit": ("warp", functools.partial(raw_mjwarp, conditional=False)),
        "warp": ("warp", jitted("warp", opts(warp=dict(graph="step")))),
        "warp, episode graph": ("warp", jitted("warp", opts(warp=dict(graph="episode")))),
        "warp, no graph": ("warp", jitted("warp", opts(warp=dict(graph="none")))),
        "warp, deterministic contacts": (
            "warp",
            jitted("warp", opts(warp=dict(deterministic="contacts"))),
        ),
        "warp, deterministic all": ("warp", jitted("warp", opts(warp=dict(deterministic="all")))),
        "mjx": ("mjx", jitted("mjx", opts(mjx=dict(while_linesearch=True)))),
        "mjx, its own line search": ("mjx", jitted("mjx", opts(mjx=dict(while_linesearch=False)))),
    }


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    table = engines()
    ap.add_argument(
        "--engines",
        nargs="+",
        default=["raw rollout", "mujoco", "mjx"],
        choices=list(table),
        metavar="ENGINE",
        help=f"rows to time, of: {', '.join(repr(k) for k in table)}",
    )
    ap.add_argument("--batch", nargs="+", type=int, default=[10, 100, 1000])
    ap.add_argument("--steps", type=int, default=1000, help="env steps per episode (default 1000)")
    ap.add_argument(
        "--slow-max-batch-on-cpu",
        type=int,
        default=100,
        help="skip larger mjx/warp batches on a CPU, where they are slow (default 100)",
    )
    ap.add_argument(
        "--slow-steps-on-cpu",
        type=int,
        default=100,
        help="episode length for mjx/warp on a CPU (default 100)",
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--error-max-batch",
        type=int,
        default=16384,
        help="compare with the C engine up to this batch (default 16384; 0: never)",
    )
    args = ap.parse_args(argv)

    on_cpu = jax.default_backend() == "cpu"
    print(
        f"# {platform.node()} | JAX {jax.__version__} on {jax.devices()[0].device_kind} | "
        f"C threads {mujoco_c.num_threads()} | {time.strftime('%Y-%m-%d')}"
    )
    print(
        "| engine | batch | steps | compile s | run s | env steps/s | vs raw rollout "
        "| ms per env step of the batch | peak JAX device memory GB "
        "| error vs C, median / max | C nudged 1e-7 vs C | two calls equal |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows, failed = [], set()
    for batch in args.batch:
        raw_rate = None
        for name in args.engines:
            family, make = table[name]
            slow = on_cpu and family != "mujoco"
            if name in failed or (slow and batch > args.slow_max_batch_on_cpu):
                continue
            steps = args.slow_steps_on_cpu if slow else args.steps
            try:
                acts, qp, qv = inputs(batch, steps)
                call = make(acts, qp, qv)
                first, best = time_call(call, args.repeats)
            except Exception as e:  # out of device memory: the largest batch is found
                print(f"| {name} | {batch} | {steps} | failed: {str(e).splitlines()[0][:100]} |")
                failed.add(name)
                continue
            rate = batch * steps / best
            if name == "raw rollout":
                raw_rate = rate
            row = dict(
                engine=name,
                batch=batch,
                steps=steps,
                compile=first - best,
                run=best,
                rate=rate,
                ratio=rate / raw_rate if raw_rate else float("nan"),
            )
            error = chaos = "-"
            if batch <= args.error_max_batch and name not in ("raw rollout", "mujoco"):
                want = reference(name, acts, qp, qv)
                error = error_text(call(), want)
                chaos = error_text(reference(name, acts, qp, qv, 1e-7), want)
            same = repeat_text(call(), call())
            rows.append(dict(row, error=error, chaos=chaos, same=same))
            print(
                f"| {name} | {batch} | {steps} | {row['compile']:.1f} | "
                f"{best:.3f} | {rate:,.0f} | {row['ratio']:.2f} | "
                f"{1e3 * best / steps:.3f} | {peak_gb()} | {error} | {chaos} | {same} |",
                flush=True,
            )
    return rows


if __name__ == "__main__":
    main()

"""Env steps per second of ``episode_return`` on each backend, beside raw ``mujoco.rollout``.

Every row simulates the same inputs: a batch of CPG-RBFN action sequences from random
controllers and Gymnasium reset states.  ``raw rollout`` is MuJoCo's batched C rollout
called directly from NumPy on the same actions and threads (the ceiling for the
``mujoco`` backend).  Compile time (first call) is reported apart from the timed calls.

    python benchmarks/physics_throughput.py                       # CPU defaults
    python benchmarks/physics_throughput.py --backends mjx --batch 256 4096 65536 --steps 1000
"""

from __future__ import annotations

import argparse
import functools
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import cpg, rbfn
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


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--backends", nargs="+", default=["mujoco", "mjx"], choices=["mujoco", "mjx"])
    ap.add_argument("--batch", nargs="+", type=int, default=[10, 100, 1000])
    ap.add_argument("--steps", type=int, default=1000, help="env steps per episode (default 1000)")
    ap.add_argument(
        "--mjx-max-batch-on-cpu",
        type=int,
        default=100,
        help="skip larger MJX batches on a CPU, where MJX is slow (default 100)",
    )
    ap.add_argument(
        "--mjx-steps-on-cpu",
        type=int,
        default=100,
        help="episode length for MJX on a CPU (default 100)",
    )
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    on_cpu = jax.default_backend() == "cpu"
    print(
        f"# {platform.node()} | JAX {jax.__version__} on {jax.devices()[0].device_kind} | "
        f"C threads {mujoco_c.num_threads()} | {time.strftime('%Y-%m-%d')}"
    )
    print(
        "| backend | batch | steps | compile s | run s | env steps/s | vs raw rollout "
        "| us per env step of the batch | peak device memory GB |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for batch in args.batch:
        raw_rate = None
        if "mujoco" in args.backends:
            acts, qp, qv = inputs(batch, args.steps)
            _, raw_s = time_call(raw_rollout(acts, qp, qv), args.repeats)
            raw_rate = batch * args.steps / raw_s
            f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mujoco"))
            first, best = time_call(functools.partial(f, acts, qp, qv), args.repeats)
            rate = batch * args.steps / best
            rows.append(
                dict(
                    backend="raw rollout",
                    batch=batch,
                    steps=args.steps,
                    compile=0.0,
                    run=raw_s,
                    rate=raw_rate,
                    ratio=1.0,
                )
            )
            rows.append(
                dict(
                    backend="mujoco",
                    batch=batch,
                    steps=args.steps,
                    compile=first - best,
                    run=best,
                    rate=rate,
                    ratio=rate / raw_rate,
                )
            )
        if "mjx" in args.backends:
            if on_cpu and batch > args.mjx_max_batch_on_cpu:
                continue
            steps = args.mjx_steps_on_cpu if on_cpu else args.steps
            try:
                acts, qp, qv = inputs(batch, steps)
                f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mjx"))
                first, best = time_call(functools.partial(f, acts, qp, qv), args.repeats)
            except Exception as e:  # out of device memory: the largest batch is found
                print(f"| mjx | {batch} | {steps} | failed: {str(e).splitlines()[0][:100]} |")
                break
            rate = batch * steps / best
            rows.append(
                dict(
                    backend="mjx",
                    batch=batch,
                    steps=steps,
                    compile=first - best,
                    run=best,
                    rate=rate,
                    ratio=rate / raw_rate if raw_rate else float("nan"),
                )
            )
        for r in rows[-3:]:
            if r.get("printed"):
                continue
            r["printed"] = True
            print(
                f"| {r['backend']} | {r['batch']} | {r['steps']} | {r['compile']:.1f} | "
                f"{r['run']:.3f} | {r['rate']:,.0f} | {r['ratio']:.2f} | "
                f"{1e6 * r['run'] / r['steps']:.1f} | {peak_gb()} |",
                flush=True,
            )
    return rows


if __name__ == "__main__":
    main()

"""One table, one process, one machine: cpgjax against honest baselines.

Rows (each the same Algorithm 1 generation: 10 parents + 10 children, ``--steps`` steps):

- ``reference``: NumPy controller + Gymnasium ``env.step``, one episode after another
  (the paper's original style; ``reference_sequential.py``);
- ``gymnasium vector``: the same with ``AsyncVectorEnv`` over all cores (``vector_env.py``);
- ``cpgjax mujoco``: the jitted trainer, MuJoCo C behind ``pure_callback``;
- ``cpgjax mjx``: the jitted trainer on MJX (slow on a CPU: MJX belongs on accelerators);
- ``raw rollout``: ``mujoco.rollout`` alone on a batch of the same size, the ceiling.

Warm-up and compile time are excluded from the timed runs and reported apart.  Peak
memory is the largest resident set size sampled while the row ran.

    python benchmarks/compare.py
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import jax
import physics_throughput as pt
import reference_sequential
import vector_env
from generations_per_second import time_chunk

from cpgjax import experiments, trainer
from cpgjax.physics import mujoco_c


def _rss_tree(pid: int) -> int:
    """Resident bytes of a process and its children (Linux /proc; 0 where unreadable)."""
    total = 0
    try:
        with open(f"/proc/{pid}/statm") as f:
            total = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            kids = [int(k) for k in f.read().split()]
    except (OSError, ValueError):
        return total
    return total + sum(_rss_tree(k) for k in kids)


class PeakRSS:
    """Samples this process's (and its children's) resident memory while active."""

    def __enter__(self):
        self.peak, self._stop = 0, threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, _rss_tree(os.getpid()))
            time.sleep(0.02)

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()


def cpgjax_row(backend: str, gens: int, steps: int) -> dict:
    cfg = experiments.config("alternating_noisy", "ea", steps=steps, backend=backend)
    warm, dt = time_chunk(trainer.make_train(cfg), 1, gens)
    return {"gens_per_s": gens / dt, "steps_per_s": gens * 20 * steps / dt, "warmup": warm}


def raw_row(gens: int, steps: int) -> dict:
    acts, qp, qv = pt.inputs(20, steps)
    run = pt.raw_rollout(acts, qp, qv)
    run()
    t0 = time.perf_counter()
    for _ in range(gens):
        run()
    dt = time.perf_counter() - t0
    return {"gens_per_s": gens / dt, "steps_per_s": gens * 20 * steps / dt, "warmup": 0.0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--reference-gens", type=int, default=1)
    ap.add_argument("--vector-gens", type=int, default=1)
    ap.add_argument("--cpgjax-gens", type=int, default=10)
    ap.add_argument("--mjx-gens", type=int, default=1)
    ap.add_argument("--skip", nargs="*", default=[], help="row names to skip (e.g. mjx)")
    args = ap.parse_args(argv)

    rows = {}
    plan = [
        ("reference", lambda: reference_sequential.run(args.reference_gens, args.steps)),
        ("gymnasium vector", lambda: vector_env.run(args.vector_gens, args.steps)),
        ("cpgjax mujoco", lambda: cpgjax_row("mujoco", args.cpgjax_gens, args.steps)),
        ("cpgjax mjx", lambda: cpgjax_row("mjx", args.mjx_gens, args.steps)),
        ("raw rollout", lambda: raw_row(args.cpgjax_gens, args.steps)),
    ]
    for name, fn in plan:
        if any(s in name for s in args.skip):
            continue
        with PeakRSS() as mem:
            r = fn()
        r["peak_mib"] = mem.peak / 2**20
        rows[name] = r
        print(f"  {name}: {r['steps_per_s']:,.0f} env steps/s", flush=True)

    ref = rows.get("reference", {}).get("gens_per_s")
    ceil = rows.get("raw rollout", {}).get("gens_per_s")
    print(
        f"\n# {os.uname().nodename}, {len(os.sched_getaffinity(0))} cores, "
        f"JAX {jax.__version__} on {jax.devices()[0].device_kind}, C threads "
        f"{mujoco_c.num_threads()}, T={args.steps}, {time.strftime('%Y-%m-%d')}"
    )
    print(
        "| method | generations/s | env steps/s | x reference | x raw ceiling | warm-up s "
        "| peak MiB |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        xr = f"{r['gens_per_s'] / ref:,.1f}" if ref else "-"
        xc = f"{r['gens_per_s'] / ceil:.2f}" if ceil else "-"
        print(
            f"| {name} | {r['gens_per_s']:.3f} | {r['steps_per_s']:,.0f} | {xr} | {xc} | "
            f"{r.get('warmup', 0.0):.1f} | {r['peak_mib']:,.0f} |"
        )
    return rows


if __name__ == "__main__":
    main()

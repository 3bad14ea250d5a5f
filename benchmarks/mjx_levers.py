"""MJX speed levers and what each does to the physics.

For each setting: env steps/s of ``episode_return`` on MJX at one batch size, and how far
its returns are from MuJoCo C's on the same inputs (mean |difference| / mean |return|).
``unroll`` and matmul precision keep the model's dynamics; fewer solver iterations
change them (reported as such; the defaults stay the model's own).

    python benchmarks/mjx_levers.py --batch 4096 --steps 1000        # on a GPU
"""

from __future__ import annotations

import argparse
import functools
import time

import jax
import numpy as np
import physics_throughput as pt

from cpgjax import halfcheetah as hc
from cpgjax.physics import mjx as pmjx

LEVERS = [
    ("model defaults", pmjx.MJXOptions(), None, "same dynamics"),
    ("unroll 4", pmjx.MJXOptions(unroll=4), None, "same dynamics"),
    ("matmul precision highest", pmjx.MJXOptions(), "highest", "same dynamics"),
    (
        "matmul precision default (bf16 passes on GPU)",
        pmjx.MJXOptions(),
        "default",
        "rounding only",
    ),
    (
        "solver iterations 10, line search 10",
        pmjx.MJXOptions(iterations=10, ls_iterations=10),
        None,
        "changes dynamics",
    ),
    (
        "solver iterations 4, line search 8",
        pmjx.MJXOptions(iterations=4, ls_iterations=8),
        None,
        "changes dynamics",
    ),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=50)
    args = ap.parse_args(argv)
    acts, qp, qv = pt.inputs(args.batch, args.steps)
    ref = np.asarray(hc.episode_return(acts, qp, qv, backend="mujoco"), np.float64)
    print(
        f"# MJX levers on {jax.devices()[0].device_kind}, batch {args.batch}, T={args.steps}, "
        f"{time.strftime('%Y-%m-%d')}"
    )
    print("| setting | compile s | env steps/s | mean abs diff to C / mean abs return | effect |")
    print("|---|---|---|---|---|")
    for name, opts, precision, effect in LEVERS:
        pmjx.set_options(opts)
        ctx = jax.default_matmul_precision(precision) if precision else _null()
        with ctx:
            f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mjx"))
            first, best = pt.time_call(functools.partial(f, acts, qp, qv), 2)
            r = np.asarray(f(acts, qp, qv), np.float64)
        err = np.nanmean(np.abs(r - ref)) / np.mean(np.abs(ref))
        print(
            f"| {name} | {first - best:.1f} | {args.batch * args.steps / best:,.0f} | "
            f"{err:.4f} | {effect} |",
            flush=True,
        )
    pmjx.set_options(pmjx.MJXOptions())


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


if __name__ == "__main__":
    main()

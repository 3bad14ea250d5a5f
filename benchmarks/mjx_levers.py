"""MJX speed levers and what each does to the physics.

Each setting runs in its own process (XLA flags are read once, when the GPU backend
starts) and reports: compile seconds, env steps/s of ``episode_return`` on MJX at
``--batch`` x ``--steps``, and its error against MuJoCo C on the same inputs over a
short horizon (``--check-steps``, before chaos amplifies round-off): mean |return
difference| / mean |return|.  The float32 model defaults set the error floor; a lever
that keeps the dynamics stays at that floor, one that changes them is reported as such
and stays off by default (``cpgjax.physics.mjx.MJXOptions`` keeps the model's own).

    python benchmarks/mjx_levers.py --batch 4096 --steps 200          # on a GPU
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

COMMAND_BUFFERS = (
    "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE"
)

# name, MJXOptions fields, matmul precision, XLA flags (most telling first: a run cut
# short by its time limit still reports them)
LEVERS = [
    ("model defaults (float32)", {}, None, ""),
    ("CUDA graphs for loops (XLA command buffers)", {}, None, COMMAND_BUFFERS),
    ("solver iterations 10, line search 10", {"iterations": 10, "ls_iterations": 10}, None, ""),
    ("unroll 4 (env-step scan)", {"unroll": 4}, None, ""),
    ("matmul precision highest", {}, "highest", ""),
    ("solver iterations 4, line search 8", {"iterations": 4, "ls_iterations": 8}, None, ""),
    ("solver iterations 1, line search 4", {"iterations": 1, "ls_iterations": 4}, None, ""),
    (
        "solver iterations 10, line search 10, CUDA graphs",
        {"iterations": 10, "ls_iterations": 10},
        None,
        COMMAND_BUFFERS,
    ),
]


def one(index: int, batch: int, steps: int, check_steps: int, ref_file: str) -> dict:
    """Measure lever ``index`` in this process."""
    import functools

    import jax
    import numpy as np
    import physics_throughput as pt

    from cpgjax import halfcheetah as hc
    from cpgjax.physics import mjx as pmjx

    name, opts, precision, _ = LEVERS[index]
    pmjx.set_options(pmjx.MJXOptions(**opts))
    if precision:
        jax.config.update("jax_default_matmul_precision", precision)
    f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mjx"))
    acts, qp, qv = pt.inputs(batch, steps)
    first, best = pt.time_call(functools.partial(f, acts, qp, qv), 2)
    acts, qp, qv = pt.inputs(min(batch, 256), check_steps)
    ref = np.asarray(hc.episode_return(acts, qp, qv, backend="mujoco"), np.float64)
    got = np.asarray(f(acts, qp, qv), np.float64)
    err = float(np.nanmean(np.abs(got - ref)) / np.mean(np.abs(ref)))
    if index == 0:  # the model defaults: what every other lever is compared with
        np.save(ref_file, got)
    base = np.load(ref_file)
    vs_defaults = float(np.nanmax(np.abs(got - base)) / np.mean(np.abs(ref)))
    return dict(
        name=name,
        compile=first - best,
        rate=batch * steps / best,
        err=err,
        nan=int(np.isnan(got).sum()),
        vs_defaults=vs_defaults,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--check-steps", type=int, default=50)
    ap.add_argument(
        "--levers", type=int, nargs="+", default=None, help="indices into LEVERS (default: all)"
    )
    ap.add_argument("--only", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--ref-file", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.only is not None:
        r = one(args.only, args.batch, args.steps, args.check_steps, args.ref_file)
        print(json.dumps(r))
        return
    import tempfile

    ref_file = str(Path(tempfile.mkdtemp()) / "defaults.npy")
    chosen = sorted(set([0] + (args.levers or list(range(len(LEVERS))))))
    import jax

    print(
        f"# MJX levers on {jax.devices()[0].device_kind}, batch {args.batch}, T={args.steps}, "
        f"error over {args.check_steps} steps vs MuJoCo C, {time.strftime('%Y-%m-%d')}"
    )
    print(
        "| setting | compile s | env steps/s | speed vs defaults | rel. return error vs C "
        "| max rel. difference to defaults | effect |"
    )
    print("|---|---|---|---|---|---|---|")
    base = floor = None
    for i in chosen:
        name, _, _, flags = LEVERS[i]
        env = dict(os.environ)
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flags).strip()
        cmd = [
            sys.executable,
            __file__,
            "--only",
            str(i),
            "--batch",
            str(args.batch),
            "--steps",
            str(args.steps),
            "--check-steps",
            str(args.check_steps),
            "--ref-file",
            ref_file,
        ]
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if p.returncode != 0:
            tail = (p.stderr.strip().splitlines() or ["?"])[-1][:120]
            print(f"| {name} | failed: {tail} | | | | |", flush=True)
            continue
        r = json.loads(p.stdout.strip().splitlines()[-1])
        if base is None:
            base, floor = r["rate"], r["err"]
            effect = "reference: float32 round-off floor"
        elif r["vs_defaults"] == 0:
            effect = "same dynamics (bit-identical returns)"
        elif r["err"] <= 1.5 * floor + 1e-7:
            effect = "same dynamics (error at the floor)"
        else:
            effect = "changes dynamics: stays off"
        print(
            f"| {name} | {r['compile']:.1f} | {r['rate']:,.0f} | {r['rate'] / base:.2f}x | "
            f"{r['err']:.2e}{' (' + str(r['nan']) + ' NaN)' if r['nan'] else ''} | "
            f"{r['vs_defaults']:.1e} | {effect} |",
            flush=True,
        )


if __name__ == "__main__":
    main()

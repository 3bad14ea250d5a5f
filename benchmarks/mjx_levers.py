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
    ("model defaults (float32; Newton cap 100, line search 50)", {}, None, ""),
    ("Newton cap 10", {"iterations": 10}, None, ""),
    ("line search 10", {"ls_iterations": 10}, None, ""),
    ("line search 5", {"ls_iterations": 5}, None, ""),
    ("line search 5, CUDA graphs for loops", {"ls_iterations": 5}, None, COMMAND_BUFFERS),
    ("CUDA graphs for loops (XLA command buffers)", {}, None, COMMAND_BUFFERS),
    ("unroll 4 (env-step scan)", {"unroll": 4}, None, ""),
    ("matmul precision highest", {}, "highest", ""),
    ("Newton cap 4, line search 8", {"iterations": 4, "ls_iterations": 8}, None, ""),
    ("Newton cap 1, line search 4", {"iterations": 1, "ls_iterations": 4}, None, ""),
]


def check_inputs(policies: str | None, steps: int):
    """Episodes of the accuracy check: trained policies of a run folder, or random ones."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import physics_throughput as pt

    from cpgjax import evaluate, experiments
    from cpgjax.algorithms import registry

    if not policies:
        return pt.inputs(256, steps)
    eps = []
    for alg in registry.PAPER:
        th = np.load(Path(policies) / f"best_params_{alg}.npz")["theta"]
        ec = experiments.config("alternating_noisy", alg, steps=steps, backend="mjx").eval_config
        th = jnp.asarray(np.repeat(th, 12, axis=0))  # 12 episodes of each trained seed
        eps.append(evaluate.episodes(ec, th, jax.random.key(7)))
    return tuple(jnp.concatenate([e[i] for e in eps]) for i in range(3))


def one(index: int, args) -> dict:
    """Measure lever ``index`` in this process."""
    import functools

    import jax
    import numpy as np
    import physics_throughput as pt

    from cpgjax import halfcheetah as hc
    from cpgjax import physics
    from cpgjax.physics import mjx as pmjx

    name, opts, precision, _ = LEVERS[index]
    engine = physics.EngineOptions(mjx=pmjx.MJXOptions(**opts))
    if precision:
        jax.config.update("jax_default_matmul_precision", precision)
    f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mjx", options=engine))
    acts, qp, qv = pt.inputs(args.batch, args.steps)
    first, best = pt.time_call(functools.partial(f, acts, qp, qv), 2)
    acts, qp, qv = check_inputs(args.policies, args.check_steps)
    ref = np.asarray(hc.episode_return(acts, qp, qv, backend="mujoco"), np.float64)
    got = np.asarray(f(acts, qp, qv), np.float64)
    err = float(np.nanmean(np.abs(got - ref)) / np.mean(np.abs(ref)))
    if index == 0:  # the model defaults: what every other lever is compared with
        np.save(args.ref_file, got)
    base = np.load(args.ref_file)
    vs_defaults = float(np.nanmax(np.abs(got - base)) / np.mean(np.abs(ref)))
    return dict(
        name=name,
        compile=first - best,
        rate=args.batch * args.steps / best,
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
    ap.add_argument(
        "--policies",
        default=None,
        help="run folder whose trained policies (best_params_*.npz) drive the accuracy check "
        "(default: 256 random controllers)",
    )
    ap.add_argument("--only", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--ref-file", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.only is not None:
        r = one(args.only, args)
        print(json.dumps(r))
        return
    import tempfile

    ref_file = str(Path(tempfile.mkdtemp()) / "defaults.npy")
    chosen = sorted(set([0] + (args.levers or list(range(len(LEVERS))))))
    import jax

    print(
        f"# MJX levers on {jax.devices()[0].device_kind}, batch {args.batch}, T={args.steps}, "
        f"error over {args.check_steps} steps vs MuJoCo C on "
        f"{'trained policies of ' + args.policies if args.policies else 'random controllers'}, "
        f"{time.strftime('%Y-%m-%d')}"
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
            *(["--policies", args.policies] if args.policies else []),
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
            effect = "changes results, within the float32 error floor: stays off"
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

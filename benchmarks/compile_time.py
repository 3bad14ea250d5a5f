"""How long XLA takes to compile a study's training programs on this host, against baselines.

A study trains every run of a body and episode length as one program; on a CPU its
compile is most of a scaled-down call.  Rows, each a fresh process (nothing cached):

- ``cpgjax``: as shipped, members of one structure traced as one member
  (:func:`cpgjax.trainer.structure`) and threefry unrolled on the CPU (:mod:`cpgjax.lowering`);
- ``members apart``: every distinct member traced on its own (the structure of each
  member is its essence);
- ``rolled threefry``: JAX's own CPU lowering of the hash (a loop per random call site);
- ``both``: members apart and rolled threefry (how cpgjax compiled before either);
- ``fusion emitters``: as shipped but with XLA's default CPU emitters
  (:data:`cpgjax.lowering.LOOP_EMITTERS` left out of ``XLA_FLAGS``).

Each row times the initial populations' program and the first chunk's (lowering and XLA's
compile apart) and checks that every member's states and metrics after ``--generations``
equal the first row's bit for bit.

    python benchmarks/compile_time.py noise     # the study's scaled-down program
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

ROWS = ("cpgjax", "members apart", "rolled threefry", "both", "fusion emitters")


def _row(study: str, row: str, generations: int, steps: int) -> dict:
    import jax
    import numpy as np

    from cpgjax import experiments, trainer

    if row in ("rolled threefry", "both"):
        from jax._src.random import threefry2x32 as impl
        from jax.extend.random import threefry2x32_p
        from jax.interpreters import mlir

        mlir.register_lowering(threefry2x32_p, impl._threefry2x32_cpu_lowering_rule, platform="cpu")
    if row in ("members apart", "both"):
        trainer.structure = trainer.essence  # each distinct member its own structure
    runs = experiments.study(study).runs
    configs = [m for r in runs for m in r.members("mujoco", generations=generations, steps=steps)]
    group = trainer.make_group(configs)
    keys = trainer.seed_keys([0, 1])
    out = {"members": len(configs), "distinct": len(trainer.distinct(configs)),
           "traced": len(trainer.structures(configs))}  # fmt: skip
    t0 = time.perf_counter()
    lowered = group.init_keys.lower(keys)
    t1 = time.perf_counter()
    init = lowered.compile()
    t2 = time.perf_counter()
    lowered = group.run_chunk.lower(jax.eval_shape(group.init_keys, keys), generations)
    t3 = time.perf_counter()
    chunk = lowered.compile()
    t4 = time.perf_counter()
    out |= {"init lower s": t1 - t0, "init compile s": t2 - t1,
            "chunk lower s": t3 - t2, "chunk compile s": t4 - t3}  # fmt: skip
    states, metrics = chunk(init(keys))
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((states, metrics)):
        h.update(np.asarray(leaf).tobytes())
    out["digest"] = h.hexdigest()[:16]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", nargs="?", default="noise")
    ap.add_argument("--generations", type=int, default=2)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--row", choices=ROWS, help=argparse.SUPPRESS)  # one row, in a child
    args = ap.parse_args()
    if args.row:
        print(json.dumps(_row(args.study, args.row, args.generations, args.steps)))
        return
    print(f"{args.study}: {args.generations} generations of {args.steps} steps, 2 seeds")
    print("| row | members (distinct, traced) | init lower + compile s | chunk lower + compile s "
          "| total s | same numbers |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    first = None
    for row in ROWS:
        cmd = [sys.executable, __file__, args.study, "--row", row,
               "--generations", str(args.generations), "--steps", str(args.steps)]  # fmt: skip
        env = dict(os.environ)
        if row == "fusion emitters":  # names the option, so cpgjax.lowering adds nothing
            env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_cpu_use_fusion_emitters=true"
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
        r = json.loads(out)
        first = first or r["digest"]
        total = sum(v for k, v in r.items() if k.endswith(" s"))
        print(f"| {row} | {r['members']} ({r['distinct']}, {r['traced']}) "
              f"| {r['init lower s']:.1f} + {r['init compile s']:.1f} "
              f"| {r['chunk lower s']:.1f} + {r['chunk compile s']:.1f} | {total:.1f} "
              f"| {'yes' if r['digest'] == first else 'NO'} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()

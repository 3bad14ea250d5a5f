"""Wall time of the paper grid: 4 experiments x 2 algorithms x N seeds, trained together.

The grid is one :func:`cpgjax.trainer.make_group` program: every generation simulates
all eight populations of every seed in one batched physics call.  The script times the
compile (first chunk), then ``--generations`` generations, and projects the 500-generation
wall time (compile + 500 x seconds per generation).  ``--full`` runs all 500 instead.
``--separately`` also times one EA and one PI^BB run alone, to show what running the
eight one after another would cost.

    python benchmarks/paper_grid.py --seeds 10 --generations 20        # on a GPU
"""

from __future__ import annotations

import argparse
import time

import generations_per_second as gps
import jax

from cpgjax import experiments, physics, trainer
from cpgjax.algorithms import registry


def time_group(configs, seeds: int, gens: int, chunk: int) -> dict:
    """Compile seconds and seconds per generation of ``configs`` trained together."""
    g = trainer.make_group(configs)
    repeats = max(1, -(-gens // chunk))
    first, per_call = gps.time_chunk(g, seeds, chunk, repeats)
    per_gen = per_call / chunk
    evals = sum(a.evaluations_per_step for a in g.algorithms) * seeds
    return dict(
        compile=first - per_call,
        per_gen=per_gen,
        batch=evals,
        rate=evals * configs[0].eval_config.steps / per_gen,
        generations=chunk * (repeats + 1),
    )


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--generations", type=int, default=20, help="timed generations (default 20)")
    ap.add_argument("--chunk", type=int, default=10)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--backend", default="auto", choices=list(physics.BACKENDS))
    ap.add_argument("--full", action="store_true", help="time all 500 generations")
    ap.add_argument("--iterations", type=int, default=None, help="MJX solver iterations")
    ap.add_argument("--ls-iterations", type=int, default=None, help="MJX line-search iterations")
    ap.add_argument("--separately", action="store_true", help="also time single runs")
    args = ap.parse_args(argv)
    backend = physics.resolve(args.backend)[0]
    mjx = physics.MJXOptions(iterations=args.iterations, ls_iterations=args.ls_iterations)
    total = experiments.get("nominal").generations
    gens = total - args.chunk if args.full else args.generations
    configs = [
        experiments.config(
            e, a, steps=args.steps, backend=backend, engine=physics.EngineOptions(mjx=mjx)
        )
        for e in experiments.PAPER
        for a in registry.PAPER
    ]
    print(
        f"# paper grid: {len(configs)} runs x {args.seeds} seeds, T={args.steps}, {backend} on "
        f"{jax.devices()[0].device_kind}, JAX {jax.__version__}, {time.strftime('%Y-%m-%d')}, "
        f"MJX {mjx}"
    )
    print(
        "| what | episodes per generation | compile s | s per generation | env steps/s | "
        f"{total}-generation wall time (projected) |"
    )
    print("|---|---|---|---|---|---|")
    r = time_group(configs, args.seeds, gens, args.chunk)
    wall = r["compile"] + total * r["per_gen"]
    print(
        f"| the grid, trained together | {r['batch']} | {r['compile']:.1f} | "
        f"{r['per_gen']:.3f} | {r['rate']:,.0f} | {wall:.0f} s ({wall / 60:.1f} min) |",
        flush=True,
    )
    out = {"grid": r, "grid_wall": wall}
    if args.separately:
        alone = 0.0
        for alg in registry.PAPER:
            c = experiments.config("alternating_noisy", alg, steps=args.steps, backend=backend)
            s = time_group([c], args.seeds, args.chunk, args.chunk)
            w = s["compile"] + total * s["per_gen"]
            alone += 4 * w
            print(
                f"| alternating_noisy/{alg} alone | {s['batch']} | {s['compile']:.1f} | "
                f"{s['per_gen']:.3f} | {s['rate']:,.0f} | {w:.0f} s |",
                flush=True,
            )
        print(
            f"| the 8 runs one after another (4 x each alone) | | | | | {alone:.0f} s "
            f"({alone / 60:.1f} min) |"
        )
        out["sequential_wall"] = alone
    return out


if __name__ == "__main__":
    main()

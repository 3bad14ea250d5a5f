"""How cost grows with the work: population size, seeds vmapped together, compile time.

EA generations (population P, P children) for P in ``--populations`` with one seed, and
the paper's population for S in ``--seeds`` seeds in one compiled call.  Writes a
markdown table and two PNGs (throughput; compile time) to ``--out``.

    python benchmarks/scaling.py --steps 100                    # CPU
    python benchmarks/scaling.py --backend mjx --steps 1000     # GPU
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from generations_per_second import time_chunk  # noqa: E402

from cpgjax import experiments, io, physics, trainer  # noqa: E402
from cpgjax.algorithms import ea  # noqa: E402


def measure(backend: str, pop: int, seeds: int, steps: int, gens: int) -> dict:
    cfg = experiments.config(
        "alternating_noisy",
        "ea",
        steps=steps,
        backend=backend,
        settings=ea.EAConfig(pop_size=pop, n_children=pop),
    )
    first, dt = time_chunk(trainer.make_train(cfg), seeds, gens)
    episodes = 2 * pop * seeds
    return dict(
        population=pop,
        seeds=seeds,
        episodes=episodes,
        compile=max(first - dt, 0.0),
        gens_per_s=gens / dt,
        steps_per_s=gens * episodes * steps / dt,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--gens", type=int, default=2)
    ap.add_argument("--populations", nargs="+", type=int, default=[10, 100, 1000, 10000])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 10, 100])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = ap.parse_args(argv)
    device = jax.devices()[0].device_kind
    tag = "gpu" if jax.default_backend() != "cpu" else "cpu"
    rows = []
    for p in args.populations:
        rows.append(measure(args.backend, p, 1, args.steps, args.gens))
        print(rows[-1], flush=True)
    for s in args.seeds:
        rows.append(measure(args.backend, 10, s, args.steps, args.gens))
        print(rows[-1], flush=True)

    head = (
        f"# scaling on {device} ({physics.resolve(args.backend)[0]}), "
        f"T={args.steps}, {time.strftime('%Y-%m-%d')}\n\n"
        "| population | seeds | episodes/gen | compile s | gen/s | env steps/s |\n"
        "|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r['population']} | {r['seeds']} | {r['episodes']} | {r['compile']:.1f} | "
        f"{r['gens_per_s']:.3f} | {r['steps_per_s']:,.0f} |\n"
        for r in rows
    )
    io.write_text(args.out / f"scaling_{tag}.md", head + body)
    print(head + body)

    pops = [r for r in rows[: len(args.populations)]]
    seeds = [r for r in rows[len(args.populations) :]]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].loglog(
        [r["episodes"] for r in pops],
        [r["steps_per_s"] for r in pops],
        "o-",
        label="population grows (1 seed)",
    )
    ax[0].loglog(
        [r["episodes"] for r in seeds],
        [r["steps_per_s"] for r in seeds],
        "s--",
        label="seeds grow (population 10)",
    )
    ax[0].set_xlabel("episodes per generation")
    ax[0].set_ylabel("env steps/s")
    ax[0].legend()
    ax[0].grid(alpha=0.3, which="both")
    ax[1].semilogx([r["population"] for r in pops], [r["compile"] for r in pops], "o-")
    ax[1].set_xlabel("population")
    ax[1].set_ylabel("compile s")
    ax[1].grid(alpha=0.3, which="both")
    fig.suptitle(f"cpgjax scaling on {device}, T={args.steps}")
    io.write_figure(args.out / f"scaling_{tag}.png", fig)
    return rows


if __name__ == "__main__":
    main()

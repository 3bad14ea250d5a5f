"""Command line: ``python -m cpgjax.run EXPERIMENT`` trains, evaluates and reports.

For each algorithm (EA and/or PI^BB) it trains every seed at once, then evaluates the
best policy of each seed on every CPG set with and without signal noise, and writes to
the output folder:

- ``metrics.csv``: experiment, algorithm, seed, generation, best, mean, env_steps, wall_seconds
- ``reward_curve.png``: rolling mean of the best per generation, mean over seeds, 95% band
- ``best_params_<algorithm>.npz``: the best parameters per seed (flat and as weights/centres)
- ``summary.json``: configuration, final rewards, the per-set evaluation table
- ``checkpoints/``: orbax checkpoints (``--resume`` continues from the latest)

Both algorithms train together: each generation simulates both populations in one
batched physics call.  ``python -m cpgjax.run all`` trains every experiment and
algorithm together the same way (the whole paper grid as one program; on a GPU one
wide MJX batch), writes each experiment into ``--out/<experiment>`` (default ``runs/``)
and then the report (:mod:`cpgjax.report`) to ``--out/report``.

Bad input prints one line and exits with code 2; Ctrl-C saves a checkpoint and exits 130.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import sys
import time
from pathlib import Path

DEFAULTS = dict(
    algorithm="both",
    generations=None,
    steps=None,
    backend="auto",
    seed=0,
    seeds=None,
    chunk=10,
    checkpoint_every=5,
    eval_episodes=5,
    window=20,
    mjx_iterations=None,
    mjx_ls_iterations=None,
    warp_graph=None,
    morphology=None,
    protocol="paper",
    noise=None,
    cpg_assignment=None,
    start_phase=None,
)
CONFIG_FILE = "config.json"


def strategy_settings() -> dict:
    """``prefix -> settings dataclass`` of the strategies: the CLI's flags come from these."""
    from cpgjax.algorithms import ea, evosax_es, pibb

    return {"ea": ea.EAConfig, "pibb": pibb.PIBBConfig, "es": evosax_es.ESConfig}


def _setting_fields():
    """``(prefix, dataclass, field, option name)`` of every strategy setting."""
    import dataclasses

    for prefix, cls in strategy_settings().items():
        for f in dataclasses.fields(cls):
            yield prefix, cls, f, f"{prefix}_{f.name}"


ALIASES = {"ea_mutation_fraction": "--mutation-fraction", "ea_mutation_sigma": "--mutation-sigma"}
DEFAULTS.update({name: None for *_, name in _setting_fields()})


def build_parser() -> argparse.ArgumentParser:
    from cpgjax import cpg, evaluate, experiments, morphologies, physics
    from cpgjax.algorithms import registry

    p = argparse.ArgumentParser(
        prog="python -m cpgjax.run",
        description="Train open-loop CPG-RBFN locomotion controllers (Half Cheetah, Ant, "
        "Walker2d) with the paper's EA and PI^BB, or any registered strategy.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "experiment",
        help="one of: "
        + ", ".join(experiments.EXPERIMENTS)
        + "; or all: the paper's four into --out/<name> (default runs/), then the report",
    )
    p.add_argument(
        "--algorithm",
        type=str,
        default=None,
        help="which method(s) to train, comma-separated: "
        + ", ".join(registry.STRATEGIES)
        + "; both: the paper's ea and pibb (default: both)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="number of seeds trained together (default: 2 on the mujoco CPU backend, "
        "10 on warp and mjx)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="first seed; seeds are S..S+N-1 (default: 0)"
    )
    p.add_argument(
        "--generations",
        type=int,
        default=None,
        help="generations (EA) or epochs (PI^BB) (default: the paper's 500)",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="episode length in env steps (default: the paper's 1000)",
    )
    p.add_argument(
        "--backend",
        choices=list(physics.BACKENDS),
        default=None,
        help="physics: mujoco (MuJoCo C on the host's cores), warp (MuJoCo Warp, GPU), "
        "mjx (MJX's JAX implementation); auto picks the fastest measured on the host: "
        "warp on a CUDA device with warp-lang, else mujoco (default: auto)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: runs/EXPERIMENT)"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its checkpoint"
    )
    p.add_argument(
        "--force", action="store_true", help="delete an existing run in --out and start over"
    )
    p.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="generations per compiled call between progress updates (default: 10)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        help="write a checkpoint every N chunks (default: 5)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="episodes per policy, CPG set and noise level in the final evaluation (default: 5)",
    )
    p.add_argument(
        "--window", type=int, default=None, help="rolling-mean window of the curves (default: 20)"
    )
    p.add_argument(
        "--mjx-iterations",
        type=int,
        default=None,
        help="mjx only: cap on the constraint solver's iterations (default: the model's, 100)",
    )
    p.add_argument(
        "--mjx-ls-iterations",
        type=int,
        default=None,
        help="mjx only: line-search iterations per solver iteration (default: the model's, 50); "
        "fewer are much faster on a GPU and change results slightly (benchmarks/README.md)",
    )
    p.add_argument(
        "--morphology",
        choices=list(morphologies.MORPHOLOGIES),
        default=None,
        help="the body to train (default: the experiment's; Half Cheetah for the paper's four)",
    )
    p.add_argument(
        "--warp-graph",
        choices=list(physics.WARP_GRAPHS),
        default=None,
        help="warp only: one CUDA graph per env step (step, default) or per episode; "
        "results are the same",
    )
    g = p.add_argument_group(
        "protocol",
        "where the paper's text and its authors' code differ (docs/results.md); the "
        "defaults are the paper's text",
    )
    g.add_argument(
        "--protocol",
        choices=list(experiments.PROTOCOLS),
        default=None,
        help="a named reading: paper (default), or authors-code (noise state, "
        "cpg-assignment individual, start-phase fixed); the three flags below override it",
    )
    g.add_argument(
        "--noise",
        choices=list(cpg.NOISE_PLACEMENTS),
        default=None,
        help="signal: noise on the CPG signal only; state: in the oscillator, fed back",
    )
    g.add_argument(
        "--cpg-assignment",
        choices=list(experiments.CPG_ASSIGNMENTS),
        default=None,
        help="alternating tests: a CPG set per evaluation, or per EA individual (kept)",
    )
    g.add_argument(
        "--start-phase",
        choices=list(evaluate.START_PHASES),
        default=None,
        help="a new individual's first episode: random phase, or fixed (the a1 maximum)",
    )
    g = p.add_argument_group(
        "strategy settings",
        "every field of the strategies' settings (EAConfig, PIBBConfig, ESConfig); the "
        "defaults are the paper's (Table I) and, for the evosax baselines, ESConfig's",
    )
    for _, cls, f, name in _setting_fields():
        flags = ["--" + name.replace("_", "-")] + ([ALIASES[name]] if name in ALIASES else [])
        g.add_argument(
            *flags,
            dest=name,
            type=type(f.default),
            default=None,
            metavar="N" if isinstance(f.default, int) else "X",
            help=f"{cls.__name__}.{f.name} (default {f.default})",
        )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--devices",
        type=int,
        default=None,
        help="local devices to shard the seeds over (default: all on mjx, 1 on mujoco)",
    )
    p.add_argument(
        "--coordinator",
        default=None,
        help="multi-host: address:port of process 0 (or CPGJAX_COORDINATOR)",
    )
    p.add_argument(
        "--num-processes",
        type=int,
        default=None,
        help="multi-host: number of processes (or CPGJAX_NUM_PROCESSES)",
    )
    p.add_argument(
        "--process-id",
        type=int,
        default=None,
        help="multi-host: this process's index (or CPGJAX_PROCESS_ID)",
    )
    return p


class UsageError(Exception):
    """Bad command-line input: one line, exit code 2."""


def _options(args: argparse.Namespace) -> dict:
    """Resolved options: command line, else the resumed run's, else the defaults."""
    from cpgjax import experiments, physics

    if args.experiment != "all":
        experiments.get(args.experiment)
    out = args.out or Path("runs") / ("" if args.experiment == "all" else args.experiment)
    given = {k: getattr(args, k) for k in DEFAULTS if getattr(args, k) is not None}
    saved = {}
    if args.resume:
        if not (out / CONFIG_FILE).exists():
            raise UsageError(f"nothing to resume in {out}: no {CONFIG_FILE} there")
        from cpgjax import io

        saved = io.read_json(out / CONFIG_FILE)
        if saved.get("experiment") != args.experiment:
            raise UsageError(
                f"{out} holds experiment {saved.get('experiment')!r}, not {args.experiment!r}"
            )
    opts = dict(DEFAULTS)
    opts.update({k: v for k, v in saved.items() if k in DEFAULTS})
    opts.update(given)
    opts["experiment"], opts["out"] = args.experiment, out
    base = experiments.PROTOCOLS[opts["protocol"]]
    for field in ("noise", "cpg_assignment", "start_phase"):
        # a named protocol on the command line sets what no flag of its own sets
        if field not in given and (opts[field] is None or "protocol" in given):
            opts[field] = getattr(base, field)
    for _, _, f, name in _setting_fields():
        if opts[name] is None:
            opts[name] = f.default
    strategy_configs(opts)  # validates them
    backend = physics.resolve_backend(opts["backend"])
    if opts["seeds"] is None:
        opts["seeds"] = 2 if backend == "mujoco" else 10
    for name, low in [
        ("seeds", 1),
        ("generations", 1),
        ("steps", 1),
        ("chunk", 1),
        ("checkpoint_every", 1),
        ("eval_episodes", 1),
        ("window", 1),
        ("seed", 0),
        ("mjx_iterations", 1),
        ("mjx_ls_iterations", 1),
    ]:
        v = opts[name]
        if v is not None and v < low:
            flag = "--" + name.replace("_", "-")
            raise UsageError(f"{flag}={v} is out of range; allowed: >= {low}")
    solver = [k for k in ("mjx_iterations", "mjx_ls_iterations") if opts[k] is not None]
    if solver and backend != "mjx":
        flag = "--" + solver[0].replace("_", "-")
        raise UsageError(f"{flag} applies to the mjx backend only; the backend is {backend}")
    if opts["warp_graph"] is not None and backend != "warp":
        raise UsageError(f"--warp-graph applies to the warp backend only; the backend is {backend}")
    if opts["seed"] + opts["seeds"] > SEED_LIMIT:
        raise UsageError(
            f"--seed={opts['seed']} with --seeds={opts['seeds']} runs past seed 2**64 - 1; "
            f"allowed: --seed + --seeds <= 2**64"
        )
    for name, high in [
        ("generations", MAX_GENERATIONS),
        ("steps", MAX_STEPS),
        ("window", MAX_GENERATIONS),
    ]:
        if opts[name] is not None and opts[name] > high:
            raise UsageError(f"--{name}={opts[name]} is out of range; allowed: <= {high:,}")
    if args.devices is not None:
        from cpgjax.runner import CALLBACK_BACKENDS

        if backend in CALLBACK_BACKENDS and args.devices != 1:
            raise UsageError(
                f"--devices={args.devices} is for the mjx backend; the {backend} backend "
                "simulates each generation in one host call (on every core, or on one GPU): "
                "allowed: --devices 1"
            )
    _check_out_writable(out)
    return opts


SEED_LIMIT = 2**64
MAX_GENERATIONS = 1_000_000
MAX_STEPS = 1_000_000
BYTES_PER_EPISODE_STEP = 1024
"""A generous bound on the memory one episode-step of a batch costs (signal, kernels, actions)."""


def strategy_configs(opts: dict) -> dict:
    """``prefix -> settings instance`` from resolved options; UsageError naming the flag."""
    values: dict[str, dict] = {prefix: {} for prefix in strategy_settings()}
    for prefix, _, f, name in _setting_fields():
        values[prefix][f.name] = opts[name]
    out = {}
    for prefix, cls in strategy_settings().items():
        try:
            out[prefix] = cls(**values[prefix])
        except ValueError as e:
            raise UsageError(f"--{prefix}-{str(e).replace('_', '-')}") from None
    return out


def _algorithms(value: str) -> list[str]:
    """``--algorithm``: comma-separated registered names, or ``both`` (the paper's two)."""
    from cpgjax import experiments

    names = [n.strip() for n in value.split(",") if n.strip()]
    out = []
    for n in names or [value]:
        for m in experiments.ALGORITHMS if n == "both" else [n]:
            try:
                experiments.check_algorithm(m)
            except ValueError as e:
                raise UsageError(f"--algorithm: {e}") from None
            if m not in out:
                out.append(m)
    return out


def _check_out_writable(out: Path) -> None:
    """UsageError unless ``out`` (or the folder it would be created in) is writable."""
    import os

    p = out
    while not p.exists() and p != p.parent:
        p = p.parent
    if p.exists() and not (p.is_dir() and os.access(p, os.W_OK | os.X_OK)):
        raise UsageError(f"--out {out} is not writable (no write permission on {p})")


def _memory_limit_bytes() -> tuple[float, str]:
    """What one batch may use: the accelerator's memory, else the host's RAM."""
    import os

    import jax

    stats = jax.devices()[0].memory_stats() or {}
    if stats.get("bytes_limit"):
        return float(stats["bytes_limit"]), "device memory"
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")), "memory"


def _check_request(opts: dict, configs: list, algorithms: list) -> None:
    """UsageError when a generation's batch, the final evaluation or the run cannot fit."""
    from cpgjax import cpg

    steps, seeds = configs[0].eval_config.steps, opts["seeds"]
    limit, what = _memory_limit_bytes()
    per_seed = sum(a.evaluations_per_step for a in algorithms)
    checks = [
        ("--seeds", seeds, per_seed, "episodes per generation"),
        (
            "--eval-episodes",
            opts["eval_episodes"],
            seeds * len(cpg.SET_NAMES),
            "evaluation episodes",
        ),
    ]
    for flag, value, per_unit, name in checks:
        need = value * per_unit * steps * BYTES_PER_EPISODE_STEP
        if need > 0.8 * limit:
            most = max(int(0.8 * limit // (per_unit * steps * BYTES_PER_EPISODE_STEP)), 0)
            raise UsageError(
                f"{flag}={value} asks for {value * per_unit:,} {name} of {steps} steps, about "
                f"{need / 1e9:,.0f} GB; this machine has {limit / 1e9:,.0f} GB of {what}; "
                f"allowed: {flag} <= {most:,} at --steps {steps}"
            )


def _prepare_out(out: Path, resume: bool, force: bool) -> None:
    if resume and force:
        raise UsageError("--resume and --force contradict each other; pass one")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    populated = out.exists() and any(out.iterdir())
    if populated and not resume:
        is_run = (out / CONFIG_FILE).exists() or (out / "checkpoints").exists()
        if not force:
            raise UsageError(
                f"{out} already holds a run; pass --resume to continue it or --force to start over"
            )
        if not is_run:
            raise UsageError(f"--force refused: {out} is not a cpgjax run folder")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from cpgjax import distributed, experiments, report

    distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    if args.experiment != "all":
        _run(args, [args.experiment])
        return 0
    out = _run(args, list(experiments.PAPER))
    if distributed.is_main():
        print(f"report:  {report.write(out, out / 'report')}")
    return 0


def _run(args: argparse.Namespace, names: list[str]) -> Path:
    """Train every algorithm of every named experiment together, then write their outputs.

    One experiment writes into ``--out``; several (``all``) into ``--out/<experiment>``,
    with the group's config and checkpoints in ``--out``.  Returns ``--out``.
    """
    import jax

    from cpgjax import distributed, experiments, io, physics, runner, trainer

    opts = _options(args)
    out: Path = opts["out"]
    main = distributed.is_main()
    algs = _algorithms(opts["algorithm"])
    backend = physics.resolve_backend(opts["backend"])
    why = physics.choose_backend()[1] if opts["backend"] == "auto" else "asked for (--backend)"
    record = {k: (str(v) if isinstance(v, Path) else v) for k, v in opts.items()}
    devices = args.devices
    engine = physics.EngineOptions(
        physics.MJXOptions(
            iterations=opts["mjx_iterations"], ls_iterations=opts["mjx_ls_iterations"]
        ),
        physics.WarpOptions(opts["warp_graph"] or "step"),
    )
    protocol = experiments.Protocol(opts["noise"], opts["cpg_assignment"], opts["start_phase"])
    settings = strategy_configs(opts)
    mutation = settings["ea"]
    configs = [
        trainer.TrainConfig(
            name,
            a,
            opts["generations"],
            opts["steps"],
            backend,
            ea=settings["ea"],
            pibb=settings["pibb"],
            es=settings["es"],
            protocol=protocol,
            engine=engine,
            morphology=opts["morphology"],
        )
        for name in names
        for a in algs
    ]
    _check_request(opts, configs, [trainer.build_algorithm(c) for c in configs])
    seeds = list(range(opts["seed"], opts["seed"] + opts["seeds"]))
    block = distributed.local_block(len(seeds))
    distributed.devices_for(block.stop - block.start, devices)
    # everything is checked: only now is the output folder touched
    if main:
        _prepare_out(out, args.resume, args.force)
    distributed.barrier("prepared")

    def write_config():  # once the checkpoint is verified: a refused resume changes nothing
        if main:
            io.write_json(out / CONFIG_FILE, record)

    g_total, steps = configs[0].n_generations, configs[0].eval_config.steps
    if main:
        what = (
            f"{names[0]} ({experiments.get(names[0]).description})"
            if len(names) == 1
            else f"{len(names)} experiments"
        )
        print(
            f"cpgjax: {what}; {', '.join(algs)}; {len(seeds)} seed(s); "
            f"{g_total} generations of {steps} steps; "
            f"{len(configs)} run(s) trained together",
            flush=True,
        )
        print(
            f"protocol: {opts['protocol']} (noise {protocol.noise}, CPG set per "
            f"{protocol.cpg_assignment}, start phase {protocol.start_phase}); EA mutates "
            f"{mutation.mutation_fraction:g} of the parameters with sigma "
            f"{mutation.mutation_sigma:g}",
            flush=True,
        )
        print(f"backend: {backend} on {jax.devices()[0].device_kind} ({why})", flush=True)
    t_start = time.perf_counter()
    results = runner.run_group(
        configs,
        seeds,
        out / "checkpoints",
        resume=args.resume,
        chunk=opts["chunk"],
        checkpoint_every=opts["checkpoint_every"],
        progress=not args.quiet,
        devices=devices,
        on_ready=write_config,
    )
    train_seconds = time.perf_counter() - t_start
    if not main:
        return out
    print(f"trained in {train_seconds:.1f} s", flush=True)
    for name in names:
        sub = out if len(names) == 1 else out / name
        mine = {r.config.algorithm: r for r in results if r.config.experiment == name}
        _write_outputs(sub, name, mine, dict(record, experiment=name), opts, train_seconds, why)
    return out


def _write_outputs(
    out: Path,
    name: str,
    results: dict,
    record: dict,
    opts: dict,
    train_seconds: float,
    backend_reason: str,
) -> None:
    """An experiment's folder: config, metrics, evaluation, parameters, curve, summary."""
    import dataclasses

    import jax
    import numpy as np

    from cpgjax import evaluate, experiments, io, physics, plots, stats

    exp = experiments.get(name)
    out.mkdir(parents=True, exist_ok=True)
    io.write_json(out / CONFIG_FILE, record)
    _write_metrics(out, name, results)
    first = next(iter(results.values()))
    summary = {
        "experiment": name,
        "description": exp.description,
        "backend": physics.resolve_backend(first.config.eval_config.backend),
        "backend_reason": backend_reason,
        "device": jax.devices()[0].device_kind,
        "seeds": first.seeds,
        "generations": first.config.n_generations,
        "steps": first.config.eval_config.steps,
        "train_seconds_this_session": train_seconds,
        "protocol": dataclasses.asdict(first.config.protocol),
        "protocol_name": opts["protocol"],
        "ea": dataclasses.asdict(first.config.ea),
        "pibb": dataclasses.asdict(first.config.pibb),
        "es": dataclasses.asdict(first.config.es),
        "algorithms": {},
    }
    table = []
    for a, r in results.items():
        ec = r.config.eval_config
        thetas = jax.numpy.asarray(r.best_params)
        rows = evaluate.assess(
            ec, thetas, jax.random.key(10_000 + opts["seed"]), episodes=opts["eval_episodes"]
        )
        un = jax.vmap(lambda t, ec=ec: evaluate.unravel(ec, t))(thetas)
        arrays = {"theta": r.best_params, "seeds": np.asarray(r.seeds), "weights": un.weights}
        if un.centres is not None:
            arrays["centres"] = un.centres
        io.write_npz(out / f"best_params_{a}.npz", **arrays)
        final = plots.rolling_mean(r.best, opts["window"])[:, -1]
        summary["algorithms"][a] = {
            "learn_centres": ec.network.learn_centres,
            "final_best_rolling_mean": dict(stats.summary(final), per_seed=final.tolist()),
            "final_generation_best": r.best[:, -1].tolist(),
            "wall_seconds": float(r.wall[-1]) if len(r.wall) else 0.0,
            "env_steps_per_seed": int(r.env_steps[-1]),
            "evaluation": rows,
        }
        table += [(a, row) for row in rows]
    curve = plots.reward_curve(
        out / "reward_curve.png",
        {a: r.best for a, r in results.items()},
        f"{name}: {exp.description}",
        window=opts["window"],
    )
    io.write_json(out / "summary.json", summary)

    print()
    print(f"== {name}")
    print(f"{'algorithm':9} {'CPG set':8} {'noise':>5} {'return':>9} {'velocity m/s':>13}")
    for a, row in table:
        print(
            f"{a:9} {row['cpg_set']:8} {row['noise_sigma']:5.2f} {row['mean_return']:9.1f} "
            f"{row['mean_velocity']:13.2f}"
        )
    print()
    for a, s in summary["algorithms"].items():
        f = s["final_best_rolling_mean"]
        print(
            f"{a}: final best (rolling mean {opts['window']}) {f['mean']:.1f} ± {f['ci95']:.1f} "
            f"(95% CI over {f['n']} seeds)"
        )
    print(f"figure:  {curve}")
    print(f"metrics: {out / 'metrics.csv'}")
    print(f"summary: {out / 'summary.json'}")


def _write_metrics(out: Path, experiment: str, results: dict) -> None:
    from cpgjax import io

    rows = []
    for a, r in results.items():
        for i, seed in enumerate(r.seeds):
            for g in range(r.best.shape[1]):
                rows.append(
                    [
                        experiment,
                        a,
                        seed,
                        g + 1,
                        f"{r.best[i, g]:.6g}",
                        f"{r.mean[i, g]:.6g}",
                        int(r.env_steps[g]),
                        f"{r.wall[g]:.3f}",
                    ]
                )
    io.write_csv(
        out / "metrics.csv",
        [
            "experiment",
            "algorithm",
            "seed",
            "generation",
            "best",
            "mean",
            "env_steps",
            "wall_seconds",
        ],
        rows,
    )


def main(argv=None) -> int:
    """Entry point; returns the exit code."""
    from cpgjax.runner import Interrupted, RunError

    try:
        return _main(argv)
    except (UsageError, RunError, ValueError) as e:
        print(f"cpgjax.run: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a folder or file the run cannot write (disk full, permissions)
        from cpgjax import io

        print(f"cpgjax.run: error: {io.os_error_text(e)}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"\ncpgjax.run: interrupted: {e}; continue with --resume", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(
            "\ncpgjax.run: interrupted; continue with --resume from the last checkpoint",
            file=sys.stderr,
        )
        return 130


def console_main() -> None:
    """The ``cpgjax`` script and ``python -m cpgjax.run``: exit with :func:`main`'s code.

    After Ctrl-C the process ends at once (``os._exit``): the checkpoint and every output
    are already on disk, and tearing the interpreter down while XLA's threads and the
    physics engine's callbacks are still in flight can crash it.
    """
    import os

    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":
    console_main()

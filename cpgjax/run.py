"""Command line: ``python -m cpgjax.run EXPERIMENT`` trains, evaluates and reports.

Every strategy of the run (the paper's EA and PI^BB by default) trains every seed at
once, all of them in one batched physics call per generation; then the best policy of
each seed is evaluated on every CPG set with and without noise, and the output folder
gets ``metrics.csv``, ``reward_curve.png``, ``best_params_<strategy>.npz``,
``summary.json``, ``config.json`` (the run's configuration tree, :mod:`cpgjax.config`)
and ``checkpoints/``.  ``python -m cpgjax.run all`` trains the paper's four experiments
together the same way, writes each into ``--out/<experiment>`` (default ``runs/``) and then
the report (:mod:`cpgjax.report`).

The flags are generated from the configuration tree (:mod:`cpgjax.cli`).  Bad input
prints one line and exits with code 2, before anything is written; Ctrl-C (exit 130) and
SIGTERM (exit 143) write a checkpoint first; ``--budget-minutes`` stops the same way
(exit 3) when the time is up.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
import time
from pathlib import Path

from cpgjax import interrupts

CONFIG_FILE = "config.json"
BYTES_PER_EPISODE_STEP = 1024
"""A generous bound on the memory one episode-step of a batch costs (signal, kernels, actions)."""
BUDGET_EXIT = 3
"""Exit code of a run stopped by ``--budget-minutes`` (resumable)."""


def build_parser() -> argparse.ArgumentParser:
    from cpgjax import cli, experiments
    from cpgjax.algorithms import registry

    p = argparse.ArgumentParser(
        prog="python -m cpgjax.run",
        description="Train open-loop CPG-RBFN locomotion controllers (Half Cheetah, Ant, "
        "Walker2d) with the paper's EA and PI^BB, or any registered strategy.",
    )
    p.add_argument(
        "experiment",
        help=f"one of: {', '.join(experiments.EXPERIMENTS)}; or all: the paper's four into "
        "--out/<name> (default runs/), then the report",
    )
    p.add_argument(
        "--algorithm",
        default=None,
        help=f"which strategies to train, comma-separated: {', '.join(registry.STRATEGIES)}; "
        "both: the paper's ea and pibb (default: both)",
    )
    p.add_argument("--out", type=str, default=None, help="output folder (default: runs/EXPERIMENT)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--force", action="store_true", help="delete the run in --out and start over")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--budget-minutes",
        type=float,
        default=None,
        help="stop cleanly with a checkpoint after this many minutes (exit 3; --resume continues)",
    )
    for name, what in (
        ("coordinator", "address:port of process 0"),
        ("num-processes", "number of processes"),
        ("process-id", "this process's index"),
    ):
        env = "CPGJAX_" + name.upper().replace("-", "_")
        p.add_argument(
            f"--{name}",
            type=str if name == "coordinator" else int,
            default=None,
            help=f"multi-host: {what} (or {env})",
        )
    cli.add_options(p)
    return p


def load_saved(out: Path):
    """The run saved in ``out`` (its config.json, migrated from the first format if need be)."""
    from cpgjax import checkpoints, cli, io, migrate
    from cpgjax import config as config_lib

    if not (out / CONFIG_FILE).exists():
        raise cli.UsageError(f"nothing to resume in {out}: no {CONFIG_FILE} there")
    data = io.read_json(out / CONFIG_FILE)
    if migrate.is_v1(data):
        found = checkpoints.steps(out / "checkpoints")
        backend = None  # the backend its numbers were made on: its checkpoints say, or its summary
        if found:
            fp = checkpoints.read_meta(out / "checkpoints", found[0]).get("fingerprint", {})
            backend = (fp.get("members") or [{}])[0].get("backend")
        elif (out / "summary.json").exists():
            backend = io.read_json(out / "summary.json").get("backend")
        from cpgjax import physics

        backend = backend or physics.resolve(data.get("backend") or "auto")[0]
        return migrate.migrate_v1(data, backend, "migrated from the first format")
    return config_lib.from_json(data, str(out / CONFIG_FILE))


def _config(args: argparse.Namespace):
    """The run's configuration, validated; ``--out``."""
    from cpgjax import cli, experiments

    if args.experiment != "all":
        experiments.get(args.experiment)
    if args.out == "":
        raise cli.UsageError("--out '' is empty; allowed: a folder name")
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / ("" if args.experiment == "all" else args.experiment)
    )
    if args.resume and args.force:
        raise cli.UsageError("--resume and --force contradict each other; pass one")
    saved = None
    if args.resume:
        saved = load_saved(out)
        if saved.name != args.experiment:
            raise cli.UsageError(f"{out} holds {saved.name!r}, not {args.experiment!r}")
    run = cli.build(args.experiment, args.algorithm, cli.given(args), args.protocol, saved)
    return run, out


def _check_memory(run) -> None:
    """UsageError when a generation's batch or the final evaluation cannot fit in memory."""
    import jax

    from cpgjax import cli, cpg, trainer

    stats = jax.devices()[0].memory_stats() or {}
    limit = float(
        stats.get("bytes_limit") or os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    )
    steps = run.members[0].steps
    per_seed = sum(trainer.build_algorithm(m).evaluations_per_step for m in run.members)
    per_eval = run.seeds * len(cpg.SET_NAMES) * len(run.members)
    for flag, value, per_unit, what in (
        ("--seeds", run.seeds, per_seed, "episodes per generation"),
        ("--eval-episodes", run.execution.eval_episodes, per_eval, "evaluation episodes"),
    ):
        need = value * per_unit * steps * BYTES_PER_EPISODE_STEP
        if need > 0.8 * limit:
            most = max(int(0.8 * limit // (per_unit * steps * BYTES_PER_EPISODE_STEP)), 0)
            raise cli.UsageError(
                f"{flag}={value} asks for {value * per_unit:,} {what} of {steps} steps, about "
                f"{need / 1e9:,.0f} GB, more than this machine's {limit / 1e9:,.0f} GB; allowed: "
                f"{flag} <= {most:,} at --steps {steps}"
            )


def prepare_out(out: Path, resume: bool, force: bool) -> None:
    """Check and create the output folder (UsageError when it may not be used)."""
    from cpgjax import cli

    if resume and force:
        raise cli.UsageError("--resume and --force contradict each other; pass one")
    if out.exists() and not out.is_dir():
        raise cli.UsageError(f"--out {out} is a file, not a folder")
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise cli.UsageError(f"--out {out} cannot be made: {probe} is a file")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise cli.UsageError(f"--out {out} is not writable (no write permission on {probe})")
    if out.exists() and any(out.iterdir()) and not resume:
        is_run = (out / CONFIG_FILE).exists() or (out / "checkpoints").exists()
        if not force:
            raise cli.UsageError(
                f"{out} already holds a run; pass --resume to continue it or --force to start over"
            )
        if not is_run:
            raise cli.UsageError(f"--force refused: {out} is not a cpgjax run folder")
        shutil.rmtree(out)


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from cpgjax import config as config_lib
    from cpgjax import distributed, io, outputs, progress, report, runner

    distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    run, out = _config(args)
    _check_memory(run)
    block = distributed.local_block(run.seeds)
    distributed.devices_for(block.stop - block.start, run.execution.devices)
    interrupts.check()
    main = distributed.is_main()
    if main:  # everything is checked: only now is the output folder touched
        prepare_out(out, args.resume, args.force)
        out.mkdir(parents=True, exist_ok=True)
    distributed.barrier("prepared")
    if main:
        _print_header(run)

    def write_config() -> None:  # once the checkpoint is verified: a refused resume changes nothing
        if main:
            io.write_json(out / CONFIG_FILE, config_lib.to_json(run))

    deadline = None if args.budget_minutes is None else time.monotonic() + 60 * args.budget_minutes
    folders = outputs.folders(run, out)
    fns = [progress.console(enabled=not args.quiet), progress.metrics_csv([folders])]
    if run.execution.tensorboard:
        fns.append(progress.tensorboard(out / "tensorboard"))
    t0 = time.perf_counter()
    results = runner.run_group(
        run.members,
        run.seed_list,
        out / "checkpoints",
        execution=run.execution,
        resume=args.resume,
        progress_fn=progress.combine(*fns),
        should_stop=(lambda: "budget" if time.monotonic() > deadline else None)
        if deadline
        else None,
        on_ready=write_config,
        legacy_fingerprint=run.legacy_fingerprint,
    )
    seconds = time.perf_counter() - t0
    interrupts.check()  # a signal during the last chunk: stop before the evaluation
    if not main:
        return 0
    print(f"trained in {seconds:.1f} s", flush=True)
    outputs.write_run(run, out, results, seconds)
    if args.experiment == "all":
        print(f"report:  {report.write(out, out / 'report')}")
    return 0


def _print_header(run) -> None:
    import jax

    m = run.members[0]
    what = f"{run.name}" if len(run.experiments) == 1 else f"{len(run.experiments)} experiments"
    print(
        f"cpgjax: {what}; {', '.join(run.strategies)}; {run.seeds} seed(s) from {run.seed}; "
        f"{m.generations} generations of {m.steps} steps; {len(run.members)} run(s) trained "
        "together",
        flush=True,
    )
    print(f"protocol: {m.protocol.describe()}", flush=True)
    print(
        f"backend: {run.backend} on {jax.devices()[0].device_kind} ({run.backend_reason})",
        flush=True,
    )


def main(argv=None) -> int:
    """Entry point; returns the exit code."""
    interrupts.install()
    from cpgjax import cli, fields, io
    from cpgjax.runner import Interrupted, RunError

    try:
        return _main(argv)
    except (cli.UsageError, RunError, fields.ConfigError, ValueError, io.BadFile) as e:
        print(f"cpgjax.run: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a folder or file the run cannot write (disk full, permissions)
        print(f"cpgjax.run: error: {io.os_error_text(e)}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"\ncpgjax.run: {e}; continue with --resume", file=sys.stderr)
        return interrupts.EXIT_CODES[e.signal] if e.signal else BUDGET_EXIT
    except interrupts.Stopped as e:
        print(f"\ncpgjax.run: interrupted ({e}); continue with --resume", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("\ncpgjax.run: interrupted; continue with --resume", file=sys.stderr)
        return 130


def console_main() -> None:
    """The ``cpgjax`` script and ``python -m cpgjax.run``: exit with :func:`main`'s code.

    After a signal the process ends at once (``os._exit``): the checkpoint and every
    output are already on disk, and tearing the interpreter down while XLA's threads and
    the physics engine's callbacks are still in flight can crash it.
    """
    code = main()
    if code in (130, 143):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console_main()

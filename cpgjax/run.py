"""Command line: ``python -m cpgjax.run EXPERIMENT`` trains, evaluates and reports.

Every strategy of the run (the paper's EA and PI^BB by default) trains every seed at
once, all of them in one batched physics call per generation; then the best policy of
each seed is evaluated on every CPG set with and without noise, and the output folder
gets ``metrics.csv``, ``reward_curve.png``, ``best_params_<strategy>.npz``,
its summary, ``config.json`` (the run's configuration tree, :mod:`cpgjax.config`)
and ``checkpoints/``.  ``python -m cpgjax.run all`` trains the paper's four experiments
together the same way, writes each into ``--out/<experiment>`` (default ``runs/``) and then
the report (:mod:`cpgjax.report`).

The flags are generated from the configuration tree (:mod:`cpgjax.cli`).  Bad input
prints one line and exits with code 2, before anything is written; Ctrl-C (exit 130) and
SIGTERM (exit 143) write a checkpoint first; ``--budget-minutes`` stops the same way
(exit 3) when the time is up.  Every checkpoint also records the run's configuration, so
a folder that lost its config.json still resumes; ``--force`` deletes a run folder's
contents, or what an interrupted ``--force`` left of them, and says what it deletes.
"""

from __future__ import annotations

from cpgjax import interrupts

if __name__ == "__main__":  # honoured from here on, during the imports that follow too
    interrupts.install()

import argparse  # noqa: E402
import logging  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

BYTES_PER_EPISODE_STEP = 1024
"""A generous bound on the memory one episode-step of a batch costs (signal, kernels, actions)."""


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


def _config(args: argparse.Namespace):
    """The run's configuration, validated; ``--out``."""
    from cpgjax import cli, experiments, folders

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
        saved = folders.load_saved(out)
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
    per_eval = run.seeds * len(cpg.SET_NAMES)  # one member's episodes at a time (outputs)
    for flag, value, per_unit, what in (
        ("--seeds", run.seeds, per_seed, "episodes per generation"),
        ("--eval-episodes", run.execution.eval_episodes, per_eval, "evaluation episodes"),
    ):
        need = value * per_unit * steps * BYTES_PER_EPISODE_STEP
        if need <= 0.8 * limit:
            continue
        most = max(int(0.8 * limit // (per_unit * steps * BYTES_PER_EPISODE_STEP)), 0)
        text = (
            f"{flag}={value} asks for {value * per_unit:,} {what} of {steps} steps, about "
            f"{need / 1e9:,.0f} GB, more than this machine's {limit / 1e9:,.0f} GB"
        )
        if most >= 1:
            raise cli.UsageError(f"{text}; allowed: {flag} <= {most:,} at --steps {steps}")
        one = per_unit * steps * BYTES_PER_EPISODE_STEP  # even one seed (or episode) is too much
        shorter = int(0.8 * limit // (value * per_unit * BYTES_PER_EPISODE_STEP))
        if flag == "--seeds":
            flags = _population_flags(run)
            lower = f"a smaller population ({', '.join(flags)})" if flags else "fewer members"
        else:
            lower = f"fewer --seeds (now {run.seeds})"
        allowed = f"--steps <= {shorter:,} at {flag} {value}, or {lower}" if shorter else lower
        raise cli.UsageError(
            f"{text}; even {flag} 1 needs about {one / 1e9:,.0f} GB ({per_unit:,} {what} of "
            f"{steps} steps); allowed: {allowed}"
        )


def _population_flags(run) -> list[str]:
    """``--flag=value`` of the run's strategies' largest integer settings (population sizes)."""
    from cpgjax import cli

    strategies = {m.strategy: m.settings for m in run.members}
    found = sorted(
        ((getattr(strategies[o.node], o.field.name), o.flag) for o in cli.options()
         if o.node in strategies and o.field.type in (int, "int")),
        reverse=True,
    )  # fmt: skip
    top = found[0][0] if found else 0
    return [f"{flag}={value}" for value, flag in found if value > 1 and 10 * value >= top]


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    interrupts.check()  # a signal during the imports: stop before any work
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from cpgjax import distributed, folders

    distributed.initialize(args.coordinator, args.num_processes, args.process_id, "cpgjax.run")
    run, out = _config(args)
    _check_memory(run)
    block = distributed.local_block(run.seeds)
    distributed.devices_for(block.stop - block.start, run.execution.devices)
    interrupts.check()
    main = distributed.is_main()
    lock = None
    if main:  # everything is checked: only now is the output folder touched
        if args.resume and args.force:
            folders.prepare_out(out, args.resume, args.force)  # the contradiction, first
        lock = folders.writer_lock(out, "cpgjax.run")  # one writer per run folder
        try:
            folders.prepare_out(out, args.resume, args.force)
        except BaseException:
            lock.discard()
            raise
    try:
        return _train(args, run, out, main)
    finally:
        if lock is not None:
            lock.release()


def _train(args, run, out: Path, main: bool) -> int:
    """Train the checked run into ``out`` (its writer's lock held), write its outputs."""
    from cpgjax import checkpoints, distributed, folders, outputs, progress, report, runner
    from cpgjax import config as config_lib

    distributed.barrier("prepared")
    if main:
        _print_header(run)

    folder = folders.RunFolder(out)

    def write_config() -> None:  # once the checkpoint is verified: a refused resume changes nothing
        if main:
            folder.write_config(run)

    deadline = None if args.budget_minutes is None else time.monotonic() + 60 * args.budget_minutes
    member_folders = folders.experiment_folders(run, out)
    fns = [
        progress.console(enabled=not args.quiet, eval_episodes=run.execution.eval_episodes),
        progress.metrics_csv([member_folders]),
    ]
    if run.execution.tensorboard:
        fns.append(progress.tensorboard(out / "tensorboard"))
    resume = args.resume
    if resume and not checkpoints.steps(folder.checkpoints):
        done = _finished(run, out)
        if done is not None:  # say why it trains again, not only that there is no checkpoint
            resume = False
            if main:
                print(
                    f"cpgjax: {out} holds a finished run ({done} generations, says its "
                    f"{folders.SUMMARY_FILE}) but no checkpoint (checkpoints/ was deleted); "
                    "training it again: starting from generation 0",
                    flush=True,
                )
    t0 = time.perf_counter()
    results = runner.run_group(
        run.members,
        run.seed_list,
        folder.checkpoints,
        execution=run.execution,
        resume=resume,
        progress_fn=progress.combine(*fns),
        should_stop=(lambda: "budget" if time.monotonic() > deadline else None)
        if deadline
        else None,
        on_ready=write_config,
        legacy_fingerprint=run.legacy_fingerprint,
        continued_from=run.continued_from,
        meta={"config": config_lib.to_json(run)},  # a folder that loses config.json resumes
    )
    seconds = time.perf_counter() - t0
    interrupts.check()  # a signal during the last chunk: stop before the evaluation
    if not main:
        return 0
    print(f"trained in {seconds:.1f} s", flush=True)
    outputs.write_run(run, out, results, seconds, bar=not args.quiet)
    if args.experiment == "all" and not interrupts.requested():
        print(f"report:  {report.write(out, out / 'report')}")
    return _signal_after_training(out if args.experiment == "all" else None)


def _finished(run, out: Path) -> int | None:
    """The generations of the finished run in ``out`` (every experiment's folder is
    finished, :meth:`cpgjax.folders.RunFolder.finished_generations`), or None."""
    from cpgjax import folders

    found = folders.experiment_folders(run, out).values()
    done = [folders.RunFolder(f).finished_generations() for f in found]
    return None if not done or None in done else min(done)


def _signal_after_training(report_of: Path | None) -> int:
    """0, or the exit code of a signal received after training (the outputs are complete)."""
    name = interrupts.requested()
    if not name:
        return 0
    what = interrupts.describe(name)
    rest = f"; python -m cpgjax.report {report_of} writes the report" if report_of else ""
    print(f"\ncpgjax.run: {what} after training: the run's outputs are complete{rest}",
          file=sys.stderr, flush=True)  # fmt: skip
    return interrupts.EXIT_CODES[name]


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
    from cpgjax import io

    return io.exit_code("cpgjax.run", lambda: _main(argv), resume="continue with --resume")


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

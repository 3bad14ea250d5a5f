"""A finished run's folder: evaluate the policies, write the files, print the summary.

For each experiment of a run (:class:`~cpgjax.config.RunConfig`): the best policy of every
seed of every member is evaluated on every CPG set with and without noise (the run's own
noise placement), and the folder gets

- ``metrics.csv``: experiment, algorithm, seed, generation, best, mean, env_steps, wall_seconds
  (also kept current during training, :func:`cpgjax.progress.metrics_csv`);
- ``best_params_<strategy>.npz``: the best parameters per seed (flat and as weights/centres);
- ``summary.json``: the configuration (format, protocol, each strategy's settings),
  final rewards (mean, 95% CI), the per-set evaluation table;
- ``reward_curve.png`` (unless ``figures=False``): rolling mean of the best per generation.

summary.json is written last: a folder whose summary.json has the run's generation count
is complete.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cpgjax import config as config_lib
from cpgjax import fields, folders

EVAL_KEY_TAG = 2
"""The evaluation key of a run is its first seed's key folded with this (training uses 0, 1)."""


class Curve(NamedTuple):
    """A member's metrics so far (what :func:`write_metrics` needs)."""

    config: config_lib.TrainConfig
    seeds: list[int]
    best: np.ndarray  # [S, G]
    mean: np.ndarray  # [S, G]
    wall: np.ndarray  # [G]
    env_steps: np.ndarray  # [G]


def write_metrics(folder: Path, curves) -> Path:
    """``metrics.csv`` of the members ``curves`` (anything with :class:`Curve`'s fields)."""
    return folders.RunFolder(folder).write_metrics(curves)


def evaluation_key(seed: int):
    """The key of a run's final evaluation: its first seed's key, folded (distinct for every
    seed in ``[0, 2**64)``, and from every training key)."""
    import jax

    from cpgjax import trainer

    raw = trainer.seed_keys([seed])[0]
    return jax.random.fold_in(jax.random.wrap_key_data(raw), EVAL_KEY_TAG)


def write_run(
    run: config_lib.RunConfig, out: Path, results, train_seconds: float, *,
    figures: bool = True, echo=print, bar: bool = False,
) -> dict[str, folders.Summary]:  # fmt: skip
    """Evaluate, write every experiment's folder and print its summary; returns the
    summaries (``bar``: the final evaluation's progress bar)."""
    summaries = {}
    for name, folder in folders.experiment_folders(run, out).items():
        mine = [r for r in results if r.config.experiment == name]
        summaries[name] = write_experiment(run, name, folder, mine, train_seconds,
                                           figures=figures, bar=bar)  # fmt: skip
        print_summary(summaries[name], folder, run.execution.window, echo)
    return summaries


def _protocol_text(p: config_lib.Protocol) -> str:
    return p.describe()


def write_experiment(
    run: config_lib.RunConfig, name: str, folder: Path, results, train_seconds: float | None,
    *, figures: bool = True, bar: bool = False,
) -> folders.Summary:  # fmt: skip
    """One experiment's folder (see the module docstring); returns its summary."""
    import jax

    from cpgjax import evaluate, experiments, plots, progress, stats

    folder.mkdir(parents=True, exist_ok=True)
    rf = folders.RunFolder(folder)
    rf.write_config(run)
    rf.write_metrics(results)
    first = results[0].config
    try:
        description = experiments.get(name).description
        if own := experiments.own_cpg_sets(first):
            description += f"; here on the CPG sets {', '.join(own)}"
    except ValueError:
        description = name
    protocol = first.protocol
    key = evaluation_key(run.seed)
    algorithms = {}
    shown = progress.evaluation(len(results), name, enabled=bar)
    for r in results:
        c = r.config
        ec = c.eval_config
        thetas = jax.numpy.asarray(r.best_params)
        rows = evaluate.assess(ec, thetas, key, episodes=run.execution.eval_episodes)
        un = jax.vmap(lambda t, ec=ec: evaluate.unravel(ec, t))(thetas)
        arrays = {"theta": r.best_params, "seeds": np.asarray(r.seeds), "weights": un.weights}
        if un.centres is not None:
            arrays["centres"] = un.centres
        rf.write_params(c.strategy, **arrays)
        final = plots.rolling_mean(r.best, run.execution.window)[:, -1]
        algorithms[c.strategy] = folders.StrategySummary(
            settings=fields.to_dict(c.settings),
            learn_centres=c.learn_centres,
            generations=c.generations,
            final_best_rolling_mean=dict(stats.summary(final), per_seed=final.tolist()),
            final_generation_best=r.best[:, -1].tolist(),
            wall_seconds=float(r.wall[-1]) if len(r.wall) else 0.0,
            env_steps_per_seed=int(r.env_steps[-1]),
            evaluation=rows,
        )
        shown.update(1)
    shown.close()
    summary = folders.Summary(
        format=config_lib.FORMAT,
        run=run.name,
        experiment=name,
        description=f"{description}; protocol: {_protocol_text(protocol)}",
        body=first.body,
        backend=run.backend,
        backend_reason=run.backend_reason,
        device=jax.devices()[0].device_kind,
        versions=list(results[0].versions),  # each with the generation it made from
        seeds=list(results[0].seeds),
        generations=max(r.config.generations for r in results),
        steps=first.steps,
        cpg_sets=list(first.cpg_sets),
        noise_sigma=first.noise_sigma,
        # the run's wall time over every session that trained it, and this session's share
        # (None: a study, which trains many runs in one program)
        train_seconds=float(results[0].wall[-1]) if len(results[0].wall) else 0.0,
        train_seconds_this_session=train_seconds,
        protocol=fields.to_dict(protocol),
        protocol_text=_protocol_text(protocol),
        algorithms=algorithms,
    )
    if figures:
        summary = dataclasses.replace(summary, figure="reward_curve.png")
        try:
            plots.reward_curve(
                folder / "reward_curve.png",
                {r.config.strategy: r.best for r in results},
                f"{name}: {description}",
                window=run.execution.window,
            )
        except OSError:
            rf.write_summary(dataclasses.replace(summary, figure=None))
            raise
    rf.write_summary(summary)
    return summary


def print_summary(summary: folders.Summary, folder: Path, window: int, echo=print) -> None:
    """The evaluation table and final rewards of one experiment, and where the files are."""
    rf = folders.RunFolder(folder)
    echo("")
    echo(f"== {summary.experiment} ({summary.protocol_text})")
    echo(f"{'algorithm':10} {'CPG set':8} {'noise':>5} {'return':>9} {'velocity m/s':>13}")
    for a, s in summary.algorithms.items():
        for row in s.evaluation:
            echo(
                f"{a:10} {row['cpg_set']:8} {row['noise_sigma']:5.2f} {row['mean_return']:9.1f} "
                f"{row['mean_velocity']:13.2f}"
            )
    echo("")
    for a, s in summary.algorithms.items():
        f = s.final_best_rolling_mean
        echo(
            f"{a}: final best (rolling mean {window}) {f['mean']:.1f} ± {f['ci95']:.1f} "
            f"(95% CI over {f['n']} seeds)"
        )
    if summary.figure:
        echo(f"figure:  {folder / summary.figure}")
    echo(f"metrics: {rf.metrics_file}")
    echo(f"summary: {rf.summary_file}")

"""Progress callbacks of the training loop: the console bar, metrics.csv, TensorBoard.

Each is a function of a :class:`cpgjax.runner.Event` (a ``progress_fn``, as brax's
trainers take one); :func:`combine` runs several.  The command line uses the console bar
(unless ``--quiet``), always keeps ``metrics.csv`` current at every checkpoint, and adds
TensorBoard scalars with ``--tensorboard`` (the ``tensorboard`` extra): per strategy and
seed the best and mean return of each generation, and env steps per second.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpgjax import folders as folders_lib
from cpgjax import outputs


def combine(*fns: Callable | None) -> Callable:
    """One callback that calls every given one in turn."""
    active = [f for f in fns if f is not None]

    def call(event) -> None:
        for f in active:
            f(event)

    return call


def console(label: str | None = None, enabled: bool = True) -> Callable:
    """A tqdm bar: generations done, each member's best of the last generation, env steps/s."""
    from tqdm.auto import tqdm

    bar = []

    def call(e) -> None:
        if e.kind == "start":
            name = label or ", ".join(m.label for m in e.members)
            name = name if len(e.members) <= 2 else f"{len(e.members)} runs"
            bar.append(
                tqdm(total=e.total, initial=e.done, desc=name, unit="gen", disable=not enabled,
                     dynamic_ncols=True, leave=True)
            )  # fmt: skip
            if e.done < e.total:
                bar[0].set_postfix_str(f"compiling the program for {worlds(e):,} worlds "
                                       "(the first chunk waits for it)")  # fmt: skip
        elif e.kind == "chunk" and bar:
            bar[0].update(e.done - bar[0].n)
            last = e.best[:, :, -1]
            text = " ".join(
                f"{m.strategy} {np.nanmax(last[i]):.0f}"
                for i, m in enumerate(e.members)
                if np.isfinite(last[i]).any()
            )
            bar[0].set_postfix_str(text[:60] + f" | {e.rate:,.0f} steps/s")
        elif e.kind == "end" and bar:
            bar[0].close()

    return call


def worlds(e) -> int:
    """Episodes per generation of an event's members, all seeds: the width of each call."""
    from cpgjax import trainer

    return sum(trainer.build_algorithm(m).evaluations_per_step for m in e.members) * len(e.seeds)


def evaluation(total: int, label: str, enabled: bool = True):
    """The final evaluation's own bar: one step per strategy's policies evaluated."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"final evaluation: {label}", unit="strategy",
                disable=not enabled, dynamic_ncols=True, leave=True)  # fmt: skip


def metrics_csv(folders: list[dict[str, Path]]) -> Callable:
    """Rewrite each part's ``metrics.csv`` (``folders[part]``: experiment -> folder) with
    everything it trained so far, at each of its checkpoints."""

    def call(e) -> None:
        if e.kind != "checkpoint":
            return
        for name, folder in folders[e.part].items():
            curves = [
                outputs.Curve(m, e.seeds, e.best[i], e.mean[i], e.wall, e.env_steps[i])
                for i, m in enumerate(e.members)
                if m.experiment == name
            ]
            folders_lib.RunFolder(folder).write_metrics(curves)

    return call


def tensorboard(folder: Path) -> Callable:
    """TensorBoard scalars under ``folder`` (one TensorBoard run per member), written at
    each checkpoint: ``best/seed_N`` and ``mean/seed_N`` per generation, and
    ``env_steps_per_second`` (the member's own episodes)."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        raise ValueError(
            "--tensorboard needs the tensorboardX package: pip install 'cpgjax[tensorboard]'"
        ) from None
    writers: dict[tuple[int, int], SummaryWriter] = {}
    written: dict[int, int] = {}

    def call(e) -> None:
        if e.kind not in ("checkpoint", "finished"):
            return
        for i, m in enumerate(e.members):
            w = writers.get((e.part, i))
            if w is None:
                w = writers[(e.part, i)] = SummaryWriter(str(folder / m.label.replace("/", "-")))
            for g in range(written.get(e.part, 0), e.done):
                for j, seed in enumerate(e.seeds):
                    w.add_scalar(f"best/seed_{seed}", float(e.best[i, j, g]), g + 1)
                    w.add_scalar(f"mean/seed_{seed}", float(e.mean[i, j, g]), g + 1)
                if g > 0 and e.wall[g] > e.wall[g - 1]:
                    per = (e.env_steps[i, g] - e.env_steps[i, g - 1]) * len(e.seeds)
                    w.add_scalar("env_steps_per_second", per / (e.wall[g] - e.wall[g - 1]), g + 1)
            w.flush()
            if e.kind == "finished":
                w.close()
        written[e.part] = e.done

    return call

"""Progress callbacks of the training loop: the console bar, metrics.csv, TensorBoard.

Each is a function of a :class:`cpgjax.runner.Event` (a ``progress_fn``, as brax's
trainers take one); :func:`combine` runs several.  The command line uses the console bar
(unless ``--quiet``), always keeps ``metrics.csv`` current at every checkpoint, and adds
TensorBoard scalars with ``--tensorboard`` (the ``tensorboard`` extra): per strategy and
seed the best and mean return of each generation, and env steps per second.
"""

from __future__ import annotations

import json
import os
import time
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


def console(label: str | None = None, enabled: bool = True, eval_episodes: int = 5) -> Callable:
    """A tqdm bar: generations done, each member's best of the last generation, env steps/s,
    and the time left with the final evaluation (``eval_episodes``: its episodes per set).

    While the program compiles, the bar says so, with an estimate from the last program
    compiled on this host (:func:`compile_estimate`); the time it took is remembered.
    """
    from tqdm.auto import tqdm

    bar = []
    started = {}

    def call(e) -> None:
        if e.kind == "start":
            name = label or (", ".join(m.label for m in e.members) if len(e.members) <= 2
                             else f"{len(e.members)} members")  # fmt: skip
            bar.append(
                tqdm(total=e.total, initial=e.done, desc=name, unit="gen", disable=not enabled,
                     dynamic_ncols=True, leave=True)
            )  # fmt: skip
            if e.done < e.total:
                started["at"] = time.perf_counter()
                about = compile_estimate(e)
                about = f", about {about:.0f} s" if about is not None else ""
                bar[0].set_postfix_str(f"compiling the program for {worlds(e):,} worlds{about} "
                                       "(the first chunk waits for it)")  # fmt: skip
        elif e.kind == "chunk" and bar:
            first = "at" in started  # its rate includes the compile: no time left from it
            if first:  # the first chunk: compile, initialisation and the chunk
                remember_compile(e, time.perf_counter() - started.pop("at"))
            bar[0].update(e.done - bar[0].n)
            last = e.best[:, :, -1]
            text = " ".join(
                f"{m.strategy} {np.nanmax(last[i]):.0f}"
                for i, m in enumerate(e.members)
                if np.isfinite(last[i]).any()
            )
            left = None if first else seconds_left(e, bar[0].format_dict, eval_episodes)
            left = f" | {_duration(left)} left with the final evaluation" if left else ""
            bar[0].set_postfix_str(text[:60] + f" | {e.rate:,.0f} steps/s" + left)
        elif e.kind == "end" and bar:
            bar[0].close()

    return call


def worlds(e) -> int:
    """Episodes per generation of an event's members, all seeds: the width of each call."""
    from cpgjax import trainer

    if e.worlds:  # what the loop simulates (a state shared by members once)
        return e.worlds
    return sum(trainer.build_algorithm(m).evaluations_per_step for m in e.members) * len(e.seeds)


def seconds_left(e, bar: dict, eval_episodes: int) -> float | None:
    """The training's time left at the bar's rate (generations a second, ``bar``: tqdm's
    ``format_dict``) plus the final evaluation's env steps at the last chunk's env steps a
    second (``e.rate``); None before there is a rate."""
    from cpgjax import evaluate

    rate = bar.get("rate") or (bar["n"] - bar.get("initial", 0)) / max(bar["elapsed"], 1e-9)
    if not rate or not e.rate:
        return None
    ev = sum(evaluate.assess_env_steps(m.eval_config, len(e.seeds), eval_episodes)
             for m in e.members)  # fmt: skip
    return max(e.total - e.done, 0) / rate + ev / e.rate


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


COMPILES_FILE = "compile_seconds.json"
"""Where the console remembers how long this host's last program took to compile, per
engine and body (a user cache: ``$XDG_CACHE_HOME/cpgjax``, else ``~/.cache/cpgjax``)."""


def _compiles_path() -> Path:
    return (
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cpgjax" / COMPILES_FILE
    )


def _compile_key(e) -> str:
    m = e.members[0]
    return f"{m.backend} {m.body} per structure"


def compile_estimate(e) -> float | None:
    """Seconds the program of ``e``'s members should take to compile on this host: the last
    program's seconds per member structure (:func:`remember_compile`; members of one
    structure compile as one traced member) times this one's; None when this host has
    compiled none for this engine and body."""
    from cpgjax import trainer

    try:
        per = json.loads(_compiles_path().read_text())[_compile_key(e)]
        return float(per) * len(trainer.structures(e.members))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def remember_compile(e, seconds: float) -> None:
    """Keep ``seconds`` (a program's compile, initialisation and first chunk) per member
    structure for :func:`compile_estimate`; a cache that cannot be written is left alone."""
    from cpgjax import io, trainer

    path = _compiles_path()
    try:
        known = json.loads(path.read_text())
        known = known if isinstance(known, dict) else {}
    except (OSError, ValueError):
        known = {}
    known[_compile_key(e)] = seconds / max(len(trainer.structures(e.members)), 1)
    try:
        io.write_json(path, known)
    except OSError:
        pass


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

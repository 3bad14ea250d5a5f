"""Studies: the runs that decide each of the paper's claims, trained as one program per body.

A study (:class:`cpgjax.experiments.Study`, defined there beside the experiments it
runs) is a named list of runs (experiment, strategies, protocol reading, body, strategy
settings, generations):

- ``paper``: the four experiments x EA and PI^BB (Figs. 5a, 5b, 6, 7);
- ``noise``: alternating_noisy under the paper's reading, under state noise, under the
  full authors'-code reading, and under the authors' reading with one switch reverted at
  a time (is it the noise, or something else, that stalls PI^BB?);
- ``readings``: the other protocol questions (CPG set per individual, the authors' 1000
  generations, their fixed-centre mutation);
- ``strategies``: every registered strategy on nominal and alternating_noisy;
- ``bodies``: Ant and Walker2d, nominal and alternating_noisy, EA and PI^BB.

``python -m cpgjax.study NAME`` trains every unfinished run of the study: all runs of
one body (and episode length) as one program, one batched physics call per generation
(:func:`cpgjax.runner.run_parts`), each run in its own folder
``OUT/<study>/<backend>/<run>/`` (default ``OUT``: ``results``) with its config.json,
metrics.csv, and its newest verified checkpoint while unfinished; a finished run gets
its summary and its best parameters (no images) and is skipped from then on.
``--budget-minutes`` stops cleanly with checkpoints; the next call, on this machine or
another given a copy of the folder, continues exactly.  Runs made on different backends
live in different folders and never resume one another.  ``--list`` prints each run's
size in env steps and its projected time here; ``--body`` trains one body only (on a
host with a GPU and many cores, one program per body can run at once: the C engine on
the host's cores beside MuJoCo Warp on the GPU).  Scaled-down calls (``--generations``,
``--steps``, ``--seeds`` other than the study's) go to ``OUT/<study>-<scale>/``.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from cpgjax import experiments, interrupts
from cpgjax.experiments import SEEDS, THROUGHPUT, Study, StudyRun

# -- planning: folders, what is finished, sizes ------------------------------------------


@dataclasses.dataclass
class Planned:
    """A study run as this call will treat it."""

    run: StudyRun
    config: Any  # its cpgjax.config.RunConfig
    folder: Path
    status: str  # "new", "unfinished at N", "finished", "same as FOLDER"
    done: int = 0
    study: str = ""
    same_as: Path | None = None  # the folder that trains this same run (share_identical)
    shared: tuple[int, ...] = ()  # members another new run trains with it (share_members)
    shared_with: tuple[str, ...] = ()  # that run of each shared member (its name)
    elsewhere: str = ""  # where this run, new here, is started on another engine
    source: Path | None = None  # the other engine's folder it continues (--continue-from)

    @property
    def to_train(self) -> bool:
        return self.status != "finished" and self.same_as is None

    @property
    def key(self) -> tuple[str, str]:
        return self.study, self.run.name

    @property
    def worlds(self) -> int:
        """Episodes per generation, all seeds and strategies: the width of its physics calls."""
        from cpgjax import trainer

        per = sum(trainer.build_algorithm(m).evaluations_per_step
                  for i, m in enumerate(self.config.members) if i not in self.shared)  # fmt: skip
        return per * self.config.seeds

    def job(self, engines: tuple[str, ...]):
        """What :mod:`cpgjax.costs` needs of it (``engines``: where it may train)."""
        from cpgjax import costs

        m = self.config.members[0]
        left = self.env_steps if self.to_train else 0
        gens = max(x.generations for x in self.config.members) - self.done if left else 0
        return costs.Job(self.key, (m.body, m.steps), left, gens, self.worlds, engines)

    @property
    def env_steps(self) -> int:
        """Env steps left to train (all seeds, all strategies)."""
        from cpgjax import runner, trainer

        total = 0
        for i, m in enumerate(self.config.members):
            if i in self.shared:
                continue
            alg = trainer.build_algorithm(m)
            steps = runner.env_steps(m, alg, m.generations)
            left = steps[-1] - (steps[self.done - 1] if self.done else 0)
            total += int(left) * self.config.seeds
        return total


EXECUTION_WINDOW = 20
"""The rolling-mean window of a study's final numbers (the paper's figures)."""


def scale_name(study: str, seeds: int, generations, steps, seed: int) -> str:
    """The study's folder name: its own, or with the scale of a scaled-down call."""
    parts = [f"{seeds}seeds"] if seeds != SEEDS else []
    parts += [f"seed{seed}"] if seed else []
    parts += [f"{generations}gens"] if generations else []
    parts += [f"{steps}steps"] if steps else []
    return study if not parts else f"{study}-{'-'.join(parts)}"


def plan(
    study: Study, out: Path, backend: str, reason: str, *, seeds: int = SEEDS, seed: int = 0,
    generations=None, steps=None, only=None, body=None, auto=True, engine=None, execution=None,
    continue_from=None,
) -> list[Planned]:  # fmt: skip
    """Every selected run of ``study`` with its folder and how far it is (``engine``: the
    engines' options, default theirs; ``execution``: how it trains, default the window of
    :data:`EXECUTION_WINDOW` and the tree's defaults; ``continue_from``: an engine whose
    unfinished copy of a run new here it continues, :func:`continuation`)."""
    from cpgjax import config as config_lib
    from cpgjax import folders

    root = out / scale_name(study.name, seeds, generations, steps, seed)
    runs = [
        r
        for r in study.runs
        if (not only or r.name in only or f"{study.name}/{r.name}" in only)
        and (not body or r.body() == body)
    ]
    from cpgjax import morphologies, physics

    options = engine if engine is not None else physics.EngineOptions()
    execution = execution or config_lib.Execution(window=EXECUTION_WINDOW)
    planned = []
    for r in runs:
        engine, why = backend, reason
        if auto:  # a body the GPU engine cannot simulate: the C engine, in its own folder
            engine, why = physics.fallback(morphologies.get(r.body()), backend, reason)
        members = r.members(engine, generations=generations, steps=steps,
                            engine=options)  # fmt: skip
        n = r.seeds if r.seeds and seeds == SEEDS else seeds  # a run's own, at full scale
        cfg = config_lib.RunConfig(
            name=r.name, members=members, seed=seed, seeds=n, backend_reason=why,
            execution=execution,
        )  # fmt: skip
        folder = root / engine / r.name
        status, done = "new", 0
        rf = folders.RunFolder(folder)
        if rf.has_config():
            saved = rf.config()
            if saved.legacy_fingerprint is not None:  # a first-format run keeps its numerics
                cfg = dataclasses.replace(cfg, members=tuple(
                    dataclasses.replace(m, network=s.network)
                    for m, s in zip(cfg.members, saved.members, strict=False)
                ))  # fmt: skip
            diff = config_lib.difference(config_lib.fingerprint(saved), config_lib.fingerprint(cfg))
            if diff:
                raise ValueError(
                    f"{folder} holds another configuration ({diff}); move it away or use "
                    "another --out"
                )
            cfg = dataclasses.replace(cfg, legacy_fingerprint=saved.legacy_fingerprint,
                                      continued_from=saved.continued_from)  # fmt: skip
            done = rf.generations_done()
            finished = rf.finished(members[0].generations)
            status = "finished" if finished else (f"unfinished at {done}" if done else "new")
        source = None
        if not done and continue_from not in (None, engine):
            source, done = continuation(root / continue_from / r.name, cfg)
            if source is not None:
                status = f"continues {continue_from} at {done}"
        elsewhere = "" if done else _elsewhere(root, engine, r.name)
        planned.append(Planned(r, cfg, folder, status, done, study.name, elsewhere=elsewhere,
                               source=source))  # fmt: skip
    return planned


def _as_engine(run, backend: str, like):
    """``run`` with the backend and engine options of ``like``'s members (a RunConfig)."""
    return dataclasses.replace(run, members=tuple(
        dataclasses.replace(m, backend=backend, engine=o.engine)
        for m, o in zip(run.members, like.members, strict=True)
    ), continued_from=None)  # fmt: skip


def continuation(source: Path, cfg) -> tuple[Path | None, int]:
    """``(source, its generation)`` where the other engine's folder ``source`` holds an
    unfinished checkpointed copy of the run ``cfg`` (the same run but for its engine: a
    ValueError naming the difference where it is another run), else ``(None, 0)``."""
    from cpgjax import checkpoints, folders
    from cpgjax import config as config_lib

    rf = folders.RunFolder(source)
    try:
        if not rf.has_config() or rf.finished() or not checkpoints.steps(rf.checkpoints):
            return None, 0
        theirs = rf.config()
    except ValueError:  # unreadable there (io.BadFile, a bad config.json): --list names it
        return None, 0
    if len(theirs.members) != len(cfg.members):
        diff = f"{len(theirs.members)} members there, {len(cfg.members)} here"
    else:
        diff = config_lib.difference(config_lib.fingerprint(_as_engine(theirs, cfg.backend, cfg)),
                                     config_lib.fingerprint(cfg))  # fmt: skip
    if diff:
        raise ValueError(f"--continue-from: {source} is another run ({diff}); it continues "
                         "only the same run on another engine")  # fmt: skip
    return source, rf.generations_done()


def copy_continued(p: Planned) -> None:
    """Start ``p``'s folder as a copy of the other engine's folder it continues (its
    checkpoints, then its metrics; its config last, by the caller), that folder locked
    while it is read and left as it was; ``p.config`` then records ``continued_from``."""
    from cpgjax import checkpoints, folders, io
    from cpgjax import config as config_lib

    mine, theirs = folders.RunFolder(p.folder), folders.RunFolder(p.source)
    with folders.writer_lock(p.source, "cpgjax.study, copying it"):
        if theirs.finished():
            raise checkpoints.RunError(f"--continue-from: {p.source} has finished since it was "
                                       "planned; nothing copied")  # fmt: skip
        source = theirs.config()
        digest = config_lib.fingerprint(source)["digest"]

        def of_theirs(directory: Path, step: int) -> bool:
            meta = checkpoints.read_meta(directory, step)
            return (meta.get("fingerprint") or {}).get("digest") == digest

        (generation, *_) = checkpoints.steps(theirs.checkpoints)
        if not of_theirs(theirs.checkpoints, generation):
            raise checkpoints.RunError(f"--continue-from: {theirs.checkpoints} step "
                                       f"{generation} is not of its config.json's run; "
                                       "nothing copied")  # fmt: skip
        # an earlier copy that stopped before its config.json was written is made again
        if not all(of_theirs(mine.checkpoints, s) for s in checkpoints.steps(mine.checkpoints)):
            raise checkpoints.RunError(f"{mine.checkpoints} holds checkpoints of its own; "
                                       "--continue-from copies into a new run only")  # fmt: skip
        temporary = p.folder / f"{folders.CHECKPOINTS}.copying"
        shutil.rmtree(temporary, ignore_errors=True)
        shutil.copytree(theirs.checkpoints, temporary)
        shutil.rmtree(mine.checkpoints, ignore_errors=True)
        temporary.rename(mine.checkpoints)
        if theirs.metrics_file.exists():
            io.write_bytes(mine.metrics_file, theirs.metrics_file.read_bytes())
    engine = source.backend
    p.config = dataclasses.replace(p.config, continued_from={
        "engine": engine, "generation": generation, "fingerprint": digest})  # fmt: skip
    p.done, p.status, p.source = generation, f"continues {engine} at {generation}", None


def _elsewhere(root: Path, engine: str, name: str) -> str:
    """The other engines' folders of run ``name`` that have trained (``warp at 230``,
    ``warp finished``): runs made on different engines never resume one another."""
    from cpgjax import folders

    found = []
    for other in sorted(root.glob(f"*/{name}")):
        rf = folders.RunFolder(other)
        if other.parent.name == engine or not rf.has_config():
            continue
        try:  # only a note: another engine's damaged folder stops nothing here
            done, finished = rf.generations_done(), rf.finished()
        except ValueError:  # io.BadFile included
            found.append(f"{other.parent.name} unreadable")
            continue
        if finished:
            found.append(f"{other.parent.name} finished")
        elif done:
            found.append(f"{other.parent.name} at {done}")
    return ", ".join(found)


CAMPAIGN = ("paper", "strategies", "bodies", "readings", "noise")
"""The studies of ``python -m cpgjax.study all``, in the order compute goes to them."""


def study_names(arg: str) -> list[str]:
    """The studies a call names: one, a comma-separated list, or ``all`` (:data:`CAMPAIGN`,
    in that order); ValueError naming an unknown one."""
    found = experiments.studies()
    names = list(CAMPAIGN) + [n for n in found if n not in CAMPAIGN] if arg == "all" else [
        n.strip() for n in arg.split(",") if n.strip()
    ]  # fmt: skip
    for n in names:
        if n not in found:
            raise ValueError(f"unknown study {n!r}; allowed: all, {', '.join(found)}")
    return list(dict.fromkeys(names))


def share_identical(planned: list[Planned]) -> list[Planned]:
    """Runs of several studies that are the same configuration and length (the paper
    study's alternating_noisy is the noise study's paper reading) are trained once: the one
    furthest along (the earlier study on a tie) trains, the others say ``same as FOLDER``."""
    from cpgjax import config as config_lib

    by_digest: dict[tuple, list[Planned]] = {}
    for p in planned:  # the fingerprint leaves generations out (a run may grow): same length too
        key = config_lib.fingerprint(p.config)["digest"], p.config.members[0].generations
        by_digest.setdefault(key, []).append(p)
    for group in by_digest.values():
        if len(group) < 2:
            continue
        rank = {"finished": 2}
        keep = max(group, key=lambda p: (rank.get(p.status, 0), p.done, -group.index(p)))
        for p in group:
            if p is not keep and p.status != "finished":
                p.same_as, p.status = keep.folder, f"same as {keep.folder}"
    return planned


def share_members(planned: list[Planned]) -> list[Planned]:
    """A member of a new run that an earlier new run of the same program (body, episode
    length, engine, seeds) also has, as the same essence (:func:`cpgjax.trainer.essence`:
    PI^BB under the authors' code with one of the EA's own switches reverted), is trained
    once by the runner (:meth:`cpgjax.runner._Program.sharing`): the plan counts it once
    (``shared``)."""
    from cpgjax import trainer

    seen: dict = {}  # (program, essence) -> the run that trains it
    for p in planned:
        if not p.to_train or p.done:
            continue
        m0 = p.config.members[0]
        program = (m0.body, m0.steps, m0.backend, tuple(p.config.seed_list))
        shared, by = [], []
        for i, m in enumerate(p.config.members):
            key = (program, trainer.essence(m))
            if key in seen:
                shared.append(i)
                by.append(seen[key])
            else:
                seen[key] = f"{p.study}/{p.run.name}"
        p.shared, p.shared_with = tuple(shared), tuple(by)
    return planned


def started(p: Planned, by_folder: dict[Path, Planned]) -> bool:
    """Whether ``p`` (or the run that trains it for it) has trained on its engine."""
    if p.same_as is not None and p.same_as in by_folder:
        return started(by_folder[p.same_as], by_folder)
    return p.status == "finished" or p.done > 0


def choose_engines(gpu_plan: list[Planned], cpu_plan: list[Planned], gpu: str,
                   rates: dict) -> list[Planned]:  # fmt: skip
    """Each run on the GPU engine ``gpu`` or the C engine (``cpu_plan``: the same runs
    planned for ``mujoco``): a run refused by the GPU engine or started on one engine stays
    there, and one started on both goes on on both (its two copies are an engine check, and
    the host's cores train theirs beside the GPU) unless the C engine's copy continues the
    GPU's (``--continue-from``: no check; the GPU's own copy goes on); the others are split by
    :func:`cpgjax.costs.split` so that both finish at about the same time (``rates``: the
    C engine's rate per body); a run trained by another study's identical run goes with it."""
    from cpgjax import costs

    folders_of = {p.folder: p for p in gpu_plan + cpu_plan}
    pairs = list(zip(gpu_plan, cpu_plan, strict=True))
    allowed, both = {}, set()
    for g, c in pairs:
        on_gpu, on_c = started(g, folders_of), started(c, folders_of)
        if g.config.backend != gpu or (on_c and not on_gpu):
            allowed[g.key] = ("mujoco",)
        elif on_gpu:
            allowed[g.key] = (gpu,)
            if on_c and c.to_train and g.to_train and c.config.continued_from is None:
                both.add(g.key)
        else:
            allowed[g.key] = (gpu, "mujoco")
    jobs = [c.job(allowed[c.key]) if allowed[c.key] == ("mujoco",) else g.job(allowed[g.key])
            for g, c in pairs]  # fmt: skip
    jobs += [
        dataclasses.replace(c.job(("mujoco",)), key=(*c.key, "mujoco"))
        for g, c in pairs
        if g.key in both
    ]  # the cores' copies: they load the cores too
    rate = _c_rate(cpu_plan, rates)
    where = costs.split([j for j in jobs if j.env_steps], gpu, rate)
    chosen = {g.key: c if where.get(g.key, allowed[g.key][0]) == "mujoco" else g for g, c in pairs}
    kept = {p.folder for p in chosen.values()}
    for g, c in pairs:  # a twin follows the run that trains it
        p = chosen[g.key]
        if p.same_as is not None and p.same_as not in kept:
            chosen[g.key] = c if p is g else g
    return [q for g, c in pairs for q in ((g, c) if g.key in both else (chosen[g.key],))]


def _c_rate(planned: list[Planned], rates: dict) -> float:
    """One C-engine rate for a mix of bodies: the env-step-weighted harmonic mean."""
    steps = {}
    for p in planned:
        if p.to_train:
            body = p.config.members[0].body
            steps[body] = steps.get(body, 0) + p.env_steps
    if not steps:
        return next(iter(rates.values())).env_steps_per_s if rates else 1.0
    seconds = sum(n / rates[b].env_steps_per_s for b, n in steps.items())
    return sum(steps.values()) / max(seconds, 1e-9)


def c_rates(planned: list[Planned], threads: int | None = None) -> dict:
    """The C engine's rate for each body it trains in ``planned``, probed here at the width
    of that body's program (:func:`cpgjax.costs.c_engine_rate`)."""
    from cpgjax import costs

    width: dict[str, int] = {}
    for p in planned:
        body = p.config.members[0].body
        width[body] = width.get(body, 0) + (p.worlds if p.to_train else 0)
    return {b: costs.c_engine_rate(b, max(w, 1), threads) for b, w in width.items()}


# -- training -----------------------------------------------------------------------------


def train(planned: list[Planned], *, budget_minutes=None, quiet=False, chunk=None,
          checkpoint_every=None, echo=print) -> int:  # fmt: skip
    """Train every unfinished planned run: one program per body, episode length, engine and
    seed count, one after another in the plan's order (a budget that stops one names the runs
    of later programs, waiting their turn).

    Returns the number of runs finished by this call; raises
    :class:`cpgjax.runner.Interrupted` when the budget or a signal stops it (checkpoints
    written).
    """
    from cpgjax import folders, outputs, progress, runner

    todo = [p for p in planned if p.to_train]
    deadline = None if budget_minutes is None else time.monotonic() + 60 * budget_minutes
    finished = 0
    programs: dict[tuple, list[Planned]] = {}
    for p in todo:  # the members of a program share their seeds
        m = p.config.members[0]
        programs.setdefault((m.body, m.steps, m.backend, p.config.seeds), []).append(p)
    groups = list(programs.values())

    def waiting(i: int) -> str:  # programs train one after another: who waits
        return (f"{sum(map(len, groups[i:]))} run(s) of {len(groups) - i} program(s) waiting "
                "their turn")  # fmt: skip

    for i, ((body, steps, _, seeds), group) in enumerate(programs.items()):
        interrupts.check()
        if deadline is not None and time.monotonic() > deadline:
            raise runner.Interrupted(f"the budget is spent ({waiting(i)}); continue with "
                                     "the same command")  # fmt: skip
        echo(f"cpgjax.study: {body}, {steps}-step episodes, {seeds} seeds: {len(group)} run(s) "
             f"in one program ({i + 1} of {len(groups)}, one after another)")  # fmt: skip
        ex = group[0].config.execution
        ex = dataclasses.replace(
            ex, **{k: v for k, v in (("chunk", chunk), ("checkpoint_every", checkpoint_every)) if v}
        )
        locks = _lock_all([p.folder for p in group])  # one writer per run folder
        try:  # the locks are released however this ends
            for p in group:
                rf = folders.RunFolder(p.folder)
                if not rf.checkpoints.exists() and p.status == "new":
                    _clear(p.folder)
                if p.source is not None:
                    copy_continued(p)
                rf.write_config(p.config)
            parts = [
                runner.Part(folders.RunFolder(p.folder).checkpoints, p.config.members,
                            p.config.legacy_fingerprint, continued_from=p.config.continued_from)
                for p in group
            ]  # fmt: skip

            def done(i: int, results, group=group) -> None:
                nonlocal finished
                p = group[i]
                if p.status == "finished":
                    return
                outputs.write_experiment(p.config, p.config.members[0].experiment, p.folder,
                                         results, None, figures=False)  # fmt: skip
                p.status = "finished"
                finished += 1
                echo(f"  finished: {p.folder}")

            where = [folders.experiment_folders(p.config, p.folder) for p in group]
            fns = [
                progress.console(
                    f"{body}: {len(group)} runs", enabled=not quiet, eval_episodes=ex.eval_episodes
                ),
                progress.metrics_csv(where),
            ]
            runner.run_parts(
                parts,
                group[0].config.seed_list,
                execution=ex,
                resume=True,
                progress_fn=progress.combine(*fns),
                should_stop=(lambda: "budget" if time.monotonic() > deadline else None)
                if deadline is not None
                else None,
                on_finished=done,
            )
        except runner.Interrupted as e:
            if i + 1 < len(groups):
                raise runner.Interrupted(f"{e}; {waiting(i + 1)}", e.signal) from None
            raise
        finally:
            for lock in locks:
                lock.release()
    return finished


def _lock_all(paths: list[Path]) -> list:
    """The writer's lock of every folder (a UsageError naming the holder where another
    process writes one; the locks taken so far are released)."""
    from cpgjax import folders

    locks = []
    try:
        for path in paths:
            locks.append(folders.writer_lock(path, "cpgjax.study"))
    except BaseException:
        for lock in locks:
            lock.release()
        raise
    return locks


def _clear(folder: Path) -> None:
    """Empty a new run's folder of what an unfinished first attempt left (never a checkpoint)."""
    from cpgjax import folders

    for p in folder.iterdir():
        if p.name not in (folders.CHECKPOINTS, folders.LOCK_FILE):
            p.unlink() if p.is_file() else shutil.rmtree(p)


# -- command line -------------------------------------------------------------------------


STUDY_SKIPS = ("execution.devices", "execution.tensorboard")
"""Flags of the tree a study does not take: a study's program is one host call per
generation (no seed sharding) and writes no TensorBoard files."""


def _parser() -> argparse.ArgumentParser:
    from cpgjax import cli, physics

    p = argparse.ArgumentParser(prog="python -m cpgjax.study", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "study",
        help=f"one of: {', '.join(experiments.studies())}; a comma-separated list; or all "
        f"(the campaign: {', '.join(CAMPAIGN)}, in that order, identical runs trained once)",
    )
    p.add_argument(
        "--list", action="store_true", help="print the runs, their size and time; train nothing"
    )
    p.add_argument(
        "--out", type=Path, default=Path("results"), help="where studies live (default: results)"
    )
    p.add_argument("--seeds", type=int, default=SEEDS, help=f"seeds per run (default: {SEEDS})")
    p.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    p.add_argument(
        "--backend", choices=list(physics.BACKENDS), default="auto", help="default: auto"
    )
    p.add_argument(
        "--engines", default=None,
        help="GPU,mujoco (e.g. warp,mujoco): split the runs between a GPU engine and the C "
        "engine on this host's cores so that both finish at about the same time, and train "
        "both at once (see --list)",
    )  # fmt: skip
    p.add_argument(
        "--continue-from", default=None, metavar="ENGINE",
        help="continue each run new on --backend that ENGINE left unfinished: its folder "
        "starts as a copy of ENGINE's (left as it is) and records that its first generations "
        "were ENGINE's; e.g. --backend mujoco --continue-from warp when the GPU is gone",
    )  # fmt: skip
    p.add_argument(
        "--only", default=None,
        help="comma-separated run names of the study (STUDY/RUN: that study's run only)",
    )  # fmt: skip
    p.add_argument("--body", default=None, help="train only the runs of this body")
    p.add_argument("--generations", type=int, default=None, help="scaled down: generations per run")
    p.add_argument("--steps", type=int, default=None, help="scaled down: episode length")
    p.add_argument(
        "--budget-minutes", type=float, default=None, help="stop cleanly after this long"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    # how the runs are carried out (never their numbers) and the engines' settings: the tree's
    cli.add_options(p, nodes=("execution", *cli.ENGINES), skip=STUDY_SKIPS)
    return p


def _check(args) -> None:
    from cpgjax import config, fields

    fields.check_range("--seeds", args.seeds, low=1, high=1_000_000)
    fields.check_range("--seed", args.seed, low=0, high=config.SEED_LIMIT - args.seeds)
    for name, high in (("generations", config.MAX_GENERATIONS), ("steps", config.MAX_STEPS)):
        v = getattr(args, name)
        if v is not None:
            fields.check_range("--" + name.replace("_", "-"), v, low=1, high=high)
    if args.budget_minutes is not None:
        fields.check_range(
            "--budget-minutes", args.budget_minutes, low=0.0, high=1e6, low_open=True
        )


def projections(planned: list[Planned], rates: dict, engines=()) -> tuple[dict, dict]:
    """``({run folder: seconds}, {engine: (seconds, where the figure comes from)})``: each run's
    projected time here and each engine's (its programs one after another); ``rates``: the C
    engine's :class:`cpgjax.costs.Rate` per body; ``engines``: also these, with no run)."""
    from cpgjax import costs

    per_run, per_engine = {}, {}
    for engine in dict.fromkeys([*engines, *(p.config.backend for p in planned)]):
        mine = [p for p in planned if p.config.backend == engine]
        jobs = {p.folder: p.job((engine,)) for p in mine}
        if engine == "mujoco":
            for p in mine:
                per_run[p.folder] = (
                    jobs[p.folder].env_steps / rates[p.config.members[0].body].env_steps_per_s
                )
            used = {p.config.members[0].body for p in mine if p.to_train} or set(rates)
            source = ", ".join(f"{b} {rates[b].env_steps_per_s:,.0f}" for b in sorted(used))
            source += f" env steps/s, {costs.C_ENGINE_SOURCE}"
        elif engine == "warp":
            width: dict[tuple, int] = {}
            for j in jobs.values():
                width[j.program] = width.get(j.program, 0) + j.worlds
            for k, j in jobs.items():
                per_run[k] = costs.warp_seconds(j.generations, j.program[1], width[j.program])
            source = costs.warp_source()
        else:
            rate = THROUGHPUT[engine]
            for k, j in jobs.items():
                per_run[k] = j.env_steps / rate
            source = f"at {rate:,} env steps/s, assumed (benchmarks/README.md; not measured here)"
        total = costs.engine_seconds(list(jobs.values()), engine, 1.0) if engine == "warp" else (
            sum(per_run[p.folder] for p in mine))  # fmt: skip
        per_engine[engine] = (total, source)
    return per_run, per_engine


PACE_WINDOW = 20
"""Generations of a run's own metrics that ``--list`` reads its pace here from."""


def own_pace(p: Planned, here: dict, window: int = PACE_WINDOW) -> tuple[float, int, int] | None:
    """``(seconds a generation, first, last generation)`` of ``p``'s last ``window``
    generations when the host that trained them is ``here`` (a :func:`versions.record`,
    :func:`versions.same_host`), from its metrics.csv's wall times; else None."""
    from cpgjax import folders, versions

    rf = folders.RunFolder(p.folder)
    if not p.done or not rf.metrics_file.exists():
        return None
    start, last = rf.last_host(p.config)
    if last is None or not versions.same_host(last, here):
        return None
    try:
        wall = rf.metrics().wall
    except ValueError:  # a damaged metrics.csv (io.BadFile): no pace, the plan goes on
        return None
    g0 = max(start, len(wall) - window)
    if len(wall) <= g0:
        return None
    seconds = wall[-1] - (wall[g0 - 1] if g0 else 0.0)
    return float(seconds) / (len(wall) - g0), g0 + 1, len(wall)


def list_runs(planned: list[Planned], rates: dict, echo=print, engines=()) -> None:
    """The table of ``--list``: every run with its study, engine, status and size, then the
    env steps and projected time per engine (and ``engines``'s) and where its figure comes
    from."""
    from cpgjax import versions

    per_run, per_engine = projections(planned, rates, engines)
    w = max([28, *(len(p.run.name) for p in planned)])  # the run column
    echo(f"{'study':11} {'run':{w}} {'engine':7} {'status':26} {'env steps left':>15} "
         f"{'time here':>10}")  # fmt: skip
    steps: dict[str, int] = {}
    for p in planned:
        n = p.env_steps if p.to_train else 0
        engine = p.config.backend
        steps[engine] = steps.get(engine, 0) + n
        status = p.status if len(p.status) <= 26 else p.status[:23] + "..."
        echo(f"{p.study:11} {p.run.name:{w}} {engine:7} {status:26} {n:15,} "
             f"{_hours(per_run[p.folder]):>10}")  # fmt: skip
    for p in planned:
        if p.to_train and p.shared:
            trained = ", ".join(f"{p.config.members[i].strategy} with {w}"
                                for i, w in zip(p.shared, p.shared_with, strict=True))  # fmt: skip
            echo(f"  {p.study}/{p.run.name}: {trained} (the same computation, trained once)")
    here = versions.record() if any(p.to_train and p.done for p in planned) else {}
    for p in planned:
        pace = own_pace(p, here) if p.to_train else None
        if pace is not None:
            sec, first, last = pace
            left = max(m.generations for m in p.config.members) - p.done
            echo(f"  {p.study}/{p.run.name}: {sec:,.1f} s a generation here over its generations "
                 f"{first}-{last} (its metrics, with its program's runs): about "
                 f"{_hours(sec * left)} for the {left} left")  # fmt: skip
        if p.to_train and p.elsewhere:
            echo(f"  {p.study}/{p.run.name}: started on another engine ({p.elsewhere}, in "
                 f"{p.folder.parent.parent}); runs of different engines are kept apart, so "
                 f"{p.config.backend} starts it anew (--continue-from ENGINE takes an "
                 "unfinished copy over)")  # fmt: skip
    for engine, (seconds, source) in per_engine.items():
        n = steps.get(engine, 0)
        echo(f"{'all':11} {'':{w}} {engine:7} {'':26} {n:15,} {_hours(seconds):>10}")
        echo(f"  {engine}: {source}")
    if len(per_engine) > 1:
        echo(f"  both engines at once: about {_hours(max(t for t, _ in per_engine.values()))}")
    echo(
        "(the runs of one body and episode length train together, across studies; on a GPU "
        "the wall time is about the longest run's)"
    )


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def main(argv=None) -> int:
    interrupts.install()
    args = _parser().parse_args(argv)
    from cpgjax import io

    return io.exit_code(
        "cpgjax.study", lambda: _main(args), resume="run the same command to continue"
    )


def _main(args: argparse.Namespace) -> int:
    from cpgjax import cli, physics
    from cpgjax import config as config_lib

    pin_to_cores()
    _check(args)
    names = study_names(args.study)
    studies = [experiments.study(n) for n in names]
    only = set(args.only.split(",")) if args.only else None
    runs = {r.name for st in studies for r in st.runs} | {
        f"{st.name}/{r.name}" for st in studies for r in st.runs
    }
    unknown = sorted(only - runs) if only else []
    if unknown:
        allowed = sorted({r.name for st in studies for r in st.runs})
        raise ValueError(f"--only: {args.study} has no run {unknown[0]!r}; allowed: "
                         f"{', '.join(allowed)} (or STUDY/RUN)")  # fmt: skip
    values = cli.given(args)  # the tree's flags: execution and the engines' options
    engine = cli.engine_options(values)
    execution = cli.execution(values, config_lib.Execution(window=EXECUTION_WINDOW))
    gpu = _gpu_engine(args)
    if args.backend != "auto" and gpu:
        raise ValueError(f"--engines {args.engines} and --backend {args.backend}: pass one")
    if args.continue_from is not None:
        engines = [b for b in physics.BACKENDS if b != "auto"]
        if args.continue_from not in engines or gpu:
            raise ValueError(f"--continue-from {args.continue_from!r}: allowed: "
                             f"{', '.join(engines)}, with --backend (not --engines)")  # fmt: skip

    def plan_all(backend: str, reason: str, auto: bool) -> list[Planned]:
        planned = []
        for st in studies:
            planned += plan(
                st, args.out, backend, reason, seeds=args.seeds, seed=args.seed,
                generations=args.generations, steps=args.steps, only=only, body=args.body,
                auto=auto, engine=engine, execution=execution,
                continue_from=args.continue_from,
            )  # fmt: skip
        return share_members(share_identical(planned))

    if gpu:
        cpu_plan = plan_all("mujoco", "--engines: the host's cores", False)
        gpu_plan = plan_all(*physics.resolve(gpu), True)
        rates = c_rates(cpu_plan, threads=_split_threads()[1])
        # members are shared within one engine's program: counted again on the chosen runs
        planned = share_members(choose_engines(gpu_plan, cpu_plan, gpu, rates))
    else:
        backend, reason = physics.resolve(args.backend)
        if args.continue_from == backend:
            raise ValueError(f"--continue-from {backend}: the runs train on {backend}; allowed: "
                             "another engine than --backend")  # fmt: skip
        planned = plan_all(backend, reason, args.backend == "auto")
        rates = c_rates([p for p in planned if p.config.backend == "mujoco"]) if args.list else {}
    if not planned:
        raise ValueError(f"--body {args.body}: {args.study} has no run of that body")
    used = {p.config.backend for p in planned}
    for o in values:
        if o.node in cli.ENGINES and o.node not in used:
            raise cli.UsageError(
                f"{o.flag} applies to the {o.node} backend only; these runs train on "
                f"{', '.join(sorted(used))}"
            )
    if args.list:
        list_runs(planned, rates, engines=(gpu, "mujoco") if gpu else ())
        return 0
    if gpu:
        return train_split(args, planned, gpu)
    n = train(planned, budget_minutes=args.budget_minutes, quiet=args.quiet)
    done = sum(p.status == "finished" for p in planned)
    print(f"cpgjax.study: {args.study}: {n} run(s) finished now; {done} of {len(planned)} finished")
    return 0


GPU_ENGINES = ("warp", "mjx")


def _gpu_engine(args) -> str | None:
    """The GPU engine of ``--engines GPU,mujoco``, or None without it (ValueError naming a
    bad value)."""
    if args.engines is None:
        return None
    got = [e.strip() for e in args.engines.split(",")]
    gpu = [e for e in got if e in GPU_ENGINES]
    if sorted(got) != sorted([*gpu, "mujoco"]) or len(gpu) != 1:
        raise ValueError(
            f"--engines {args.engines!r}: allowed: one GPU engine and the C engine, "
            f"{' or '.join(f'{g},mujoco' for g in GPU_ENGINES)}"
        )
    return gpu[0]


CORES_ENV = "CPGJAX_CORES"
"""The cores (``0,1``) :func:`train_split` gives each engine's program; read at its start."""


def pin_to_cores() -> None:
    """Pin this process, every thread it has already started, to ``CPGJAX_CORES`` when set.

    :func:`train_split` names each child's cores this way rather than with ``preexec_fn``:
    code run between fork and exec in a parent whose JAX threads run can deadlock."""
    import os

    value = os.environ.get(CORES_ENV)
    if not value:
        return
    allowed = sorted(os.sched_getaffinity(0))
    try:
        cores = {int(c) for c in value.split(",")}
    except ValueError:
        cores = set()
    if not cores or not cores <= set(allowed):
        raise ValueError(f"{CORES_ENV}={value!r}: allowed: core numbers among "
                         f"{','.join(map(str, allowed))}, separated by commas")  # fmt: skip
    tasks = Path("/proc/self/task")
    for tid in sorted(int(t) for t in os.listdir(tasks)) if tasks.is_dir() else [0]:
        try:
            os.sched_setaffinity(tid, cores)
        except ProcessLookupError:  # a thread that ended meanwhile
            pass


def _split_threads() -> tuple[int, int]:
    """``(cores for the GPU engine's program, threads for the C engine)`` on this host: the
    GPU's program feeds one device and needs few cores; the rest run the C engine."""
    import os

    cores = len(os.sched_getaffinity(0))
    gpu = 2 if cores > 4 else 1
    return gpu, max(1, cores - gpu)


def train_split(args, planned: list[Planned], gpu: str) -> int:
    """Train the split plan: one ``cpgjax.study`` program per engine, at once (the GPU
    engine's on the first cores, the C engine's on the rest, its JAX on the CPU), each
    with the budget; a signal is passed on to both, which stop with checkpoints.  Their
    lines come prefixed with the engine; the exit code is the worse of the two."""
    import os
    import signal
    import subprocess
    import threading

    from cpgjax import cli

    gpu_cores, c_threads = _split_threads()
    cores = sorted(os.sched_getaffinity(0))
    children = {}
    for engine in (gpu, "mujoco"):
        mine = [p for p in planned if p.config.backend == engine and p.to_train]
        if not mine:
            continue
        studies = list(dict.fromkeys(p.study for p in mine))
        cmd = [sys.executable, "-m", "cpgjax.study", ",".join(studies), "--backend", engine,
               "--only", ",".join(f"{p.study}/{p.run.name}" for p in mine),
               "--out", str(args.out), "--seeds", str(args.seeds), "--seed", str(args.seed),
               "--quiet"]  # fmt: skip
        for flag in ("generations", "steps", "budget_minutes", "body"):
            v = getattr(args, flag)
            if v is not None:
                cmd += ["--" + flag.replace("_", "-"), str(v)]
        cmd += cli.argv(cli.given(args))  # the tree's flags, as given
        mine_cores = cores[:gpu_cores] if engine == gpu else cores[gpu_cores:] or cores
        env = dict(os.environ, **{CORES_ENV: ",".join(map(str, mine_cores))})
        env.setdefault("OPENBLAS_NUM_THREADS", str(len(mine_cores)))  # sized at numpy's import
        if engine == "mujoco":
            env.update(JAX_PLATFORMS="cpu", CPGJAX_THREADS=str(c_threads))
        print(f"cpgjax.study: {engine}: {len(mine)} run(s) on cores {mine_cores[0]}-"
              f"{mine_cores[-1]}", flush=True)  # fmt: skip
        children[engine] = subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True,  # a Ctrl-C reaches them once, through this program
        )  # fmt: skip

    def echo(engine, stream) -> None:
        for line in stream:
            print(f"[{engine}] {line}", end="", flush=True)

    readers = [threading.Thread(target=echo, args=(e, c.stdout), daemon=True)
               for e, c in children.items()]  # fmt: skip
    for t in readers:
        t.start()
    passed = None
    while any(c.poll() is None for c in children.values()):
        name = interrupts.requested()
        if name and passed is None:
            passed = name
            for c in children.values():
                if c.poll() is None:
                    c.send_signal(getattr(signal, name))
        time.sleep(0.25)
    for t in readers:
        t.join(timeout=5)
    codes = {e: c.returncode for e, c in children.items()}
    print(f"cpgjax.study: {', '.join(f'{e} exit {c}' for e, c in codes.items())}", flush=True)
    return max(codes.values(), key=lambda c: (c not in (0,), c), default=0)


if __name__ == "__main__":
    sys.exit(main())

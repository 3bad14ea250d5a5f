"""Run folders: the one owner of their format (:class:`RunFolder`: what each file holds, who
writes and reads it, when a run is finished, finding them under paths), the policy for
``--out`` (a new or empty folder, a run to resume, or one ``--force`` clears, saying what
it deletes) and the one writer's lock.  The impure edge of run, study, replay and report:
no other module names a run folder's files.

A run folder (one experiment of a run; ``all`` has one per experiment under its ``--out``):

- ``config.json``: the run's configuration tree (:mod:`cpgjax.config`);
- ``metrics.csv``: one row per (strategy, seed, generation) of :data:`METRICS`, kept current
  at every checkpoint;
- ``checkpoints/``: the newest verified checkpoints while it trains (:mod:`cpgjax.checkpoints`);
- ``best_params_<strategy>.npz``: each seed's best parameters, once finished;
- ``summary.json`` (:class:`Summary`), written last: a folder whose summary says the run's
  generations is finished (:meth:`RunFolder.finished`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fnmatch
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from cpgjax import io
from cpgjax.io import BadFile, UsageError

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
SUMMARY_FILE = "summary.json"
CHECKPOINTS = "checkpoints"
PARAMS_PATTERN = "best_params_{}.npz"
RUN_FILES = (CONFIG_FILE, METRICS_FILE, SUMMARY_FILE, "reward_curve.png")
RUN_PATTERNS = (PARAMS_PATTERN.format("*"), "gait_*.gif", "gait_*.mp4", "strip_*.png")
RUN_FOLDERS = (CHECKPOINTS, "tensorboard", "report")
"""What cpgjax writes into a run folder (``all``: also an experiment's subfolder of these;
the gait files are :mod:`cpgjax.replay`'s defaults): what ``--force`` may delete."""

METRICS = {"experiment": str, "algorithm": str, "seed": int, "generation": int, "best": float,
           "mean": float, "env_steps": int, "wall_seconds": float}  # fmt: skip
"""metrics.csv's columns and their types: the one place its header is declared."""


@dataclasses.dataclass(frozen=True)
class Metrics:
    """A metrics.csv as typed arrays, per strategy (seeds in increasing order)."""

    seeds: dict[str, list[int]]
    best: dict[str, np.ndarray]  # strategy -> [S, G]
    mean: dict[str, np.ndarray]  # strategy -> [S, G]
    env_steps: dict[str, np.ndarray]  # strategy -> [G] (per seed, cumulative)
    wall: np.ndarray  # [G] wall seconds since the run started (its longest strategy)

    @property
    def generations(self) -> int:
        """Generations recorded (0 for a file with no row)."""
        return max((b.shape[1] for b in self.best.values()), default=0)


@dataclasses.dataclass(frozen=True)
class StrategySummary:
    """One strategy's part of a summary.json."""

    final_best_rolling_mean: dict  # stats.summary of each seed's final rolling mean, per_seed
    final_generation_best: list
    wall_seconds: float
    env_steps_per_seed: int
    evaluation: list  # rows of cpgjax.evaluate.assess
    learn_centres: bool = True
    settings: dict | None = None  # None: written before strategies had settings
    generations: int | None = None


@dataclasses.dataclass(frozen=True)
class Summary:
    """A finished run's summary.json, checked field by field as it is read (every format
    cpgjax wrote keeps reading: the fields later formats added default to None)."""

    experiment: str
    backend: str
    device: str
    seeds: list
    generations: int
    steps: int
    algorithms: dict[str, StrategySummary]
    description: str = ""
    format: int | None = None
    run: str | None = None
    body: str | None = None
    backend_reason: str | None = None
    versions: list | None = None  # versions.record() entries, each with its from_generation
    cpg_sets: list | None = None
    noise_sigma: float | None = None
    train_seconds: float | None = None  # over every session that trained it
    train_seconds_this_session: float | None = None  # None: a study (many runs, one program)
    protocol: dict | None = None
    protocol_text: str | None = None
    figure: str | None = None

    def to_json(self) -> dict:
        d = {k: getattr(self, k) for k in _SUMMARY_ORDER if k != "figure" or self.figure}
        d["algorithms"] = {k: dataclasses.asdict(v) for k, v in self.algorithms.items()}
        return d

    @classmethod
    def from_json(cls, d: Any, where: str) -> Summary:
        """The summary in ``d`` (read from ``where``); BadFile naming what is wrong."""
        if not isinstance(d, dict):
            raise BadFile(f"{where}: not a JSON object")
        algs = d.get("algorithms")
        if not isinstance(algs, dict) or not all(isinstance(a, dict) for a in algs.values()):
            raise BadFile(f"{where}: 'algorithms' is not an object of strategies")
        parsed = {}
        for name, a in algs.items():
            rows = a.get("evaluation")
            if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
                raise BadFile(f"{where}: algorithms.{name}.evaluation is not a list of rows")
            for r in rows:
                for k in ("cpg_set", "noise_sigma", "mean_return", "mean_velocity"):
                    v = r.get(k)
                    ok = isinstance(v, str) if k == "cpg_set" else _number(v, none=True)
                    if not ok:
                        raise BadFile(
                            f"{where}: algorithms.{name}.evaluation {k}={v!r} is not valid"
                        )
            parsed[name] = _fields(StrategySummary, a, f"{where}: algorithms.{name}")
        return _fields(cls, dict(d, algorithms=parsed), where)


_SUMMARY_ORDER = ("format", "run", "experiment", "description", "body", "backend",
                  "backend_reason", "device", "versions", "seeds", "generations", "steps",
                  "cpg_sets", "noise_sigma", "train_seconds", "train_seconds_this_session",
                  "protocol", "protocol_text", "algorithms", "figure")  # fmt: skip
"""summary.json's keys in the order they are written (the order a reader meets them)."""

_KINDS = {"str": str, "int": int, "float": (int, float), "bool": bool, "list": list,
          "dict": dict}  # fmt: skip


def _number(v, none: bool = False) -> bool:
    return (none and v is None) or (isinstance(v, int | float) and not isinstance(v, bool))


def _is(v, kind: str) -> bool:
    """Whether JSON value ``v`` is of annotated ``kind`` (``float`` takes an int, ``int`` no
    bool)."""
    if kind == "float":
        return _number(v)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    return isinstance(v, _KINDS.get(kind.split("[")[0], object))


def _fields(cls, d: dict, where: str):
    """``cls`` from the known keys of ``d``, each of its annotated kind (unknown keys, which a
    newer cpgjax may write, are left out); BadFile naming a missing or mistyped field."""
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            if f.default is dataclasses.MISSING:
                raise BadFile(f"{where}: lacks {f.name!r}")
            continue
        v = d[f.name]
        kinds = [k.strip() for k in str(f.type).split("|")]
        ok = (v is None and "None" in kinds) or any(_is(v, k) for k in kinds)
        if not ok:
            raise BadFile(f"{where}: {f.name}={v!r} is not {str(f.type)}")
        kw[f.name] = v
    return cls(**kw)


class RunFolder:
    """One run folder (see the module docstring): its files, read and written only here.

    Readers take no lock and see whole files only (every write is atomic, :mod:`cpgjax.io`);
    a writer holds :func:`writer_lock`."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def __eq__(self, other) -> bool:
        return isinstance(other, RunFolder) and self.path == other.path

    def __hash__(self) -> int:
        return hash(self.path)

    @property
    def config_file(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def metrics_file(self) -> Path:
        return self.path / METRICS_FILE

    @property
    def summary_file(self) -> Path:
        return self.path / SUMMARY_FILE

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINTS

    def params_file(self, strategy: str) -> Path:
        return self.path / PARAMS_PATTERN.format(strategy)

    # -- reading ---------------------------------------------------------------------------

    def has_config(self) -> bool:
        return self.config_file.is_file()

    def config(self):
        """The run saved here (its :class:`cpgjax.config.RunConfig`): config.json, migrated
        from the first format if need be, else what its newest checkpoint records."""
        return load_saved(self.path)

    def experiment(self, run) -> str:
        """Which of ``run``'s experiments this folder holds (``all``: the folder's name)."""
        return self.path.name if len(run.experiments) > 1 else run.experiments[0]

    def metrics(self) -> Metrics:
        """metrics.csv, strictly: a missing, repeated or out-of-order generation is a BadFile."""
        path = self.metrics_file
        cols = io.read_csv(path, METRICS)
        per: dict[str, dict[int, dict[int, tuple]]] = {}
        for i, (alg, seed, g) in enumerate(
            zip(cols["algorithm"], cols["seed"], cols["generation"], strict=True)
        ):
            rows = per.setdefault(alg, {}).setdefault(seed, {})
            if g in rows:
                raise BadFile(
                    f"{path} line {i + 2}: {alg} seed {seed} generation {g} appears twice"
                )
            rows[g] = (
                cols["best"][i],
                cols["mean"][i],
                cols["env_steps"][i],
                cols["wall_seconds"][i],
            )
        seeds, best, mean, steps, wall = {}, {}, {}, {}, np.zeros(0)
        for alg, by_seed in per.items():
            lengths = {len(v) for v in by_seed.values()}
            for seed, v in by_seed.items():
                if sorted(v) != list(range(1, len(v) + 1)) or len(lengths) != 1:
                    raise BadFile(
                        f"{path}: {alg} seed {seed} has generations {min(v)}..{max(v)} of "
                        f"{max(lengths)}; expected 1..{max(lengths)} for every seed"
                    )
            seeds[alg] = sorted(by_seed)
            ordered = [by_seed[s] for s in seeds[alg]]
            best[alg] = np.array([[r[g][0] for g in sorted(r)] for r in ordered])
            mean[alg] = np.array([[r[g][1] for g in sorted(r)] for r in ordered])
            first = ordered[0]
            steps[alg] = np.array([first[g][2] for g in sorted(first)])
            w = np.array([first[g][3] for g in sorted(first)])
            wall = w if len(w) > len(wall) else wall
        return Metrics(seeds, best, mean, steps, wall)

    def summary(self) -> Summary | None:
        """summary.json, checked (None while the run is unfinished)."""
        if not self.summary_file.exists():
            return None
        return Summary.from_json(io.read_json(self.summary_file), str(self.summary_file))

    def generations_done(self) -> int:
        """Generations trained: its newest checkpoint's, else its metrics' (0: none)."""
        from cpgjax import checkpoints

        found = checkpoints.steps(self.checkpoints)
        if found:
            return found[0]
        if self.metrics_file.exists():
            return self.metrics().generations
        return 0

    def finished(self, generations: int | None = None) -> bool:
        """The one rule: a run is finished when its summary.json (written last) exists and
        says at least ``generations`` (default: its own configuration's) generations."""
        s = self.finished_generations()
        if s is None:
            return False
        if generations is None:
            generations = max(m.generations for m in self.config().members)
        return s >= generations

    def finished_generations(self) -> int | None:
        """The generations its summary.json says it finished, or None (no or damaged summary)."""
        try:
            s = self.summary()
        except BadFile:
            return None
        return None if s is None else s.generations

    def policy(self, strategy: str) -> np.ndarray:
        """Each seed's best parameters of ``strategy``: ``theta [S, D]`` (read without pickle)."""
        path = self.params_file(strategy)
        thetas = io.read_npz(path, ("theta",))["theta"]
        if thetas.ndim != 2 or thetas.shape[0] < 1 or not np.issubdtype(thetas.dtype, np.floating):
            raise BadFile(f"{path}: theta has shape {thetas.shape}; expected [seeds, D]")
        return thetas

    def versions(self) -> list[dict]:
        """The versions that made the run (``versions.record()`` entries with their
        ``from_generation``): its summary's, else its newest readable checkpoint's."""
        recs = None
        with contextlib.suppress(BadFile):
            s = self.summary()
            recs = None if s is None else s.versions
        if recs is None:
            found = _newest_meta(self.checkpoints, "versions")
            recs = None if found is None else found[1]
        return [r for r in recs or [] if isinstance(r, dict)]

    def last_host(self, run=None) -> tuple[int, dict | None]:
        """``(generation, record)``: from which generation on the host that trained the run
        last trained it, and that host's ``versions.record()`` (a run records a new host where
        anything that changes its numbers or the CPU model changed); ``(0, None)`` where
        unrecorded. Given its ``run`` (a :class:`cpgjax.config.RunConfig`), no earlier than
        the generation it continues another engine's run from: those were that engine's."""
        recs = self.versions()
        g0, rec = (int(recs[-1].get("from_generation", 0)), recs[-1]) if recs else (0, None)
        c = None if run is None else run.continued_from
        return (g0 if c is None else max(g0, c["generation"])), rec

    # -- writing (the writer holds the folder's lock) --------------------------------------

    def write_config(self, run) -> Path:
        from cpgjax import config as config_lib

        return io.write_json(self.config_file, config_lib.to_json(run))

    def write_metrics(self, curves) -> Path:
        """metrics.csv of the members ``curves`` (each with config, seeds, best [S, G],
        mean [S, G], wall [G], env_steps [G]: :class:`cpgjax.outputs.Curve`)."""
        rows = []
        for r in curves:
            for i, seed in enumerate(r.seeds):
                for g in range(r.best.shape[1]):
                    rows.append(
                        [
                            r.config.experiment, r.config.strategy, seed, g + 1,
                            f"{r.best[i, g]:.6g}", f"{r.mean[i, g]:.6g}", int(r.env_steps[g]),
                            f"{r.wall[g]:.3f}",
                        ]
                    )  # fmt: skip
        return io.write_csv(self.metrics_file, list(METRICS), rows)

    def write_params(self, strategy: str, **arrays) -> Path:
        return io.write_npz(self.params_file(strategy), **arrays)

    def write_summary(self, summary: Summary) -> Path:
        """summary.json: written last, it marks the run finished."""
        return io.write_json(self.summary_file, summary.to_json())


def experiment_folders(run, out: Path) -> dict[str, Path]:
    """Each experiment's run folder: ``out`` for one, ``out/<experiment>`` for several."""
    names = run.experiments
    return {n: out if len(names) == 1 else out / n for n in names}


def find(paths) -> list[tuple[RunFolder, Path]]:
    """Every run folder under ``paths`` (a metrics.csv beside a config.json, outside any
    checkpoints/), with the path it was found under; sorted by folder."""
    found = {
        (p.parent, Path(root))
        for root in paths
        for p in Path(root).rglob(METRICS_FILE)
        if (p.parent / CONFIG_FILE).exists() and CHECKPOINTS not in p.parent.parts
    }
    return [(RunFolder(folder), root) for folder, root in sorted(found)]


def load_saved(out: Path):
    """The run saved in ``out``: its config.json (migrated from the first format if need be),
    else the configuration its newest checkpoint records."""
    from cpgjax import checkpoints, distributed, migrate
    from cpgjax import config as config_lib

    out = Path(out)
    if not (out / CONFIG_FILE).exists():
        found = checkpoints.steps(out / CHECKPOINTS)
        recorded = recorded_config(out / CHECKPOINTS)
        if recorded is None:
            why = (
                f"no {CONFIG_FILE} there, and its checkpoints do not record their configuration"
                if found
                else f"no {CONFIG_FILE} and no checkpoint there"
            )
            if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
                why += "; --force deletes what is there and starts over"
            raise UsageError(f"nothing to resume in {out}: {why}")
        step, data = recorded
        if distributed.is_main():
            print(
                f"cpgjax: {out} has no {CONFIG_FILE}; resuming with the configuration recorded "
                f"in its checkpoint of generation {step}",
                flush=True,
            )
        return config_lib.from_json(data, str(out / CHECKPOINTS / str(step) / "meta"))
    data = io.read_json(out / CONFIG_FILE)
    if migrate.is_v1(data):
        found = checkpoints.steps(out / CHECKPOINTS)
        backend = None  # the backend its numbers were made on: its checkpoints say, or its summary
        if found:
            fp = checkpoints.read_meta(out / CHECKPOINTS, found[0]).get("fingerprint", {})
            backend = (fp.get("members") or [{}])[0].get("backend")
        elif (out / SUMMARY_FILE).exists():
            backend = io.read_json(out / SUMMARY_FILE).get("backend")
        from cpgjax import physics

        backend = backend or physics.resolve(data.get("backend") or "auto")[0]
        return migrate.migrate_v1(data, backend, "migrated from the first format")
    return config_lib.from_json(data, str(out / CONFIG_FILE))


def recorded_config(directory: Path) -> tuple[int, dict] | None:
    """``(generation, config)`` of the newest checkpoint in ``directory`` that records the run's
    configuration (``meta["config"]``); None where none does."""
    found = _newest_meta(directory, "config")
    return None if found is None or not isinstance(found[1], dict) else found


def _newest_meta(directory: Path, key: str) -> tuple[int, Any] | None:
    """``(generation, meta[key])`` of the newest readable checkpoint in ``directory`` whose
    meta has ``key``; None where none does."""
    from cpgjax import checkpoints

    for step in checkpoints.steps(directory):
        try:
            meta = checkpoints.read_meta(directory, step)
        except Exception:  # a damaged step (orbax raises many types): the next older one
            continue
        if meta.get(key) is not None:
            return step, meta[key]
    return None


LOCK_FILE = ".writer.lock"
"""Who holds a run folder's writer's lock (:func:`writer_lock`), while it holds it."""


class WriterLock:
    """This process's hold on a run folder: an exclusive ``flock`` on the folder itself,
    released by :meth:`release`, or by the OS when the process ends, however it ends."""

    def __init__(self, fd: int, folder: Path, made: bool):
        self.fd, self.folder, self.made = fd, folder, made  # made: taking it made the folder

    def release(self) -> None:
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                (self.folder / LOCK_FILE).unlink()
            os.close(self.fd)  # closing the descriptor drops the flock
            self.fd = -1

    def discard(self) -> None:
        """Release, and remove the folder if taking the lock made it (a refused run leaves
        no trace)."""
        self.release()
        if self.made:
            with contextlib.suppress(OSError):
                self.folder.rmdir()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def writer_lock(folder: Path, program: str) -> WriterLock:
    """Take the one writer's lock of ``folder`` (made if need be): an exclusive ``flock`` on
    the folder, with the holder written to its :data:`LOCK_FILE`.  A UsageError naming the
    holder's PID when another process holds it; the lock of a killed process is free again
    (the OS dropped it) and is taken over.  Readers (report, replay, ``--list``) take none."""
    import fcntl
    import time

    _check_path(folder)
    made = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        try:
            holder = (folder / LOCK_FILE).read_text().strip() or "another process"
        except OSError:
            holder = "another process"
        raise UsageError(
            f"{folder} is being written by {holder}; one writer per run folder: wait for it "
            "to end, or stop it (its checkpoint then resumes)"
        ) from None
    info = f"process {os.getpid()} ({program}, since {time.strftime('%Y-%m-%d %H:%M:%S')})"
    io.write_text(folder / LOCK_FILE, info)
    return WriterLock(fd, folder, made)


def _check_path(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise UsageError(f"--out {out} cannot be made: {probe} is a file")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out} is not writable (no write permission on {probe})")


def prepare_out(out: Path, resume: bool, force: bool) -> None:
    """Check and create the output folder (UsageError when it may not be used); ``force``
    deletes the run in it, saying what it deletes (never the writer's lock, which the
    caller holds: :func:`writer_lock`)."""
    if resume and force:
        raise UsageError("--resume and --force contradict each other; pass one")
    _check_path(out)
    entries = sorted(p for p in out.iterdir() if p.name != LOCK_FILE) if out.exists() else []
    if not entries or resume:
        return
    holds_run = (out / CONFIG_FILE).is_file() or (out / "checkpoints").is_dir()
    foreign = [p for p in entries if not _written_by_cpgjax(p)]
    if not force:
        if holds_run:
            raise UsageError(
                f"{out} already holds a run; pass --resume to continue it or --force to start over"
            )
        if not foreign:  # e.g. what an interrupted --force left
            raise UsageError(
                f"{out} holds what is left of a cpgjax run ({_listing(entries)}), with nothing "
                f"to resume (no {CONFIG_FILE}, no checkpoints/); pass --force to delete it and "
                "start over"
            )
        raise UsageError(
            f"--out {out} is not empty and not a cpgjax run folder (it holds "
            f"{_listing(foreign, 5)}); allowed: a new or empty folder, or a run folder"
        )
    if foreign and not holds_run:
        raise UsageError(
            f"--force refused: {out} is not a cpgjax run folder (it holds "
            f"{_listing(foreign, 5)}, which cpgjax does not write)"
        )
    print(f"cpgjax: --force deletes {out}: {_listing(entries)}", flush=True)
    last = {"checkpoints": 1, CONFIG_FILE: 2}  # what makes it a run folder goes last
    for p in sorted(entries, key=lambda p: last.get(p.name, 0)):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _written_by_cpgjax(p: Path, top: bool = True) -> bool:
    """Whether ``p``, an entry of a run folder, has a name cpgjax writes there (see
    :data:`RUN_FILES`; ``top``: also ``all``'s experiment subfolders)."""
    from cpgjax import experiments

    name = p.name
    if p.is_dir() and not p.is_symlink():
        if name in RUN_FOLDERS:
            return True
        return (
            top
            and name in experiments.PAPER
            and all(_written_by_cpgjax(q, top=False) for q in p.iterdir())
        )
    if name.startswith(".") and name.endswith(".tmp"):  # an atomic write cut short (cpgjax.io)
        name = name[1:-4].rsplit(".", 1)[0]
    return name in RUN_FILES or any(fnmatch.fnmatchcase(name, g) for g in RUN_PATTERNS)


def _listing(entries, most: int | None = None) -> str:
    """``checkpoints/ (generation 3), metrics.csv``: folders with a slash, checkpoints with
    their newest generation; ``most``: at most that many, then how many more."""
    from cpgjax import checkpoints

    names = []
    for p in entries:
        if p.is_dir() and not p.is_symlink():
            found = checkpoints.steps(p) if p.name == "checkpoints" else []
            names.append(f"{p.name}/" + (f" (generation {found[0]})" if found else ""))
        else:
            names.append(p.name)
    if most is not None and len(names) > most:
        names = names[:most] + [f"{len(names) - most} more"]
    return ", ".join(names)

"""Run folders: what cpgjax writes into one, the run saved in one, and the policy for
``--out`` (a new or empty folder, a run to resume, or one ``--force`` clears, saying what
it deletes).  The impure edge of :mod:`cpgjax.run`, shared by replay, report and study."""

from __future__ import annotations

import contextlib
import fnmatch
import os
import shutil
from pathlib import Path

CONFIG_FILE = "config.json"
RUN_FILES = ("config.json", "metrics.csv", "summary.json", "reward_curve.png")
RUN_PATTERNS = ("best_params_*.npz", "gait_*.gif", "gait_*.mp4", "strip_*.png")
RUN_FOLDERS = ("checkpoints", "tensorboard", "report")
"""What cpgjax writes into a run folder (``all``: also an experiment's subfolder of these;
the gait files are :mod:`cpgjax.replay`'s defaults): what ``--force`` may delete."""


def load_saved(out: Path):
    """The run saved in ``out``: its config.json (migrated from the first format if need be),
    else the configuration its newest checkpoint records."""
    from cpgjax import checkpoints, cli, distributed, io, migrate
    from cpgjax import config as config_lib

    if not (out / CONFIG_FILE).exists():
        found = checkpoints.steps(out / "checkpoints")
        recorded = recorded_config(out / "checkpoints")
        if recorded is None:
            why = (
                f"no {CONFIG_FILE} there, and its checkpoints do not record their configuration"
                if found
                else f"no {CONFIG_FILE} and no checkpoint there"
            )
            if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
                why += "; --force deletes what is there and starts over"
            raise cli.UsageError(f"nothing to resume in {out}: {why}")
        step, data = recorded
        if distributed.is_main():
            print(
                f"cpgjax: {out} has no {CONFIG_FILE}; resuming with the configuration recorded "
                f"in its checkpoint of generation {step}",
                flush=True,
            )
        return config_lib.from_json(data, str(out / "checkpoints" / str(step) / "meta"))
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


def recorded_config(directory: Path) -> tuple[int, dict] | None:
    """``(generation, config)`` of the newest checkpoint in ``directory`` that records the run's
    configuration (``meta["config"]``); None where none does."""
    from cpgjax import checkpoints

    for step in checkpoints.steps(directory):
        try:
            config = checkpoints.read_meta(directory, step).get("config")
        except Exception:  # a damaged step (orbax raises many types): the next older one
            continue
        if isinstance(config, dict):
            return step, config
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

    from cpgjax import cli, io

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
        raise cli.UsageError(
            f"{folder} is being written by {holder}; one writer per run folder: wait for it "
            "to end, or stop it (its checkpoint then resumes)"
        ) from None
    info = f"process {os.getpid()} ({program}, since {time.strftime('%Y-%m-%d %H:%M:%S')})"
    io.write_text(folder / LOCK_FILE, info)
    return WriterLock(fd, folder, made)


def _check_path(out: Path) -> None:
    from cpgjax import cli

    if out.exists() and not out.is_dir():
        raise cli.UsageError(f"--out {out} is a file, not a folder")
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise cli.UsageError(f"--out {out} cannot be made: {probe} is a file")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise cli.UsageError(f"--out {out} is not writable (no write permission on {probe})")


def prepare_out(out: Path, resume: bool, force: bool) -> None:
    """Check and create the output folder (UsageError when it may not be used); ``force``
    deletes the run in it, saying what it deletes (never the writer's lock, which the
    caller holds: :func:`writer_lock`)."""
    from cpgjax import cli

    if resume and force:
        raise cli.UsageError("--resume and --force contradict each other; pass one")
    _check_path(out)
    entries = sorted(p for p in out.iterdir() if p.name != LOCK_FILE) if out.exists() else []
    if not entries or resume:
        return
    holds_run = (out / CONFIG_FILE).is_file() or (out / "checkpoints").is_dir()
    foreign = [p for p in entries if not _written_by_cpgjax(p)]
    if not force:
        if holds_run:
            raise cli.UsageError(
                f"{out} already holds a run; pass --resume to continue it or --force to start over"
            )
        if not foreign:  # e.g. what an interrupted --force left
            raise cli.UsageError(
                f"{out} holds what is left of a cpgjax run ({_listing(entries)}), with nothing "
                f"to resume (no {CONFIG_FILE}, no checkpoints/); pass --force to delete it and "
                "start over"
            )
        raise cli.UsageError(
            f"--out {out} is not empty and not a cpgjax run folder (it holds "
            f"{_listing(foreign, 5)}); allowed: a new or empty folder, or a run folder"
        )
    if foreign and not holds_run:
        raise cli.UsageError(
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

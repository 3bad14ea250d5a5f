"""The checkpoint store: orbax checkpoints of a run, each with a digest of its arrays.

A checkpoint holds the trainer state of every member, the metrics so far (``history``)
and a ``meta`` record: the generation, the run's fingerprint (:func:`cpgjax.config.
fingerprint`) and the SHA-256 of every array.  Writes are atomic (orbax writes a
temporary folder, then renames it); the two newest steps are kept.  On resume every step
is verified against its digest: a damaged newest step is reported, removed and the next
older one used.  A checkpoint of the first format (no format version in its fingerprint)
is verified against the migrated run's ``legacy_fingerprint``.  This module is part of
the impure edge, with :mod:`cpgjax.runner` and :mod:`cpgjax.io`.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
from pathlib import Path

import jax
import numpy as np

from cpgjax import config as config_lib

log = logging.getLogger(__name__)


class RunError(ValueError):
    """A run cannot start or continue (bad checkpoint, config mismatch, ...)."""


class NoCheckpoint(RunError):
    """No complete checkpoint exists yet."""


def digest(state, history: dict) -> str:
    """SHA-256 of every array of a checkpoint (dtype, shape and bytes, in tree order)."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((state, history)):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _manager(directory: Path):
    import orbax.checkpoint as ocp

    kw = {}
    if jax.process_count() > 1:  # only process 0 saves; each process restores on its own
        me = jax.process_index()
        kw["multiprocessing_options"] = ocp.options.MultiprocessingOptions(
            primary_host=me, active_processes={me}
        )
        # orbax before 0.12.12 refuses to create the root with active_processes set
        directory.mkdir(parents=True, exist_ok=True)
        kw["create"] = False
    opts = ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False, **kw)
    return ocp.CheckpointManager(directory.absolute(), options=opts)


def _clean_temporary(directory: Path) -> None:
    """Remove what a kill during a checkpoint write left behind (never a finished step)."""
    for p in directory.glob("*.orbax-checkpoint-tmp*"):
        log.warning("removing an unfinished checkpoint write: %s", p)
        shutil.rmtree(p, ignore_errors=True)


def steps(directory: Path) -> list[int]:
    """The finished checkpoint steps in ``directory``, newest first ([] if none)."""
    if not directory.is_dir():
        return []
    return sorted(
        (int(p.name) for p in directory.iterdir() if p.name.isdigit() and p.is_dir()),
        reverse=True,
    )


def save(directory: Path, state, history: dict, meta: dict) -> None:
    """Write one checkpoint with the digest of its arrays (see the module docstring).

    A write that fails on the file system (a full disk, a lost folder) raises one OSError
    naming the checkpoint; orbax's and tensorstore's own reports of it are silenced.
    """
    import orbax.checkpoint as ocp

    step = int(meta["generation"])
    mngr = _manager(directory)
    if step in mngr.all_steps():
        mngr.close()
        return
    meta = dict(meta, digest=digest(state, history))
    quiet = _Quiet()
    with quiet:
        try:
            mngr.save(
                step,
                args=ocp.args.Composite(
                    state=ocp.args.StandardSave(state),
                    history=ocp.args.StandardSave(history),
                    meta=ocp.args.JsonSave(meta),
                ),
            )
            mngr.wait_until_finished()
        except Exception as e:  # orbax wraps a full disk or a lost folder in its own errors
            cause = _os_cause(e)
            if cause is None:
                raise
            quiet.keep()  # its worker threads go on reporting the failure after this
            what = cause.strerror or _first_line(cause)
            raise OSError(
                cause.errno, f"{what} while writing checkpoint {step} in {directory}"
            ) from None
        finally:
            try:
                mngr.close()
            except Exception:  # closing after a failed write fails the same way
                if not quiet.kept:
                    raise


class _Quiet:
    """Silence orbax's, absl's, asyncio's and tensorstore's reports of a failing checkpoint
    write (their loggers, and tracebacks printed by their worker threads) for the duration;
    after :meth:`keep`, for the rest of the process: the failure is raised as one OSError,
    and their threads go on reporting it after that (the program is about to stop)."""

    LOGGERS = ("absl", "orbax", "asyncio", "tensorstore", "etils")

    def __init__(self):
        self.kept = False

    def keep(self) -> None:
        self.kept = True

    def __enter__(self):
        import sys
        import threading

        self.levels = {n: logging.getLogger(n).level for n in self.LOGGERS}
        for n in self.LOGGERS:
            logging.getLogger(n).setLevel(logging.CRITICAL + 1)
        self.hooks = threading.excepthook, sys.excepthook, sys.unraisablehook
        main = threading.main_thread()

        def thread_hook(args, previous=self.hooks[0]):  # an orbax worker thread's error
            if args.thread is main:
                previous(args)

        def print_hook(*exc, previous=self.hooks[1]):
            if threading.current_thread() is main:
                previous(*exc)

        def unraisable_hook(u, previous=self.hooks[2]):  # tensorstore's callbacks, which call
            if threading.current_thread() is main:  # a closed event loop after the failure
                previous(u)

        threading.excepthook, sys.excepthook, sys.unraisablehook = (
            thread_hook, print_hook, unraisable_hook
        )  # fmt: skip
        return self

    def __exit__(self, *exc):
        import sys
        import threading

        if not self.kept:
            for n, level in self.levels.items():
                logging.getLogger(n).setLevel(level)
            threading.excepthook, sys.excepthook, sys.unraisablehook = self.hooks
            _drop_orphaned_callbacks()
        return False


def _drop_orphaned_callbacks() -> None:
    """Keep out of stderr what orbax's abandoned work reports after a failed read or write
    (nothing is lost): tensorstore's late callbacks into the event loop orbax has closed
    ("Event loop is closed"), and the tasks it never awaited ("... exception was never
    retrieved"; only orbax uses asyncio here)."""
    import sys
    import threading

    asyncio_log = logging.getLogger("asyncio")
    if not any(isinstance(f, _Orphans) for f in asyncio_log.filters):
        asyncio_log.addFilter(_Orphans())
    previous = sys.unraisablehook
    if getattr(previous, "drops_orphans", False):
        return

    def hook(u):
        orphan = isinstance(u.exc_value, RuntimeError) and str(u.exc_value) == (
            "Event loop is closed"
        )
        if not orphan or threading.current_thread() is threading.main_thread():
            previous(u)

    hook.drops_orphans = True
    sys.unraisablehook = hook


class _Orphans(logging.Filter):
    """Drops asyncio's reports of tasks and futures that orbax left behind."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = str(record.msg)
        return not text.startswith(
            ("Task exception was never retrieved", "Future exception was never retrieved")
        )


def _os_cause(e: BaseException) -> OSError | None:
    """The OSError behind an orbax or tensorstore error, if there is one."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError):
            return e
        text = str(e)
        for marker, errno_name in (
            ("No space left", "ENOSPC"),
            ("Permission denied", "EACCES"),
            ("Disk quota exceeded", "EDQUOT"),
            ("Read-only file system", "EROFS"),
        ):
            if marker in text:
                import errno
                import os

                code = getattr(errno, errno_name)
                return OSError(code, os.strerror(code))
        e = e.__cause__ or e.__context__
    return None


def read_meta(directory: Path, step: int) -> dict:
    """The ``meta`` record of one checkpoint step."""
    import orbax.checkpoint as ocp

    mngr = _manager(directory)
    try:
        r = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        return dict(r["meta"])
    finally:
        mngr.close()


def matches(meta: dict, fingerprint: dict, legacy: dict | None, earlier: dict | None = None
            ) -> str | None:  # fmt: skip
    """None if a checkpoint's fingerprint is the run's, else where they differ (``earlier``:
    a continued run's ``continued_from``, whose engine's checkpoints up to its generation are
    the run's too)."""
    theirs = meta.get("fingerprint")
    if not isinstance(theirs, dict):
        return "the checkpoint has no fingerprint"
    if (earlier is not None and theirs.get("digest") == earlier["fingerprint"]
            and meta.get("generation", 0) <= earlier["generation"]):  # fmt: skip
        return None
    if "format" not in theirs:  # the first format
        if legacy is None:
            return "the checkpoint is of the first format and the run's config.json is not"
        return config_lib.difference(theirs, legacy)
    if theirs.get("digest") == fingerprint["digest"]:
        return None
    return config_lib.difference(theirs, fingerprint) or "its digest differs"


def _restore_step(mngr, step: int, abstract, fingerprint: dict, legacy, directory: Path,
                  earlier=None):  # fmt: skip
    """``(state, history, meta)`` of one step, verified against its digest."""
    import orbax.checkpoint as ocp

    meta = dict(mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])
    diff = matches(meta, fingerprint, legacy, earlier)
    if diff:
        raise RunError(
            f"checkpoint in {directory} is from another configuration ({diff}); "
            "use a new --out or --force to start over"
        )
    r = mngr.restore(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardRestore(), history=ocp.args.StandardRestore()
        ),
    )
    state = _rebuild(abstract, r["state"])
    history = {k: np.asarray(v) for k, v in r["history"].items()}
    if meta.get("digest") != digest(state, history):
        raise ValueError("its arrays do not match the digest written with them")
    return state, history, meta


def _rebuild(abstract, raw):
    """The restored arrays ``raw`` (nested lists and dicts, as orbax reads them back without
    a target) in the structure of ``abstract``, matched by path.

    A state field that is None (no arrays) may be absent on disk, so states that gained
    optional fields still read the checkpoints written before them.
    """
    leaves, tree = jax.tree_util.tree_flatten_with_path(abstract)
    out = []
    for path, want in leaves:
        node = raw
        for k in path:
            key = getattr(k, "idx", getattr(k, "name", getattr(k, "key", None)))
            try:
                node = node[key]
            except (KeyError, IndexError, TypeError):
                raise ValueError(f"it lacks {jax.tree_util.keystr(path)}") from None
        a = np.asarray(node)
        if a.shape != tuple(want.shape) or a.dtype != want.dtype:
            raise ValueError(
                f"{jax.tree_util.keystr(path)} is {a.dtype}{list(a.shape)}, expected "
                f"{want.dtype}{list(want.shape)}"
            )
        out.append(a)
    return jax.tree_util.tree_unflatten(tree, out)


def load(directory: Path, abstract, fingerprint: dict, legacy: dict | None = None,
         earlier: dict | None = None):  # fmt: skip
    """The newest valid checkpoint ``(state, history, meta)``; ``abstract``: the state's shapes
    (``legacy``, ``earlier``: the other fingerprints a step may have, see :func:`matches`).

    :class:`NoCheckpoint` when no step exists; RunError when every step is damaged or one
    is from another configuration.
    """
    if not directory.exists():
        raise NoCheckpoint(f"no checkpoint to resume in {directory}")
    _clean_temporary(directory)
    try:
        mngr = _manager(directory)
        found = sorted(mngr.all_steps(), reverse=True)
    except Exception as e:  # orbax raises many types for damaged folders
        raise RunError(f"checkpoints in {directory} are unreadable ({_first_line(e)})") from None
    if not found:
        raise NoCheckpoint(f"no checkpoint to resume in {directory}")
    _drop_orphaned_callbacks()  # a damaged step fails with reads still in flight
    problems = []
    for step in found:
        try:
            out = _restore_step(mngr, step, abstract, fingerprint, legacy, directory, earlier)
        except RunError:
            raise
        except Exception as e:
            problems.append(f"step {step}: {_first_line(e)}")
            log.warning("checkpoint step %d in %s is damaged (%s)", step, directory, problems[-1])
            continue
        for bad in found[: found.index(step)]:  # newer and damaged: never resumed, never kept
            mngr.delete(bad)
        if problems:
            print(
                f"cpgjax: the newest checkpoint was damaged ({'; '.join(problems)}); "
                f"resuming from generation {step}",
                flush=True,
            )
        mngr.close()
        return out
    raise RunError(
        f"every checkpoint in {directory} is damaged ({'; '.join(problems)}); "
        "pass --force to start over"
    )


def _first_line(e: BaseException) -> str:
    return str(e).splitlines()[0][:200] if str(e) else type(e).__name__

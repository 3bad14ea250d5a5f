"""Atomic file output: every file is written to a temporary name, then renamed.

A crash, kill -9 or Ctrl-C therefore leaves either the old file or the new one, never a
half-written one.  This module and :mod:`cpgjax.runner` are the project's impure edge.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path, text: str) -> Path:
    """Write text atomically."""
    return write_bytes(path, text.encode())


def write_json(path, obj) -> Path:
    """Write JSON atomically (NaN written as null)."""
    return write_text(path, json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n")


def write_csv(path, header: list[str], rows) -> Path:
    """Write a CSV atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return write_text(path, buf.getvalue())


def write_npz(path, **arrays) -> Path:
    """Write a ``.npz`` of arrays atomically."""
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return write_bytes(path, buf.getvalue())


def write_figure(path, fig) -> Path:
    """Save a matplotlib figure as PNG atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    return write_bytes(path, buf.getvalue())


def os_error_text(e: OSError) -> str:
    """One line for an OSError: what went wrong and on which path."""
    where = f": {e.filename}" if getattr(e, "filename", None) else ""
    return f"{e.strerror or e}{where}"


class BadFile(ValueError):
    """A run file that is missing, truncated or not what cpgjax writes (one-line message)."""


class UsageError(ValueError):
    """Bad command-line input (a flag, a folder given to ``--out``): one line, exit code 2."""


def read_json(path):
    """The JSON in ``path``; :class:`BadFile` naming the file when it cannot be read."""
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise BadFile(f"{path} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BadFile(f"{path} is not readable JSON ({e})") from None


def read_csv(path, columns: dict) -> dict[str, list]:
    """The columns of a CSV that :func:`write_csv` wrote, parsed strictly.

    ``columns`` maps each expected header name to its type (``int``, ``float``, ``str``).
    A missing or extra column, a row with the wrong number of fields, a value that does
    not parse, or a file that does not end in a newline (cut mid-row, so its last number
    may be cut short) is a :class:`BadFile` naming the file and line.
    """
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise BadFile(f"{path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise BadFile(f"{path} is not readable ({e})") from None
    if not text.endswith("\n"):
        raise BadFile(f"{path} is truncated: line {text.count(chr(10)) + 1} has no end")
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or rows[0] != list(columns):
        raise BadFile(f"{path} line 1: header {rows[0] if rows else []} is not {list(columns)}")
    out: dict[str, list] = {k: [] for k in columns}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(columns):
            raise BadFile(f"{path} line {i}: {len(row)} fields, expected {len(columns)}")
        for (name, kind), value in zip(columns.items(), row, strict=True):
            try:
                out[name].append(kind(value))
            except ValueError:
                raise BadFile(f"{path} line {i}: {name}={value!r} is not {kind.__name__}") from None
    return out


def read_npz(path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Arrays ``keys`` of an ``.npz``; :class:`BadFile` when it is missing, damaged or lacks one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise BadFile(f"{path} lacks {', '.join(missing)}")
            return {k: np.asarray(z[k]) for k in z.files}
    except FileNotFoundError:
        raise BadFile(f"{path} does not exist") from None
    except BadFile:
        raise
    except Exception as e:  # zipfile, pickle and format errors of a damaged file
        raise BadFile(f"{path} is damaged or not an .npz ({type(e).__name__}: {e})") from None


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return None if not np.isfinite(f) else f
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def exit_code(prog: str, body, resume: str | None = None) -> int:
    """Run a command's ``body()`` (its exit code) and turn what it raises into one line on
    stderr and an exit code: 2 for bad input or a file it cannot read or write, the
    signal's code (130, 143) when it was stopped, 3 when its budget ran out.  ``resume``:
    how the user continues a run it stopped (said after every stop and a full disk)."""
    import errno
    import sys

    from cpgjax import fields, interrupts

    then = f"; {resume}" if resume else ""
    try:
        return body()
    except (BadFile, fields.ConfigError, ValueError) as e:  # RunError, UsageError too
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a folder or file it cannot write (disk full, permissions)
        full = resume and e.errno in (errno.ENOSPC, errno.EDQUOT)
        hint = f"; free some space{then}" if full else ""
        print(f"{prog}: error: {os_error_text(e)}{hint}", file=sys.stderr)
        return 2
    except interrupts.Interrupted as e:
        print(f"\n{prog}: {e}{then}", file=sys.stderr)
        return e.exit_code
    except interrupts.Stopped as e:
        print(f"\n{prog}: interrupted ({e}){then}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted (stopped by Ctrl-C){then}", file=sys.stderr)
        return 130

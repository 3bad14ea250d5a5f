"""Typed settings: dataclass fields that carry their help, range and allowed values.

Every setting of cpgjax (a strategy's, the protocol's, an engine's, a run's) is a field
made by :func:`setting` on a frozen :class:`Checked` dataclass.  Building one validates
every field once, here, with one message format (``name=value is out of range; allowed:
...``); the command line (:mod:`cpgjax.cli`), ``config.json`` and the checkpoint
fingerprint (:mod:`cpgjax.config`) are derived from the same fields with
:func:`to_dict` and :func:`from_dict`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any

import numpy as np

_META = "cpgjax"


class ConfigError(ValueError):
    """A setting outside what is allowed: one line naming the setting, its value and the rule.

    ``name`` is the setting's name where it was checked; :meth:`renamed` gives the same
    error under the name the user typed (a command-line flag, a config.json path).
    """

    def __init__(self, name: str, value: Any, allowed: str, problem: str = "out of range"):
        self.name, self.value, self.allowed, self.problem = name, value, allowed, problem
        super().__init__(f"{name}={_show(value)} is {problem}; allowed: {allowed}")

    def renamed(self, name: str) -> ConfigError:
        return ConfigError(name, self.value, self.allowed, self.problem)


def _show(value: Any) -> str:
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e16:
        return repr(value)
    return repr(value) if isinstance(value, str) or value is None else str(value)


def setting(
    default: Any,
    help: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple | None = None,
    even: bool = False,
    numbers: bool = True,
    added: bool = False,
    flag: str | None = None,
    aliases: tuple[str, ...] = (),
) -> Any:
    """A dataclass field with its help and rule.

    ``low``/``high`` bound a number (``*_open``: strictly); a float must also be finite.
    ``choices``: the allowed values.  ``numbers=False``: the setting cannot change a run's
    numbers (left out of the fingerprint).  ``added=True``: a setting added after runs
    were made, whose default is what those runs did: left out of the fingerprint while it
    has its default, so that their checkpoints keep resuming (every setting added from
    now on is one).  ``flag``: the command-line name when it is not derived from the
    field's (``aliases``: more names for it).
    """
    meta = dict(
        help=help,
        low=low,
        high=high,
        low_open=low_open,
        high_open=high_open,
        choices=choices,
        even=even,
        numbers=numbers,
        added=added,
        flag=flag,
        aliases=aliases,
    )
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata={_META: meta})
    return dataclasses.field(default=default, metadata={_META: meta})


def meta(f: dataclasses.Field) -> dict:
    """The :func:`setting` metadata of a field (empty for a plain field)."""
    return f.metadata.get(_META, {})


@functools.cache
def hints(cls) -> dict[str, Any]:
    """The resolved type annotations of a dataclass."""
    return typing.get_type_hints(cls)


def _optional(hint) -> tuple[Any, bool]:
    """``(inner type, whether None is allowed)`` of a hint like ``int | None``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return (args[0] if len(args) == 1 else Any), True
    return hint, False


def _kind_text(hint) -> str:
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
    if typing.get_origin(hint) is tuple:
        return "a list"
    return names.get(hint, getattr(hint, "__name__", str(hint)))


def coerce(name: str, value: Any, hint) -> Any:
    """``value`` as ``hint`` asks for it (lists become tuples, ints floats), or ConfigError."""
    inner, nullable = _optional(hint)
    if inner is Any:
        return value
    if value is None:
        if nullable:
            return None
        raise ConfigError(name, value, _kind_text(inner), "not set")
    if inner is bool:
        if isinstance(value, bool | np.bool_):
            return bool(value)
    elif inner is int:
        if isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_):
            return int(value)
    elif inner is float:
        if isinstance(value, int | float | np.integer | np.floating) and not isinstance(
            value, bool | np.bool_
        ):
            return float(value)
    elif inner is str:
        if isinstance(value, str):
            return value
    elif typing.get_origin(inner) is tuple:
        if isinstance(value, list | tuple):
            (item, *_) = typing.get_args(inner) or (Any,)
            return tuple(coerce(f"{name}[{i}]", v, item) for i, v in enumerate(value))
    elif dataclasses.is_dataclass(inner):
        if isinstance(value, inner):
            return value
        if isinstance(value, dict):
            return from_dict(inner, value, prefix=f"{name}.")
    raise ConfigError(name, value, _kind_text(inner), "of the wrong type")


def allowed_text(m: dict, integer: bool) -> str:
    """The rule of a setting in words: ``>= 1``, ``(0, 1]``, ``1..100``, ``a, b``."""
    if m.get("choices"):
        return ", ".join(str(c) for c in m["choices"])
    lo, hi = m.get("low"), m.get("high")
    fmt = _fmt_int if integer else _fmt
    even = "even, " if m.get("even") else ""
    if lo is not None and hi is not None:
        if integer and not m["low_open"] and not m["high_open"]:
            return f"{even}{fmt(lo)}..{fmt(hi)}"
        left, right = "(" if m["low_open"] else "[", ")" if m["high_open"] else "]"
        return f"{even}{left}{fmt(lo)}, {fmt(hi)}{right}"
    if lo is not None:
        return f"{even}{'>' if m['low_open'] else '>='} {fmt(lo)}"
    if hi is not None:
        return f"{even}{'<' if m['high_open'] else '<='} {fmt(hi)}"
    return "a finite number" if not integer else "an integer"


def _fmt(x: float) -> str:
    if math.isclose(x, math.pi):
        return "pi"
    if math.isclose(x, -math.pi):
        return "-pi"
    return f"{x:g}" if abs(x) < 1e6 else f"{x:.3g}"


def _fmt_int(x: float) -> str:
    x = int(x)
    for p in (64, 63, 32, 31):
        if x == 2**p:
            return f"2**{p}"
        if x == 2**p - 1:
            return f"2**{p} - 1"
    return f"{x:,}" if abs(x) >= 100_000 else str(x)


def check_value(name: str, value: Any, m: dict, integer: bool = False) -> None:
    """ConfigError unless a number (or a choice) obeys the rule ``m`` of :func:`setting`."""
    if value is None:
        return
    if m.get("choices") is not None:
        if value not in m["choices"]:
            raise ConfigError(name, value, allowed_text(m, integer), "unknown")
        return
    if not isinstance(value, int | float) or isinstance(value, bool):
        return
    bad = isinstance(value, float) and not math.isfinite(value)
    lo, hi = m.get("low"), m.get("high")
    if lo is not None:
        bad |= value <= lo if m.get("low_open") else value < lo
    if hi is not None:
        bad |= value >= hi if m.get("high_open") else value > hi
    bad |= bool(m.get("even")) and int(value) % 2 != 0
    if bad:
        raise ConfigError(name, value, allowed_text(m, integer))


def check_range(name: str, value, **rule) -> None:
    """ConfigError unless a number (an int keeps its exactness), or every entry of a concrete
    array, obeys ``rule`` (the keywords of :func:`setting`); for values that are not settings."""
    m = dict(low=None, high=None, low_open=False, high_open=False, choices=None, even=False)
    m.update(rule)
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        check_value(name, int(value), m, integer=True)
        return
    for v in np.ravel(np.asarray(value, dtype=float)):
        check_value(name, float(v), m)


class Checked:
    """Mixin of frozen setting dataclasses: every field is type-checked and range-checked
    when the object is built (``__post_init__``); subclasses add cross-field rules in
    :meth:`check`."""

    def __post_init__(self):
        h = hints(type(self))
        for f in dataclasses.fields(self):
            value = coerce(f.name, getattr(self, f.name), h[f.name])
            inner, _ = _optional(h[f.name])
            check_value(f.name, value, meta(f), integer=inner is int)
            if value is not getattr(self, f.name):
                object.__setattr__(self, f.name, value)
        self.check()

    def check(self) -> None:
        """Rules that involve several fields (none by default)."""


def to_dict(obj) -> dict:
    """A setting dataclass as plain JSON-ready data (tuples become lists)."""

    def plain(v):
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        return v

    return plain(obj)


def from_dict(cls, data: Any, prefix: str = "", decode: dict | None = None):
    """Build ``cls`` from :func:`to_dict`'s data, strictly: unknown keys, wrong types and
    bad values are a ConfigError naming the key's path (``prefix`` + name).

    ``decode`` maps a field name to a function ``(value, data, path) -> value`` for fields
    whose type depends on other fields (a strategy's settings).
    """
    if not isinstance(data, dict):
        raise ConfigError(
            prefix.rstrip(".") or cls.__name__, data, "an object", "of the wrong type"
        )
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in names]
    if unknown:
        raise ConfigError(prefix + unknown[0], data[unknown[0]], ", ".join(names), "not a setting")
    h = hints(cls)
    kw = {}
    for name, value in data.items():
        path = prefix + name
        if decode and name in decode:
            kw[name] = decode[name](value, data, path)
        else:
            kw[name] = coerce(path, value, h[name])
    try:
        return cls(**kw)
    except ConfigError as e:
        raise e.renamed(prefix + e.name) from None

"""Knob values of a sweep file: one value, a list of values, or a range, as config values.

A TOML value of a knob is one value (``updates = false``), a list of values (``order = [1, 2,
3]``) or a range table: ``{start = 10, stop = 50, step = 10}`` (``start``, ``start + step``, ...
up to ``stop`` included when it lands on the grid) or ``{start = 0.25, stop = 4.0, num = 5}``
(``num`` evenly spaced values, ends included; ``log = true`` spaces them geometrically). For a
knob whose type is a tuple (a policy's ``fields``), a list of strings is one value and a list
of lists is a list of values.

Values become the strings the command line would give (``true``, ``0.5``, ``step;held``,
``none``), so that the engine's own coercion (:func:`cachesim.spec.make_config`) checks
and converts them exactly as it does for ``--set`` and spec strings.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any

from cachesim.errors import ConfigError

RANGE_KEYS = frozenset({"start", "stop", "step", "num", "log"})
MAX_AXIS = 100_000
"""Values one range may expand to (a guard against a typo such as ``step = 0.0001``)."""


def is_tuple_hint(hint: Any) -> bool:
    """Whether a field's declared type is a tuple (possibly optional)."""
    if typing.get_origin(hint) is tuple:
        return True
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return any(is_tuple_hint(a) for a in typing.get_args(hint))
    return False


@functools.cache
def field_hints(cls: type) -> dict[str, Any]:
    """The init fields of a config dataclass and their declared types."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls) if f.init}


def axis(raw: Any, key: str, *, tuple_field: bool = False) -> list[Any]:
    """The values of one knob: a list for a list or a range table, else the single value."""
    if isinstance(raw, dict):
        return range_values(raw, key)
    if isinstance(raw, list):
        if tuple_field and not any(isinstance(v, list) for v in raw):
            return [raw]
        if not raw:
            raise ConfigError(f"{key}: an empty list gives no value to sweep")
        return list(raw)
    return [raw]


def range_values(table: dict[str, Any], key: str) -> list[int | float]:
    """Expand ``{start, stop, step}`` or ``{start, stop, num[, log]}``."""
    unknown = set(table) - RANGE_KEYS
    if unknown:
        raise ConfigError(f"{key}: unknown range key(s) {', '.join(sorted(unknown))} (a range has start, stop "
                          "and step, or start, stop, num and optionally log)")
    for k in ("start", "stop"):
        if k not in table:
            raise ConfigError(f"{key}: a range needs {k!r}; got {table!r}")
        if isinstance(table[k], bool) or not isinstance(table[k], int | float) or not math.isfinite(table[k]):
            raise ConfigError(f"{key}.{k}: expected a finite number; got {table[k]!r}")
    start, stop = table["start"], table["stop"]
    if ("step" in table) == ("num" in table):
        raise ConfigError(f"{key}: a range needs exactly one of 'step' and 'num'; got {table!r}")
    if "step" in table:
        if "log" in table:
            raise ConfigError(f"{key}: 'log' goes with 'num', not 'step'")
        step = table["step"]
        if isinstance(step, bool) or not isinstance(step, int | float) or not 0 < step < math.inf:
            raise ConfigError(f"{key}.step: expected a finite number > 0; got {step!r}")
        if stop < start:
            raise ConfigError(f"{key}: stop ({stop!r}) is below start ({start!r})")
        n = math.floor((stop - start) / step + 1e-9) + 1
        _check_len(n, key)
        if all(isinstance(table[k], int) for k in ("start", "stop", "step")):
            return [start + i * step for i in range(n)]
        return [_round(start + i * step) for i in range(n)]
    num = table["num"]
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise ConfigError(f"{key}.num: expected an integer >= 1; got {num!r}")
    _check_len(num, key)
    log = table.get("log", False)
    if not isinstance(log, bool):
        raise ConfigError(f"{key}.log: expected true or false; got {log!r}")
    if num == 1:
        return [start]
    if log:
        if not (start > 0 and stop > 0):
            raise ConfigError(f"{key}: a log range needs start and stop > 0; got {start!r}, {stop!r}")
        ratio = (stop / start) ** (1 / (num - 1))
        vals = [_round(start * ratio ** i) for i in range(num)]
    else:
        vals = [_round(start + (stop - start) * i / (num - 1)) for i in range(num)]
    vals[0], vals[-1] = float(start), float(stop)
    if isinstance(start, int) and isinstance(stop, int) and all(v.is_integer() for v in vals):
        return [int(v) for v in vals]
    return vals


def _check_len(n: int, key: str) -> None:
    if n > MAX_AXIS:
        raise ConfigError(f"{key}: the range expands to {n} values (at most {MAX_AXIS})")


def _round(x: float) -> float:
    """Floating-point noise off a grid value (``0.1 * 3`` is ``0.3``)."""
    return float(f"{x:.12g}")


def spec_value(v: Any, key: str) -> str:
    """A TOML value as the string the engine's coercion reads."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ConfigError(f"{key}: expected a finite number; got {v!r}")
        return repr(v)
    if isinstance(v, str):
        return v
    if isinstance(v, list):
        parts = [spec_value(x, key) for x in v]
        if any(";" in p or "|" in p for p in parts):
            raise ConfigError(f"{key}: list items must not contain ';' or '|'; got {v!r}")
        return ";".join(parts)
    raise ConfigError(f"{key}: expected a boolean, number, string or list; got {v!r}")

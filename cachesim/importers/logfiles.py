"""Reading log files so that every failure names the file, the line and the field.

Shared by the importers: a JSON or JSONL file is read into ``(line, object)`` pairs, and a field
is taken with its expected type, or a :class:`~cachesim.errors.LogError` says which file, line
and field broke which expectation.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cachesim.errors import LogError

_MISSING = object()


def _lenient(value: str) -> float:
    """COMBO writes NaN (the mean of an empty list); Python's json reads it, we keep it."""
    return float(value)


def load_json(path: Path) -> Any:
    """One JSON document; a syntax error names its line."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LogError(str(path), None, None, f"cannot read: {exc.strerror or exc}") from None
    try:
        return json.loads(text, parse_constant=_lenient)
    except json.JSONDecodeError as exc:
        raise LogError(str(path), exc.lineno, None, f"not JSON: {exc.msg}") from None


def load_jsonl(path: Path) -> list[tuple[int, dict[str, Any]]]:
    """One JSON object per non-empty line, with its 1-based line number."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise LogError(str(path), None, None, f"cannot read: {exc.strerror or exc}") from None
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line, parse_constant=_lenient)
        except json.JSONDecodeError as exc:
            raise LogError(str(path), n, None, f"not JSON: {exc.msg}") from None
        if not isinstance(obj, dict):
            raise LogError(str(path), n, None, f"expected a JSON object; got {type(obj).__name__}")
        out.append((n, obj))
    return out


def field(path: Path | str, line: int | None, obj: dict[str, Any], key: str, kind: type | tuple[type, ...],
          default: Any = _MISSING) -> Any:
    """``obj[key]`` checked to be of ``kind`` (bool is not an int; None only if ``kind`` has
    ``type(None)``); ``default`` when the key is absent, if one is given."""
    if key not in obj:
        if default is not _MISSING:
            return default
        raise LogError(str(path), line, key, "missing")
    value = obj[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
    if ok and isinstance(value, float) and not math.isfinite(value):
        ok = False
    if not ok:
        names = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
        raise LogError(str(path), line, key, f"expected {names}; got {value!r}")
    return value

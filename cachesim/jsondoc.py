"""Naming the place of a problem in a data file: the importers of published cache files and
the prefill reader report errors as ``path: line N: record: what`` through these.

:class:`JsonDoc` is a decoded JSON file that finds the line of any value (by its path of keys
and indices) when an error needs it; :class:`Problems` collects consistency problems as
warnings, or raises the first one when strict. Imports nothing of cachesim but
:mod:`cachesim.errors`.
"""

from __future__ import annotations

import json
import re
from json.decoder import scanstring
from typing import Any

from cachesim.errors import CacheFileError

_WS = re.compile(r"[ \t\n\r]*")


def load_json(text: str, path: str) -> Any:
    """``json.loads`` whose every refusal is a :class:`CacheFileError` naming the file (and the
    line, for a syntax error): nesting past the parser's depth and integers of 4,300+ digits too."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CacheFileError(path, exc.lineno, f"invalid JSON: {exc.msg} (column {exc.colno})") from None
    except (RecursionError, ValueError) as exc:
        raise CacheFileError(path, None, f"JSON the reader refuses: {str(exc).split(';')[0]}") from None


class Problems:
    """Consistency problems of one file: raised as :class:`CacheFileError` when ``strict``,
    otherwise collected as warning texts (the same "path: line N: what" form)."""

    def __init__(self, path: str, strict: bool) -> None:
        self.path = path
        self.strict = strict
        self.warnings: list[str] = []

    def report(self, line: int | None, message: str, record: str | None = None) -> None:
        err = CacheFileError(self.path, line, message, record)
        if self.strict:
            raise err
        self.warnings.append(str(err))


def json_positions(text: str) -> dict[tuple[str | int, ...], int]:
    """Offset of every value of a valid JSON text, keyed by its path (keys and indices)."""
    dec = json.JSONDecoder()
    pos: dict[tuple[str | int, ...], int] = {}

    def skip(i: int) -> int:
        m = _WS.match(text, i)
        return m.end() if m else i

    def value(i: int, path: tuple[str | int, ...]) -> int:
        i = skip(i)
        pos[path] = i
        ch = text[i]
        if ch == "{":
            i = skip(i + 1)
            if text[i] == "}":
                return i + 1
            while True:
                key, i = scanstring(text, skip(i) + 1)
                i = skip(i) + 1
                i = skip(value(i, (*path, key)))
                if text[i] == ",":
                    i += 1
                    continue
                return i + 1
        if ch == "[":
            i = skip(i + 1)
            if text[i] == "]":
                return i + 1
            n = 0
            while True:
                i = skip(value(i, (*path, n)))
                n += 1
                if text[i] == ",":
                    i += 1
                    continue
                return i + 1
        _, end = dec.raw_decode(text, i)
        return end

    value(0, ())
    return pos


class JsonDoc:
    """A decoded JSON file with what is needed to name the line of any value in an error."""

    def __init__(self, path: str, text: str | None, data: Any) -> None:
        self.path = path
        self.text = text
        self.data = data
        self._pos: dict[tuple[str | int, ...], int] | None = None

    def line(self, where: tuple[str | int, ...]) -> int | None:
        if self.text is None:
            return None
        if self._pos is None:
            self._pos = json_positions(self.text)
        for k in range(len(where), -1, -1):
            off = self._pos.get(where[:k])
            if off is not None:
                return self.text.count("\n", 0, off) + 1
        return None

    @staticmethod
    def pointer(where: tuple[str | int, ...]) -> str:
        return "/" + "/".join(str(p).replace("~", "~0").replace("/", "~1") for p in where)

    def error(self, where: tuple[str | int, ...], message: str) -> CacheFileError:
        return CacheFileError(self.path, self.line(where), message, self.pointer(where))

    def report(self, problems: Problems, where: tuple[str | int, ...], message: str) -> None:
        problems.report(self.line(where), message, self.pointer(where))


def type_name(v: Any) -> str:
    if v is None:
        return "null"
    return {dict: "object", list: "array", str: "string", bool: "boolean", int: "integer",
            float: "number"}.get(type(v), type(v).__name__)

"""Helpers shared by the importers: error reporting, number checks, key conventions."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping
from json.decoder import scanstring
from pathlib import Path
from typing import Any

from cachesim.cachefiles.model import START_KEYS, FieldStats
from cachesim.errors import CacheFileError

_WS = re.compile(r"[ \t\n\r]*")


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


def parse_int(path: str, line: int | None, text: str, what: str, record: str | None = None) -> int:
    """A non-negative integer written in a text file."""
    t = text.strip()
    if not re.fullmatch(r"\d+", t):
        raise CacheFileError(path, line, f"{what} must be a non-negative integer; got {t!r}", record)
    return int(t)


def parse_number(path: str, line: int | None, text: str, what: str) -> float:
    t = text.strip()
    if not re.fullmatch(r"[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?", t):
        raise CacheFileError(path, line, f"{what} must be a number; got {t!r}")
    return float(t)


def parse_percent(path: str, line: int | None, text: str) -> tuple[float, float]:
    """The value of a printed percentage such as ``( 36.4%)`` and the rounding tolerance its
    number of decimals allows."""
    t = text.strip()
    if t.endswith("%"):
        t = t[:-1].strip()
    value = parse_number(path, line, t, "percentage")
    decimals = len(t.split(".", 1)[1]) if "." in t else 0
    return value, 0.5 * 10.0 ** (-decimals) + 1e-9


def percent_matches(value: float, tolerance: float, count: int, total: int) -> bool:
    return total > 0 and abs(value - 100.0 * count / total) <= tolerance


def start_key_of(keys: Iterable[str]) -> str | None:
    return next((k for k in keys if k in START_KEYS), None)


def infer_aliases(from_keys: Iterable[str], plan_types: Iterable[str], start_key: str | None) -> dict[str, str]:
    """Plan type -> from-key, for files that strip suffixes from from-keys only.

    A plan type that is not itself a from-key is counted under the longest from-key ``k`` it
    extends as ``k + "_" + suffix``: TDW-GAME ``pick_from_left_border_A`` ->
    ``pick_from_left_border``, BEHAVIOR-1K quadrotor ``movetowards_instruction`` ->
    ``movetowards``. Plan types that extend no from-key keep their own name.
    """
    keys = sorted({k for k in from_keys if k != start_key}, key=lambda k: (-len(k), k))
    key_set = set(keys)
    out: dict[str, str] = {}
    for t in sorted(set(plan_types)):
        if t in key_set or t == start_key:
            continue
        for k in keys:
            if t.startswith(k + "_"):
                out[t] = k
                break
    return out


_COND_PART = re.compile(r"([A-Za-z]+)(\d+)")


def decode_condition(code: str, features: tuple[str, ...]) -> dict[str, int]:
    """Feature values of a BEHAVIOR-1K condition code such as ``s0_c1_g0``.

    Parts are matched to ``context_features`` by position (their letters abbreviate the feature
    names but not always by first letter: ``s`` is ``goal_object_on_same_surface``).
    Raises ValueError with the rule broken.
    """
    parts = code.split("_")
    if len(parts) != len(features):
        raise ValueError(
            f"condition code {code!r} has {len(parts)} parts but {len(features)} context features "
            f"{list(features)} are declared"
        )
    out: dict[str, int] = {}
    for part, name in zip(parts, features, strict=True):
        m = _COND_PART.fullmatch(part)
        if not m:
            raise ValueError(f"condition code {code!r}: part {part!r} is not letters then digits")
        out[name] = int(m.group(2))
    return out


def condition_ranges(conditions: Mapping[str, int], features: tuple[str, ...]) -> dict[str, FieldStats]:
    """Per-feature min/max (and count-weighted mean) over the conditions an entry occurs in."""
    decoded = [(decode_condition(code, features), n) for code, n in sorted(conditions.items())]
    total = sum(n for _, n in decoded)
    out: dict[str, FieldStats] = {}
    for name in features:
        vals = [(d[name], n) for d, n in decoded]
        if not vals:
            continue
        out[name] = FieldStats(
            min=float(min(v for v, _ in vals)),
            max=float(max(v for v, _ in vals)),
            mean=sum(v * n for v, n in vals) / total if total else None,
        )
    return out


def guess_benchmark(path: str, names: Iterable[str]) -> str | None:
    """TDW-COOK or TDW-GAME from the file name, else from tell-tale plan types."""
    stem = Path(path).name.lower()
    if "cook" in stem:
        return "tdw-cook"
    if "game" in stem:
        return "tdw-game"
    names = list(names)
    if any("puzzle" in n or "border" in n for n in names):
        return "tdw-game"
    if any("cutting_board" in n or "plate" in n for n in names):
        return "tdw-cook"
    return None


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

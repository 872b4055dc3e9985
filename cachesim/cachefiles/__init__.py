"""Importers for the cache files published with the AgenticCache paper.

:func:`load_cache_file` reads any of them into a :class:`TransitionTable`, detecting the format
from the content (not the file name):

============================  ===================  ========================================
format                        benchmark            files
============================  ===================  ========================================
``tdw-mat-text``              tdw-mat              ``action_2gram_grouped_by_start*.txt``
``combo-json``                tdw-cook, tdw-game   ``cook_cache_data.json``, ``game_...``
``coherent-json``             behavior-1k          ``cache_data_<robot>.json``
``combo-report``              tdw-cook, tdw-game   ``*_ngram_analysis.txt``, ``*_report.txt``
``coherent-report``           behavior-1k          ``cache_report_<robot>.txt``
============================  ===================  ========================================

Imports nothing of cachesim but :mod:`cachesim.errors`, :mod:`cachesim.jsondoc` and
:mod:`cachesim.locality`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re

from cachesim.cachefiles.json_caches import read_coherent, read_combo
from cachesim.cachefiles.model import (
    START_KEYS,
    FieldStats,
    FromBlock,
    SelectionStat,
    ShareOfTop,
    Successor,
    TransitionTable,
)
from cachesim.cachefiles.reports import looks_like_report, parse_report
from cachesim.cachefiles.tdw_text import parse_tdw_text
from cachesim.errors import CacheFileError
from cachesim.jsondoc import JsonDoc, load_json, type_name

__all__ = [
    "FORMATS",
    "START_KEYS",
    "FieldStats",
    "FromBlock",
    "SelectionStat",
    "ShareOfTop",
    "Successor",
    "TransitionTable",
    "load_cache_file",
    "parse_cache_bytes",
    "parse_cache_text",
    "parse_report",
    "parse_tdw_text",
]

FORMATS: tuple[str, ...] = ("tdw-mat-text", "combo-json", "coherent-json", "combo-report", "coherent-report")

_EXPECTED = (
    "expected a TDW-MAT 2-gram text report ('FROM: <plan>' blocks), a COOK/GAME cache JSON "
    "('selection_rates', 'bigrams': {'success', 'real_failure'}), a BEHAVIOR-1K cache JSON "
    "('agent_type', 'bigrams', 'conditioned_bigrams') or one of their readable reports"
)
_TDW_BLOCK = re.compile(r"^\s*(?:FROM|Starting Action)\s*:", re.IGNORECASE | re.MULTILINE)


def load_cache_file(path: str | os.PathLike[str], *, strict: bool = True) -> TransitionTable:
    """Read a published cache file of any supported format.

    Raises :class:`~cachesim.errors.CacheFileError` naming the file and line for an unreadable,
    unrecognised or malformed file. ``strict=False`` turns consistency problems (counts that do
    not add up to declared totals, percentages that do not match counts) into
    :attr:`TransitionTable.warnings`.
    """
    p = os.fspath(path)
    try:
        with open(p, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise CacheFileError(p, None, "no such file") from None
    except IsADirectoryError:
        raise CacheFileError(p, None, "is a directory, not a cache file") from None
    except OSError as exc:
        raise CacheFileError(p, None, f"cannot read: {exc.strerror}") from None
    return parse_cache_bytes(data, p, strict=strict)


def parse_cache_bytes(data: bytes, path: str = "<bytes>", *, strict: bool = True) -> TransitionTable:
    """Like :func:`load_cache_file` for content already in memory."""
    if b"\x00" in data:
        off = data.index(b"\x00")
        raise CacheFileError(path, data.count(b"\n", 0, off) + 1,
                             f"binary content (NUL byte at offset {off}); {_EXPECTED}")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CacheFileError(
            path, data.count(b"\n", 0, exc.start) + 1,
            f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); {_EXPECTED}",
        ) from None
    table = parse_cache_text(text, path, strict=strict)
    return dataclasses.replace(table, sha256=hashlib.sha256(data).hexdigest())


def parse_cache_text(text: str, path: str = "<text>", *, strict: bool = True) -> TransitionTable:
    """Detect the format of a decoded cache file and parse it."""
    text = text.removeprefix("\ufeff")
    stripped = text.lstrip()
    if not stripped:
        raise CacheFileError(path, None, f"empty file; {_EXPECTED}")
    if stripped[0] in "{[":
        return _parse_json(text, path, strict)
    if _TDW_BLOCK.search(text):
        return parse_tdw_text(text, path, strict=strict)
    if looks_like_report(text):
        return parse_report(text, path, strict=strict)
    first_no, first = next((i, ln.strip()) for i, ln in enumerate(text.splitlines(), 1) if ln.strip())
    raise CacheFileError(path, first_no, f"not a recognised cache file (starts {first[:40]!r}); {_EXPECTED}")


def _parse_json(text: str, path: str, strict: bool) -> TransitionTable:
    data = load_json(text, path)
    doc = JsonDoc(path, text, data)
    if not isinstance(data, dict):
        raise doc.error((), f"JSON top level is {type_name(data)}; {_EXPECTED}")
    bigrams = data.get("bigrams")
    if isinstance(bigrams, dict) and ("success" in bigrams or "real_failure" in bigrams):
        return read_combo(doc, strict=strict)
    if "bigrams" in data or "agent_type" in data or "conditioned_bigrams" in data:
        return read_coherent(doc, strict=strict)
    keys = ", ".join(repr(k) for k in list(data)[:8]) or "no keys"
    raise doc.error((), f"JSON object with {keys} is not a known cache file; {_EXPECTED}")

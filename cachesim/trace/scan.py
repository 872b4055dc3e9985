"""Compiled inner loops of the trace reader: finding message records in a block of MCAP
records, and joining message payloads into one NDJSON buffer.

A trace is mostly message records, and a Python loop spends about a microsecond on each; these
loops visit them at memory speed and hand back offsets, so no Python object is built per
message. They only find and bound records: every other record is parsed, and every error is
worded, by :mod:`cachesim.trace.records`, from the offsets these loops return.
"""

from __future__ import annotations

import numpy as np
from numba import njit

OK = 0
STOPPED = 1
"""The scan stopped at a record that is not a message (``stop_at_other``)."""
CUT_HEADER = 2
"""Fewer than 9 bytes left for a record header."""
OVERRUN = 3
"""A record declares more bytes than its block holds."""
SHORT_MESSAGE = 4
"""A message record shorter than its fixed 22-byte header."""
UNDECLARED_CHANNEL = 5
"""A message on a channel id that no earlier channel record declared."""

_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_MESSAGE_HEADER = 22


@njit(cache=True, nogil=True)
def _u64_fits(buf: np.ndarray, at: int, room: int) -> tuple[bool, int]:
    """The little-endian u64 at ``at``, and whether it is at most ``room``."""
    v = 0
    for k in range(7, -1, -1):
        if v > (room >> 8):
            return False, 0
        v = (v << 8) | buf[at + k]
    return v <= room, v


@njit(cache=True, nogil=True)
def scan_records(buf, pos, end, stop_at_other, declared, channel, sequence, start, stop, others):
    """Walk the records in ``buf[pos:end]``.

    Each message record's channel id, sequence number and payload bounds go to the next free
    slots of ``channel``, ``sequence``, ``start`` and ``stop``; ``declared[id]`` says which
    channel ids a channel record has declared so far, and a channel record met here sets it.
    Any other record either ends the scan (``stop_at_other``) or has its offset put in
    ``others``. Returns ``(status, at, messages, other records)``: ``at`` is where the scan
    stopped (the offending or the stopping record, or ``end``).
    """
    n = 0
    m = 0
    while pos < end:
        rec = pos
        if end - pos < 9:
            return CUT_HEADER, rec, n, m
        op = buf[pos]
        body = pos + 9
        fits, length = _u64_fits(buf, pos + 1, end - body)
        if not fits:
            return OVERRUN, rec, n, m
        pos = body + length
        if op == _OP_MESSAGE:
            if length < _MESSAGE_HEADER:
                return SHORT_MESSAGE, rec, n, m
            cid = buf[body] | (np.int64(buf[body + 1]) << 8)
            if not declared[cid]:
                return UNDECLARED_CHANNEL, rec, n, m
            channel[n] = cid
            sequence[n] = (buf[body + 2] | (np.int64(buf[body + 3]) << 8) | (np.int64(buf[body + 4]) << 16)
                           | (np.int64(buf[body + 5]) << 24))
            start[n] = body + _MESSAGE_HEADER
            stop[n] = pos
            n += 1
        elif stop_at_other:
            return STOPPED, rec, n, m
        else:
            if op == _OP_CHANNEL and length >= 2:
                declared[buf[body] | (np.int64(buf[body + 1]) << 8)] = True
            others[m] = rec
            m += 1
    return OK, end, n, m


@njit(cache=True, nogil=True)
def join_lines(src, start, stop, order, out):
    """Copy the payloads ``src[start[i]:stop[i]]`` for ``i`` in ``order`` into ``out``, each
    followed by a newline; returns the number of bytes written."""
    w = 0
    for i in order:
        a = start[i]
        b = stop[i]
        out[w:w + b - a] = src[a:b]
        w += b - a
        out[w] = 10
        w += 1
    return w


_FNV_OFFSET = np.uint64(14695981039346656037)
_FNV_PRIME = np.uint64(1099511628211)
_MAX_DEPTH = 256
_MAX_KEYS = 4096
KEYS_OK, KEY_REPEATED, KEY_UNKNOWN, META_KEY_UNKNOWN, NOT_A_STRING, NULL = 0, 1, 2, 3, 4, 5
"""What :func:`check_keys` found on a line."""


def key_hash(name: str) -> int:
    """The hash :func:`check_keys` gives a key written as ``name`` (64-bit FNV-1a of its bytes)."""
    h = int(_FNV_OFFSET)
    for b in name.encode():
        h = ((h ^ b) * int(_FNV_PRIME)) & 0xFFFFFFFFFFFFFFFF
    return h


@njit(cache=True, nogil=True)
def _member(h, table, n):
    for t in range(n):
        if table[t] == h:
            return True
    return False


@njit(cache=True, nogil=True)
def check_keys(buf, line_kind, allowed, allowed_n, meta_key, meta_allowed, meta_n, strings, strings_n,
               not_null, not_null_n):
    """The first line of the NDJSON buffer ``buf`` (uint8) whose keys break the format, and how
    (``(line, KEY_*)``; ``(-1, KEYS_OK)`` when none does): one object holding a key twice
    (readers disagree on its value: Python's ``json`` takes the last, polars the first), a
    top-level key outside ``allowed[line_kind[line]]`` (its first ``allowed_n[...]`` hashes),
    or, in the object under the top-level key hashed ``meta_key``, a key outside
    ``meta_allowed[:meta_n]`` (polars would drop either silently), or a value that is neither a
    string nor null under a top-level key of ``strings[line_kind[line]]`` (polars would turn a
    number or a boolean into its text), or a null under one of ``not_null[...]`` (polars would
    take it for an absent field). Keys are compared by
    :func:`key_hash` of their bytes as written; objects nested deeper than 256 levels, or past
    the 4,096th key of a line, go unchecked (no trace comes near either)."""
    n = buf.shape[0]
    stack = np.empty(_MAX_DEPTH, np.int64)
    ko = np.empty(_MAX_KEYS, np.int64)
    kh = np.empty(_MAX_KEYS, np.uint64)
    depth = 0
    next_obj = 0
    meta_obj = -1
    last_top = np.uint64(0)
    k = 0
    line = 0
    i = 0
    while i <= n:
        if i == n or buf[i] == 10:
            for a in range(k):
                for b in range(a + 1, k):
                    if ko[a] == ko[b] and kh[a] == kh[b]:
                        return line, KEY_REPEATED
            if i == n:
                break
            k = 0
            depth = 0
            meta_obj = -1
            line += 1
            i += 1
            continue
        c = buf[i]
        if c == 34:
            h = _FNV_OFFSET
            i += 1
            while i < n and buf[i] != 34 and buf[i] != 10:
                if buf[i] == 92 and i + 1 < n:
                    h = (h ^ np.uint64(buf[i])) * _FNV_PRIME
                    i += 1
                h = (h ^ np.uint64(buf[i])) * _FNV_PRIME
                i += 1
            if i < n and buf[i] == 34:
                i += 1
            j = i
            while j < n and (buf[j] == 32 or buf[j] == 9 or buf[j] == 13):
                j += 1
            if j < n and buf[j] == 58 and 0 < depth <= _MAX_DEPTH:
                obj = stack[depth - 1]
                if depth == 1:
                    last_top = h
                    kind = line_kind[line] if line < line_kind.shape[0] else 0
                    if not _member(h, allowed[kind], allowed_n[kind]):
                        return line, KEY_UNKNOWN
                    v = j + 1
                    while v < n and (buf[v] == 32 or buf[v] == 9 or buf[v] == 13):
                        v += 1
                    if v < n and buf[v] == 110 and _member(h, not_null[kind], not_null_n[kind]):
                        return line, NULL
                    if v < n and buf[v] != 34 and buf[v] != 110 and _member(h, strings[kind], strings_n[kind]):
                        return line, NOT_A_STRING
                elif depth == 2 and obj == meta_obj and not _member(h, meta_allowed, meta_n):
                    return line, META_KEY_UNKNOWN
                if k < _MAX_KEYS:
                    ko[k] = obj
                    kh[k] = h
                    k += 1
            continue
        if c == 123:
            if depth < _MAX_DEPTH:
                stack[depth] = next_obj
            if depth == 1 and last_top == meta_key:
                meta_obj = next_obj
            depth += 1
            next_obj += 1
        elif c == 125 and depth > 0:
            depth -= 1
        i += 1
    return -1, KEYS_OK

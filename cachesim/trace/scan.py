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

"""A strict, fast walker over the MCAP records cachesim needs, with byte-exact error positions.

The ``mcap`` package writes our files; reading goes through this module instead, for two
reasons: it gathers every channel's message payloads in one pass without building a Python
object per message (the reader then decodes them in one batch per channel), and every way a
file can be cut or damaged becomes a :class:`~cachesim.errors.TraceError` that names the byte
offset and the record, never a traceback from deep inside a library.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import stat
import struct
import threading
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np
import zstandard

from cachesim.errors import REQUIRE_CRC_ENV, TraceError, UncheckedTraceWarning
from cachesim.trace.schema import MAX_TRACE_BYTES

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_STATISTICS = 0x0B
OP_DATA_END = 0x0F

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HI")
_CHUNK = struct.Struct("<QQQI")
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4
_MAX_CHUNK = 1 << 31


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass(frozen=True)
class SchemaInfo:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Contents:
    """What one pass over a file collected: schemas, channels, metadata and its messages.

    Messages are kept as offsets, not objects: message ``i`` arrived on channel
    ``message_channel[i]`` with sequence number ``message_sequence[i]``, and its payload is
    ``data[message_start[i]:message_stop[i]]``. ``data`` holds the decompressed chunks (and,
    when a file has messages outside chunks, the file itself), one after another; messages are
    in the order of the file.
    """

    profile: str = ""
    schemas: dict[int, SchemaInfo] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    data_end: tuple[int, int] | None = None
    """Offset of the DataEnd record and the data-section CRC it declares (0: none)."""
    data: bytes = b""
    message_channel: np.ndarray = field(default_factory=lambda: np.empty(0, np.uint16))
    message_sequence: np.ndarray = field(default_factory=lambda: np.empty(0, np.uint32))
    message_start: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    message_stop: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))

    def topic_channels(self) -> dict[str, int]:
        return {c.topic: c.id for c in self.channels.values()}

    @property
    def message_count(self) -> int:
        return len(self.message_channel)

    def channel_messages(self, channel_id: int) -> list[tuple[int, bytes]]:
        """``(sequence number, payload)`` of each message on one channel, in file order."""
        data, start, stop, seq = self.data, self.message_start, self.message_stop, self.message_sequence
        return [(int(seq[i]), data[start[i]:stop[i]]) for i in np.flatnonzero(self.message_channel == channel_id)]


@dataclass
class Summary:
    """The summary section: what ``cachesim info`` shows without reading any message."""

    profile: str
    schemas: dict[int, SchemaInfo]
    channels: dict[int, ChannelInfo]
    message_count: int
    channel_message_counts: dict[int, int]
    message_start_time: int
    message_end_time: int
    chunk_count: int
    metadata: dict[str, dict[str, str]]


class _Cursor:
    __slots__ = ("buf", "pos", "end", "path", "base", "where")

    def __init__(self, buf: bytes | memoryview, path: str, base: int = 0, where: str = "") -> None:
        self.buf = buf
        self.pos = 0
        self.end = len(buf)
        self.path = path
        self.base = base
        self.where = where

    def fail(self, what: str, at: int | None = None) -> TraceError:
        offset = self.base + (self.pos if at is None else at)
        record = f"{self.where}byte {offset}" if self.where else f"byte {offset}"
        return TraceError(self.path, record, what)

    def need(self, n: int, what: str) -> None:
        if self.pos + n > self.end:
            raise self.fail(f"{what} needs {n} bytes, {self.end - self.pos} left in its record")

    def u16(self, what: str) -> int:
        self.need(2, what)
        (v,) = _U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return v

    def u32(self, what: str) -> int:
        self.need(4, what)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def u64(self, what: str) -> int:
        self.need(8, what)
        (v,) = _U64.unpack_from(self.buf, self.pos)
        self.pos += 8
        return v

    def raw(self, n: int, what: str) -> bytes:
        self.need(n, what)
        v = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return v

    def string(self, what: str) -> str:
        n = self.u32(what)
        data = self.raw(n, what)
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise self.fail(f"{what} is not valid UTF-8") from exc

    def str_map(self, what: str) -> dict[str, str]:
        n = self.u32(what)
        self.need(n, what)
        sub = _Cursor(self.buf[self.pos:self.pos + n], self.path, self.base + self.pos, self.where)
        self.pos += n
        out: dict[str, str] = {}
        while sub.pos < sub.end:
            k = sub.string(what + " key")
            out[k] = sub.string(what + " value")
        return out


def _parse_schema(c: _Cursor) -> SchemaInfo:
    sid = c.u16("schema id")
    name = c.string("schema name")
    enc = c.string("schema encoding")
    n = c.u32("schema data")
    return SchemaInfo(sid, name, enc, c.raw(n, "schema data"))


def _parse_channel(c: _Cursor) -> ChannelInfo:
    cid = c.u16("channel id")
    sid = c.u16("channel schema id")
    topic = c.string("channel topic")
    enc = c.string("channel message encoding")
    c.str_map("channel metadata")
    return ChannelInfo(cid, sid, topic, enc)


_DEFINITIONS = frozenset({OP_CHANNEL, OP_SCHEMA, OP_METADATA})
_TOP_LEVEL = frozenset({OP_CHUNK, OP_HEADER, OP_FOOTER, OP_DATA_END})
"""The other top-level records the walk reads; it steps over the rest (message indexes,
attachments)."""

_local = threading.local()


def _decompressor() -> zstandard.ZstdDecompressor:
    """This thread's zstd decompressor: making one costs about as much as reading a small file."""
    try:
        return _local.dctx
    except AttributeError:
        _local.dctx = zstandard.ZstdDecompressor()
        return _local.dctx


def _lz4_decompress(path: str, chunk_at: int, data: bytes) -> bytes:
    """An lz4 chunk (an LZ4 frame, as the MCAP spec and mcap's own writer make it). Our traces
    use zstd; lz4 (a dependency of mcap) is imported only when a file has such a chunk."""
    import lz4.frame

    try:
        return lz4.frame.decompress(data)
    except RuntimeError as exc:
        raise TraceError(path, f"chunk at byte {chunk_at}", f"lz4 data is corrupt ({exc})") from None


_PARSED: dict[bytes, ChannelInfo | SchemaInfo] = {}
"""Channel and schema records seen before, by their bytes: every file of a corpus repeats the
same few, and parsing one costs more than looking it up."""
_PARSED_MAX = 4096


class _Walk:
    """One file's pass: what it has found so far, and the messages' offsets block by block."""

    def __init__(self, path: str, ends: tuple[int, int] | None = None) -> None:
        self.path = path
        self.ends = ends
        """Where the data-end and footer records are, when the file's tail has been checked."""
        self.out = Contents()
        self.dctx = _decompressor()
        self.declared = np.zeros(1 << 16, dtype=np.bool_)
        self.blocks: list[bytes] = []
        self.size = 0
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.file_base: int | None = None

    def declare(self, ch: ChannelInfo, c: _Cursor, start: int) -> None:
        if ch.schema_id and ch.schema_id not in self.out.schemas:
            raise c.fail(f"channel {ch.topic!r} refers to schema id {ch.schema_id}, which is not declared", start)
        self.out.channels[ch.id] = ch
        self.declared[ch.id] = True

    def scan(self, c: _Cursor, arr: np.ndarray, pos: int, base: int, stop_at_other: bool) -> tuple[int, np.ndarray]:
        """Collect the messages from ``pos`` on (up to the first other record, or all of them
        with the other records' offsets returned); ``base`` is where ``c.buf`` sits in ``data``."""
        from cachesim.trace import scan

        room = c.end - pos
        cap = room // (9 + 22) + 1
        channel = np.empty(cap, np.uint16)
        sequence = np.empty(cap, np.uint32)
        start = np.empty(cap, np.int64)
        stop = np.empty(cap, np.int64)
        others = np.empty(0 if stop_at_other else room // 9 + 1, np.int64)
        status, at, n, m = scan.scan_records(arr, pos, c.end, stop_at_other, self.declared,
                                             channel, sequence, start, stop, others)
        if n:
            start, stop = start[:n], stop[:n]
            start += base
            stop += base
            self.parts.append((channel[:n], sequence[:n], start, stop))
        if status == scan.OK or status == scan.STOPPED:
            return at, others[:m]
        for rec in others[:m]:
            _definition_record(c, self, int(rec))
        buf = c.buf
        if status == scan.CUT_HEADER:
            raise c.fail("cut inside a record header", at)
        op, length = _REC.unpack_from(buf, at)
        if status == scan.OVERRUN:
            raise c.fail(f"record opcode 0x{op:02x} declares {length} bytes, {c.end - at - 9} left", at)
        if status == scan.SHORT_MESSAGE:
            raise c.fail(f"message record too short ({length} bytes)", at)
        cid = _U16.unpack_from(buf, at + 9)[0]
        raise c.fail(f"message on channel id {cid}, which no channel record declares", at)

    def add_block(self, data: bytes) -> int:
        """Append a buffer to ``data``; returns where it starts."""
        base = self.size
        self.blocks.append(data)
        self.size += len(data)
        return base

    def finish(self) -> Contents:
        out = self.out
        out.data = b"".join(self.blocks)
        if self.parts:
            cols = list(zip(*self.parts, strict=True))
            out.message_channel, out.message_sequence, out.message_start, out.message_stop = (
                c[0] if len(c) == 1 else np.concatenate(c) for c in cols)
        return out


def _record_cursor(c: _Cursor, start: int) -> tuple[int, _Cursor]:
    """The opcode of the (already bounds-checked) record at ``start`` and a cursor over its body."""
    op, length = _REC.unpack_from(c.buf, start)
    body = start + 9
    return op, _Cursor(c.buf[body:body + length], c.path, c.base + body, c.where)


def _definition_record(c: _Cursor, w: _Walk, start: int) -> None:
    """A schema, channel or metadata record, at the top level or in a chunk; other records
    inside a chunk mean nothing to cachesim and are stepped over."""
    op, length = _REC.unpack_from(c.buf, start)
    if op == OP_CHANNEL or op == OP_SCHEMA:
        key = c.buf[start:start + 9 + length]
        parsed = _PARSED.get(key)
        if parsed is None:
            _, sub = _record_cursor(c, start)
            parsed = _parse_channel(sub) if op == OP_CHANNEL else _parse_schema(sub)
            if len(_PARSED) >= _PARSED_MAX:
                _PARSED.clear()
            _PARSED[key] = parsed
        if isinstance(parsed, ChannelInfo):
            w.declare(parsed, c, start)
        else:
            w.out.schemas[parsed.id] = parsed
        return
    if op == OP_METADATA:
        _, sub = _record_cursor(c, start)
        name = sub.string("metadata name")
        w.out.metadata[name] = sub.str_map("metadata map")


def _walk(c: _Cursor, w: _Walk) -> bool:
    """Walk the file's top-level records up to the footer; returns whether it was reached."""
    buf = c.buf
    out = w.out
    unpack_rec = _REC.unpack_from
    pos, end = c.pos, c.end
    arr: np.ndarray | None = None
    while pos < end:
        start = pos
        if pos + 9 > end:
            c.pos = pos
            raise c.fail("cut inside a record header")
        op, length = unpack_rec(buf, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            c.pos = start
            raise c.fail(f"record opcode 0x{op:02x} declares {length} bytes, {end - body} left")
        if op == OP_MESSAGE:
            if arr is None:
                arr = np.frombuffer(buf, np.uint8)
            if w.file_base is None:
                w.file_base = w.add_block(bytes(buf))
            pos, _ = w.scan(c, arr, start, w.file_base, stop_at_other=True)
            continue
        c.pos = pos
        if op in _DEFINITIONS:
            _definition_record(c, w, start)
            continue
        if op not in _TOP_LEVEL:
            continue
        sub = _Cursor(buf[body:body + length], c.path, c.base + body, c.where)
        if op == OP_CHUNK:
            _walk_chunk(sub, w)
        elif op == OP_HEADER:
            out.profile = sub.string("header profile")
        elif op == OP_FOOTER:
            c.pos = body
            return True
        elif op == OP_DATA_END:
            out.data_end = (start, sub.u32("data section crc"))
            # What follows is the summary section: indexes and repeats of what we have read.
            if w.ends is None:
                return _expect_footer(c)
            if start != w.ends[0]:
                raise c.fail(f"data-end record before the end of the data section (at byte {w.ends[0]})", start)
            c.pos = w.ends[1] + 9
            return True
    return False


def _expect_footer(c: _Cursor) -> bool:
    """Skip the summary section up to the footer, checking that the file is complete."""
    buf = c.buf
    while c.pos < c.end:
        if c.pos + 9 > c.end:
            raise c.fail("cut inside a summary record header")
        op, length = _REC.unpack_from(buf, c.pos)
        if c.pos + 9 + length > c.end:
            raise c.fail(f"summary record opcode 0x{op:02x} declares {length} bytes, more than remain")
        if op == OP_FOOTER:
            c.pos += 9
            return True
        c.pos += 9 + length
    return False


def _walk_chunk(c: _Cursor, w: _Walk) -> None:
    chunk_at = c.base - 9
    c.need(_CHUNK.size, "chunk header")
    _, _, size, crc = _CHUNK.unpack_from(c.buf, 0)
    c.pos = _CHUNK.size
    compression = c.string("chunk compression")
    n = c.u64("chunk records length")
    c.need(n, "chunk records")
    data = c.buf[c.pos:c.pos + n]
    c.pos += n
    where = f"chunk at byte {chunk_at}: "
    if size > _MAX_CHUNK:
        raise TraceError(c.path, f"chunk at byte {chunk_at}", f"declares {size} uncompressed bytes, more than cachesim accepts ({_MAX_CHUNK})")
    if compression == "zstd":
        try:
            data = w.dctx.decompress(bytes(data), max_output_size=size)
        except (zstandard.ZstdError, MemoryError) as exc:
            raise TraceError(c.path, f"chunk at byte {chunk_at}", f"zstd data is corrupt ({exc})") from None
    elif compression == "lz4":
        data = _lz4_decompress(c.path, chunk_at, bytes(data))
    elif compression == "":
        data = bytes(data)
    else:
        raise TraceError(c.path, f"chunk at byte {chunk_at}", f"unsupported chunk compression {compression!r} (cachesim reads zstd, lz4 or none)")
    if len(data) != size:
        raise TraceError(c.path, f"chunk at byte {chunk_at}", f"decompressed to {len(data)} bytes, header says {size}")
    if crc and zlib.crc32(data) != crc:
        raise TraceError(c.path, f"chunk at byte {chunk_at}", "checksum mismatch: the chunk is corrupt")
    inner = _Cursor(data, c.path, 0, where)
    _, others = w.scan(inner, np.frombuffer(data, np.uint8), 0, w.add_block(data), stop_at_other=False)
    for rec in others:
        _definition_record(inner, w, int(rec))


def require_crc() -> bool:
    """Whether a trace without checksums is refused (:data:`~cachesim.errors.REQUIRE_CRC_ENV`):
    an MCAP file may legally leave its CRCs out (0), and then damage to it cannot be told from
    data, so by default such a file is read with a warning."""
    return os.environ.get(REQUIRE_CRC_ENV, "").strip().lower() in ("1", "true", "yes", "on")


def _unchecked(path: str, what: str) -> None:
    """A file whose ``what`` carries no CRC: refused under :func:`require_crc`, else warned about."""
    message = (f"{what} {'have' if ' and ' in what else 'has'} no checksum (CRC 0): damage to it cannot be detected "
               f"(rewrite the file with CRCs; {REQUIRE_CRC_ENV}=1 or `cachesim --require-crc` refuses such files)")
    if require_crc():
        raise TraceError(path, "file", message)
    warnings.warn(UncheckedTraceWarning(f"{path}: {message}"), stacklevel=3)


def _check_crcs(path: str, data: bytes | mmap.mmap) -> tuple[int, int] | None:
    """Verify the summary and data-section checksums of a complete file; returns where its
    data-end and footer records are, or None when the file does not end in a footer (it was
    cut short). A file without a data-section CRC is :func:`_unchecked`."""
    footer_at = len(data) - 8 - _FOOTER_LEN
    if footer_at < 8 or data[-8:] != MAGIC or data[footer_at] != OP_FOOTER:
        return None
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer_at + 9)
    if summary_start and not 8 <= summary_start <= footer_at:
        raise TraceError(path, "footer", f"summary offset {summary_start} is outside the file: the footer is corrupt")
    if summary_crc and zlib.crc32(memoryview(data)[summary_start or footer_at:footer_at + 25]) != summary_crc:
        raise TraceError(path, "summary", "checksum mismatch: the summary section or footer is corrupt")
    data_end_at = (summary_start or footer_at) - 13
    if data_end_at < 8 or data[data_end_at] != OP_DATA_END or data[data_end_at + 1:data_end_at + 9] != b"\x04" + bytes(7):
        raise TraceError(path, f"byte {max(data_end_at, 0)}", "no data-end record before the summary section: the file is corrupt")
    (data_crc,) = _U32.unpack_from(data, data_end_at + 9)
    if data_crc and zlib.crc32(memoryview(data)[:data_end_at]) != data_crc:
        raise TraceError(path, "data section", "checksum mismatch: the data section is corrupt")
    missing = [what for what, crc in (("the data section", data_crc), ("the summary section", summary_crc)) if not crc]
    if missing:
        _unchecked(path, " and ".join(missing))
    return data_end_at, footer_at


@contextlib.contextmanager
def _open_trace(path: str) -> Iterator[tuple[BinaryIO, int]]:
    """Open a trace for reading and yield it (positioned after its magic bytes) with its size.

    Refused before anything else is read: a path that is not a regular file (opening a FIFO
    named ``*.mcap`` would block until something writes to it, and a device never ends), a
    file that does not start with the MCAP magic (8 bytes read), and one larger than
    :data:`~cachesim.trace.schema.MAX_TRACE_BYTES` (which would be read whole into memory).
    An OS error is a :class:`~cachesim.errors.TraceError` naming the file."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise TraceError(path, "", "not a regular file (a FIFO, device or folder cannot be a trace)")
        with open(path, "rb") as f:
            _check_magic(path, f.read(len(MAGIC)))
            size = os.fstat(f.fileno()).st_size
            if size > MAX_TRACE_BYTES:
                raise TraceError(path, "file", f"{size:,} bytes, larger than a trace can be (at most {MAX_TRACE_BYTES:,} "
                                               "bytes, MAX_TRACE_BYTES: one episode, read whole into memory)")
            yield f, size
    except OSError as exc:
        raise TraceError(path, "", f"cannot read: {exc.strerror or exc}") from None


def _check_magic(path: str, head: bytes) -> None:
    """Refuse an empty file or one that does not start as MCAP, before reading the rest."""
    if len(head) == 0:
        raise TraceError(path, "header", "file is empty")
    if head != MAGIC:
        raise TraceError(path, "header", "not an MCAP file (bad magic bytes)")


def read_trace_bytes(path: str) -> bytes:
    """The bytes of a trace file, read only after :func:`_open_trace` has checked it."""
    with _open_trace(path) as (f, _):
        return MAGIC + f.read()


def read_contents(path: str, data: bytes | None = None) -> Contents:
    """Read every record of an MCAP file (or of its bytes ``data``, already read); raises
    TraceError on any damage."""
    if data is None:
        data = read_trace_bytes(path)
    _check_magic(path, data[:len(MAGIC)])
    ends = _check_crcs(path, data)
    complete = ends is not None
    w = _Walk(path, ends)
    c = _Cursor(data, path)
    c.pos = 8
    try:
        found_footer = _walk(c, w)
    except TraceError as exc:
        if complete:
            raise
        raise TraceError(path, exc.record, f"file is truncated ({len(data)} bytes, no footer): {exc.message}") from None
    if not complete or not found_footer or c.pos + _FOOTER_LEN - 9 + 8 != len(data):
        raise TraceError(path, "footer", f"file is truncated ({len(data)} bytes): no footer record at the end")
    return w.finish()


def read_summary(path: str) -> Summary:
    """Read the header, footer, summary section and metadata records, and no message."""
    with _open_trace(path) as (f, size):
        if size < 8 + _FOOTER_LEN + 8:
            raise TraceError(path, "footer", "file is truncated: too short for a footer")
        f.seek(size - 8 - _FOOTER_LEN)
        tail = f.read(_FOOTER_LEN + 8)
        if tail[-8:] != MAGIC or tail[0] != OP_FOOTER:
            raise TraceError(path, "footer", "file is truncated or damaged: no footer at the end")
        summary_start, _, _ = struct.unpack_from("<QQI", tail, 9)
        if summary_start == 0 or summary_start > size - 8 - _FOOTER_LEN:
            raise TraceError(path, "footer", "no summary section (was the file written by cachesim?)")
        # The checksums of the summary and of the data section (which holds the metadata
        # records read below), as a full read checks them: a flipped bit must not change what
        # `info` and sweep planning report. Mapped, not read: crc32 streams the pages.
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
            _check_crcs(path, mapped)
        f.seek(summary_start)
        section = f.read(size - 8 - _FOOTER_LEN - summary_start)
        f.seek(8)
        header = _Cursor(f.read(min(size, 4096)), path, 8)
        profile = ""
        if header.end >= 9 and header.buf[0] == OP_HEADER:
            header.pos = 9
            profile = header.string("header profile")
        summary, metadata_at = _parse_summary(_Cursor(section, path, summary_start), path, profile)
        for offset, length in metadata_at:
            f.seek(offset)
            blob = f.read(length)
            mc = _Cursor(blob, path, offset)
            if mc.end < 9 or blob[0] != OP_METADATA:
                raise TraceError(path, f"byte {offset}", "metadata index points at no metadata record")
            mc.pos = 9
            name = mc.string("metadata name")
            summary.metadata[name] = mc.str_map("metadata map")
        return summary


def _parse_summary(c: _Cursor, path: str, profile: str) -> tuple[Summary, list[tuple[int, int]]]:
    """The summary's records, and the (offset, length) of every metadata record it indexes."""
    s = Summary(profile, {}, {}, 0, {}, 0, 0, 0, {})
    metadata_at: list[tuple[int, int]] = []
    stats_seen = False
    while c.pos < c.end:
        c.need(9, "summary record header")
        op, length = _REC.unpack_from(c.buf, c.pos)
        c.pos += 9
        c.need(length, f"summary record opcode 0x{op:02x}")
        sub = _Cursor(c.buf[c.pos:c.pos + length], path, c.base + c.pos)
        c.pos += length
        if op == OP_SCHEMA:
            sch = _parse_schema(sub)
            s.schemas[sch.id] = sch
        elif op == OP_CHANNEL:
            ch = _parse_channel(sub)
            s.channels[ch.id] = ch
        elif op == OP_STATISTICS:
            stats_seen = True
            s.message_count = sub.u64("statistics message count")
            sub.u16("schema count")
            sub.u32("channel count")
            sub.u32("attachment count")
            sub.u32("metadata count")
            s.chunk_count = sub.u32("chunk count")
            s.message_start_time = sub.u64("message start time")
            s.message_end_time = sub.u64("message end time")
            n = sub.u32("channel message counts")
            end = sub.pos + n
            while sub.pos < end:
                cid = sub.u16("channel id")
                s.channel_message_counts[cid] = sub.u64("channel message count")
        elif op == OP_METADATA_INDEX:
            offset = sub.u64("metadata offset")
            length = sub.u64("metadata length")
            sub.string("metadata name")
            metadata_at.append((offset, length))
        elif op == OP_FOOTER:
            break
    if not stats_seen:
        raise TraceError(path, "summary", "no statistics record in the summary section")
    return s, metadata_at

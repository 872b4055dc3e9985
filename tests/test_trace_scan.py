"""The record scan under the reader: hand-built records for each way a block can be damaged,
and property tests against the ``mcap`` library on files of any layout it writes."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from cachesim.errors import TraceError
from cachesim.trace import scan
from cachesim.trace.records import read_contents


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _message(cid: int, seq: int, payload: bytes) -> bytes:
    return _record(0x05, struct.pack("<HIQQ", cid, seq, 0, 0) + payload)


def _channel(cid: int) -> bytes:
    return _record(0x04, struct.pack("<HH", cid, 0) + b"\x00" * 12)


def _scan(block: bytes, declared=(), stop_at_other=False):
    buf = np.frombuffer(block, np.uint8)
    flags = np.zeros(1 << 16, np.bool_)
    flags[list(declared)] = True
    cap = len(block) // 31 + 1
    out = (np.empty(cap, np.uint16), np.empty(cap, np.uint32), np.empty(cap, np.int64), np.empty(cap, np.int64))
    others = np.empty(len(block) // 9 + 1, np.int64)
    status, at, n, m = scan.scan_records(buf, 0, len(block), stop_at_other, flags, *out, others)
    return status, at, [tuple(int(a[i]) for a in out) for i in range(n)], others[:m].tolist(), flags


def test_scan_finds_every_message_and_its_payload():
    block = _channel(7) + _message(7, 0, b"ab") + _message(7, 1, b"") + _channel(9) + _message(9, 70000, b"xyz")
    status, at, msgs, others, flags = _scan(block)
    assert (status, at) == (scan.OK, len(block))
    first = len(_channel(7))
    assert msgs[0] == (7, 0, first + 9 + 22, first + 9 + 22 + 2)
    assert [(c, s) for c, s, _, _ in msgs] == [(7, 0), (7, 1), (9, 70000)]
    assert [block[a:b] for _, _, a, b in msgs] == [b"ab", b"", b"xyz"]
    assert others == [0, block.index(_channel(9))]
    assert flags[7] and flags[9] and flags.sum() == 2


@pytest.mark.parametrize(("block", "status", "at"), [
    (_channel(1) + _message(1, 0, b"x")[:5], scan.CUT_HEADER, len(_channel(1))),
    (_channel(1) + _message(1, 0, b"xy")[:-1], scan.OVERRUN, len(_channel(1))),
    (_channel(1) + _record(0x05, b"\x01\x00" + b"\x00" * 19), scan.SHORT_MESSAGE, len(_channel(1))),
    (_message(1, 0, b"x") + _channel(1), scan.UNDECLARED_CHANNEL, 0),
    (struct.pack("<BQ", 0x05, 1 << 63) + b"\x00" * 30, scan.OVERRUN, 0),
    (struct.pack("<BQ", 0x05, (1 << 64) - 1) + b"\x00" * 30, scan.OVERRUN, 0),
])
def test_scan_stops_at_the_first_bad_record(block, status, at):
    got, where, _, _, _ = _scan(block)
    assert (got, where) == (status, at)


def test_scan_can_stop_at_the_first_other_record():
    block = _message(3, 0, b"a") + _message(3, 1, b"b") + _channel(4) + _message(4, 0, b"c")
    status, at, msgs, _, flags = _scan(block, declared=[3], stop_at_other=True)
    assert (status, at, len(msgs)) == (scan.STOPPED, 2 * len(_message(3, 0, b"a")), 2)
    assert not flags[4]


def test_join_lines_follows_the_order():
    src = np.frombuffer(b"aaXbbbYc", np.uint8)
    start, stop = np.array([0, 3, 7]), np.array([2, 6, 8])
    out = np.empty(9, np.uint8)
    assert scan.join_lines(src, start, stop, np.array([2, 0, 1]), out) == 9
    assert out.tobytes() == b"c\naa\nbbb\n"


# -- against the mcap library ------------------------------------------------------------

_messages = st.lists(st.tuples(st.integers(0, 3), st.binary(max_size=40)), max_size=60)


def _write(msgs, *, chunk_size: int, compression: CompressionType, chunked: bool, crcs: bool) -> bytes:
    f = io.BytesIO()
    w = Writer(f, chunk_size=chunk_size, compression=compression, use_chunking=chunked, enable_crcs=crcs)
    w.start(profile="", library="tests")
    sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
    ids = [w.register_channel(topic=f"/t{k}", message_encoding="json", schema_id=sid) for k in range(4)]
    seq = [0] * 4
    for k, payload in msgs:
        w.add_message(channel_id=ids[k], log_time=0, data=payload, publish_time=0, sequence=seq[k])
        seq[k] += 1
    w.finish()
    return f.getvalue()


_layouts = st.fixed_dictionaries({
    "chunk_size": st.sampled_from([64, 300, 1 << 20]),
    "compression": st.sampled_from([CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4]),
    "chunked": st.booleans(),
    "crcs": st.booleans(),
})


@pytest.mark.filterwarnings("ignore::cachesim.errors.UncheckedTraceWarning")
@settings(max_examples=60, deadline=None)
@given(_messages, _layouts)
def test_messages_match_the_mcap_library(msgs, layout):
    data = _write(msgs, **layout)
    want: dict[str, list[tuple[int, bytes]]] = {}
    topics: dict[int, str] = {}
    for rec in StreamReader(io.BytesIO(data)).records:
        if isinstance(rec, Channel):
            topics[rec.id] = rec.topic
        elif isinstance(rec, Message):
            want.setdefault(topics[rec.channel_id], []).append((rec.sequence, rec.data))
    c = read_contents("mem.mcap", data)
    got = {topic: c.channel_messages(cid) for topic, cid in c.topic_channels().items()}
    assert {t: m for t, m in got.items() if m} == want
    assert c.message_count == len(msgs)


@pytest.mark.filterwarnings("ignore::cachesim.errors.UncheckedTraceWarning")
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_messages.filter(bool), st.booleans(), st.data())
def test_damage_without_checksums_is_a_trace_error(msgs, chunked, data):
    """With no CRC to catch it, damage reaches the record scan: any cut or changed byte is
    read or refused with a TraceError, never another exception."""
    good = _write(msgs, chunk_size=200, compression=CompressionType.NONE, chunked=chunked, crcs=False)
    bad = bytearray(good)
    if data.draw(st.booleans()):
        bad = bad[:data.draw(st.integers(0, len(good) - 1))]
    else:
        for _ in range(data.draw(st.integers(1, 4))):
            bad[data.draw(st.integers(8, len(good) - 1))] = data.draw(st.integers(0, 255))
    try:
        read_contents("bad.mcap", bytes(bad))
    except TraceError as exc:
        assert exc.path == "bad.mcap" and exc.message

"""Read v1 MCAP traces into :class:`~cachesim.trace.episode.Episode` values.

Each channel's payloads are decoded in one batch (newline-joined JSON parsed by polars into
typed columns), not one ``json.loads`` per message; a batch that fails is re-read message by
message only to name the bad record.
"""

from __future__ import annotations

import json
import os
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from cachesim.argcheck import PATH, expect, expect_items, expect_path
from cachesim.errors import ConfigError, TraceError, UnsupportedVersionError
from cachesim.trace import manifest, rules
from cachesim.trace import schema as S
from cachesim.trace.episode import (
    META_PREFIX,
    Episode,
    EpisodeInfo,
    split_continuation,
)
from cachesim.trace.records import Contents, read_contents
from cachesim.trace.scan import key_hash as scan_key

TRACE_SUFFIX = ".mcap"

_PARSE_THREADS = 2


def decode_episode_record(path: str, metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The episode record as a dict, after the version check and every rule of the record
    (:func:`cachesim.trace.rules.record_problems`); raises TraceError."""
    where = f"metadata {S.EPISODE_METADATA!r}"
    rec = metadata.get(S.EPISODE_METADATA)
    if rec is None:
        raise TraceError(path, where, "missing: this is not a cachesim episode trace")
    version = rec.get("format_version", "")
    check_version(path, version)
    try:
        record = rules.loads_unique(rec["episode"])
    except (KeyError, ValueError) as exc:
        raise TraceError(path, where, f"episode record is not valid JSON ({exc})") from None
    problems = rules.record_problems(record, version)
    if problems:
        raise TraceError(path, where, problems[0])
    return record


def check_version(path: str, version: str) -> None:
    """Refuse a trace whose format major version this cachesim does not read."""
    try:
        major, _ = S.parse_version(version)
    except ValueError:
        raise UnsupportedVersionError(path, "episode record", f"format_version {version!r} is not of the form MAJOR.MINOR") from None
    if major != S.FORMAT_MAJOR:
        raise UnsupportedVersionError(
            path, "episode record",
            f"trace format version {version} is not supported: this cachesim reads {S.FORMAT_MAJOR}.x "
            f"(written by a {'newer' if major > S.FORMAT_MAJOR else 'older'} cachesim?)",
        )


def episode_info(path: str, record: dict[str, Any]) -> EpisodeInfo:
    """The typed episode record of a record :func:`decode_episode_record` has checked."""
    try:
        return EpisodeInfo.from_json(record)
    except (KeyError, TypeError, ValueError) as exc:
        raise TraceError(path, f"metadata {S.EPISODE_METADATA!r}", f"episode record is malformed ({exc!r})") from None


def _decision_schema(info: EpisodeInfo) -> dict[str, pl.DataType]:
    meta = pl.Struct({f.name: (pl.Boolean if f.type == "bool" else pl.Int64) for f in info.metadata_fields})
    return {
        "agent": pl.String, "index": pl.Int64, "step": pl.Int64, "plan": pl.String,
        "plan_type": pl.String, "metadata": meta, "available": pl.List(pl.String),
        "end_step": pl.Int64, "outcome": pl.String, "subgoals_completed": pl.Int64, "productive": pl.Boolean,
    }


_LLM_SCHEMA: dict[str, pl.DataType] = {
    "agent": pl.String, "step": pl.Int64, "latency_s": pl.Float64, "input_tokens": pl.Int64,
    "output_tokens": pl.Int64, "model": pl.String, "plan": pl.String, "plan_type": pl.String,
    "decision": pl.Int64, "purpose": pl.String,
}
_EVENT_SCHEMA: dict[str, pl.DataType] = {
    "step": pl.Int64, "kind": pl.String, "agent": pl.String, "plan_type": pl.String, "detail": pl.String,
}
_TOPICS = {"decision": S.DECISION_TOPIC, "llm_call": S.LLM_CALL_TOPIC}
_ORDER = {
    "decision": ["agent", "agent_idx", "index", "step", "end_step", "plan", "plan_type", "plan_type_id",
                 "outcome", "subgoals_completed", "productive", "available"],
    "llm_call": ["agent", "agent_idx", "step", "latency_s", "input_tokens", "output_tokens", "model",
                 "plan", "plan_type", "plan_type_id", "decision", "purpose"],
    "event": ["step", "kind", "agent", "agent_idx", "plan_type", "detail"],
}
_DEFAULTS: dict[str, list[pl.Expr]] = {
    "decision": [pl.col("productive").fill_null(
        (pl.col("outcome") == "completed") | (pl.col("subgoals_completed") > 0))],
    "llm_call": [pl.col("purpose").fill_null("plan")],
    "event": [],
}
"""Format 1.1's optional fields, filled for messages (and 1.0 traces) that leave them out; the
decision default is :func:`cachesim.trace.episode.default_productive`."""
_SORT = {"decision": ["_file", "agent_idx", "step", "index"], "llm_call": ["_file", "agent_idx", "step"],
         "event": ["_file", "step"]}


@dataclass(frozen=True)
class _Source:
    path: str
    contents: Contents
    info: EpisodeInfo
    record: dict[str, Any]

    @cached_property
    def channel_ids(self) -> dict[str, int]:
        """Channel id by topic."""
        return self.contents.topic_channels()

    def topics(self, kind: str) -> list[str]:
        return [t for _, t in self.ranked_topics(kind)]

    def ranked_topics(self, kind: str) -> list[tuple[int, str]]:
        """The file's topics of one kind with the index of their agent in the record (0 for
        ``/events``), in agent order."""
        have = self.channel_ids
        if kind == "event":
            return [(0, S.EVENT_TOPIC)] if S.EVENT_TOPIC in have else []
        return [(r, t) for r, a in enumerate(self.info.agent_ids) if (t := _TOPICS[kind].format(agent=a)) in have]

    def check_channels(self) -> None:
        """Every channel is a v1 topic of a known agent with the right encoding and schema
        (:func:`cachesim.trace.rules.channel_problem`): a message is never left unread."""
        for ch in sorted(self.contents.channels.values(), key=lambda ch: ch.id):
            problem = rules.channel_problem(self.info.agent_ids, ch, self.contents.schemas.get(ch.schema_id))
            if problem is not None:
                raise TraceError(self.path, f"channel {ch.topic}", problem)

    def messages(self, kind: str) -> list[tuple[str, int, bytes]]:
        """``(topic, sequence number, payload)`` of the messages of one kind, in decode order."""
        ids = self.channel_ids
        return [(topic, seq, blob) for topic in self.topics(kind)
                for seq, blob in self.contents.channel_messages(ids[topic])]


_KINDS: tuple[str, ...] = rules.KINDS


def _union_schema(info: EpisodeInfo) -> dict[str, pl.DataType]:
    """One schema for every message kind: the three share ``agent``, ``step``, ``plan`` and
    ``plan_type``, and their other fields do not collide, so one parse decodes them all."""
    return {**_decision_schema(info), **_LLM_SCHEMA, **_EVENT_SCHEMA}


def _ranks(info: EpisodeInfo) -> int:
    return max(len(info.agent_ids), 1)


def _ndjson(group: list[_Source]) -> tuple[bytes, np.ndarray]:
    """The messages the group reads as one NDJSON buffer, ordered by kind, then file, then
    agent; and each line's sort key ``(kind * files + file) * ranks + agent``."""
    from cachesim.trace import scan

    files = len(group)
    ranks = _ranks(group[0].info)
    keys, starts, stops = [], [], []
    base = 0
    for f, src in enumerate(group):
        c = src.contents
        if c.message_count:
            ids = src.channel_ids
            rank = np.full(max(c.channels) + 1, -1, dtype=np.int64)
            for k, kind in enumerate(_KINDS):
                for r, topic in src.ranked_topics(kind):
                    rank[ids[topic]] = (k * files + f) * ranks + r
            keys.append(rank[c.message_channel])
            starts.append(c.message_start + base)
            stops.append(c.message_stop + base)
        base += len(c.data)
    if not keys:
        return b"", np.zeros(0, dtype=np.int64)
    key, start, stop = np.concatenate(keys), np.concatenate(starts), np.concatenate(stops)
    read = np.flatnonzero(key >= 0)
    order = read[np.argsort(key[read], kind="stable")]
    out = np.empty(int((stop[read] - start[read]).sum()) + len(read), dtype=np.uint8)
    joined = np.frombuffer(b"".join(s.contents.data for s in group), dtype=np.uint8)
    scan.join_lines(joined, start, stop, order, out)
    return out.tobytes(), key[order]


def _ids(column: pl.Series, names: tuple[str, ...], alias: str) -> pl.Series:
    """Each value's position in ``names`` (null stays null); raises InvalidOperationError
    on a value that is not in ``names``."""
    return column.cast(pl.Enum(names)).to_physical().cast(pl.Int16).alias(alias)


@dataclass(frozen=True)
class _KeyTables:
    """The keys each message kind may hold, as :func:`cachesim.trace.scan.key_hash` values."""

    allowed: np.ndarray
    allowed_n: np.ndarray
    meta_key: int
    meta: np.ndarray
    strings: np.ndarray
    strings_n: np.ndarray
    not_null: np.ndarray
    not_null_n: np.ndarray


def _hash_table(names: dict[str, tuple[str, ...]]) -> tuple[np.ndarray, np.ndarray]:
    """Per message kind (rows in :data:`_KINDS` order), the key hashes of ``names[kind]``."""
    hashes = [[scan_key(n) for n in names[kind]] for kind in _KINDS]
    table = np.zeros((len(_KINDS), max(1, *(len(h) for h in hashes))), dtype=np.uint64)
    for k, h in enumerate(hashes):
        table[k, :len(h)] = h
    return table, np.array([len(h) for h in hashes], dtype=np.int64)


_ALLOWED = _hash_table(rules.ALLOWED_KEYS)
_STRINGS = _hash_table(rules.STRING_KEYS)
_NOT_NULL = _hash_table(rules.NOT_NULL_KEYS)


def _key_tables(info: EpisodeInfo) -> _KeyTables:
    meta = np.array([scan_key(f.name) for f in info.metadata_fields], dtype=np.uint64)
    return _KeyTables(*_ALLOWED, scan_key("metadata"), meta, *_STRINGS, *_NOT_NULL)


def _parse(text: bytes, rows: int, schema: dict[str, pl.DataType], line_kind: np.ndarray | None = None,
           tables: _KeyTables | None = None) -> tuple[pl.DataFrame | None, int]:
    """The NDJSON lines as a frame of ``schema`` (None when they do not all parse), and the
    first line whose keys break the format (-1: none): a key repeated in one object, a field no
    schema defines or an undeclared metadata field, which polars would read past
    (:func:`cachesim.trace.scan.check_keys`; ``line_kind`` gives each line's kind)."""
    from cachesim.trace import scan

    bad = -1
    if rows and tables is not None and line_kind is not None:
        meta = tables.meta if tables.meta.size else np.zeros(1, dtype=np.uint64)
        bad, _ = scan.check_keys(np.frombuffer(text, dtype=np.uint8), line_kind, tables.allowed, tables.allowed_n,
                                 np.uint64(tables.meta_key), meta, len(tables.meta), tables.strings, tables.strings_n,
                                 tables.not_null, tables.not_null_n)
    try:
        df = pl.read_ndjson(text, schema=schema) if rows else pl.DataFrame(schema=schema)
    except Exception:  # noqa: BLE001 - polars raises several kinds; the caller names the record
        return None, int(bad)
    return (df if df.height == rows else None), int(bad)


def _decode_group(group: list[_Source], key: np.ndarray, df: pl.DataFrame | None,
                  repeated: int = -1) -> dict[str, list[pl.DataFrame]]:
    """Check the parsed messages of files that share agents, plan types and metadata fields,
    and split them back into one frame per file and kind."""
    info = group[0].info
    ranks = _ranks(info)
    per_file = np.bincount(key // ranks, minlength=len(_KINDS) * len(group)).reshape(len(_KINDS), len(group))
    counts = {kind: per_file[k].tolist() for k, kind in enumerate(_KINDS)}
    sizes = per_file.sum(axis=1).tolist()
    if repeated >= 0:
        k = int(np.searchsorted(np.cumsum(sizes), repeated, side="right"))
        row = repeated - sum(sizes[:k])
        f = int((key[repeated] // ranks) % len(group))
        within = row - sum(counts[_KINDS[k]][:f])
        blob = group[f].messages(_KINDS[k])[within][2]
        _raise_found(group, rules.Found(_KINDS[k], f, row, rules.key_problem(_KINDS[k], blob, info)), counts)
    if df is None:
        for kind in _KINDS:
            for src in group:
                _raise_first_bad(src, kind)
        raise TraceError(group[0].path, "messages", f"could not decode {len(key)} messages")
    sizes_at = np.cumsum([0, *sizes]).tolist()
    df = with_ids(df, info)
    files = (key // ranks) % len(group)
    frames = {kind: df.slice(sizes_at[k], sizes[k]).with_columns(
        pl.Series("_file", files[sizes_at[k]:sizes_at[k + 1]].astype(np.uint32)),
        pl.Series("_rank", (key[sizes_at[k]:sizes_at[k + 1]] % ranks).astype(np.int16)))
        for k, kind in enumerate(_KINDS)}
    found = rules.message_problems(info, frames, [src.record for src in group], first_only=True)
    if found:
        _raise_found(group, found[0], counts)
    out: dict[str, list[pl.DataFrame]] = {}
    for k, kind in enumerate(_KINDS):
        part = df.slice(sizes_at[k], sizes[k])
        names = _ORDER[kind] + ([META_PREFIX + f.name for f in info.metadata_fields] if kind == "decision" else [])
        if not _is_sorted(files[sizes_at[k]:sizes_at[k + 1]], part, _SORT[kind][1:]):
            part = (part.with_columns(pl.Series("_file", files[sizes_at[k]:sizes_at[k + 1]]))
                    .sort(_SORT[kind], maintain_order=True))
        if _DEFAULTS[kind]:
            part = part.with_columns(_DEFAULTS[kind])
        part = pl.DataFrame([part.get_column(c) for c in names])
        per_file_frames = []
        start = 0
        for n in counts[kind]:
            per_file_frames.append(part.slice(start, n))
            start += n
        out[kind] = per_file_frames
    return out


def with_ids(df: pl.DataFrame, info: EpisodeInfo) -> pl.DataFrame:
    """The parsed messages with ``agent_idx`` and ``plan_type_id`` (positions in the record's
    agents and plan types; null when unknown, which the rules refuse) and one ``meta.<field>``
    column per declared metadata field."""
    try:
        typed = [_ids(df.get_column("agent"), info.agent_ids, "agent_idx"),
                 _ids(df.get_column("plan_type"), info.plan_types, "plan_type_id")]
    except pl.exceptions.InvalidOperationError:   # a name outside the record: find it, row by row
        typed = [df.get_column(c).replace_strict({v: i for i, v in enumerate(names)}, default=None,
                                                  return_dtype=pl.Int16).alias(alias)
                 for c, names, alias in (("agent", info.agent_ids, "agent_idx"),
                                         ("plan_type", info.plan_types, "plan_type_id"))]
    meta = df.get_column("metadata").struct.unnest()
    return pl.DataFrame([*df.get_columns(), *typed,
                         *[meta.get_column(f.name).alias(META_PREFIX + f.name) for f in info.metadata_fields]])


def message_frames(info: EpisodeInfo, messages: dict[str, list[tuple[int, bytes]]]) -> dict[str, pl.DataFrame]:
    """The frames :func:`cachesim.trace.rules.message_problems` checks, for one file's messages
    given as ``(agent index of the channel, JSON payload)`` per kind, in channel order; raises
    ValueError when the payloads do not parse into the reader's typed columns."""
    schema = _union_schema(info)
    out = {}
    for kind in _KINDS:
        items = messages.get(kind, [])
        df, _ = _parse(b"\n".join(blob for _, blob in items), len(items), schema)
        if df is None:
            raise ValueError(f"the {kind} messages do not decode into typed columns")
        out[kind] = with_ids(df, info).with_columns(pl.Series("_file", [0] * len(items), dtype=pl.UInt32),
                                                    pl.Series("_rank", [r for r, _ in items], dtype=pl.Int16))
    return out


def _raise_found(group: list[_Source], found: rules.Found, counts: dict[str, list[int]]) -> None:
    """Raise the broken rule as a TraceError naming the file and the message (``topic #seq``)."""
    src = group[found.file]
    if found.row is None:
        raise TraceError(src.path, f"metadata {S.EPISODE_METADATA!r}", found.message)
    within = found.row - sum(counts[found.kind][:found.file])
    topic, seq, _ = src.messages(found.kind)[within]
    raise TraceError(src.path, f"{topic} #{seq}", found.message)


def _is_sorted(files: np.ndarray, df: pl.DataFrame, keys: list[str]) -> bool:
    """Whether rows, which come grouped by file in file order, are already in order of
    ``keys`` within each file (writers emit them so, and skipping the sort saves most of the
    decode time)."""
    if df.height < 2:
        return True
    ties = np.diff(files) == 0
    for key in keys:
        d = np.diff(df.get_column(key).to_numpy().astype(np.int64, copy=False))
        if (ties & (d < 0)).any():
            return False
        ties &= d == 0
    return True


def _raise_first_bad(src: _Source, kind: str) -> None:
    messages = src.messages(kind)
    for topic, seq, blob in messages:
        try:
            msg = json.loads(blob)
        except ValueError as exc:
            raise TraceError(src.path, f"{topic} #{seq}", f"message is not valid JSON ({exc})") from None
        if not isinstance(msg, dict):
            raise TraceError(src.path, f"{topic} #{seq}", "message is not a JSON object")
    if messages:
        try:
            pl.read_ndjson(b"\n".join(blob for _, _, blob in messages), schema=_decision_schema(src.info) if kind == "decision"
                           else _LLM_SCHEMA if kind == "llm_call" else _EVENT_SCHEMA)
        except Exception:  # noqa: BLE001
            raise TraceError(src.path, kind, "messages do not match their schema (run `cachesim validate` for details)") from None


def _group_key(info: EpisodeInfo) -> tuple:
    return (info.agent_ids, info.plan_types, tuple((f.name, f.type) for f in info.metadata_fields))


class _Run:
    """Files that share agents, plan types and metadata fields, decoded together. With a
    pool, their JSON is parsed on a worker thread (polars releases the GIL) while the caller
    goes on reading and splitting other runs."""

    def __init__(self, group: list[_Source], pool: ThreadPoolExecutor | None = None) -> None:
        self.group = group
        text, self.key = _ndjson(group)
        line_kind = (self.key // _ranks(group[0].info)) // len(group)
        args = (text, len(self.key), _union_schema(group[0].info), line_kind, _key_tables(group[0].info))
        self.parsed: Future[tuple[pl.DataFrame | None, int]] | tuple[pl.DataFrame | None, int] = (
            pool.submit(_parse, *args) if pool is not None else _parse(*args))

    def episodes(self) -> list[Episode]:
        df, repeated = self.parsed.result() if isinstance(self.parsed, Future) else self.parsed
        frames = _decode_group(self.group, self.key, df, repeated)
        return [split_continuation(src.info, frames["decision"][j], frames["llm_call"][j], frames["event"][j], src.path)
                for j, src in enumerate(self.group)]


def _source(path: str, contents: Contents) -> _Source:
    record = decode_episode_record(path, contents.metadata)
    src = _Source(path, contents, episode_info(path, record), record)
    src.check_channels()
    return src


def episode_from_contents(path: str, contents: Contents) -> Episode:
    """Build the Episode from a file's records."""
    return _Run([_source(path, contents)]).episodes()[0]


def episodes_from_contents(files: Iterable[tuple[str, Contents]], *,
                           batch_messages: int = 200_000) -> Iterator[Episode]:
    """Stream the episodes of ``(path, contents)`` pairs, in order.

    Consecutive files that share agents, plan types and metadata fields (a corpus directory's
    files do) are decoded together, up to ``batch_messages`` messages at a time, which amortises
    the per-call cost of the decoder over small files. One batch is decoded while the next is
    taken from ``files`` (read from disk, for :func:`read_episodes`), and memory stays bounded by
    two batches.
    """
    with ThreadPoolExecutor(max_workers=_PARSE_THREADS) as pool:
        pending: deque[_Run] = deque()
        batch: list[_Source] = []
        size = 0
        for path, contents in files:
            src = _source(path, contents)
            if batch and (size >= batch_messages or _group_key(src.info) != _group_key(batch[0].info)):
                pending.append(_Run(batch, pool))
                batch, size = [], 0
                while len(pending) > 1:
                    yield from pending.popleft().episodes()
            batch.append(src)
            size += contents.message_count
        if batch:
            pending.append(_Run(batch, pool))
        while pending:
            yield from pending.popleft().episodes()


def read_episode(path: str | os.PathLike[str]) -> Episode:
    """Read one episode trace; raises :class:`~cachesim.errors.TraceError` on a bad file."""
    p = str(expect_path("path", path))
    return episode_from_contents(p, read_contents(p))


TRAIN_DIR = "train"
"""A corpus keeps its training episodes (for a warm start) in a ``train/`` folder beside its
evaluation episodes (``cachesim synth --train-episodes``, the bundled ``traces/``). The rule, in
this one place: a directory's ``train/`` subfolders are not part of its evaluation corpus
(:func:`trace_paths`); its training episodes are in :func:`train_dir`; and evaluation traces
never include a trace that is also given as training (:func:`without_training`)."""


def train_dir(folder: str | os.PathLike[str]) -> Path:
    """The folder holding the training episodes of the corpus in ``folder``: ``folder/train``."""
    return Path(folder) / TRAIN_DIR


def without_training(paths: Iterable[Path], training: Iterable[Path]) -> list[Path]:
    """``paths`` in their order, without any trace file that is also one of ``training`` (trace
    files, compared as resolved paths), so that a warm start's episodes are not evaluated."""
    train = {Path(t).resolve() for t in training}
    return [p for p in paths if Path(p).resolve() not in train]


def episodes_of(x: Episode | str | os.PathLike[str] | Iterable[Episode | str | os.PathLike[str]],
                what: str = "episodes") -> list[Episode]:
    """Episodes given as Episode values, or as trace files and directories to read (not both);
    anything else is a ConfigError naming ``what``."""
    if isinstance(x, Episode):
        return [x]
    if isinstance(x, list | tuple) and x and all(type(e) is Episode for e in x):
        return list(x)  # Episode values, the common case: nothing to expand
    if isinstance(x, str | os.PathLike):
        return list(read_episodes(x))
    items = expect_items(what, x, (Episode, *PATH), "Episode values or trace paths")
    values = [e for e in items if isinstance(e, Episode)]
    if values and len(values) != len(items):
        raise ConfigError("pass either Episode values or trace paths, not both")
    return values or (list(read_episodes(items)) if items else [])


def trace_paths(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]], *,
                include_train: bool = False, check_manifest: bool = True) -> list[Path]:
    """Expand files and directories into a list of trace files, keeping the order of the
    arguments. A directory is searched recursively for ``*.mcap``, sorted, skipping hidden files
    and, unless ``include_train``, its ``train/`` subfolders (the training split is not part of
    the corpus it sits in; name the ``train/`` folder itself to read it). A directory with a
    manifest (:mod:`cachesim.trace.manifest`) must hold exactly the files it lists (unless
    ``check_manifest`` is false: the writer of the manifest, listing what it wrote)."""
    paths = [paths] if isinstance(paths, str | os.PathLike) else expect_items("paths", paths, PATH, "trace paths")
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(q for q in p.rglob(f"*{TRACE_SUFFIX}") if not q.name.startswith("."))
            if check_manifest:
                manifest.check(p, found)
            out.extend(q for q in found if include_train or TRAIN_DIR not in q.relative_to(p).parts[:-1])
        elif p.exists():
            out.append(p)
        else:
            raise TraceError(str(p), "", "no such file or directory")
    return out


def some_traces(paths: list[Path], given: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """``paths`` when there is at least one trace; a command has nothing to report on none, so
    it is refused (naming what was ``given``) rather than answered with an empty result."""
    if not paths:
        raise ConfigError(f"no trace (*{TRACE_SUFFIX}) found in {', '.join(map(str, given))}")
    return paths


def read_episodes(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]], *,
                  batch_messages: int = 200_000, include_train: bool = False) -> Iterator[Episode]:
    """Stream the episodes of many files or directories, in order.

    Directories expand as in :func:`trace_paths`; decoding is batched as in
    :func:`episodes_from_contents`.
    """
    expect("batch_messages", batch_messages, int, "an integer")
    files = ((str(p), read_contents(str(p))) for p in trace_paths(paths, include_train=include_train))
    yield from episodes_from_contents(files, batch_messages=batch_messages)

"""Read v1 MCAP traces into :class:`~cachesim.trace.episode.Episode` values.

Each channel's payloads are decoded in one batch (newline-joined JSON parsed by polars into
typed columns), not one ``json.loads`` per message; a batch that fails is re-read message by
message only to name the bad record.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import polars as pl

from cachesim.errors import TraceError, UnsupportedVersionError
from cachesim.trace import schema as S
from cachesim.trace.episode import (
    META_PREFIX,
    OUTCOMES,
    Episode,
    EpisodeInfo,
)
from cachesim.trace.records import Contents, read_contents

TRACE_SUFFIX = ".mcap"


def decode_episode_record(path: str, metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The episode record as a dict, after the version check; raises TraceError."""
    rec = metadata.get(S.EPISODE_METADATA)
    if rec is None:
        raise TraceError(path, f"metadata {S.EPISODE_METADATA!r}", "missing: this is not a cachesim episode trace")
    version = rec.get("format_version", "")
    check_version(path, version)
    try:
        record = json.loads(rec["episode"])
    except (KeyError, ValueError) as exc:
        raise TraceError(path, f"metadata {S.EPISODE_METADATA!r}", f"episode record is not valid JSON ({exc})") from None
    if not isinstance(record, dict):
        raise TraceError(path, f"metadata {S.EPISODE_METADATA!r}", "episode record must be a JSON object")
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
    try:
        return EpisodeInfo.from_json(record)
    except (KeyError, TypeError, ValueError) as exc:
        raise TraceError(path, f"metadata {S.EPISODE_METADATA!r}", f"episode record is malformed ({exc!r})") from None


def _decision_schema(info: EpisodeInfo) -> dict[str, pl.DataType]:
    meta = pl.Struct({f.name: (pl.Boolean if f.type == "bool" else pl.Int64) for f in info.metadata_fields})
    return {
        "agent": pl.String, "index": pl.Int64, "step": pl.Int64, "plan": pl.String,
        "plan_type": pl.String, "metadata": meta, "available": pl.List(pl.String),
        "end_step": pl.Int64, "outcome": pl.String, "subgoals_completed": pl.Int64,
    }


_LLM_SCHEMA: dict[str, pl.DataType] = {
    "agent": pl.String, "step": pl.Int64, "latency_s": pl.Float64, "input_tokens": pl.Int64,
    "output_tokens": pl.Int64, "model": pl.String, "plan": pl.String, "plan_type": pl.String,
    "decision": pl.Int64,
}
_EVENT_SCHEMA: dict[str, pl.DataType] = {
    "step": pl.Int64, "kind": pl.String, "agent": pl.String, "plan_type": pl.String, "detail": pl.String,
}
_REQUIRED = {
    "decision": ("agent", "index", "step", "plan", "plan_type", "end_step", "outcome", "subgoals_completed"),
    "llm_call": ("agent", "step", "latency_s", "input_tokens", "output_tokens", "model", "plan"),
    "event": ("step", "kind"),
}


def _decode_batch(path: str, contents: Contents, topics: list[str], schema: dict[str, pl.DataType],
                  kind: str) -> pl.DataFrame:
    ids = contents.topic_channels()
    blobs: list[bytes] = []
    where: list[tuple[str, int]] = []
    for topic in topics:
        cid = ids[topic]
        blobs.extend(contents.payloads[cid])
        where.extend((topic, seq) for seq in contents.sequences[cid])
    if not blobs:
        return pl.DataFrame(schema=schema)
    try:
        df = pl.read_ndjson(io.BytesIO(b"\n".join(blobs)), schema=schema)
    except Exception:  # noqa: BLE001 - polars raises several kinds; we name the record below
        _raise_first_bad(path, blobs, where)
        raise
    if df.height != len(blobs):
        _raise_first_bad(path, blobs, where)
        raise TraceError(path, kind, f"decoded {df.height} rows from {len(blobs)} messages")
    for col in _REQUIRED[kind]:
        nulls = df[col].is_null()
        if nulls.any():
            i = int(nulls.arg_max())
            topic, seq = where[i]
            raise TraceError(path, f"{topic} #{seq}", f"required field {col!r} is missing or null")
    return df


def _raise_first_bad(path: str, blobs: list[bytes], where: list[tuple[str, int]]) -> None:
    for blob, (topic, seq) in zip(blobs, where, strict=True):
        try:
            msg = json.loads(blob)
        except ValueError as exc:
            raise TraceError(path, f"{topic} #{seq}", f"message is not valid JSON ({exc})") from None
        if not isinstance(msg, dict):
            raise TraceError(path, f"{topic} #{seq}", "message is not a JSON object")
    raise TraceError(path, "messages", "messages do not match their schema (run `cachesim validate` for details)")


def _encode_ids(path: str, df: pl.DataFrame, info: EpisodeInfo, topics_col: str = "plan_type",
                allow_null_type: bool = False) -> pl.DataFrame:
    agents = {a: i for i, a in enumerate(info.agent_ids)}
    types = {t: i for i, t in enumerate(info.plan_types)}
    df = df.with_columns(
        pl.col("agent").replace_strict(agents, default=None, return_dtype=pl.Int16).alias("agent_idx"),
        pl.col(topics_col).replace_strict(types, default=None, return_dtype=pl.Int16).alias("plan_type_id"),
    )
    bad_agent = df["agent_idx"].is_null() & df["agent"].is_not_null()
    if bad_agent.any():
        raise TraceError(path, "messages", f"agent {df['agent'][int(bad_agent.arg_max())]!r} is not in the episode's agents")
    bad_type = df["plan_type_id"].is_null() & df[topics_col].is_not_null()
    if not allow_null_type:
        bad_type = bad_type | df[topics_col].is_null()
    if bad_type.any():
        raise TraceError(path, "messages", f"plan type {df[topics_col][int(bad_type.arg_max())]!r} is not in the episode's plan_types")
    return df


def episode_from_contents(path: str, contents: Contents) -> Episode:
    """Build the Episode from a file's records (shared by the reader and the validator)."""
    info = episode_info(path, decode_episode_record(path, contents.metadata))
    topics = contents.topic_channels()
    dec_topics = [S.DECISION_TOPIC.format(agent=a) for a in info.agent_ids if S.DECISION_TOPIC.format(agent=a) in topics]
    llm_topics = [S.LLM_CALL_TOPIC.format(agent=a) for a in info.agent_ids if S.LLM_CALL_TOPIC.format(agent=a) in topics]
    ev_topics = [S.EVENT_TOPIC] if S.EVENT_TOPIC in topics else []

    dec = _decode_batch(path, contents, dec_topics, _decision_schema(info), "decision")
    dec = _encode_ids(path, dec, info)
    bad_outcome = ~dec["outcome"].is_in(list(OUTCOMES))
    if bad_outcome.any():
        raise TraceError(path, "decisions", f"outcome {dec['outcome'][int(bad_outcome.arg_max())]!r} is not one of {OUTCOMES}")
    meta_cols = [pl.col("metadata").struct.field(f.name).alias(META_PREFIX + f.name) for f in info.metadata_fields]
    dec = dec.with_columns(meta_cols).drop("metadata").sort(["agent_idx", "step", "index"])
    dec = dec.select(
        "agent", "agent_idx", "index", "step", "end_step", "plan", "plan_type", "plan_type_id",
        "outcome", "subgoals_completed", "available", *[META_PREFIX + f.name for f in info.metadata_fields],
    )

    llm = _decode_batch(path, contents, llm_topics, _LLM_SCHEMA, "llm_call")
    llm = _encode_ids(path, llm, info, allow_null_type=True).sort(["agent_idx", "step"], maintain_order=True)
    llm = llm.select("agent", "agent_idx", "step", "latency_s", "input_tokens", "output_tokens", "model",
                     "plan", "plan_type", "plan_type_id", "decision")

    ev = _decode_batch(path, contents, ev_topics, _EVENT_SCHEMA, "event")
    ev = ev.with_columns(
        pl.col("agent").replace_strict({a: i for i, a in enumerate(info.agent_ids)}, default=None,
                                       return_dtype=pl.Int16).alias("agent_idx")
    ).sort("step", maintain_order=True).select("step", "kind", "agent", "agent_idx", "plan_type", "detail")
    return Episode(info=info, decisions=dec, llm_calls=llm, events=ev, path=path)


def read_episode(path: str | os.PathLike[str]) -> Episode:
    """Read one episode trace; raises :class:`~cachesim.errors.TraceError` on a bad file."""
    p = str(path)
    return episode_from_contents(p, read_contents(p))


def trace_paths(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Expand files and directories (searched recursively for ``*.mcap``) into a sorted list
    of trace files, keeping the order of the arguments."""
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob(f"*{TRACE_SUFFIX}") if not q.name.startswith(".")))
        elif p.exists():
            out.append(p)
        else:
            raise TraceError(str(p), "", "no such file or directory")
    return out


def read_episodes(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> Iterator[Episode]:
    """Stream the episodes of many files or directories, one at a time."""
    for p in trace_paths(paths):
        yield read_episode(p)

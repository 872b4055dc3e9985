"""The format's rules, once: what ``cachesim validate`` checks and every read enforces.

A file the reader decodes has passed every rule here, so ``replay``, ``locality`` and ``sweep``
never compute a number from a file ``validate`` rejects. Two parts:

* :func:`record_problems`: the episode record against its JSON Schema (with the bounds of
  :mod:`.schema`, which keep every sum the replay forms far from 64-bit overflow) and the
  record's own rules (agents and metadata fields unique, ``subgoals_done <= subgoals_total``,
  ``end_step`` within the budget, no field newer than the file's format version);
* :func:`message_problems`: the rules over the decoded messages, as polars expressions over
  one frame per message kind, so that the reader checks a whole batch of files at once.
  Numeric bounds come from the message schemas themselves (``minimum``, ``maximum``); then
  decisions: the channel's agent, indices 0, 1, ... per agent, steps not decreasing and plans
  not overlapping, ``end_step >= step`` and within the budget, known plan types, every declared
  metadata field present, the 1.1 progress flags; LLM calls: the channel's agent, steps not
  decreasing and within the budget, an existing decision, a known plan type and purpose;
  events: within the budget, known agent and plan type; and per file: the record's ``totals``
  equal the counts and token sums, sub-goals completed at most ``subgoals_total``,
  ``end_step`` not before any plan end or call, and ``wall_clock_us`` as
  :func:`~cachesim.trace.episode.sync_wall_clock_us` computes it.

The frames are in message order per channel (channels in the record's agent order) with the
columns of the reader's typed parse plus ``_file`` (the file's position in the batch),
``_rank`` (the agent index of the channel), ``agent_idx`` and ``plan_type_id`` (null when
unknown). Messages are JSON-shape-checked before (by polars' typed parse in the reader, by
the JSON Schemas in ``validate``).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import jsonschema
import numpy as np
import polars as pl

from cachesim.trace import schema as S
from cachesim.trace.episode import META_PREFIX, OUTCOMES, US_PER_S, EpisodeInfo

KINDS: tuple[str, ...] = ("decision", "llm_call", "event")
_SCHEMA_OF = {"decision": S.DECISION_SCHEMA, "llm_call": S.LLM_CALL_SCHEMA, "event": S.EVENT_SCHEMA}
FIELDS_BY_MINOR: dict[int, dict[str, tuple[str, ...]]] = {
    1: {"episode": ("end_step", "wall_clock_us"), "decision": ("productive",), "llm_call": ("purpose",), "event": ()},
    2: {"episode": ("loop_model",), "decision": (), "llm_call": (), "event": ()},
    3: {"episode": ("continuation",), "decision": (), "llm_call": (), "event": ()},
}
"""The optional fields each format minor version added, by record kind."""

ALLOWED_KEYS: dict[str, tuple[str, ...]] = {kind: tuple(sch["properties"]) for kind, sch in _SCHEMA_OF.items()}
"""The fields each message kind may hold, from its JSON Schema (no other is allowed)."""
STRING_KEYS: dict[str, tuple[str, ...]] = {
    kind: tuple(name for name, prop in sch["properties"].items()
                if (prop.get("type") in ("string", ["string", "null"])) or set(map(type, prop.get("enum", [0]))) == {str})
    for kind, sch in _SCHEMA_OF.items()}
"""The fields each message kind holds as a string (or null), from its JSON Schema."""
NOT_NULL_KEYS: dict[str, tuple[str, ...]] = {
    kind: tuple(name for name, prop in sch["properties"].items()
                if "null" not in ([prop["type"]] if isinstance(prop.get("type"), str) else prop.get("type", []))
                and None not in prop.get("enum", [0]))
    for kind, sch in _SCHEMA_OF.items()}
"""The fields each message kind may leave out but not give as null, from its JSON Schema."""
REQUIRED: dict[str, tuple[str, ...]] = {kind: tuple(sch["required"]) for kind, sch in _SCHEMA_OF.items()}
"""The fields each message kind must carry (non-null), from its JSON Schema."""
_SHARED = ("agents", "plan_types", "metadata_fields")
"""Record fields every episode of a corpus repeats: checked against their part of the schema
once per distinct value (they are most of the schema check's cost), the rest of the record
against the schema without them; the two together are exactly the whole schema (its other
keywords do not look into these fields)."""
_RECORD_VALIDATOR = jsonschema.Draft202012Validator(
    {**S.EPISODE_SCHEMA, "properties": {k: (True if k in _SHARED else v) for k, v in S.EPISODE_SCHEMA["properties"].items()}})
_PART_VALIDATORS = {k: jsonschema.Draft202012Validator(S.EPISODE_SCHEMA["properties"][k]) for k in _SHARED}


@functools.lru_cache(maxsize=1024)
def _part_errors(key: str, text: str) -> tuple[tuple[str, str], ...]:
    return tuple((f"{key}/{w}" if w else key, m) for w, m in _path_errors(_PART_VALIDATORS[key], json.loads(text)))


def _path_errors(validator: jsonschema.Draft202012Validator, obj: Any) -> list[tuple[str, str]]:
    return [("/".join(str(p) for p in err.absolute_path), err.message)
            for err in sorted(validator.iter_errors(obj), key=lambda e: list(e.absolute_path))]


def _record_schema_errors(record: dict[str, Any]) -> list[str]:
    found = _path_errors(_RECORD_VALIDATOR, record)
    for key in _SHARED:
        if key in record:
            found += _part_errors(key, json.dumps(record[key], sort_keys=True))
    return [f"{w}: {m}" if w else m for w, m in sorted(found, key=lambda e: e[0].split("/"))]
MESSAGE_VALIDATORS = {kind: jsonschema.Draft202012Validator(sch) for kind, sch in _SCHEMA_OF.items()}


def schema_errors(validator: jsonschema.Draft202012Validator, obj: Any) -> Iterator[str]:
    """A JSON Schema's complaints about ``obj``, as ``path: message``, in path order."""
    for where, message in _path_errors(validator, obj):
        yield f"{where}: {message}" if where else message


def non_finite(obj: Any, path: str = "") -> str | None:
    """The path of the first NaN or infinite number in a decoded JSON value, if any."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return path or "value"
    if isinstance(obj, dict):
        for k, v in obj.items():
            if (bad := non_finite(v, f"{path}/{k}" if path else k)) is not None:
                return bad
    if isinstance(obj, list):
        for i, v in enumerate(obj):
            if (bad := non_finite(v, f"{path}/{i}")) is not None:
                return bad
    return None


def newer_fields(kind: str, obj: dict[str, Any], minor: int, version: str) -> list[str]:
    """Problems for fields of ``obj`` that a later format minor version than ``minor`` added."""
    return [f"field {name!r} is format 1.{m}; the file says {version}"
            for m, fields in FIELDS_BY_MINOR.items() if minor < m for name in fields[kind] if name in obj]


def record_problems(record: dict[str, Any], format_version: str) -> list[str]:
    """Everything wrong with a decoded episode record (empty when it is good): its shape
    (:func:`record_shape_problems`) and, when that is right, :func:`record_rule_problems`."""
    return record_shape_problems(record) or record_rule_problems(record, format_version)


def record_shape_problems(record: Any) -> list[str]:
    """The episode record against its JSON Schema (and no NaN or infinity)."""
    if not isinstance(record, dict):
        return ["episode record must be a JSON object"]
    if (bad := non_finite(record)) is not None:
        return [f"episode record: {bad}: must be a finite number"]
    errors = [f"episode record: {e}" for e in _record_schema_errors(record)]
    return errors or [f"episode record: {name}: {record[name]!r} is greater than the maximum of {top:g}"
                      for name, top in S.LIMITS["episode"].items() if record.get(name) is not None and record[name] > top]


def names_unique(record: dict[str, Any]) -> bool:
    """Whether the record's agent ids and metadata field names are each unique (the messages
    cannot be read, nor their rules checked, otherwise)."""
    agents = [a["id"] for a in record["agents"]]
    fields = [f["name"] for f in record["metadata_fields"]]
    return len(set(agents)) == len(agents) and len(set(fields)) == len(fields)


def record_rule_problems(record: dict[str, Any], format_version: str) -> list[str]:
    """The episode record's own rules, for a record of the right shape; ``format_version`` is
    the one the metadata record's key declares."""
    out = [] if names_unique(record) else ["agent ids or metadata field names are not unique: "
                                           f"{[a['id'] for a in record['agents']]}, "
                                           f"{[f['name'] for f in record['metadata_fields']]}"]
    if record["format_version"] != format_version:
        out.append(f"format_version {record['format_version']!r} differs from the record's key {format_version!r}")
    if record["subgoals_done"] > record["subgoals_total"]:
        out.append(f"subgoals_done {record['subgoals_done']} > subgoals_total {record['subgoals_total']}")
    version = record["format_version"]
    out += newer_fields("episode", record, S.parse_version(version)[1], version)
    end = record.get("end_step")
    if end is not None and end > record["step_budget"]:
        out.append(f"end_step {end} exceeds the step budget {record['step_budget']}")
    if record.get("wall_clock_us") is not None and end is None:
        out.append("wall_clock_us needs end_step")
    cont = record.get("continuation")
    if cont is not None:
        budget = record["step_budget"]
        if record["success"] or end != budget:
            out.append("a continuation belongs to an episode that failed at its step budget (success false, "
                       f"end_step {budget}); got success {record['success']}, end_step {end}")
        if not budget <= cont["end_step"] <= S.MAX_STEPS:
            out.append(f"continuation.end_step {cont['end_step']} is not between the step budget {budget} and "
                       f"{S.MAX_STEPS:g}")
        if not record["subgoals_done"] <= cont["subgoals_done"] <= record["subgoals_total"]:
            out.append(f"continuation.subgoals_done {cont['subgoals_done']} is not between subgoals_done "
                       f"{record['subgoals_done']} and subgoals_total {record['subgoals_total']}")
    return out


def step_limit(record: dict[str, Any]) -> tuple[int, str]:
    """The last step a message of the file may name, and its name: the step budget, or with a
    continuation (1.3) the continued run's end."""
    cont = record.get("continuation")
    if cont is not None:
        return cont["end_step"], f"the continuation's end_step {cont['end_step']}"
    return record["step_budget"], f"the step budget {record['step_budget']}"


_SCHEMA_NAME = {"decision": S.DECISION_SCHEMA_NAME, "llm_call": S.LLM_CALL_SCHEMA_NAME, "event": S.EVENT_SCHEMA_NAME}


def channel_problem(agent_ids: tuple[str, ...] | list[str], channel: Any, schema: Any) -> str | None:
    """What is wrong with a channel (a ``ChannelInfo`` and its ``SchemaInfo`` or None), if
    anything: an unknown topic, an agent not in the record, an encoding or schema other than
    the format's. A reader that skipped such a channel would drop its messages silently."""
    kind = S.topic_kind(channel.topic)
    if kind is None:
        return "unknown topic (v1 has /decisions/<agent>, /llm_calls/<agent>, /events)"
    if kind != "event":
        agent = channel.topic.split("/", 2)[2]
        if agent not in agent_ids:
            return f"agent {agent!r} is not in the episode's agents {list(agent_ids)}"
    if channel.message_encoding != "json":
        return f"message encoding must be 'json'; got {channel.message_encoding!r}"
    if schema is None or schema.name != _SCHEMA_NAME[kind] or schema.encoding != "jsonschema":
        got = f"{schema.name!r} ({schema.encoding})" if schema else "none"
        return f"schema must be {_SCHEMA_NAME[kind]!r} (jsonschema); got {got}"
    return None


@dataclass(frozen=True)
class Found:
    """One broken rule: the message kind (or ``episode`` for a per-file rule), the file's
    position in the batch, the row in that kind's frame (None for a per-file rule) and what
    is wrong."""

    kind: str
    file: int
    row: int | None
    message: str


def _bound_rules(kind: str) -> list[tuple[pl.Expr, str]]:
    """The numeric bounds of one message schema as frame rules (what its JSON Schema says)."""
    out: list[tuple[pl.Expr, str]] = []
    for name, prop in _SCHEMA_OF[kind]["properties"].items():
        types = prop.get("type")
        types = {types} if isinstance(types, str) else set(types or ())
        if "minLength" in prop:
            out.append((pl.col(name).str.len_chars() < prop["minLength"],
                        f"{name}: {{{name}!r}} should be non-empty" if prop["minLength"] == 1
                        else f"{name}: {{{name}!r}} is shorter than {prop['minLength']} characters"))
        if not types & {"integer", "number"}:
            continue
        c = pl.col(name)
        if "number" in types:
            out.append((c.is_not_null() & c.is_finite().not_(), f"{name}: must be a finite number"))
        if "minimum" in prop:
            out.append((c < prop["minimum"], f"{name}: {{{name}}} is less than the minimum of {prop['minimum']}"))
        if name in S.LIMITS[kind]:
            top = S.LIMITS[kind][name]
            out.append((c > top, f"{name}: {{{name}}} is greater than the maximum of {top:g}"))
    return out


def _row_rules(kind: str, info: EpisodeInfo, minor: int, version: str) -> list[tuple[pl.Expr, str]]:
    """Rules on one row (with the per-agent ``_prev_*`` columns :func:`message_problems` adds)."""
    rules = _bound_rules(kind)
    rules += [(pl.col(name).is_null(), f"required field {name!r} is missing or null") for name in REQUIRED[kind]
              if name != "metadata" or info.metadata_fields]
    if kind != "event":
        rules.append((pl.col("agent_idx").is_null() & pl.col("agent").is_not_null(),
                      "agent {agent!r} is not in the episode's agents"))
        rules.append((pl.col("agent_idx").is_not_null() & (pl.col("agent_idx") != pl.col("_rank")),
                      "agent {agent!r} does not match the channel's agent"))
    else:
        rules.append((pl.col("agent").is_not_null() & pl.col("agent_idx").is_null(),
                      "agent {agent!r} is not in the episode's agents"))
    rules.append((pl.col("plan_type").is_not_null() & pl.col("plan_type_id").is_null(),
                  "plan type {plan_type!r} is not in the episode's plan_types"))
    step_key = "end_step" if kind == "decision" else "step"
    rules.append((pl.col(step_key) > pl.col("_limit"), f"{step_key} {{{step_key}}} exceeds {{_limit_name}}"))
    if kind == "decision":
        rules += [
            (pl.col("outcome").is_in(list(OUTCOMES)).not_(), f"outcome {{outcome!r}} is not one of {OUTCOMES}"),
            (pl.col("index") != pl.col("_expected"),
             "index {index}: decision indices must run 0, 1, 2, ... (expected {_expected})"),
            (pl.col("end_step") < pl.col("step"), "end_step {end_step} < step {step}"),
            (pl.col("_bad_available").is_not_null(),
             "available plan type {_bad_available!r} is not in the episode's plan_types"),
            ((pl.col("productive") == True) & (pl.col("outcome") == "failed"),  # noqa: E712 - null-aware
             "a failed plan cannot be productive"),
            ((pl.col("productive") == False) & (pl.col("subgoals_completed") > 0),  # noqa: E712
             "productive is false but the plan completed {subgoals_completed} sub-goals"),
            (pl.col("step") < pl.col("_prev_step"),
             "step {step} < previous decision's step {_prev_step}: steps must not decrease"),
            ((pl.col("step") >= pl.col("_prev_step")) & (pl.col("step") < pl.col("_prev_end")),
             "step {step} is before the previous plan's end_step {_prev_end}: plans overlap"),
            (pl.col("subgoals_completed") > pl.col("_subgoals_total"),
             "subgoals_completed {subgoals_completed} > the episode's subgoals_total {_subgoals_total}"),
        ]
        rules += [(pl.col(META_PREFIX + f.name).is_null(), f"metadata lacks declared fields [{f.name!r}]")
                  for f in info.metadata_fields]
    elif kind == "llm_call":
        rules += [
            (pl.col("step") < pl.col("_prev_step"),
             "step {step} < previous call's step {_prev_step}: steps must not decrease"),
            (pl.col("decision").is_not_null() & pl.col("_decision_found").not_(),
             "decision {decision} does not exist for agent {agent!r}"),
            (pl.col("purpose").is_not_null() & pl.col("purpose").is_in(list(S.CALL_PURPOSES)).not_(),
             f"purpose {{purpose!r}} is not one of {S.CALL_PURPOSES}"),
        ]
    for m, fields in FIELDS_BY_MINOR.items():
        if minor < m:
            rules += [(pl.col(name).is_not_null(), f"field {name!r} is format 1.{m}; the file says {version}")
                      for name in fields[kind]]
    return rules


def _prepared(kind: str, df: pl.DataFrame, info: EpisodeInfo, per_file: pl.DataFrame,
              decisions: pl.DataFrame | None) -> pl.DataFrame:
    """``df`` with ``_row`` and the columns the row rules read: per-file constants, and the
    previous message of the same agent (decisions in index order, calls in channel order)."""
    df = df.with_row_index("_row").join(per_file, on="_file", how="left")
    by = ["_file", "_rank"]
    if kind == "decision":
        types = list(info.plan_types)
        df = df.sort([*by, "index"], maintain_order=True).with_columns(
            pl.int_range(pl.len()).over(by).cast(pl.Int64).alias("_expected"),
            pl.col("step").shift(1).over(by).alias("_prev_step"),
            pl.col("end_step").shift(1).over(by).alias("_prev_end"),
            pl.col("available").list.eval(pl.element().filter(pl.element().is_in(types).not_())).list.first()
            .alias("_bad_available"),
        )
    elif kind == "llm_call":
        df = df.with_columns(pl.col("step").cum_max().shift(1).over(by).alias("_prev_step"))
        found = pl.lit(False)
        if decisions is not None and decisions.height:
            keys = decisions.select("_file", pl.col("_rank"), pl.col("index").alias("decision"),
                                    pl.lit(True).alias("_decision_found")).unique(["_file", "_rank", "decision"])
            df = df.join(keys, on=["_file", "_rank", "decision"], how="left")
            found = pl.col("_decision_found").fill_null(False)
        df = df.with_columns(found.alias("_decision_found"))
    return df


def message_problems(info: EpisodeInfo, frames: dict[str, pl.DataFrame], records: list[dict[str, Any]], *,
                     first_only: bool = False) -> list[Found]:
    """Every broken message rule (or the first, in kind then row order) of a batch of files that
    share ``info``'s agents, plan types and metadata fields; ``records[f]`` is file ``f``'s
    decoded episode record (already through :func:`record_problems`)."""
    version = records[0]["format_version"] if records else info.format_version
    per_file = pl.DataFrame({
        "_file": pl.Series(range(len(records)), dtype=pl.UInt32),
        "_limit": [step_limit(r)[0] for r in records],
        "_limit_name": [step_limit(r)[1] for r in records],
        "_subgoals_total": [r["subgoals_total"] for r in records],
    })
    found: list[Found] = []
    minor_of = [S.parse_version(r["format_version"])[1] for r in records]
    for minor in sorted(set(minor_of)):
        files = [f for f, m in enumerate(minor_of) if m == minor]
        version = next(records[f]["format_version"] for f in files)
        sel = {k: (df if len(set(minor_of)) == 1 else df.filter(pl.col("_file").is_in(files))) for k, df in frames.items()}
        prepared = {}
        for kind in KINDS:
            prepared[kind] = _prepared(kind, sel[kind], info, per_file, sel["decision"])
            rules = _row_rules(kind, info, minor, version)
            flags = prepared[kind].select("_row", "_file", *[e.alias(f"r{i}") for i, (e, _) in enumerate(rules)])
            bad = flags.filter(pl.any_horizontal([pl.col(f"r{i}").fill_null(False) for i in range(len(rules))]))
            if not bad.height:
                continue
            bad = bad.sort("_row")
            if first_only:
                bad = bad.head(1)
            values = prepared[kind].filter(pl.col("_row").is_in(bad["_row"].implode())).sort("_row")
            for flag_row, value_row in zip(bad.iter_rows(named=True), values.iter_rows(named=True), strict=True):
                for i, (_, text) in enumerate(rules):
                    if flag_row[f"r{i}"]:
                        found.append(Found(kind, int(flag_row["_file"]), int(flag_row["_row"]), text.format(**value_row)))
                        if first_only:
                            break
            if first_only:
                return found
    found += _file_problems(frames, records)
    return found[:1] if first_only and found else found


def _file_problems(frames: dict[str, pl.DataFrame], records: list[dict[str, Any]]) -> list[Found]:
    """The per-file rules: totals, sub-goals, the episode's end step and sync wall clock."""
    n = len(records)
    d, c = frames["decision"], frames["llm_call"]
    files = {k: df["_file"].to_numpy().astype(np.int64, copy=False) for k, df in frames.items()}

    def total(kind: str, values: np.ndarray | None = None, op: Any = np.add) -> np.ndarray:
        """Per file, in exact 64-bit integers (the bounds keep them far from overflow)."""
        acc = np.zeros(n, dtype=np.int64)
        op.at(acc, files[kind], np.ones(len(files[kind]), np.int64) if values is None else values.astype(np.int64))
        return acc

    counts = {
        "decisions": total("decision"), "llm_calls": total("llm_call"), "events": total("event"),
        "input_tokens": total("llm_call", c["input_tokens"].to_numpy()),
        "output_tokens": total("llm_call", c["output_tokens"].to_numpy()),
    }
    subgoals = total("decision", d["subgoals_completed"].to_numpy())
    # With a continuation (1.3) the end step and the wall clock are the run within the budget's:
    # a plan running at the budget ends there, and the calls from the budget on are not counted.
    budget = np.array([r["step_budget"] if r.get("continuation") is not None else np.iinfo(np.int64).max
                       for r in records], dtype=np.int64)
    last_plan = total("decision", np.minimum(d["end_step"].to_numpy(), budget[files["decision"]]), np.maximum)
    within = c["step"].to_numpy() < budget[files["llm_call"]]
    last_call = total("llm_call", np.where(within, c["step"].to_numpy(), 0), np.maximum)
    # A latency past its bound is a problem already; clipped here so the sum stays an integer.
    latency = np.nan_to_num(np.clip(c["latency_s"].to_numpy(), 0.0, S.MAX_LATENCY_S))
    call_us = total("llm_call", np.where(within, np.rint(latency * US_PER_S), 0))
    out: list[Found] = []
    for f, rec in enumerate(records):
        for key, value in (rec.get("totals") or {}).items():
            if key in counts and int(counts[key][f]) != value:
                out.append(Found("episode", f, None, f"totals.{key} is {value} but the file holds {int(counts[key][f])}"))
        if subgoals[f] > rec["subgoals_total"]:
            out.append(Found("episode", f, None, f"the decisions complete {int(subgoals[f])} sub-goals, more than "
                                                 f"subgoals_total {rec['subgoals_total']}"))
        end, wall = rec.get("end_step"), rec.get("wall_clock_us")
        if end is not None and end < max(last_plan[f], last_call[f]):
            out.append(Found("episode", f, None, f"end_step {end} is before the last plan end ({int(last_plan[f])}) "
                                                 f"or call ({int(last_call[f])})"))
        if wall is not None and end is not None:
            want = end * round(rec["seconds_per_step"] * US_PER_S) + int(call_us[f])
            if wall != want:
                out.append(Found("episode", f, None, f"wall_clock_us is {wall} but end_step x seconds_per_step plus the "
                                                     f"calls' latencies make {want} (microseconds)"))
    return out


def key_problem(kind: str, blob: bytes, info: EpisodeInfo) -> str:
    """What is wrong with one message that the reader's key scan flagged: a repeated key, or
    the first complaint of its JSON Schema (a field it does not define, a number where a string
    belongs), or an undeclared metadata field; the words ``validate`` uses for each."""
    try:
        msg = loads_unique(blob)
    except ValueError as exc:
        return f"message is not valid JSON ({exc})"
    for problem in schema_errors(MESSAGE_VALIDATORS[kind], msg):
        return problem
    meta = msg.get("metadata")
    fields = {f.name for f in info.metadata_fields}
    extra = sorted(set(meta) - fields) if isinstance(meta, dict) else []
    return f"metadata has undeclared fields {extra}" if extra else "message keys break the format"


def loads_unique(text: str | bytes) -> Any:
    """``json.loads`` that refuses an object with a repeated key (readers disagree on which
    value wins: Python's json takes the last, polars the first), and NaN or infinities."""
    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out = dict(items)
        if len(out) != len(items):
            seen: set[str] = set()
            dup = next(k for k, _ in items if k in seen or seen.add(k))  # type: ignore[func-returns-value]
            raise ValueError(f"key {dup!r} appears twice in one object")
        return out

    return json.loads(text, object_pairs_hook=pairs)

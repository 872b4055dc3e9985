"""Check a trace file against the v1 format: container, schemas and the semantic rules.

Every problem is a :class:`Problem` (file, record, what is wrong); damaged files become
problems too, never exceptions. Rules checked beyond the JSON Schemas:

* channels: only v1 topics, JSON message encoding, the right schema per topic, agents known;
* decisions: ``index`` runs 0, 1, ... per agent; steps non-decreasing and plans of one agent
  do not overlap (a decision starts at or after the previous plan's end); ``end_step >=
  step``; plan types and available types in the episode's ``plan_types``; metadata has exactly
  the declared fields with the declared types; nothing beyond the step budget;
* LLM calls: latency finite and >= 0, tokens >= 0, steps non-decreasing per agent and within
  the budget, ``decision`` names an existing decision of that agent, plan type known;
* events: within the budget, agent and plan type known;
* the episode record: ``subgoals_done <= subgoals_total`` and its ``totals`` equal the counts;
* format 1.1: a ``failed`` decision is not ``productive``, one that completed sub-goals is; the
  episode's ``end_step`` is within the budget and not before any plan end or call; its
  ``wall_clock_us`` needs ``end_step`` and equals ``end_step * round(seconds_per_step * 1e6)``
  plus every call's ``round(latency_s * 1e6)``; a file that says 1.0 uses none of 1.1's fields;
* format 1.3: a ``continuation`` belongs to a failed episode that ended at its budget, ends at or
  after it, with ``subgoals_done`` between the episode's and the total; messages may then name
  steps up to its ``end_step`` (not the budget), and the wall clock counts the calls before the
  budget.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import jsonschema

from cachesim.errors import TraceError
from cachesim.trace import schema as S
from cachesim.trace.episode import US_PER_S
from cachesim.trace.reader import check_version
from cachesim.trace.records import Contents, read_contents

_FIELDS_1_1: dict[str, tuple[str, ...]] = {
    "episode": ("end_step", "wall_clock_us"), "decision": ("productive",), "llm_call": ("purpose",), "event": (),
}
"""The optional fields format 1.1 added, by record kind."""
_FIELDS_1_2: dict[str, tuple[str, ...]] = {"episode": ("loop_model",), "decision": (), "llm_call": (), "event": ()}
"""The optional fields format 1.2 added, by record kind."""
_FIELDS_1_3: dict[str, tuple[str, ...]] = {"episode": ("continuation",), "decision": (), "llm_call": (), "event": ()}
"""The optional fields format 1.3 added, by record kind."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: ``file: record: message``."""

    file: str
    record: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.record}: {self.message}"

    def to_json(self) -> dict[str, str]:
        return {"file": self.file, "record": self.record, "message": self.message}


_VALIDATORS = {name: jsonschema.Draft202012Validator(sch) for name, sch in S.SCHEMAS_BY_NAME.items()}
_TOPIC_SCHEMA = {"decision": S.DECISION_SCHEMA_NAME, "llm_call": S.LLM_CALL_SCHEMA_NAME, "event": S.EVENT_SCHEMA_NAME}


def _schema_errors(name: str, obj: Any) -> Iterator[str]:
    for err in sorted(_VALIDATORS[name].iter_errors(obj), key=lambda e: list(e.absolute_path)):
        where = "/".join(str(p) for p in err.absolute_path)
        yield f"{where}: {err.message}" if where else err.message


def _non_finite(obj: Any, path: str = "") -> str | None:
    if isinstance(obj, float) and not math.isfinite(obj):
        return path or "value"
    if isinstance(obj, dict):
        for k, v in obj.items():
            if (bad := _non_finite(v, f"{path}/{k}" if path else k)) is not None:
                return bad
    if isinstance(obj, list):
        for i, v in enumerate(obj):
            if (bad := _non_finite(v, f"{path}/{i}")) is not None:
                return bad
    return None


def validate_file(path: str, *, max_problems: int = 100) -> list[Problem]:
    """All problems of one file (at most ``max_problems``, then a line saying how many more)."""
    problems: list[Problem] = []
    try:
        contents = read_contents(path)
    except TraceError as exc:
        return [Problem(path, exc.record or "file", exc.message)]
    _Checker(path, contents, problems).run()
    if len(problems) > max_problems:
        extra = len(problems) - max_problems
        problems = problems[:max_problems] + [Problem(path, "file", f"{extra} more problems not shown")]
    return problems


class _Checker:
    def __init__(self, path: str, contents: Contents, problems: list[Problem]) -> None:
        self.path = path
        self.c = contents
        self.problems = problems

    def add(self, record: str, message: str) -> None:
        self.problems.append(Problem(self.path, record, message))

    def run(self) -> None:
        rec_name = f"metadata {S.EPISODE_METADATA!r}"
        meta = self.c.metadata.get(S.EPISODE_METADATA)
        if meta is None:
            self.add(rec_name, "missing: this is not a cachesim episode trace")
            return
        try:
            check_version(self.path, meta.get("format_version", ""))
        except TraceError as exc:
            self.add(exc.record, exc.message)
            return
        try:
            episode = json.loads(meta.get("episode", ""))
        except ValueError as exc:
            self.add(rec_name, f"episode record is not valid JSON ({exc})")
            return
        errors = list(_schema_errors(S.EPISODE_SCHEMA_NAME, episode))
        for e in errors:
            self.add(rec_name, f"episode record: {e}")
        if errors:
            return
        if episode["format_version"] != meta.get("format_version"):
            self.add(rec_name, f"format_version {episode['format_version']!r} differs from the record's key {meta.get('format_version')!r}")
        self.ep = episode
        self.minor = S.parse_version(episode["format_version"])[1]
        self.check_version_fields(rec_name, "episode", episode)
        self.budget = episode["step_budget"]
        cont = episode.get("continuation")
        self.limit = cont["end_step"] if cont is not None else self.budget
        """The last step a message may name: the budget, or the continuation's end (1.3)."""
        self.agents = [a["id"] for a in episode["agents"]]
        self.types = set(episode["plan_types"])
        self.fields = {f["name"]: f["type"] for f in episode["metadata_fields"]}
        if len(set(self.agents)) != len(self.agents):
            self.add(rec_name, f"agent ids are not unique: {self.agents}")
        if episode["subgoals_done"] > episode["subgoals_total"]:
            self.add(rec_name, f"subgoals_done {episode['subgoals_done']} > subgoals_total {episode['subgoals_total']}")
        messages = self.check_channels()
        decisions = self.check_decisions(messages.get("decision", {}))
        self.check_llm_calls(messages.get("llm_call", {}), decisions)
        self.check_events(messages.get("event", {}))
        self.check_totals(messages)
        self.check_clock(rec_name, messages)

    def check_version_fields(self, where: str, kind: str, obj: dict[str, Any]) -> None:
        for minor, fields in ((1, _FIELDS_1_1), (2, _FIELDS_1_2), (3, _FIELDS_1_3)):
            if self.minor >= minor:
                continue
            for name in fields[kind]:
                if name in obj:
                    self.add(where, f"field {name!r} is format 1.{minor}; the file says {self.ep['format_version']}")

    @property
    def limit_name(self) -> str:
        if "continuation" in self.ep:
            return f"the continuation's end_step {self.limit}"
        return f"the step budget {self.budget}"

    def check_continuation(self, where: str) -> None:
        cont = self.ep.get("continuation")
        if cont is None:
            return
        if self.ep["success"] or self.ep.get("end_step") != self.budget:
            self.add(where, "a continuation belongs to an episode that failed at its step budget (success false, "
                            f"end_step {self.budget}); got success {self.ep['success']}, end_step {self.ep.get('end_step')}")
        if cont["end_step"] < self.budget:
            self.add(where, f"continuation.end_step {cont['end_step']} is before the step budget {self.budget}")
        if not self.ep["subgoals_done"] <= cont["subgoals_done"] <= self.ep["subgoals_total"]:
            self.add(where, f"continuation.subgoals_done {cont['subgoals_done']} is not between subgoals_done "
                            f"{self.ep['subgoals_done']} and subgoals_total {self.ep['subgoals_total']}")

    def check_clock(self, where: str, messages: dict[str, dict[str, list[tuple[int, dict[str, Any]]]]]) -> None:
        end, wall = self.ep.get("end_step"), self.ep.get("wall_clock_us")
        calls = [m for v in messages.get("llm_call", {}).values() for _, m in v]
        self.check_continuation(where)
        if "continuation" in self.ep:
            calls = [m for m in calls if m["step"] < self.budget]
        if end is not None:
            if end > self.budget:
                self.add(where, f"end_step {end} exceeds the step budget {self.budget}")
            last_plan = max((min(m["end_step"], self.budget) if "continuation" in self.ep else m["end_step"]
                             for v in messages.get("decision", {}).values() for _, m in v), default=0)
            last_call = max((m["step"] for m in calls), default=0)
            if end < max(last_plan, last_call):
                self.add(where, f"end_step {end} is before the last plan end ({last_plan}) or call ({last_call})")
        if wall is None:
            return
        if end is None:
            self.add(where, "wall_clock_us needs end_step")
            return
        want = end * round(self.ep["seconds_per_step"] * US_PER_S) + sum(round(m["latency_s"] * US_PER_S) for m in calls)
        if wall != want:
            self.add(where, f"wall_clock_us is {wall} but end_step x seconds_per_step plus the calls' latencies "
                            f"make {want} (microseconds)")
    def check_channels(self) -> dict[str, dict[str, list[tuple[int, dict[str, Any]]]]]:
        """Decode and schema-check every message; returns the good ones by kind and topic."""
        out: dict[str, dict[str, list[tuple[int, dict[str, Any]]]]] = {}
        expected = {S.DECISION_TOPIC.format(agent=a) for a in self.agents}
        expected |= {S.LLM_CALL_TOPIC.format(agent=a) for a in self.agents}
        for ch in sorted(self.c.channels.values(), key=lambda ch: ch.id):
            kind = S.topic_kind(ch.topic)
            record = f"channel {ch.topic}"
            if kind is None:
                self.add(record, "unknown topic (v1 has /decisions/<agent>, /llm_calls/<agent>, /events)")
                continue
            if kind != "event" and ch.topic not in expected:
                self.add(record, f"agent {ch.topic.rsplit('/', 1)[-1]!r} is not in the episode's agents {self.agents}")
                continue
            if ch.message_encoding != "json":
                self.add(record, f"message encoding must be 'json'; got {ch.message_encoding!r}")
                continue
            schema = self.c.schemas.get(ch.schema_id)
            if schema is None or schema.name != _TOPIC_SCHEMA[kind] or schema.encoding != "jsonschema":
                got = f"{schema.name!r} ({schema.encoding})" if schema else "none"
                self.add(record, f"schema must be {_TOPIC_SCHEMA[kind]!r} (jsonschema); got {got}")
                continue
            good = out.setdefault(kind, {}).setdefault(ch.topic, [])
            for seq, blob in self.c.channel_messages(ch.id):
                where = f"{ch.topic} #{seq}"
                try:
                    msg = json.loads(blob)
                except (ValueError, UnicodeDecodeError) as exc:
                    self.add(where, f"message is not valid JSON ({exc})")
                    continue
                if (bad := _non_finite(msg)) is not None:
                    self.add(where, f"{bad}: must be a finite number")
                    continue
                errors = list(_schema_errors(_TOPIC_SCHEMA[kind], msg))
                for e in errors:
                    self.add(where, e)
                if errors:
                    continue
                if kind != "event" and msg["agent"] != ch.topic.rsplit("/", 1)[-1]:
                    self.add(where, f"agent {msg['agent']!r} does not match the channel's agent")
                    continue
                self.check_version_fields(where, kind, msg)
                good.append((seq, msg))
        return out

    def check_decisions(self, by_topic: dict[str, list[tuple[int, dict[str, Any]]]]) -> dict[str, set[int]]:
        indices: dict[str, set[int]] = {}
        for topic, msgs in by_topic.items():
            agent = topic.rsplit("/", 1)[-1]
            msgs = sorted(msgs, key=lambda m: m[1]["index"])
            indices[agent] = {m["index"] for _, m in msgs}
            prev: dict[str, Any] | None = None
            for expect, (seq, m) in enumerate(msgs):
                where = f"{topic} #{seq}"
                if m["index"] != expect:
                    self.add(where, f"index {m['index']}: decision indices must run 0, 1, 2, ... (expected {expect})")
                if m["end_step"] < m["step"]:
                    self.add(where, f"end_step {m['end_step']} < step {m['step']}")
                if m["end_step"] > self.limit:
                    self.add(where, f"end_step {m['end_step']} exceeds {self.limit_name}")
                if m["plan_type"] not in self.types:
                    self.add(where, f"plan type {m['plan_type']!r} is not in the episode's plan_types")
                for t in m.get("available") or ():
                    if t not in self.types:
                        self.add(where, f"available plan type {t!r} is not in the episode's plan_types")
                self.check_metadata(where, m["metadata"])
                if m.get("productive") is True and m["outcome"] == "failed":
                    self.add(where, "a failed plan cannot be productive")
                if m.get("productive") is False and m["subgoals_completed"] > 0:
                    self.add(where, f"productive is false but the plan completed {m['subgoals_completed']} sub-goals")
                if prev is not None:
                    if m["step"] < prev["step"]:
                        self.add(where, f"step {m['step']} < previous decision's step {prev['step']}: steps must not decrease")
                    elif m["step"] < prev["end_step"]:
                        self.add(where, f"step {m['step']} is before the previous plan's end_step {prev['end_step']}: plans overlap")
                prev = m
        return indices

    def check_metadata(self, where: str, meta: dict[str, Any]) -> None:
        missing = sorted(set(self.fields) - set(meta))
        unknown = sorted(set(meta) - set(self.fields))
        if missing:
            self.add(where, f"metadata lacks declared fields {missing}")
        if unknown:
            self.add(where, f"metadata has undeclared fields {unknown}")
        for name, value in meta.items():
            want = self.fields.get(name)
            if want == "bool" and not isinstance(value, bool):
                self.add(where, f"metadata {name!r} must be a boolean; got {value!r}")
            elif want == "int" and isinstance(value, bool):
                self.add(where, f"metadata {name!r} must be an integer; got {value!r}")

    def check_llm_calls(self, by_topic: dict[str, list[tuple[int, dict[str, Any]]]],
                        decisions: dict[str, set[int]]) -> None:
        for topic, msgs in by_topic.items():
            agent = topic.rsplit("/", 1)[-1]
            last = -1
            for seq, m in msgs:
                where = f"{topic} #{seq}"
                if m["step"] < last:
                    self.add(where, f"step {m['step']} < previous call's step {last}: steps must not decrease")
                last = max(last, m["step"])
                if m["step"] > self.limit:
                    self.add(where, f"step {m['step']} exceeds {self.limit_name}")
                if m.get("plan_type") is not None and m["plan_type"] not in self.types:
                    self.add(where, f"plan type {m['plan_type']!r} is not in the episode's plan_types")
                d = m.get("decision")
                if d is not None and d not in decisions.get(agent, set()):
                    self.add(where, f"decision {d} does not exist for agent {agent!r}")

    def check_events(self, by_topic: dict[str, list[tuple[int, dict[str, Any]]]]) -> None:
        for topic, msgs in by_topic.items():
            for seq, m in msgs:
                where = f"{topic} #{seq}"
                if m["step"] > self.limit:
                    self.add(where, f"step {m['step']} exceeds {self.limit_name}")
                if m.get("agent") is not None and m["agent"] not in self.agents:
                    self.add(where, f"agent {m['agent']!r} is not in the episode's agents")
                if m.get("plan_type") is not None and m["plan_type"] not in self.types:
                    self.add(where, f"plan type {m['plan_type']!r} is not in the episode's plan_types")

    def check_totals(self, messages: dict[str, dict[str, list[tuple[int, dict[str, Any]]]]]) -> None:
        totals = self.ep.get("totals")
        if not totals:
            return
        counts = {
            "decisions": sum(len(v) for v in messages.get("decision", {}).values()),
            "llm_calls": sum(len(v) for v in messages.get("llm_call", {}).values()),
            "events": sum(len(v) for v in messages.get("event", {}).values()),
            "input_tokens": sum(m["input_tokens"] for v in messages.get("llm_call", {}).values() for _, m in v),
            "output_tokens": sum(m["output_tokens"] for v in messages.get("llm_call", {}).values() for _, m in v),
        }
        for key, value in totals.items():
            if key in counts and counts[key] != value:
                self.add(f"metadata {S.EPISODE_METADATA!r}", f"totals.{key} is {value} but the file holds {counts[key]}")

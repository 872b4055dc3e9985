"""Small hand-made episodes for tests, and a raw writer that can break the format's rules."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from cachesim.trace import schema as S
from cachesim.trace.episode import Agent, EpisodeInfo, FieldSpec
from cachesim.trace.writer import TraceWriter


def make_info(**over: Any) -> EpisodeInfo:
    base = dict(
        benchmark="unit", episode_id="unit-0", planner_model="gpt-5",
        agents=(Agent("alice", "agent"), Agent("bob", "agent")), step_budget=100, seconds_per_step=0.5,
        plan_types=("explore", "go to", "grasp"),
        metadata_fields=(FieldSpec("held", "int", 1), FieldSpec("carrying", "bool", 1)),
        success=False, subgoals_done=0, subgoals_total=4, provenance={"generator": "tests", "seed": 0},
    )
    base.update(over)
    return EpisodeInfo(**base)


def write_small(path: Path, **over: Any) -> Path:
    """Two agents, five decisions, one LLM call per decision, one event."""
    info = make_info(**over)
    with TraceWriter(path, info) as w:
        steps = {"alice": [(0, 10, "explore"), (10, 25, "go to"), (25, 40, "grasp")],
                 "bob": [(0, 30, "go to"), (30, 60, "grasp")]}
        for agent, plans in steps.items():
            for k, (start, end, t) in enumerate(plans):
                text = f"{t} <obj {k}>"
                w.begin_plan(agent, step=start, plan=text, plan_type=t,
                             metadata={"held": k % 2, "carrying": k == 2}, available=list(info.plan_types))
                w.llm_call(agent, step=start, latency_s=2.5 + k, input_tokens=100 + k, output_tokens=10 + k,
                           model="gpt-5", plan=text)
                w.end_plan(agent, end_step=end, outcome="completed", subgoals_completed=1 if t == "grasp" else 0)
        w.event(step=20, kind="target_taken", agent="bob", plan_type="grasp", detail="alice took it")
        w.finish(success=True, subgoals_done=3)
    return path


def write_raw(path: Path, record: dict[str, Any] | None, messages: list[tuple[str, dict[str, Any] | bytes]],
              *, schema_names: dict[str, str] | None = None, version: str | None = None) -> Path:
    """Write an MCAP file with arbitrary content: no rule of the format is enforced."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start(profile=S.PROFILE, library="tests")
        sids = {name: w.register_schema(name=name, encoding="jsonschema", data=S.schema_bytes(sch))
                for name, sch in S.SCHEMAS_BY_NAME.items()}
        channels: dict[str, int] = {}
        seq: dict[str, int] = {}
        for topic, msg in messages:
            if topic not in channels:
                kind = S.topic_kind(topic) or "decision"
                name = (schema_names or {}).get(topic) or {"decision": S.DECISION_SCHEMA_NAME,
                                                           "llm_call": S.LLM_CALL_SCHEMA_NAME,
                                                           "event": S.EVENT_SCHEMA_NAME}[kind]
                channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sids[name])
                seq[topic] = 0
            data = msg if isinstance(msg, bytes) else json.dumps(msg).encode()
            w.add_message(channel_id=channels[topic], log_time=0, data=data, publish_time=0, sequence=seq[topic])
            seq[topic] += 1
        if record is not None:
            v = version or record.get("format_version", "1.0")
            w.add_metadata(S.EPISODE_METADATA, {"format_version": v, "episode": json.dumps(record)})
        w.finish()
    return path


def decision(agent: str = "alice", index: int = 0, step: int = 0, end_step: int = 10,
             plan_type: str = "explore", **over: Any) -> dict[str, Any]:
    d = {"agent": agent, "index": index, "step": step, "plan": f"{plan_type} <x>", "plan_type": plan_type,
         "metadata": {"held": 0, "carrying": False}, "available": None, "end_step": end_step,
         "outcome": "completed", "subgoals_completed": 0}
    d.update(over)
    return d


def llm_call(agent: str = "alice", step: int = 0, **over: Any) -> dict[str, Any]:
    d = {"agent": agent, "step": step, "latency_s": 1.0, "input_tokens": 10, "output_tokens": 2,
         "model": "gpt-5", "plan": "explore <x>", "plan_type": "explore", "decision": 0}
    d.update(over)
    return d

"""Trace format v1 (1.3): channel topics, schema names and the JSON Schema of every record.

One MCAP file holds one episode. Messages are JSON (``message_encoding: json``) described by
JSON Schemas (``schema encoding: jsonschema``), so any MCAP tool can open and decode them.
``traces/FORMAT.md`` is the prose version of this module; keep the two in step.
"""

from __future__ import annotations

import json
from typing import Any

FORMAT_VERSION = "1.3"
FORMAT_MAJOR = 1
PROFILE = "cachesim"

EPISODE_METADATA = "cachesim.episode"
"""Name of the MCAP metadata record that holds the episode record (key ``episode``, a JSON
string) and the format version (key ``format_version``)."""

DECISION_TOPIC = "/decisions/{agent}"
LLM_CALL_TOPIC = "/llm_calls/{agent}"
EVENT_TOPIC = "/events"

DECISION_SCHEMA_NAME = "cachesim.Decision"
LLM_CALL_SCHEMA_NAME = "cachesim.LLMCall"
EVENT_SCHEMA_NAME = "cachesim.EnvEvent"
EPISODE_SCHEMA_NAME = "cachesim.Episode"

_ID = "https://cachesim.dev/schemas/v1/"

LOOP_MODELS: tuple[str, ...] = ("textbook", "coela", "combo", "coherent")
"""How the recorded agents run their planning loop (format 1.2, the episode's ``loop_model``):
the paper's textbook loop, or one of the artifact's three agent frameworks (CoELA on TDW-MAT,
COMBO on TDW-COOK and TDW-GAME, COHERENT on BEHAVIOR-1K; ``docs/model.md``, Loop models)."""

CALL_PURPOSES: tuple[str, ...] = ("plan", "message", "oracle")
"""What an LLM call was for (format 1.1; a call without the field is a ``plan`` call)."""

MAX_STEPS = 10 ** 8
"""Upper bound of a step budget (and so of every step): a few years of 1 s steps."""
MAX_SECONDS_PER_STEP = 3600.0
MAX_LATENCY_S = 86_400.0
"""One LLM call takes at most a day."""
MAX_TOKENS = 10 ** 9
"""Tokens of one LLM call, in or out, at most."""
MAX_SUBGOALS = 10 ** 6
"""The bounds keep every sum the replay forms (tokens, microseconds of latency, costs) far from
the range of a 64-bit integer, so that no valid trace can make the arithmetic wrap."""
MAX_TRACE_BYTES = 2 ** 30
"""The largest trace file a reader takes (1 GiB), refused before it is read: a trace holds one
episode, which a reader reads whole and decodes in memory (about twice the file's size), so a
larger file would end in a MemoryError, or in minutes of walking its records. The bundled
traces are under 100 KB and a 1,600-agent episode a few MB, so the bound leaves a margin of
hundreds."""

LIMITS: dict[str, dict[str, float]] = {
    "episode": {"step_budget": MAX_STEPS, "seconds_per_step": MAX_SECONDS_PER_STEP,
                "subgoals_done": MAX_SUBGOALS, "subgoals_total": MAX_SUBGOALS},
    "decision": {"subgoals_completed": MAX_SUBGOALS},
    "llm_call": {"latency_s": MAX_LATENCY_S, "input_tokens": MAX_TOKENS, "output_tokens": MAX_TOKENS},
    "event": {},
}
"""The largest value of each bounded field, by record kind (steps are bounded by the step
budget). Kept beside the JSON Schemas, not in them: the schemas are stored in every trace file,
and the files that exist must keep their bytes."""

_NAME = {"type": "string", "minLength": 1}
_STEP = {"type": "integer", "minimum": 0}
_COUNT = {"type": "integer", "minimum": 0}

EPISODE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": _ID + "episode.json",
    "title": EPISODE_SCHEMA_NAME,
    "description": "The episode record: task, planner, agents, budget, outcome and provenance.",
    "type": "object",
    "required": [
        "format_version", "benchmark", "episode_id", "planner_model", "agents", "step_budget",
        "seconds_per_step", "plan_types", "metadata_fields", "success", "subgoals_done",
        "subgoals_total", "provenance",
    ],
    "properties": {
        "format_version": {"type": "string", "pattern": r"^\d+\.\d+$"},
        "benchmark": _NAME,
        "episode_id": _NAME,
        "planner_model": _NAME,
        "agents": {
            "type": "array",
            "minItems": 1,
            "items": {
                "type": "object",
                "required": ["id", "role"],
                "properties": {
                    "id": {"type": "string", "pattern": r"^[A-Za-z0-9_.-]+$"},
                    "role": _NAME,
                },
                "additionalProperties": False,
            },
        },
        "step_budget": {"type": "integer", "minimum": 1},
        "seconds_per_step": {"type": "number", "exclusiveMinimum": 0},
        "plan_types": {"type": "array", "minItems": 1, "items": _NAME, "uniqueItems": True},
        "metadata_fields": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["name", "type"],
                "properties": {
                    "name": {"type": "string", "pattern": r"^[A-Za-z_][A-Za-z0-9_]*$"},
                    "type": {"enum": ["int", "bool"]},
                    "size_bytes": {"type": "integer", "minimum": 0},
                    "description": {"type": "string"},
                },
                "additionalProperties": False,
            },
        },
        "success": {"type": "boolean"},
        "subgoals_done": _COUNT,
        "subgoals_total": _COUNT,
        "success_rule": {
            "enum": ["all", "fraction"],
            "description": "all: success means every sub-goal done; fraction: score is the finished fraction",
        },
        "provenance": {
            "type": "object",
            "description": "Who made the trace: generator and seed, or importer and source file.",
            "properties": {
                "generator": {"type": "string"},
                "seed": {"type": "integer"},
                "importer": {"type": "string"},
                "source": {"type": "string"},
            },
        },
        "totals": {
            "type": "object",
            "description": "Counts the writer saw, for summary-only inspection.",
            "additionalProperties": {"type": "integer", "minimum": 0},
        },
        "end_step": {**_STEP, "description": "(1.1) environment step at which the episode ended"},
        "loop_model": {
            "enum": list(LOOP_MODELS),
            "description": "(1.2) the planning loop the recorded agents run (default: by benchmark)",
        },
        "wall_clock_us": {
            **_COUNT,
            "description": "(1.1) the episode's wall clock under the synchronous serial loop, in integer "
                           "microseconds: end_step * round(seconds_per_step * 1e6) + the sum over every LLM "
                           "call of round(latency_s * 1e6) (with a continuation: every call before end_step)",
        },
        "continuation": {
            "type": "object",
            "description": "(1.3) the recorded planner run on past the step budget (a failed episode): "
                           "decisions, calls and events at steps >= step_budget, and the true ends of the "
                           "plans running at the budget, are what it would have done with more budget",
            "required": ["end_step", "success", "subgoals_done"],
            "properties": {
                "end_step": {**_STEP, "description": "step at which the continued run ended"},
                "success": {"type": "boolean", "description": "whether the continued run finished the task"},
                "subgoals_done": {**_COUNT, "description": "sub-goals finished by the end of the continued run"},
            },
            "additionalProperties": False,
        },
    },
    "additionalProperties": False,
}

DECISION_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": _ID + "decision.json",
    "title": DECISION_SCHEMA_NAME,
    "description": "One high-level planning decision of one agent and how its plan ended.",
    "type": "object",
    "required": [
        "agent", "index", "step", "plan", "plan_type", "metadata", "end_step", "outcome",
        "subgoals_completed",
    ],
    "properties": {
        "agent": _NAME,
        "index": {"type": "integer", "minimum": 0, "description": "position in the agent's sequence"},
        "step": {**_STEP, "description": "environment step at which the plan was chosen"},
        "plan": {"type": "string", "description": "the plan as text"},
        "plan_type": {**_NAME, "description": "normalised plan type: the cache key"},
        "metadata": {
            "type": "object",
            "description": "task-state fields at the decision",
            "additionalProperties": {"type": ["integer", "boolean"]},
        },
        "available": {
            "type": ["array", "null"],
            "items": _NAME,
            "description": "plan types executable at the decision, if known",
        },
        "end_step": {**_STEP, "description": "environment step at which the plan ended"},
        "outcome": {"enum": ["completed", "canceled", "failed"]},
        "subgoals_completed": _COUNT,
        "productive": {
            "type": "boolean",
            "description": "(1.1) whether the plan advanced the task; default: outcome is completed "
                           "or subgoals_completed > 0",
        },
    },
    "additionalProperties": False,
}

LLM_CALL_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": _ID + "llm_call.json",
    "title": LLM_CALL_SCHEMA_NAME,
    "description": "One call to the planner LLM.",
    "type": "object",
    "required": ["agent", "step", "latency_s", "input_tokens", "output_tokens", "model", "plan"],
    "properties": {
        "agent": _NAME,
        "step": {**_STEP, "description": "environment step at which the call was issued"},
        "latency_s": {"type": "number", "minimum": 0},
        "input_tokens": _COUNT,
        "output_tokens": _COUNT,
        "model": _NAME,
        "plan": {"type": "string", "description": "the plan the call answered, as text"},
        "plan_type": {"type": ["string", "null"]},
        "decision": {
            "type": ["integer", "null"],
            "minimum": 0,
            "description": "index of the agent's decision this call produced",
        },
        "purpose": {
            "enum": list(CALL_PURPOSES),
            "description": "(1.1) plan: the agent's planning call (default); message: the second call "
                           "of a message decision that writes its text; oracle: a central planner's call "
                           "that chose the acting agent and its instruction",
        },
    },
    "additionalProperties": False,
}

EVENT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": _ID + "env_event.json",
    "title": EVENT_SCHEMA_NAME,
    "description": "An environment event that may invalidate running or prefetched plans.",
    "type": "object",
    "required": ["step", "kind"],
    "properties": {
        "step": _STEP,
        "kind": {**_NAME, "description": "e.g. target_taken, object_moved, door_closed"},
        "agent": {"type": ["string", "null"], "description": "the agent affected, if one"},
        "plan_type": {"type": ["string", "null"], "description": "the plan type invalidated"},
        "detail": {"type": ["string", "null"]},
    },
    "additionalProperties": False,
}

SCHEMAS_BY_NAME: dict[str, dict[str, Any]] = {
    DECISION_SCHEMA_NAME: DECISION_SCHEMA,
    LLM_CALL_SCHEMA_NAME: LLM_CALL_SCHEMA,
    EVENT_SCHEMA_NAME: EVENT_SCHEMA,
    EPISODE_SCHEMA_NAME: EPISODE_SCHEMA,
}


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """The canonical encoding of a schema as stored in the MCAP schema record."""
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


def encode(message: dict[str, Any]) -> bytes:
    """The canonical JSON encoding of a message: sorted keys, no spaces, no NaN."""
    return json.dumps(message, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def topic_kind(topic: str) -> str | None:
    """``decision``, ``llm_call`` or ``event`` for a v1 topic, else None."""
    if topic.startswith("/decisions/"):
        return "decision"
    if topic.startswith("/llm_calls/"):
        return "llm_call"
    if topic == EVENT_TOPIC:
        return "event"
    return None


def parse_version(version: str) -> tuple[int, int]:
    """``"1.0"`` -> ``(1, 0)``; raises ValueError on anything else."""
    major, _, minor = version.partition(".")
    return int(major), int(minor or 0)

"""The in-memory episode: what one recorded run of a multi-agent embodied task holds.

An :class:`Episode` is the unit everything above the trace layer consumes. It keeps the
episode record (:class:`EpisodeInfo`) as typed fields and the three message streams as polars
frames, one row per decision, per LLM call and per environment event. Plan types and agents are
also integer-encoded (``plan_type_id`` indexes ``info.plan_types``, ``agent_idx`` indexes
``info.agents``) so that the replay engine can work on numpy arrays without string compares.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from cachesim.argcheck import check_fields
from cachesim.trace.schema import FORMAT_VERSION, LOOP_MODELS

OUTCOMES: tuple[str, ...] = ("completed", "canceled", "failed")
"""How a plan can end. ``canceled``: replaced or interrupted (for example by an environment
event); ``failed``: the environment refused or the plan did not reach its goal."""

FIELD_TYPES: tuple[str, ...] = ("int", "bool")

SUCCESS_RULES: tuple[str, ...] = ("all", "fraction")
BENCHMARK_LOOPS: dict[str, str] = {"tdw-mat": "coela", "tdw-cook": "combo", "tdw-game": "combo", "behavior-1k": "coherent"}
"""The loop model of a trace that names none, by benchmark (:attr:`EpisodeInfo.loop`)."""
"""How an episode's success is scored: ``all``: success means every sub-goal finished (TDW-COOK,
TDW-GAME, BEHAVIOR-1K); ``fraction``: the score is the fraction of sub-goals finished (TDW-MAT)."""

US_PER_S = 1_000_000
"""The sync wall clock (:attr:`EpisodeInfo.wall_clock_us`) is kept in integer microseconds."""


def default_productive(outcome: str, subgoals_completed: int) -> bool:
    """Whether a decision made progress, for a trace that does not say (format 1.0): its plan
    completed, or it finished a sub-goal."""
    return outcome == "completed" or subgoals_completed > 0


def sync_wall_clock_us(end_step: int, seconds_per_step: float, latencies_s: Iterable[float]) -> int:
    """The wall clock of an episode under the synchronous serial loop, in integer microseconds:
    every LLM call blocks the whole environment and calls are served one at a time, so it is
    ``end_step * round(seconds_per_step * 1e6)`` plus ``round(latency_s * 1e6)`` of every call."""
    return int(end_step) * round(seconds_per_step * US_PER_S) + sum(round(x * US_PER_S) for x in latencies_s)


META_PREFIX = "meta."
"""Metadata fields appear in :attr:`Episode.decisions` as columns ``meta.<field name>``."""


@dataclass(frozen=True)
class Agent:
    """One agent of the episode: its id (used in channel topics) and its role."""

    id: str
    role: str

    def __post_init__(self) -> None:
        check_fields(self, "Agent")


@dataclass(frozen=True)
class FieldSpec:
    """One task-state metadata field recorded at every decision.

    ``size_bytes`` is what the field costs in a cache entry's range (the paper's footprint
    ``N x (4 + sum of field sizes)``); an int field stores a min and a max.
    """

    name: str
    type: str = "int"
    size_bytes: int = 2
    description: str = ""

    def __post_init__(self) -> None:
        check_fields(self, "FieldSpec")
        if self.type not in FIELD_TYPES:
            raise ValueError(f"field {self.name!r}: type must be one of {FIELD_TYPES}; got {self.type!r}")
        if self.size_bytes < 0:
            raise ValueError(f"field {self.name!r}: size_bytes must be >= 0; got {self.size_bytes!r}")


@dataclass(frozen=True)
class Continuation:
    """(1.3) A failed episode's planner run on past the step budget: what the recorded planner
    would have done with more budget (synthetic traces; a real log has none). A strategy that
    reaches the budget's end with budget to spare continues on these decisions, so its success
    can exceed the recorded run's."""

    end_step: int
    """The step at which the continued run ended (the task done, or the generator's horizon)."""
    success: bool
    """Whether the continued run finished the task."""
    subgoals_done: int
    """Sub-goals finished by the end of the continued run."""

    def to_json(self) -> dict[str, Any]:
        return {"end_step": self.end_step, "success": self.success, "subgoals_done": self.subgoals_done}


@dataclass(frozen=True)
class EpisodeInfo:
    """The episode record: who, what task, which planner, how it ended, where it came from."""

    benchmark: str
    episode_id: str
    planner_model: str
    agents: tuple[Agent, ...]
    step_budget: int
    seconds_per_step: float
    plan_types: tuple[str, ...]
    metadata_fields: tuple[FieldSpec, ...]
    success: bool
    subgoals_done: int
    subgoals_total: int
    provenance: dict[str, Any] = field(default_factory=dict)
    format_version: str = FORMAT_VERSION
    success_rule: str = "all"
    totals: dict[str, int] = field(default_factory=dict)
    """Counts the writer saw (decisions, llm_calls, input_tokens, output_tokens, events), so
    that ``cachesim info`` can report them from the summary without reading messages."""
    end_step: int | None = None
    """(1.1) The environment step at which the episode ended (the task done, or the budget
    spent); None when the trace does not say."""
    wall_clock_us: int | None = None
    """(1.1) The episode's wall clock under the synchronous serial loop (see
    :func:`sync_wall_clock_us`); None when the trace does not say."""
    loop_model: str | None = None
    """(1.2) The planning loop the recorded agents run (:data:`~cachesim.trace.schema.LOOP_MODELS`);
    None: the trace does not say (:attr:`loop` derives it from the benchmark)."""
    continuation: Continuation | None = None
    """(1.3) The planner run on past the budget, for an episode that ran out of it; None: the
    trace records only the run within the budget. Every other field describes that run."""

    def __post_init__(self) -> None:
        if self.success_rule not in SUCCESS_RULES:
            raise ValueError(f"success_rule must be one of {SUCCESS_RULES}; got {self.success_rule!r}")
        if self.loop_model is not None and self.loop_model not in LOOP_MODELS:
            raise ValueError(f"loop_model must be one of {LOOP_MODELS}; got {self.loop_model!r}")

    @property
    def loop(self) -> str:
        """The episode's loop model: the trace's ``loop_model``, else the one its benchmark's agent
        framework runs (``tdw-mat``: coela, ``tdw-cook``/``tdw-game``: combo, ``behavior-1k``:
        coherent), else ``textbook``."""
        return self.loop_model or BENCHMARK_LOOPS.get(self.benchmark, "textbook")

    @property
    def score(self) -> float:
        """The episode's success score under its rule: 0/1, or the finished fraction."""
        return self.subgoal_fraction if self.success_rule == "fraction" else float(self.success)

    @property
    def agent_ids(self) -> tuple[str, ...]:
        return tuple(a.id for a in self.agents)

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.metadata_fields)

    @property
    def subgoal_fraction(self) -> float:
        return self.subgoals_done / self.subgoals_total if self.subgoals_total else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "format_version": self.format_version,
            "benchmark": self.benchmark,
            "episode_id": self.episode_id,
            "planner_model": self.planner_model,
            "agents": [{"id": a.id, "role": a.role} for a in self.agents],
            "step_budget": self.step_budget,
            "seconds_per_step": self.seconds_per_step,
            "plan_types": list(self.plan_types),
            "metadata_fields": [
                {"name": f.name, "type": f.type, "size_bytes": f.size_bytes, "description": f.description}
                for f in self.metadata_fields
            ],
            "success": self.success,
            "subgoals_done": self.subgoals_done,
            "subgoals_total": self.subgoals_total,
            "success_rule": self.success_rule,
            "provenance": self.provenance,
            "totals": self.totals,
        } | {k: v for k, v in (("end_step", self.end_step), ("wall_clock_us", self.wall_clock_us),
                               ("loop_model", self.loop_model),
                               ("continuation", self.continuation.to_json() if self.continuation else None))
             if v is not None}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EpisodeInfo:
        """Build from the decoded episode record; the caller has checked it against its schema."""
        return cls(
            format_version=d["format_version"],
            benchmark=d["benchmark"],
            episode_id=d["episode_id"],
            planner_model=d["planner_model"],
            agents=tuple(Agent(a["id"], a["role"]) for a in d["agents"]),
            step_budget=int(d["step_budget"]),
            seconds_per_step=float(d["seconds_per_step"]),
            plan_types=tuple(d["plan_types"]),
            metadata_fields=tuple(
                FieldSpec(f["name"], f.get("type", "int"), int(f.get("size_bytes", 2)), f.get("description", ""))
                for f in d["metadata_fields"]
            ),
            success=bool(d["success"]),
            subgoals_done=int(d["subgoals_done"]),
            subgoals_total=int(d["subgoals_total"]),
            success_rule=d.get("success_rule", "all"),
            provenance=dict(d.get("provenance", {})),
            totals={k: int(v) for k, v in d.get("totals", {}).items()},
            end_step=int(d["end_step"]) if d.get("end_step") is not None else None,
            wall_clock_us=int(d["wall_clock_us"]) if d.get("wall_clock_us") is not None else None,
            loop_model=d.get("loop_model"),
            continuation=Continuation(int(c["end_step"]), bool(c["success"]), int(c["subgoals_done"]))
            if (c := d.get("continuation")) is not None else None,
        )


DECISION_COLUMNS: tuple[str, ...] = (
    "agent", "agent_idx", "index", "step", "end_step", "plan", "plan_type", "plan_type_id",
    "outcome", "subgoals_completed", "productive", "available",
)
LLM_CALL_COLUMNS: tuple[str, ...] = (
    "agent", "agent_idx", "step", "latency_s", "input_tokens", "output_tokens", "model",
    "plan", "plan_type", "plan_type_id", "decision", "purpose",
)
EVENT_COLUMNS: tuple[str, ...] = ("step", "kind", "agent", "agent_idx", "plan_type", "detail")


@dataclass(frozen=True)
class Episode:
    """One episode: its record and its decisions, LLM calls and environment events.

    ``decisions`` has one row per high-level planning decision, sorted by ``(agent_idx, step,
    index)``, with columns :data:`DECISION_COLUMNS` followed by ``meta.<field>`` for every
    metadata field in ``info.metadata_fields`` order. ``index`` is the decision's position in
    its agent's sequence (0, 1, ...). ``available`` is a list of plan types or null.
    ``productive`` (never null) says whether the plan advanced the task; for a trace that does
    not record it, :func:`default_productive` of the outcome and sub-goals.

    ``llm_calls`` has one row per LLM call, sorted by ``(agent_idx, step)``, with columns
    :data:`LLM_CALL_COLUMNS`; ``decision`` is the ``index`` of the agent's decision the call
    produced, or null (for example a call whose answer was not executed); ``purpose`` (never
    null) is one of ``plan``, ``message``, ``oracle`` (``plan`` for a trace that does not say).

    ``events`` has one row per environment event, sorted by ``step``, with columns
    :data:`EVENT_COLUMNS`; ``agent`` and ``plan_type`` are null when the event is not aimed at
    one agent or one plan type (with a continuation, its events are there too).

    With a continuation (format 1.3, :class:`Continuation`), ``decisions`` and ``llm_calls`` are
    the run within the budget, as a trace without one would hold it, and
    ``continued_decisions``/``continued_calls`` the whole continued run (:func:`split_continuation`).
    """

    info: EpisodeInfo
    decisions: pl.DataFrame
    llm_calls: pl.DataFrame
    events: pl.DataFrame
    path: str | None = None
    continued_decisions: pl.DataFrame | None = None
    """(1.3, with ``info.continuation``) every decision as the continued run recorded it: those of
    ``decisions`` (which is the run within the budget: a plan running at the budget ends there,
    ``canceled``), the plans running at the budget to their true ends, and the decisions past it;
    same columns and order as ``decisions``. None without a continuation."""
    continued_calls: pl.DataFrame | None = None
    """(1.3) every LLM call, the continuation's included (``llm_calls`` holds those before the
    budget); None without a continuation."""

    @property
    def n_decisions(self) -> int:
        return self.decisions.height

    def metadata_array(self, decisions: pl.DataFrame | None = None) -> np.ndarray:
        """Metadata of every decision (of ``decisions``, default :attr:`decisions`) as an
        ``int64`` array ``[n_decisions, n_fields]`` (booleans as 0/1), columns in
        ``info.metadata_fields`` order."""
        d = self.decisions if decisions is None else decisions
        names = [META_PREFIX + f.name for f in self.info.metadata_fields]
        if not names:
            return np.zeros((d.height, 0), dtype=np.int64)
        return (
            d.select([pl.col(n).cast(pl.Int64) for n in names])
            .to_numpy()
            .astype(np.int64, copy=False)
            .reshape(d.height, len(names))
        )

    def agent_decisions(self, agent: str | int) -> pl.DataFrame:
        """The decisions of one agent (by id or index), in order."""
        idx = agent if isinstance(agent, int) else self.info.agent_ids.index(agent)
        return self.decisions.filter(pl.col("agent_idx") == idx)

    def plan_type_sequence(self, agent: str | int) -> list[str]:
        """The plan types one agent executed, in order."""
        return self.agent_decisions(agent)["plan_type"].to_list()


def split_continuation(info: EpisodeInfo, decisions: pl.DataFrame, llm_calls: pl.DataFrame,
                       events: pl.DataFrame, path: str | None = None) -> Episode:
    """The Episode of a file's decisions, calls and events. With ``info.continuation`` they are
    the continued run, and the run within the budget is derived from them by one rule: what
    starts at or after the step budget is the continuation, and a plan running at the budget
    ends there, ``canceled``, having achieved nothing (so it is not productive)."""
    if info.continuation is None:
        return Episode(info, decisions, llm_calls, events, path)
    b = info.step_budget
    over = pl.col("end_step") > b
    within = decisions.filter(pl.col("step") < b).with_columns(
        pl.when(over).then(pl.lit(b, dtype=decisions.schema["end_step"])).otherwise(pl.col("end_step")).alias("end_step"),
        pl.when(over).then(pl.lit("canceled")).otherwise(pl.col("outcome")).cast(decisions.schema["outcome"])
        .alias("outcome"),
        pl.when(over).then(0).otherwise(pl.col("subgoals_completed")).cast(decisions.schema["subgoals_completed"])
        .alias("subgoals_completed"),
        (pl.col("productive") & ~over).alias("productive"),
    )
    return Episode(info, within, llm_calls.filter(pl.col("step") < b), events, path,
                   continued_decisions=decisions, continued_calls=llm_calls)

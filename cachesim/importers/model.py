"""What an importer hands over: decisions and calls read from a log, before they become a trace.

Importers read a log format into :class:`ImportedEpisode` values; :func:`write_episode` turns
one into a validated trace. The split keeps every format's reader free of MCAP, latency rules
and file handling, and keeps those rules in one place so every format states them the same way.

Logs rarely carry a latency per call (the AgenticCache artifact logs tokens per call and one wall
time per episode), so a :class:`LatencyRule` spreads the episode's measured LLM time over its
calls, and says how in the trace's provenance.

Sits on the trace layer: imports :mod:`cachesim.trace` and :mod:`cachesim.errors` only.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cachesim.errors import CachesimError, ConfigError, LogError, TraceError
from cachesim.trace.episode import US_PER_S, EpisodeInfo
from cachesim.trace.summary import summarize
from cachesim.trace.validate import validate_file
from cachesim.trace.writer import TraceWriter

IMPORTER = "cachesim import-log"
"""``provenance.importer`` of every imported trace: what marks a file as safe to overwrite."""


@dataclass
class Decision:
    """One planning decision as read from a log (``step`` and ``end_step`` in env steps)."""

    agent: str
    step: int
    end_step: int
    plan: str
    plan_type: str
    metadata: dict[str, int | bool]
    available: list[str] | None = None
    outcome: str = "completed"
    productive: bool | None = None
    subgoals_completed: int = 0


@dataclass
class Call:
    """One LLM call as read from a log. ``decision`` indexes the agent's decisions (None: it
    produced none); ``latency_s`` is None when the log has no latency (a rule fills it in)."""

    agent: str
    step: int
    input_tokens: int
    output_tokens: int
    model: str
    plan: str
    plan_type: str | None = None
    decision: int | None = None
    purpose: str = "plan"
    latency_s: float | None = None


@dataclass
class ImportedEpisode:
    """One episode read from a log. ``calls`` are in the order the synchronous loop issued
    them; ``wall_s`` is the measured episode wall time (seconds, None if not logged) and
    ``wall_from`` the ``(file, field)`` it came from; ``assumptions`` lists, in words, every
    value the log did not have; ``sources`` the files read."""

    info: EpisodeInfo
    decisions: list[Decision]
    calls: list[Call]
    sources: list[str]
    format: str
    wall_s: float | None = None
    wall_from: tuple[str, str] | None = None
    assumptions: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class LatencyRule:
    """How an episode's measured LLM time is spread over its calls when the log has no per-call
    latency: the LLM time is ``wall_s - end_step x seconds_per_step`` (the synchronous loop's
    clock, ``traces/FORMAT.md`` Time), split in proportion to a weight per call, in whole
    microseconds (largest remainder), so the trace's ``wall_clock_us`` equals the measured wall
    time. Weights: ``output-tokens`` (the default: decoding dominates a reasoning model's
    latency), ``equal``, or ``ttft+tpot`` (``ttft + tpot x output tokens``, the user's own
    delay model; its scale is set by the measured time, its shape by the two numbers)."""

    name: str = "output-tokens"
    ttft_s: float = 0.0
    tpot_s: float = 0.0

    NAMES = ("output-tokens", "equal", "ttft+tpot")

    @classmethod
    def parse(cls, spec: str) -> LatencyRule:
        """``output-tokens``, ``equal`` or ``ttft+tpot:ttft=SECONDS,tpot=SECONDS``."""
        name, _, opts = spec.partition(":")
        if name not in cls.NAMES:
            raise ConfigError(f"--latency must be one of {cls.NAMES}; got {spec!r}")
        if name != "ttft+tpot":
            if opts:
                raise ConfigError(f"--latency {name} takes no options; got {spec!r}")
            return cls(name)
        knobs: dict[str, float] = {}
        for part in filter(None, opts.split(",")):
            key, sep, value = part.partition("=")
            try:
                knobs[key] = float(value)
            except ValueError:
                sep = ""
            if not sep or key not in ("ttft", "tpot") or knobs[key] < 0:
                raise ConfigError(f"--latency ttft+tpot expects ttft=SECONDS,tpot=SECONDS (>= 0); got {spec!r}")
        if set(knobs) != {"ttft", "tpot"}:
            raise ConfigError(f"--latency ttft+tpot needs both ttft= and tpot=; got {spec!r}")
        return cls(name, knobs["ttft"], knobs["tpot"])

    def describe(self) -> str:
        if self.name == "ttft+tpot":
            return f"ttft+tpot (ttft {self.ttft_s:g} s, tpot {self.tpot_s:g} s per output token)"
        return self.name

    def weights(self, calls: Sequence[Call]) -> list[float]:
        if self.name == "equal":
            w = [1.0] * len(calls)
        elif self.name == "output-tokens":
            w = [float(c.output_tokens) for c in calls]
        else:
            w = [self.ttft_s + self.tpot_s * c.output_tokens for c in calls]
        return w if sum(w) > 0 else [1.0] * len(calls)


def spread_us(total_us: int, weights: Sequence[float]) -> list[int]:
    """``total_us`` split in proportion to ``weights`` into integers that sum to it exactly
    (largest remainder, ties to the earlier call)."""
    total_w = sum(weights)
    exact = [total_us * w / total_w for w in weights]
    parts = [int(x) for x in exact]
    order = sorted(range(len(weights)), key=lambda i: (-(exact[i] - parts[i]), i))
    for i in order[: total_us - sum(parts)]:
        parts[i] += 1
    return parts


def assign_latencies(ep: ImportedEpisode, rule: LatencyRule) -> ImportedEpisode:
    """``ep`` with every call's latency filled in by ``rule`` (calls that have one keep it, and
    are taken off the measured time first); the rule is added to the assumptions."""
    missing = [c for c in ep.calls if c.latency_s is None]
    if not missing:
        return ep
    path, key = ep.wall_from or (ep.sources[0], None)
    if ep.wall_s is None:
        raise LogError(path, None, key, "no call latency and no episode wall time; cannot place the calls in time")
    sps_us = round(ep.info.seconds_per_step * US_PER_S)
    end = ep.info.end_step or 0
    known_us = sum(round(c.latency_s * US_PER_S) for c in ep.calls if c.latency_s is not None)
    llm_us = round(ep.wall_s * US_PER_S) - end * sps_us - known_us
    if llm_us < 0:
        raise LogError(path, None, key,
                       f"measured wall time {ep.wall_s:g} s is less than the environment time "
                       f"({end} steps x {ep.info.seconds_per_step:g} s per step); give a smaller "
                       f"--seconds-per-step")
    for c, us in zip(missing, spread_us(llm_us, rule.weights(missing)), strict=True):
        c.latency_s = us / US_PER_S
    ep.assumptions.append(
        f"no per-call latency in the log: the measured wall time {ep.wall_s:g} s minus "
        f"{end} steps x {ep.info.seconds_per_step:g} s of environment time is spread over the "
        f"{len(missing)} calls by {rule.describe()}, so the trace's sync wall clock equals the measured one")
    return ep


def _times(ep: ImportedEpisode) -> tuple[list[float], dict[tuple[str, int], float]]:
    """Wall-clock ``log_time`` (seconds) of each call and decision under the synchronous serial
    loop: environment time ``step x seconds_per_step`` plus every earlier call's latency; a
    decision is at the end of the last call linked to it, else where its step begins."""
    sps = ep.info.seconds_per_step
    order = sorted(range(len(ep.calls)), key=lambda i: (ep.calls[i].step, i))
    call_t = [0.0] * len(ep.calls)
    waited = 0.0
    for i in order:
        c = ep.calls[i]
        call_t[i] = c.step * sps + waited
        waited += c.latency_s or 0.0
    dec_t: dict[tuple[str, int], float] = {}
    for i, c in enumerate(ep.calls):
        if c.decision is not None:
            key = (c.agent, c.decision)
            dec_t[key] = max(dec_t.get(key, 0.0), call_t[i] + (c.latency_s or 0.0))
    return call_t, dec_t


def _check_target(path: Path) -> None:
    if not path.exists():
        return
    try:
        importer = summarize(str(path)).info.provenance.get("importer")
    except CachesimError:
        importer = None
    if importer != IMPORTER:
        raise TraceError(str(path), "", "exists and is not an earlier import; not overwritten")


def write_episode(ep: ImportedEpisode, out_dir: str | os.PathLike[str], rule: LatencyRule) -> Path:
    """Write ``ep`` as ``OUT_DIR/<episode_id>.mcap``: written under a temporary name, checked
    with ``cachesim validate``'s rules, then renamed, so the final name only ever holds a whole,
    valid trace; an existing file is replaced only if it is an earlier import. Returns the path."""
    ep = assign_latencies(ep, rule)
    path = Path(out_dir) / f"{ep.info.episode_id}.mcap"
    _check_target(path)
    provenance: dict[str, Any] = {"source": ep.sources[0], **ep.info.provenance, "importer": IMPORTER,
                                  "format": ep.format, "files": list(ep.sources),
                                  "assumptions": list(ep.assumptions)}
    info = replace(ep.info, provenance=provenance)
    call_t, dec_t = _times(ep)
    staged = path.with_name(f".{path.name}.import")
    with TraceWriter(staged, info) as w:
        index = {a: 0 for a in info.agent_ids}
        for d in sorted(ep.decisions, key=lambda d: info.agent_ids.index(d.agent)):
            i = index[d.agent]
            index[d.agent] += 1
            w.decision(d.agent, step=d.step, end_step=d.end_step, plan=d.plan, plan_type=d.plan_type,
                       metadata=d.metadata, outcome=d.outcome, subgoals_completed=d.subgoals_completed,
                       available=d.available, productive=d.productive,
                       time_s=dec_t.get((d.agent, i), d.step * info.seconds_per_step))
        for c, t in zip(ep.calls, call_t, strict=True):
            w.llm_call(c.agent, step=c.step, latency_s=c.latency_s or 0.0, input_tokens=c.input_tokens,
                       output_tokens=c.output_tokens, model=c.model, plan=c.plan, plan_type=c.plan_type,
                       decision=c.decision, purpose=c.purpose, time_s=t)
        w.finish(success=info.success, subgoals_done=info.subgoals_done, end_step=info.end_step)
    problems = validate_file(str(staged))
    if problems:
        staged.unlink()
        raise TraceError(str(path), "", f"the import broke the format's rules (an importer bug): {problems[0]}")
    os.replace(staged, path)
    return path


@dataclass
class Found:
    """What an importer found in one source folder or file: its format, a one-line description
    (``summary``) and one item per episode, read or refused (a :class:`LogError` for an episode
    whose log cannot be understood, so the others are still written)."""

    source: str
    format: str
    summary: str
    episodes: list[ImportedEpisode | CachesimError]

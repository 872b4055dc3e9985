"""Record an episode to a v1 MCAP trace from a live agent loop (or a generator).

    with TraceWriter("ep0.mcap", info) as w:
        w.begin_plan("alice", step=0, plan="explore <room 1>", plan_type="explore", metadata={...})
        w.llm_call("alice", step=0, latency_s=12.3, input_tokens=2100, output_tokens=80,
                   model="gpt-5", plan="explore <room 1>")
        ...
        w.end_plan("alice", end_step=90, outcome="completed", subgoals_completed=0)
        w.finish(success=True, subgoals_done=10)

The file is written to a temporary name beside the target and renamed on a clean close, so a
crash never leaves a half-written file under the final name.
"""

from __future__ import annotations

import math
import numbers
import os
import tempfile
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.writer import CompressionType, IndexType, Writer

from cachesim.argcheck import expect, expect_path
from cachesim.errors import TraceError
from cachesim.trace import schema as S
from cachesim.trace.episode import OUTCOMES, US_PER_S, Continuation, EpisodeInfo

_NS = 1_000_000_000


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _integer(path: Path, where: str, name: str, value: Any) -> int:
    """``value`` as an int when it is an integer (an integral float too); anything else is
    refused rather than truncated (``int(2.7)`` is 2)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or (
            not isinstance(value, numbers.Integral) and not float(value).is_integer()):
        raise TraceError(str(path), where, f"{name} must be an integer; got {value!r}")
    return int(value)


class TraceWriter:
    """Writes one episode; a context manager that commits the file only on a clean exit.

    ``info`` carries the episode record; ``success`` and the sub-goal counts may be filled
    in at the end with :meth:`finish`. ``chunk_size`` is the MCAP chunk size in bytes.
    """

    def __init__(self, path: str | os.PathLike[str], info: EpisodeInfo, *, chunk_size: int = 256 * 1024,
                 overwrite: bool = True) -> None:
        self.path = Path(expect_path("path", path))
        expect("info", info, EpisodeInfo, "an EpisodeInfo")
        if self.path.exists() and not overwrite:
            raise TraceError(str(self.path), "", "file exists and overwrite=False")
        self.info = info
        self._plan_types = set(info.plan_types)
        self._fields = {f.name: f for f in info.metadata_fields}
        self._agents = set(info.agent_ids)
        self._open: dict[str, dict[str, Any]] = {}
        self._index: dict[str, int] = {a: 0 for a in info.agent_ids}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._totals = {"decisions": 0, "llm_calls": 0, "input_tokens": 0, "output_tokens": 0, "events": 0}
        self._finished: dict[str, Any] | None = None
        self._latency_us = 0
        self._latency_in_budget_us = 0
        self._last_end = 0
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._tmp = Path(tmp)
        self._stream = os.fdopen(fd, "wb")
        # Only the index groups the file has: a trace holds no attachments, and asking mcap for
        # all of them writes a summary offset to an attachment index group that is never there
        # (pymcap-cli doctor: SUMMARY_OFFSET_WITHOUT_GROUP). The episode record is a metadata
        # record, always written by close().
        self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                            index_types=IndexType.CHUNK | IndexType.MESSAGE | IndexType.METADATA,
                            enable_data_crcs=True)
        self._mcap.start(profile=S.PROFILE, library="cachesim")
        self._schemas = {
            name: self._mcap.register_schema(name=name, encoding="jsonschema", data=S.schema_bytes(sch))
            for name, sch in ((S.DECISION_SCHEMA_NAME, S.DECISION_SCHEMA),
                              (S.LLM_CALL_SCHEMA_NAME, S.LLM_CALL_SCHEMA),
                              (S.EVENT_SCHEMA_NAME, S.EVENT_SCHEMA))
        }
        for agent in info.agent_ids:
            self._channel(S.DECISION_TOPIC.format(agent=agent), S.DECISION_SCHEMA_NAME)
        for agent in info.agent_ids:
            self._channel(S.LLM_CALL_TOPIC.format(agent=agent), S.LLM_CALL_SCHEMA_NAME)
        self._channel(S.EVENT_TOPIC, S.EVENT_SCHEMA_NAME)

    # -- recording -------------------------------------------------------------------------

    def begin_plan(self, agent: str, *, step: int, plan: str, plan_type: str,
                   metadata: dict[str, int | bool], available: list[str] | None = None,
                   time_s: float | None = None) -> int:
        """Record that ``agent`` chose ``plan`` at ``step``; returns the decision's index.

        The message is written when the plan ends (:meth:`end_plan`, or :meth:`finish`, which
        cancels plans still running). An agent has at most one running plan.
        """
        self._check_agent(agent)
        if agent in self._open:
            raise TraceError(str(self.path), f"agent {agent!r}", "begin_plan while a plan is running; call end_plan first")
        index = self._index[agent]
        self._open[agent] = {
            "agent": agent, "index": index, "step": _integer(self.path, f"agent {agent!r}", "step", step),
            "plan": plan, "plan_type": plan_type,
            "metadata": dict(metadata), "available": list(available) if available is not None else None,
            "_time_s": time_s,
        }
        self._index[agent] = index + 1
        return index

    def end_plan(self, agent: str, *, end_step: int, outcome: str = "completed",
                 subgoals_completed: int = 0, productive: bool | None = None) -> None:
        """Record how ``agent``'s running plan ended, and write its decision message.

        ``productive`` (format 1.1) says whether the plan advanced the task; None leaves it out,
        and readers then take :func:`~cachesim.trace.episode.default_productive`."""
        self._check_agent(agent)
        rec = self._open.pop(agent, None)
        if rec is None:
            raise TraceError(str(self.path), f"agent {agent!r}", "end_plan without a running plan")
        time_s = rec.pop("_time_s")
        where = f"decision {rec['index']} of {agent!r}"
        rec.update(end_step=_integer(self.path, where, "end_step", end_step), outcome=outcome,
                   subgoals_completed=_integer(self.path, where, "subgoals_completed", subgoals_completed))
        if productive is not None:
            rec["productive"] = bool(productive)
        self._write_decision(rec, time_s)

    def decision(self, agent: str, *, step: int, end_step: int, plan: str, plan_type: str,
                 metadata: dict[str, int | bool], outcome: str = "completed", subgoals_completed: int = 0,
                 available: list[str] | None = None, time_s: float | None = None,
                 productive: bool | None = None) -> int:
        """Record a whole decision at once (for generators and importers); returns its index."""
        index = self.begin_plan(agent, step=step, plan=plan, plan_type=plan_type, metadata=metadata,
                                available=available, time_s=time_s)
        self.end_plan(agent, end_step=end_step, outcome=outcome, subgoals_completed=subgoals_completed,
                      productive=productive)
        return index

    def llm_call(self, agent: str, *, step: int, latency_s: float, input_tokens: int, output_tokens: int,
                 model: str, plan: str, plan_type: str | None = None, decision: int | None = None,
                 time_s: float | None = None, purpose: str | None = None) -> None:
        """Record one planner LLM call issued at ``step`` that answered ``plan``.

        ``decision`` links the call to the index of the decision it produced; by default, the
        agent's running plan if its text is ``plan``. ``purpose`` (format 1.1): ``plan``
        (the default when left out), ``message`` or ``oracle``.
        """
        self._check_agent(agent)
        where = f"llm call of {agent!r} at step {step}"
        step, input_tokens, output_tokens = (_integer(self.path, where, name, v) for name, v in
                                             (("step", step), ("input_tokens", input_tokens),
                                              ("output_tokens", output_tokens)))
        if not (isinstance(latency_s, int | float) and math.isfinite(latency_s) and latency_s >= 0):
            raise TraceError(str(self.path), f"llm call of {agent!r} at step {step}", f"latency_s must be finite and >= 0; got {latency_s!r}")
        if min(input_tokens, output_tokens) < 0:
            raise TraceError(str(self.path), f"llm call of {agent!r} at step {step}", "token counts must be >= 0")
        if decision is None and agent in self._open and self._open[agent]["plan"] == plan:
            decision = self._open[agent]["index"]
        if plan_type is None and agent in self._open and self._open[agent]["plan"] == plan:
            plan_type = self._open[agent]["plan_type"]
        if purpose is not None and purpose not in S.CALL_PURPOSES:
            raise TraceError(str(self.path), f"llm call of {agent!r} at step {step}", f"purpose must be one of {S.CALL_PURPOSES}; got {purpose!r}")
        msg = {"agent": agent, "step": int(step), "latency_s": float(latency_s), "input_tokens": int(input_tokens),
               "output_tokens": int(output_tokens), "model": model, "plan": plan, "plan_type": plan_type,
               "decision": decision}
        if purpose is not None:
            msg["purpose"] = purpose
        lat_us = round(float(latency_s) * US_PER_S)
        self._latency_us += lat_us
        if step < self.info.step_budget:
            self._latency_in_budget_us += lat_us
        self._last_end = max(self._last_end, int(step))
        self._totals["llm_calls"] += 1
        self._totals["input_tokens"] += int(input_tokens)
        self._totals["output_tokens"] += int(output_tokens)
        self._write(S.LLM_CALL_TOPIC.format(agent=agent), msg, self._time(step, time_s))

    def event(self, *, step: int, kind: str, agent: str | None = None, plan_type: str | None = None,
              detail: str | None = None, time_s: float | None = None) -> None:
        """Record an environment event (e.g. another agent took the target) at ``step``."""
        self._check_open()
        if agent is not None:
            self._check_agent(agent)
        step = _integer(self.path, f"event at step {step}", "step", step)
        self._totals["events"] += 1
        msg = {"step": int(step), "kind": kind, "agent": agent, "plan_type": plan_type, "detail": detail}
        self._write(S.EVENT_TOPIC, msg, self._time(step, time_s))

    def finish(self, *, success: bool | None = None, subgoals_done: int | None = None,
               subgoals_total: int | None = None, end_step: int | None = None,
               continuation: Continuation | None = None) -> None:
        """Fill in the outcome; plans still running are ended as ``canceled`` at ``end_step``
        (default: the step budget; with a continuation, its end). Written on close, with the
        episode's ``end_step`` (default: the last plan end or call step) and its sync
        ``wall_clock_us`` (format 1.1): ``end_step x round(seconds_per_step x 1e6)`` plus every
        call's ``round(latency_s x 1e6)`` (with a continuation, every call before the budget).
        ``continuation`` (format 1.3): the messages at or past the budget are the planner's run
        continued past it (an episode that ran out of budget, ``end_step`` the budget)."""
        self._check_open()
        if continuation is not None and (success or end_step != self.info.step_budget):
            raise TraceError(str(self.path), "episode record",
                             "a continuation belongs to an episode that failed at its step budget "
                             f"(success false, end_step {self.info.step_budget}); got success {success!r}, "
                             f"end_step {end_step!r}")
        for agent in list(self._open):
            stop = continuation.end_step if continuation is not None else end_step
            last = max(self._open[agent]["step"], stop if stop is not None else self.info.step_budget)
            self.end_plan(agent, end_step=last, outcome="canceled")
        self._finished = {k: v for k, v in (("success", success), ("subgoals_done", subgoals_done),
                                            ("subgoals_total", subgoals_total), ("end_step", end_step),
                                            ("continuation", continuation))
                          if v is not None}

    # -- lifecycle --------------------------------------------------------------------------

    def close(self) -> Path:
        """Write the episode record and summary, then move the file to its final name."""
        if self._closed:
            return self.path
        if self._finished is None or self._open:
            self.finish()
        info = replace(self.info, **(self._finished or {}), totals=dict(self._totals))
        end = info.end_step if info.end_step is not None else self._last_end
        info = replace(info, end_step=end,
                       wall_clock_us=end * round(info.seconds_per_step * US_PER_S)
                       + (self._latency_in_budget_us if info.continuation is not None else self._latency_us))
        record = info.to_json()
        self._mcap.add_metadata(S.EPISODE_METADATA, {"format_version": info.format_version,
                                                     "episode": S.encode(record).decode()})
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._closed = True
        try:
            self._check_written()
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        os.chmod(self._tmp, 0o666 & ~_umask())
        os.replace(self._tmp, self.path)
        return self.path

    def _check_written(self) -> None:
        """Read the file back under the format's rules (:mod:`cachesim.trace.rules`, what every
        reader enforces): the writer never leaves a file that ``validate`` rejects, whatever it
        was given (steps going back, plans past the budget, repeated metadata fields, ...)."""
        from cachesim.trace.reader import read_episode

        try:
            read_episode(self._tmp)
        except TraceError as exc:
            raise TraceError(str(self.path), exc.record, f"not written: the data given breaks the format: {exc.message}") from None

    def abort(self) -> None:
        """Drop the temporary file; nothing appears under the final name."""
        if self._closed:
            return
        self._closed = True
        try:
            self._stream.close()
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- internals --------------------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str) -> int:
        cid = self._mcap.register_channel(topic=topic, message_encoding="json",
                                          schema_id=self._schemas[schema_name])
        self._channels[topic] = cid
        self._seq[cid] = 0
        return cid

    def _check_open(self) -> None:
        if self._closed:
            raise TraceError(str(self.path), "", "the writer is closed: nothing more can be recorded in this file")

    def _check_agent(self, agent: str) -> None:
        self._check_open()
        if agent not in self._agents:
            raise TraceError(str(self.path), f"agent {agent!r}", f"unknown agent; the episode has {sorted(self._agents)}")

    def _time(self, step: int, time_s: float | None) -> int:
        t = step * self.info.seconds_per_step if time_s is None else time_s
        return int(round(t * _NS))

    def _write_decision(self, rec: dict[str, Any], time_s: float | None) -> None:
        where = f"decision {rec['index']} of {rec['agent']!r}"
        if rec["plan_type"] not in self._plan_types:
            raise TraceError(str(self.path), where, f"plan type {rec['plan_type']!r} is not in the episode's plan_types")
        if rec["outcome"] not in OUTCOMES:
            raise TraceError(str(self.path), where, f"outcome must be one of {OUTCOMES}; got {rec['outcome']!r}")
        if rec["end_step"] < rec["step"]:
            raise TraceError(str(self.path), where, f"end_step {rec['end_step']} < step {rec['step']}")
        unknown = set(rec["metadata"]) - set(self._fields)
        missing = set(self._fields) - set(rec["metadata"])
        if unknown or missing:
            raise TraceError(str(self.path), where, f"metadata fields differ from the episode's: unknown {sorted(unknown)}, missing {sorted(missing)}")
        if rec.get("productive") is True and rec["outcome"] == "failed":
            raise TraceError(str(self.path), where, "a failed plan cannot be productive")
        if rec.get("productive") is False and rec["subgoals_completed"] > 0:
            raise TraceError(str(self.path), where, "a plan that completed sub-goals is productive")
        rec["metadata"] = {k: (bool(v) if self._fields[k].type == "bool" else _integer(self.path, where, f"metadata {k!r}", v))
                           for k, v in rec["metadata"].items()}
        self._last_end = max(self._last_end, rec["end_step"])
        self._totals["decisions"] += 1
        self._write(S.DECISION_TOPIC.format(agent=rec["agent"]), rec, self._time(rec["step"], time_s))

    def _write(self, topic: str, msg: dict[str, Any], log_time: int) -> None:
        cid = self._channels[topic]
        seq = self._seq[cid]
        self._seq[cid] = seq + 1
        self._mcap.add_message(channel_id=cid, log_time=log_time, data=S.encode(msg),
                               publish_time=log_time, sequence=seq)

"""OpenTelemetry GenAI spans in OTLP JSON (what a collector's ``file`` exporter writes).

An agent instrumented with OpenTelemetry exports each LLM call as a span with the GenAI
semantic-convention attributes (``gen_ai.request.model``, ``gen_ai.usage.input_tokens``,
``gen_ai.usage.output_tokens``) and its start and end times, so calls come with a measured
latency. Decisions are the spans of a configurable name (default ``decision``), with the plan,
plan type, step and agent in configurable attributes; an LLM span below a decision span (by
parent links) is that decision's call. One OTel trace is one episode unless an attribute names
the episode. Settings come from the ``[otel]``, ``[metadata]`` and ``[episode]`` sections of the
``--map`` file (``docs/import.md``), every one optional.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any

from cachesim.errors import CachesimError, ConfigError, LogError
from cachesim.importers.model import Call, Decision, Found, ImportedEpisode
from cachesim.trace.episode import Agent, EpisodeInfo, FieldSpec

FORMAT = "otel"

DEFAULTS: dict[str, str] = {
    "decision_span": "decision",
    "plan_attribute": "decision.plan",
    "plan_type_attribute": "decision.plan_type",
    "step_attribute": "decision.step",
    "agent_attribute": "gen_ai.agent.name",
    "episode_attribute": "",
    "success_attribute": "episode.success",
    "outcome_attribute": "decision.outcome",
}
"""``[otel]`` keys and their defaults (an empty ``episode_attribute``: the OTel trace id)."""

_NS = 1_000_000_000


def load_settings(path: Path | None) -> tuple[dict[str, str], dict[str, str], dict[str, Any]]:
    """``([otel] settings, [metadata] fields, [episode] constants)`` of the mapping, or defaults."""
    if path is None:
        return dict(DEFAULTS), {}, {}
    try:
        m = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read as TOML: {exc}") from None
    otel = m.get("otel", {})
    bad = set(otel) - set(DEFAULTS)
    if bad:
        raise ConfigError(f"{path}: [otel] has unknown keys {sorted(bad)}; valid: {', '.join(DEFAULTS)}")
    meta = m.get("metadata", {})
    for name, kind in meta.items():
        if kind not in ("int", "bool"):
            raise ConfigError(f"{path}: [metadata] {name} must be 'int' or 'bool'; got {kind!r}")
    return {**DEFAULTS, **otel}, meta, m.get("episode", {})


def _any_value(v: dict[str, Any]) -> Any:
    """An OTLP ``AnyValue`` as Python (``intValue`` is a string in OTLP JSON)."""
    if "intValue" in v:
        return int(v["intValue"])
    for key in ("stringValue", "boolValue", "doubleValue"):
        if key in v:
            return v[key]
    if "arrayValue" in v:
        return [_any_value(x) for x in v["arrayValue"].get("values", [])]
    return None


def _attrs(items: list[dict[str, Any]]) -> dict[str, Any]:
    return {a["key"]: _any_value(a.get("value", {})) for a in items}


def is_otlp(path: Path) -> bool:
    """Whether ``path`` is OTLP JSON: its first line is an object with ``resourceSpans``."""
    if path.suffix not in (".json", ".jsonl"):
        return False
    try:
        with path.open(encoding="utf-8") as f:
            head = f.read(4096)
    except OSError:
        return False
    return '"resourceSpans"' in head


def _spans(path: Path) -> list[dict[str, Any]]:
    """Every span of the file (one ExportTraceServiceRequest per line, or one for the whole
    file), flattened, with its resource's attributes and the line it came from."""
    text = path.read_text(encoding="utf-8")
    docs: list[tuple[int, Any]] = []
    try:
        docs = [(1, json.loads(text))]
    except json.JSONDecodeError:
        for n, line in enumerate(text.splitlines(), 1):
            if line.strip():
                try:
                    docs.append((n, json.loads(line)))
                except json.JSONDecodeError as exc:
                    raise LogError(str(path), n, None, f"not JSON: {exc.msg}") from None
    out = []
    for n, doc in docs:
        for ri, rs in enumerate(doc.get("resourceSpans", []) if isinstance(doc, dict) else []):
            res = _attrs(rs.get("resource", {}).get("attributes", []))
            for si, ss in enumerate(rs.get("scopeSpans", [])):
                for pi, sp in enumerate(ss.get("spans", [])):
                    where = f"resourceSpans[{ri}].scopeSpans[{si}].spans[{pi}]"
                    for key in ("spanId", "name", "startTimeUnixNano", "endTimeUnixNano"):
                        if key not in sp:
                            raise LogError(str(path), n, f"{where}.{key}", "missing")
                    out.append({"line": n, "where": where, "id": sp["spanId"], "parent": sp.get("parentSpanId") or None,
                                "trace": sp.get("traceId", ""), "name": sp["name"], "start": int(sp["startTimeUnixNano"]),
                                "end": int(sp["endTimeUnixNano"]), "attrs": _attrs(sp.get("attributes", [])),
                                "resource": res})
    return out


def _is_llm(span: dict[str, Any]) -> bool:
    a = span["attrs"]
    return "gen_ai.usage.input_tokens" in a or "gen_ai.request.model" in a


def read_otlp(path: Path, mapping: Path | None, seconds_per_step: float | None) -> Found:
    """Every episode of one OTLP JSON file."""
    cfg, meta_spec, const = load_settings(mapping)
    spans = _spans(path)
    attr = cfg["episode_attribute"]
    trace_ep = {s["trace"]: s["attrs"][attr] for s in spans if attr and attr in s["attrs"]}
    by_ep: dict[str, list[dict[str, Any]]] = {}
    for s in spans:  # a span without the episode attribute joins the episode of its OTel trace
        key = s["attrs"].get(attr, trace_ep.get(s["trace"], s["trace"])) if attr else s["trace"]
        by_ep.setdefault(str(key), []).append(s)
    sps = seconds_per_step or float(const.get("seconds_per_step", 1.0))
    episodes: list[ImportedEpisode | CachesimError] = []
    for ep, group in by_ep.items():
        try:
            episodes.append(_episode(path, mapping, cfg, meta_spec, const, ep, group, sps,
                                     seconds_per_step is None and "seconds_per_step" not in const))
        except CachesimError as exc:
            episodes.append(exc)
    n_llm = sum(1 for s in spans if _is_llm(s))
    return Found(str(path), FORMAT, f"OTLP JSON, {len(spans)} spans ({n_llm} GenAI calls), {len(by_ep)} episodes",
                 episodes)


def _attr(path: Path, s: dict[str, Any], key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
    if key not in s["attrs"]:
        if default is not ...:
            return default
        raise LogError(str(path), s["line"], f"{s['where']}.attributes[{key}]", f"missing on span {s['name']!r}")
    v = s["attrs"][key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(v, kinds) or (isinstance(v, bool) and bool not in kinds):
        raise LogError(str(path), s["line"], f"{s['where']}.attributes[{key}]",
                       f"expected {' or '.join(k.__name__ for k in kinds)}; got {v!r}")
    return v


def _episode(path: Path, mapping: Path | None, cfg: dict[str, str], meta_spec: dict[str, str],
             const: dict[str, Any], ep: str, spans: list[dict[str, Any]], sps: float,
             sps_assumed: bool) -> ImportedEpisode:
    spans = sorted(spans, key=lambda s: (s["start"], s["line"]))
    t0 = spans[0]["start"]
    by_id = {s["id"]: s for s in spans}
    assumptions = [f"one OTel {'trace' if not cfg['episode_attribute'] else cfg['episode_attribute']!r} "
                   "per episode; call latency = the LLM span's end minus its start"]

    def agent_of(s: dict[str, Any]) -> str:
        name = s["attrs"].get(cfg["agent_attribute"]) or s["resource"].get("service.name") or "agent"
        return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name))

    decisions: dict[str, list[Decision]] = {}
    span_decision: dict[str, tuple[str, int]] = {}
    time_steps = False
    for s in spans:
        if s["name"] != cfg["decision_span"]:
            continue
        if cfg["step_attribute"] in s["attrs"]:
            step = _attr(path, s, cfg["step_attribute"], int)
        else:
            step, time_steps = (s["start"] - t0) // round(sps * _NS), True
        plan = _attr(path, s, cfg["plan_attribute"], str)
        kind = _attr(path, s, cfg["plan_type_attribute"], str, plan.split()[0] if plan.split() else "none")
        meta = {n: (bool if t == "bool" else int)(_attr(path, s, n, (bool,) if t == "bool" else (int,)))
                for n, t in meta_spec.items()}
        outcome = _attr(path, s, cfg["outcome_attribute"], str, "completed")
        agent = agent_of(s)
        span_decision[s["id"]] = (agent, len(decisions.setdefault(agent, [])))
        decisions[agent].append(Decision(agent, step, step, plan, kind, meta, outcome=outcome,
                                         productive=False if outcome == "failed" else None))
    if not any(cfg["plan_type_attribute"] in s["attrs"] for s in spans):
        assumptions.append(f"no {cfg['plan_type_attribute']!r} attribute: plan type = the plan's first word")
    if time_steps:
        assumptions.append(f"no {cfg['step_attribute']!r} attribute: step = time since the episode's first span "
                           f"// seconds_per_step")
    for decs in decisions.values():
        for k, d in enumerate(decs):
            d.end_step = decs[k + 1].step if k + 1 < len(decs) else d.step
    calls: list[Call] = []
    for s in spans:
        if not _is_llm(s):
            continue
        link, p = None, s["parent"]
        while p is not None and p in by_id and link is None:
            link, p = span_decision.get(p), by_id[p]["parent"]
        agent, index = link if link else (agent_of(s), None)
        step = decisions[agent][index].step if link else (s["start"] - t0) // round(sps * _NS)
        model = _attr(path, s, "gen_ai.response.model", str, None) or _attr(path, s, "gen_ai.request.model", str, "unknown")
        plan = decisions[agent][index].plan if link else s["name"]
        calls.append(Call(agent, int(step), _attr(path, s, "gen_ai.usage.input_tokens", int, 0),
                          _attr(path, s, "gen_ai.usage.output_tokens", int, 0), model, plan,
                          decisions[agent][index].plan_type if link else None, index, "plan",
                          latency_s=(s["end"] - s["start"]) / _NS))
        if agent not in decisions:
            decisions[agent] = []
    unlinked = sum(1 for c in calls if c.decision is None)
    if unlinked:
        assumptions.append(f"{unlinked} LLM spans have no {cfg['decision_span']!r} ancestor: calls that produced "
                           "no decision, at the step of their start time")
    success_spans = [s for s in spans if cfg["success_attribute"] in s["attrs"]]
    success = bool(_attr(path, success_spans[-1], cfg["success_attribute"], bool)) if success_spans else False
    if not success_spans:
        assumptions.append(f"no {cfg['success_attribute']!r} attribute: the episode is taken as failed")
    all_decs = [d for ds in decisions.values() for d in ds]
    end = max([d.end_step for d in all_decs] + [c.step for c in calls] + [0])
    budget = int(const.get("step_budget", max(end, 1)))
    if "step_budget" not in const:
        assumptions.append(f"no step_budget in [episode]: the last step, {budget}")
    if sps_assumed:
        assumptions.append(f"seconds_per_step {sps:g} (not in the mapping; --seconds-per-step sets it)")
    benchmark = str(const.get("benchmark", "custom"))
    model = str(const.get("planner_model", calls[0].model if calls else "unknown"))
    info = EpisodeInfo(
        benchmark=benchmark, episode_id=re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{benchmark}-{ep}"), planner_model=model,
        agents=tuple(Agent(a, str(const.get("role", "agent"))) for a in decisions), step_budget=budget,
        seconds_per_step=sps, plan_types=tuple(dict.fromkeys(d.plan_type for d in all_decs)) or ("none",),
        metadata_fields=tuple(FieldSpec(n, t, 2 if t == "int" else 1) for n, t in meta_spec.items()),
        success=success, subgoals_done=int(success), subgoals_total=1, end_step=end,
        loop_model=const.get("loop_model"), provenance={"source": str(path), "episode": ep})
    calls.sort(key=lambda c: c.step)
    return ImportedEpisode(info, all_decs, calls, [str(path)] + ([str(mapping)] if mapping else []), FORMAT,
                           assumptions=assumptions)

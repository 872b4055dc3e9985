"""A generic decision log (JSONL, CSV or Parquet, read with polars) and its TOML column mapping.

One row per decision; the row may also carry the LLM call that produced it (tokens, latency,
model). The mapping (``docs/import.md`` has the template) names the columns, gives the episode
constants the log does not hold, and says how a plan type is derived when no column has it. The
format exists so that an agent instrumented the usual way (a row per step in a log file) can be
replayed without writing a converter.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import polars as pl

from cachesim.errors import CachesimError, ConfigError, LogError
from cachesim.importers.model import Call, Decision, Found, ImportedEpisode
from cachesim.trace.episode import OUTCOMES, Agent, EpisodeInfo, FieldSpec
from cachesim.trace.schema import LOOP_MODELS

FORMAT = "decision-log"
SUFFIXES = (".jsonl", ".ndjson", ".csv", ".parquet")

COLUMN_KEYS = ("episode", "agent", "step", "time_s", "end_step", "plan", "plan_type", "outcome", "success",
               "latency_s", "input_tokens", "output_tokens", "model", "wall_time_s")
REQUIRED = ("episode", "agent", "plan")
EPISODE_KEYS = ("benchmark", "planner_model", "step_budget", "seconds_per_step", "loop_model", "role")


def load_mapping(path: Path) -> dict[str, Any]:
    """The mapping file, checked: unknown keys and missing required ones name the key."""
    try:
        m = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not TOML: {exc}") from None
    for section, keys in (("columns", COLUMN_KEYS), ("episode", EPISODE_KEYS), ("plan_type", ("rule", "pattern"))):
        bad = set(m.get(section, {})) - set(keys)
        if bad:
            raise ConfigError(f"{path}: [{section}] has unknown keys {sorted(bad)}; valid: {', '.join(keys)}")
    cols = m.get("columns", {})
    for key in REQUIRED:
        if key not in cols:
            raise ConfigError(f"{path}: [columns] needs {key!r}")
    if "step" not in cols and "time_s" not in cols:
        raise ConfigError(f"{path}: [columns] needs 'step' or 'time_s'")
    if "plan_type" not in cols and "rule" not in m.get("plan_type", {}):
        raise ConfigError(f"{path}: no plan_type column, so [plan_type] needs a rule (first-word or regex)")
    rule = m.get("plan_type", {}).get("rule")
    if rule not in (None, "first-word", "regex") or (rule == "regex" and "pattern" not in m["plan_type"]):
        raise ConfigError(f"{path}: [plan_type] rule must be first-word, or regex with a pattern; got {rule!r}")
    for name, kind in m.get("metadata", {}).items():
        if kind not in ("int", "bool"):
            raise ConfigError(f"{path}: [metadata] {name} must be 'int' or 'bool'; got {kind!r}")
    loop = m.get("episode", {}).get("loop_model")
    if loop is not None and loop not in LOOP_MODELS:
        raise ConfigError(f"{path}: [episode] loop_model must be one of {LOOP_MODELS}; got {loop!r}")
    return m


def _frame(path: Path) -> tuple[pl.DataFrame, int, str]:
    """The log as a frame, and how a row number becomes a line (JSONL: +1, CSV: +2 for the
    header; Parquet has rows, not lines)."""
    try:
        if path.suffix == ".csv":
            return pl.read_csv(path, infer_schema_length=None), 2, "line"
        if path.suffix == ".parquet":
            return pl.read_parquet(path), 1, "row"
        return pl.read_ndjson(path, infer_schema_length=None), 1, "line"
    except (pl.exceptions.PolarsError, OSError) as exc:
        raise LogError(str(path), None, None, f"cannot be read as {path.suffix[1:]}: {exc}") from None


def read_decision_log(path: Path, mapping_path: Path, seconds_per_step: float | None) -> Found:
    """Every episode of one decision log under ``mapping_path``."""
    m = load_mapping(mapping_path)
    df, offset, unit = _frame(path)
    cols: dict[str, str] = m["columns"]
    missing = [c for c in cols.values() if c not in df.columns]
    if missing:
        raise LogError(str(path), None, missing[0], f"no such column (named in {mapping_path}; columns: "
                       f"{', '.join(df.columns)})")
    for name in m.get("metadata", {}):
        if name not in df.columns:
            raise LogError(str(path), None, name, f"no such column (a metadata field of {mapping_path})")
    ep_const = m.get("episode", {})
    sps = seconds_per_step or float(ep_const.get("seconds_per_step", 1.0))
    rows = df.to_dicts()
    by_ep: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    for i, row in enumerate(rows):
        by_ep.setdefault(str(row[cols["episode"]]), []).append((i + offset, row))
    episodes: list[ImportedEpisode | CachesimError] = []
    for ep, ep_rows in by_ep.items():
        try:
            episodes.append(_episode(path, mapping_path, m, ep, ep_rows, sps, seconds_per_step is None
                                     and "seconds_per_step" not in ep_const, unit))
        except CachesimError as exc:
            episodes.append(exc)
    return Found(str(path), FORMAT, f"decision log, {len(rows)} rows, {len(by_ep)} episodes (mapping "
                 f"{mapping_path})", episodes)


def _value(path: Path, line: int, unit: str, row: dict[str, Any], col: str, kind: str) -> Any:
    v = row[col]
    where = (line, col) if unit == "line" else (None, f"{col} (row {line})")
    if v is None or v == "":
        raise LogError(str(path), *where, "empty")
    if isinstance(v, str) and kind in ("int", "float"):  # a column polars read as text (CSV, mixed JSON)
        try:
            v = float(v) if kind == "float" or not v.strip().lstrip("-").isdigit() else int(v)
        except ValueError:
            pass
    if kind == "int":
        if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
            raise LogError(str(path), *where, f"expected a whole number; got {v!r}")
        return int(v)
    if kind == "float":
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise LogError(str(path), *where, f"expected a number; got {v!r}")
        return float(v)
    if kind == "bool":
        if isinstance(v, str) and v.lower() in ("true", "false"):
            return v.lower() == "true"
        if not isinstance(v, bool | int) or v not in (0, 1):
            raise LogError(str(path), *where, f"expected true or false; got {v!r}")
        return bool(v)
    return str(v)


def _plan_type(m: dict[str, Any], text: str, path: Path, line: int, col: str) -> str:
    rule = m.get("plan_type", {})
    if rule.get("rule") == "regex":
        hit = re.search(rule["pattern"], text)
        if hit is None:
            raise LogError(str(path), line, col, f"{text!r} does not match the plan-type pattern {rule['pattern']!r}")
        return hit.group(1) if hit.groups() else hit.group(0)
    return text.split()[0] if text.split() else "none"


def _episode(path: Path, mpath: Path, m: dict[str, Any], ep: str, rows: list[tuple[int, dict[str, Any]]],
             sps: float, sps_assumed: bool, unit: str) -> ImportedEpisode:
    cols: dict[str, str] = m["columns"]
    meta_spec: dict[str, str] = m.get("metadata", {})
    const = m.get("episode", {})
    assumptions = [f"columns and constants as mapped in {mpath}"]
    agents: dict[str, list[tuple[int, Decision, dict[str, Any]]]] = {}
    for line, row in rows:
        v = lambda key, kind, line=line, row=row: _value(path, line, unit, row, cols[key], kind)  # noqa: E731
        step = v("step", "int") if "step" in cols else int(v("time_s", "float") // sps)
        plan = v("plan", "str")
        kind = v("plan_type", "str") if "plan_type" in cols else _plan_type(m, plan, path, line, cols["plan"])
        outcome = v("outcome", "str") if "outcome" in cols else "completed"
        if outcome not in OUTCOMES:
            raise LogError(str(path), line, cols["outcome"], f"expected one of {OUTCOMES}; got {outcome!r}")
        meta = {name: _value(path, line, unit, row, name, t) for name, t in meta_spec.items()}
        d = Decision(v("agent", "str"), step, v("end_step", "int") if "end_step" in cols else step, plan, kind, meta,
                     outcome=outcome, productive=False if outcome == "failed" else None)
        agents.setdefault(d.agent, []).append((line, d, row))
    decisions: list[Decision] = []
    calls: list[tuple[int, int, Call]] = []
    for ai, (agent, items) in enumerate(agents.items()):
        items.sort(key=lambda t: t[1].step)
        for k, (line, d, row) in enumerate(items):
            if "end_step" not in cols:
                d.end_step = items[k + 1][1].step if k + 1 < len(items) else d.step
            if "input_tokens" in cols and row[cols["input_tokens"]] is not None:
                val = lambda key, kind, line=line, row=row: _value(path, line, unit, row, cols[key], kind)  # noqa: E731
                lat = val("latency_s", "float") if "latency_s" in cols and row[cols["latency_s"]] is not None else None
                model = val("model", "str") if "model" in cols else str(const.get("planner_model", "unknown"))
                calls.append((d.step, ai, Call(agent, d.step, val("input_tokens", "int"), val("output_tokens", "int"),
                                               model, d.plan, d.plan_type, k, "plan", lat)))
            decisions.append(d)
    if "end_step" not in cols:
        assumptions.append("no end_step column: a plan ends where the agent's next begins, the last one where it began")
    if "plan_type" not in cols:
        assumptions.append(f"plan type derived from the plan text by rule {m['plan_type']['rule']}")
    calls.sort(key=lambda t: (t[0], t[1]))
    last_line, last = rows[-1]
    success = _value(path, last_line, unit, last, cols["success"], "bool") if "success" in cols else False
    if "success" not in cols:
        assumptions.append("no success column: the episode is taken as failed")
    wall = _value(path, last_line, unit, last, cols["wall_time_s"], "float") if "wall_time_s" in cols else None
    end = max((d.end_step for d in decisions), default=0)
    budget = int(const.get("step_budget", end or 1))
    if "step_budget" not in const:
        assumptions.append(f"no step_budget in [episode]: the last step, {budget}")
    if sps_assumed:
        assumptions.append(f"seconds_per_step {sps:g} (not in the mapping; --seconds-per-step sets it)")
    model = calls[0][2].model if calls else str(const.get("planner_model", "unknown"))
    benchmark = str(const.get("benchmark", "custom"))
    info = EpisodeInfo(
        benchmark=benchmark, episode_id=re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{benchmark}-{ep}"),
        planner_model=str(const.get("planner_model", model)),
        agents=tuple(Agent(a, str(const.get("role", "agent"))) for a in agents), step_budget=budget,
        seconds_per_step=sps, plan_types=tuple(dict.fromkeys(d.plan_type for d in decisions)),
        metadata_fields=tuple(FieldSpec(n, t, 2 if t == "int" else 1) for n, t in meta_spec.items()),
        success=success, subgoals_done=int(success), subgoals_total=1, end_step=end,
        loop_model=const.get("loop_model"), provenance={"source": str(path), "episode": ep, "mapping": str(mpath)})
    return ImportedEpisode(info, decisions, [c for _, _, c in calls], [str(path), str(mpath)], FORMAT, wall_s=wall,
                           wall_from=(str(path), cols.get("wall_time_s", "wall_time_s")), assumptions=assumptions)

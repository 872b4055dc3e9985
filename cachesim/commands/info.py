"""``cachesim info FILE|DIR...``: what traces hold, from their summaries (no full read)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from cachesim.commands import COMMANDS
from cachesim.errors import TraceError

if TYPE_CHECKING:
    from cachesim.trace.episode import EpisodeInfo
    from cachesim.trace.summary import TraceSummary

# The library modules (the trace reader: polars, mcap) are imported by the functions that use them:
# ``--help`` loads none of them.

SCHEMA_VERSION = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help=COMMANDS["info"],
                       description="Episode fields, agents, channels with message counts, time range, "
                                   "decisions per agent, LLM calls and tokens, from each file's summary.")
    p.add_argument("paths", nargs="+", metavar="FILE|DIR", help="trace files, or directories searched for *.mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--long", action="store_true", help="a full block per file even for many files")
    p.set_defaults(func=run)


def _block(s: TraceSummary) -> str:
    i = s.info
    t = i.totals
    lines = [
        f"{s.path}",
        f"  episode     {i.episode_id}  ({i.benchmark}, planner {i.planner_model}, format {i.format_version})",
        f"  outcome     success={str(i.success).lower()}  sub-goals {i.subgoals_done}/{i.subgoals_total}",
        *([f"  continued   past the budget to step {c.end_step}: success={str(c.success).lower()}  sub-goals "
           f"{c.subgoals_done}/{i.subgoals_total} (the counts below include the continued run)"]
          if (c := i.continuation) is not None else []),
        f"  budget      {i.step_budget} steps x {i.seconds_per_step:g} s",
        "  agents      " + ", ".join(f"{a.id} ({a.role})" for a in i.agents),
        f"  time range  {s.start_s:.1f} s .. {s.end_s:.1f} s  ({s.message_count} messages in {s.chunk_count} chunks)",
        "  decisions   " + ", ".join(f"{a}: {n}" for a, n in s.decisions_per_agent().items()),
        f"  LLM calls   {sum(s.llm_calls_per_agent().values())}  tokens in {t.get('input_tokens', '?')}, out {t.get('output_tokens', '?')}",
        "  provenance  " + ", ".join(f"{k}={v}" for k, v in sorted(i.provenance.items())),
        "  channels    " + ", ".join(f"{topic} ({n})" for topic, n in sorted(s.channels.items())),
    ]
    return "\n".join(lines)


def _continued(i: EpisodeInfo) -> str:
    """The table's note on a continuation (format 1.3): to which step, and whether it finished."""
    c = i.continuation
    if c is None:
        return "-"
    return f"to {c.end_step}, {c.subgoals_done}/{i.subgoals_total}"


def _table(rows: list[TraceSummary]) -> str:
    head = ("benchmark", "model", "episode", "agents", "decisions", "llm", "tok_in", "tok_out", "end_s", "success", "subgoals",
            "continued")
    body = [(s.info.benchmark, s.info.planner_model, s.info.episode_id, str(len(s.info.agents)),
             str(sum(s.decisions_per_agent().values())), str(sum(s.llm_calls_per_agent().values())),
             str(s.info.totals.get("input_tokens", "?")), str(s.info.totals.get("output_tokens", "?")),
             f"{s.end_s:.0f}", str(s.info.success).lower(), f"{s.info.subgoals_done}/{s.info.subgoals_total}",
             _continued(s.info))
            for s in rows]
    widths = [max(len(r[k]) for r in [head, *body]) for k in range(len(head))]
    fmt = lambda r: "  ".join(c.ljust(w) if k < 3 else c.rjust(w) for k, (c, w) in enumerate(zip(r, widths, strict=True)))  # noqa: E731
    return "\n".join([fmt(head), *map(fmt, body)])


def run(args: argparse.Namespace) -> int:
    from cachesim.trace.reader import trace_paths
    from cachesim.trace.summary import summarize

    try:
        paths = trace_paths(args.paths, include_train=True)
    except TraceError as exc:
        print(exc, file=sys.stderr)
        return 1
    good: list[TraceSummary] = []
    errors: list[TraceError] = []
    for p in paths:
        try:
            good.append(summarize(str(p)))
        except TraceError as exc:
            errors.append(exc)
    if args.json:
        json.dump({"schema_version": SCHEMA_VERSION, "files": [s.to_json() for s in good],
                   "errors": [{"file": e.path, "record": e.record, "message": e.message} for e in errors]},
                  sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    elif len(good) == 1 or args.long:
        print("\n\n".join(_block(s) for s in good))
    elif good:
        print(_table(good))
        n_dec = sum(sum(s.decisions_per_agent().values()) for s in good)
        tok = sum(s.info.totals.get("input_tokens", 0) + s.info.totals.get("output_tokens", 0) for s in good)
        print(f"\n{len(good)} episodes, {n_dec} decisions, {tok} tokens")
    for e in errors:
        print(e, file=sys.stderr)
    if not paths:
        print("no trace files found", file=sys.stderr)
        return 1
    return 1 if errors else 0

"""``cachesim import-log SOURCE... --out DIR``: agent logs in, one validated trace per episode out.

Prints, per source, what was found, one line per episode written or refused, and every
assumption the import made (also written into each trace's ``provenance.assumptions``). Exit 0
when every episode was written, 1 when any was refused (the others are still written).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from cachesim.commands import COMMANDS
from cachesim.errors import CachesimError, ConfigError

# The importers (and the trace writer and validator under them: polars, mcap, jsonschema) are
# imported by run(): ``--help`` loads none of them.
LOG_FORMATS: tuple[str, ...] = ("agenticcache", "decision-log", "otel")
"""The choices of ``--format``: :data:`cachesim.importers.FORMATS` (tests/test_cli.py checks they
agree), spelled here so that building the parser imports nothing."""


def run(args: argparse.Namespace) -> int:
    from cachesim.importers import LatencyRule, find, write_episode

    if args.seconds_per_step is not None and not args.seconds_per_step > 0:
        raise ConfigError(f"--seconds-per-step must be > 0; got {args.seconds_per_step!r}")
    rule = LatencyRule.parse(args.latency)
    written = refused = 0
    for source in args.sources:
        for found in find(source, args.format, seconds_per_step=args.seconds_per_step, mapping=args.map):
            print(f"{found.source}: {found.format}: {found.summary}")
            assumed: Counter[str] = Counter()
            for ep in found.episodes:
                if isinstance(ep, CachesimError):
                    print(f"  refused: {ep}")
                    refused += 1
                    continue
                try:
                    path = write_episode(ep, args.out, rule)
                except CachesimError as exc:
                    print(f"  refused: {exc}")
                    refused += 1
                    continue
                t = ep.info
                tokens = sum(c.input_tokens + c.output_tokens for c in ep.calls)
                wall = "" if ep.wall_s is None else f", wall {ep.wall_s:g} s"
                print(f"  wrote {path}: {len(t.agents)} agents, {len(ep.decisions)} decisions, "
                      f"{len(ep.calls)} calls, {tokens} tokens, end step {t.end_step}{wall}")
                assumed.update(ep.assumptions)
                written += 1
            if assumed:
                print("  assumed (also in each trace's provenance):")
                for text, n in assumed.items():
                    print(f"    - {text}" + (f" [{n} episodes]" if n > 1 else ""))
    print(f"{written} episodes written, {refused} refused", file=sys.stderr)
    return 1 if refused or not written else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import-log", help=COMMANDS["import_log"],
                       description="Read agent logs (the AgenticCache artifact's run folders, a decision log "
                                   "with a TOML mapping, or OTLP JSON GenAI spans; docs/import.md) "
                                   "and write one validated trace per episode, saying what was assumed.")
    p.add_argument("sources", nargs="+", metavar="SOURCE", help="run folders (or folders holding them), decision logs, OTLP JSON files")
    p.add_argument("--out", required=True, metavar="DIR", help="where the traces go (created if needed)")
    p.add_argument("--format", choices=LOG_FORMATS, help="the log format (default: detected)")
    p.add_argument("--map", metavar="MAPPING.toml", help="column mapping of a decision log, or [otel] settings of spans (docs/import.md)")
    p.add_argument("--latency", default="output-tokens", metavar="RULE",
                   help="how measured wall time is spread over calls without a latency: output-tokens "
                        "(default), equal, or ttft+tpot:ttft=S,tpot=S")
    p.add_argument("--seconds-per-step", type=float, metavar="S",
                   help="environment seconds per step (default per benchmark: 0.1 TDW-MAT frame, 5 COMBO "
                        "step, 1 BEHAVIOR-1K step)")
    p.set_defaults(func=run)

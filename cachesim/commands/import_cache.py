"""``cachesim import-cache``: read the paper's published cache files, summarise, build a prefill.

    cachesim import-cache FILE... [--json] [--out PREFILL] [--top 3] [--lenient]
                          [--map-field NAME=FIELD] [--role ROLE]

Prints a summary table of every file (or, with ``--json``, the 2-gram locality JSON object of
one file, or ``{"groups": {path: object}}`` of several); ``--out`` writes the prefill of all
files together.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, TextIO

from cachesim.commands import COMMANDS
from cachesim.errors import ConfigError

if TYPE_CHECKING:
    from cachesim.cachefiles import TransitionTable

# The library modules (the trace reader: polars, mcap) are imported by the functions that use them:
# ``--help`` loads none of them.


def summarize(table: TransitionTable, out: TextIO, *, top: int = 3) -> None:
    """The readable summary of one table: what it is, then one line per from-key with its
    top successors (share of all transitions, share among the top ``top``)."""
    from cachesim.locality import context_stat

    who = f", role {table.role}" if table.role else ""
    print(f"{table.source}: {table.format}, benchmark {table.benchmark or '?'}{who}", file=out)
    n_entries = sum(len(b.successors) for b in table.blocks.values())
    line = (f"  {table.total_transitions()} transitions, {n_entries} entries, "
            f"{len(table.blocks)} from-keys, {len(table.plan_types())} plan types")
    if table.failure_blocks:
        line += f"; {sum(b.count for b in table.failure_blocks.values())} after failures"
    print(line, file=out)
    if table.start_key:
        print(f"  episode start key: {table.start_key!r}", file=out)
    if table.aliases:
        print(f"  from-keys strip suffixes: {len(table.aliases)} plan types keyed by a shorter name "
              f"(e.g. {next(iter(sorted(table.aliases.items())))[0]!r} -> "
              f"{next(iter(sorted(table.aliases.items())))[1]!r})", file=out)
    if table.condition_features:
        print(f"  condition features: {', '.join(table.condition_features)}", file=out)
    if table.selection:
        sel = sorted(table.selection.items(), key=lambda kv: (-(kv[1].rate or 0.0), kv[0]))
        print(f"  selection rates (chosen/candidates) of {len(sel)} plan types: " + ", ".join(
            f"{k} {v.confirmed}/{v.candidates}" for k, v in sel[:5]) + (", ..." if len(sel) > 5 else ""),
            file=out)
    for title, blocks in (("", table.blocks), (" (after failure)", table.failure_blocks)):
        if not blocks:
            continue
        width = min(max(len(k) for k in blocks) + len(title), 44)
        print(f"\n  {'from' + title:<{width}}  {'N':>5}  top-{top} successors (p, p among top {top})", file=out)
        for key, blk in sorted(blocks.items(), key=lambda kv: (-kv[1].count, kv[0])):
            if blk.count == 0:
                continue
            cs = context_stat(key, {s.next: s.count for s in blk.successors}, top)
            tops = ", ".join(f"{s.next} {s.count} ({s.p:.1%}, {s.p_top:.1%})"
                             for s in cs.successors if s.p_top is not None)
            print(f"  {key:<{width}}  {blk.count:>5}  {tops}", file=out)
    for w in table.warnings:
        print(f"warning: {w}", file=sys.stderr)


def _field_map(specs: list[str] | None, table: TransitionTable) -> dict[str, str | None] | None:
    from cachesim.prefill import DEFAULT_FIELD_MAPS

    if not specs:
        return None
    fmap = dict(DEFAULT_FIELD_MAPS.get(table.format, {}))
    for spec in specs:
        name, sep, target = spec.partition("=")
        if not sep or not name:
            raise ConfigError(f"--map-field expects NAME=FIELD (empty FIELD drops NAME); got {spec!r}")
        fmap[name] = target or None
    return fmap


def _check_out(path: str, inputs: list[str]) -> None:
    """``--out`` may replace an earlier prefill, never an input nor any other file."""
    from cachesim.errors import CachesimError
    from cachesim.fileio import check_output
    from cachesim.prefill import Prefill

    target = check_output(path, option="--out", inputs=inputs)
    if target.exists():
        try:
            Prefill.load(target)
        except CachesimError:
            raise ConfigError(f"--out {path}: exists and is not a prefill file; refusing to overwrite it "
                              "(remove it or give another name)") from None


def run(args: argparse.Namespace) -> int:
    from cachesim.cachefiles import load_cache_file
    from cachesim.locality import SCHEMA_VERSION
    from cachesim.prefill import Prefill

    if args.out:
        _check_out(args.out, args.files)
    tables = [load_cache_file(f, strict=not args.lenient) for f in args.files]
    out = sys.stdout
    if args.json:
        if len(tables) == 1:
            obj = tables[0].to_locality_json(top_k=args.top)
        else:
            obj = {"schema_version": SCHEMA_VERSION,
                   "groups": {t.source: t.to_locality_json(top_k=args.top) for t in tables}}
        json.dump(obj, out, indent=2, ensure_ascii=False)
        out.write("\n")
        for t in tables:
            for w in t.warnings:
                print(f"warning: {w}", file=sys.stderr)
    else:
        for i, t in enumerate(tables):
            if i:
                print(file=out)
            summarize(t, out, top=args.top)
    if args.out:
        prefill = Prefill.combine(
            Prefill.from_table(t, field_map=_field_map(args.map_field, t), role=args.role) for t in tables
        )
        prefill.save(args.out)
        print(f"wrote {args.out}: {len(prefill.entries)} entries, {len(prefill.selection)} selection "
              f"statistics", file=sys.stderr)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "import-cache",
        help=COMMANDS["import_cache"],
        description="Read TDW-MAT 2-gram reports, TDW-COOK/GAME and BEHAVIOR-1K cache JSON (or "
                    "their readable reports), print a summary or the 2-gram locality JSON, and "
                    "optionally write a prefill file.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="published cache file(s)")
    p.add_argument("--json", action="store_true", help="print the 2-gram locality JSON object")
    p.add_argument("--out", metavar="PREFILL", help="write the prefill (JSON) of all files here")
    p.add_argument("--top", type=int, default=3, help="k of the top-k shares (default 3)")
    p.add_argument("--lenient", action="store_true",
                   help="report inconsistent totals and percentages as warnings instead of errors")
    p.add_argument("--map-field", action="append", metavar="NAME=FIELD",
                   help="name a file field's metadata field in the prefill (empty FIELD drops it)")
    p.add_argument("--role", help="agent role of the prefill entries (default: the file's, or none)")
    p.set_defaults(func=run)

"""``cachesim validate FILE|DIR...``: check traces; exit 0 when all are valid, else 1."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from cachesim.commands import COMMANDS

if TYPE_CHECKING:
    from cachesim.trace.validate import Problem

# The library modules (the trace reader: polars, mcap, jsonschema) are imported by the functions that use them:
# ``--help`` loads none of them.

SCHEMA_VERSION = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help=COMMANDS["validate"],
                       description="Check every message against its schema and the semantic rules. "
                                   "Prints one line per problem: 'file: record: what is wrong'.")
    p.add_argument("paths", nargs="+", metavar="FILE|DIR", help="trace files, or directories searched for *.mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of lines")
    p.add_argument("--max-problems", type=int, default=100, metavar="N", help="problems shown per file (default 100)")
    p.set_defaults(func=run)


def _files(paths: list[str]) -> tuple[list[str], list[Problem]]:
    from cachesim.trace.reader import TRACE_SUFFIX, trace_paths
    from cachesim.trace.validate import Problem

    files: list[str] = []
    missing: list[Problem] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = [str(q) for q in trace_paths(p, include_train=True)]
            if not found:
                missing.append(Problem(raw, "directory", f"no *{TRACE_SUFFIX} files found"))
            files.extend(found)
        elif p.exists():
            files.append(raw)
        else:
            missing.append(Problem(raw, "file", "no such file or directory"))
    return files, missing


def run(args: argparse.Namespace) -> int:
    from cachesim.trace.validate import validate_file

    files, problems_by_arg = _files(args.paths)
    results = {f: validate_file(f, max_problems=args.max_problems) for f in files}
    bad = bool(problems_by_arg) or any(results.values())
    if args.json:
        out = {
            "schema_version": SCHEMA_VERSION,
            "valid": not bad,
            "files": [{"file": f, "valid": not probs, "problems": [p.to_json() for p in probs]}
                      for f, probs in results.items()],
            "errors": [p.to_json() for p in problems_by_arg],
        }
        json.dump(out, sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        for p in problems_by_arg:
            print(p)
        for probs in results.values():
            for p in probs:
                print(p)
        n_bad = sum(1 for probs in results.values() if probs)
        print(f"{len(files) - n_bad} of {len(files)} files valid", file=sys.stderr)
    return 1 if bad else 0

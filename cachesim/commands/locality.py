"""``cachesim locality``: n-gram locality of the plan types in traces.

    cachesim locality TRACES... [--n 2] [--top 3] [--json] [--by role|agent|benchmark]
                      [--collapse] [--start TOKEN] [--condition FIELD]

One sequence per agent-episode; ``--by`` (repeatable) splits the statistics by group keys.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, TextIO

from cachesim.commands import COMMANDS
from cachesim.errors import ConfigError

if TYPE_CHECKING:
    from cachesim.locality import NgramStats, SequenceItem

# cachesim.locality (and the trace reader under it: polars, mcap) is imported by the functions that
# use it: ``--help`` loads none of it.
BY_KEYS: tuple[str, ...] = ("role", "agent", "benchmark", "episode")
"""The choices of ``--by``: :data:`cachesim.locality.GROUP_KEYS` (tests/test_cli.py checks they agree),
spelled here so that building the parser imports nothing."""


def compute(
    sequences: Iterable[SequenceItem],
    *,
    n: int = 2,
    top: int = 3,
    by: list[str] | None = None,
    collapse: bool = False,
    start: str | None = None,
    condition: str | None = None,
) -> NgramStats | dict[str, NgramStats]:
    """The statistics the command prints: one set, or one per group when ``by`` is given."""
    from cachesim.locality import grouped_ngram_stats, ngram_stats

    kw: dict[str, Any] = dict(max_n=n, top_k=top, collapse=collapse, start_token=start,
                              condition_field=condition)
    if by:
        return grouped_ngram_stats(sequences, by, **kw)
    return ngram_stats(sequences, **kw)


def render(stats: NgramStats, out: TextIO, *, title: str | None = None) -> None:
    """A readable table: per-n summary, then every context of the highest n."""
    if title:
        print(f"== {title}", file=out)
    for n, s in stats.summary.items():
        pred = f"{s.top1_predictability:.3f}" if s.top1_predictability is not None else "-"
        print(f"n={n}: {s.transitions} transitions, {s.contexts} contexts, "
              f"H(next|context)={s.conditional_entropy_bits:.3f} bits, top-1 predictability={pred}",
              file=out)
    if not stats.orders:
        return
    n_max = max(stats.orders)
    ctxs = sorted(stats.orders[n_max].values(), key=lambda c: (-c.total, c.context))
    if not ctxs:
        return
    width = min(max(len(c.context or "(none)") for c in ctxs), 48)
    print(f"\n{'context':<{width}}  {'N':>6}  {'H bits':>6}  top successors (p, p among top)", file=out)
    for c in ctxs:
        tops = ", ".join(f"{s.next} {s.count} ({s.p:.1%}, {s.p_top:.1%})"
                         for s in c.successors if s.p_top is not None)
        print(f"{(c.context or '(none)'):<{width}}  {c.total:>6}  {c.entropy_bits:>6.3f}  {tops}", file=out)


def run(args: argparse.Namespace) -> int:
    from cachesim.locality import NgramStats, episode_sequences, locality_json
    from cachesim.trace import read_episodes, trace_paths
    from cachesim.trace.reader import some_traces

    if args.n < 1:
        raise ConfigError(f"--n must be >= 1; got {args.n}")
    if args.top < 1:
        raise ConfigError(f"--top must be >= 1; got {args.top}")
    paths = some_traces(trace_paths(args.traces), args.traces)
    stats = compute(episode_sequences(read_episodes(paths)), n=args.n, top=args.top, by=args.by,
                    collapse=args.collapse, start=args.start, condition=args.condition)
    out = sys.stdout
    if args.json:
        json.dump(locality_json(stats), out, indent=2, ensure_ascii=False)
        out.write("\n")
    elif isinstance(stats, NgramStats):
        render(stats, out)
    else:
        for i, (name, s) in enumerate(stats.items()):
            if i:
                print(file=out)
            render(s, out, title=name)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "locality",
        help=COMMANDS["locality"],
        description="N-gram successor statistics (counts, probabilities, top-k shares, entropy, "
                    "top-1 predictability) of the plan types in trace files, one sequence per "
                    "agent-episode.",
    )
    p.add_argument("traces", nargs="+", metavar="TRACES", help="trace files or directories")
    p.add_argument("--n", type=int, default=2, help="largest n-gram order (statistics for 1..n; default 2)")
    p.add_argument("--top", type=int, default=3, help="k of the top-k shares (default 3)")
    p.add_argument("--json", action="store_true", help="print the locality JSON object")
    p.add_argument("--by", action="append", choices=BY_KEYS, help="split by a group key (repeatable)")
    p.add_argument("--collapse", action="store_true",
                   help="drop consecutive duplicate plan types first (as the published counts do)")
    p.add_argument("--start", metavar="TOKEN", default=None,
                   help="count episode starts as a context named TOKEN (the files use 'none'/'None')")
    p.add_argument("--condition", metavar="FIELD", default=None,
                   help="condition contexts on a metadata field's value at the predicted decision")
    p.set_defaults(func=run)

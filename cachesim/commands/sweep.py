"""``cachesim sweep SWEEP.toml``: run a policy sweep and print its summary.

The file is validated whole before anything runs. Results go to ``--out`` (default
``sweeps/<name>``), one Parquet row per trial x episode; trials already there are skipped, so
re-running a killed or extended sweep runs only what is missing. Progress goes to stderr, the
summary (best configuration per metric, Pareto front of latency against cost) to stdout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cachesim.commands import COMMANDS, add_model_file_option, load_model_files
from cachesim.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help=COMMANDS["sweep"],
        description="Expand a sweep file (traces, strategies, and lists or ranges of any policy, strategy, "
                    "delay-model or engine knob) into trials, run those not yet in the results folder, and "
                    "print the best configuration per metric and the Pareto front of latency against cost. "
                    "See docs/sweeps.md.")
    p.add_argument("sweep", type=Path, metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="results folder (default: sweeps/<sweep name>)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine (default); ray: Ray (pip install -e '.[ray]' in the checkout)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: every core; with --address: the cluster's CPUs)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="a running Ray cluster to use (with --executor ray); default: start a local Ray")
    stream = p.add_mutually_exclusive_group()
    stream.add_argument("--stream", dest="stream", action="store_true", default=None,
                        help="decode episodes in batches instead of keeping them (flat memory for large corpora)")
    stream.add_argument("--no-stream", dest="stream", action="store_false",
                        help="keep every corpus decoded in each worker")
    add_model_file_option(p)
    p.add_argument("--dry-run", action="store_true", help="validate and print the trials to run, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cachesim.sweep import load_sweep, run_sweep, summarize
    from cachesim.sweep.executors import prestart
    from cachesim.sweep.run import default_out
    from cachesim.sweep.store import ResultStore

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1; got {args.workers}")
    if args.address is not None and args.executor != "ray":
        raise ConfigError("--address names a Ray cluster; use it with --executor ray")
    if not args.dry_run:
        prestart(args.executor, args.workers)
    load_model_files(args)
    plan = load_sweep(args.sweep)
    out = args.out if args.out is not None else default_out(plan)
    n_eps = sum(len(c.traces) for c in plan.corpora.values())
    dup = f", {plan.duplicates} duplicates dropped" if plan.duplicates else ""
    head = (f"sweep {plan.name!r}: {len(plan.trials)} trials on {len(plan.corpora)} corpora "
            f"({n_eps} episodes){dup}; results in {out}")
    if args.dry_run:
        done = ResultStore(out).done()
        todo = sum(1 for t in plan.trials if t.id not in done)
        print(head)
        print(f"{len(plan.trials) - todo} done, {todo} to run")
        return 0
    print(head, file=sys.stderr)
    try:
        result = run_sweep(plan, out, executor=args.executor, workers=args.workers, address=args.address,
                           stream=args.stream, progress=not args.quiet)
    except KeyboardInterrupt:
        done = len(ResultStore(out).done() & set(plan.trial_ids()))
        print(f"interrupted: {done} of {len(plan.trials)} trials are in {out}; run the same command again to "
              "run the rest", file=sys.stderr)
        return 130
    rate = result.ran / result.elapsed_s if result.elapsed_s > 0 and result.ran else 0.0
    print(f"ran {result.ran} trials ({result.skipped} done before) in {result.elapsed_s:.1f} s with "
          f"{result.executor}, {result.workers} workers ({rate:.2f} trials/s)", file=sys.stderr)
    print(summarize(result.results()).render(f"sweep {plan.name!r}"))
    return 0

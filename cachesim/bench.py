"""Replay speed: decisions per second per core, per strategy (``make bench``).

    python -m cachesim.bench [TRACES --prefill TRAIN] [--repeat 5] [--episodes 40]

Replays the bundled traces (every ``traces/<benchmark>/<model>/`` folder, warm-started from its
``train/``), or the given traces, or, when neither exists, TDW-MAT-like episodes generated with
:mod:`cachesim.synth` into a temporary folder. Episodes are read and warm starts built once,
before timing; each replay is timed with ``time.perf_counter`` on one core. ``first`` is the
first replay (it also builds the episodes' integer views and compiles the warm starts),
``best`` the fastest of ``--repeat`` further replays with the per-decision event log (what a
sweep over the same episodes sees), ``frames`` the same when every result frame (summary,
episodes, events, plans) is also built (they are built when first read), ``no log`` without
the event log. ``--generic`` times the generic engine instead of the fused loops
(:mod:`cachesim.engine.fast`). ``agenticcache`` runs as a compiled kernel
(:mod:`cachesim.engine.jit`); its one-time compilation (or load from numba's on-disk cache) is
done and reported before any timing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from cachesim.delay import delay_config
from cachesim.trace import read_episodes

STRATEGIES = ("sync", "parallel", "speculative", "agenticcache")
BUNDLED = Path("traces")


def _groups(args: argparse.Namespace, tmp: str) -> tuple[list[tuple[list, list]], str]:
    """``[(evaluation episodes, training episodes)]`` and a description."""
    if args.traces:
        train = list(read_episodes(args.prefill)) if args.prefill else []
        return [(list(read_episodes(args.traces)), train)], str(args.traces)
    dirs = sorted(d for d in BUNDLED.glob("*/*") if d.is_dir() and any(d.glob("*.mcap")))
    if dirs:
        groups = []
        for d in dirs:
            train = list(read_episodes(d / "train")) if (d / "train").is_dir() else []
            groups.append((list(read_episodes(sorted(d.glob("*.mcap")))), train))
        return groups, f"the bundled traces ({len(dirs)} folders under {BUNDLED}/)"
    from cachesim.synth.generator import generate

    paths = generate("tdw-mat", "gpt-5", args.episodes, 0, Path(tmp) / "tdw-mat", train_episodes=4)
    train = [p for p in paths if p.parent.name == "train"]
    evals = [p for p in paths if p not in train]
    return [(list(read_episodes(evals)), list(read_episodes(train)))], f"{args.episodes} synthetic TDW-MAT episodes"


def main(argv: list[str] | None = None) -> int:
    from cachesim.replay import replay, resolve_warm_start

    p = argparse.ArgumentParser(prog="python -m cachesim.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("traces", nargs="?", default=None)
    p.add_argument("--prefill", default=None)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--episodes", type=int, default=40, help="synthetic episodes when no trace exists")
    p.add_argument("--delay", default="lognormal")
    p.add_argument("--generic", action="store_true", help="time the generic engine, not the fused loops")
    p.add_argument("--strategy", default=",".join(STRATEGIES), help="comma-separated strategies to time")
    args = p.parse_args(argv)
    delay_config(args.delay)
    with tempfile.TemporaryDirectory() as tmp:
        groups, where = _groups(args, tmp)
        groups = [(ev, resolve_warm_start(tr, 2) if tr else None) for ev, tr in groups]
        n_eps = sum(len(ev) for ev, _ in groups)
        print(f"{n_eps} episodes from {where}; delay {args.delay}; best of {args.repeat}")
        if not args.generic and groups and groups[0][0]:
            t0 = time.perf_counter()
            replay(groups[0][0][:1], strategy="agenticcache", delay=args.delay, seed=0, prefill=groups[0][1])
            print(f"agenticcache kernel: {time.perf_counter() - t0:.2f} s to compile or load (once per process; "
                  "compiled once per install, then cached by numba)")
        print(f"{'strategy':13s} {'decisions':>9s} {'first/s':>10s} {'best/s':>10s} {'frames/s':>10s} {'no log/s':>10s}")
        for name in [x.strip() for x in args.strategy.split(",") if x.strip()]:
            def run_all(record: bool = True, frames: bool = False, name: str = name) -> tuple[float, int]:
                t0 = time.perf_counter()
                n = 0
                for ev, warm in groups:
                    r = replay(ev, strategy=name, delay=args.delay, seed=0, record_events=record,
                               prefill=warm if name == "agenticcache" else None, fast=not args.generic)
                    n += r.totals["decisions"]
                    if frames:
                        r.summary, r.episodes, r.events, r.plans  # noqa: B018 (built when read)
                return time.perf_counter() - t0, n

            first, n = run_all()
            best = min(run_all()[0] for _ in range(args.repeat))
            framed = min(run_all(frames=True)[0] for _ in range(args.repeat))
            nolog = min(run_all(False)[0] for _ in range(args.repeat))
            print(f"{name:13s} {n:9d} {n / first:10,.0f} {n / best:10,.0f} {n / framed:10,.0f} {n / nolog:10,.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

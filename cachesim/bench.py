"""Replay speed: decisions per second per core, per strategy (``make bench``).

    python -m cachesim.bench [--repeat 5] [--strategy sync,agenticcache]

Replays every ``traces/<benchmark>/<model>/`` folder of the bundled traces as a user calls it:
``cachesim.replay()`` once per folder, the episodes already in memory and the warm start given as
the folder's training episodes (``train/``). ``first`` is the first pass of the process (it loads
or compiles the kernel and builds the episodes' arrays and warm starts); ``best`` the fastest of
``--repeat`` further passes with the event log, ``no log`` without it, each beside the median of
those passes and their spread (slowest / fastest - 1). The reference, measured in
the same run, is the engine alone: the same replays as calls of
:func:`cachesim.engine.replay_episodes` per folder, one :class:`~cachesim.engine.LaneSet` per
folder as ``replay()`` builds (the compiled kernel and its per-call preparation, without
metrics or result frames), so the ratio ``engine / no log`` says how much
of a user's call is the replay itself (1.0: no overhead). Before any timing, the one-time cost
of each strategy's kernel is reported: its compilation after an install (timed in a fresh
process with an empty numba cache) and its load from the cache in a later process. One core:
numba runs the kernel on the calling thread.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STRATEGIES = ("sync", "parallel", "speculative", "agenticcache")
BUNDLED = Path("traces")
GOAL = {"sync": 1_000_000, "agenticcache": 1_000_000, "parallel": 500_000, "speculative": 500_000}
"""Decisions/s per core that issue 10 asks for."""

_ONE = """
import time, sys
t0 = time.perf_counter()
import cachesim
from cachesim.trace import read_episodes
eps = list(read_episodes(sys.argv[2]))
train = list(read_episodes(sys.argv[3]))
t1 = time.perf_counter()
cachesim.replay(eps[:1], strategy=sys.argv[1], delay="lognormal", prefill=train if sys.argv[1] == "agenticcache" else None)
print(time.perf_counter() - t1)
"""


def _groups() -> list[tuple[list, list]]:
    from cachesim.trace import read_episodes, train_dir

    dirs = sorted(d for d in BUNDLED.glob("*/*") if d.is_dir() and d.parent.name != "babyai")
    out = []
    for d in dirs:
        t = train_dir(d)
        out.append((list(read_episodes(d)), list(read_episodes(t)) if t.is_dir() else []))
    return out


def compile_times(strategy: str, folder: Path) -> tuple[float, float]:
    """Seconds to compile the kernel in a fresh process with an empty cache, and to load it
    from that cache in the next process."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        args = [sys.executable, "-c", _ONE, strategy, str(folder), str(folder / "train")]
        first = float(subprocess.run(args, env=env, check=True, capture_output=True, text=True).stdout.split()[-1])
        later = float(subprocess.run(args, env=env, check=True, capture_output=True, text=True).stdout.split()[-1])
    return first, later


def repeat_stats(times: list[float]) -> tuple[float, float, float]:
    """The fastest and the median of repeated timings, and their spread (slowest / fastest - 1):
    the best is what other load disturbs least, the median and spread say how far one run can
    be from it (20-40 % on a shared 2-core machine)."""
    if not times or min(times) <= 0:
        raise ValueError(f"repeat_stats needs positive timings; got {times!r}")
    return min(times), statistics.median(times), max(times) / min(times) - 1.0


def _rates(n: int, times: list[float]) -> str:
    best, median, spread = repeat_stats(times)
    return f"{n / best:10,.0f} {n / median:10,.0f} {spread:6.0%}"


def main(argv: list[str] | None = None) -> int:
    import cachesim
    from cachesim.engine import LaneSet, replay_episodes
    from cachesim.replay import episode_data, plan_lane
    from cachesim.warmstart import resolve_warm_start

    p = argparse.ArgumentParser(prog="python -m cachesim.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--delay", default="lognormal")
    p.add_argument("--strategy", default=",".join(STRATEGIES), help="comma-separated strategies to time")
    p.add_argument("--no-compile", action="store_true", help="skip the compile and load timings")
    args = p.parse_args(argv)
    names = [x.strip() for x in args.strategy.split(",") if x.strip()]
    if not args.no_compile:
        folder = BUNDLED / "tdw-mat" / "gpt-5"
        for name in names:
            print(f"[compile {name}] start", flush=True)
            first, later = compile_times(name, folder)
            print(f"[compile {name}] end: {first:.1f} s to compile after an install, {later:.2f} s to load in a "
                  "later process (one episode replayed included)", flush=True)
    groups = _groups()
    n_eps = sum(len(ev) for ev, _ in groups)
    print(f"{n_eps} episodes from {len(groups)} bundled folders; delay {args.delay}; best, median and spread "
          f"(slowest / fastest - 1) of {args.repeat} passes")
    print(f"{'strategy':13s} {'decisions':>9s} {'first/s':>10s} {'best/s':>10s} {'median/s':>10s} {'spread':>6s} "
          f"{'no log/s':>10s} {'median/s':>10s} {'spread':>6s} {'engine/s':>10s} {'median/s':>10s} {'spread':>6s} "
          f"{'ratio':>6s} {'goal/s':>10s}")
    for name in names:
        print(f"[replay {name}] start", flush=True)

        def user(record: bool = True, name: str = name) -> tuple[float, int]:
            t0 = time.perf_counter()
            n = 0
            for ev, train in groups:
                r = cachesim.replay(ev, strategy=name, delay=args.delay, seed=0, record_events=record,
                                    prefill=train if name == "agenticcache" and train else None)
                n += r.totals["decisions"]
            return time.perf_counter() - t0, n

        first, n = user()
        logged = [user()[0] for _ in range(args.repeat)]
        unlogged = [user(False)[0] for _ in range(args.repeat)]
        jobs = []
        for ev, train in groups:
            warm = resolve_warm_start(train, 2) if name == "agenticcache" and train else None
            lane = plan_lane(name, None, args.delay, 0, warm=warm, record_events=False)
            jobs.append(([episode_data(e) for e in ev], lane))

        def kernel(jobs: list = jobs) -> float:
            t0 = time.perf_counter()
            for datas, lane in jobs:
                replay_episodes(datas, LaneSet([lane]))
            return time.perf_counter() - t0

        kernels = [kernel() for _ in range(args.repeat)]
        cols = " ".join(_rates(n, t) for t in (logged, unlogged, kernels))
        print(f"{name:13s} {n:9d} {n / first:10,.0f} {cols} {min(kernels) / min(unlogged):6.2f} "
              f"{GOAL.get(name, 0):10,d}", flush=True)
        print(f"[replay {name}] end", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

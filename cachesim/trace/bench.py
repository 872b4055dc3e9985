"""Ingest benchmark: messages decoded into columns per second, against the ``mcap`` library's
own stream reader iterating the same files (raw records, no JSON decoding).

Both sides read every file from disk, decompress its chunks and visit every message; ours also
decodes the JSON into typed polars columns and checks it. Timings are the best of ``repeat``
runs, which is the figure least disturbed by other load on the machine. The raw reader runs on
one thread; ours parses JSON on polars' threads while it reads the next files, so the table
also gives the CPU time of each side's best run (all threads).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Message
from mcap.stream_reader import StreamReader

from cachesim.trace.reader import read_episodes, trace_paths


@dataclass(frozen=True)
class IngestResult:
    files: int
    messages: int
    ours_s: float
    mcap_raw_s: float
    ours_cpu_s: float
    mcap_raw_cpu_s: float

    @property
    def ours_rate(self) -> float:
        return self.messages / self.ours_s

    @property
    def mcap_rate(self) -> float:
        return self.messages / self.mcap_raw_s

    @property
    def ratio(self) -> float:
        """Our rate over the raw reader's: >= 1 meets the goal."""
        return self.ours_rate / self.mcap_rate


def _raw(paths: Sequence[Path]) -> int:
    n = 0
    for p in paths:
        with open(p, "rb") as f:
            for rec in StreamReader(f).records:
                if isinstance(rec, Message):
                    n += 1
    return n


def _ours(paths: Sequence[Path]) -> int:
    """Messages decoded: every record of the decision, call and event channels (with format
    1.3's continuation, those of the continued run, of which the run within the budget is a
    part)."""
    n = 0
    for ep in read_episodes(paths):
        decisions = ep.decisions if ep.continued_decisions is None else ep.continued_decisions
        calls = ep.llm_calls if ep.continued_calls is None else ep.continued_calls
        n += decisions.height + calls.height + ep.events.height
    return n


def ingest(paths, repeat: int = 5) -> IngestResult:
    """Time both readers over the same trace files (or directories)."""
    files = trace_paths(paths, include_train=True)
    best = {"ours": (float("inf"), 0.0), "raw": (float("inf"), 0.0)}
    counts = {}
    for _ in range(repeat):
        for name, fn in (("raw", _raw), ("ours", _ours)):
            t, c = time.perf_counter(), time.process_time()
            counts[name] = fn(files)
            run = (time.perf_counter() - t, time.process_time() - c)
            best[name] = min(best[name], run)
    if counts["raw"] != counts["ours"]:
        raise RuntimeError(f"readers disagree on the message count: mcap {counts['raw']}, ours {counts['ours']}")
    return IngestResult(len(files), counts["ours"], best["ours"][0], best["raw"][0], best["ours"][1], best["raw"][1])


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cachesim.trace.bench [TRACES...]``: print the ingest table."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m cachesim.trace.bench", description=__doc__)
    parser.add_argument("paths", nargs="*", default=["traces"], help="trace files or directories (default: traces)")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)
    r = ingest(args.paths, repeat=args.repeat)
    print(f"ingest (best of {args.repeat})                 files  messages      s  messages/s   ratio  CPU s")
    print(f"  cachesim read_episodes -> columns {r.files:6d} {r.messages:9d} {r.ours_s:6.3f} {r.ours_rate:11,.0f}"
          f"  {r.ratio:6.2f}  {r.ours_cpu_s:5.3f}")
    print(f"  mcap StreamReader, raw records    {r.files:6d} {r.messages:9d} {r.mcap_raw_s:6.3f} {r.mcap_rate:11,.0f}"
          f"    1.00  {r.mcap_raw_cpu_s:5.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

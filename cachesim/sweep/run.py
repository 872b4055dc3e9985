"""Run a sweep: skip the trials already in the results folder, run the rest, write as they end.

    run = run_sweep("examples/ablation.toml", out="sweeps/ablation", workers=2)
    run.results()          # polars: one row per trial x episode of this sweep
    summarize(run.results()).render()

Trials are grouped into tasks per corpus (a few trials each, so that a worker decodes a corpus
once and a kill loses little); each finished task's rows become one Parquet part
(:mod:`.store`). A sweep killed at any moment loses only the tasks in flight; running it again
runs exactly the trials missing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from cachesim.argcheck import PATH, expect
from cachesim.engine.run import canonical_strategy
from cachesim.errors import ConfigError
from cachesim.sweep.config import SweepPlan, Trial, load_sweep
from cachesim.sweep.executors import Executor, cpu_count, make_executor, prestart
from cachesim.sweep.progress import Progress
from cachesim.sweep.store import PartSink, ResultStore, unify_schemas
from cachesim.sweep.worker import (
    CACHE_FILE_BYTES,
    DTYPES,
    STREAM_BATCH,
    CorpusRef,
    Task,
    TaskResult,
    TrialTask,
)

TASKS_PER_WORKER = 4
"""Tasks per worker when episodes are kept decoded: enough to balance the load, few enough that
the per-task cost (results sent back, a part written) stays small."""
MAX_CHUNK = 512
"""Trials per task at most when episodes are kept decoded (what a kill can lose per worker: a
few seconds of replay on the paper corpus). Each task's rows are one Parquet part, and each task
has a fixed cost (its lane set, each episode's prepared kernel calls for it, its part): with 128
the moonshot's 120,000 trials were 948 tasks, and one worker's share of the same trials ran in
1.06-1.09 times the time it takes in tasks of 512 (2026-12-25)."""
MAX_STREAM_CHUNK = 64
"""Trials per task at most when streaming (each task decodes its corpus once)."""


@dataclass(frozen=True)
class SweepRun:
    """What one run did: trials run now and found done, wall time, decisions replayed."""

    plan: SweepPlan
    out: Path
    ran: int
    skipped: int
    elapsed_s: float
    decisions: int
    executor: str
    workers: int

    def results(self) -> pl.DataFrame:
        """The rows of this sweep's trials (other trials in the folder are left out)."""
        return ResultStore(self.out).read(self.plan.trial_ids())


def default_out(plan: SweepPlan) -> Path:
    return Path("sweeps") / plan.name


def run_sweep(sweep: SweepPlan | str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
              executor: str | Executor = "local", workers: int | None = None, address: str | None = None,
              stream: bool | None = None, chunk: int | None = None, progress: bool | Progress = False,
              on_result: Callable[[TaskResult], None] | None = None) -> SweepRun:
    """Run the trials of ``sweep`` (a plan or a sweep file) not yet in ``out``.

    ``stream`` overrides the file's ``[sweep] stream`` (None: stream corpora larger than the
    workers' cache). ``chunk`` fixes the trials per task. ``on_result`` is called after each
    task's rows are written.
    """
    expect("sweep", sweep, (SweepPlan, *PATH), "a SweepPlan or a sweep file path")
    expect("out", out, (*PATH, type(None)), "a results folder path or None")
    if isinstance(executor, str):
        prestart(executor, workers)
    if not isinstance(sweep, SweepPlan):
        sweep = load_sweep(sweep)
    plan = sweep
    out_dir = Path(out) if out is not None else default_out(plan)
    if chunk is not None and chunk < 1:
        raise ConfigError(f"chunk must be >= 1; got {chunk!r}")
    store = ResultStore(out_dir)
    store.lock()
    store.reserve(trial_schema(plan.trials))
    t0 = time.perf_counter()
    ex: Executor | None = None
    bar: Progress | None = None
    ran = decisions = 0
    try:
        done = store.done()
        todo = [t for t in plan.trials if t.id not in done]
        skipped = len(plan.trials) - len(todo)
        if todo:
            ex = make_executor(executor, workers, address) if isinstance(executor, str) else executor
            n_workers = ex.workers
        else:
            n_workers = workers or (executor.workers if not isinstance(executor, str) else cpu_count())
        sink = store.sink() if ex is not None and getattr(ex, "shares_disk", False) else None
        tasks = iter_tasks(plan, todo, n_workers, stream=stream if stream is not None else plan.stream, chunk=chunk,
                           sink=sink)
        if progress and todo:
            bar = progress if isinstance(progress, Progress) else Progress(len(todo), skipped=skipped)
        if ex is not None:
            results = ex.map(tasks)
            try:
                for res in results:
                    if res.staged is not None:
                        store.adopt(res.staged, res.schema or {})
                    else:
                        store.write(res.rows)
                    ran += len(res.trial_ids)
                    decisions += res.decisions
                    if bar is not None:
                        bar.update(len(res.trial_ids))
                    if on_result is not None:
                        on_result(res)
            finally:
                close = getattr(results, "close", None)
                if close is not None:
                    close()
    finally:
        if bar is not None:
            bar.close()
        if ex is not None and isinstance(executor, str):
            ex.close()
        store.unlock()
    return SweepRun(plan=plan, out=out_dir, ran=ran, skipped=skipped, elapsed_s=time.perf_counter() - t0,
                    decisions=decisions, executor=ex.name if ex is not None else str(executor),
                    workers=n_workers)


def trial_schema(trials: list[Trial]) -> dict[str, pl.DataType]:
    """The trial columns the rows of ``trials`` carry, with their types (a column typed
    differently by two trials gets the type that holds both): reserved in the results folder so
    every part has them all, null where a knob does not apply."""
    out: dict[str, pl.DataType] = {}
    pairs: set[tuple[str, str]] = set()
    seen: set[str] = set()
    for t in trials:
        if t.config_id not in seen:  # a configuration's columns are typed alike on every corpus and seed
            seen.add(t.config_id)
            pairs.update((name, dtype) for name, _, dtype in t.columns)
    for name, dtype in sorted(pairs):
        out = unify_schemas(out, {name: DTYPES[dtype]}) if name in out else {**out, name: DTYPES[dtype]}
    return out


def make_tasks(plan: SweepPlan, trials: list[Trial], workers: int, *, stream: bool | None = None,
               chunk: int | None = None, sink: PartSink | None = None) -> list[Task]:
    """Group ``trials`` into tasks, per corpus, the trials that differ only in their strategy
    next to each other (:func:`_alike_together`), otherwise in the plan's order (``sink``: where
    their workers write their rows, :class:`~cachesim.sweep.worker.Task`)."""
    return list(iter_tasks(plan, trials, workers, stream=stream, chunk=chunk, sink=sink))


def iter_tasks(plan: SweepPlan, trials: list[Trial], workers: int, *, stream: bool | None = None,
               chunk: int | None = None, sink: PartSink | None = None) -> Iterator[Task]:
    """:func:`make_tasks`, one task at a time: a corpus's tasks are made when the ones before
    have been taken, so workers start on the first while the rest are made (making the
    moonshot's 240 tasks took 1.5 s, all of which the workers used to wait)."""
    by_corpus: dict[str, list[Trial]] = {}
    for t in trials:
        by_corpus.setdefault(t.corpus, []).append(t)
    keys = _Keys()
    for name, group in by_corpus.items():
        group = _alike_together(group, keys)
        c = plan.corpora[name]
        streaming = stream if stream is not None else c.n_bytes > CACHE_FILE_BYTES
        ref = CorpusRef(name=c.name, fingerprint=c.fingerprint, traces=c.traces, n_bytes=c.n_bytes,
                        stream=streaming, batch=STREAM_BATCH, digests=c.digests)
        if chunk is not None:
            size = chunk
        elif streaming:
            size = min(MAX_STREAM_CHUNK, math.ceil(len(group) / workers))
        else:
            size = max(1, min(MAX_CHUNK, math.ceil(len(group) / (workers * TASKS_PER_WORKER))))
        for i in range(0, len(group), size):
            yield Task(ref, tuple(_task(plan, t) for t in group[i:i + size]), plan.models, sink)


@dataclass
class _Keys:
    """Each configuration's keys in :func:`_alike_together` as small ints, kept across the
    corpora of a plan: a configuration's are the same on every corpus, and hashing its configs
    again for every trial was most of the time making the moonshot's tasks took."""

    of: dict[str, tuple[int, int]] = field(default_factory=dict)
    """By config id: the index of its configuration without the strategy, and of its canonical strategy."""
    rests: dict[tuple, int] = field(default_factory=dict)
    canons: dict[Any, int] = field(default_factory=dict)

    def get(self, t: Trial) -> tuple[int, int]:
        k = self.of.get(t.config_id)
        if k is None:
            k = self.of[t.config_id] = (
                self.rests.setdefault((t.policy, t.warm, t.delay, t.engine, t.target_model), len(self.rests)),
                self.canons.setdefault(canonical_strategy(t.strategy), len(self.canons)))
        return k


def _alike_together(group: list[Trial], keys: _Keys | None = None) -> list[Trial]:
    """``group`` with the trials that differ only in their strategy next to each other (in the
    order their configurations first appear), and among them those that replay the same (equal
    after :func:`cachesim.engine.run.canonical_strategy`) right after the first of them, the
    plan's order otherwise kept. A task's lanes then hold together the trials the engine may
    replay once: on every episode (the same canonical strategy), or on some (equal after the
    strategy's ``episode_canonical``, such as updater periods that round to the same steps)."""
    keys = _Keys() if keys is None else keys
    codes = [keys.get(t) for t in group]
    rests: dict[tuple[int, int], int] = {}
    first: dict[tuple[int, int], int] = {}
    rest = [rests.setdefault((k[0], t.seed), i) for i, (t, k) in enumerate(zip(group, codes, strict=True))]
    rank = [first.setdefault((k[1], rest[i]), i) for i, k in enumerate(codes)]
    order = sorted(range(len(group)), key=lambda i: (rest[i], rank[i], i))
    return [group[i] for i in order]


def _task(plan: SweepPlan, t: Trial) -> TrialTask:
    warm = plan.warm_starts[(t.corpus, t.order)] if t.warm else None
    return TrialTask(id=t.id, strategy=t.strategy, policy=t.policy, warm=warm, delay=t.delay, engine=t.engine,
                     seed=t.seed, target_model=t.target_model, columns=t.columns)

"""What a sweep worker does: replay a group of trials on one corpus and return their rows.

A worker process keeps the episodes it decoded, per corpus, for the tasks that follow (least
recently used corpora are dropped past :data:`CACHE_FILE_BYTES` of trace files), so a trace is
decoded once per worker, not once per trial. A corpus marked ``stream`` is never kept: it is
decoded a batch of episodes at a time, each batch replayed by every trial of the task, so memory
does not grow with the corpus. Rows are the same either way: each episode is replayed with its
own generators (:func:`cachesim.replay.replay`), and ``episode`` is its position in the corpus.
"""

from __future__ import annotations

import gc
import hashlib
import os
import pickle
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from cachesim.bounded import memo, remember
from cachesim.engine import EngineConfig, LaneSet, replay_results
from cachesim.errors import TraceError
from cachesim.llm_models import ModelPreset, register_model
from cachesim.metrics import Metrics
from cachesim.policies import WarmStart
from cachesim.pricing import PriceTable
from cachesim.replay import episode_data, plan_lane
from cachesim.sweep.store import PartSink, stage
from cachesim.trace import Episode
from cachesim.trace.reader import episodes_from_contents
from cachesim.trace.records import Contents, read_contents, read_trace_bytes

CACHE_FILE_BYTES = 64 << 20
"""Trace bytes a worker keeps decoded (decoded episodes take about 13 times their file size)."""
STREAM_BATCH = 16
"""Episodes replayed together when streaming."""
STREAM_MESSAGES = 2_000
"""Messages the trace reader decodes in one batch when streaming (a few dozen episodes)."""

DTYPES: dict[str, pl.DataType] = {"bool": pl.Boolean, "int": pl.Int64, "float": pl.Float64, "str": pl.String}


@dataclass(frozen=True)
class CorpusRef:
    """How a worker gets a corpus: its files (``payload``: a one-item tuple holding a handle to
    ``{path: bytes}`` when the traces are shipped instead of read from disk)."""

    name: str
    fingerprint: str
    traces: tuple[str, ...]
    n_bytes: int
    stream: bool
    batch: int = STREAM_BATCH
    payload: tuple[Any, ...] = ()
    digests: tuple[str, ...] = ()
    """Each trace file's sha256 when the sweep was planned (:attr:`cachesim.sweep.config.Corpus.digests`)."""


class TrialTask(NamedTuple):
    """One trial, resolved: configs, warm start and the columns its rows carry (a named tuple:
    a sweep makes one per trial and sends them all to workers, 120,000 in the moonshot)."""

    id: str
    strategy: Any
    policy: Any | None
    warm: WarmStart | None
    delay: Any
    engine: EngineConfig
    seed: int
    target_model: str | None
    columns: tuple[tuple[str, Any, str], ...]


@dataclass(frozen=True)
class Task:
    """Trials on one corpus; ``models``: the user's models they may name (registered by the
    worker before it replays, since a worker process does not see the parent's registrations)."""

    corpus: CorpusRef
    trials: tuple[TrialTask, ...]
    models: tuple[ModelPreset, ...] = ()
    sink: PartSink | None = None
    """Where the worker writes the rows itself (:func:`cachesim.sweep.store.stage`), when it
    shares the results folder's disk; None: they are sent back."""


@dataclass(frozen=True)
class TaskResult:
    """The rows of a task's trials (one per trial x episode; empty when the worker staged them
    as ``staged``, a part of schema ``schema``), the decisions replayed, the episodes this task
    decoded (0 when the worker had them) and the worker's process id."""

    trial_ids: tuple[str, ...]
    rows: pl.DataFrame
    decisions: int
    decoded: int
    pid: int
    staged: str | None = None
    schema: dict[str, pl.DataType] | None = None


class EpisodeCache:
    """Decoded corpora of this process, least recently used dropped past a byte budget.

    What the process holds once a corpus is decoded is left out of the garbage collector's
    scans (``gc.freeze``) until a corpus is dropped: the kept episodes are most of the
    process's objects, and scanning them again and again as each task's results are built was
    5-9 % of a moonshot task."""

    def __init__(self, budget_bytes: int = CACHE_FILE_BYTES) -> None:
        self.budget = budget_bytes
        self.items: OrderedDict[str, tuple[list[Episode], int]] = OrderedDict()

    def get(self, ref: CorpusRef) -> tuple[list[Episode], int]:
        """The corpus's episodes and how many were decoded now."""
        hit = self.items.get(ref.fingerprint)
        if hit is not None:
            self.items.move_to_end(ref.fingerprint)
            return hit[0], 0
        eps = list(_decode(ref))
        self.items[ref.fingerprint] = (eps, ref.n_bytes)
        dropped = False
        while len(self.items) > 1 and sum(n for _, n in self.items.values()) > self.budget:
            self.items.popitem(last=False)
            dropped = True
        if dropped:
            gc.unfreeze()
            gc.collect()
        gc.freeze()
        return eps, len(eps)

    def clear(self) -> None:
        gc.unfreeze()
        self.items.clear()


CACHE = EpisodeCache()


def run_task(task: Task) -> TaskResult:
    """Replay every trial of ``task`` on every episode of its corpus: each episode goes through
    the engine once for all the trials (one lane each, :func:`cachesim.engine.replay_results`:
    one kernel call for the episodes of a batch, its outputs stacked).
    The rows are the ``episodes`` frame of each trial's :class:`~cachesim.replay.Result`, with
    the trial's columns in front, computed for all the trials of a batch at once (one
    :class:`~cachesim.metrics.Metrics` over every trial x episode) instead of one result each."""
    for m in task.models:
        register_model(m, replace=True)
    ref = task.corpus
    lanes = LaneSet([plan_lane(t.strategy, t.policy, t.delay, t.seed, warm=_same_warm(t.warm), engine=t.engine,
                               target_model=t.target_model, record_events=False) for t in task.trials])
    decoded = 0
    if ref.stream:
        batches = _batches(_decode(ref), ref.batch)
    else:
        eps, decoded = CACHE.get(ref)
        batches = iter([eps])
    prices = PriceTable.default()
    frames: list[pl.DataFrame] = []
    sizes: list[int] = []
    offset = 0
    for batch in batches:
        if ref.stream:
            decoded += len(batch)
        m = Metrics(replay_results([episode_data(ep) for ep in batch], lanes), prices)
        cols = dict(m.episode)
        cols["episode"] = np.tile(np.arange(offset, offset + len(batch), dtype=np.int64), len(lanes))
        frames.append(pl.DataFrame(cols))
        sizes.append(len(batch))
        offset += len(batch)
    if not offset:
        return TaskResult(tuple(t.id for t in task.trials), pl.DataFrame(), 0, decoded, os.getpid())
    frame = frames[0] if len(frames) == 1 else pl.concat(frames).gather(_trial_major(sizes, len(lanes)))
    rows = _with_trial_columns(frame, task.trials, offset)
    ids, n_dec = tuple(t.id for t in task.trials), int(frame["decisions"].sum())
    if task.sink is not None:
        path, schema = stage(task.sink, rows)
        return TaskResult(ids, pl.DataFrame(), n_dec, decoded, os.getpid(), str(path), schema)
    return TaskResult(ids, rows, n_dec, decoded, os.getpid())


_WARMS: dict[bytes, WarmStart] = {}
_SEEN: dict[int, tuple[WarmStart, WarmStart]] = {}
_WARMS_KEPT = 64


def _same_warm(warm: WarmStart | None) -> WarmStart | None:
    """The warm start this worker already holds with the same content as ``warm``, if any.
    Each task arrives with its own copy of its trials' warm starts (unpickled anew), and the
    policy's arrays prepared for an episode are kept per warm start object; without this, every
    task would prepare them again for every episode (and keep every copy)."""
    if warm is None:
        return None
    seen = _SEEN.get(id(warm))
    if seen is not None and seen[0] is warm:
        return seen[1]
    key = pickle.dumps(warm, protocol=pickle.HIGHEST_PROTOCOL)
    hit = memo(_WARMS, key, lambda: warm, _WARMS_KEPT)
    remember(_SEEN, id(warm), (warm, hit), _WARMS_KEPT)
    return hit


def _trial_major(sizes: list[int], n_trials: int) -> np.ndarray:
    """The order that puts rows stored batch by batch (each batch trial-major) trial by trial."""
    starts = np.cumsum([0, *(n * n_trials for n in sizes[:-1])])
    return np.concatenate([np.arange(s + k * n, s + (k + 1) * n) for k in range(n_trials)
                           for s, n in zip(starts, sizes, strict=True)])


def _with_trial_columns(frame: pl.DataFrame, trials: tuple[TrialTask, ...], n_eps: int) -> pl.DataFrame:
    """``frame`` (``n_eps`` rows per trial, trial by trial) with each trial's columns in front,
    as concatenating each trial's frame with its columns (``diagonal_relaxed``) gives."""
    shape = [(n, d) for n, _, d in trials[0].columns]
    if all([(n, d) for n, _, d in t.columns] == shape for t in trials):
        index = pl.Series(np.repeat(np.arange(len(trials)), n_eps))
        table = pl.DataFrame([pl.Series(n, [t.columns[k][1] for t in trials], dtype=DTYPES[d])
                              for k, (n, d) in enumerate(shape)])[index]
        names = [n for n, _ in shape]
        return pl.concat([table, frame.select([c for c in frame.columns if c not in names])], how="horizontal")
    names: list[str] = []
    for t in trials:
        names.extend(n for n, _, _ in t.columns if n not in names)
    values = [{n: (v, d) for n, v, d in t.columns} for t in trials]
    first = [n for n, _, _ in trials[0].columns]
    later = [n for n in names if n not in first]
    index = pl.Series(np.repeat(np.arange(len(trials)), n_eps))
    dtypes = {n: {vals[n][1] for vals in values if n in vals} for n in names}
    if all(len(d) == 1 for d in dtypes.values()):
        table = pl.DataFrame([pl.Series(n, [vals[n][0] if n in vals else None for vals in values],
                                        dtype=DTYPES[next(iter(dtypes[n]))]) for n in names])
    else:
        table = pl.concat([pl.DataFrame([pl.Series(n, [v], dtype=DTYPES[d]) for n, v, d in t.columns]) for t in trials],
                          how="diagonal_relaxed")
    table = table[index]
    rest = [c for c in frame.columns if c not in names]
    return pl.concat([table.select(first), frame.select(rest), table.select(later)], how="horizontal")


def _decode(ref: CorpusRef) -> Iterator[Episode]:
    """The corpus's episodes, from the very bytes the sweep planned with: each file's bytes are
    checked against its planned digest before they are decoded (a trace replaced during a sweep
    would otherwise give rows under the old trial ids, and a later run would count them done)."""
    shipped = None
    if ref.payload:
        import ray

        shipped = ray.get(ref.payload[0])
    yield from episodes_from_contents((_planned(ref, k, p, shipped) for k, p in enumerate(ref.traces)),
                                      batch_messages=STREAM_MESSAGES)


def _planned(ref: CorpusRef, k: int, path: str, shipped: dict[str, bytes] | None) -> tuple[str, Contents]:
    """The contents of trace ``k`` of ``ref``, after checking its bytes against the plan."""
    if shipped is not None:
        data = shipped[path]
    else:
        data = read_trace_bytes(path)
    if ref.digests and hashlib.sha256(data).hexdigest() != ref.digests[k]:
        raise TraceError(path, "", f"changed since the sweep was planned (corpus {ref.name!r}): its rows would "
                                   "not belong to the planned trial ids; run the sweep again to plan it anew")
    return path, read_contents(path, data)


def _batches(it: Iterator[Episode], n: int) -> Iterator[list[Episode]]:
    batch: list[Episode] = []
    for ep in it:
        batch.append(ep)
        if len(batch) >= n:
            yield batch
            batch = []
    if batch:
        yield batch

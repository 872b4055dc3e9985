"""Computing the replays the figures need, and flattening results into one frame.

Recipes take already computed values (episodes, :class:`cachesim.replay.Result` objects, polars
frames). This module is the convenience layer that computes them from a trace bundle: a
:class:`Bundle` loads each benchmark x model folder once (optionally only its first episodes,
for quick runs), builds its warm start from the ``train/`` episodes, and :func:`replay_grid`
runs one replay per (benchmark, model, variant).

A *results mapping* is ``{(benchmark, model, variant): Result}``; :func:`results_frame` turns it
into one row per key with the result's aggregates.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from analysis.traceset import TraceSet, trace_set, trace_sets
from cachesim.errors import ConfigError
from cachesim.replay import Result, replay
from cachesim.trace import Episode
from cachesim.warmstart import WarmStart, resolve_warm_start

Key = tuple[str, str, str]
"""``(benchmark, model, variant)``."""

BENCHMARK_ORDER: tuple[str, ...] = ("tdw-mat", "tdw-cook", "tdw-game", "behavior-1k")
MODEL_ORDER: tuple[str, ...] = ("gpt-5", "gpt-5-mini", "gpt-5-nano")


@dataclass(frozen=True)
class Variant:
    """One replay configuration: a label and the arguments of :func:`cachesim.replay.replay`.

    ``warm``: warm-start the cache from the trace set's training episodes (ignored by
    strategies without a cache).
    """

    label: str
    strategy: Any = "agenticcache"
    policy: Any = None
    delay: Any = "recorded"
    warm: bool = True


@dataclass
class Bundle:
    """The evaluation and training episodes of a trace bundle, loaded once per folder.

    ``limit`` / ``train_limit``: use only the first episodes of each folder (by file name).
    ``prefill_from``: the planner model whose training episodes warm-start every model's folder
    of a benchmark, as the artifact does (its prefills come from GPT-5 baseline runs for every
    planner model: ``MECHANICS.md`` 1.5, 2.5, 3.5); None, or a benchmark without that model's
    training episodes: each folder's own ``train/``.
    """

    root: Path
    limit: int | None = None
    train_limit: int | None = None
    prefill_from: str | None = "gpt-5"
    _eval: dict[tuple[str, str], list[Episode]] = field(default_factory=dict, repr=False)
    _train: dict[tuple[str, str], list[Episode]] = field(default_factory=dict, repr=False)
    _warm: dict[tuple[str, str, int], WarmStart | None] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.root = Path(self.root)
        if not self.root.is_dir():
            raise ConfigError(f"trace bundle {str(self.root)!r} is not a directory "
                              "(generate it with `make traces`)")

    def sets(self, benchmarks: Sequence[str] | None = None, models: Sequence[str] | None = None) -> list[TraceSet]:
        """The bundle's folders, in the paper's benchmark and model order."""
        bs = list(benchmarks) if benchmarks is not None else None
        ms = list(models) if models is not None else None
        found = trace_sets(self.root, bs, ms)
        if bs is None and ms is None:
            found.sort(key=lambda s: (_rank(s.benchmark, BENCHMARK_ORDER), _rank(s.model, MODEL_ORDER)))
        return found

    def episodes(self, benchmark: str, model: str) -> list[Episode]:
        key = (benchmark, model)
        if key not in self._eval:
            eps = trace_set(self.root, benchmark, model).episodes("eval", self.limit)
            if not eps:
                raise ConfigError(f"no evaluation traces in {self.root / benchmark / model}")
            self._eval[key] = eps
        return self._eval[key]

    def train(self, benchmark: str, model: str) -> list[Episode]:
        key = (benchmark, model)
        if key not in self._train:
            self._train[key] = trace_set(self.root, benchmark, model).episodes("train", self.train_limit)
        return self._train[key]

    def prefill_model(self, benchmark: str, model: str) -> str:
        """The model whose training episodes warm-start ``benchmark``'s ``model`` folder
        (``prefill_from`` if that folder has training episodes, else ``model``)."""
        src = self.prefill_from
        if src is None or src == model or not (self.root / benchmark / src).is_dir() or not self.train(benchmark, src):
            return model
        return src

    def warm_start(self, benchmark: str, model: str, order: int = 2) -> WarmStart | None:
        """The warm start of ``benchmark``'s ``model`` folder: built from the training episodes of
        :meth:`prefill_model` (None if it has none)."""
        key = (benchmark, self.prefill_model(benchmark, model), order)
        if key not in self._warm:
            train = self.train(benchmark, key[1])
            self._warm[key] = resolve_warm_start(list(train), order) if train else None
        return self._warm[key]


def _rank(name: str, order: Sequence[str]) -> tuple[int, str]:
    return (order.index(name) if name in order else len(order), name)


def run_variant(episodes: Sequence[Episode], variant: Variant, *, warm: WarmStart | None = None,
                seed: int = 0) -> Result:
    """One replay of ``episodes`` with ``variant`` (``warm`` is used when ``variant.warm``)."""
    return replay(episodes, strategy=variant.strategy, policy=variant.policy, delay=variant.delay, seed=seed,
                  prefill=warm if variant.warm else None)


def replay_grid(bundle: Bundle, variants: Iterable[Variant], *, benchmarks: Sequence[str] | None = None,
                models: Sequence[str] | None = None, seed: int = 0) -> dict[Key, Result]:
    """One replay per (trace set of the bundle, variant), keyed ``(benchmark, model, label)``."""
    vs = list(variants)
    labels = [v.label for v in vs]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"variant labels must be unique; got {labels}")
    out: dict[Key, Result] = {}
    for ts in bundle.sets(benchmarks, models):
        eps = bundle.episodes(ts.benchmark, ts.model)
        for v in vs:
            warm = bundle.warm_start(ts.benchmark, ts.model, _order(v)) if v.warm else None
            out[(ts.benchmark, ts.model, v.label)] = run_variant(eps, v, warm=warm, seed=seed)
    if not out:
        raise ConfigError(f"no trace set under {str(bundle.root)!r} matches benchmarks={benchmarks} models={models}")
    return out


def _order(v: Variant) -> int:
    pol = v.policy
    if pol is None:
        return 2
    if isinstance(pol, str):
        from cachesim.policies import policy_config

        pol = policy_config(pol)
    return int(getattr(pol, "order", 2))


TOTAL_COLUMNS: tuple[str, ...] = (
    "episodes", "success_rate", "latency_s", "latency_s_per_episode", "input_tokens", "output_tokens", "cost_usd",
    "llm_calls", "decisions", "hits", "right_hits", "wrong_hits", "misses", "hit_rate", "fallback_latency_s",
    "wait_s", "steps", "wasted_steps", "cache_entries_per_episode", "footprint_bytes_per_episode",
)


def results_frame(results: Mapping[Key, Result]) -> pl.DataFrame:
    """One row per ``(benchmark, model, variant)`` with the result's aggregates
    (:data:`TOTAL_COLUMNS`), in the mapping's order."""
    rows = []
    for (bench, model, variant), r in results.items():
        row: dict[str, Any] = {"benchmark": bench, "model": model, "variant": variant, "strategy": r.strategy}
        for c in TOTAL_COLUMNS:
            if c not in r.totals:
                raise ConfigError(f"result {bench}/{model}/{variant} has no aggregate {c!r}")
            row[c] = r.totals[c]
        rows.append(row)
    schema: dict[str, Any] = {"benchmark": pl.Utf8, "model": pl.Utf8, "variant": pl.Utf8, "strategy": pl.Utf8}
    schema |= {c: pl.Int64 if c in _INT_TOTALS else pl.Float64 for c in TOTAL_COLUMNS}
    return pl.DataFrame(rows, schema=schema)


_INT_TOTALS = {"episodes", "input_tokens", "output_tokens", "llm_calls", "decisions", "hits", "right_hits",
               "wrong_hits", "misses", "steps", "wasted_steps"}


def ordered_keys(keys: Iterable[str], order: Sequence[str]) -> list[str]:
    """Distinct ``keys`` in ``order`` first, others after by name."""
    return sorted(dict.fromkeys(keys), key=lambda k: _rank(k, order))



def paper_order(frame: pl.DataFrame, col: str | None = None, order: Sequence[str] = ()) -> pl.DataFrame:
    """Rows sorted by benchmark and model in the paper's order, then by ``col`` in ``order``
    (values not named go last, by name); the sort is stable."""
    keys = [("benchmark", BENCHMARK_ORDER), ("model", MODEL_ORDER)] + ([(col, order)] if col else [])
    ranks = []
    for c, o in keys:
        rank = {k: i for i, k in enumerate(ordered_keys(frame[c].to_list(), o))}
        ranks.append(pl.col(c).replace_strict(rank, return_dtype=pl.Int64).alias(f"_rank_{c}"))
    tmp = [r.meta.output_name() for r in ranks]
    return frame.with_columns(ranks).sort(tmp, maintain_order=True).drop(tmp)

"""Figure 5 (a pattern-only cache against the full design) and Figure 9 (the ablation).

The four variants are the AgenticCache strategy's two switches, every one warm-started from the
training episodes: *static* (no updates, no replacement: no background query at all, the
pattern-only cache of Figure 5), *updates only* (confirmations and corrections change the cache,
a wrong running plan is never replaced), *replacement only* (a correction replaces the wrong
running plan, the cache never changes) and *full* (both).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import polars as pl
from matplotlib.figure import Figure

from analysis.output import styled
from analysis.plots import Metric, metric_bars
from analysis.runs import Bundle, Key, Variant, paper_order, replay_grid, results_frame
from cachesim.replay import Result

ABLATION: tuple[Variant, ...] = (
    Variant("static", "agenticcache:updates=false,replacement=false"),
    Variant("updates only", "agenticcache:replacement=false"),
    Variant("replacement only", "agenticcache:updates=false"),
    Variant("full", "agenticcache"),
)
ABLATION_ORDER: tuple[str, ...] = tuple(v.label for v in ABLATION)
PATTERN_ONLY = "static"
"""Figure 5's pattern-only cache is the ablation's static variant."""


def run_ablation(bundle: Bundle, *, benchmarks: Sequence[str] | None = None, models: Sequence[str] | None = None,
                 seed: int = 0, variants: Sequence[Variant] = ABLATION) -> dict[Key, Result]:
    """The replays behind Figures 5 and 9 (variants labelled as in :data:`ABLATION`)."""
    return replay_grid(bundle, variants, benchmarks=benchmarks, models=models, seed=seed)


def ablation_frame(results: Mapping[Key, Result]) -> pl.DataFrame:
    """The results' aggregates plus ``hit_accuracy`` (right hits / hits) and
    ``latency_min_per_episode``, rows in the paper's order."""
    f = results_frame(results).with_columns(
        pl.when(pl.col("hits") > 0).then(pl.col("right_hits") / pl.col("hits")).otherwise(None).alias("hit_accuracy"),
        (pl.col("latency_s_per_episode") / 60).alias("latency_min_per_episode"),
        (pl.col("cost_usd") / pl.col("episodes")).alias("cost_usd_per_episode"),
    )
    return paper_order(f, "variant", ABLATION_ORDER)


FIGURE5_METRICS = (
    Metric("success_rate", "success rate (%)", 100),
    Metric("hit_accuracy", "right plans among hits (%)", 100),
    Metric("latency_min_per_episode", "latency per episode (min)"),
)
FIGURE9_METRICS = (
    Metric("success_rate", "success rate (%)", 100),
    Metric("hit_rate", "hit rate (%)", 100),
    Metric("latency_min_per_episode", "latency per episode (min)"),
    Metric("cost_usd_per_episode", "cost per episode (USD)"),
)


@styled
def figure5(frame: pl.DataFrame, *, pattern_only: str = PATTERN_ONLY, full: str = "full",
            title: str = "Figure 5: a pattern-only cache (no updates) against the full design") -> Figure:
    """Success, the share of hits that were the right plan, and latency of the pattern-only
    cache and the full design per benchmark and model; ``frame`` is :func:`ablation_frame`."""
    sub = frame.filter(pl.col("variant").is_in([pattern_only, full]))
    return metric_bars(sub, FIGURE5_METRICS, series="variant", series_order=[pattern_only, full],
                       series_labels={pattern_only: "pattern-only (no updates)", full: "full design"}, title=title)


@styled
def figure9(frame: pl.DataFrame, *, order: Sequence[str] = ABLATION_ORDER,
            title: str = "Figure 9: ablation of cache updates and plan replacement") -> Figure:
    """Success, hit rate, latency and cost of the four variants per benchmark and model;
    ``frame`` is :func:`ablation_frame`."""
    return metric_bars(frame, FIGURE9_METRICS, series="variant", series_order=list(order), title=title)

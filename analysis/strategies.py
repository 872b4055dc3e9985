"""Table 2 (strategies x benchmarks x models) and Figure 8 (hit/miss breakdown, fallback latency).

Both read a results mapping ``{(benchmark, model, variant): Result}`` (:mod:`analysis.runs`);
:func:`run_strategies` computes the one they expect, variants named after the strategies.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import polars as pl
from matplotlib.figure import Figure

from analysis.output import COLORS, HATCHES, nested_xticks, new_figure, styled
from analysis.runs import Bundle, Key, Variant, paper_order, replay_grid, results_frame
from cachesim.errors import ConfigError
from cachesim.replay import Result

STRATEGIES: tuple[str, ...] = ("sync", "parallel", "speculative", "agenticcache")
STRATEGY_LABELS: dict[str, str] = {"sync": "Sync", "parallel": "Parallel", "speculative": "Speculative",
                                   "agenticcache": "AgenticCache"}


def strategy_variants(strategies: Sequence[str] = STRATEGIES) -> list[Variant]:
    """Each strategy with its defaults; the cache is warm-started from the training episodes."""
    return [Variant(label=s, strategy=s, warm=True) for s in strategies]


def run_strategies(bundle: Bundle, *, strategies: Sequence[str] = STRATEGIES, benchmarks: Sequence[str] | None = None,
                   models: Sequence[str] | None = None, seed: int = 0, delay: str = "recorded") -> dict[Key, Result]:
    """The replays behind Table 2 and Figure 8."""
    variants = [Variant(label=v.label, strategy=v.strategy, delay=delay, warm=v.warm) for v in strategy_variants(strategies)]
    return replay_grid(bundle, variants, benchmarks=benchmarks, models=models, seed=seed)


TABLE2_COLUMNS = ("benchmark", "model", "strategy", "episodes", "success (%)", "latency (h)", "tokens (M)",
                  "cost (USD)", "speedup vs sync")


def table2(results: Mapping[Key, Result]) -> pl.DataFrame:
    """Success rate, wall-clock latency summed over episodes (hours), input + output tokens
    (millions) and cost (USD) per strategy, benchmark and model; ``speedup vs sync`` is the
    Sync latency over the strategy's (null without a Sync run of the same benchmark and model)."""
    f = results_frame(results)
    sync = f.filter(pl.col("strategy") == "sync").select(
        "benchmark", "model", pl.col("latency_s").alias("_sync_latency"))
    out = (
        f.join(sync, on=["benchmark", "model"], how="left")
        .with_columns(
            pl.col("strategy").replace_strict(STRATEGY_LABELS, default=pl.col("strategy")).alias("strategy"),
            (100 * pl.col("success_rate")).alias("success (%)"),
            (pl.col("latency_s") / 3600).alias("latency (h)"),
            ((pl.col("input_tokens") + pl.col("output_tokens")) / 1e6).alias("tokens (M)"),
            pl.col("cost_usd").alias("cost (USD)"),
            (pl.col("_sync_latency") / pl.col("latency_s")).alias("speedup vs sync"),
        )
    )
    return paper_order(out, "variant", STRATEGIES).select(TABLE2_COLUMNS)


def hit_miss_frame(results: Mapping[Key, Result], variant: str = "agenticcache") -> pl.DataFrame:
    """Per (benchmark, model) of ``variant``: decisions, right hits, wrong hits, misses, their
    shares and the share of the other decisions (an LLM answer that arrived earlier and was kept
    for the decision: neither a hit nor a miss), the mean fallback latency (s, mean wait per miss) and its 10th/90th percentiles over
    misses (from the event log)."""
    rows = []
    for (bench, model, var), r in results.items():
        if var != variant:
            continue
        t = r.totals
        waits = (r.events.filter(pl.col("kind") == "miss")["wait_s"].to_numpy()
                 if r.events.height else np.zeros(0))
        dec = t["decisions"]
        rows.append({
            "benchmark": bench, "model": model, "decisions": dec, "right_hits": t["right_hits"],
            "wrong_hits": t["wrong_hits"], "misses": t["misses"],
            "right_hit_share": t["right_hits"] / dec if dec else 0.0,
            "wrong_hit_share": t["wrong_hits"] / dec if dec else 0.0,
            "miss_share": t["misses"] / dec if dec else 0.0,
            "answer_share": (dec - t["right_hits"] - t["wrong_hits"] - t["misses"]) / dec if dec else 0.0,
            "fallback_latency_s": t["fallback_latency_s"],
            "fallback_p10_s": float(np.percentile(waits, 10)) if waits.size else None,
            "fallback_p90_s": float(np.percentile(waits, 90)) if waits.size else None,
        })
    if not rows:
        raise ConfigError(f"no result of variant {variant!r}; have: {sorted({k[2] for k in results})}")
    return paper_order(pl.DataFrame(rows))


def _groups(f: pl.DataFrame) -> list[tuple[str, list[str]]]:
    out: dict[str, list[str]] = {}
    for b, m in f.select("benchmark", "model").iter_rows():
        out.setdefault(b, []).append(m)
    return list(out.items())


@styled
def figure8(frame: pl.DataFrame, *, title: str = "Figure 8: cache hits and misses, and fallback latency") -> Figure:
    """(a) Share of decisions that were right hits, wrong hits and misses; (b) mean fallback
    latency (the wait on the LLM per miss) with its 10th-90th percentile range; one bar per
    benchmark and model. ``frame`` is :func:`hit_miss_frame`."""
    groups = _groups(frame)
    slots = sum(len(m) for _, m in groups) + 0.6 * (len(groups) - 1)
    fig, (a, b) = new_figure(max(7.2, 0.62 * slots + 0.8), 5.6, nrows=2)
    xs = [x for pos in nested_xticks(a, groups) for x in pos]
    nested_xticks(b, groups)
    for ax in (a, b):
        ax.tick_params(axis="x", labelsize=7)
    bottom = np.zeros(len(xs))
    parts = (("right_hit_share", "hit, right plan"), ("wrong_hit_share", "hit, wrong plan"), ("miss_share", "miss"),
             ("answer_share", "kept LLM answer"))
    for k, (col, label) in enumerate(parts):
        v = 100 * frame[col].to_numpy()
        a.bar(xs, v, 0.75, bottom=bottom, label=label, color=COLORS[k + 1], hatch=HATCHES[k],
              edgecolor="#1b1b1b", linewidth=0.5)
        bottom += v
    a.set_ylim(0, 100)
    a.set_ylabel("share of decisions (%)")
    a.set_title("(a) hit/miss breakdown", loc="left")
    a.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=4, frameon=False)
    mean = frame["fallback_latency_s"].to_numpy()
    lo = frame["fallback_p10_s"].fill_null(float("nan")).to_numpy()
    hi = frame["fallback_p90_s"].fill_null(float("nan")).to_numpy()
    b.bar(xs, mean, 0.75, color=COLORS[1], edgecolor="#1b1b1b", linewidth=0.5, label="mean wait per miss")
    ok = ~np.isnan(lo)
    b.errorbar(np.asarray(xs)[ok], mean[ok], yerr=[np.clip(mean[ok] - lo[ok], 0, None), np.clip(hi[ok] - mean[ok], 0, None)],
               fmt="none", ecolor=COLORS[0], capsize=3, linewidth=0.8, label="10th-90th percentile")
    b.set_ylabel("fallback latency (s)")
    b.set_title("(b) fallback latency on misses", loc="left")
    b.legend(loc="upper right", frameon=True, framealpha=0.9)
    fig.suptitle(title, x=0.01, ha="left")
    fig.tight_layout(h_pad=2.5)
    return fig

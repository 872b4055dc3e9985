"""A figure the paper does not have: latency and cost as the LLM's latency is scaled.

Every recorded call latency is multiplied by a factor from 0.25x to 4x (the ``recorded`` delay
model's ``scale``), and the synchronous baseline and AgenticCache are replayed at each factor.
With a fast LLM a miss costs little and a wrong cached plan relatively more, so the question is
where caching stops paying: the factor at which AgenticCache's speedup over Sync falls to 1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import polars as pl
from matplotlib.figure import Figure

from analysis.output import COLORS, LINESTYLES, MARKERS, new_figure, styled
from analysis.runs import (
    BENCHMARK_ORDER,
    Bundle,
    Key,
    Variant,
    ordered_keys,
    paper_order,
    replay_grid,
    results_frame,
)
from cachesim.errors import ConfigError
from cachesim.replay import Result

SCALES: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
STRATEGIES: tuple[str, ...] = ("sync", "agenticcache")


def scale_variants(scales: Sequence[float] = SCALES, strategies: Sequence[str] = STRATEGIES) -> list[Variant]:
    return [Variant(f"{s} x{k:g}", s, delay=f"recorded:scale={k!r}", warm=True) for s in strategies for k in scales]


def run_latency_scale(bundle: Bundle, *, scales: Sequence[float] = SCALES, strategies: Sequence[str] = STRATEGIES,
                      benchmarks: Sequence[str] | None = None, models: Sequence[str] | None = None,
                      seed: int = 0) -> dict[Key, Result]:
    """One replay per strategy and latency factor (variants labelled ``"<strategy> x<factor>"``)."""
    if any(not k > 0 for k in scales):
        raise ConfigError(f"latency scales must be > 0; got {list(scales)}")
    return replay_grid(bundle, scale_variants(scales, strategies), benchmarks=benchmarks, models=models, seed=seed)


def latency_scale_frame(results: Mapping[Key, Result]) -> pl.DataFrame:
    """Per benchmark, model, strategy and latency factor (read from each result's resolved delay
    configuration): latency and cost per episode, success rate, hit rate."""
    f = results_frame(results)
    scales = []
    for key, r in results.items():
        delay = r.config.get("delay") or {}
        if delay.get("name") != "recorded" or "scale" not in delay.get("options", {}):
            raise ConfigError(f"result {'/'.join(key)} was not replayed with the recorded delay model and a scale")
        scales.append(float(delay["options"]["scale"]))
    f = f.with_columns(
        pl.Series("scale", scales, dtype=pl.Float64),
        (pl.col("latency_s_per_episode") / 60).alias("latency_min_per_episode"),
        (pl.col("cost_usd") / pl.col("episodes")).alias("cost_usd_per_episode"),
    )
    return paper_order(f.sort("strategy", "scale", maintain_order=True))


def speedup_frame(frame: pl.DataFrame, *, baseline: str = "sync", strategy: str = "agenticcache") -> pl.DataFrame:
    """``speedup`` (baseline latency / strategy latency) and ``cost_ratio`` (strategy cost /
    baseline cost) per benchmark, model and factor."""
    cols = ["benchmark", "model", "scale"]
    base = frame.filter(pl.col("strategy") == baseline).select(
        *cols, pl.col("latency_s_per_episode").alias("_bl"), pl.col("cost_usd_per_episode").alias("_bc"))
    ours = frame.filter(pl.col("strategy") == strategy)
    if base.is_empty() or ours.is_empty():
        raise ConfigError(f"speedup needs results of {baseline!r} and {strategy!r}; have: "
                          f"{sorted(set(frame['strategy'].to_list()))}")
    return paper_order(ours.join(base, on=cols, how="inner").with_columns(
        (pl.col("_bl") / pl.col("latency_s_per_episode")).alias("speedup"),
        (pl.col("cost_usd_per_episode") / pl.col("_bc")).alias("cost_ratio"),
    ).drop("_bl", "_bc").sort("scale", maintain_order=True))


def break_even(scales: Sequence[float], speedups: Sequence[float]) -> float | None:
    """The smallest latency factor at which the speedup reaches 1 from below, interpolated
    linearly in log2(factor) between the two factors around it; None if it never crosses."""
    s = np.log2(np.asarray(scales, dtype=float))
    v = np.asarray(speedups, dtype=float) - 1
    for i in range(len(v) - 1):
        if v[i] < 0 <= v[i + 1]:
            return float(2 ** (s[i] + (s[i + 1] - s[i]) * (-v[i]) / (v[i + 1] - v[i])))
    return None


@styled
def figure_latency_scale(frame: pl.DataFrame, *, baseline: str = "sync", strategy: str = "agenticcache",
                         title: str = "Extra figure (not in the paper): when does caching stop paying?") -> Figure:
    """(a) AgenticCache's speedup over Sync and (b) its cost relative to Sync, against the
    factor applied to every LLM latency; one line per benchmark and model, 1.0 = break-even.
    ``frame`` is :func:`latency_scale_frame`."""
    sp = speedup_frame(frame, baseline=baseline, strategy=strategy)
    fig, (a, b) = new_figure(7.2, 3.2, ncols=2)
    keys = list(dict.fromkeys(sp.select("benchmark", "model").iter_rows()))
    multi_model = len({m for _, m in keys}) > 1
    benches = ordered_keys([k[0] for k in keys], BENCHMARK_ORDER)
    for i, (bench, model) in enumerate(keys):
        c = sp.filter((pl.col("benchmark") == bench) & (pl.col("model") == model))
        label = f"{bench} ({model})" if multi_model else bench
        style = dict(color=COLORS[i % len(COLORS)], linestyle=LINESTYLES[i % len(LINESTYLES)],
                     marker=MARKERS[benches.index(bench) % len(MARKERS)], markersize=4, linewidth=1.3)
        a.plot(c["scale"], c["speedup"], label=label, **style)
        b.plot(c["scale"], 100 * c["cost_ratio"], label=label, **style)
    for ax in (a, b):
        ax.set_xscale("log", base=2)
        scales = sorted(set(sp["scale"].to_list()))
        ax.set_xticks(scales, [f"{k:g}x" for k in scales])
        ax.minorticks_off()
        ax.set_xlabel("LLM latency factor (x recorded)")
    a.axhline(1.0, color="#8c8c8c", linewidth=0.8, linestyle="--")
    a.set_ylabel(f"speedup over {baseline} (x)")
    a.set_title("(a) wall-clock speedup", loc="left")
    b.axhline(100, color="#8c8c8c", linewidth=0.8, linestyle="--")
    b.set_ylabel(f"cost relative to {baseline} (%)")
    b.set_title("(b) cost", loc="left")
    a.legend(loc="best", frameon=True, framealpha=0.9)
    fig.suptitle(title, x=0.01, ha="left")
    fig.tight_layout()
    return fig

"""Figures and tables from the rows of a sweep (:func:`cachesim.sweep.run_sweep`), such as the
sample ``examples/ablation.toml``: the paper's ablation per benchmark, latency and cost against
the LLM latency factor, and the Pareto front of latency against cost.

Every row of a sweep is one trial x episode; a *variant* names a strategy configuration the way
the paper does: ``sync``, and AgenticCache's two switches as in :mod:`analysis.ablation`
(*static*, *updates only*, *replacement only*, *full*). The latency factor is the ``recorded``
delay model's ``scale``. Figures are per-episode means, as in :func:`cachesim.sweep.summarize`.
"""

from __future__ import annotations

from collections.abc import Sequence

import polars as pl
from matplotlib.figure import Figure

from analysis.ablation import ABLATION_ORDER
from analysis.output import COLORS, LINESTYLES, MARKERS, new_figure, styled
from analysis.plots import Metric, metric_bars
from analysis.runs import paper_order
from cachesim.errors import ConfigError
from cachesim.sweep.summary import configurations, pareto_front

BASELINE = "sync"
ORDER: tuple[str, ...] = (BASELINE, *ABLATION_ORDER)
"""Variants in the order the figures show them."""
ALL_MODELS = "all models"
"""The ``model`` of a row pooled over every planner model of a benchmark."""

_SWITCHES = {(False, False): "static", (True, False): "updates only", (False, True): "replacement only",
             (True, True): "full"}


def variant_expr() -> pl.Expr:
    """The variant of a row of sweep rows or configurations: ``static`` .. ``full`` for
    AgenticCache by its ``updates`` and ``replacement`` switches, else the strategy's name."""
    expr = pl.col("strategy")
    for (updates, replacement), label in _SWITCHES.items():
        expr = pl.when((pl.col("strategy") == "agenticcache") & (pl.col("strategy.updates") == updates)
                       & (pl.col("strategy.replacement") == replacement)).then(pl.lit(label)).otherwise(expr)
    return expr.alias("variant")


def _require(frame: pl.DataFrame, columns: Sequence[str], what: str) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ConfigError(f"{what} needs the sweep columns {missing}; the rows have {sorted(frame.columns)}")


def _scale_expr() -> pl.Expr:
    return pl.col("delay.scale").cast(pl.Float64).alias("scale")


def _unique(frame: pl.DataFrame, keys: Sequence[str], what: str) -> None:
    """Each key must be one configuration, else a knob other than the variant's two switches and
    the scale varies and the rows would be averaged over it silently."""
    dup = frame.group_by(keys).agg(pl.col("config_id").n_unique().alias("n")).filter(pl.col("n") > 1)
    if dup.height:
        first = dup.row(0, named=True)
        raise ConfigError(f"{what}: {dict((k, first[k]) for k in keys)} holds {first['n']} configurations; "
                          "filter the rows to one value of every other knob first")


def benchmark_frame(rows: pl.DataFrame, *, by_model: bool = False) -> pl.DataFrame:
    """Per benchmark (and planner model when ``by_model``; else ``model`` is ``"all models"``),
    variant and latency factor: episodes, success rate, hit rate, latency and cost per episode."""
    _require(rows, ("corpus", "benchmark", "config_id", "strategy", "strategy.updates", "strategy.replacement",
                    "delay.scale", "success", "latency_s", "cost_usd", "hits", "decisions"), "benchmark_frame")
    model = (pl.col("corpus").str.split("/").list.last() if by_model else pl.lit(ALL_MODELS)).alias("model")
    f = rows.with_columns(variant_expr(), _scale_expr(), model)
    keys = ["benchmark", "model", "variant", "scale"]
    _unique(f, keys, "benchmark_frame")
    out = f.group_by(keys, maintain_order=True).agg(
        pl.first("strategy"),
        pl.len().alias("episodes"),
        pl.col("success").mean().alias("success_rate"),
        (pl.col("hits").sum() / pl.col("decisions").sum()).fill_nan(0.0).alias("hit_rate"),
        pl.col("latency_s").mean().alias("latency_s_per_episode"),
        pl.col("cost_usd").mean().alias("cost_usd_per_episode"),
    ).with_columns((pl.col("latency_s_per_episode") / 60).alias("latency_min_per_episode"))
    return paper_order(out.sort("scale", maintain_order=True), "variant", ORDER)


def ablation_frame(rows: pl.DataFrame, *, scale: float = 1.0, by_model: bool = False) -> pl.DataFrame:
    """:func:`benchmark_frame` at one latency factor (1.0: the recorded latencies), the frame
    :func:`figure_ablation` draws."""
    f = benchmark_frame(rows, by_model=by_model)
    at = f.filter(pl.col("scale") == scale)
    if at.is_empty():
        raise ConfigError(f"no rows at latency factor {scale!r}; the sweep has {sorted(set(f['scale'].to_list()))}")
    return at


ABLATION_METRICS = (
    Metric("success_rate", "success rate (%)", 100),
    Metric("latency_min_per_episode", "latency per episode (min)"),
)


@styled
def figure_ablation(frame: pl.DataFrame, *, order: Sequence[str] = ABLATION_ORDER,
                    title: str = "Ablation per benchmark: cache updates and plan replacement") -> Figure:
    """Success rate and latency per episode of each variant (bars, in ``order``) per benchmark
    (and model); ``frame`` is :func:`ablation_frame`."""
    scales = sorted(set(frame["scale"].to_list()))
    if len(scales) != 1:
        raise ConfigError(f"figure_ablation needs one latency factor; the frame has {scales}")
    return metric_bars(frame, ABLATION_METRICS, series="variant", series_order=list(order),
                       title=f"{title} (LLM latency x{scales[0]:g})")


def config_frame(rows: pl.DataFrame) -> pl.DataFrame:
    """One row per configuration (:func:`cachesim.sweep.summary.configurations`: per-episode
    means over every corpus and seed) with its ``variant``, latency factor ``scale``, latency in
    minutes and, when the sweep has the baseline, ``speedup`` (baseline latency / latency) and
    ``cost_ratio`` (cost / baseline cost) against ``sync`` at the same factor."""
    _require(rows, ("strategy", "strategy.updates", "strategy.replacement", "delay.scale"), "config_frame")
    f = configurations(rows).with_columns(variant_expr(), _scale_expr())
    _unique(f, ["variant", "scale"], "config_frame")
    f = f.with_columns((pl.col("latency_s") / 60).alias("latency_min"))
    base = f.filter(pl.col("variant") == BASELINE).select(
        "scale", pl.col("latency_s").alias("_bl"), pl.col("cost_usd").alias("_bc"))
    if base.height:
        f = f.join(base, on="scale", how="left", maintain_order="left").with_columns(
            (pl.col("_bl") / pl.col("latency_s")).alias("speedup"),
            (pl.col("cost_usd") / pl.col("_bc")).alias("cost_ratio"),
        ).drop("_bl", "_bc")
    rank = {v: i for i, v in enumerate(ORDER)}
    return f.sort(pl.col("variant").replace_strict(rank, default=len(ORDER), return_dtype=pl.Int64),
                  "variant", "scale")


def _series(frame: pl.DataFrame, order: Sequence[str] | None) -> list[str]:
    have = list(dict.fromkeys(frame["variant"].to_list()))
    if order is None:
        return [v for v in ORDER if v in have] + [v for v in have if v not in ORDER]
    missing = [v for v in order if v not in have]
    if missing:
        raise ConfigError(f"no configuration of variant {missing[0]!r}; have: {have}")
    return list(order)


def _style(i: int) -> dict:
    return dict(color=COLORS[i % len(COLORS)], marker=MARKERS[i % len(MARKERS)],
                linestyle=LINESTYLES[i % len(LINESTYLES)], markersize=5, linewidth=1.3)


def _factor_axis(ax, scales: Sequence[float]) -> None:
    ax.set_xscale("log", base=2)
    ax.set_xticks(list(scales), [f"{k:g}x" for k in scales])
    ax.minorticks_off()
    ax.set_xlabel("LLM latency factor (x recorded)")


@styled
def figure_scale(frame: pl.DataFrame, *, order: Sequence[str] | None = None,
                 title: str = "Latency and cost as every LLM latency is scaled") -> Figure:
    """(a) latency and (b) cost per episode against the LLM latency factor, one line per
    variant; ``frame`` is :func:`config_frame`."""
    series = _series(frame, order)
    scales = sorted(set(frame["scale"].to_list()))
    fig, (a, b) = new_figure(7.2, 3.2, ncols=2)
    for i, v in enumerate(series):
        c = frame.filter(pl.col("variant") == v).sort("scale")
        a.plot(c["scale"], c["latency_min"], label=v, **_style(i))
        b.plot(c["scale"], c["cost_usd"], label=v, **_style(i))
    for ax in (a, b):
        _factor_axis(ax, scales)
    a.set_ylabel("latency per episode (min)")
    a.set_title("(a) latency", loc="left")
    b.set_ylabel("cost per episode (USD)")
    b.set_ylim(bottom=0)
    b.set_title("(b) LLM cost", loc="left")
    a.legend(loc="upper left", frameon=True, framealpha=0.9)
    fig.suptitle(title, x=0.01, ha="left")
    fig.tight_layout()
    return fig


def pareto_table(frame: pl.DataFrame, *, by: str | None = "scale") -> pl.DataFrame:
    """The configurations of ``frame`` (:func:`config_frame`) that no other one beats on both
    latency and cost (:func:`cachesim.sweep.summary.pareto_front`), within each value of ``by``
    (None: over all), fastest first: variant, scale, latency (min), cost (USD), success and hit
    rate per episode."""
    groups = [frame] if by is None else [g for _, g in frame.sort(by).group_by(by, maintain_order=True)]
    front = pl.concat([pareto_front(g) for g in groups])
    return front.select("variant", "scale", pl.col("latency_min").alias("latency (min)"),
                        pl.col("cost_usd").alias("cost (USD)"), pl.col("success_rate").alias("success"),
                        pl.col("hit_rate").alias("hit rate"), "label")


@styled
def figure_pareto(frame: pl.DataFrame, *, order: Sequence[str] | None = None,
                  title: str = "Latency against cost: the Pareto front at each LLM latency factor") -> Figure:
    """Every configuration of ``frame`` (:func:`config_frame`) as latency against cost per
    episode, one marker per variant; the configurations on the front at the same latency factor
    (:func:`pareto_table`) ringed and joined by a line, each factor's group labelled."""
    series = _series(frame, order)
    fig, ax = new_figure(7.2, 3.6)
    for i, v in enumerate(series):
        c = frame.filter(pl.col("variant") == v).sort("scale")
        st = _style(i)
        ax.plot(c["latency_min"], c["cost_usd"], linestyle="none", marker=st["marker"], color=st["color"],
                markeredgecolor="white", markeredgewidth=0.5, markersize=7.5, label=v, zorder=3)
    front = pareto_table(frame)
    for k, (_, g) in enumerate(front.group_by("scale", maintain_order=True)):
        ax.plot(g["latency (min)"], g["cost (USD)"], color="#1b1b1b", linewidth=0.9, linestyle="--", zorder=2,
                label="Pareto front\n(per factor)" if k == 0 else None)
        ax.scatter(g["latency (min)"], g["cost (USD)"], s=130, facecolors="none", edgecolors="#1b1b1b",
                   linewidths=0.8, zorder=4, label="on the front" if k == 0 else None)
    lo_y, hi_y = frame["cost_usd"].min(), frame["cost_usd"].max()
    pad = 0.08 * (hi_y - lo_y or hi_y or 1.0)
    for scale, g in frame.group_by("scale"):
        ax.annotate(f"x{scale[0]:g}", xy=(g["latency_min"].mean(), hi_y + pad), ha="center", va="bottom",
                    fontsize=8, fontweight="bold")
    ax.set_xscale("log", base=2)
    ax.minorticks_off()
    ticks = _log_ticks(frame["latency_min"].min(), frame["latency_min"].max())
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.set_xlabel("latency per episode (min, log scale)")
    ax.set_ylabel("cost per episode (USD)")
    ax.set_ylim(max(lo_y - 2 * pad, 0), hi_y + 3 * pad)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.suptitle(title, x=0.01, ha="left")
    fig.text(0.01, -0.01, "Bold labels: the LLM latency factor of each group of configurations. Lower left is better.", fontsize=7,
             ha="left", va="top")
    fig.tight_layout()
    return fig


def _log_ticks(lo: float, hi: float) -> list[float]:
    steps = (1, 1.5, 2, 3, 4, 6, 8)
    out = []
    decade = 10.0 ** -3
    while decade <= hi * 10:
        out += [s * decade for s in steps if lo * 0.8 <= s * decade <= hi * 1.2]
        decade *= 10
    return out or [lo, hi]


def conclusion(configs: pl.DataFrame, ablation: pl.DataFrame, *, variant: str = "full") -> str:
    """What the sweep shows, in Markdown, computed from :func:`config_frame` and
    :func:`ablation_frame`: ``variant`` against Sync at the ablation's latency factor, how its
    speedup moves with the factor (and where it falls to 1, if it does), which variants are on
    the latency-cost front at every factor, and the benchmark where it loses most success."""
    from analysis.sensitivity import break_even

    if "speedup" not in configs.columns:
        raise ConfigError(f"conclusion needs the {BASELINE!r} baseline in the sweep; have "
                          f"{sorted(set(configs['variant'].to_list()))}")
    scale = float(ablation["scale"][0])
    ours = configs.filter(pl.col("variant") == variant).sort("scale")
    if ours.is_empty():
        raise ConfigError(f"conclusion: no configuration of variant {variant!r}; have "
                          f"{sorted(set(configs['variant'].to_list()))}")
    at = ours.filter(pl.col("scale") == scale)
    base = configs.filter((pl.col("variant") == BASELINE) & (pl.col("scale") == scale))
    if at.is_empty() or base.is_empty():
        raise ConfigError(f"conclusion: {variant!r} and {BASELINE!r} need a configuration at factor {scale:g}")
    r, b = at.row(0, named=True), base.row(0, named=True)
    lines = [f"- At LLM latency x{scale:g}, **{variant}** takes {r['latency_min']:.1f} min per episode against "
             f"{BASELINE}'s {b['latency_min']:.1f} min ({r['speedup']:.2f}x faster), at "
             f"{100 * r['cost_ratio']:.0f} % of its LLM cost, with success {100 * r['success_rate']:.0f} % against "
             f"{100 * b['success_rate']:.0f} % ({r['episodes']} episodes each)."]
    scales, speedups = ours["scale"].to_list(), ours["speedup"].to_list()
    crossing = break_even(scales, speedups)
    trend = (f"- Its speedup over {BASELINE} goes from {speedups[0]:.2f}x at x{scales[0]:g} to "
             f"{speedups[-1]:.2f}x at x{scales[-1]:g}")
    if crossing is not None:
        trend += f"; it reaches 1 at about x{crossing:.2g}: below that factor caching does not pay."
    elif min(speedups) >= 1:
        trend += f": faster than {BASELINE} at every factor swept."
    else:
        trend += f": slower than {BASELINE} at " + ", ".join(f"x{k:g}" for k, s in zip(scales, speedups,
                                                                                  strict=True) if s < 1) + "."
    lines.append(trend)
    fastest = [configs.filter(pl.col("scale") == k).sort("latency_s", "config_id").row(0, named=True)["variant"]
               for k in sorted(set(configs["scale"].to_list()))]
    lines.append("- Fastest variant at every factor: " + (f"**{fastest[0]}**." if len(set(fastest)) == 1 else
                 ", ".join(f"x{k:g}: {v}" for k, v in zip(sorted(set(configs['scale'].to_list())), fastest,
                                                          strict=True)) + "."))
    front = pareto_table(configs)
    n_scales = front["scale"].n_unique()
    counts = front.group_by("variant").len()
    always = [v for v in _series(configs, None) if v in set(counts.filter(pl.col("len") == n_scales)["variant"])]
    never = [v for v in _series(configs, None) if v not in set(counts["variant"])]
    lines.append(f"- On the latency-cost Pareto front at every factor: {', '.join(always) or 'no variant'}; "
                 f"never on it: {', '.join(never) or 'none'}.")
    per = ablation.filter(pl.col("variant").is_in([variant, BASELINE])).pivot(
        "variant", index=["benchmark", "model"], values="success_rate")
    drop = per.with_columns((pl.col(BASELINE) - pl.col(variant)).alias("drop")).sort("drop", descending=True)
    worst = drop.row(0, named=True)
    where = worst["benchmark"] + ("" if worst["model"] == ALL_MODELS else f" ({worst['model']})")
    if worst["drop"] > 0:
        lines.append(f"- The price is success: on {where}, {variant} succeeds {100 * worst[variant]:.0f} % "
                     f"against {BASELINE}'s {100 * worst[BASELINE]:.0f} % (the largest drop of "
                     f"{drop.height} benchmarks).")
    else:
        lines.append(f"- {variant} succeeds as often as {BASELINE} on every benchmark at x{scale:g}.")
    return "\n".join(lines)

"""Figure 10: plan execution accuracy over steps, per planner model.

Plan execution accuracy at step t is (steps spent on the reference plans - steps spent on wrong,
replaced or undone plans, both up to t) / t, per agent (:meth:`cachesim.replay.Result.accuracy_over_steps`).
A curve is its mean over the agent-episodes that are still running at t.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import polars as pl
from matplotlib.figure import Figure

from analysis.output import COLORS, LINESTYLES, MARKERS, new_figure, styled
from analysis.runs import BENCHMARK_ORDER, MODEL_ORDER, Key, ordered_keys
from cachesim.errors import ConfigError
from cachesim.replay import Result


def accuracy_curve(result: Result) -> pl.DataFrame:
    """``step`` (1..longest episode), ``accuracy`` (mean over the agent-episodes running at that
    step) and ``agents`` (how many) of one result."""
    if result.plans.is_empty():
        raise ConfigError("accuracy_curve: the result has no plan log (replay with record_events=True)")
    curves = []
    for ep_id, agent in result.summary.select("episode_id", "agent").iter_rows():
        curves.append(result.accuracy_over_steps(ep_id, agent))
    n = max((len(c) for c in curves), default=0)
    total = np.zeros(n)
    count = np.zeros(n, dtype=np.int64)
    for c in curves:
        total[: len(c)] += c
        count[: len(c)] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return pl.DataFrame({"step": np.arange(1, n + 1, dtype=np.int64), "accuracy": mean, "agents": count})


def accuracy_curves(results: Mapping[Key, Result], variant: str = "agenticcache") -> pl.DataFrame:
    """:func:`accuracy_curve` of every result of ``variant``, with ``benchmark`` and ``model``."""
    frames = [accuracy_curve(r).with_columns(pl.lit(b).alias("benchmark"), pl.lit(m).alias("model"))
              for (b, m, v), r in results.items() if v == variant]
    if not frames:
        raise ConfigError(f"no result of variant {variant!r}; have: {sorted({k[2] for k in results})}")
    return pl.concat(frames).select("benchmark", "model", "step", "accuracy", "agents")


@styled
def figure10(curves: pl.DataFrame, *, min_agents: int = 1, step_units: Mapping[str, str] | None = None,
             title: str = "Figure 10: plan execution accuracy over steps") -> Figure:
    """One panel per benchmark, one line per model; steps where fewer than ``min_agents``
    agent-episodes are still running are left out. ``step_units`` names the environment step
    per benchmark for the x label (default ``frames`` for TDW-MAT, ``steps`` otherwise)."""
    benches = ordered_keys(curves["benchmark"].to_list(), BENCHMARK_ORDER)
    models = ordered_keys(curves["model"].to_list(), MODEL_ORDER)
    ncols = min(len(benches), 2)
    nrows = -(-len(benches) // ncols)
    fig, axes = new_figure(3.6 * ncols, 2.7 * nrows + 0.3, ncols=ncols, nrows=nrows, squeeze=False)
    units = {"tdw-mat": "frames", **(step_units or {})}
    for ax, bench in zip(axes.flat, benches, strict=False):
        for k, model in enumerate(models):
            c = curves.filter((pl.col("benchmark") == bench) & (pl.col("model") == model) & (pl.col("agents") >= min_agents))
            if c.is_empty():
                continue
            x = c["step"].to_numpy()
            y = 100 * c["accuracy"].to_numpy()
            ax.plot(x, y, color=COLORS[k % len(COLORS)], linestyle=LINESTYLES[k % len(LINESTYLES)],
                    marker=MARKERS[k % len(MARKERS)], markevery=max(len(x) // 8, 1), markersize=4, linewidth=1.3,
                    label=model)
        ax.set_title(bench, loc="left")
        ax.set_xlabel(f"environment step ({units.get(bench, 'steps')})")
        ax.set_ylabel("plan execution accuracy (%)")
        ax.set_ylim(min(0, ax.get_ylim()[0]), 100)
        ax.axhline(0, color="#8c8c8c", linewidth=0.6)
    axes.flat[0].legend(loc="lower right", frameon=True, framealpha=0.9)
    for ax in list(axes.flat)[len(benches):]:
        ax.set_visible(False)
    fig.suptitle(title, x=0.01, ha="left")
    fig.tight_layout()
    return fig

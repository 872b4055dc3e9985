"""Plot shapes shared by several recipes: grouped bars of a few metrics per benchmark and model."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import polars as pl
from matplotlib.figure import Figure

from analysis.output import bar_groups, new_figure
from cachesim.errors import ConfigError


@dataclass(frozen=True)
class Metric:
    """A column of a results frame, how to show it (``label`` with its unit), and a factor
    applied to the column's values first (100 for shares shown in %, 1/60 for s -> min)."""

    column: str
    label: str
    factor: float = 1.0


def group_label(benchmark: str, model: str, models: Sequence[str]) -> str:
    """``benchmark`` alone when every group has the same model, else ``benchmark`` and ``model``
    on two lines."""
    return benchmark if len(set(models)) == 1 else f"{benchmark}\n{model}"


def metric_bars(frame: pl.DataFrame, metrics: Sequence[Metric], *, series: str, series_order: Sequence[str],
                series_labels: dict[str, str] | None = None, title: str, width: float = 7.2,
                panel_height: float = 2.3) -> Figure:
    """One panel per metric; in each, one group of bars per (benchmark, model) of ``frame`` (in
    its row order) and one bar per value of ``series`` (in ``series_order``)."""
    missing = [s for s in series_order if s not in set(frame[series].to_list())]
    if missing:
        raise ConfigError(f"no rows with {series}={missing[0]!r}; have: {sorted(set(frame[series].to_list()))}")
    keys = list(dict.fromkeys(frame.select("benchmark", "model").iter_rows()))
    models = [m for _, m in keys]
    labels = [group_label(b, m, models) for b, m in keys]
    width = max(width, 0.8 * len(keys) + 0.8)
    fig, axes = new_figure(width, panel_height * len(metrics) + 0.4, nrows=len(metrics), squeeze=False)
    names = series_labels or {}
    for ax, met in zip(axes[:, 0], metrics, strict=True):
        values: dict[str, list[float]] = {}
        for s in series_order:
            sub = frame.filter(pl.col(series) == s)
            by_key = {(b, m): v for b, m, v in sub.select("benchmark", "model", met.column).iter_rows()}
            values[names.get(s, s)] = [met.factor * by_key[k] if by_key.get(k) is not None else float("nan")
                                       for k in keys]
        bar_groups(ax, labels, values)
        ax.tick_params(axis="x", labelsize=7)
        ax.set_ylabel(met.label)
        ax.grid(axis="x", visible=False)
    axes[0, 0].legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=min(len(series_order), 4), frameon=False)
    fig.suptitle(title, x=0.01, ha="left")
    fig.tight_layout()
    return fig

"""The one-screen summary of a sweep: the best configuration per metric, and the Pareto front
of latency against cost.

A *configuration* is a trial without its corpus and seed (the ``config_id`` column): its
figures are per-episode means over every corpus and seed it ran on, so configurations that ran
on the same episodes compare directly. Labels name only the knobs that differ between the
configurations.
"""

from __future__ import annotations

from dataclasses import dataclass

import polars as pl

CONFIG_PREFIXES = ("strategy", "policy", "delay", "engine")
LABEL_COLUMNS_EXTRA = ("warm", "target_model")

METRICS: tuple[tuple[str, str, str], ...] = (
    ("success_rate", "max", "success rate"),
    ("latency_s", "min", "latency s/episode"),
    ("cost_usd", "min", "cost $/episode"),
    ("tokens", "min", "tokens/episode"),
    ("hit_rate", "max", "hit rate"),
    ("accuracy", "max", "plan accuracy"),
)
"""``(column of the configuration table, best is max or min, label)``."""

FRONT_ROWS = 12
LABEL_WIDTH = 72


@dataclass(frozen=True)
class Summary:
    """``configs``: one row per configuration (metrics, episodes, trials, label);
    ``best``: ``(metric label, direction, value, configuration label)``, the first by
    ``config_id`` among ties, which are counted in the label; ``front``: the
    Pareto-optimal configurations by latency then cost."""

    configs: pl.DataFrame
    best: tuple[tuple[str, str, float, str], ...]
    front: pl.DataFrame
    trials: int
    rows: int

    def render(self, title: str = "sweep") -> str:
        if self.configs.height == 0:
            return f"{title}: no results"
        n_ep = self.configs["episodes"]
        eps = f"{n_ep.min()}" if n_ep.min() == n_ep.max() else f"{n_ep.min()}-{n_ep.max()}"
        lines = [f"{title}: {self.configs.height} configurations, {self.trials} trials, {self.rows} rows "
                 f"({eps} episodes per configuration)", "",
                 "best configuration per metric (per-episode means):"]
        w = max(len(m) for m, *_ in self.best) + 6 if self.best else 10
        for metric, how, value, label in self.best:
            lines.append(f"  {(metric + ' (' + how + ')'):<{w}} {_num(value):>10}  {_cut(label)}")
        lines += ["", f"Pareto front, latency against cost ({self.front.height} of {self.configs.height}, fastest first):",
                  f"  {'latency s':>10} {'cost $':>10} {'success':>8} {'hit rate':>8}  configuration"]
        for r in self.front.head(FRONT_ROWS).iter_rows(named=True):
            lines.append(f"  {_num(r['latency_s']):>10} {_num(r['cost_usd']):>10} {r['success_rate']:>8.3f} "
                         f"{r['hit_rate']:>8.3f}  {_cut(r['label'])}")
        if self.front.height > FRONT_ROWS:
            lines.append(f"  ... {self.front.height - FRONT_ROWS} more")
        return "\n".join(lines)


def config_columns(frame: pl.DataFrame) -> list[str]:
    """The columns that describe a configuration (not the corpus, the seed or the metrics),
    strategy first, then policy, delay model, engine."""
    cols = [c for c in frame.columns
            if c in CONFIG_PREFIXES or c in LABEL_COLUMNS_EXTRA or c.split(".", 1)[0] in CONFIG_PREFIXES]
    return sorted(cols, key=_rank)


def _rank(c: str) -> tuple[int, int, str]:
    kind = "policy" if c == "warm" else c.split(".", 1)[0]
    k = CONFIG_PREFIXES.index(kind) if kind in CONFIG_PREFIXES else len(CONFIG_PREFIXES)
    return (k, 0 if c in CONFIG_PREFIXES else 1, c)


def configurations(rows: pl.DataFrame) -> pl.DataFrame:
    """One row per configuration: per-episode means of the metrics, counts, and a label."""
    cfg_cols = config_columns(rows)
    agg = rows.group_by("config_id", maintain_order=True).agg(
        pl.len().alias("episodes"),
        pl.col("trial_id").n_unique().alias("trials"),
        pl.col("success").mean().alias("success_rate"),
        pl.col("latency_s").mean().alias("latency_s"),
        pl.col("cost_usd").mean().alias("cost_usd"),
        (pl.col("input_tokens") + pl.col("output_tokens")).mean().alias("tokens"),
        (pl.col("hits").sum() / pl.col("decisions").sum()).fill_nan(0.0).alias("hit_rate"),
        pl.col("accuracy").mean().alias("accuracy"),
        pl.col("llm_calls").mean().alias("llm_calls"),
        *[pl.col(c).first() for c in cfg_cols],
    )
    return agg.with_columns(pl.Series("label", _labels(agg, cfg_cols), dtype=pl.String)).sort("config_id")


def pareto_front(configs: pl.DataFrame, x: str = "latency_s", y: str = "cost_usd") -> pl.DataFrame:
    """The configurations no other one beats on both ``x`` and ``y`` (lower is better), by
    ``x`` then ``y``; of identical points the first by ``config_id`` is kept."""
    pts = configs.sort([x, y, "config_id"])
    keep = []
    best_y = float("inf")
    for i, yv in enumerate(pts[y].to_list()):
        if yv < best_y:
            keep.append(i)
            best_y = yv
    return pts[keep]


def summarize(rows: pl.DataFrame) -> Summary:
    """Summarise the rows of a sweep (:meth:`~cachesim.sweep.SweepRun.results`)."""
    if rows.height == 0:
        empty = pl.DataFrame()
        return Summary(empty, (), empty, 0, 0)
    configs = configurations(rows)
    best = []
    for col, how, label in METRICS:
        ordered = configs.sort([col, "config_id"], descending=[how == "max", False])
        top = ordered.row(0, named=True)
        tied = int((ordered[col] == top[col]).sum()) - 1
        best.append((label, how, float(top[col]), top["label"] + (f" (and {tied} tied)" if tied else "")))
    return Summary(configs, tuple(best), pareto_front(configs), int(rows["trial_id"].n_unique()), rows.height)


def _labels(configs: pl.DataFrame, cols: list[str]) -> list[str]:
    """``agenticcache updates=false scale=0.5``: the plug-in names that differ, and each knob
    that differs between configurations of the same plug-in (engine knobs, ``warm`` and
    ``target_model`` between all)."""
    everywhere = object()
    shown: dict[str, object] = {}
    for c in cols:
        kind = "policy" if c == "warm" else (c.split(".", 1)[0] if "." in c else None)
        if c in CONFIG_PREFIXES:
            if configs[c].drop_nulls().n_unique() > 1:
                shown[c] = everywhere
        elif kind in ("strategy", "policy", "delay") and kind in configs.columns:   # no policy column: no strategy had one
            groups = configs.group_by(kind).agg(pl.col(c).n_unique().alias("n")).filter(pl.col("n") > 1)
            if groups.height:
                shown[c] = set(groups[kind].to_list())
        elif configs[c].n_unique() > 1:
            shown[c] = everywhere
    if not shown:
        return ["(the only configuration)"] * configs.height
    tails = [c.split(".", 1)[-1] for c in shown]
    short = {c: (t if "." in c and tails.count(t) == 1 and t not in shown else c) for c, t in zip(shown, tails, strict=True)}
    out = []
    for r in configs.iter_rows(named=True):
        parts = []
        for c, where in shown.items():
            kind = "policy" if c == "warm" else c.split(".", 1)[0]
            if where is not everywhere and r[kind] not in where:  # type: ignore[operator]
                continue
            v = r[c]
            if c in CONFIG_PREFIXES:
                if v is not None:
                    parts.append(str(v))
            else:
                parts.append(f"{short[c]}={_value(v)}")
        out.append(" ".join(parts) or "(defaults)")
    return out


def _value(v: object) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _num(x: float) -> str:
    if x == 0:
        return "0"
    if abs(x) >= 1000:
        return f"{x:,.0f}"
    if abs(x) >= 10:
        return f"{x:.1f}"
    if abs(x) >= 0.01:
        return f"{x:.3f}"
    return f"{x:.2e}"


def _cut(s: str) -> str:
    return s if len(s) <= LABEL_WIDTH else s[:LABEL_WIDTH - 3] + "..."

"""Per-group statistics over episodes, as trace-driven simulators report them: for each group
(benchmark x model x strategy, or one strategy pooled), the mean per episode of success,
wall-clock latency and tokens with a 95 % confidence interval over episodes, and the
percentiles of per-episode latency.

The interval is Student's t (mean +- t(0.975, n-1) * sd / sqrt(n), the sample standard
deviation): the episodes of a group are the independent draws, and success is a fraction per
episode (sub-goals), not a 0/1 outcome, so a binomial interval would not fit. One episode gives
no interval (null). Percentiles interpolate linearly between order statistics (numpy's
default). Sums use :func:`math.fsum`, so the figures do not depend on the row order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import polars as pl

from cachesim.errors import ConfigError

LEVEL = 0.95
PERCENTILES = (50, 90, 99)
FIGURES = {"success": "success", "latency_s": "latency_s", "tokens": "tokens"}
"""Reported name -> the per-episode column it is computed from (``tokens`` is input + output)."""


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile (p > 0.5) of Student's t with ``df`` degrees of freedom, from the
    exact finite series of its distribution for integer ``df`` (Abramowitz and Stegun 26.7.3-4),
    solved by bisection to double precision (no scipy needed)."""
    if not 0.5 < p < 1.0 or df < 1:
        raise ConfigError(f"t_quantile needs 0.5 < p < 1 and df >= 1; got p={p!r}, df={df!r}")
    target = 2.0 * p - 1.0   # P(|T| < t)

    def central(t: float) -> float:
        theta = math.atan(t / math.sqrt(df))
        s, c2 = math.sin(theta), math.cos(theta) ** 2
        if df % 2:
            term, acc = math.cos(theta), 0.0
            if df > 1:
                acc = term
                for k in range(3, df - 1, 2):
                    term *= c2 * (k - 1) / k
                    acc += term
            return 2.0 / math.pi * (theta + s * acc)
        term, acc = 1.0, 1.0
        for k in range(2, df - 1, 2):
            term *= c2 * (k - 1) / k
            acc += term
        return s * acc

    lo, hi = 0.0, 1.0
    while central(hi) < target:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if central(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def mean_ci(values: Sequence[float] | np.ndarray, level: float = LEVEL) -> tuple[float, float | None, float | None]:
    """Mean of ``values`` and the bounds of its ``level`` t interval (None for one value)."""
    x = [float(v) for v in values]
    n = len(x)
    if n == 0:
        raise ConfigError("mean_ci: no values")
    mean = math.fsum(x) / n
    if n == 1:
        return mean, None, None
    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in x) / (n - 1))
    half = t_quantile(0.5 + level / 2.0, n - 1) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def episode_stats(episodes: pl.DataFrame, by: Sequence[str]) -> pl.DataFrame:
    """One row per group of ``by`` (in the order groups first appear in ``episodes``): the
    number of episodes, for each of :data:`FIGURES` the mean per episode with ``_lo`` / ``_hi``
    bounds of its 95 % interval, and ``latency_p50`` / ``_p90`` / ``_p99`` in seconds.
    ``episodes`` is a replay's ``episodes`` frame (several may be concatenated, with the
    columns of ``by`` added)."""
    missing = [c for c in (*by, "success", "latency_s", "input_tokens", "output_tokens") if c not in episodes.columns]
    if missing:
        raise ConfigError(f"episode_stats: the episodes frame has no column {', '.join(map(repr, missing))}")
    frame = episodes.with_columns((pl.col("input_tokens") + pl.col("output_tokens")).alias("tokens"))
    keys = list(by)
    rows = []
    for key, g in frame.group_by(keys, maintain_order=True):
        row: dict[str, object] = dict(zip(keys, key, strict=True))
        row["episodes"] = g.height
        for name, col in FIGURES.items():
            m, lo, hi = mean_ci(g[col].to_list())
            row[name], row[f"{name}_lo"], row[f"{name}_hi"] = m, lo, hi
        lat = g["latency_s"].to_numpy().astype(np.float64)
        for q in PERCENTILES:
            row[f"latency_p{q}"] = float(np.percentile(lat, q))
        rows.append(row)
    schema = {k: frame.schema[k] for k in keys} | {"episodes": pl.Int64} | {
        f"{n}{s}": pl.Float64 for n in FIGURES for s in ("", "_lo", "_hi")} | {f"latency_p{q}": pl.Float64 for q in PERCENTILES}
    return pl.DataFrame(rows, schema=schema) if rows else pl.DataFrame(schema=schema)

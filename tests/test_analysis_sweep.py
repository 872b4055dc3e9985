"""The recipes on sweep rows (:mod:`analysis.sweep`): means equal to the rows they come from,
speedups and fronts in closed form or by brute force, loud errors on ambiguous rows, readable
figures, and the whole chain on the rows of the sample sweep replayed on a small synthetic bundle.

Most tests use hand-built rows: two benchmarks x two models, Sync and the four AgenticCache
variants at three latency factors, two episodes per corpus, with latency linear in the factor.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from pathlib import Path

import polars as pl
import pytest
from matplotlib.figure import Figure

from analysis import sweep
from analysis.output import save_figure
from analysis.sensitivity import break_even
from cachesim.errors import ConfigError
from cachesim.sweep import plan_from_dict, run_sweep, summarize

REPO = Path(__file__).resolve().parent.parent
BENCHMARKS = ("tdw-mat", "tdw-cook")
MODELS = ("gpt-5", "gpt-5-nano")
SCALES = (0.5, 1.0, 2.0)
SWITCHES = {"sync": (None, None), "static": (False, False), "updates only": (True, False),
            "replacement only": (False, True), "full": (True, True)}
LATENCY = {"sync": (60.0, 120.0), "static": (90.0, 80.0), "updates only": (95.0, 66.0),
           "replacement only": (110.0, 75.0), "full": (100.0, 60.0)}
"""Latency per episode = a + b * factor (s); full equals Sync at factor 2/3."""
COST = {"sync": 0.40, "static": 0.20, "updates only": 0.26, "replacement only": 0.30, "full": 0.25}
SUCCESS = {"sync": (1.0, 1.0), "static": (1.0, 0.5), "updates only": (0.5, 1.0), "replacement only": (1.0, 1.0),
           "full": (1.0, 0.0)}
"""Per benchmark (tdw-mat, tdw-cook): every episode of the benchmark succeeds this much."""


def _rows(variants=tuple(SWITCHES), scales=SCALES, extra: dict | None = None) -> pl.DataFrame:
    out = []
    for v, k, (bi, b), m, ep in itertools.product(variants, scales, enumerate(BENCHMARKS), MODELS, range(2)):
        updates, replacement = SWITCHES[v]
        a, slope = LATENCY[v]
        cfg = f"{v}@{k}" + (f"#{extra}" if extra else "")
        out.append({
            "trial_id": f"{cfg}/{b}/{m}", "config_id": cfg, "corpus": f"{b}/{m}", "episode": ep,
            "benchmark": b, "strategy": "sync" if v == "sync" else "agenticcache",
            "strategy.updates": updates, "strategy.replacement": replacement,
            "strategy.query_period": (extra or {}).get("query_period"), "delay": "recorded",
            "delay.scale": k, "success": SUCCESS[v][bi], "latency_s": a + slope * k + 10.0 * ep,
            "cost_usd": COST[v], "input_tokens": 100, "output_tokens": 10, "llm_calls": 5,
            "hits": 0 if v == "sync" else 3 + bi, "decisions": 10, "accuracy": 0.9,
        })
    return pl.DataFrame(out, schema_overrides={"strategy.updates": pl.Boolean, "strategy.replacement": pl.Boolean,
                                               "strategy.query_period": pl.Int64})


@pytest.fixture(scope="module")
def rows() -> pl.DataFrame:
    return _rows()


@pytest.fixture(scope="module")
def configs(rows: pl.DataFrame) -> pl.DataFrame:
    return sweep.config_frame(rows)


def _latency(v: str, k: float) -> float:
    a, slope = LATENCY[v]
    return a + slope * k + 5.0  # the mean of episodes 0 and 1


# -- frames --------------------------------------------------------------------------------------


def test_variant_names_the_four_switches_and_other_strategies(rows: pl.DataFrame) -> None:
    got = dict(rows.with_columns(sweep.variant_expr()).select("config_id", "variant").unique().iter_rows())
    assert got == {f"{v}@{k}": v for v in SWITCHES for k in SCALES}
    other = rows.head(1).with_columns(pl.lit("parallel").alias("strategy"))
    assert other.with_columns(sweep.variant_expr())["variant"].to_list() == ["parallel"]


def test_ablation_frame_pools_models_per_benchmark(rows: pl.DataFrame) -> None:
    f = sweep.ablation_frame(rows, scale=2.0)
    assert set(f["model"].to_list()) == {sweep.ALL_MODELS}
    assert f.select("benchmark", "variant").rows() == [(b, v) for b in BENCHMARKS for v in sweep.ORDER]
    for r in f.iter_rows(named=True):
        bi = BENCHMARKS.index(r["benchmark"])
        assert r["episodes"] == 4
        assert r["success_rate"] == SUCCESS[r["variant"]][bi]
        assert r["latency_s_per_episode"] == pytest.approx(_latency(r["variant"], 2.0))
        assert r["latency_min_per_episode"] == pytest.approx(_latency(r["variant"], 2.0) / 60)
        assert r["cost_usd_per_episode"] == pytest.approx(COST[r["variant"]])
        assert r["hit_rate"] == pytest.approx(0.0 if r["variant"] == "sync" else (3 + bi) / 10)


def test_ablation_frame_by_model_reads_the_model_from_the_corpus(rows: pl.DataFrame) -> None:
    f = sweep.ablation_frame(rows, by_model=True)
    assert f.select("benchmark", "model").unique(maintain_order=True).rows() == list(
        itertools.product(BENCHMARKS, MODELS))
    assert set(f["episodes"].to_list()) == {2}


def test_ablation_frame_at_a_factor_the_sweep_lacks(rows: pl.DataFrame) -> None:
    with pytest.raises(ConfigError, match=r"no rows at latency factor 3.0; the sweep has \[0.5, 1.0, 2.0\]"):
        sweep.ablation_frame(rows, scale=3.0)


def test_rows_mixing_another_knob_are_refused(rows: pl.DataFrame) -> None:
    mixed = pl.concat([rows, _rows(variants=("full",), extra={"query_period": 50})], how="diagonal_relaxed")
    with pytest.raises(ConfigError, match="holds 2 configurations; filter the rows"):
        sweep.config_frame(mixed)
    with pytest.raises(ConfigError, match="holds 2 configurations"):
        sweep.ablation_frame(mixed)


def test_missing_columns_are_named(rows: pl.DataFrame) -> None:
    with pytest.raises(ConfigError, match=r"needs the sweep columns \['delay.scale'\]"):
        sweep.config_frame(rows.drop("delay.scale"))


def test_config_frame_speedup_and_cost_ratio_against_sync(configs: pl.DataFrame) -> None:
    assert configs.select("variant", "scale").rows() == [(v, k) for v in sweep.ORDER for k in SCALES]
    for r in configs.iter_rows(named=True):
        v, k = r["variant"], r["scale"]
        assert r["latency_min"] == pytest.approx(_latency(v, k) / 60)
        assert r["speedup"] == pytest.approx(_latency("sync", k) / _latency(v, k))
        assert r["cost_ratio"] == pytest.approx(COST[v] / COST["sync"])


def test_config_frame_without_sync_has_no_speedup() -> None:
    f = sweep.config_frame(_rows(variants=("static", "full")))
    assert "speedup" not in f.columns
    with pytest.raises(ConfigError, match="needs the 'sync' baseline"):
        sweep.conclusion(f, sweep.ablation_frame(_rows(variants=("static", "full"))))


# -- the Pareto front ----------------------------------------------------------------------------


def _dominated(p: dict, others: list[dict]) -> bool:
    return any(o["latency_min"] <= p["latency_min"] and o["cost_usd"] <= p["cost_usd"]
               and (o["latency_min"] < p["latency_min"] or o["cost_usd"] < p["cost_usd"]) for o in others)


def test_pareto_table_per_factor_is_the_non_dominated_set(configs: pl.DataFrame) -> None:
    front = sweep.pareto_table(configs)
    for k in SCALES:
        pts = list(configs.filter(pl.col("scale") == k).iter_rows(named=True))
        expect = {p["variant"] for p in pts if not _dominated(p, pts)}
        got = front.filter(pl.col("scale") == k)
        assert set(got["variant"].to_list()) == expect
        assert got["latency (min)"].is_sorted() and got["cost (USD)"].is_sorted(descending=True)
        assert ("sync" in set(got["variant"].to_list())) == (k < 2 / 3)  # Sync is fastest below 2/3


def test_pareto_table_over_all_is_the_summary_front(rows: pl.DataFrame, configs: pl.DataFrame) -> None:
    ours = sweep.pareto_table(configs, by=None)
    assert ours["label"].to_list() == summarize(rows).front["label"].to_list()


# -- figures -------------------------------------------------------------------------------------


def _check_readable(fig: Figure) -> None:
    assert isinstance(fig, Figure) and fig.get_suptitle()
    for ax in fig.axes:
        assert ax.get_ylabel()
    assert any(ax.get_legend() is not None for ax in fig.axes)


def test_figure_ablation(rows: pl.DataFrame, tmp_path: Path) -> None:
    fig = sweep.figure_ablation(sweep.ablation_frame(rows), order=sweep.ORDER)
    _check_readable(fig)
    assert "x1)" in fig.get_suptitle()
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == list(sweep.ORDER)
    assert all(p.stat().st_size > 0 for p in save_figure(fig, tmp_path, "ablation"))
    with pytest.raises(ConfigError, match=r"needs one latency factor; the frame has \[0.5, 1.0, 2.0\]"):
        sweep.figure_ablation(sweep.benchmark_frame(rows))


def test_figure_scale_one_line_per_variant(configs: pl.DataFrame) -> None:
    fig = sweep.figure_scale(configs)
    _check_readable(fig)
    a, b = fig.axes
    assert [line.get_label() for line in a.get_lines()] == list(sweep.ORDER)
    full = a.get_lines()[sweep.ORDER.index("full")]
    assert list(full.get_xdata()) == list(SCALES)
    assert list(full.get_ydata()) == pytest.approx([_latency("full", k) / 60 for k in SCALES])
    assert "USD" in b.get_ylabel() and "min" in a.get_ylabel()
    with pytest.raises(ConfigError, match="no configuration of variant 'parallel'"):
        sweep.figure_scale(configs, order=["sync", "parallel"])


def test_figure_pareto_rings_the_front(configs: pl.DataFrame) -> None:
    fig = sweep.figure_pareto(configs)
    _check_readable(fig)
    ax = fig.axes[0]
    ringed = sum(len(c.get_offsets()) for c in ax.collections)
    assert ringed == sweep.pareto_table(configs).height
    assert "min" in ax.get_xlabel() and "USD" in ax.get_ylabel()
    labels = {t.get_text() for t in ax.texts}
    assert labels == {f"x{k:g}" for k in SCALES}


# -- the conclusion ------------------------------------------------------------------------------


def test_conclusion_states_the_computed_values(rows: pl.DataFrame, configs: pl.DataFrame) -> None:
    text = sweep.conclusion(configs, sweep.ablation_frame(rows))
    sp = [_latency("sync", k) / _latency("full", k) for k in SCALES]
    assert f"({sp[1]:.2f}x faster)" in text
    assert f"at {100 * COST['full'] / COST['sync']:.0f} % of its LLM cost" in text
    crossing = break_even(SCALES, sp)
    assert crossing is not None and 0.5 < crossing < 1.0
    assert f"it reaches 1 at about x{crossing:.2g}" in text
    assert f"from {sp[0]:.2f}x at x0.5 to {sp[-1]:.2f}x at x2" in text
    assert "never on it: replacement only." in text
    assert "on tdw-cook, full succeeds 0 % against sync's 100 %" in text


def test_conclusion_when_the_cache_always_pays(rows: pl.DataFrame) -> None:
    fast = rows.filter(pl.col("delay.scale") >= 1.0)
    text = sweep.conclusion(sweep.config_frame(fast), sweep.ablation_frame(fast))
    assert "faster than sync at every factor swept" in text
    assert "Fastest variant at every factor: **full**." in text


# -- the sample sweep ----------------------------------------------------------------------------


def test_the_sample_sweep_feeds_every_recipe(tmp_path: Path) -> None:
    from cachesim.synth.generator import generate

    for b in ("tdw-cook", "behavior-1k"):
        generate(b, "gpt-5", 2, 0, tmp_path / "traces" / b / "gpt-5", train_episodes=1)
    doc = tomllib.loads((REPO / "examples" / "ablation.toml").read_text())
    doc["corpus"] = [{"each": str(tmp_path / "traces" / "*" / "*"), "prefill": "train"}]
    plan = plan_from_dict(doc, base_dir=REPO / "examples", default_name="ablation")
    rows = run_sweep(plan, out=tmp_path / "out", workers=1).results()
    configs = sweep.config_frame(rows)
    assert configs.select("variant", "scale").rows() == [
        (v, k) for v in sweep.ORDER for k in (0.25, 0.5, 1.0, 2.0, 4.0)]
    assert all(math.isclose(s, 1.0) for s in configs.filter(pl.col("variant") == "sync")["speedup"])
    ablation = sweep.ablation_frame(rows)
    assert ablation.select("benchmark", "variant").rows() == [
        (b, v) for b in ("tdw-cook", "behavior-1k") for v in sweep.ORDER]
    assert set(ablation["episodes"].to_list()) == {2}
    text = sweep.conclusion(configs, ablation)
    assert text.startswith("- At LLM latency x1, **full** takes")
    for fig in (sweep.figure_ablation(ablation), sweep.figure_scale(configs), sweep.figure_pareto(configs)):
        _check_readable(fig)

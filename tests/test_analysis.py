"""The figure and table recipes: structure of what they return, numbers equal to the values they
come from, the published Figure 4 golden values, saving, and ``python -m analysis.figures``.

A small synthetic bundle (three benchmarks, two models, two evaluation episodes and one training
episode each) is generated once per session; it is not the bundled ``traces/``.
"""

from __future__ import annotations

import json
import math
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from matplotlib.figure import Figure
from tracefactory import write_small

from analysis import ablation, accuracy, cache, locality, sensitivity, strategies, warmstart
from analysis.output import save_figure, save_json, save_table
from analysis.runs import Bundle, Variant, paper_order, replay_grid, results_frame
from analysis.traceset import trace_set, trace_sets
from cachesim.cachefiles import load_cache_file
from cachesim.errors import ConfigError
from cachesim.trace import read_episode

BENCHMARKS = ("tdw-mat", "tdw-cook", "tdw-game")
MODELS = ("gpt-5", "gpt-5-nano")
V2 = "tdw-mat/action_2gram_grouped_by_start_v2.txt"


@pytest.fixture(scope="session")
def bundle_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from cachesim.synth.generator import generate

    root = tmp_path_factory.mktemp("bundle")
    for b in BENCHMARKS:
        for m in MODELS:
            generate(b, m, 2, 0, root / b / m, train_episodes=1)
    return root


@pytest.fixture(scope="session")
def bundle(bundle_root: Path) -> Bundle:
    return Bundle(bundle_root)


@pytest.fixture(scope="session")
def strat(bundle: Bundle):
    return strategies.run_strategies(bundle)


@pytest.fixture(scope="session")
def abl(bundle: Bundle):
    return ablation.run_ablation(bundle, benchmarks=["tdw-cook", "tdw-game"], models=["gpt-5"])


def _texts(fig: Figure) -> str:
    parts = [fig.get_suptitle()]
    for ax in fig.axes:
        parts += [ax.get_title(loc="left"), ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
    return " | ".join(parts)


def _check_readable(fig: Figure, number: str) -> None:
    """Title names the figure; every visible panel has both axis labels; a legend exists."""
    assert isinstance(fig, Figure)
    assert number in fig.get_suptitle()
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert axes
    for ax in axes:
        assert ax.get_ylabel(), f"{number}: a panel has no y label"
    assert any(ax.get_xlabel() or ax.get_xticklabels() for ax in axes)
    assert any(ax.get_legend() is not None for ax in axes) or fig.legends


# -- trace sets ---------------------------------------------------------------------------------

def test_trace_sets_keep_train_apart(bundle_root: Path) -> None:
    sets = trace_sets(bundle_root)
    assert [(s.benchmark, s.model) for s in sets] == sorted((b, m) for b in BENCHMARKS for m in MODELS)
    ts = trace_set(bundle_root, "tdw-cook", "gpt-5")
    assert len(ts.paths()) == 2 and len(ts.paths("train")) == 1
    assert all("train" not in p.parts[-2] for p in ts.paths())
    assert len(ts.paths(limit=1)) == 1
    with pytest.raises(ConfigError, match="no traces for tdw-cook/gpt-4"):
        trace_set(bundle_root, "tdw-cook", "gpt-4")
    with pytest.raises(ConfigError, match="split must be"):
        ts.paths("test")


def test_bundle_orders_like_the_paper(bundle: Bundle) -> None:
    assert [s.benchmark for s in bundle.sets()][::2] == list(BENCHMARKS)
    assert bundle.warm_start("tdw-cook", "gpt-5") is bundle.warm_start("tdw-cook", "gpt-5")
    with pytest.raises(ConfigError, match="not a directory"):
        Bundle(Path("/nonexistent-bundle"))


def test_every_model_is_warm_started_from_the_gpt5_training_episodes_as_in_the_artifact(bundle_root: Path) -> None:
    b = Bundle(bundle_root)
    assert b.prefill_model("tdw-cook", "gpt-5-nano") == "gpt-5"
    assert b.warm_start("tdw-cook", "gpt-5-nano") is b.warm_start("tdw-cook", "gpt-5")
    own = Bundle(bundle_root, prefill_from=None)
    assert own.prefill_model("tdw-cook", "gpt-5-nano") == "gpt-5-nano"
    assert own.warm_start("tdw-cook", "gpt-5-nano") != own.warm_start("tdw-cook", "gpt-5")
    # a benchmark without the named model's folder falls back to the folder's own episodes
    assert Bundle(bundle_root, prefill_from="gpt-4").prefill_model("tdw-cook", "gpt-5-nano") == "gpt-5-nano"


# -- Figure 4 and the locality table ------------------------------------------------------------

def test_figure4_published_golden(artifact: Path) -> None:
    """The paper's bar: go grasp target -> put into container, 59.7 % from the printed
    percentages, 59.8 % (119/199) from the counts, as the importer reports."""
    path = artifact / V2
    by_count = locality.published_successors(path)
    by_pct = locality.published_successors(path, use_percent=True)
    table = load_cache_file(path)
    top = by_count.filter((pl.col("context") == "go grasp target") & (pl.col("rank") == 1)).row(0, named=True)
    assert top["next"] == "put into container" and top["count"] == 119 and top["context_total"] == 231
    assert top["p_top"] == pytest.approx(119 / 199) and round(100 * top["p_top"], 1) == 59.8
    assert top["p_top"] == pytest.approx(table.top_k("go grasp target", 3)[0].p_top)
    pct = by_pct.filter((pl.col("context") == "go grasp target") & (pl.col("rank") == 1))["p_top"][0]
    assert round(100 * pct, 1) == 59.7
    assert pct == pytest.approx(table.top_k("go grasp target", 3, use_percent=True)[0].p_top)
    # the three most frequent plans of the file, most frequent first
    assert by_count["context"].unique(maintain_order=True).to_list() == ["go grasp target", "go to", "send message"]
    assert by_count.group_by("context").agg(pl.col("p_top").sum())["p_top"].to_list() == pytest.approx([1.0] * 3)


def test_figure4_structure(artifact: Path, bundle: Bundle) -> None:
    frame = locality.figure4_frame(bundle.episodes("tdw-mat", "gpt-5"), artifact, "tdw-mat")
    sources = frame["source"].unique(maintain_order=True).to_list()
    assert len(sources) == 2
    fig = locality.figure4(frame)
    _check_readable(fig, "Figure 4")
    assert len(fig.axes) == 3
    assert "top-3" in fig.axes[-1].get_xlabel() and "%" in fig.axes[-1].get_xlabel()
    legend = fig.axes[0].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == sources
    assert "go grasp target" in fig.axes[0].get_title(loc="left")
    # one bar per (successor shown, source) in each panel
    for ax, ctx in zip(fig.axes, ["go grasp target", "go to", "send message"], strict=True):
        shown = frame.filter(pl.col("context") == ctx)["next"].n_unique()
        assert len(ax.patches) == shown * len(sources)


def test_trace_bigrams_hand_counted(tmp_path: Path) -> None:
    ep = read_episode(write_small(tmp_path / "small.mcap"))
    # alice: explore, go to, grasp; bob: go to, grasp
    assert locality.trace_bigrams([ep]) == {"explore": {"go to": 1}, "go to": {"grasp": 2}}
    assert locality.trace_bigrams([ep], context_map={"go to": "goto"}) == {"explore": {"go to": 1},
                                                                          "goto": {"grasp": 2}}
    f = locality.trace_successors([ep], n_contexts=2, top_k=1)
    assert f.select("context", "next", "count", "p_top").rows() == [("go to", "grasp", 2, 1.0),
                                                                    ("explore", "go to", 1, 1.0)]
    with pytest.raises(ConfigError, match="has no transitions"):
        locality.trace_successors([ep], contexts=["grasp"])


def test_locality_table_matches_ngram_stats(artifact: Path, bundle: Bundle) -> None:
    from cachesim.locality import episode_sequences, ngram_stats

    eps = bundle.episodes("tdw-cook", "gpt-5")
    t = locality.bundle_locality_table([("tdw-cook", "gpt-5", eps)], artifact)
    assert t.columns == list(locality.LOCALITY_COLUMNS)
    assert t["source"].to_list() == ["synthetic traces", "published"]
    s = ngram_stats(list(episode_sequences(eps)), max_n=3)
    row = t.row(0, named=True)
    assert row["transitions"] == s.summary[2].transitions
    assert row["top-1 pred. (2-gram)"] == pytest.approx(s.summary[2].top1_predictability)
    assert row["top-1 pred. (3-gram)"] == pytest.approx(s.summary[3].top1_predictability)
    assert row["H(next|prev) bits"] == pytest.approx(s.summary[2].conditional_entropy_bits)
    pub = t.row(1, named=True)
    obj = load_cache_file(artifact / "tdw-cook/cook_cache_data.json").to_locality_json(include_start=False)
    assert pub["top-1 pred. (2-gram)"] == pytest.approx(obj["summary"]["2"]["top1_predictability"])
    assert pub["transitions"] == obj["summary"]["2"]["transitions"]
    assert pub["top-1 pred. (3-gram)"] is None


# -- Table 2, Figure 8, Figure 10, Table 5 --------------------------------------------------------

def test_table2_numbers_are_the_results(strat) -> None:
    t = strategies.table2(strat)
    assert t.columns == list(strategies.TABLE2_COLUMNS)
    assert t.height == len(BENCHMARKS) * len(MODELS) * len(strategies.STRATEGIES)
    assert t["strategy"].to_list()[:4] == ["Sync", "Parallel", "Speculative", "AgenticCache"]
    for (b, m, v), r in strat.items():
        row = t.filter((pl.col("benchmark") == b) & (pl.col("model") == m)
                       & (pl.col("strategy") == strategies.STRATEGY_LABELS[v])).row(0, named=True)
        assert row["cost (USD)"] == r.totals["cost_usd"]
        assert row["latency (h)"] == pytest.approx(r.totals["latency_s"] / 3600)
        assert row["tokens (M)"] == pytest.approx((r.totals["input_tokens"] + r.totals["output_tokens"]) / 1e6)
        assert row["success (%)"] == pytest.approx(100 * r.totals["success_rate"])
        sync = strat[(b, m, "sync")].totals["latency_s"]
        assert row["speedup vs sync"] == pytest.approx(sync / r.totals["latency_s"])


def test_figure8_breakdown(strat) -> None:
    f = strategies.hit_miss_frame(strat)
    assert f.height == len(BENCHMARKS) * len(MODELS)
    shares = f["right_hit_share"] + f["wrong_hit_share"] + f["miss_share"] + f["answer_share"]
    assert shares.to_list() == pytest.approx([1.0] * f.height)
    assert f["answer_share"].min() >= 0
    for b, m, fb in f.select("benchmark", "model", "fallback_latency_s").iter_rows():
        assert fb == strat[(b, m, "agenticcache")].totals["fallback_latency_s"]
    fig = strategies.figure8(f)
    _check_readable(fig, "Figure 8")
    a, b = fig.axes
    assert len(a.patches) == 4 * f.height and len(b.patches) == f.height
    assert "%" in a.get_ylabel() and "(s)" in b.get_ylabel()
    with pytest.raises(ConfigError, match="no result of variant 'nope'"):
        strategies.hit_miss_frame(strat, "nope")


def test_figure10_curves(strat) -> None:
    r = strat[("tdw-cook", "gpt-5", "agenticcache")]
    c = accuracy.accuracy_curve(r)
    per_agent = [r.accuracy_over_steps(e, a) for e, a in r.summary.select("episode_id", "agent").iter_rows()]
    t = 5
    running = [x[t - 1] for x in per_agent if len(x) >= t]
    assert c.filter(pl.col("step") == t)["accuracy"][0] == pytest.approx(np.mean(running))
    assert c.filter(pl.col("step") == t)["agents"][0] == len(running)
    curves = accuracy.accuracy_curves(strat)
    fig = accuracy.figure10(curves)
    _check_readable(fig, "Figure 10")
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == len(BENCHMARKS)
    for ax in visible:
        assert [ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith("_")] == list(MODELS)
    assert "frames" in visible[0].get_xlabel()


def test_table5_cache_size(strat) -> None:
    t = cache.table5(strat, ["agenticcache"])
    assert t.columns == list(cache.TABLE5_COLUMNS)
    r = strat[("tdw-mat", "gpt-5", "agenticcache")]
    row = t.filter((pl.col("benchmark") == "tdw-mat") & (pl.col("model") == "gpt-5")).row(0, named=True)
    assert row["N at end (mean)"] == pytest.approx(r.summary["cache_entries"].mean())
    assert row["N max"] == r.summary["cache_entries_max"].max()
    assert row["footprint max (B)"] == row["N max"] * row["entry (B)"]
    with pytest.raises(ConfigError, match="kept no cache entries"):
        cache.table5(strat, ["sync"])


def test_entries_at_closed_form() -> None:
    events = pl.DataFrame({
        "episode_id": ["e"] * 4, "agent": ["a"] * 4, "seq": [0, 1, 2, 3], "kind": ["miss", "wait", "miss", "hit_right"],
        "step": [0, 3, 4, 9], "cache_entries": [0, 99, 1, 2],
    })
    eps = pl.DataFrame({"episode_id": ["e"], "steps": [10]})
    got = cache.entries_at(events, eps, (0.0, 0.3, 0.5, 1.0))
    assert got["entries"].to_list() == [0, 0, 1, 2]
    with pytest.raises(ConfigError, match="within"):
        cache.entries_at(events, eps, (1.5,))


# -- Figures 5 and 9, Tables 3, 4 and 6 -----------------------------------------------------------

def test_ablation_frame_and_figures(abl, strat) -> None:
    f = ablation.ablation_frame(abl)
    assert f["variant"].to_list()[:4] == list(ablation.ABLATION_ORDER)
    full = f.filter((pl.col("benchmark") == "tdw-cook") & (pl.col("variant") == "full")).row(0, named=True)
    same = strat[("tdw-cook", "gpt-5", "agenticcache")].totals
    assert full["cost_usd"] == same["cost_usd"] and full["latency_s"] == same["latency_s"]
    assert full["hit_accuracy"] == pytest.approx(same["right_hits"] / same["hits"])
    static = abl[("tdw-cook", "gpt-5", "static")]
    assert static.totals["llm_calls"] == static.totals["misses"], "a static cache queries only on misses"
    fig5 = ablation.figure5(f)
    _check_readable(fig5, "Figure 5")
    assert len(fig5.axes) == len(ablation.FIGURE5_METRICS)
    assert [t.get_text() for t in fig5.axes[0].get_legend().get_texts()] == ["pattern-only (no updates)", "full design"]
    fig9 = ablation.figure9(f)
    _check_readable(fig9, "Figure 9")
    assert len(fig9.axes[0].get_legend().get_texts()) == 4
    assert len(fig9.axes[0].patches) == 4 * 2


def test_warmstart_tables(bundle: Bundle, tmp_path: Path) -> None:
    ws = warmstart.run_warmstart(bundle, benchmarks=["tdw-cook"], models=["gpt-5"])
    t3 = warmstart.warmstart_table(ws)
    assert t3["start"].to_list() == ["cold start", "warm start"]
    cold = ws[("tdw-cook", "gpt-5", "cold start")]
    assert t3["hit rate (%)"][0] == pytest.approx(100 * cold.totals["hit_rate"])
    assert t3["LLM calls"][0] == cold.totals["llm_calls"]
    t6 = cache.table6(ws)
    assert t6["N at 0%"][0] == 0.0, "a cold cache starts empty"
    assert t6["N at 0%"][1] > 0, "a warm cache starts with the prefill"
    assert t6["N at 100%"][0] == pytest.approx(cold.summary["cache_entries"].mean())

    long = warmstart.long_horizon_bundle(bundle, tmp_path, factor=2.0, benchmarks=["tdw-cook"], models=["gpt-5"])
    std = bundle.episodes("tdw-cook", "gpt-5")
    ext = long.episodes("tdw-cook", "gpt-5")
    assert [e.info.episode_id for e in ext] == [e.info.episode_id for e in std]
    assert all(x.info.step_budget == 2 * s.info.step_budget for x, s in zip(ext, std, strict=True))
    assert all(x.n_decisions >= s.n_decisions for x, s in zip(ext, std, strict=True))
    assert [len(e.decisions) for e in long.train("tdw-cook", "gpt-5")] == \
        [len(e.decisions) for e in bundle.train("tdw-cook", "gpt-5")]
    with pytest.raises(ConfigError, match="factor must be >= 1"):
        warmstart.long_horizon_bundle(bundle, tmp_path, factor=0.5)


def test_long_horizon_needs_synthetic_traces(tmp_path: Path) -> None:
    (tmp_path / "b" / "m").mkdir(parents=True)
    write_small(tmp_path / "b" / "m" / "x.mcap")
    with pytest.raises(ConfigError, match="not made by cachesim.synth"):
        warmstart.long_horizon_bundle(Bundle(tmp_path), tmp_path / "out")


# -- the latency-scaling figure --------------------------------------------------------------------

def test_break_even_closed_form() -> None:
    assert sensitivity.break_even([0.25, 0.5, 1, 2], [0.5, 0.9, 1.1, 1.5]) == pytest.approx(2 ** (-1 + 0.5))
    assert sensitivity.break_even([1, 2], [1.2, 1.5]) is None
    assert sensitivity.break_even([1, 2], [0.8, 0.9]) is None


def test_latency_scale(bundle: Bundle) -> None:
    res = sensitivity.run_latency_scale(bundle, scales=(0.5, 1.0, 2.0), benchmarks=["tdw-cook"], models=["gpt-5"])
    f = sensitivity.latency_scale_frame(res)
    assert sorted(set(f["scale"].to_list())) == [0.5, 1.0, 2.0]
    sync = f.filter(pl.col("strategy") == "sync").sort("scale")["latency_s_per_episode"].to_list()
    assert sync == sorted(sync), "a slower LLM never makes Sync faster"
    sp = sensitivity.speedup_frame(f)
    one = sp.filter(pl.col("scale") == 1.0).row(0, named=True)
    base = res[("tdw-cook", "gpt-5", "sync x1")].totals
    ours = res[("tdw-cook", "gpt-5", "agenticcache x1")].totals
    assert one["speedup"] == pytest.approx(base["latency_s_per_episode"] / ours["latency_s_per_episode"])
    assert one["cost_ratio"] == pytest.approx(ours["cost_usd"] / base["cost_usd"])
    fig = sensitivity.figure_latency_scale(f)
    _check_readable(fig, "not in the paper")
    assert all(ax.get_xscale() == "log" for ax in fig.axes)
    assert all(len(ax.get_lines()) == 2 for ax in fig.axes)  # one benchmark + the break-even line
    with pytest.raises(ConfigError, match="scales must be > 0"):
        sensitivity.run_latency_scale(bundle, scales=(0.0,))
    with pytest.raises(ConfigError, match="recorded delay model"):
        sensitivity.latency_scale_frame(replay_grid(bundle, [Variant("x", "sync", delay="constant")],
                                                    benchmarks=["tdw-cook"], models=["gpt-5"]))


# -- runs, output and the figures command ----------------------------------------------------------

def test_results_frame_and_order(bundle: Bundle) -> None:
    res = replay_grid(bundle, [Variant("b", "sync"), Variant("a", "sync")], benchmarks=["tdw-game", "tdw-mat"],
                      models=["gpt-5"])
    f = results_frame(res)
    assert f.select("benchmark", "variant").rows() == [("tdw-game", "b"), ("tdw-game", "a"), ("tdw-mat", "b"),
                                                       ("tdw-mat", "a")]
    assert paper_order(f, "variant", ["a", "b"]).select("benchmark", "variant").rows() == [
        ("tdw-mat", "a"), ("tdw-mat", "b"), ("tdw-game", "a"), ("tdw-game", "b")]
    with pytest.raises(ConfigError, match="labels must be unique"):
        replay_grid(bundle, [Variant("a", "sync"), Variant("a", "parallel")])


def test_save_writes_both_formats_reproducibly(tmp_path: Path, strat) -> None:
    f = strategies.hit_miss_frame(strat)
    p1 = save_figure(strategies.figure8(f), tmp_path / "a", "fig")
    p2 = save_figure(strategies.figure8(f), tmp_path / "b", "fig")
    assert [p.suffix for p in p1] == [".png", ".pdf"]
    assert all(p.stat().st_size > 1000 for p in p1)
    assert p1[0].read_bytes() == p2[0].read_bytes() and p1[1].read_bytes() == p2[1].read_bytes()
    t = strategies.table2(strat)
    md, tex = save_table(t, tmp_path, "tab", "Table 2: strategies")
    text = md.read_text()
    assert text.startswith("**Table 2: strategies**") and text.count("\n|") == t.height + 2
    assert "\\caption{Table 2: strategies}" in tex.read_text() and "success (\\%)" in tex.read_text()
    assert not list(tmp_path.glob("**/*.tmp"))


def test_figures_main_writes_everything(bundle_root: Path, artifact: Path, tmp_path: Path) -> None:
    from analysis import figures

    small = tmp_path / "traces"
    for b in BENCHMARKS:
        (small / b).mkdir(parents=True)
        (small / b / "gpt-5").symlink_to(bundle_root / b / "gpt-5")
    written = figures.main(tmp_path / "out", traces=small, artifact=artifact, limit=1)
    names = {p.name for p in written}
    for fig in ("fig04_successors", "fig04_successors_tdw-cook", "fig05_pattern_only", "fig08_hits_fallback",
                "fig09_ablation", "fig10_accuracy", "fig_extra_latency_scale"):
        assert {f"{fig}.png", f"{fig}.pdf"} <= names
    for tab in ("tab_locality", "tab02_strategies", "tab03_warmstart", "tab04_warmstart_long", "tab05_cache_size",
                "tab06_cache_growth", "tab_extra_latency_scale"):
        assert {f"{tab}.md", f"{tab}.tex"} <= names
    assert "manifest.json" in names
    assert all(p.exists() for p in written)
    # captions and the manifest name the traces relative to the output folder, not as this machine lays them out
    for p in written:
        if p.suffix in (".md", ".tex", ".json"):
            assert str(tmp_path) not in p.read_text(), p.name
    assert "Source: ../traces, 1 evaluation episodes" in (tmp_path / "out" / "tab02_strategies.md").read_text()
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["traces"] == "../traces"


def test_figures_tables_and_json_get_the_mode_of_any_new_file(tmp_path: Path, strat) -> None:
    """mkstemp makes 0600 files; what save_* writes is 0666 less the umask (0644 under 022)."""
    old = os.umask(0o022)
    try:
        paths = [*save_figure(strategies.figure8(strategies.hit_miss_frame(strat)), tmp_path, "fig"),
                 *save_table(strategies.table2(strat), tmp_path, "tab", "T"), save_json({"a": 1}, tmp_path, "m")]
        os.umask(0o027)
        paths.append(save_json({"a": 2}, tmp_path, "strict"))
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in paths}
    assert modes == {"fig.png": 0o644, "fig.pdf": 0o644, "tab.md": 0o644, "tab.tex": 0o644, "m.json": 0o644,
                     "strict.json": 0o640}


def test_cachesim_never_imports_matplotlib() -> None:
    code = ("import sys, cachesim, cachesim.replay, cachesim.synth, cachesim.cli, cachesim.cachefiles; "
            "sys.exit('matplotlib' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_nan_and_large_numbers_in_tables(tmp_path: Path) -> None:
    md, _ = save_table(pl.DataFrame({"a": ["x"], "b": [2913.7], "c": [math.nan]}), tmp_path, "t", "c")
    assert "| x | 2914 | - |" in md.read_text()


def test_whole_tables_shows_every_column_and_row_of_a_paper_table() -> None:
    """Polars' defaults hide all but 8 columns in text (Table 2's success column) and show 25
    rows in HTML (Table 2 has 48); pandas' cut too. In a fresh interpreter: the options are global."""
    code = """
import pandas as pd, polars as pl
from analysis.output import whole_tables
df = pl.DataFrame({f"column {i}": [f"a long cell value {j} of column {i}" for j in range(48)] for i in range(12)})
before = repr(df), df._repr_html_()
assert "…" in before[0] and "&hellip;" in before[1]
whole_tables()
text, html, pd_text = repr(df), df._repr_html_(), repr(df.to_pandas())
assert "…" not in text and "&hellip;" not in html and "..." not in pd_text, (text, pd_text)
assert all(f"column {i}" in t for i in range(12) for t in (text, html, pd_text))
assert html.count("<tr>") == 2 + 48 and "a long cell value 47 of column 11" in text  # names, dtypes, rows
"""
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=repo,
                          env={**os.environ, "PYTHONPATH": str(repo)}, timeout=120)
    assert proc.returncode == 0, proc.stderr

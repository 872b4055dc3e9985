"""The BabyAI analysis recipes (``analysis.babyai``): the corpus layout and its disjoint seeds,
the per-level frame's numbers against the results they come from, the verdict's rule, and the
figures.

The frame and verdict tests run on synthetic traces relabelled as BabyAI levels, without
``minigrid``; the recording tests need it: they skip without it, except under CI (``CI=true``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import polars as pl
import pytest
from matplotlib.figure import Figure

from analysis import babyai, strategies
from analysis.output import save_figure
from analysis.runs import Bundle
from cachesim.envs import INSTALL_HINT
from cachesim.errors import ConfigError
from cachesim.replay import Result

LEVEL_A = "BabyAI-GoToLocal-v0"
LEVEL_B = "BabyAI-KeyCorridorS3R1-v0"


@pytest.fixture(scope="module")
def minigrid() -> None:
    try:
        import minigrid  # noqa: F401
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail(f"minigrid is required when CI=true ({INSTALL_HINT})")
        pytest.skip(f"minigrid is not installed ({INSTALL_HINT})")


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Bundle:
    from cachesim.synth.generator import generate

    root = tmp_path_factory.mktemp("synthetic")
    for bench in ("tdw-cook", "behavior-1k"):
        generate(bench, "gpt-5", 2, 0, root / bench / "gpt-5", train_episodes=1)
    return Bundle(root)


@pytest.fixture(scope="module")
def results(synthetic: Bundle) -> dict[tuple[str, str, str], Result]:
    """tdw-cook's replays relabelled as a BabyAI level, behavior-1k's kept as the reference."""
    raw = strategies.run_strategies(synthetic)
    return {(LEVEL_A if b == "tdw-cook" else b, m, v): r for (b, m, v), r in raw.items()}


def _row(frame: pl.DataFrame, bench: str) -> dict:
    return frame.filter(pl.col("benchmark") == bench).row(0, named=True)


# -- configuration and names ----------------------------------------------------------------------

def test_corpus_config_rejects_shared_seed_and_bad_counts() -> None:
    with pytest.raises(ConfigError, match=r"train_seed must differ from seed.*seed=3, train_seed=3"):
        babyai.CorpusConfig(seed=3, train_seed=3)
    with pytest.raises(ConfigError, match=r"episodes must be >= 1; got 0"):
        babyai.CorpusConfig(episodes=0)
    with pytest.raises(ConfigError, match=r"train_episodes must be >= 0; got -1"):
        babyai.CorpusConfig(train_episodes=-1)
    with pytest.raises(ConfigError, match=r"levels must be distinct"):
        babyai.CorpusConfig(levels=(LEVEL_A, LEVEL_A))
    with pytest.raises(ConfigError, match=r"error_rate must be in \[0, 1\); got 1.5"):
        babyai.CorpusConfig(error_rate=1.5)


def test_level_config_splits_seeds() -> None:
    c = babyai.CorpusConfig(levels=(LEVEL_A,), episodes=5, train_episodes=2, seed=4, train_seed=9)
    ev, tr = c.level_config(LEVEL_A), c.level_config(LEVEL_A, train=True)
    assert (ev.level, ev.episodes, ev.seed) == (LEVEL_A, 5, 4)
    assert (tr.level, tr.episodes, tr.seed) == (LEVEL_A, 2, 9)


def test_short_level_and_suite() -> None:
    assert babyai.short_level("BabyAI-KeyCorridorS3R3-v0") == "KeyCorridorS3R3"
    assert babyai.short_level("BabyAI-GoTo-v10") == "GoTo"
    assert babyai.short_level("tdw-mat") == "tdw-mat"
    assert babyai.suite_of("BabyAI-BossLevel-v0") == babyai.BABYAI
    assert babyai.suite_of("tdw-game") == babyai.PAPER


# -- the per-level frame ----------------------------------------------------------------------------

def test_level_frame_equals_the_results(results: dict[tuple[str, str, str], Result]) -> None:
    f = babyai.level_frame(results)
    assert f.columns == list(babyai.LEVEL_COLUMNS)
    assert f["benchmark"].to_list() == [LEVEL_A, "behavior-1k"]
    assert f["suite"].to_list() == [babyai.BABYAI, babyai.PAPER]
    r = _row(f, LEVEL_A)
    t = {v: results[(LEVEL_A, "gpt-5", v)].totals for v in strategies.STRATEGIES}
    lat = {v: t[v]["latency_s"] / t[v]["episodes"] for v in t}
    assert r["episodes"] == 2
    assert r["hit rate (%)"] == pytest.approx(100 * t["agenticcache"]["hit_rate"])
    assert r["wrong hits (%)"] == pytest.approx(100 * t["agenticcache"]["wrong_hits"] / t["agenticcache"]["decisions"])
    assert r["decisions / episode"] == pytest.approx(t["agenticcache"]["decisions"] / 2)
    for v in strategies.STRATEGIES:
        assert r[f"{strategies.STRATEGY_LABELS[v]} (s / episode)"] == pytest.approx(lat[v])
    assert r["saving vs Sync (%)"] == pytest.approx(100 * (1 - lat["agenticcache"] / lat["sync"]))
    best = min(("sync", "parallel", "speculative"), key=lambda v: lat[v])
    assert r["best other"] == strategies.STRATEGY_LABELS[best]
    assert r["saving vs best other (%)"] == pytest.approx(100 * (1 - lat["agenticcache"] / lat[best]))
    assert r["success Sync (%)"] == pytest.approx(100 * t["sync"]["success_rate"])
    assert r["success AgenticCache (%)"] == pytest.approx(100 * t["agenticcache"]["success_rate"])
    assert r["cost vs Sync"] == pytest.approx(t["agenticcache"]["cost_usd"] / t["sync"]["cost_usd"])


def test_level_frame_needs_sync_and_agenticcache(results: dict[tuple[str, str, str], Result]) -> None:
    no_sync = {k: r for k, r in results.items() if k[2] != "sync"}
    with pytest.raises(ConfigError, match=r"needs variants 'sync' and 'agenticcache'.*BabyAI-GoToLocal-v0/gpt-5"):
        babyai.level_frame(no_sync)


def test_level_frame_joins_locality(results: dict[tuple[str, str, str], Result], synthetic: Bundle) -> None:
    sets = [(LEVEL_A if b == "tdw-cook" else b, m, eps) for b, m, eps in babyai.bundle_sets(synthetic)]
    loc = babyai.locality_frame(sets)
    f = babyai.level_frame(results, loc)
    assert f["top-1 pred. (2-gram)"].to_list() == loc["top-1 pred. (2-gram)"].to_list()
    assert f["benchmark"].to_list() == [LEVEL_A, "behavior-1k"]


def test_locality_frame_counts_every_transition(synthetic: Bundle) -> None:
    sets = babyai.bundle_sets(synthetic)
    f = babyai.locality_frame(sets)
    assert f.columns[0] == "suite" and f["source"].to_list() == ["synthetic traces"] * 2
    for bench, _, eps in sets:
        n = sum(max(e.agent_decisions(a).height - 1, 0) for e in eps for a in range(len(e.info.agents)))
        assert _row(f, bench)["transitions"] == n
    with pytest.raises(ConfigError, match="no trace set"):
        babyai.locality_frame([])


# -- the verdict ------------------------------------------------------------------------------------

def _frame(rows: list[dict]) -> pl.DataFrame:
    base = {"model": "gpt-5", "episodes": 6, "decisions / episode": 10.0, "hit rate (%)": 70.0, "wrong hits (%)": 5.0,
            "Sync (s / episode)": 100.0, "Parallel (s / episode)": 90.0, "Speculative (s / episode)": 80.0,
            "AgenticCache (s / episode)": 50.0, "saving vs Sync (%)": 50.0, "best other": "Speculative",
            "saving vs best other (%)": 37.5, "success Sync (%)": 100.0, "success AgenticCache (%)": 100.0,
            "cost vs Sync": 0.6}
    full = [{**base, "suite": babyai.suite_of(r["benchmark"]), **r} for r in rows]
    return pl.DataFrame(full).select(babyai.LEVEL_COLUMNS)


def test_verdict_names_each_failing_level_with_its_reason() -> None:
    f = _frame([
        {"benchmark": "BabyAI-Good-v0"},
        {"benchmark": "BabyAI-Small-v0", "saving vs Sync (%)": 12.0},
        {"benchmark": "BabyAI-Fails-v0", "success AgenticCache (%)": 50.0},
        {"benchmark": "BabyAI-Dear-v0", "cost vs Sync": 1.3},
        {"benchmark": "BabyAI-Beaten-v0", "saving vs best other (%)": -8.0, "best other": "Parallel"},
        {"benchmark": "tdw-cook", "saving vs Sync (%)": 30.0},
        {"benchmark": "tdw-game", "saving vs Sync (%)": 5.0},
    ])
    v = babyai.verdict(f, min_saving_pct=20.0)
    assert v.pays == ("Good (50 %)",)
    assert v.fails == {"Small": ("saves only 12 % of Sync's latency",),
                       "Fails": ("success 50 % vs Sync's 100 %",),
                       "Dear": ("costs 1.30x Sync",),
                       "Beaten": ("Parallel is 8 % faster",)}
    assert "on 1 of 5 BabyAI levels (6 evaluation episodes each)" in v.text
    assert "It does not on Small (saves only 12 % of Sync's latency; hit rate 70 %" in v.text
    assert "5 % (tdw-game) to 30 % (tdw-cook)" in v.text


def test_verdict_rules_can_be_relaxed() -> None:
    f = _frame([{"benchmark": "BabyAI-Dear-v0", "cost vs Sync": 1.3, "saving vs best other (%)": 4.0,
                 "success AgenticCache (%)": 90.0}])
    strict = babyai.verdict(f, min_margin_pct=10.0)
    assert strict.fails["Dear"] == ("success 90 % vs Sync's 100 %", "costs 1.30x Sync",
                                    "only 4 % faster than Speculative")
    relaxed = babyai.verdict(f, max_success_drop_pp=10.0, max_cost_ratio=None, min_margin_pct=None)
    assert relaxed.pays == ("Dear (50 %)",) and not relaxed.fails
    assert "For reference" not in relaxed.text
    assert "success at most 10 points lower" in relaxed.text and "cost" not in relaxed.text


def test_verdict_threshold_is_inclusive_and_nan_fails() -> None:
    f = _frame([{"benchmark": "BabyAI-Edge-v0", "saving vs Sync (%)": 20.0},
                {"benchmark": "BabyAI-Empty-v0", "saving vs Sync (%)": math.nan}])
    v = babyai.verdict(f, min_saving_pct=20.0)
    assert v.pays == ("Edge (20 %)",) and list(v.fails) == ["Empty"]


def test_verdict_without_the_suite_raises() -> None:
    with pytest.raises(ConfigError, match=r"no row of suite 'BabyAI'; have \['paper \(synthetic\)'\]"):
        babyai.verdict(_frame([{"benchmark": "tdw-mat"}]))


# -- figures ----------------------------------------------------------------------------------------

def _texts(fig: Figure) -> str:
    return " ".join(t.get_text() for t in fig.findobj(lambda o: hasattr(o, "get_text")))


def test_figures_are_labelled(results: dict[tuple[str, str, str], Result], synthetic: Bundle, tmp_path: Path) -> None:
    sets = [(LEVEL_A if b == "tdw-cook" else b, m, eps) for b, m, eps in babyai.bundle_sets(synthetic)]
    loc = babyai.locality_frame(sets)
    fl = babyai.figure_locality(loc)
    text = _texts(fl)
    for s in ("GoToLocal", "behavior-1k", "top-1 predictability (%)", "entropy (bits)", babyai.BABYAI, babyai.PAPER):
        assert s in text
    assert all(ax.get_legend() is not None for ax in fl.axes)
    frame = babyai.level_frame(results)
    fs = babyai.figure_levels(frame, min_saving_pct=20.0)
    text = _texts(fs)
    for s in ("GoToLocal", "latency relative to Sync (%)", "AgenticCache", "verdict threshold (20 %)",
              "BabyAI 2"):
        assert s in text
    assert [p.name for p in save_figure(fs, tmp_path, "levels")] == ["levels.png", "levels.pdf"]
    with pytest.raises(ConfigError, match="empty"):
        babyai.figure_levels(frame.clear())


# -- recording (minigrid) ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def recorded(minigrid: None, tmp_path_factory: pytest.TempPathFactory) -> tuple[babyai.CorpusConfig, Bundle]:
    config = babyai.CorpusConfig(levels=(LEVEL_A, LEVEL_B), episodes=3, train_episodes=2)
    return config, babyai.record_corpus(config, tmp_path_factory.mktemp("corpus"))


def test_record_corpus_lays_out_a_bundle(recorded: tuple[babyai.CorpusConfig, Bundle]) -> None:
    config, bundle = recorded
    assert [(s.benchmark, s.model) for s in bundle.sets()] == sorted((lv, "gpt-5") for lv in config.levels)
    for level in config.levels:
        ev, tr = bundle.episodes(level, "gpt-5"), bundle.train(level, "gpt-5")
        assert [e.info.episode_id for e in ev] == [f"{level}-gpt-5-s0-e{k:03d}" for k in range(3)]
        assert [e.info.episode_id for e in tr] == [f"{level}-gpt-5-s1-e{k:03d}" for k in range(2)]
        scenes = lambda eps: {e.info.provenance["env_seed"] for e in eps}  # noqa: E731
        assert not scenes(ev) & scenes(tr)
        assert bundle.warm_start(level, "gpt-5") is not None
    f = babyai.corpus_frame(bundle, list(config.levels))
    assert f["episodes"].to_list() == [3, 3] and f["train episodes"].to_list() == [2, 2]
    assert set(f["suite"]) == {babyai.BABYAI}


def test_record_corpus_again_removes_stale_episodes(minigrid: None, tmp_path: Path) -> None:
    babyai.record_corpus(babyai.CorpusConfig(levels=(LEVEL_A,), episodes=3, train_episodes=2), tmp_path)
    bundle = babyai.record_corpus(babyai.CorpusConfig(levels=(LEVEL_A,), episodes=2, train_episodes=1), tmp_path)
    folder = tmp_path / LEVEL_A / "gpt-5"
    assert len(list(folder.glob("*.mcap"))) == 2 and len(list((folder / "train").glob("*.mcap"))) == 1
    assert len(bundle.episodes(LEVEL_A, "gpt-5")) == 2


def test_record_corpus_refuses_shared_scenes(minigrid: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import numpy as np

    monkeypatch.setattr(babyai, "episode_streams", lambda level, seed, k: (7, np.random.default_rng(0),
                                                                           np.random.default_rng(0)))
    with pytest.raises(ConfigError, match=r"share environment seeds \[7\]"):
        babyai.record_corpus(babyai.CorpusConfig(levels=(LEVEL_A,), episodes=1, train_episodes=1), tmp_path)
    assert not list(tmp_path.rglob("*.mcap"))


def test_record_corpus_rejects_unknown_level(minigrid: None, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown BabyAI level 'BabyAI-GoToLocl-v0'"):
        babyai.record_corpus(babyai.CorpusConfig(levels=("BabyAI-GoToLocl-v0",)), tmp_path)


def test_strategies_run_on_the_recorded_corpus(recorded: tuple[babyai.CorpusConfig, Bundle]) -> None:
    config, bundle = recorded
    res = strategies.run_strategies(bundle, benchmarks=list(config.levels))
    f = babyai.level_frame(res)
    assert f["benchmark"].to_list() == list(config.levels)
    assert f["episodes"].to_list() == [3, 3]
    v = babyai.verdict(f)
    assert len(v.pays) + len(v.fails) == 2 and "of 2 BabyAI levels" in v.text

"""``cachesim replay``: the Table 2 text, the JSON contract, byte-for-byte determinism, the
event log file, and the paper's direction on TDW-MAT-like episodes."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from test_engine import random_plans, write_episode

from cachesim.cli import main
from cachesim.replay import replay

KEYS = {"success_rate", "latency_s", "input_tokens", "output_tokens", "cost_usd", "llm_calls", "decisions", "hits",
        "hit_rate", "wrong_hits", "misses"}
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def traces(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    d = tmp_path / "ev"
    for k in range(3):
        write_episode(d / f"e{k}.mcap", {"a": random_plans(rng, 25), "b": random_plans(rng, 20)})
    write_episode(tmp_path / "train" / "t0.mcap", {"a": random_plans(rng, 40), "b": random_plans(rng, 40)})
    return tmp_path


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["replay", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_table_has_a_row_per_strategy(traces: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, str(traces / "ev"), "--prefill", str(traces / "train"), "--delay", "lognormal")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("3 episodes, delay lognormal")
    assert lines[1].split()[:5] == ["strategy", "SR", "latency", "h", "tokens"]
    assert [ln.split()[0] for ln in lines[2:6]] == ["sync", "parallel", "speculative", "agenticcache"]
    assert lines[2].split()[8] == "-"   # no hit rate without a cache
    assert lines[6] == "" and lines[8].split()[:5] == ["benchmark", "model", "strategy", "n", "SR"]
    # one benchmark x model here: its four rows, then the four strategies pooled
    assert [ln.split()[2] for ln in lines[9:]] == ["sync", "parallel", "speculative", "agenticcache"] * 2
    assert [ln.split()[:2] for ln in lines[13:]] == [["all", "all"]] * 4


def test_json_contract_and_byte_identical_reruns(traces: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = (str(traces / "ev"), "--prefill", str(traces / "train"), "--delay", "lognormal", "--json")
    args = (*base, "--seed", "5")
    _, a, _ = run_cli(capsys, *args)
    _, b, _ = run_cli(capsys, *args)
    assert a == b
    doc = json.loads(a)
    assert doc["schema_version"] == 1 and doc["episodes"] == 3
    assert set(doc["strategies"]) == {"sync", "parallel", "speculative", "agenticcache"}
    for name, s in doc["strategies"].items():
        assert KEYS <= set(s), name
        assert s["config"]["seed"] == 5 and s["config"]["strategy"]["name"] == name
    assert doc["strategies"]["agenticcache"]["config"]["policy"]["name"] == "agenticcache"
    _, c, _ = run_cli(capsys, *base, "--seed", "6")
    assert c != a


def test_options_events_and_errors(traces: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_file = tmp_path / "ev.parquet"
    code, out, _ = run_cli(capsys, str(traces / "ev"), "--strategy", "sync,agenticcache", "--set",
                           "agenticcache.updates=false", "--set", "agenticcache.replacement=false",
                           "--events", str(out_file), "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["strategies"]["agenticcache"]["config"]["strategy"]["options"]["updates"] is False
    ev = pl.read_parquet(out_file)
    assert set(ev["strategy"].unique()) == {"sync", "agenticcache"}
    assert ev.filter(pl.col("strategy") == "sync").height == doc["strategies"]["sync"]["decisions"]
    code, _, err = run_cli(capsys, str(traces / "ev"), "--strategy", "snyc")
    assert code == 2 and "did you mean 'sync'" in err
    code, _, err = run_cli(capsys, str(traces / "ev"), "--set", "agenticcache.period=3")
    assert code == 2 and "unknown option 'period'" in err


def _tdw_mat_like(tmp_path: Path) -> tuple[list, list]:
    if importlib.util.find_spec("cachesim.synth.tdw_mat") is not None:
        from cachesim.synth.generator import generate

        paths = generate("tdw-mat", "gpt-5", 6, 0, tmp_path / "tdw", train_episodes=4)
        train = [p for p in paths if p.parent.name == "train"]
        return [p for p in paths if p not in train], train
    bundled = REPO / "traces" / "tdw-mat" / "gpt-5"
    if (bundled / "train").is_dir():
        return sorted(bundled.glob("*.mcap")), sorted((bundled / "train").glob("*.mcap"))
    pytest.skip("neither cachesim.synth's tdw-mat profile nor bundled traces under traces/tdw-mat/gpt-5 exist yet")


def test_the_papers_direction_on_tdw_mat_like_episodes(tmp_path: Path) -> None:
    evals, train = _tdw_mat_like(tmp_path)
    t = {s: replay(evals, strategy=s, prefill=train if s == "agenticcache" else None, delay="lognormal").totals
         for s in ("sync", "parallel", "parallel:staleness=state", "agenticcache")}
    tokens = {s: v["input_tokens"] + v["output_tokens"] for s, v in t.items()}
    assert t["agenticcache"]["latency_s"] < t["sync"]["latency_s"]
    assert tokens["agenticcache"] < tokens["sync"]
    # every prefetch is a full call: CoELA's membership test re-plans none, the state rule some;
    # an agent's prefetch about a decision past the budget (a continued episode's) is never run
    assert tokens["sync"] <= tokens["parallel"] < tokens["parallel:staleness=state"]
    assert 0 <= t["parallel"]["llm_calls"] - t["sync"]["llm_calls"] <= 2 * len(evals)
    assert t["parallel"]["latency_s"] < t["sync"]["latency_s"]
    assert t["sync"]["success_rate"] == pytest.approx(t["sync"]["reference_success_rate"])


def test_training_traces_under_the_eval_directory_are_not_replayed(traces: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, str(traces), "--prefill", str(traces / "train"), "--strategy", "sync", "--json")
    assert code == 0 and json.loads(out)["episodes"] == 3


def test_prefill_before_the_traces_and_repeated(traces: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--prefill TRAIN TRACES`` leaves TRACES to the positional (the option once swallowed it),
    and gives what ``TRACES --prefill TRAIN`` gives; ``--prefill`` repeats for more sources."""
    code, before, err = run_cli(capsys, "--prefill", str(traces / "train"), str(traces / "ev"), "--json")
    assert code == 0, err
    _, after, _ = run_cli(capsys, str(traces / "ev"), "--prefill", str(traces / "train"), "--json")
    assert before == after
    _, cold, _ = run_cli(capsys, str(traces / "ev"), "--json")
    assert json.loads(cold) != json.loads(after)
    (traces / "train2").mkdir()
    (traces / "train2" / "t0.mcap").write_bytes((traces / "train" / "t0.mcap").read_bytes())
    code, twice, err = run_cli(capsys, "--prefill", str(traces / "train"), "--prefill", str(traces / "train2"),
                               str(traces / "ev"), "--json")
    assert code == 0, err
    doc = json.loads(twice)
    assert doc["episodes"] == 3
    assert "train/t0.mcap" in doc["strategies"]["agenticcache"]["config"]["prefill"]
    assert "train2/t0.mcap" in doc["strategies"]["agenticcache"]["config"]["prefill"]


@pytest.fixture(scope="module")
def two_folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from cachesim.synth.generator import generate

    root = tmp_path_factory.mktemp("two")
    generate("tdw-mat", "gpt-5", 4, 0, root / "mat", train_episodes=1)
    generate("tdw-cook", "gpt-5-mini", 3, 0, root / "cook")
    return root / "mat", root / "cook"


def test_several_folders_give_a_row_per_benchmark_model_strategy(two_folders, capsys: pytest.CaptureFixture[str]) -> None:
    """Each group's figures are those of replaying its folder alone: means per episode, a 95 %
    t interval around them, and latency percentiles; the pooled rows cover every episode."""
    mat, cook = two_folders
    code, out, err = run_cli(capsys, str(mat), str(cook), "--strategy", "sync,agenticcache", "--prefill",
                             str(mat / "train"), "--json")
    assert code == 0, err
    doc = json.loads(out)
    keys = [(g["benchmark"], g["model"], g["strategy"]) for g in doc["groups"]]
    assert keys == [("tdw-mat", "gpt-5", "sync"), ("tdw-mat", "gpt-5", "agenticcache"),
                    ("tdw-cook", "gpt-5-mini", "sync"), ("tdw-cook", "gpt-5-mini", "agenticcache")]
    for g in doc["groups"]:
        folder = mat if g["benchmark"] == "tdw-mat" else cook
        alone = replay(sorted(folder.glob("*.mcap")), strategy=g["strategy"], seed=0,
                       prefill=str(mat / "train") if g["strategy"] == "agenticcache" else None).episodes
        assert g["episodes"] == alone.height
        tokens = (alone["input_tokens"] + alone["output_tokens"]).cast(pl.Float64)
        for name, col in (("success", alone["success"]), ("latency_s", alone["latency_s"]), ("tokens", tokens)):
            assert g[name] == pytest.approx(col.mean(), rel=1e-12)
            assert g[f"{name}_lo"] <= g[name] <= g[f"{name}_hi"]
            half = float(col.std()) / math.sqrt(alone.height) * {4: 3.182446305284263, 3: 4.302652729749464}[alone.height]
            assert g[f"{name}_hi"] - g[name] == pytest.approx(half, rel=1e-9, abs=1e-9)
        for q in (50, 90, 99):
            assert g[f"latency_p{q}"] == pytest.approx(float(np.percentile(alone["latency_s"].to_numpy(), q)))
    assert set(doc["pooled"]) == {"sync", "agenticcache"}
    assert all(p["episodes"] == 7 for p in doc["pooled"].values())
    sync = doc["pooled"]["sync"]
    assert sync["success"] == pytest.approx(doc["strategies"]["sync"]["success_rate"])


def test_t_quantiles_and_interval() -> None:
    from cachesim.report import mean_ci, t_quantile

    table = {1: 12.7062047, 2: 4.3026527, 3: 3.1824463, 4: 2.7764451, 9: 2.2621572, 29: 2.0452296, 120: 1.9799304}
    for df, t in table.items():
        assert t_quantile(0.975, df) == pytest.approx(t, abs=1e-6), df
    mean, lo, hi = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5 and hi - mean == pytest.approx(3.1824463 * math.sqrt(5 / 3) / 2, rel=1e-7)
    assert mean_ci([7.0]) == (7.0, None, None)


def test_out_writes_a_run_folder(two_folders, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mat, cook = two_folders
    args = (str(mat), str(cook), "--strategy", "sync,agenticcache", "--prefill", str(mat / "train"), "--seed", "3")
    code, out, err = run_cli(capsys, *args, "--json", "--out", str(tmp_path / "a"), "--events", str(tmp_path / "ev.parquet"))
    assert code == 0, err
    run = tmp_path / "a"
    assert sorted(p.name for p in run.iterdir()) == ["agents.parquet", "config.json", "episodes.parquet",
                                                      "events.parquet", "groups.parquet", "totals.json"]
    assert json.loads((run / "totals.json").read_text()) == json.loads(out)
    config = json.loads((run / "config.json").read_text())
    assert config["arguments"]["seed"] == 3 and config["arguments"]["prefill"] == [str(mat / "train")]
    assert config["strategies"]["agenticcache"]["seed"] == 3
    episodes = pl.read_parquet(run / "episodes.parquet")
    assert episodes.height == 2 * 7 and episodes.columns[:3] == ["strategy", "benchmark", "model"]
    assert episodes.filter(pl.col("benchmark") == "tdw-cook")["model"].unique().to_list() == ["gpt-5-mini"]
    agents = pl.read_parquet(run / "agents.parquet")
    assert agents.height == 2 * int(episodes.filter(pl.col("strategy") == "sync")["agents"].sum())
    assert set(agents.columns) >= {"strategy", "benchmark", "model", "agent", "hits"}
    assert pl.read_parquet(run / "groups.parquet").height == 4 + 2
    assert pl.read_parquet(run / "events.parquet").equals(pl.read_parquet(tmp_path / "ev.parquet"))
    # the same arguments write the same bytes; no events file without --events
    assert run_cli(capsys, *args, "--out", str(tmp_path / "b"))[0] == 0
    assert run_cli(capsys, *args, "--out", str(tmp_path / "c"))[0] == 0
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["agents.parquet", "config.json", "episodes.parquet",
                                                                   "groups.parquet", "totals.json"]
    for name in ("agents.parquet", "config.json", "episodes.parquet", "groups.parquet", "totals.json"):
        assert (tmp_path / "b" / name).read_bytes() == (tmp_path / "c" / name).read_bytes(), name
    assert not list(tmp_path.glob(".*.tmp"))
    code, _, err = run_cli(capsys, *args, "--out", str(tmp_path / "b"))
    assert code == 2 and "--out" in err and "not an empty folder" in err


def test_the_reference_rules_are_switched_by_flags(capsys: pytest.CaptureFixture[str]) -> None:
    d = Path(__file__).resolve().parents[1] / "traces" / "tdw-mat" / "gpt-5"
    base = (str(d), "--prefill", str(d / "train"), "--strategy", "agenticcache", "--json")
    on = json.loads(run_cli(capsys, *base)[1])["strategies"]["agenticcache"]
    off = json.loads(run_cli(capsys, *base, "--no-reorder", "--no-skip-unproductive")[1])["strategies"]["agenticcache"]
    assert on["reordered"] > 0 and on["skipped"] > 0
    assert off["reordered"] == 0 and off["skipped"] == 0
    assert on["config"]["engine"]["reorder"] and not off["config"]["engine"]["reorder"]
    assert not off["config"]["engine"]["skip_unproductive"]

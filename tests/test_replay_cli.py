"""``cachesim replay``: the Table 2 text, the JSON contract, byte-for-byte determinism, the
event log file, and the paper's direction on TDW-MAT-like episodes."""

from __future__ import annotations

import importlib.util
import json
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
    assert [ln.split()[0] for ln in lines[2:]] == ["sync", "parallel", "speculative", "agenticcache"]
    assert lines[2].split()[8] == "-"   # no hit rate without a cache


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
    # every prefetch is a full call: CoELA's membership test re-plans none, the state rule some
    assert tokens["parallel"] == tokens["sync"] < tokens["parallel:staleness=state"]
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

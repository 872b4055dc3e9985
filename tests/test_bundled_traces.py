"""The bundled corpus under traces/: valid, summarised by `cachesim info`, and exactly what
`make traces` regenerates."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cachesim.cli import main
from cachesim.synth.bundle import build_bundle
from cachesim.trace import trace_paths
from cachesim.trace.validate import validate_file

TRACES = Path(__file__).resolve().parent.parent / "traces"
SYNTH = ("tdw-mat", "tdw-cook", "tdw-game", "behavior-1k")


def test_every_bundled_trace_is_valid():
    files = trace_paths(TRACES, include_train=True)
    assert len(files) >= 4 * 3 * 5
    problems = [str(p) for f in files for p in validate_file(str(f))]
    assert problems == []


def test_the_synthetic_corpus_regenerates_bit_identically(tmp_path):
    written = build_bundle(tmp_path, benchmarks=list(SYNTH))
    fresh = {p.relative_to(tmp_path): p.read_bytes() for p in written}
    shipped = {p.relative_to(TRACES): p.read_bytes() for b in SYNTH for p in trace_paths(TRACES / b, include_train=True)}
    assert fresh.keys() == shipped.keys()
    differ = sorted(str(k) for k in fresh if fresh[k] != shipped[k])
    assert differ == [], "run `make traces` and commit traces/"


def test_bundled_synthetic_traces_pass_pymcap_cli_doctor():
    """One trace of each synthetic benchmark x model folder (all written by the same writer).
    The BabyAI traces are left out: they were recorded before the writer stopped asking mcap
    for an attachment index, and re-recording them needs the minigrid they were recorded with."""
    from test_trace import _doctor

    for b in SYNTH:
        for folder in sorted(p for p in (TRACES / b).iterdir() if p.is_dir()):
            first = sorted(folder.glob("*.mcap"))[0]
            summary, bad = _doctor(first)
            assert bad == [] and summary["errors"] == summary["warnings"] == 0, (first, bad)


def test_info_summarises_the_bundle_from_summaries(capsys):
    assert main(["info", "--json", str(TRACES)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["errors"] == []
    rows = doc["files"]
    assert {r["episode"]["benchmark"] for r in rows} >= set(SYNTH)
    for r in rows:
        calls = sum(n for t, n in r["channels"].items() if t.startswith("/llm_calls/"))
        assert r["llm_calls"] == calls == r["episode"]["totals"]["llm_calls"]
        assert sum(r["decisions_per_agent"].values()) == r["episode"]["totals"]["decisions"]
    assert main(["info", str(TRACES / "tdw-mat" / "gpt-5")]) == 0
    out = capsys.readouterr().out
    assert "tdw-mat-gpt-5-s0-e000" in out and "episodes," in out
    # failed evaluation episodes are continued past the budget (format 1.3), and info says so
    failed = [r for r in rows if not r["episode"]["success"] and "/train/" not in r["file"]]
    assert failed and all(r["episode"]["continuation"]["end_step"] > r["episode"]["step_budget"] for r in failed)
    assert not any("continuation" in r["episode"] for r in rows if r["episode"]["success"] or "/train/" in r["file"])
    assert main(["info", failed[0]["file"]]) == 0
    assert "continued   past the budget to step" in capsys.readouterr().out


@pytest.mark.parametrize("bench", SYNTH)
def test_each_benchmark_folder_has_train_episodes(bench):
    for model in ("gpt-5", "gpt-5-mini", "gpt-5-nano"):
        assert len(list((TRACES / bench / model / "train").glob("*.mcap"))) >= 1
        assert len(list((TRACES / bench / model).glob("*.mcap"))) == 5

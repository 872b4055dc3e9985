"""`cachesim sweep`: the sweep file, trial ids, the Parquet dataset, resuming, executors, summary."""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from cachesim.cli import main as cli_main
from cachesim.engine import EngineConfig
from cachesim.errors import ConfigError
from cachesim.replay import replay
from cachesim.sweep import (
    ResultStore,
    load_sweep,
    plan_from_dict,
    read_results,
    run_sweep,
    summarize,
)
from cachesim.sweep.grid import range_values
from cachesim.sweep.store import TMP_PREFIX
from cachesim.sweep.summary import configurations, pareto_front
from cachesim.sweep.worker import TrialTask
from cachesim.synth.generator import generate
from cachesim.warmstart import resolve_warm_start

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six TDW-MAT-like evaluation episodes and two training episodes (in train/)."""
    root = tmp_path_factory.mktemp("sweep-corpus") / "mat"
    generate("tdw-mat", "gpt-5", 6, 0, root, train_episodes=2)
    return root


@pytest.fixture(scope="session")
def corpus_b(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sweep-corpus-b") / "cook"
    generate("tdw-cook", "gpt-5", 3, 0, root, train_episodes=1)
    return root


def doc(corpus: Path, **over: object) -> dict:
    """Sync plus the agenticcache ablation at two latency scales: 2 x (1 + 4) = 10 trials."""
    d = {
        "sweep": {"name": "t"},
        "corpus": [{"name": "mat", "traces": [str(corpus / "*.mcap")], "prefill": str(corpus / "train")}],
        "strategy": [
            {"name": "sync"},
            {"name": "agenticcache", "updates": [False, True], "replacement": [False, True]},
        ],
        "delay": [{"name": "recorded", "scale": [0.5, 2.0]}],
    }
    d.update(over)
    return d


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# -- the sweep file ------------------------------------------------------------------------------


def test_expansion_is_the_product_in_file_order(corpus: Path, corpus_b: Path) -> None:
    d = doc(corpus, sweep={"name": "t", "seeds": [0, 1]})
    d["corpus"].append({"name": "cook", "traces": str(corpus_b / "*.mcap")})
    d["strategy"][1]["policy"] = {"order": [1, 2]}
    plan = plan_from_dict(d)
    # 2 corpora x 2 seeds x (sync + 4 ablation x 2 orders) x 2 scales
    assert len(plan.trials) == 2 * 2 * (1 + 8) * 2
    assert len(set(plan.trial_ids())) == len(plan.trials)
    assert [t.corpus for t in plan.trials] == ["mat"] * 36 + ["cook"] * 36
    first = plan.trials[:18]
    assert [t.seed for t in first] == [0] * 18
    assert [t.strategy.name for t in first[:2]] == ["sync", "sync"]
    assert [t.delay.scale for t in first[:2]] == [0.5, 2.0]
    # warm start: the corpus with a prefill is warm-started, the one without is not
    assert all(t.warm for t in plan.trials if t.corpus == "mat" and t.policy is not None)
    assert not any(t.warm for t in plan.trials if t.corpus == "cook")
    assert set(plan.warm_starts) == {("mat", 1), ("mat", 2)}


def test_trial_id_hashes_the_resolved_config_not_its_spelling(corpus: Path, tmp_path: Path) -> None:
    base = plan_from_dict(doc(corpus))
    spelled = doc(corpus)
    spelled["strategy"] = [
        {"name": "sync"},
        {"replacement": [False, True], "name": "agenticcache", "updates": [False, True], "period_factor": 2.0,
         "policy": {"name": "agenticcache", "order": 2, "scoring": "C*I", "warm": True}},
    ]
    spelled["delay"] = {"name": "recorded", "scale": {"start": 0.5, "stop": 2.0, "num": 2}}
    spelled["engine"] = {"blocking": "world", "undo_steps": 0}
    assert sorted(plan_from_dict(spelled).trial_ids()) == sorted(base.trial_ids())
    other = doc(corpus)
    other["delay"] = [{"name": "recorded", "scale": [0.5, 3.0]}]
    assert len(set(plan_from_dict(other).trial_ids()) & set(base.trial_ids())) == 5
    # the id follows the traces' content, not their path
    moved = tmp_path / "moved"
    shutil.copytree(corpus, moved)
    assert plan_from_dict(doc(moved)).trial_ids() == base.trial_ids()
    generate("tdw-mat", "gpt-5", 1, 7, tmp_path / "other")
    shutil.copy(next((tmp_path / "other").glob("*.mcap")), next(moved.glob("*.mcap")))
    assert not set(plan_from_dict(doc(moved)).trial_ids()) & set(base.trial_ids())


def test_the_same_trial_twice_runs_once(corpus: Path) -> None:
    d = doc(corpus)
    d["strategy"].append({"name": "sync"})
    plan = plan_from_dict(d)
    assert len(plan.trials) == 10
    assert plan.duplicates == 2


def test_ranges() -> None:
    assert range_values({"start": 10, "stop": 50, "step": 10}, "k") == [10, 20, 30, 40, 50]
    assert range_values({"start": 10, "stop": 45, "step": 10}, "k") == [10, 20, 30, 40]
    assert range_values({"start": 0.25, "stop": 4.0, "num": 5, "log": True}, "k") == [0.25, 0.5, 1.0, 2.0, 4.0]
    tenths = range_values({"start": 0.0, "stop": 1.0, "step": 0.1}, "k")
    assert len(tenths) == 11 and tenths[3] == 0.3 and tenths[-1] == 1.0
    assert range_values({"start": 1, "stop": 3, "num": 3}, "k") == [1, 2, 3]
    assert range_values({"start": 0, "stop": 1, "num": 3}, "k") == [0.0, 0.5, 1.0]
    with pytest.raises(ConfigError, match=r"k: a range needs exactly one of 'step' and 'num'"):
        range_values({"start": 0, "stop": 1}, "k")
    with pytest.raises(ConfigError, match=r"k.step: expected a finite number > 0; got 0"):
        range_values({"start": 0, "stop": 1, "step": 0}, "k")
    with pytest.raises(ConfigError, match=r"k: unknown range key\(s\) stpo"):
        range_values({"start": 0, "stpo": 1, "num": 2}, "k")


BAD = [
    (lambda d: d.update(sweeps={}), "top level: unknown key 'sweeps'"),
    (lambda d: d["strategy"][1].update(updatez=True), "strategy[1].updatez: unknown option of strategy 'agenticcache'"),
    (lambda d: d["strategy"][1].update(updates=[True, 3]), "strategy[1].updates = 3: strategy 'agenticcache' option 'updates': expected a boolean"),
    (lambda d: d["strategy"][1].update(policy={"order": [2, 4]}), "strategy[1].policy.order = 4: agenticcache policy: order must be 1, 2 or 3; got 4"),
    (lambda d: d["strategy"][1].update(policy={"scoring": "C*J"}), "strategy[1].policy.scoring = \"C*J\""),
    (lambda d: d["strategy"][1].update(query_period={"start": 0, "stop": 10, "step": 5}), "strategy[1].query_period = 0"),
    (lambda d: d["strategy"][0].update(name="synk"), "strategy[0].name: unknown strategy 'synk'; did you mean 'sync'?"),
    (lambda d: d["strategy"][0].update(policy={"name": "agenticcache"}), "strategy[0].policy: strategy 'sync' takes no policy"),
    (lambda d: d["delay"][0].update(scael=2), "delay[0].scael: unknown option of delay model 'recorded' (valid: scale)"),
    (lambda d: d["delay"][0].update(scale=-1), "delay[0].scale = -1"),
    (lambda d: d.update(engine={"blocking": "all"}), "engine.blocking = \"all\": engine: blocking must be one of"),
    (lambda d: d.update(engine={"record_events": True}),
     "engine.record_events: unknown option of engine (valid: blocking, max_events, reorder, skip_unproductive, undo_steps)"),
    (lambda d: d.update(delay={"name": "queue", "base": "lognormal", "slots": [2, 0]}), "delay.slots = 0: queue delay: slots must be between 1 and 100000"),
    (lambda d: d.update(delay={"name": "queue", "base": ["lognormal", "queue"], "slots": 2}),
     "delay.base = \"queue\": queue delay: base must not itself be a queue"),
    (lambda d: d.update(delay={"name": "queue", "base": "lognormal"}), "delay (base=lognormal): queue delay: give slots=K"),
    (lambda d: d.update(sweep={"seeds": [0, -1]}), "sweep.seeds: expected an integer in [0, 2**32); got -1"),
    (lambda d: d.update(sweep={"target_model": "gpt-9"}), "sweep.target_model: unknown model 'gpt-9'"),
    (lambda d: d["corpus"][0].update(traces="/nonexistent/*.mcap"), "corpus[0].traces: '/nonexistent/*.mcap' matches no file"),
    (lambda d: d["corpus"][0].pop("prefill") and d["strategy"][1].update(policy={"warm": True}),
     "strategy[1].policy.warm: corpus 'mat' has no prefill"),
    (lambda d: d.pop("strategy"), "no [[strategy]] table"),
    (lambda d: d["corpus"][0].update(traces=[d["corpus"][0]["traces"][0], __file__]),
     "corpus[0].traces: " + __file__ + ": header: not an MCAP file"),
]


@pytest.mark.parametrize(("edit", "message"), BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_validation_names_the_toml_key(corpus: Path, tmp_path: Path, edit, message: str) -> None:
    d = doc(corpus)
    edit(d)
    with pytest.raises(ConfigError, match=re.escape(message)):
        plan_from_dict(d, source="s.toml")


def test_an_invalid_file_runs_nothing(corpus: Path, tmp_path: Path) -> None:
    f = write_toml(tmp_path / "bad.toml", f"""
[[corpus]]
traces = "{corpus}/*.mcap"
[[strategy]]
name = "agenticcache"
updates = [true, "maybe"]
""")
    with pytest.raises(ConfigError, match=re.escape(f"{f}: strategy[0].updates = \"maybe\"")):
        run_sweep(f, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_each_makes_one_corpus_per_folder(corpus: Path, corpus_b: Path, tmp_path: Path) -> None:
    root = tmp_path / "traces"
    shutil.copytree(corpus, root / "tdw-mat" / "gpt-5")
    shutil.copytree(corpus_b, root / "tdw-cook" / "gpt-5")
    (root / "notes.md").write_text("not a corpus")
    (tmp_path / "ex").mkdir()
    f = write_toml(tmp_path / "ex" / "s.toml", '[[corpus]]\neach = "../traces/*/*"\n[[strategy]]\nname = "agenticcache"\n')
    plan = load_sweep(f)
    assert list(plan.corpora) == ["tdw-cook/gpt-5", "tdw-mat/gpt-5"]
    mat = plan.corpora["tdw-mat/gpt-5"]
    assert len(mat.traces) == 6 and len(mat.prefill) == 2
    assert all("/train/" not in p for p in mat.traces)


# -- running -------------------------------------------------------------------------------------


def test_rows_are_the_replay_metrics_plus_every_config_field(corpus: Path, tmp_path: Path) -> None:
    plan = plan_from_dict(doc(corpus))
    rows = run_sweep(plan, tmp_path / "out", workers=1).results()
    assert rows.height == len(plan.trials) * 6
    t = next(t for t in plan.trials if t.policy is not None and not t.strategy.updates and t.strategy.replacement)
    mine = rows.filter(pl.col("trial_id") == t.id)
    warm = resolve_warm_start(str(corpus / "train"), 2)
    ref = replay(sorted(corpus.glob("*.mcap")), strategy=t.strategy, policy=t.policy, delay=t.delay, seed=t.seed,
                 prefill=warm, engine=t.engine, record_events=False).episodes
    assert_frame_equal(mine.select(ref.columns), ref)
    first = mine.row(0, named=True)
    expected = {"corpus": "mat", "seed": 0, "strategy": "agenticcache", "strategy.updates": False,
                "strategy.replacement": True, "strategy.query_period": None, "strategy.period_factor": 2.0,
                "policy": "agenticcache", "policy.order": 2, "policy.scoring": "C*I", "policy.fields": None,
                "warm": True, "delay": "recorded", "delay.scale": t.delay.scale, "engine.blocking": "world",
                "engine.undo_steps": 0, "target_model": None}
    assert {k: first[k] for k in expected} == expected
    sync = rows.filter(pl.col("strategy") == "sync")
    assert sync["policy.order"].is_null().all()


def test_same_rows_for_any_worker_count_chunking_and_streaming(corpus: Path, corpus_b: Path, tmp_path: Path) -> None:
    d = doc(corpus)
    d["corpus"].append({"name": "cook", "traces": str(corpus_b / "*.mcap"), "prefill": str(corpus_b / "train")})
    plan = plan_from_dict(d)
    one = run_sweep(plan, tmp_path / "w1", workers=1).results()
    two = run_sweep(plan, tmp_path / "w2", workers=2, chunk=1).results()
    streamed = run_sweep(plan, tmp_path / "s2", workers=2, stream=True).results()
    assert one.height == len(plan.trials) * 6 // 2 + len(plan.trials) * 3 // 2
    assert_frame_equal(one, two)
    assert_frame_equal(one, streamed)


def test_a_worker_decodes_each_trace_once(corpus: Path, tmp_path: Path) -> None:
    plan = plan_from_dict(doc(corpus))
    seen: list[tuple[int, int]] = []
    run_sweep(plan, tmp_path / "a", workers=2, chunk=1, on_result=lambda r: seen.append((r.pid, r.decoded)))
    assert len(seen) == len(plan.trials)
    per_worker: dict[int, int] = {}
    for pid, n in seen:
        per_worker[pid] = per_worker.get(pid, 0) + n
    assert set(per_worker.values()) == {6}
    seen.clear()
    run_sweep(plan, tmp_path / "b", workers=2, stream=True, on_result=lambda r: seen.append((r.pid, r.decoded)))
    assert [n for _, n in seen] == [6] * len(seen)


class Stop(Exception):
    pass


def test_killed_sweep_resumes_to_the_clean_result(corpus: Path, tmp_path: Path) -> None:
    plan = plan_from_dict(doc(corpus))
    clean = run_sweep(plan, tmp_path / "clean", workers=1).results()
    out = tmp_path / "killed"
    finished = []

    def hook(res) -> None:
        finished.extend(res.trial_ids)
        if len(finished) >= 3:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(plan, out, workers=1, chunk=1, on_result=hook)
    store = ResultStore(out)
    assert store.done() == set(finished)
    assert store.read().height == 3 * 6
    assert not list(out.glob(f"{TMP_PREFIX}*"))
    again = run_sweep(plan, out, workers=2, chunk=2)
    assert (again.ran, again.skipped) == (len(plan.trials) - 3, 3)
    raw = pl.concat([pl.read_parquet(p) for p in store.parts()], how="diagonal_relaxed")
    assert raw.select("trial_id", "episode").is_duplicated().sum() == 0
    assert_frame_equal(again.results(), clean)
    parts = store.parts()
    third = run_sweep(plan, out, workers=2)
    assert (third.ran, third.skipped) == (0, len(plan.trials))
    assert store.parts() == parts


def test_sigkill_leaves_a_readable_dataset_that_resumes(corpus: Path, tmp_path: Path) -> None:
    f = write_toml(tmp_path / "s.toml", f"""
[[corpus]]
traces = "{corpus}/*.mcap"
prefill = "{corpus}/train"
[[strategy]]
name = "agenticcache"
updates = [false, true]
replacement = [false, true]
policy = {{ scoring = ["C*I", "C", "I"] }}
[[delay]]
name = "recorded"
scale = {{ start = 0.25, stop = 4.0, num = 32, log = true }}
""")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cachesim.cli", "sweep", str(f), "--out", str(out),
                             "--workers", "1", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not ResultStore(out).parts() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    still_running = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert still_running, proc.stderr.read().decode() if proc.stderr else ""
    proc.stderr.close()
    (out / f"{TMP_PREFIX}part-half-written.parquet").write_bytes(b"PAR1 torn")
    store = ResultStore(out)
    partial = store.read()
    n = len(store.done())
    assert 0 < n < 384 and partial.height == n * 6
    plan = load_sweep(f)
    assert cli_main(["sweep", str(f), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert not list(out.glob(f"{TMP_PREFIX}*"))
    clean = run_sweep(plan, tmp_path / "clean", workers=1).results()
    assert_frame_equal(store.read(plan.trial_ids()), clean)


def test_one_writer_per_folder(tmp_path: Path) -> None:
    a = ResultStore(tmp_path)
    a.lock()
    with pytest.raises(ConfigError, match="is in use by another sweep"):
        ResultStore(tmp_path).lock()
    a.unlock()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / ".lock").write_text(dead.stdout.strip())
    b = ResultStore(tmp_path)
    b.lock()
    b.unlock()


def _read_pandas(folder: Path) -> pl.DataFrame:
    import pandas as pd

    return pl.from_pandas(pd.read_parquet(folder))


def _read_polars(folder: Path) -> pl.DataFrame:
    return pl.read_parquet(folder / "*.parquet")


def _read_pyarrow(folder: Path) -> pl.DataFrame:
    pq = pytest.importorskip("pyarrow.parquet")
    return pl.from_arrow(pq.read_table(folder))


def _read_duckdb(folder: Path) -> pl.DataFrame:
    duckdb = pytest.importorskip("duckdb", reason="duckdb is not installed (the test extra installs it)")
    return duckdb.sql(f"SELECT * FROM read_parquet('{folder}/*.parquet')").pl()


@pytest.mark.parametrize("reader", [_read_pandas, _read_polars, _read_pyarrow, _read_duckdb],
                         ids=["pandas", "polars", "pyarrow", "duckdb"])
def test_plain_readers_read_every_row_and_column_of_a_folder(corpus: Path, tmp_path: Path, reader) -> None:
    """Sync parts (no agenticcache knobs) and agenticcache parts share one schema, so a plain
    reader of the folder gets what read_results gets: every row, every column, the knobs null
    where they do not apply."""
    plan = plan_from_dict(doc(corpus))
    out = tmp_path / "out"
    run_sweep(plan, out, workers=1, chunk=1)
    store = ResultStore(out)
    assert len({tuple(pl.read_parquet_schema(p).items()) for p in store.parts()}) == 1
    ref = store.read()
    got = reader(out)
    assert got.columns == ref.columns
    got = got.sort("trial_id", "episode")
    assert_frame_equal(got, ref, check_dtypes=False)
    assert got.filter(pl.col("strategy") == "sync")["strategy.updates"].is_null().all()


def test_an_old_folder_of_unaligned_parts_reads_and_is_aligned_on_the_next_write(corpus: Path, tmp_path: Path) -> None:
    """Parts written before the store aligned them (sync parts without the agenticcache knob
    columns): read_results reads them, and the next run into the folder rewrites them to the
    folder's schema."""
    plan = plan_from_dict(doc(corpus))
    clean = run_sweep(plan, tmp_path / "clean", workers=1).results()
    old = tmp_path / "old"
    old.mkdir()
    sync = clean.filter(pl.col("strategy") == "sync")
    sync = sync.select([c for c in sync.columns if not sync[c].is_null().all()])
    cache = clean.filter(pl.col("strategy") == "agenticcache")
    first = cache["trial_id"][0]
    sync.write_parquet(old / "part-00000001-aaaaaaaaaaaa.parquet")
    cache.filter(pl.col("trial_id") == first).write_parquet(old / "part-00000002-bbbbbbbbbbbb.parquet")
    assert "strategy.updates" not in pl.read_parquet_schema(old / "part-00000001-aaaaaaaaaaaa.parquet")
    partial = read_results(old)
    assert partial.height == sync.height + 6
    assert_frame_equal(partial, clean.filter(pl.col("trial_id").is_in(partial["trial_id"].unique().to_list())))
    again = run_sweep(plan, old, workers=1)
    assert (again.ran, again.skipped) == (len(plan.trials) - 3, 3)
    store = ResultStore(old)
    assert len({tuple(pl.read_parquet_schema(p).items()) for p in store.parts()}) == 1
    assert_frame_equal(read_results(old), clean)
    assert_frame_equal(_read_polars(old).sort("trial_id", "episode"), clean)


# -- summary -------------------------------------------------------------------------------------


def _rows(points: dict[str, tuple[float, float, float]]) -> pl.DataFrame:
    """Two episodes per configuration; ``(latency, cost, success)`` per-episode means."""
    out = []
    for cid, (lat, cost, succ) in points.items():
        for e, d in enumerate((-1.0, 1.0)):
            out.append({"trial_id": f"t{cid}", "config_id": cid, "corpus": "c", "episode": e, "strategy": "agenticcache",
                        "strategy.updates": cid != "a", "delay": "recorded", "delay.scale": 1.0,
                        "engine.undo_steps": 0, "success": succ, "latency_s": lat + d, "cost_usd": cost + d / 100,
                        "input_tokens": 10, "output_tokens": 5, "hits": 1, "decisions": 2, "accuracy": 0.5,
                        "llm_calls": 3})
    return pl.DataFrame(out)


def test_pareto_front_and_best_per_metric() -> None:
    rows = _rows({"a": (10.0, 0.50, 0.9), "b": (20.0, 0.20, 0.8), "c": (15.0, 0.60, 0.7),
                  "d": (30.0, 0.20, 0.6), "e": (40.0, 0.10, 0.5)})
    configs = configurations(rows)
    assert configs.filter(pl.col("config_id") == "b")["cost_usd"].item() == pytest.approx(0.20)
    assert pareto_front(configs)["config_id"].to_list() == ["a", "b", "e"]
    s = summarize(rows)
    best = {m: (v, label) for m, _, v, label in s.best}
    assert best["success rate"] == (pytest.approx(0.9), "updates=false")
    assert best["latency s/episode"] == (pytest.approx(10.0), "updates=false")
    assert best["cost $/episode"][0] == pytest.approx(0.10)
    text = s.render("t")
    assert "5 configurations, 5 trials, 10 rows (2 episodes per configuration)" in text
    assert "Pareto front, latency against cost (3 of 5" in text
    assert len(text.splitlines()) < 25


def test_summary_labels_name_only_what_varies(corpus: Path, tmp_path: Path) -> None:
    rows = run_sweep(plan_from_dict(doc(corpus)), tmp_path / "o", workers=1).results()
    labels = set(configurations(rows)["label"].to_list())
    assert "sync scale=0.5" in labels
    assert "agenticcache replacement=true updates=false scale=2" in labels
    assert len(labels) == 10


def test_a_sweep_without_a_policy_summarises(corpus: Path, tmp_path: Path) -> None:
    """Only strategies without a policy: the rows have ``warm`` but no ``policy`` column."""
    rows = run_sweep(plan_from_dict(doc(corpus, strategy=[{"name": "sync"}, {"name": "parallel"}])),
                     tmp_path / "o", workers=1).results()
    assert "policy" not in rows.columns
    assert sorted(configurations(rows)["label"].to_list()) == [
        "parallel scale=0.5", "parallel scale=2", "sync scale=0.5", "sync scale=2"]
    assert "best" in summarize(rows).render("t").lower()


# -- command line --------------------------------------------------------------------------------


def test_cli_runs_resumes_and_reports_errors(corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = write_toml(tmp_path / "s.toml", f"""
[sweep]
name = "cli"
[[corpus]]
traces = "{corpus}/*.mcap"
prefill = "{corpus}/train"
[[strategy]]
name = "sync"
[[strategy]]
name = "agenticcache"
""")
    out = tmp_path / "out"
    assert cli_main(["sweep", str(f), "--out", str(out), "--dry-run"]) == 0
    assert capsys.readouterr().out.splitlines()[1] == "0 done, 2 to run"
    assert cli_main(["sweep", str(f), "--out", str(out), "--workers", "1"]) == 0
    cap = capsys.readouterr()
    assert "sweep 'cli': 2 configurations, 2 trials, 12 rows" in cap.out
    assert "best configuration per metric" in cap.out and "Pareto front" in cap.out
    assert "2/2 trials" in cap.err and "ran 2 trials (0 done before)" in cap.err
    assert cli_main(["sweep", str(f), "--out", str(out), "--workers", "1"]) == 0
    assert "ran 0 trials (2 done before)" in capsys.readouterr().err
    bad = write_toml(tmp_path / "bad.toml", f.read_text().replace('name = "agenticcache"', 'name = "agenticcache"\nupdates = 2'))
    assert cli_main(["sweep", str(bad), "--out", str(tmp_path / "o2")]) == 2
    assert "strategy[1].updates = 2" in capsys.readouterr().err


def test_example_ablation_on_a_small_bundle(tmp_path: Path) -> None:
    from cachesim.synth.bundle import BundleConfig, build_bundle

    build_bundle(tmp_path / "traces", BundleConfig(eval_episodes=1, models=("gpt-5", "gpt-5-nano")), ["tdw-mat"])
    (tmp_path / "examples").mkdir()
    f = tmp_path / "examples" / "ablation.toml"
    shutil.copy(REPO / "examples" / "ablation.toml", f)
    plan = load_sweep(f)
    assert list(plan.corpora) == ["tdw-mat/gpt-5", "tdw-mat/gpt-5-nano"]
    assert len(plan.trials) == 25 * 2
    rows = run_sweep(plan, tmp_path / "out", workers=1).results()
    s = summarize(rows)
    assert s.configs.height == 25
    assert math.isclose(s.configs["episodes"].sum(), 50)
    assert os.path.isdir(tmp_path / "out")


def _trial_task(i: int, columns: tuple) -> TrialTask:
    return TrialTask(id=f"t{i}", strategy=None, policy=None, warm=None, delay=None, engine=EngineConfig(), seed=0,
                     target_model=None, columns=columns)


@pytest.mark.parametrize("same", [True, False])
def test_trial_columns_are_those_of_concatenating_each_trials_frame(same: bool) -> None:
    """The rows of a task are each trial's frame with its columns in front, as concatenating them
    one trial at a time with ``diagonal_relaxed`` gives: whether or not the trials carry the same
    columns (the first is the common case, built without concatenating)."""
    from cachesim.sweep.worker import DTYPES, _with_trial_columns

    cols = [(("strategy", "agenticcache", "str"), ("updates", i % 2 == 0, "bool"), ("scale", 0.5 * i, "float"))
            for i in range(3)]
    if not same:
        cols[1] = (("strategy", "sync", "str"), ("seed_x", 7, "int"))
    trials = tuple(_trial_task(i, c) for i, c in enumerate(cols))
    n_eps = 2
    frame = pl.DataFrame({"episode": [0, 1] * 3, "decisions": list(range(6))})
    got = _with_trial_columns(frame, trials, n_eps)
    parts = []
    for k, t in enumerate(trials):
        head = pl.DataFrame([pl.Series(n, [v] * n_eps, dtype=DTYPES[d]) for n, v, d in t.columns])
        parts.append(pl.concat([head, frame[k * n_eps:(k + 1) * n_eps]], how="horizontal"))
    want = pl.concat(parts, how="diagonal_relaxed")
    assert got.columns == want.columns
    assert got.equals(want)


def test_conform_orders_and_fills_columns() -> None:
    from cachesim.sweep.store import conform

    rows = pl.DataFrame({"b": [1, 2], "a": ["x", "y"]})
    same = conform(rows, {"a": pl.String, "b": pl.Int64})
    assert same.columns == ["a", "b"] and same["b"].to_list() == [1, 2]
    wider = conform(rows, {"a": pl.String, "b": pl.Float64, "c": pl.Int64})
    assert wider.schema == {"a": pl.String, "b": pl.Float64, "c": pl.Int64}
    assert wider["c"].to_list() == [None, None]
    with pytest.raises(ValueError, match="outside"):
        conform(rows, {"a": pl.String})


class _Remote:
    """An executor whose workers do not see the results folder (as a Ray cluster's): rows come back."""

    name = "remote"
    workers = 1

    def map(self, tasks):
        from cachesim.sweep.worker import run_task

        for t in tasks:
            assert t.sink is None
            res = run_task(t)
            assert res.staged is None
            yield res

    def close(self) -> None:
        pass


def test_parts_staged_by_workers_equal_rows_sent_back(corpus: Path, tmp_path: Path) -> None:
    plan = plan_from_dict(doc(corpus))
    staged = run_sweep(plan, tmp_path / "staged", workers=2, chunk=1)
    sent = run_sweep(plan, tmp_path / "sent", executor=_Remote(), chunk=1)
    assert_frame_equal(staged.results(), sent.results())
    store = ResultStore(tmp_path / "staged")
    assert len(store.parts()) == len(plan.trials)
    assert not [p for p in (tmp_path / "staged").iterdir() if p.name.startswith(TMP_PREFIX)]
    assert len({tuple(pl.read_parquet_schema(p).items()) for p in store.parts()}) == 1


def test_a_staged_part_is_adopted_into_the_folder_schema(tmp_path: Path) -> None:
    """A part staged before another brought a new column is rewritten with it; one of the folder's
    schema is renamed into place; a staged part a stopped run left is removed by the next lock."""
    from cachesim.sweep.store import STAGED_PREFIX, stage

    store = ResultStore(tmp_path / "r")
    store.lock()
    store.reserve({"trial_id": pl.String, "x": pl.Int64})
    sink = store.sink()
    a, schema_a = stage(sink, pl.DataFrame({"trial_id": ["a"], "episode": [0], "x": [1], "y": [2.5]}))
    b, schema_b = stage(sink, pl.DataFrame({"trial_id": ["b"], "episode": [0]}))
    assert a.name.startswith(STAGED_PREFIX) and "y" not in schema_b and schema_b["x"] == pl.Int64
    first = store.adopt(a, schema_a)
    second = store.adopt(b, schema_b)
    assert not a.exists() and not b.exists()
    assert pl.read_parquet_schema(first) == pl.read_parquet_schema(second) == schema_a
    got = store.read()
    assert got.rows() == [("a", 0, 1, 2.5), ("b", 0, None, None)]
    with pytest.raises(ValueError, match="not a part staged"):
        store.adopt(tmp_path / "elsewhere.parquet", schema_a)
    left, _ = stage(store.sink(), pl.DataFrame({"trial_id": ["c"], "episode": [0]}))
    store.unlock()
    ResultStore(tmp_path / "r").lock()
    assert not left.exists() and len(ResultStore(tmp_path / "r").parts()) == 2


def test_a_worker_keeps_its_decoded_corpora_out_of_the_collector_until_it_drops_one(corpus: Path, tmp_path: Path) -> None:
    import dataclasses
    import gc
    import weakref

    from cachesim.engine import replay_episodes
    from cachesim.replay import episode_data, plan_lane
    from cachesim.sweep.run import make_tasks
    from cachesim.sweep.worker import EpisodeCache

    plan = plan_from_dict(doc(corpus))
    ref = make_tasks(plan, plan.trials, 1)[0].corpus
    cache = EpisodeCache(budget_bytes=0)
    try:
        eps, n = cache.get(ref)
        assert n == len(eps) > 0 and gc.get_freeze_count() > 0
        datas = [episode_data(e) for e in eps]
        replay_episodes(datas, [plan_lane("sync", None, "recorded", 0)])
        kept = weakref.ref(datas[0])
        del eps, datas
        other = dataclasses.replace(ref, fingerprint=ref.fingerprint + "-other")
        cache.get(other)
        assert list(cache.items) == [other.fingerprint]
        gc.collect()
        assert kept() is None, "a dropped corpus (its prepared calls refer back to it) was frozen again"
        cache.clear()
        assert gc.get_freeze_count() == 0
    finally:
        gc.unfreeze()

"""The loop models of the ``agenticcache`` strategy (``docs/model.md``, Loop models): what a
miss does, how the updater is paced and when an answer runs, each pinned by a closed form on a
hand-made episode; and which loop a trace names."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from test_engine import write_episode

from cachesim.replay import replay
from cachesim.trace import read_episode
from cachesim.trace.validate import validate_file


def _plan(t: str, dur: int, lat: float) -> tuple:
    return (t, dur, {"held": 0}, 1, lat, 100, 10)


def test_a_waiting_miss_lets_the_environment_run_while_another_agent_acts(tmp_path: Path) -> None:
    # agent b misses at step 0 and waits 5 s for its query; agent a has nothing to decide until
    # step 20. combo (wait): the environment runs meanwhile, so b's plan starts at step 5 and only
    # a's own miss (alone then) pauses it; miss=block (world blocking): b's wait pauses it at step 0.
    plans = {"a": [_plan("x", 4, 5.0)], "b": [_plan("y", 3, 5.0)]}
    ep = write_episode(tmp_path / "w.mcap", plans, gaps={"a": 20})
    steps = 20 + 4
    got = {}
    for miss in ("wait", "block"):
        r = replay(ep, strategy=f"agenticcache:loop=combo,miss={miss}", delay="recorded")
        got[miss] = r
        assert r.totals["steps"] == steps
        assert r.totals["success_rate"] == 1.0
    assert got["wait"].totals["latency_s"] == pytest.approx(steps * 1.0 + 5.0)
    assert got["block"].totals["latency_s"] == pytest.approx(steps * 1.0 + 10.0)
    assert got["wait"].plans.filter(agent="b")["start"].to_list() == [5]
    assert got["block"].plans.filter(agent="b")["start"].to_list() == [0]


def test_a_random_miss_runs_at_once_and_the_back_to_back_updater_is_suppressed_by_a_confirmation(
        tmp_path: Path) -> None:
    # one plan type: coela's random miss draws it (right) and runs it without waiting; the query
    # sent at that decision confirms it 10 s later, which suppresses the updater until the next
    # decision: one call, no wait. textbook: the miss blocks 10 s.
    ep = write_episode(tmp_path / "r.mcap", {"a": [_plan("x", 100, 10.0)]}, types=("x",))
    coela = replay(ep, strategy="agenticcache:loop=coela", delay="recorded").totals
    assert (coela["misses"], coela["llm_calls"], coela["confirmations"]) == (1, 1, 1)
    assert coela["wait_s"] == 0.0
    assert coela["latency_s"] == pytest.approx(100.0)
    textbook = replay(ep, strategy="agenticcache:loop=textbook", delay="recorded").totals
    assert textbook["llm_calls"] == 1 and textbook["latency_s"] == pytest.approx(110.0)


def test_an_unsuppressed_back_to_back_updater_keeps_one_query_in_flight(tmp_path: Path) -> None:
    # coherent (requery always): the miss's query answers at 10 s and the plan runs from then to
    # 110 s; a new query goes out as each answer is handled, at 10, 20, ..., 100 s, and at 110 s
    # the answer comes before the plan's end: 1 + 11 calls, 11 confirmations.
    ep = write_episode(tmp_path / "b.mcap", {"a": [_plan("x", 100, 10.0)]}, types=("x",))
    t = replay(ep, strategy="agenticcache:loop=coherent", delay="recorded").totals
    assert t["latency_s"] == pytest.approx(110.0)
    assert t["llm_calls"] == 12
    assert t["confirmations"] == 10
    periodic = replay(ep, strategy="agenticcache:loop=coherent,updater=periodic", delay="recorded").totals
    assert periodic["llm_calls"] == 1


def test_a_kept_answer_runs_at_the_next_decision(tmp_path: Path) -> None:
    # combo (apply=next): the cold cache misses on x and the agent waits for the answer, runs x,
    # then misses on y; the answer about y arrives and is kept... every decision's plan comes from
    # the cache or an answer, never from a plan interrupted midway
    plans = [_plan(t, 1, 12.0) for t in ("x", "y", "x", "y", "x", "y")]
    ep = write_episode(tmp_path / "k.mcap", {"a": plans}, sps=5.0)
    r = replay(ep, strategy="agenticcache:loop=combo", policy="agenticcache:min_obs=1", delay="recorded")
    assert r.totals["replacements"] == 0
    assert set(r.plans["ended"].to_list()) <= {"completed", "budget"}
    assert r.totals["success_rate"] == 1.0


def test_the_loop_model_comes_from_the_trace_then_the_benchmark(tmp_path: Path) -> None:
    ep = write_episode(tmp_path / "l.mcap", {"a": [_plan("x", 100, 10.0)]}, types=("x",))
    assert ep.info.loop == "textbook"
    assert replace(ep.info, benchmark="tdw-mat").loop == "coela"
    assert replace(ep.info, benchmark="tdw-mat", loop_model="combo").loop == "combo"
    named = replace(ep, info=replace(ep.info, loop_model="coela"))
    by_trace = replay(named, strategy="agenticcache", delay="recorded").totals
    by_name = replay(ep, strategy="agenticcache:loop=coela", delay="recorded").totals
    assert by_trace == by_name
    with pytest.raises(ValueError, match="loop_model"):
        replace(ep.info, loop_model="fast")


def test_bundled_traces_name_their_loop_model() -> None:
    root = Path(__file__).resolve().parents[1] / "traces"
    want = {"tdw-mat": "coela", "tdw-cook": "combo", "tdw-game": "combo", "behavior-1k": "coherent"}
    for bench, loop in want.items():
        path = sorted((root / bench / "gpt-5").glob("*.mcap"))[0]
        assert read_episode(path).info.loop_model == loop
        assert validate_file(str(path)) == []

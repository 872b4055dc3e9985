"""A failed episode continued past its budget (format 1.3): the recorded run within the budget is
unchanged by it, sync replays it exactly as before, and a strategy that spends fewer steps than
the recorded planner can finish the task within the budget."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from tracefactory import write_raw

from cachesim import replay
from cachesim.errors import TraceError
from cachesim.policies import Seed, WarmStart
from cachesim.synth import get_profile
from cachesim.synth.generator import simulate_episode, write_episode
from cachesim.trace import read_episode
from cachesim.trace.episode import Agent, Continuation, EpisodeInfo
from cachesim.trace.validate import validate_file
from cachesim.trace.writer import TraceWriter

# (plan type, start, end, sub-goals, productive): wait, work, wait (running at the budget, 12), work
PLANS = [("x", 0, 5, 0, False), ("y", 5, 10, 1, True), ("x", 10, 15, 0, False), ("y", 15, 20, 1, True)]


def _write(path: Path, continued: bool, budget: int = 12) -> Path:
    info = EpisodeInfo(benchmark="toy", episode_id=path.stem, planner_model="gpt-5", agents=(Agent("a", "agent"),),
                       step_budget=budget, seconds_per_step=1.0, plan_types=("x", "y"), metadata_fields=(),
                       success=False, subgoals_done=0, subgoals_total=2)
    with TraceWriter(path, info) as w:
        for ptype, start, end, sub, productive in PLANS:
            if not continued and start >= budget:
                break
            if not continued and end > budget:
                end, sub, productive, outcome = budget, 0, False, "canceled"
            else:
                outcome = "completed"
            w.decision("a", step=start, end_step=end, plan=ptype, plan_type=ptype, metadata={}, outcome=outcome,
                       subgoals_completed=sub, productive=productive)
            w.llm_call("a", step=start, latency_s=2.0, input_tokens=100, output_tokens=10, model="gpt-5", plan=ptype)
        w.finish(success=False, subgoals_done=1, end_step=budget,
                 continuation=Continuation(20, True, 2) if continued else None)
    return path


def test_the_run_within_the_budget_reads_as_a_trace_without_a_continuation(tmp_path: Path) -> None:
    cont, plain = read_episode(_write(tmp_path / "c.mcap", True)), read_episode(_write(tmp_path / "p.mcap", False))
    assert validate_file(tmp_path / "c.mcap") == [] and validate_file(tmp_path / "p.mcap") == []
    assert cont.decisions.equals(plain.decisions) and cont.llm_calls.equals(plain.llm_calls)
    assert cont.info.wall_clock_us == plain.info.wall_clock_us == (12 + 3 * 2) * 1_000_000
    assert cont.info.continuation == Continuation(20, True, 2) and plain.continued_decisions is None
    assert cont.continued_decisions["end_step"].to_list() == [5, 10, 15, 20]
    assert cont.continued_calls.height == 4


def test_sync_replays_the_budget_and_a_cache_that_skips_waits_finishes_the_task(tmp_path: Path) -> None:
    cont, plain = _write(tmp_path / "c.mcap", True), _write(tmp_path / "p.mcap", False)
    for path in (cont, plain):
        t = replay(str(path), strategy="sync", delay="recorded").totals
        assert (t["latency_s"], t["steps"], t["llm_calls"], t["success_rate"]) == (18.0, 12, 3, 0.0)
    # a warm cache that always predicts the work plan skips both waits: the task is done at step 10
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "y", 5, {}), Seed(None, ("y",), "y", 5, {})))
    kw = dict(strategy="agenticcache:loop=textbook,updates=false,replacement=false", prefill=warm, delay="recorded")
    r = replay(str(cont), **kw)
    t = r.totals
    assert (t["success_rate"], t["reference_success_rate"], t["steps"], t["skipped"], t["llm_calls"]) == (1.0, 0.0, 10, 2, 0)
    assert r.episodes["budget_exhausted"].to_list() == [False]
    # without the continuation the reference ends at the budget: the second work plan has no decision to serve
    t = replay(str(plain), **kw).totals
    assert t["success_rate"] == 0.0 and t["wrong_hits"] == 1


def test_a_continuation_belongs_to_a_failed_episode_that_ran_out_of_budget(tmp_path: Path) -> None:
    info = EpisodeInfo(benchmark="toy", episode_id="e", planner_model="gpt-5", agents=(Agent("a", "agent"),),
                       step_budget=12, seconds_per_step=1.0, plan_types=("x",), metadata_fields=(),
                       success=False, subgoals_done=0, subgoals_total=1)
    with pytest.raises(TraceError, match="a continuation belongs to an episode that failed"), \
            TraceWriter(tmp_path / "ok.mcap", info) as w:
        w.finish(success=True, subgoals_done=1, end_step=5, continuation=Continuation(20, True, 1))
    assert not (tmp_path / "ok.mcap").exists()
    bad = dataclasses.replace(info, format_version="1.2", continuation=Continuation(20, True, 1), end_step=12,
                              wall_clock_us=12_000_000)
    with pytest.raises(TraceError, match="field 'continuation' is format 1.3; the file says 1.2"), \
            TraceWriter(tmp_path / "old.mcap", bad) as w:
        w.decision("a", step=0, end_step=18, plan="x", plan_type="x", metadata={})
    record = dataclasses.replace(bad, format_version="1.3", totals={"decisions": 1}).to_json()
    msg = {"agent": "a", "index": 0, "step": 0, "plan": "x", "plan_type": "x", "metadata": {}, "end_step": 25,
           "outcome": "completed", "subgoals_completed": 0}
    past = write_raw(tmp_path / "past.mcap", record, [("/decisions/a", msg)])
    assert [p.message for p in validate_file(str(past))] == ["end_step 25 exceeds the continuation's end_step 20"]
    with pytest.raises(TraceError, match="end_step 25 exceeds the continuation's end_step 20"):
        read_episode(past)


@pytest.mark.parametrize("bench", ["tdw-game", "behavior-1k"])
def test_the_generator_continues_failed_episodes_without_changing_the_run_within_the_budget(
        bench: str, tmp_path: Path) -> None:
    profile = get_profile(bench)
    k = next(k for k in range(20) if not simulate_episode(profile, "gpt-5-nano", 0, k, continuation=0).info.success)
    plain = simulate_episode(profile, "gpt-5-nano", 0, k, continuation=0)
    cont = simulate_episode(profile, "gpt-5-nano", 0, k)
    assert dataclasses.replace(cont.info, continuation=None) == plain.info
    assert (cont.decisions, cont.calls, cont.events) == (plain.decisions, plain.calls, plain.events)
    c = cont.info.continuation
    assert c is not None and c.end_step > plain.info.step_budget and c.subgoals_done >= plain.info.subgoals_done
    assert len(cont.continued_decisions) > len(plain.decisions)
    assert simulate_episode(profile, "gpt-5-nano", 0, k, split="train").info.continuation is None
    a, b = write_episode(plain, tmp_path / "p.mcap"), write_episode(cont, tmp_path / "c.mcap")
    assert validate_file(b) == []
    ra, rb = (replay(str(p), strategy="sync", delay="recorded") for p in (a, b))
    assert ra.totals == rb.totals
    assert rb.episodes["latency_s"].to_list() == [cont.info.wall_clock_us / 1e6]


def test_synth_help_states_the_generators_continuation() -> None:
    import subprocess
    import sys

    from cachesim.synth.generator import CONTINUATION

    out = subprocess.run([sys.executable, "-m", "cachesim.cli", "synth", "--help"], capture_output=True, text=True,
                         check=True).stdout
    assert f"default {CONTINUATION:g}, the generator's CONTINUATION" in " ".join(out.split())

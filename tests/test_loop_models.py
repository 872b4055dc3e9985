"""The loop models of the ``agenticcache`` strategy (``docs/model.md``, Loop models): what a
miss does, how the updater is paced and when an answer runs, each pinned by a closed form on a
hand-made episode; and which loop a trace names."""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from pathlib import Path

import pytest
from test_engine import write_episode

from cachesim.errors import ConfigError
from cachesim.replay import replay
from cachesim.trace import Agent, EpisodeInfo, FieldSpec, TraceWriter, read_episode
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
        r = replay(ep, strategy=f"agenticcache:loop=combo,miss={miss},all_wait=first", delay="recorded")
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
    # at_decision (COMBO's act()): the query sent at the plan's decision, 10 s, answers at 20 s;
    # no new one goes out on its arrival, only at the next decision, and there is none
    at = replay(ep, strategy="agenticcache:loop=coherent,updater=at_decision", delay="recorded").totals
    assert (at["llm_calls"], at["confirmations"], at["latency_s"]) == (2, 1, pytest.approx(110.0))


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


def _oracle_episode(path: Path, budget: int = 10):
    """Agent a: a burst of two oracle-planned actions at steps 0-2; agent b: a wait (no call,
    unproductive) at steps 0-2, then one oracle-planned action. Each oracle call takes 2 s, each
    robot call 3 s (sps 1 s). A ``budget`` below the recorded 3 steps is set on the episode read
    (a trace file cannot hold plans past its budget)."""
    info = EpisodeInfo(benchmark="behavior-1k", episode_id=path.stem, planner_model="gpt-5",
                       agents=(Agent("a", "arm"), Agent("b", "dog")), step_budget=max(budget, 3), seconds_per_step=1.0,
                       plan_types=("grab", "put", "wait"), metadata_fields=(FieldSpec("held", "int", 1),),
                       success=True, subgoals_done=2, subgoals_total=2)
    with TraceWriter(path, info) as w:
        for k, (t, g) in enumerate((("grab", 0), ("put", 1))):
            w.decision("a", step=k, end_step=k + 1, plan=f"{t} x", plan_type=t, metadata={"held": 0},
                       subgoals_completed=g)
            w.llm_call("a", step=k, latency_s=2.0, input_tokens=1000, output_tokens=10, model="gpt-5", plan=f"{t} x",
                       decision=k, purpose="oracle")
            w.llm_call("a", step=k, latency_s=3.0, input_tokens=100, output_tokens=1, model="gpt-5", plan=f"{t} x",
                       decision=k)
        w.decision("b", step=0, end_step=2, plan="wait", plan_type="wait", metadata={"held": 0}, outcome="failed",
                   productive=False)
        w.decision("b", step=2, end_step=3, plan="put y", plan_type="put", metadata={"held": 0}, subgoals_completed=1)
        w.llm_call("b", step=2, latency_s=2.0, input_tokens=1000, output_tokens=10, model="gpt-5", plan="put y",
                   decision=1, purpose="oracle")
        w.llm_call("b", step=2, latency_s=3.0, input_tokens=100, output_tokens=1, model="gpt-5", plan="put y",
                   decision=1)
        w.finish(success=True, subgoals_done=2, end_step=3)
    ep = read_episode(path)
    return dataclasses.replace(ep, info=dataclasses.replace(ep.info, step_budget=budget))


def test_the_oracle_hands_out_chains_that_run_without_a_call(tmp_path: Path) -> None:
    # t=0 the oracle is asked about a (its burst comes first); both agents wait for its first
    # answer. t=2: a holds the chain [grab, put] and runs it (steps 0-2), asking its own LLM once
    # (3 s); b misses on its wait and waits (it holds no instruction, so it asks nothing); the
    # oracle is asked about b. t=4: b's chain [put] skips its wait and runs (step 2-3), b asks its
    # own LLM, and the oracle is asked again (about a, still on its last action then). End at 5 s,
    # 3 steps; calls: 3 oracle + 2 own.
    ep = _oracle_episode(tmp_path / "o.mcap")
    assert ep.info.loop == "coherent"
    r = replay(ep, strategy="agenticcache", delay="recorded")
    t = r.totals
    assert t["success_rate"] == 1.0 and t["steps"] == 3
    assert t["latency_s"] == pytest.approx(5.0)
    assert t["llm_calls"] == 5
    assert t["input_tokens"] == 3 * 1000 + 2 * 100 and t["output_tokens"] == 3 * 10 + 2
    assert t["right_hits"] == 3 and t["skipped"] == 1 and t["misses"] == 1
    without = replay(ep, strategy="agenticcache:oracle=none", delay="recorded").totals
    assert without["input_tokens"] % 1100 == 0  # every query asks about a row's calls, oracle's included


def test_the_oracle_budget_counts_its_answers(tmp_path: Path) -> None:
    ep = _oracle_episode(tmp_path / "b.mcap", budget=1)
    t = replay(ep, strategy="agenticcache", delay="recorded").totals
    assert t["success_rate"] == 0.0 and t["latency_s"] == pytest.approx(4.0)
    assert replay(ep, strategy="agenticcache", delay="recorded").episodes["budget_exhausted"].to_list() == [True]


@pytest.mark.parametrize("strategy", ["agenticcache", "speculative"])
@pytest.mark.parametrize("bench", ["tdw-mat", "tdw-cook", "tdw-game", "behavior-1k"])
def test_every_loop_knob_value_replays_every_benchmark(bench: str, strategy: str) -> None:
    # each knob set alone on top of the trace's loop model (the first version failed here with
    # coherent + miss=block: a miss's answer arrived after the oracle had woken its agent); the
    # default loop is the trace's
    import importlib
    mod = importlib.import_module(f"cachesim.strategies.{strategy}")
    root = Path(__file__).resolve().parents[1] / "traces" / bench / "gpt-5"
    ep = read_episode(sorted(root.glob("*.mcap"))[0])
    warm = root / "train" if strategy == "agenticcache" else None
    for knob, choices in zip(mod.LOOP_KNOBS, mod._CHOICES, strict=True):
        for v in choices:
            t = replay(ep, strategy=f"{strategy}:{knob}={v}", prefill=warm, delay="lognormal").totals
            assert 0.0 <= t["success_rate"] <= 1.0 and t["decisions"] > 0, (knob, v)
    by_name = replay(ep, strategy=f"{strategy}:loop={ep.info.loop}", prefill=warm, delay="lognormal").totals
    assert replay(ep, strategy=strategy, prefill=warm, delay="lognormal").totals == by_name


def test_parallel_staleness_follows_the_loop_model(tmp_path: Path) -> None:
    # held cycles 0, 1, 0 (x, y, z): the textbook rule re-plans at the 6 of 8 decisions where it
    # changed, COMBO's membership test passes the prefetched reference plan every time
    from test_engine import cycle
    ep = write_episode(tmp_path / "p.mcap", {"a": cycle(9)}, benchmark="tdw-cook")
    assert ep.info.loop == "combo"
    member = replay(ep, strategy="parallel", delay="recorded").totals
    state = replay(ep, strategy="parallel:staleness=state", delay="recorded").totals
    assert member["prefetch_stale"] == 0 and member["llm_calls"] == 9
    assert state["prefetch_stale"] == 6 and state["llm_calls"] == 9 + 6
    # COHERENT: a's second action follows its first in the same burst (fresh); b's action comes
    # after a wait without an oracle call (stale)
    t = replay(_oracle_episode(tmp_path / "o.mcap"), strategy="parallel", delay="recorded").totals
    assert t["prefetch_stale"] == 1


def test_combos_all_wait_step_waits_for_every_call_and_costs_a_step(tmp_path: Path) -> None:
    # both agents miss at step 0 (cold caches) and wait, a for 5 s, b for 8 s. first: a acts at
    # 5 s (steps 0-2, done at 7 s), b at 8 s from step 2 (done at 10 s, step 4). every: a waits on
    # for b; at 8 s both are released one step later (the all-wait step): steps 1-3, 11 s.
    plans = {"a": [("x", 2, {"held": 0}, 1, 5.0, 100, 10)], "b": [("y", 2, {"held": 0}, 1, 8.0, 100, 10)]}
    ep = write_episode(tmp_path / "w.mcap", plans, benchmark="tdw-cook")
    first = replay(ep, strategy="agenticcache:all_wait=first", delay="recorded").totals
    every = replay(ep, strategy="agenticcache", delay="recorded").totals
    assert (first["latency_s"], first["steps"]) == (pytest.approx(10.0), 4)
    assert (every["latency_s"], every["steps"]) == (pytest.approx(11.0), 3)
    assert every["llm_calls"] == first["llm_calls"] == 2 and every["success_rate"] == 1.0


def test_coelas_put_first_runs_an_executable_type_before_any_lookup(tmp_path: Path) -> None:
    # first=y: at decision 0 (reference x) y is executable and runs first, a wrong plan (5 steps);
    # y is then excluded for that decision, the cold cache misses and blocks on x; at decision 1
    # (reference y) y runs first again, right, without a call
    plans = [_plan("x", 5, 1.0), _plan("y", 5, 1.0)]
    ep = write_episode(tmp_path / "p.mcap", {"a": plans}, available={"a": [["x", "y"], ["y"]]})
    base = "agenticcache:loop=textbook,updates=false,replacement=false"
    t = replay(ep, strategy=f"{base},first=y", delay="recorded").totals
    assert (t["wrong_hits"], t["right_hits"], t["misses"], t["llm_calls"], t["steps"]) == (1, 1, 1, 1, 15)
    assert t["success_rate"] == 1.0
    none = replay(ep, strategy=base, delay="recorded").totals
    assert (none["misses"], none["llm_calls"], none["steps"]) == (2, 2, 10)
    # the coela loop's default names TDW-MAT's "put into container", which this trace lacks
    assert replay(ep, strategy=f"{base.replace('textbook', 'coela')}", delay="recorded").totals == \
        replay(ep, strategy=f"{base.replace('textbook', 'coela')},first=", delay="recorded").totals
    with pytest.raises(ConfigError, match="first='put' is not a plan type of episode 'p'"):
        replay(ep, strategy=f"{base},first=put", delay="recorded")
    root = Path(__file__).resolve().parents[1] / "traces" / "tdw-mat" / "gpt-5-nano"
    on, off = (replay(root, strategy=s, prefill=root / "train", delay="lognormal").totals
               for s in ("agenticcache", "agenticcache:first="))
    assert on["right_hits"] != off["right_hits"]


def test_fast_types_and_rate_one_candidates_are_taken_before_the_best_scored(tmp_path: Path) -> None:
    # warm start: start -> x (5), x -> y (9), x -> z (1); the reference runs x then z. The lookup
    # after x ranks y first (a wrong hit); z runs instead when it is a fast type, or when its
    # warm-start selection rate is 1.0 under fast=rate1. A fast type the cache does not list for
    # the context is never run (w), unlike first.
    from cachesim.policies import Seed, WarmStart

    plans = [_plan("x", 5, 1.0), _plan("z", 5, 1.0)]
    ep = write_episode(tmp_path / "f.mcap", {"a": plans}, available={"a": [["x"], ["y", "z", "w"]]},
                       types=("x", "y", "z", "w"))
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "x", 5, {}), Seed(None, ("x",), "y", 9, {}),
                                     Seed(None, ("x",), "z", 1, {})),
                     selection={(None, "y"): (10, 9), (None, "z"): (4, 4)})
    base = "agenticcache:loop=textbook,updates=false,replacement=false,ranking=count"

    def hits(extra: str) -> tuple[int, int]:
        t = replay(ep, strategy=base + extra, delay="recorded", prefill=warm).totals
        return t["right_hits"], t["wrong_hits"]

    assert hits("") == (2, 1)               # y runs wrong, then z (y is not tried twice)
    assert hits(",fast_types=z") == (2, 0)
    assert hits(",fast_types=w|z") == (2, 0)
    assert hits(",fast_types=w") == (2, 1)
    assert hits(",fast=rate1") == (2, 0)
    assert hits(",fast=rate1,importance=frozen") == (2, 0)
    with pytest.raises(ConfigError, match="fast_types names 'v', not plan types of episode 'f'"):
        replay(ep, strategy=base + ",fast_types=v", delay="recorded", prefill=warm)


def test_raise_types_add_two_to_their_transitions(tmp_path: Path) -> None:
    # warm start None -> x (5), x -> z (1); the reference runs x, y, x, y. After x the cache runs z,
    # wrong; the blocking miss that follows learns x -> y. Counted 1 it ties with x -> z at the
    # second x (a draw decides); counted 2 (raise_types=y: CoELA's +2 for grasp and transport, the
    # coela loop's default on TDW-MAT's type names) it wins, and z never runs wrong again
    from cachesim.policies import Seed, WarmStart

    plans = [_plan("x", 5, 1.0), _plan("y", 5, 1.0), _plan("x", 5, 1.0), _plan("y", 5, 1.0)]
    ep = write_episode(tmp_path / "r.mcap", {"a": plans})
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "x", 5, {}), Seed(None, ("x",), "z", 1, {})))
    base = "agenticcache:loop=textbook,replacement=false,ranking=count,query_period=1000"

    def wrong(extra: str, seed: int) -> int:
        return replay(ep, strategy=base + extra, delay="recorded", prefill=warm, seed=seed).totals["wrong_hits"]

    assert all(wrong(",raise_types=y", s) == 1 for s in range(6))
    assert any(wrong("", s) == 2 for s in range(6))
    with pytest.raises(ConfigError, match="raise_types names 'v', not plan types of episode 'r'"):
        replay(ep, strategy=base + ",raise_types=v", delay="recorded", prefill=warm)


def test_context_skip_and_context_failed_keep_a_plan_out_of_the_lookup_key(tmp_path: Path) -> None:
    # warm start None -> x, x -> w (1), x -> y (9), w -> z (9), y -> z (9), x -> z (1). A wait
    # (w) or a failed plan that enters the context keys the next lookup on itself; COMBO keys
    # on the last non-failed non-wait action (context_skip=wait, context_failed=skip), COHERENT
    # on the last non-wait one
    from cachesim.policies import Seed, WarmStart

    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "x", 5, {}), Seed(None, ("x",), "w", 1, {}),
                                     Seed(None, ("x",), "y", 9, {}), Seed(None, ("w",), "z", 9, {}),
                                     Seed(None, ("y",), "z", 9, {}), Seed(None, ("x",), "z", 1, {})))
    base = "agenticcache:loop=textbook,updates=false,replacement=false,ranking=count"

    def hits(ep, extra: str) -> tuple[int, int]:
        t = replay(ep, strategy=base + extra, delay="recorded", prefill=warm).totals
        return t["right_hits"], t["wrong_hits"]

    # x, w, y: after w the key w predicts z (wrong, then a miss); skipping w keys on x: y
    waits = write_episode(tmp_path / "w.mcap", {"a": [_plan("x", 2, 1.0), _plan("w", 1, 1.0), _plan("y", 2, 1.0)]},
                          available={"a": [["x"], ["w"], ["y", "z"]]}, types=("x", "y", "z", "w"))
    assert hits(waits, "") == (2, 1)
    assert hits(waits, ",context_skip=w") == (3, 0)
    assert hits(waits, ",context_failed=skip") == (2, 1)
    # x, y (failed), z: the key y predicts z; skipping the failed y keys on x: y (wrong), then z
    fails = write_episode(tmp_path / "f.mcap", {"a": [_plan("x", 2, 1.0), ("y", 2, {"held": 0}, 0, 1.0, 100, 10, False, "failed"),
                                                      _plan("z", 2, 1.0)]},
                          available={"a": [["x"], ["y"], ["y", "z"]]}, types=("x", "y", "z", "w"))
    assert hits(fails, "") == (3, 0)
    assert hits(fails, ",context_failed=skip") == (3, 1)
    assert hits(fails, ",context_skip=w") == (3, 0)
    with pytest.raises(ConfigError, match="context_skip names 'v', not plan types of episode 'f'"):
        replay(fails, strategy=base + ",context_skip=v", delay="recorded", prefill=warm)


def test_wait_types_turn_a_lookup_into_a_miss(tmp_path: Path) -> None:
    # the warm start predicts x at the first decision: a right hit; with wait_types=x (COHERENT's
    # rule for its "_instruction" types, the coherent loop's default) the decision is a miss that
    # blocks on its query (textbook), then runs the answer x
    from cachesim.policies import Seed, WarmStart

    ep = write_episode(tmp_path / "i.mcap", {"a": [_plan("x_instruction", 5, 2.0)]},
                       types=("x_instruction", "y"))
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "x_instruction", 5, {}),))
    base = "agenticcache:loop=textbook,updates=false,replacement=false"
    t = replay(ep, strategy=base, delay="recorded", prefill=warm).totals
    assert (t["right_hits"], t["misses"], t["latency_s"]) == (1, 0, pytest.approx(5.0))
    w = replay(ep, strategy=base + ",wait_types=x_instruction", delay="recorded", prefill=warm).totals
    assert (w["right_hits"], w["misses"], w["llm_calls"], w["latency_s"]) == (0, 1, 1, pytest.approx(7.0))
    assert replay(ep, strategy=base.replace("textbook", "coherent") + ",oracle=none,miss=block", delay="recorded",
                  prefill=warm).totals["misses"] == 1
    assert replay(ep, strategy=base.replace("textbook", "coherent") + ",oracle=none,miss=block,wait_types=",
                  delay="recorded", prefill=warm).totals["misses"] == 0


def test_a_correction_lowers_the_wrong_entry_only_where_the_loop_does(tmp_path: Path) -> None:
    # the seeded x -> z (count 1) runs wrong at step 10; the answer y corrects it at step 13.
    # lower=drop (textbook): x -> z falls to 0 and is dropped, the cache ends with None -> x and
    # x -> y; lower=floor1 (coela: C - 1, never below 1) and never (combo, coherent only ever
    # add counts): x -> z stays
    from cachesim.policies import Seed, WarmStart
    from cachesim.strategies.agenticcache import LOOP_DEFAULTS, LOOP_KNOBS

    ep = write_episode(tmp_path / "l.mcap", {"a": [("x", 10, {"held": 0}, 0, 1.0, 10, 1),
                                                   ("y", 10, {"held": 0}, 1, 1.0, 10, 1)]})
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "x", 5, {}), Seed(None, ("x",), "z", 1, {})))
    got = {v: replay(ep, strategy=f"agenticcache:query_period=12,lower={v}", prefill=warm).totals
           for v in ("drop", "never", "floor1")}
    assert got["drop"]["corrections"] == got["never"]["corrections"] == got["floor1"]["corrections"] == 1
    assert got["drop"]["cache_entries_per_episode"] == 2 and got["never"]["cache_entries_per_episode"] == 3
    assert got["floor1"]["cache_entries_per_episode"] == 3
    assert replay(ep, strategy="agenticcache:query_period=12", prefill=warm).totals == got["drop"]
    k = LOOP_KNOBS.index("lower")
    assert {m: row[k] for m, row in LOOP_DEFAULTS.items()} == {
        "textbook": "drop", "coela": "floor1", "combo": "never", "coherent": "never"}


def test_combos_all_wait_sleep_holds_agents_whose_cache_chose_wait(tmp_path: Path) -> None:
    # both agents' caches choose wait at step 0 (the warm start knows only start -> wait) while
    # their queries, sent at that decision, are in flight: every action is a wait, so COMBO
    # sleeps until both have answered (12 s), the waits take the all-wait step (12-17 s), and the
    # answers (x) run in the next (17-22 s); with idle_types= the waits spend steps of 5 s each
    from cachesim.policies import Seed, WarmStart

    plans = {"a": [_plan("x", 1, 12.0)], "b": [_plan("x", 1, 12.0)]}
    ep = write_episode(tmp_path / "w.mcap", plans, sps=5.0, types=("x", "wait"),
                       available={"a": [["x", "wait"]], "b": [["x", "wait"]]})
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "wait", 5, {}),))
    r = replay(ep, strategy="agenticcache:loop=combo", delay="recorded", prefill=warm)
    t = r.totals
    assert (t["wrong_hits"], t["llm_calls"], t["steps"], t["success_rate"]) == (2, 2, 2, 1.0)
    assert t["latency_s"] == pytest.approx(22.0) and t["wait_s"] == pytest.approx(24.0)
    assert r.plans.sort("agent", "start").select("plan_type", "start", "end").rows() == [
        ("wait", 0, 1), ("x", 1, 2), ("wait", 0, 1), ("x", 1, 2)]
    off = replay(ep, strategy="agenticcache:loop=combo,idle_types=", delay="recorded", prefill=warm).totals
    assert off["steps"] > t["steps"]


def test_an_all_wait_sleep_ends_when_its_last_query_answers_though_that_agent_left_it(tmp_path: Path) -> None:
    # paper corpus, TDW-COOK gpt-5, episode 7 (cachesim synth, seed 0) with the periodic updater:
    # both agents sleep in idle plans at step 37 while agent 0's query is in flight; agent 0's
    # idle plan ends within the sleep, it goes on and finishes, and its answer, the sleep's last,
    # arrives later. That answer must end the sleep of agent 1 (it stayed held, and the replay
    # stopped: "every agent waits and no answer is in flight").
    from cachesim.synth import get_profile
    from cachesim.synth.generator import generate_episode

    profile = get_profile("tdw-cook")
    ep = generate_episode(profile, "gpt-5", 0, 7, tmp_path)
    train = [generate_episode(profile, "gpt-5", 0, k, tmp_path / "train", "train") for k in range(2)]
    r = replay(ep, strategy="agenticcache:updater=periodic,period_factor=0.7,retry_wrong=true", delay="recorded",
               seed=3, prefill=train)
    assert r.totals["episodes"] == 1 and r.totals["steps"] > 37

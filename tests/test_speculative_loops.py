"""The loop models of the ``speculative`` strategy (``docs/model.md``, Strategies and Loop models):
what a verification that disagrees with its draft does under CoELA's, COMBO's and COHERENT's
rules, each pinned by a closed form on a hand-made episode; the textbook rule is the one the
older tests of ``test_engine.py`` pin (their episodes name no loop model)."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_engine import write_episode

from cachesim.episode_data import model_ratio
from cachesim.errors import ConfigError
from cachesim.replay import replay

DRAFT = model_ratio("gpt-5-nano", "gpt-5", "latency", "tdw")


def _draft_s(lat: float) -> float:
    return round(lat * DRAFT * 1e6) / 1e6


def _joint_episode(tmp_path: Path):
    """COMBO (benchmark tdw-cook): agent a decides one x (a call of 4 s), agent b four y without a
    call; sps 1 s. Under ``oracle=sync`` b's decisions run without draft or verification."""
    plans = {"a": [("x", 1, {"held": 0}, 1, 4.0, 100, 10)],
             "b": [("y", 1, {"held": 0}, 1, None, 0, 0) for _ in range(4)]}
    return write_episode(tmp_path / "j.mcap", plans, benchmark="tdw-cook",
                         available={"a": [["x", "y"]], "b": [["y"]] * 4})


def test_combos_joint_verification_rolls_every_agent_back_outside_the_budget(tmp_path: Path) -> None:
    # a's draft (y, 2.66 s) is wrong and runs step 0-1 while b serves rows 0 and 1; a drafts again
    # at step 1. At 4 s a's first verification disagrees: both agents' plans since step 0 are
    # undone (b loses row 0's sub-goal and its steps), a's second draft and its verification are
    # dropped, and the environment pauses for 1 reverse step + 1 target step (2 s, no step).
    # From 6 s both run their targets of step 0 in no step, and b its rows 1-3 (steps 1-4).
    ep = _joint_episode(tmp_path)
    assert ep.info.loop == "combo"
    r = replay(ep, strategy="speculative:draft_accuracy=0,oracle=sync", delay="recorded")
    t = r.totals
    assert (t["mismatches"], t["rollbacks"]) == (1, 1)
    assert t["steps"] == 4
    assert t["latency_s"] == pytest.approx(9.0)
    assert t["wasted_steps"] == 2  # a's wrong draft, b's undone row 0
    assert t["success_rate"] == 1.0 and r.summary["subgoals"].to_list() == [1, 4]
    # the textbook rule leaves b alone: a's kept verification runs when its second draft arrives
    text = replay(ep, strategy="speculative:loop=textbook,draft_accuracy=0,oracle=sync", delay="recorded").totals
    assert (text["rollbacks"], text["wasted_steps"]) == (0, 1)


def test_an_irreversible_plan_in_the_range_forces_target_plans_without_undo(tmp_path: Path) -> None:
    # as above, but b's y cannot be reversed: nothing is undone; a's second draft (6.32 s) is
    # discarded and a waits for the target (4 s, to 10.32 s), then runs x (steps 1-2); b's next
    # decision (row 2, at step 2) waits for the target too (the episode's median call, 4 s).
    ep = _joint_episode(tmp_path)
    r = replay(ep, strategy="speculative:draft_accuracy=0,oracle=sync,irreversible=y", delay="recorded")
    t = r.totals
    assert (t["mismatches"], t["rollbacks"], t["wasted_steps"]) == (1, 0, 1)
    assert t["steps"] == 4 and t["success_rate"] == 1.0
    assert t["latency_s"] == pytest.approx(2 * _draft_s(4.0) + 1.0 + 4.0 + 1.0 + 4.0 + 2.0)
    assert t["misses"] == 2  # the two waits for the target
    with pytest.raises(ConfigError, match="irreversible type 'cut' is not a plan type of episode 'j'"):
        replay(ep, strategy="speculative:irreversible=cut", delay="recorded")


def test_coherent_reverses_one_action_per_undone_plan_and_asks_the_oracle_first(tmp_path: Path) -> None:
    # the same episode under COHERENT's rule: the pause is one step per undone plan (a's wrong
    # draft, b's rows 0 and 1: 3) + the target action; only a runs its target in no step, b
    # serves its rows 0-3 again from step 1 (to step 5)
    ep = _joint_episode(tmp_path)
    t = replay(ep, strategy="speculative:loop=coherent,draft_accuracy=0", delay="recorded").totals
    assert (t["mismatches"], t["rollbacks"]) == (1, 1)
    assert t["steps"] == 5
    assert t["latency_s"] == pytest.approx(4.0 + 4.0 + 4.0)
    assert t["success_rate"] == 1.0


def _skip_episode(tmp_path: Path, later: list[str]):
    """TDW-MAT (coela): one agent; row 0 an unproductive x (5 steps), row 1 a productive y (20
    steps), calls of 10 s; ``later``: the plan types executable at row 1."""
    plans = {"a": [("x", 5, {"held": 0}, 0, 10.0, 100, 10, False), ("y", 20, {"held": 0}, 1, 10.0, 100, 10)]}
    return write_episode(tmp_path / "c.mcap", plans, benchmark="tdw-mat", available={"a": [["x", "y"], later]})


def test_coelas_rollback_only_when_the_target_plan_is_available(tmp_path: Path) -> None:
    # the wrong draft of row 0 is y, which serves row 1 (row 0 skipped); at 10 s the verification
    # of row 0 (x) disagrees. Not executable at row 1: just marked verified, y runs to its end.
    # Executable there: the running plan becomes x (a rollback), its 4 steps wasted.
    spec = "speculative:draft_accuracy=0"
    ep = _skip_episode(tmp_path, ["y"])
    assert ep.info.loop == "coela"
    t = replay(ep, strategy=spec, delay="recorded").totals
    assert (t["mismatches"], t["rollbacks"], t["wasted_steps"], t["steps"]) == (1, 0, 0, 20)
    assert t["latency_s"] == pytest.approx(_draft_s(10.0) + 20.0)
    avail = _skip_episode(tmp_path, ["x", "y"])
    r = replay(avail, strategy=spec, delay="recorded")
    assert r.totals["rollbacks"] >= 1
    first = r.plans.filter(row=1).row(0, named=True)
    assert (first["plan_type"], first["ended"], first["end"]) == ("y", "interrupted", 4)
    # the textbook rule never rolls back a decision the agent has left
    assert replay(avail, strategy=f"{spec},loop=textbook", delay="recorded").totals["rollbacks"] == 0


def test_coela_verifies_only_while_moving(tmp_path: Path) -> None:
    # one agent, row 0 x (30 steps), row 1 y (30 steps); the wrong draft of row 0 is y (a still
    # type here). arrival: rolled back when its verification arrives (10 s: 4 steps wasted);
    # moving: the verification waits until y has run out (30 steps wasted), then x runs.
    plans = {"a": [("x", 30, {"held": 0}, 1, 10.0, 100, 10), ("y", 30, {"held": 0}, 1, 10.0, 100, 10)]}
    ep = write_episode(tmp_path / "m.mcap", plans, benchmark="tdw-mat", available={"a": [["x", "y"], ["y"]]})
    spec = "speculative:draft_accuracy=0,depth=1,still=y"
    got = {v: replay(ep, strategy=f"{spec},verify={v}", delay="recorded") for v in ("arrival", "moving")}
    row0 = {v: r.plans.filter(row=0).row(0, named=True) for v, r in got.items()}
    assert (row0["arrival"]["plan_type"], row0["arrival"]["ended"], row0["arrival"]["end"]) == ("y", "interrupted", 4)
    assert (row0["moving"]["plan_type"], row0["moving"]["ended"], row0["moving"]["end"]) == ("y", "completed", 30)
    for r in got.values():
        assert r.totals["success_rate"] == 1.0 and r.totals["rollbacks"] >= 1


def test_a_disagreeing_verification_is_never_dropped_under_any_loop(tmp_path: Path) -> None:
    # issue 11, bug (1), under every loop model: one agent, every draft wrong; the verification of
    # the first draft arrives while the agent waits on a later one; the agent must still finish
    plans = [("x", 2, {"held": 0}, 1, 22.0, 100, 10), ("y", 2, {"held": 0}, 1, 22.0, 100, 10)]
    ep = write_episode(tmp_path / "s.mcap", {"a": plans})
    for loop in ("textbook", "coela", "combo", "coherent"):
        t = replay(ep, strategy=f"speculative:loop={loop},draft_accuracy=0,depth=3", delay="recorded").totals
        assert t["success_rate"] == 1.0, loop
        assert t["decisions"] < 20 and t["mismatches"] >= 1, loop

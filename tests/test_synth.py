"""The synthetic-trace generator: scheduling, clocks, seeds, files, the CLI and the bundle."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cachesim.cli import main
from cachesim.errors import CachesimError, ConfigError
from cachesim.synth import PROFILES, benchmark_names, get_profile
from cachesim.synth.base import BenchmarkProfile, EnvEventSpec, PlanChoice
from cachesim.synth.bundle import BundleConfig, build_bundle
from cachesim.synth.generator import (
    GENERATOR_NAME,
    SimEpisode,
    dedup,
    episode_id,
    generate,
    generate_episode,
    plan_bigrams,
    simulate_episode,
    successor_distance,
)
from cachesim.trace import read_episode
from cachesim.trace.episode import FieldSpec

# -- a toy task model with fixed durations, for closed-form scheduling checks -----------------


class Toy:
    """Agent ``a`` runs plans of ``dur['a']`` steps, ``b`` of ``dur['b']``; optional hooks raise
    events or finish the task after ``done_after`` completed plans."""

    def __init__(self, dur: dict[str, int], done_after: int | None = None,
                 event_at: tuple[str, int, EnvEventSpec] | None = None, zero: bool = False) -> None:
        self.dur = dur
        self.done_after = done_after
        self.event_at = event_at
        self.zero = zero
        self.completed = 0
        self.ended: list[tuple[str, int, str, int]] = []

    def next_plan(self, agent: str, step: int) -> PlanChoice | None:
        return PlanChoice(f"work <{agent}> at {step}", "work", 0 if self.zero else self.dur[agent], {"k": step})

    def plan_ended(self, agent: str, choice: PlanChoice, end_step: int) -> list[EnvEventSpec]:
        self.ended.append((agent, end_step, choice.outcome, choice.duration))
        if choice.outcome == "completed":
            self.completed += 1
        if self.event_at and self.event_at[:2] == (agent, end_step):
            return [self.event_at[2]]
        return []

    @property
    def done(self) -> bool:
        return self.done_after is not None and self.completed >= self.done_after

    @property
    def subgoals_done(self) -> int:
        return self.completed


def toy_profile(model: Toy, budget: int = 10) -> BenchmarkProfile:
    return BenchmarkProfile(
        name="toy", agents=(("a", "r"), ("b", "r")), step_budget=budget, seconds_per_step=0.5,
        plan_types=("work",), metadata_fields=(FieldSpec("k"),), subgoals_total=3, latency_family="tdw",
        new_episode=lambda rng, waste_rate: model,
    )


def starts(sim: SimEpisode, agent: str) -> list[int]:
    return [d.step for d in sim.decisions if d.agent == agent]


def test_the_agent_whose_plan_ends_first_decides_next_ties_by_agent_order() -> None:
    sim = simulate_episode(toy_profile(Toy({"a": 3, "b": 2})), "gpt-5", 0, 0)
    assert starts(sim, "a") == [0, 3, 6, 9]
    assert starts(sim, "b") == [0, 2, 4, 6, 8]
    order = [(c.agent, c.step) for c in sorted(sim.calls, key=lambda c: c.time_s)]
    assert order == [("a", 0), ("b", 0), ("b", 2), ("a", 3), ("b", 4), ("a", 6), ("b", 6), ("b", 8), ("a", 9)]
    last_a = [d for d in sim.decisions if d.agent == "a"][-1]
    assert (last_a.end_step, last_a.outcome) == (10, "canceled")
    last_b = [d for d in sim.decisions if d.agent == "b"][-1]
    assert (last_b.end_step, last_b.outcome) == (10, "completed")


def test_wall_clock_is_env_time_plus_cumulative_llm_wait() -> None:
    sim = simulate_episode(toy_profile(Toy({"a": 3, "b": 2})), "gpt-5", 0, 0)
    wait = 0
    for c in sorted(sim.calls, key=lambda c: c.time_s):
        assert round(c.time_s * 1e6) == c.step * 500_000 + wait
        assert c.latency_s * 1e6 == pytest.approx(c.latency_us, abs=1e-6)
        wait += c.latency_us
        d = next(x for x in sim.decisions if x.agent == c.agent and x.index == c.decision)
        assert d.time_s == pytest.approx(c.time_s + c.latency_s)
        assert (d.step, d.plan) == (c.step, c.plan)
    assert sim.wall_clock_us == sim.end_step * 500_000 + wait


def test_an_event_cancels_the_running_plan_it_names() -> None:
    spec = EnvEventSpec(step=4, kind="taken", agent="b", plan_type="work", detail="x")
    toy = Toy({"a": 4, "b": 10}, event_at=("a", 4, spec))
    sim = simulate_episode(toy_profile(toy, budget=20), "gpt-5", 0, 0)
    first_b = [d for d in sim.decisions if d.agent == "b"][0]
    assert (first_b.step, first_b.end_step, first_b.outcome) == (0, 4, "canceled")
    assert ("b", 4, "canceled", 4) in toy.ended
    assert starts(sim, "b")[:2] == [0, 4]
    assert [(e.step, e.kind, e.agent) for e in sim.events] == [(4, "taken", "b")]


def test_the_episode_stops_when_the_task_is_done() -> None:
    sim = simulate_episode(toy_profile(Toy({"a": 3, "b": 5}, done_after=3), budget=100), "gpt-5", 0, 0)
    assert sim.end_step == 6 and sim.info.success
    assert max(d.end_step for d in sim.decisions) == 6
    assert [d.outcome for d in sim.decisions if d.end_step == 6 and d.agent == "b"] == ["canceled"]


def test_a_model_that_never_lets_time_pass_is_refused() -> None:
    with pytest.raises(CachesimError, match="without time passing"):
        simulate_episode(toy_profile(Toy({"a": 0, "b": 0}, zero=True)), "gpt-5", 0, 0)


def test_an_event_dated_before_its_cause_is_refused() -> None:
    spec = EnvEventSpec(step=1, kind="late", agent="b")
    with pytest.raises(CachesimError, match="before the plan end"):
        simulate_episode(toy_profile(Toy({"a": 3, "b": 2}, event_at=("a", 3, spec))), "gpt-5", 0, 0)


# -- seeds, ids, files --------------------------------------------------------------------------


def test_episode_ids_are_stable() -> None:
    assert episode_id("tdw-mat", "gpt-5", 0, 3) == "tdw-mat-gpt-5-s0-e003"
    assert episode_id("tdw-mat", "gpt-5", 7, 12, "train") == "tdw-mat-gpt-5-s7-t012"
    with pytest.raises(ConfigError, match="split"):
        episode_id("tdw-mat", "gpt-5", 0, 0, "test")


@pytest.mark.parametrize("bench", benchmark_names())
def test_same_seed_same_bytes(bench: str, tmp_path: Path) -> None:
    p1 = generate_episode(get_profile(bench), "gpt-5-mini", 5, 2, tmp_path / "one")
    p2 = generate_episode(get_profile(bench), "gpt-5-mini", 5, 2, tmp_path / "two")
    assert p1.name == p2.name == f"{bench}-gpt-5-mini-s5-e002.mcap"
    assert p1.read_bytes() == p2.read_bytes()


def test_episode_k_does_not_depend_on_how_many_are_asked(tmp_path: Path) -> None:
    few = generate("tdw-mat", "gpt-5", 2, 0, tmp_path / "few")
    many = generate("tdw-mat", "gpt-5", 5, 0, tmp_path / "many")
    assert [p.name for p in few] == [p.name for p in many[:2]]
    for a, b in zip(few, many, strict=False):
        assert a.read_bytes() == b.read_bytes()


def test_seeds_give_different_episodes() -> None:
    p = get_profile("tdw-mat")
    assert simulate_episode(p, "gpt-5", 0, 0).decisions != simulate_episode(p, "gpt-5", 1, 0).decisions


def test_training_episodes_are_disjoint_from_evaluation_ones(tmp_path: Path) -> None:
    paths = generate("tdw-mat", "gpt-5", 4, 0, tmp_path, train_episodes=4)
    eval_paths = [p for p in paths if p.parent == tmp_path]
    train_paths = [p for p in paths if p.parent == tmp_path / "train"]
    assert len(eval_paths) == len(train_paths) == 4
    def plans(path: Path) -> tuple[str, ...]:
        return tuple(read_episode(path).decisions["plan"].to_list())
    assert not {plans(p) for p in eval_paths} & {plans(p) for p in train_paths}
    assert {read_episode(p).info.provenance["split"] for p in train_paths} == {"train"}


@pytest.mark.parametrize("bench", benchmark_names())
def test_files_read_back_with_every_decision_and_call(bench: str, tmp_path: Path) -> None:
    profile = get_profile(bench)
    sim = simulate_episode(profile, "gpt-5", 1, 0)
    path = generate_episode(profile, "gpt-5", 1, 0, tmp_path)
    ep = read_episode(path)
    info = ep.info
    assert (info.benchmark, info.planner_model, info.episode_id) == (bench, "gpt-5", f"{bench}-gpt-5-s1-e000")
    assert info.provenance["generator"] == GENERATOR_NAME and info.provenance["seed"] == 1
    assert info.provenance["profile"] == bench and info.provenance["model"] == "gpt-5"
    assert ep.n_decisions == len(sim.decisions) and ep.llm_calls.height == len(sim.calls)
    assert set(ep.decisions["plan_type"].unique()) <= set(profile.plan_types)
    assert ep.decisions["step"].max() < info.step_budget <= profile.step_budget
    assert ep.decisions["end_step"].max() <= info.end_step == sim.end_step <= info.step_budget
    assert (ep.decisions["end_step"] >= ep.decisions["step"]).all()
    joined = ep.llm_calls.join(ep.decisions, left_on=["agent", "decision"], right_on=["agent", "index"])
    assert joined.height == ep.llm_calls.height  # every call produced a decision
    assert (joined["plan"] == joined["plan_right"]).all() and (joined["step"] == joined["step_right"]).all()
    assert ep.decisions["productive"].to_list() == [d.productive for d in sim.decisions]
    assert ep.llm_calls["purpose"].to_list() == [c.purpose for c in sorted(
        sim.calls, key=lambda c: ([a.id for a in info.agents].index(c.agent), c.step, c.time_s))]
    assert info.subgoals_done == sim.info.subgoals_done <= info.subgoals_total
    assert info.totals["llm_calls"] == len(sim.calls)
    assert info.wall_clock_us == sim.wall_clock_us == (
        info.end_step * round(info.seconds_per_step * 1e6) + sum(round(x * 1e6) for x in ep.llm_calls["latency_s"]))


def test_message_log_times_are_the_wall_clock(tmp_path: Path) -> None:
    profile = get_profile("tdw-mat")
    sim = simulate_episode(profile, "gpt-5", 0, 1)
    path = generate_episode(profile, "gpt-5", 0, 1, tmp_path)
    with path.open("rb") as f:
        times = {(ch.topic, msg.sequence): msg.log_time for _, ch, msg in make_reader(f).iter_messages()}
    for agent in ("alice", "bob"):
        calls = [c for c in sim.calls if c.agent == agent]
        for seq, c in enumerate(calls):
            assert times[(f"/llm_calls/{agent}", seq)] == int(round(c.time_s * 1e9))
        decisions = [d for d in sim.decisions if d.agent == agent]
        for seq, d in enumerate(decisions):
            assert times[(f"/decisions/{agent}", seq)] == int(round(d.time_s * 1e9))
    for topic in {t for t, _ in times}:
        seq = [times[k] for k in sorted(k for k in times if k[0] == topic)]
        assert seq == sorted(seq), f"{topic} log times go back"


@pytest.mark.parametrize("bench", benchmark_names())
def test_smaller_models_waste_more_decisions(bench: str) -> None:
    profile = get_profile(bench)
    def wasted_share(model: str) -> float:
        eps = [simulate_episode(profile, model, 0, k) for k in range(30)]
        return float(np.mean([np.mean([not d.productive for d in e.decisions]) for e in eps]))
    assert wasted_share("gpt-5-nano") > wasted_share("gpt-5")


def test_an_unknown_model_or_split_is_refused() -> None:
    with pytest.raises(ConfigError, match="unknown model 'gpt-9'"):
        simulate_episode(get_profile("tdw-mat"), "gpt-9", 0, 0)
    with pytest.raises(ConfigError, match=r"seed: expected an integer in \[0, 2\*\*32\); got -1"):
        simulate_episode(get_profile("tdw-mat"), "gpt-5", -1, 0)


# -- calibration measures -------------------------------------------------------------------------


def test_bigrams_drop_consecutive_duplicates() -> None:
    assert dedup("aabbbca") == list("abca")
    assert plan_bigrams([list("aabbbca"), list("ab")]) == {"a": {"b": 2}, "b": {"c": 1}, "c": {"a": 1}}


def test_successor_distance_closed_form() -> None:
    ref = {"x": {"y": 3, "z": 1}, "y": {"x": 4}}
    assert successor_distance(ref, ref) == (0.0, 0.0, {"x": 0.0, "y": 0.0})
    gen = {"x": {"y": 1, "z": 1}}
    weighted, worst, per = successor_distance(gen, ref)
    assert per == {"x": pytest.approx(0.25), "y": 1.0}
    assert weighted == pytest.approx(0.25 * 4 / 8 + 1.0 * 4 / 8) and worst == 1.0


# -- registry, CLI, bundle --------------------------------------------------------------------------


def test_the_registry_names_the_benchmarks() -> None:
    assert "tdw-mat" in PROFILES
    for name in benchmark_names():
        assert get_profile(name).name == name
    with pytest.raises(ConfigError, match=r"unknown benchmark profile 'tdw-matt'; did you mean 'tdw-mat'"):
        get_profile("tdw-matt")


def test_cli_writes_the_episodes_it_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc = main(["synth", "--benchmark", "tdw-mat", "--model", "gpt-5-nano", "--episodes", "2", "--seed", "4",
               "--out", str(out), "--train-episodes", "1"])
    assert rc == 0
    printed = capsys.readouterr().out.splitlines()
    files = sorted(str(p) for p in out.rglob("*.mcap"))
    assert sorted(printed[:-1]) == files and len(files) == 3
    assert (out / "train" / "tdw-mat-gpt-5-nano-s4-t000.mcap").exists()
    assert "2 evaluation and 1 training episodes of tdw-mat" in printed[-1]


def test_cli_rejects_an_unknown_benchmark(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["synth", "--benchmark", "tdw-mats", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "unknown benchmark profile 'tdw-mats'" in err and "tdw-mat" in err
    assert not (tmp_path / "x").exists()


def test_bundle_layout_is_reproducible_and_drops_stale_files(tmp_path: Path) -> None:
    cfg = dataclasses.replace(BundleConfig(), eval_episodes=1, models=("gpt-5", "gpt-5-nano"))
    first = build_bundle(tmp_path, cfg, benchmarks=["tdw-mat"])
    assert len(first) == 2 * (1 + 4)
    assert len(list((tmp_path / "tdw-mat" / "gpt-5" / "train").glob("*.mcap"))) == 4
    stale = tmp_path / "tdw-mat" / "gpt-5" / "tdw-mat-gpt-5-s0-e009.mcap"
    stale.write_bytes(b"old")
    before = {p: p.read_bytes() for p in first}
    second = build_bundle(tmp_path, cfg, benchmarks=["tdw-mat"])
    assert second == first and {p: p.read_bytes() for p in second} == before
    assert not stale.exists()


def test_synth_needs_a_benchmark_or_a_preset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--out", str(tmp_path)]) != 0
    assert "--benchmark is required without --preset" in capsys.readouterr().err
    assert main(["synth", "--preset", "bundle", "--benchmark", "tdw-game", "--seed", "2", "--out", str(tmp_path)]) == 0
    assert sorted(p.parent.name for p in (tmp_path / "tdw-game").glob("*/*.mcap")) == ["gpt-5"] * 5 + ["gpt-5-mini"] * 5 + ["gpt-5-nano"] * 5
    assert read_episode(next((tmp_path / "tdw-game" / "gpt-5").glob("*.mcap"))).info.provenance["seed"] == 2

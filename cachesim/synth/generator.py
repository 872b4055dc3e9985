"""Generate synthetic episodes by driving a benchmark profile's task model.

The recorded runs the paper measured are *synchronous* planners: an agent whose plan ends calls
the LLM at that step and the environment pauses until the answer arrives. A generated episode
therefore has two clocks. The *environment clock* is the step (frame) count: plans start and end
at steps, and the step budget is counted in them. The *wall clock* (each message's MCAP
``log_time``) is ``step * seconds_per_step`` plus the LLM waits so far, because in the recorded
loop no environment time passes while any agent waits for its plan. The calls of an episode are
served one at a time in the order they are issued, ties in agent order (TDW-MAT: agent 0's
``act()`` then agent 1's; COOK/GAME: each joint step calls every agent in series; BEHAVIOR-1K:
the oracle's call, then the chosen robot's). The clock is kept in integer microseconds, so an
episode's wall clock is exactly ``end_step * round(seconds_per_step * 1e6)`` plus every call's
``round(latency_s * 1e6)``: the ``wall_clock_us`` of the episode record (format 1.1), which the
writer recomputes from the calls and :attr:`SimEpisode.wall_clock_us` equals.

Scheduling is event-driven: the agent whose plan ends first decides next (ties broken by agent
order); the episode stops at its step budget (the profile's, or the episode model's own
``step_budget``) or when the task is done. A decision costs the LLM calls its
:class:`~cachesim.synth.base.PlanChoice` names (one planning call by default, two for a TDW-MAT
message, an oracle call and the robot's on BEHAVIOR-1K, none for a robot that was not
addressed), with latency drawn from the planner preset (:mod:`cachesim.llm_models`) for the
profile's latency family and token counts for its prompt family.

Randomness: each episode has its own generators, derived with :class:`numpy.random.SeedSequence`
from ``(seed, split, episode index, benchmark)``, so episode *k* is the same whatever the number
of episodes asked for, training episodes (split ``train``) never share a stream with evaluation
ones, and the task and the LLM draws use separate child streams (the same seed gives every planner
model the same scenes).

This module also holds the calibration measures: plan-type 2-gram counts of generated episodes
(consecutive duplicate types dropped, as the paper's artifact does) and the distance between two
sets of successor distributions.
"""

from __future__ import annotations

import heapq
import math
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cachesim.argcheck import PATH, expect
from cachesim.errors import CachesimError, ConfigError
from cachesim.llm_models import ModelPreset, get_model
from cachesim.seeds import check_seed
from cachesim.synth.base import BenchmarkProfile, EpisodeModel, PlanChoice
from cachesim.trace.episode import OUTCOMES, US_PER_S, Agent, Continuation, EpisodeInfo
from cachesim.trace.writer import TraceWriter

GENERATOR_NAME = "cachesim.synth"
GENERATOR_VERSION = "2.1"
"""Bump when the same seed would produce different episodes (any change to a profile's task
model or to this module's draws)."""

SPLITS: dict[str, int] = {"eval": 0, "train": 1}
"""Episode splits and the seed-stream key of each; ``train`` episodes are for cache prefill."""

CONTINUATION = 4.0
"""How far an evaluation episode that runs out of budget is continued (format 1.3), in budgets:
its planner runs on to ``CONTINUATION x step_budget`` steps, or until the task is done. A
strategy that spends fewer steps than the recorded planner (skipping its unproductive
decisions) then continues on what the planner would have done next, instead of running out of
reference; the run within the budget is unchanged by it."""

_MAX_SAME_STEP = 64
"""Decisions one agent may make at one step before a profile is declared stuck."""


@dataclass(frozen=True)
class SimDecision:
    """One decision as written to ``/decisions/<agent>``; ``time_s`` is its wall-clock time
    (when the plan starts, after its LLM call answered)."""

    agent: str
    index: int
    step: int
    end_step: int
    plan: str
    plan_type: str
    metadata: dict[str, int | bool]
    outcome: str
    subgoals_completed: int
    available: tuple[str, ...] | None
    time_s: float
    productive: bool | None = None
    """Whether the plan advanced the task; None leaves it out of the file (readers then derive
    it from the outcome and sub-goals)."""


@dataclass(frozen=True)
class SimCall:
    """One LLM call; ``time_s`` is when it was issued, ``decision`` the index it produced. The
    generator draws latencies in whole microseconds, so ``latency_us`` is exact."""

    agent: str
    step: int
    latency_s: float
    input_tokens: int
    output_tokens: int
    plan: str
    plan_type: str
    decision: int
    time_s: float
    purpose: str = "plan"

    @property
    def latency_us(self) -> int:
        return round(self.latency_s * US_PER_S)


@dataclass(frozen=True)
class SimEvent:
    """One environment event, at ``step`` and wall-clock ``time_s``."""

    step: int
    kind: str
    agent: str | None
    plan_type: str | None
    detail: str | None
    time_s: float


@dataclass(frozen=True)
class SimEpisode:
    """One generated episode, in memory: its record and its three message streams."""

    info: EpisodeInfo
    decisions: tuple[SimDecision, ...]
    calls: tuple[SimCall, ...]
    events: tuple[SimEvent, ...]
    end_step: int
    wall_clock_us: int = 0
    """The generator's own clock at the end: ``end_step`` steps plus every call's latency, in
    integer microseconds (the episode record's ``wall_clock_us``)."""
    continued_decisions: tuple[SimDecision, ...] | None = None
    """With a continuation (``info.continuation``): every decision of the continued run;
    ``decisions``, ``calls`` and ``events`` are the run within the budget."""
    continued_calls: tuple[SimCall, ...] | None = None
    continued_events: tuple[SimEvent, ...] | None = None

    def plan_types(self, agent: str) -> list[str]:
        """The plan types ``agent`` executed, in order."""
        return [d.plan_type for d in self.decisions if d.agent == agent]


def episode_id(benchmark: str, model: str, seed: int, index: int, split: str = "eval") -> str:
    """Stable id of a generated episode, e.g. ``tdw-mat-gpt-5-s0-e003`` (``t003`` for train)."""
    _check_split(split)
    return f"{benchmark}-{model}-s{seed}-{'e' if split == 'eval' else 't'}{index:03d}"


def episode_seed(benchmark: str, seed: int, index: int, split: str = "eval") -> np.random.SeedSequence:
    """The seed sequence of one episode; its two children drive the task and the LLM draws."""
    _check_split(split)
    check_seed(seed)
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ConfigError(f"episode index must be an integer >= 0; got index={index!r}")
    return np.random.SeedSequence([seed, SPLITS[split], index, zlib.crc32(benchmark.encode())])


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ConfigError(f"split must be one of {sorted(SPLITS)}; got {split!r}")


class _Clock:
    """Step time plus the cumulative LLM wait of a synchronous planner, in integer microseconds."""

    def __init__(self, seconds_per_step: float) -> None:
        self.sps_us = round(seconds_per_step * US_PER_S)
        self.wait_us = 0

    def us(self, step: int) -> int:
        return step * self.sps_us + self.wait_us

    def at(self, step: int) -> float:
        return self.us(step) / US_PER_S


@dataclass
class _Running:
    choice: PlanChoice
    start: int
    end: int
    index: int
    version: int
    time_s: float


class _Run:
    """The event loop of one episode. One heap key ``(step, priority, seq)`` orders everything:
    at the same step, events (priority 0) come before plan ends (priority 1 + agent index)."""

    def __init__(self, profile: BenchmarkProfile, preset: ModelPreset, episode: EpisodeModel,
                 llm_rng: np.random.Generator) -> None:
        self.profile = profile
        self.episode = episode
        self.budget = int(getattr(episode, "step_budget", profile.step_budget))
        self.rng = llm_rng
        self.agents = [a for a, _ in profile.agents]
        self.agent_order = {a: i for i, a in enumerate(self.agents)}
        self.clock = _Clock(profile.seconds_per_step)
        self.running: dict[str, _Running] = {}
        self.next_index = dict.fromkeys(self.agents, 0)
        self.same_step: dict[str, tuple[int, int]] = {}
        self.heap: list[tuple[int, int, int, Any]] = []
        self.seq = 0
        self.decisions: list[SimDecision] = []
        self.calls: list[SimCall] = []
        self.events: list[SimEvent] = []
        self.end_step = self.budget
        self.latency = preset.latency[profile.latency_family]
        self.tokens = preset.tokens_for(profile.prompt_family or profile.latency_family)

    def push(self, step: int, priority: int, item: Any) -> None:
        heapq.heappush(self.heap, (step, priority, self.seq, item))
        self.seq += 1

    def play(self, horizon: int = 0) -> None:
        """Run the episode to its budget; a failed one, on to step ``horizon`` (the continuation),
        after the run within the budget is recorded as it would be without one."""
        budget = self.budget
        for agent in self.agents:
            self.decide(agent, 0)
        deferred: list[str] = []
        self.done_at = self.loop(budget, deferred)
        self.wall_clock_us = self.clock.us(self.end_step)
        self.subgoals_in_budget = int(self.episode.subgoals_done)
        self.within: tuple[list[SimDecision], list[SimCall], list[SimEvent]] | None = None
        if self.done_at is None and horizon > budget:
            keep = len(self.decisions)
            for agent, run in self.running.items():
                self.record(agent, run, min(run.end, self.end_step), "canceled", 0, productive=False)
            self.within = (self.decisions[:], self.calls[:], self.events[:])
            del self.decisions[keep:]
            extend = getattr(self.episode, "continue_to", None)
            if extend is not None:
                extend(horizon)
            for agent in deferred:
                self.decide(agent, budget)
            done = self.loop(horizon, None)
            self.continued_to = done if done is not None else horizon
        stop = self.end_step if self.within is None else self.continued_to
        for agent in list(self.running):
            run = self.running.pop(agent)
            self.record(agent, run, min(run.end, stop), "canceled", 0, productive=False)

    def loop(self, limit: int, deferred: list[str] | None) -> int | None:
        """Process events and plan ends up to step ``limit`` (no decision at it: an agent whose
        plan ends there goes to ``deferred``); returns the step the task was done at, or None."""
        while self.heap:
            step = self.heap[0][0]
            if step > limit:
                return None
            _, _, _, item = heapq.heappop(self.heap)
            if not isinstance(item, tuple):
                self.apply_event(item, step)
                continue
            agent, version = item
            run = self.running.get(agent)
            if run is None or run.version != version:
                continue
            self.end(agent, step)
            if self.episode.done:
                if deferred is not None:
                    self.end_step = step
                return step
            if step < limit:
                self.decide(agent, step)
            elif deferred is not None:
                deferred.append(agent)
        return None

    def decide(self, agent: str, step: int) -> None:
        last_step, count = self.same_step.get(agent, (-1, 0))
        count = count + 1 if last_step == step else 1
        if count > _MAX_SAME_STEP:
            raise CachesimError(
                f"profile {self.profile.name!r}: agent {agent!r} made {count} decisions at step {step} "
                "without time passing; a task model must give plans a duration or stop"
            )
        self.same_step[agent] = (step, count)
        choice = self.episode.next_plan(agent, step)
        if choice is None:
            return
        self.check_choice(agent, step, choice)
        index = self.next_index[agent]
        self.next_index[agent] = index + 1
        for purpose in choice.calls:
            latency_us = max(1, round(float(self.rng.lognormal(self.latency.mu, self.latency.sigma)) * US_PER_S))
            tok = self.tokens[purpose]
            n_in = max(1, int(round(self.rng.lognormal(tok.input.mu, tok.input.sigma))))
            n_out = max(1, int(round(self.rng.lognormal(tok.output.mu, tok.output.sigma))))
            self.calls.append(SimCall(agent, step, latency_us / US_PER_S, n_in, n_out, choice.plan, choice.plan_type,
                                      index, self.clock.at(step), purpose))
            self.clock.wait_us += latency_us
        run = _Running(choice, step, step + choice.duration, index, self.seq, self.clock.at(step))
        self.running[agent] = run
        self.push(run.end, 1 + self.agent_order[agent], (agent, run.version))

    def check_choice(self, agent: str, step: int, choice: PlanChoice) -> None:
        where = f"profile {self.profile.name!r}, agent {agent!r}, step {step}"
        if choice.plan_type not in self.profile.plan_types:
            raise CachesimError(f"{where}: plan type {choice.plan_type!r} is not in the profile's plan_types")
        if choice.duration < 0:
            raise CachesimError(f"{where}: duration must be >= 0; got {choice.duration!r}")
        if choice.outcome not in OUTCOMES:
            raise CachesimError(f"{where}: outcome must be one of {OUTCOMES}; got {choice.outcome!r}")
        missing = {f.name for f in self.profile.metadata_fields} - set(choice.metadata)
        if missing:
            raise CachesimError(f"{where}: metadata lacks fields {sorted(missing)}")

    def end(self, agent: str, step: int) -> None:
        run = self.running.pop(agent)
        self.record(agent, run, step, run.choice.outcome, run.choice.subgoals_completed)
        for spec in self.episode.plan_ended(agent, run.choice, step):
            if spec.step < step:
                raise CachesimError(
                    f"profile {self.profile.name!r}: event {spec.kind!r} dated step {spec.step}, "
                    f"before the plan end ({step}) that raised it"
                )
            if spec.step == step:
                self.apply_event(spec, step)
            else:
                self.push(spec.step, 0, spec)

    def apply_event(self, spec: Any, step: int) -> None:
        """Record an event; one aimed at an agent cancels its running plan (of ``plan_type``,
        if given) when that plan is still running at ``step`` (or ends at it)."""
        self.events.append(SimEvent(step, spec.kind, spec.agent, spec.plan_type, spec.detail, self.clock.at(step)))
        target = self.running.get(spec.agent) if spec.agent is not None else None
        if target is None or not (target.start <= step <= target.end):
            return  # a plan that ends at the event's step has not ended yet: events come first
        if spec.plan_type is not None and spec.plan_type != target.choice.plan_type:
            return
        cut = replace(target.choice, outcome="canceled", duration=step - target.start, subgoals_completed=0,
                      productive=False)
        self.running[spec.agent] = replace(target, choice=cut, end=step, version=self.seq)
        self.push(step, 1 + self.agent_order[spec.agent], (spec.agent, self.seq))

    def record(self, agent: str, run: _Running, end_step: int, outcome: str, subgoals: int,
               productive: bool | None = None) -> None:
        c = run.choice
        subgoals = subgoals if outcome == "completed" else 0
        if productive is None:
            productive = c.made_progress and outcome != "failed"
        self.decisions.append(SimDecision(
            agent, run.index, run.start, end_step, c.plan, c.plan_type, dict(c.metadata), outcome,
            subgoals, c.available, run.time_s, bool(productive or subgoals > 0),
        ))


def check_continuation(continuation: float) -> None:
    """A continuation factor is 0 (none) or at least one budget, and finite."""
    if not (continuation == 0 or continuation >= 1) or not math.isfinite(continuation):
        raise ConfigError(f"continuation must be 0 or >= 1 (budgets); got {continuation!r}")


def simulate_episode(profile: BenchmarkProfile, model: ModelPreset | str, seed: int, episode_index: int,
                     split: str = "eval", continuation: float = CONTINUATION) -> SimEpisode:
    """Generate one episode in memory (no file); deterministic in its arguments. An evaluation
    episode that runs out of budget is continued to ``continuation`` budgets (:data:`CONTINUATION`;
    0: not at all); a training episode never is (a warm start learns from recorded runs)."""
    check_continuation(continuation)
    preset = get_model(model) if isinstance(model, str) else model
    if profile.latency_family not in preset.latency:
        raise ConfigError(f"model {preset.name!r} has no latency for family {profile.latency_family!r}")
    task_ss, llm_ss = episode_seed(profile.name, seed, episode_index, split).spawn(2)
    waste = profile.waste_rate(preset.name, preset.waste_rate)
    episode = profile.new_episode(np.random.default_rng(task_ss), waste)
    run = _Run(profile, preset, episode, np.random.default_rng(llm_ss))
    run.play(int(continuation * run.budget) if split == "eval" else 0)
    info = EpisodeInfo(
        benchmark=profile.name,
        episode_id=episode_id(profile.name, preset.name, seed, episode_index, split),
        planner_model=preset.name,
        agents=tuple(Agent(a, r) for a, r in profile.agents),
        step_budget=run.budget,
        seconds_per_step=profile.seconds_per_step,
        plan_types=profile.plan_types,
        metadata_fields=profile.metadata_fields,
        success=run.done_at is not None,
        subgoals_done=run.subgoals_in_budget,
        subgoals_total=profile.subgoals_total,
        success_rule=profile.success_rule,
        loop_model=profile.prompt_family or None,
        provenance={
            "generator": GENERATOR_NAME, "generator_version": GENERATOR_VERSION, "seed": int(seed),
            "episode_index": int(episode_index), "split": split, "profile": profile.name,
            "model": preset.name, "waste_rate": waste,
            "calibration": profile.calibration,
        },
        end_step=run.end_step,
        wall_clock_us=run.wall_clock_us,
        continuation=None if run.within is None else Continuation(
            run.continued_to, bool(episode.done), int(episode.subgoals_done)),
    )

    def ordered(decisions: list[SimDecision]) -> tuple[SimDecision, ...]:
        return tuple(sorted(decisions, key=lambda d: (run.agent_order[d.agent], d.index)))

    if run.within is None:
        return SimEpisode(info, ordered(run.decisions), tuple(run.calls), tuple(run.events), run.end_step,
                          run.wall_clock_us)
    within_d, within_c, within_e = run.within
    return SimEpisode(info, ordered(within_d), tuple(within_c), tuple(within_e), run.end_step, run.wall_clock_us,
                      continued_decisions=ordered(run.decisions), continued_calls=tuple(run.calls),
                      continued_events=tuple(run.events))


def write_episode(sim: SimEpisode, path: str | Path) -> Path:
    """Write a generated episode to one MCAP file, messages in wall-clock order."""
    records: list[tuple[float, int, int, int, str, Any]] = []
    order = {a.id: i for i, a in enumerate(sim.info.agents)}
    continued = sim.info.continuation is not None
    for d in sim.continued_decisions if continued else sim.decisions:
        records.append((d.time_s, 1, order[d.agent], d.index, "decision", d))
    for c in sim.continued_calls if continued else sim.calls:
        records.append((c.time_s, 0, order[c.agent], c.decision, "call", c))
    for i, e in enumerate(sim.continued_events if continued else sim.events):
        records.append((e.time_s, 2, 0, i, "event", e))
    records.sort(key=lambda r: r[:4])
    with TraceWriter(path, sim.info) as w:
        for *_, kind, r in records:
            if kind == "decision":
                w.decision(r.agent, step=r.step, end_step=r.end_step, plan=r.plan, plan_type=r.plan_type,
                           metadata=r.metadata, outcome=r.outcome, subgoals_completed=r.subgoals_completed,
                           available=list(r.available) if r.available is not None else None, time_s=r.time_s,
                           productive=r.productive)
            elif kind == "call":
                w.llm_call(r.agent, step=r.step, latency_s=r.latency_s, input_tokens=r.input_tokens,
                           output_tokens=r.output_tokens, model=sim.info.planner_model, plan=r.plan,
                           plan_type=r.plan_type, decision=r.decision, time_s=r.time_s,
                           purpose=None if r.purpose == "plan" else r.purpose)
            else:
                w.event(step=r.step, kind=r.kind, agent=r.agent, plan_type=r.plan_type, detail=r.detail,
                        time_s=r.time_s)
        w.finish(success=sim.info.success, subgoals_done=sim.info.subgoals_done,
                 subgoals_total=sim.info.subgoals_total, end_step=sim.end_step, continuation=sim.info.continuation)
    return Path(path)


def generate_episode(profile: BenchmarkProfile, model: ModelPreset | str, seed: int, episode_index: int,
                     out_dir: str | Path, split: str = "eval", continuation: float = CONTINUATION) -> Path:
    """Generate one episode and write it to ``out_dir/<episode id>.mcap``; returns the path."""
    sim = simulate_episode(profile, model, seed, episode_index, split, continuation)
    return write_episode(sim, Path(out_dir) / f"{sim.info.episode_id}.mcap")


def check_request(profile_name: str, model: str, episodes: int, train_episodes: int = 0,
                  continuation: float = CONTINUATION) -> tuple[Any, Any]:
    """The profile and model preset of a :func:`generate` request, after checking it (so that a
    command can refuse a bad request before it writes anything); raises ConfigError."""
    expect("profile_name", profile_name, str, "a benchmark name (str)")
    expect("model", model, str, "a model name (str)")
    expect("episodes", episodes, int, "an integer")
    expect("train_episodes", train_episodes, int, "an integer")
    check_continuation(continuation)
    from cachesim.synth import get_profile

    if episodes < 0 or train_episodes < 0:
        raise ConfigError(f"episode counts must be >= 0; got episodes={episodes!r}, train_episodes={train_episodes!r}")
    return get_profile(profile_name), get_model(model)


def generate(profile_name: str, model: str, episodes: int, seed: int, out_dir: str | Path,
             train_episodes: int = 0, continuation: float = CONTINUATION) -> list[Path]:
    """Generate ``episodes`` evaluation episodes into ``out_dir`` and ``train_episodes`` training
    episodes (for cache prefill, from a disjoint seed stream) into ``out_dir/train``; evaluation
    episodes that run out of budget are continued to ``continuation`` budgets."""
    profile, preset = check_request(profile_name, model, episodes, train_episodes, continuation)
    out = Path(expect("out_dir", out_dir, PATH, "a folder path (str or os.PathLike)"))
    paths = [generate_episode(profile, preset, seed, k, out, "eval", continuation) for k in range(episodes)]
    paths += [generate_episode(profile, preset, seed, k, out / "train", "train") for k in range(train_episodes)]
    return paths


# -- calibration measures ----------------------------------------------------------------------

Bigrams = dict[str, dict[str, int]]
"""Counts of plan-type transitions: ``{from type: {next type: count}}``."""


def dedup(types: Iterable[str]) -> list[str]:
    """Drop consecutive duplicate plan types (the artifact's 'No Consecutive Duplicates')."""
    out: list[str] = []
    for t in types:
        if not out or out[-1] != t:
            out.append(t)
    return out


def plan_bigrams(sequences: Iterable[Sequence[str]]) -> Bigrams:
    """2-gram counts over per-agent plan-type sequences, consecutive duplicates dropped first."""
    counts: Bigrams = {}
    for seq in sequences:
        s = dedup(seq)
        for a, b in zip(s, s[1:], strict=False):
            row = counts.setdefault(a, {})
            row[b] = row.get(b, 0) + 1
    return counts


def episode_bigrams(episodes: Iterable[SimEpisode]) -> Bigrams:
    """2-gram counts of generated episodes, one sequence per agent per episode."""
    return plan_bigrams(ep.plan_types(a.id) for ep in episodes for a in ep.info.agents)


def successor_distance(generated: Mapping[str, Mapping[str, int]], reference: Mapping[str, Mapping[str, int]]
                       ) -> tuple[float, float, dict[str, float]]:
    """How far generated successor distributions are from reference ones.

    For each from-type of the reference, the total variation distance between its successor
    distribution and the generated one (1.0 when the generated episodes never leave that type).
    Returns ``(weighted, worst, per_type)``: the mean weighted by the reference's transition
    counts, the maximum, and the per-type distances.
    """
    per: dict[str, float] = {}
    total = sum(sum(r.values()) for r in reference.values())
    if total == 0:
        raise ConfigError("reference bigrams are empty")
    weighted = 0.0
    for frm, ref_row in reference.items():
        n_ref = sum(ref_row.values())
        gen_row = generated.get(frm, {})
        n_gen = sum(gen_row.values())
        if n_ref == 0:
            continue
        if n_gen == 0:
            tv = 1.0
        else:
            keys = set(ref_row) | set(gen_row)
            tv = 0.5 * sum(abs(ref_row.get(k, 0) / n_ref - gen_row.get(k, 0) / n_gen) for k in keys)
        per[frm] = tv
        weighted += tv * n_ref / total
    return weighted, max(per.values()), per


def fit_successor_weights(make_profile: Callable[[dict[str, dict[str, float]]], BenchmarkProfile], reference: Mapping[str, Mapping[str, int]],
                          weights: Mapping[str, Mapping[str, float]], *, rounds: int, episodes: int,
                          seed: int, model: str = "gpt-5", step: float = 0.8
                          ) -> tuple[dict[str, dict[str, float]], float]:
    """Tune a profile's successor preference table to a reference 2-gram table.

    ``make_profile(weights)`` builds the profile from a table ``{last type: {next type: w}}``.
    Each round generates ``episodes`` episodes and multiplies every non-self weight by
    ``(reference share / generated share) ** step`` (iterative proportional fitting; self
    weights are left as given, since dropping consecutive duplicates hides them). Returns the
    table with the smallest weighted distance seen and that distance.
    """
    current = {a: dict(row) for a, row in weights.items()}
    best, best_d = current, math.inf
    for _ in range(rounds + 1):
        profile = make_profile(current)
        gen = episode_bigrams(simulate_episode(profile, model, seed, k) for k in range(episodes))
        d, _, _ = successor_distance(gen, reference)
        if d < best_d:
            best, best_d = {a: dict(r) for a, r in current.items()}, d
        for frm, ref_row in reference.items():
            n_ref = sum(ref_row.values())
            gen_row = gen.get(frm, {})
            n_gen = sum(gen_row.values())
            if n_ref == 0 or n_gen == 0 or frm not in current:
                continue
            for nxt, w in current[frm].items():
                if nxt == frm:
                    continue
                p_ref = ref_row.get(nxt, 0) / n_ref
                p_gen = gen_row.get(nxt, 0) / n_gen
                if p_gen > 0:
                    current[frm][nxt] = w * (max(p_ref, 1e-4) / p_gen) ** step
                elif p_ref > 0:
                    current[frm][nxt] = w * 2.0
    return best, best_d

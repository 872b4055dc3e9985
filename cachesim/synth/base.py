"""The contract between the synthetic-trace generator and a benchmark profile.

A profile is a small *task model*: per episode it keeps a task state (objects found, items held,
sub-goals done, ...) that evolves as plans execute, and at each decision it proposes the plan an
LLM planner would choose in that state. Transitions therefore depend on the state, as in the
real tasks, rather than on a bare Markov chain. The generator (:mod:`cachesim.synth.generator`)
owns the clock, the LLM-call records and the file; a profile owns only the task.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cachesim.registry import Registry
from cachesim.trace.episode import FieldSpec


@dataclass(frozen=True)
class PlanChoice:
    """One decision as the task model makes it.

    ``duration`` is in environment steps (>= 0; the plan ends at ``step + duration``);
    ``outcome`` and ``subgoals_completed`` say how it ends; ``metadata`` is the task state at
    the decision (every field of the profile's ``metadata_fields``); ``available`` the plan
    types executable then, or None. ``productive`` says whether the plan advances the task
    (None: it does when it completes or finishes a sub-goal; a wait, a rejected action or a
    repeat that achieves nothing says False). ``calls`` are the purposes of the LLM calls the
    decision costs in the recorded synchronous loop, served in this order (``plan``: the
    agent's planning call; ``message``: the second call that writes a message's text;
    ``oracle``: a central planner's call that picked this agent); empty for a decision that
    no LLM made (a robot the oracle did not address waits).
    """

    plan: str
    plan_type: str
    duration: int
    metadata: dict[str, int | bool]
    outcome: str = "completed"
    subgoals_completed: int = 0
    available: tuple[str, ...] | None = None
    productive: bool | None = None
    calls: tuple[str, ...] = ("plan",)

    @property
    def made_progress(self) -> bool:
        """``productive``, or its default (completed, or a sub-goal finished)."""
        if self.productive is not None:
            return self.productive
        return self.outcome == "completed" or self.subgoals_completed > 0


@dataclass(frozen=True)
class EnvEventSpec:
    """An environment event the task model raises (e.g. another agent took the target)."""

    step: int
    kind: str
    agent: str | None = None
    plan_type: str | None = None
    detail: str | None = None


class EpisodeModel(Protocol):
    """The mutable task state of one synthetic episode."""

    def next_plan(self, agent: str, step: int) -> PlanChoice | None:
        """The plan ``agent`` chooses at ``step`` (the previous plan of this agent has ended and
        been applied). None means the agent has nothing left to do this episode."""
        ...

    def plan_ended(self, agent: str, choice: PlanChoice, end_step: int) -> list[EnvEventSpec]:
        """Apply the effects of ``choice`` ending at ``end_step``; return any events it causes
        for other agents.

        When an event cancels a running plan (an :class:`EnvEventSpec` naming that agent, at a
        step before the plan's end), the generator calls this with a copy of the choice whose
        ``outcome`` is ``"canceled"`` and whose ``duration`` is cut to the event's step; the
        model must then apply no effect of the plan (or only its partial ones). Events must not
        be dated before ``end_step``."""
        ...

    @property
    def done(self) -> bool:
        """Whether the task is complete (every sub-goal finished)."""
        ...

    @property
    def subgoals_done(self) -> int:
        ...

    # Optional: ``step_budget`` (int), the episode's own budget when it is not the profile's
    # (BEHAVIOR-1K: twice the episode's ground-truth steps); ``continue_to(step)``, called when a
    # failed episode is continued past its budget (format 1.3), for a model that stops its
    # planner at the budget itself: let it plan on to ``step``.


@dataclass(frozen=True)
class BenchmarkProfile:
    """Static description of a benchmark plus a factory for its episodes.

    ``new_episode(rng, waste_rate)`` builds a fresh :class:`EpisodeModel`; ``waste_rate`` is the
    planner model's probability of a wasted decision (a plan that fails or is canceled without
    progress): ``planner_waste[model]`` when the profile has it (the task model's own measure of
    each planner on this task), else the preset's :attr:`~cachesim.llm_models.ModelPreset.waste_rate`.
    All randomness comes from ``rng``. ``prompt_family`` names the agent framework whose
    prompts the LLM calls carry (the token presets of :mod:`cachesim.llm_models` are per
    prompt family). ``published_bigrams`` names the artifact file(s) the profile is calibrated
    against (relative to ``shared/artifact``), and ``calibration`` states the distance reached.
    """

    name: str
    agents: tuple[tuple[str, str], ...]
    step_budget: int
    seconds_per_step: float
    plan_types: tuple[str, ...]
    metadata_fields: tuple[FieldSpec, ...]
    subgoals_total: int
    latency_family: str
    new_episode: EpisodeFactory
    success_rule: str = "all"
    published_bigrams: tuple[str, ...] = field(default_factory=tuple)
    calibration: str = ""
    prompt_family: str = ""
    planner_waste: Mapping[str, float] = field(default_factory=dict)

    def waste_rate(self, model: str, default: float) -> float:
        """The wasted-decision probability of planner ``model`` on this task."""
        return float(self.planner_waste.get(model, default))


class EpisodeFactory(Protocol):
    def __call__(self, rng: np.random.Generator, waste_rate: float) -> EpisodeModel: ...


ProfileFactory = Callable[[], BenchmarkProfile]

PROFILES: Registry[ProfileFactory] = Registry("benchmark profile")
"""Benchmark name -> factory of its profile. A profile module registers itself with one
decorated factory, ``@PROFILES.register("tdw-mat") def tdw_mat() -> BenchmarkProfile: ...``;
:mod:`cachesim.synth` imports the profile modules and re-exports this registry."""

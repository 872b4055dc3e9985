"""Shared machinery of task models whose agents decide together at each step.

In TDW-COOK and TDW-GAME every agent acts once per environment step and all of them choose on
the same snapshot of the scene, so two agents can reach for the same item and one of them fails.
In BEHAVIOR-1K (COHERENT) an oracle gives one robot its instruction per step. Both need a
decision made for several agents at once, while the generator asks one agent at a time and may
interleave one agent's plan end with another's decision. :class:`JointDecisionModel` makes the
joint decision on the first request at a step and hands each agent its part; it applies every
issued plan's effect itself, once, as soon as its end step is reached (by whichever call comes
first), so the state an agent decides on never depends on the generator's call order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cachesim.errors import ConfigError
from cachesim.synth.base import EnvEventSpec, PlanChoice


def check_waste_rate(waste_rate: float) -> float:
    """A planner's wasted-decision probability, validated (``0 <= waste_rate < 1``)."""
    w = float(waste_rate)
    if not 0.0 <= w < 1.0:
        raise ConfigError(f"waste_rate must be in [0, 1); got {waste_rate!r}")
    return w


@dataclass
class _Issued:
    choice: PlanChoice
    step: int
    end_step: int
    applied: bool = False
    reported: bool = False
    canceled: bool = False
    events: list[EnvEventSpec] = field(default_factory=list)


class JointDecisionModel:
    """Base of a task model that decides for all free agents at once.

    Subclasses implement :meth:`decide` (the choices of the agents free at a step, from the
    current state), :meth:`apply` (the effect of one plan at its end), ``task_complete`` and
    ``subgoals_done`` (from their state). ``done`` waits until every applied plan end has been
    reported by the generator, so that no plan that completed the task is recorded as canceled.
    """

    def __init__(self, agents: Sequence[str], rng: np.random.Generator, waste_rate: float) -> None:
        self.agents: tuple[str, ...] = tuple(agents)
        self.rng = rng
        self.waste_rate = check_waste_rate(waste_rate)
        self._issued: dict[str, _Issued] = {}
        self._joint_step = -1
        self._joint: dict[str, PlanChoice | None] = {}

    # -- hooks -----------------------------------------------------------------------------

    @property
    def task_complete(self) -> bool:
        """Whether the state shows every sub-goal finished."""
        raise NotImplementedError

    def decide(self, step: int, agents: tuple[str, ...]) -> Mapping[str, PlanChoice | None]:
        """The choices of ``agents`` (all free at ``step``), made on the current state."""
        raise NotImplementedError

    def apply(self, agent: str, choice: PlanChoice, end_step: int) -> list[EnvEventSpec]:
        """Apply the effect of ``agent``'s plan ending at ``end_step`` (completed or failed: a
        failed plan may still have effects); return its events."""
        raise NotImplementedError

    # -- the EpisodeModel protocol ----------------------------------------------------------

    def next_plan(self, agent: str, step: int) -> PlanChoice | None:
        if agent not in self.agents:
            raise ConfigError(f"unknown agent {agent!r} (agents: {', '.join(self.agents)})")
        self.advance(step)
        if step != self._joint_step:
            free = tuple(a for a in self.agents if self.is_free(a, step))
            self._joint = dict(self.decide(step, free))
            self._joint_step = step
        if agent not in self._joint:
            self._joint.update(self.decide(step, (agent,)))
        choice = self._joint.pop(agent)
        if choice is not None:
            self._issued[agent] = _Issued(choice, step, step + choice.duration)
        return choice

    @property
    def done(self) -> bool:
        return self.task_complete and all(iss.reported or not iss.applied for iss in self._issued.values())

    def plan_ended(self, agent: str, choice: PlanChoice, end_step: int) -> list[EnvEventSpec]:
        issued = self._issued.get(agent)
        if issued is None:
            raise ConfigError(f"agent {agent!r} has no running plan to end at step {end_step}")
        if choice.outcome == "canceled" and not issued.applied and end_step < issued.end_step:
            issued.canceled = True
            issued.end_step = end_step
            return []
        self.advance(end_step, only=agent)
        issued.reported = True
        events, issued.events = issued.events, []
        return events

    # -- helpers ----------------------------------------------------------------------------

    def is_free(self, agent: str, step: int) -> bool:
        issued = self._issued.get(agent)
        return issued is None or issued.end_step <= step

    def last_choice(self, agent: str) -> PlanChoice | None:
        issued = self._issued.get(agent)
        return issued.choice if issued is not None and not issued.canceled else None

    def advance(self, step: int, only: str | None = None) -> None:
        """Apply, in (end step, agent) order, every issued plan that has ended by ``step`` (with
        ``only``: that agent's plan and those that ended before ``step``).

        A plan end is applied before the generator reports it only when another agent decides
        at that step and must see it (see :attr:`done`)."""
        due = sorted(
            (iss.end_step, i, a)
            for i, a in enumerate(self.agents)
            if (iss := self._issued.get(a)) is not None
            and not iss.applied and not iss.canceled
            and (iss.end_step < step or (iss.end_step == step and only in (None, a)))
        )
        for _, _, a in due:
            iss = self._issued[a]
            iss.applied = True
            iss.events = self.apply(a, iss.choice, iss.end_step)

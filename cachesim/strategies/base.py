"""The strategy protocol and registry: how an agent gets its next plan.

A strategy reacts to the engine's events for one episode (:class:`~cachesim.engine.Sim`):

``begin(sim)``                      the episode starts (set timers, reset per-agent state)
``on_decision(sim, agent)``         the agent needs a plan for ``sim.pending[agent]``; the
                                    handler must start a plan (``run_reference`` /
                                    ``run_wrong``) or make the agent wait (``query(...,
                                    blocking=True)`` / ``wait_for``), and log the decision
                                    (``log_decision``) first
``on_answer(sim, query)``           a query it issued has arrived (the engine has already
                                    un-blocked the agent if it waited for it)
``on_timer(sim, agent, tag)``       a timer it set with ``sim.timer`` fired
``on_plan_end(sim, agent, right, interrupted)``  a plan ended (before the next decision)
``cache_size(agent)``, ``entry_bytes()``  its cache, if it has one (for the footprint metric)
``fused()``                         a loop that replays an episode exactly as ``Sim.run`` does
                                    with these handlers, only faster, or None (the default)

A plug-in is a frozen config dataclass registered in :data:`STRATEGIES` with
``build(policy) -> Strategy``; ``uses_policy`` says whether it takes a policy and
``default_policy`` which one when none is named.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

from cachesim.engine.sim import Query, Sim
from cachesim.registry import Registry


class Strategy:
    """Base class with do-nothing handlers; subclasses override what they need."""

    has_cache: ClassVar[bool] = False

    def begin(self, sim: Sim) -> None:
        pass

    def on_decision(self, sim: Sim, agent: int) -> None:
        raise NotImplementedError

    def on_answer(self, sim: Sim, q: Query) -> None:
        pass

    def on_timer(self, sim: Sim, agent: int, tag: int) -> None:
        pass

    def on_plan_end(self, sim: Sim, agent: int, right: bool, interrupted: bool) -> None:
        pass

    def cache_size(self, agent: int) -> int:
        return 0

    def entry_bytes(self) -> int:
        return 0

    def fused(self) -> Callable[[Sim], None] | None:
        """A replacement for ``Sim.run`` with this strategy's handlers inlined (same results),
        or None."""
        return None


STRATEGIES: Registry[type] = Registry("strategy")
"""Strategy name -> its config dataclass (with ``build(policy) -> Strategy``)."""

"""``sync``: wait for the planner LLM at every decision (the recorded run's own planner).

A decision whose reference has no recorded LLM call (the planner decided without one) runs
without waiting, so that on an unmodified trace the strategy spends exactly the trace's tokens.
:func:`cachesim.engine.fast.run_sync` inlines it; change both (``tests/test_engine_fast.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

from cachesim.engine.fast import run_sync
from cachesim.engine.sim import K_FREE, K_MISS, Query, Sim
from cachesim.strategies.base import STRATEGIES, Strategy


@STRATEGIES.register("sync")
@dataclass(frozen=True)
class SyncConfig:
    """No knobs: the baseline."""

    name: ClassVar[str] = "sync"
    uses_policy: ClassVar[bool] = False
    default_policy: ClassVar[str | None] = None

    def build(self, policy: object = None) -> Strategy:
        return SyncStrategy()


class SyncStrategy(Strategy):
    def begin(self, sim: Sim) -> None:
        self.n_calls = sim.data.n_calls

    def on_decision(self, sim: Sim, agent: int) -> None:
        r = sim.pending[agent]
        if not self.n_calls[r]:
            sim.log_decision(agent, K_FREE, -1)
            sim.run_reference(agent)
            return
        sim.log_decision(agent, K_MISS, -1)
        sim.query(agent, r, blocking=True)

    def on_answer(self, sim: Sim, q: Query) -> None:
        sim.run_reference(q.agent)

    def fused(self) -> Callable[[Sim], None] | None:
        return run_sync if type(self) is SyncStrategy else None

"""``parallel``: query the next plan while the current one runs (prefetch).

When a plan starts, the agent asks the LLM for the plan after it (the reference plan of the next
decision), without waiting. At the next decision the prefetched answer is used at once if it
has arrived and is still valid, or waited for if it is valid but late. It is stale, and the agent
re-plans with a blocking query, when the task state changed between the two decisions (any of
``stale_fields`` differs; default: every metadata field but a clock field named ``step``) or an environment event aimed at the
agent happened in between (``events=False`` ignores events). Every prefetch costs a full call,
used or not, so the strategy spends at least the tokens of ``sync``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cachesim.engine.sim import K_MISS, K_PREFETCH, Query, Sim
from cachesim.errors import ConfigError
from cachesim.prefill import STEP_FIELD
from cachesim.strategies.base import STRATEGIES, Strategy

PREFETCH, REPLAN = 1, 2


@STRATEGIES.register("parallel")
@dataclass(frozen=True)
class ParallelConfig:
    name: ClassVar[str] = "parallel"
    uses_policy: ClassVar[bool] = False
    default_policy: ClassVar[str | None] = None
    stale_fields: tuple[str, ...] | None = None
    events: bool = True

    def build(self, policy: object = None) -> Strategy:
        return ParallelStrategy(self)


class ParallelStrategy(Strategy):
    def __init__(self, cfg: ParallelConfig) -> None:
        self.cfg = cfg

    def begin(self, sim: Sim) -> None:
        d = sim.data
        names = list(d.info.field_names)
        if self.cfg.stale_fields is not None:
            fields = list(self.cfg.stale_fields)
        else:
            fields = [f for f in names if f != STEP_FIELD]
        for f in fields:
            if f not in names:
                raise ConfigError(f"parallel strategy: stale field {f!r} is not recorded (fields: {', '.join(names) or 'none'})")
        idx = [names.index(f) for f in fields]
        stale = [False] * d.n_rows
        if d.n_rows > 1:
            m = d.meta[:, idx] if idx else np.zeros((d.n_rows, 0), dtype=np.int64)
            changed = (m[1:] != m[:-1]).any(axis=1).tolist() if idx else [False] * (d.n_rows - 1)
            for r in range(1, d.n_rows):
                if d.agent_of[r] == d.agent_of[r - 1]:
                    stale[r] = changed[r - 1] or (self.cfg.events and d.event_after[r - 1])
        self.stale = stale
        self.prefetch: list[Query | None] = [None] * sim.n_agents

    def _start(self, sim: Sim, a: int) -> None:
        sim.run_reference(a)
        nxt = sim.pending[a] + 1
        self.prefetch[a] = sim.query(a, nxt, blocking=False, tag=PREFETCH) if nxt < sim.row_end[a] else None

    def on_decision(self, sim: Sim, a: int) -> None:
        r = sim.pending[a]
        q = self.prefetch[a]
        self.prefetch[a] = None
        if q is not None and q.row == r:
            if not self.stale[r]:
                sim.log_decision(a, K_PREFETCH, q.answer)
                if q.arrive_us <= sim.now:
                    self._start(sim, a)
                else:
                    sim.count(a, "prefetch_late")
                    sim.wait_for(a, q)
                return
            sim.count(a, "prefetch_stale")
        sim.log_decision(a, K_MISS, -1)
        sim.query(a, r, blocking=True, tag=REPLAN)

    def on_answer(self, sim: Sim, q: Query) -> None:
        if q.blocking:
            self._start(sim, q.agent)

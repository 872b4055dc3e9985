"""``speculative``: a small draft model decides, the planner model verifies in the background.

At each decision the agent waits for the draft model (``draft_model``, default gpt-5-nano) and
at the same moment sends the same query to the target model without waiting. The draft is right
(the reference plan) with probability ``draft_accuracy``, otherwise a uniformly drawn other
executable plan type. The agent runs the draft's plan at once; at most ``depth`` drafted
decisions may be unverified at a time, and a decision beyond that waits for the oldest
verification. When a verification shows a wrong draft while the agent still works on that
decision with a wrong plan, the plan is rolled back: its steps are wasted, the agent spends
``rollback_steps`` undoing it, then runs the verified plan. Tokens and cost count both models'
calls.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import ClassVar

from cachesim.engine.sim import ACTIVE, BLOCKED, K_DRAFT_RIGHT, K_DRAFT_WRONG, K_WAIT, Query, Sim
from cachesim.errors import ConfigError
from cachesim.strategies.base import STRATEGIES, Strategy

DRAFT, VERIFY = 1, 2


@STRATEGIES.register("speculative")
@dataclass(frozen=True)
class SpeculativeConfig:
    name: ClassVar[str] = "speculative"
    uses_policy: ClassVar[bool] = False
    default_policy: ClassVar[str | None] = None
    draft_model: str = "gpt-5-nano"
    depth: int = 3
    draft_accuracy: float = 0.7
    rollback_steps: int = 0

    def __post_init__(self) -> None:
        if self.depth < 1:
            raise ConfigError(f"speculative strategy: depth must be >= 1; got {self.depth!r}")
        if not 0.0 <= self.draft_accuracy <= 1.0:
            raise ConfigError(f"speculative strategy: draft_accuracy must be in [0, 1]; got {self.draft_accuracy!r}")
        if self.rollback_steps < 0:
            raise ConfigError(f"speculative strategy: rollback_steps must be >= 0; got {self.rollback_steps!r}")

    def build(self, policy: object = None) -> Strategy:
        return SpeculativeStrategy(self)


class SpeculativeStrategy(Strategy):
    def __init__(self, cfg: SpeculativeConfig) -> None:
        self.cfg = cfg

    def begin(self, sim: Sim) -> None:
        n = sim.n_agents
        self.out: list[deque[Query]] = [deque() for _ in range(n)]
        self.cap_wait: list[Query | None] = [None] * n
        self.forced = [False] * n
        self.rng = sim.rngs["strategy"]
        self._u: list[float] = []
        self._ui = 0

    def _uniform(self) -> float:
        if self._ui >= len(self._u):
            self._u = self.rng.random(64).tolist()
            self._ui = 0
        u = self._u[self._ui]
        self._ui += 1
        return u

    def on_decision(self, sim: Sim, a: int) -> None:
        if self.forced[a]:
            self.forced[a] = False
            sim.run_reference(a)
            return
        out = self.out[a]
        if len(out) >= self.cfg.depth:
            q = out[0]
            sim.log_decision(a, K_WAIT, -1)
            self.cap_wait[a] = q
            sim.wait_for(a, q)
            return
        r = sim.pending[a]
        t = self._draft_choice(sim, r)
        sim.log_decision(a, K_DRAFT_RIGHT if t == sim.data.ptype[r] else K_DRAFT_WRONG, t)
        verify = sim.query(a, r, blocking=False, tag=VERIFY, payload=t)
        out.append(verify)
        sim.query(a, r, blocking=True, model=self.cfg.draft_model, tag=DRAFT, payload=verify)

    def _draft_choice(self, sim: Sim, r: int) -> int:
        d = sim.data
        ref = d.ptype[r]
        if self._uniform() < self.cfg.draft_accuracy:
            return ref
        mask = d.avail[r] & ~(1 << ref)
        if not mask:
            mask = d.all_types_mask & ~(1 << ref)
        if not mask:
            return ref
        others = [t for t in range(d.n_types) if (mask >> t) & 1]
        return others[int(self._uniform() * len(others))]

    def on_answer(self, sim: Sim, q: Query) -> None:
        a = q.agent
        if q.tag == DRAFT:
            verify: Query = q.payload
            t = verify.payload
            if verify.cancelled or t == q.answer:
                # right draft, or the verification arrived first and the agent follows it
                sim.run_reference(a)
            else:
                sim.run_wrong(a, t)
            return
        out = self.out[a]
        if q in out:
            out.remove(q)
        waited = self.cap_wait[a] is q
        if waited:
            self.cap_wait[a] = None
        if sim.status[a] == BLOCKED and sim.block_q[a] is not None and sim.block_q[a].payload is q:
            # the draft is still on its way: mark the verification as known
            q.cancelled = True
            return
        if q.payload != q.answer:
            sim.count(a, "mismatches")
            if sim.pending[a] == q.row:
                if sim.p_type[a] != -1 and not sim.p_right[a]:
                    sim.interrupt(a)
                    sim.count(a, "rollbacks")
                    if self.cfg.rollback_steps:
                        self.forced[a] = True
                        sim.idle(a, self.cfg.rollback_steps, undo=True)
                    else:
                        sim.run_reference(a)
                    return
                if waited:
                    sim.run_reference(a)
                    return
        if waited and sim.status[a] == ACTIVE and sim.p_type[a] == -1:
            self.on_decision(sim, a)

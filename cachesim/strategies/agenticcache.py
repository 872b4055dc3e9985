"""``agenticcache``: the paper's design; a per-agent plan cache with a background updater.

Decision: the policy predicts from the agent's context and the pending decision's state. A
prediction is a hit and runs at once: right if it is the reference plan, else a wrong plan that
runs for real (duration drawn from the trace's durations of its type). No prediction is a miss:
the agent waits for a blocking LLM query (or for its background query already in flight about
the same decision, ``reuse_inflight``) and inserts the answer.

Background updater: every ``query_period`` environment steps (default: ``period_factor`` times
the episode's median plan duration) an agent that is acting and has no query in flight asks the
LLM about its pending decision, without waiting. When the answer arrives:

* confirmation: the answer is among the plans the agent executed since the query was issued;
  the policy raises the entry's ``C`` and the type's ``N_conf``;
* correction: otherwise; the policy adds or raises the answer's entry and widens its ranges,
  and lowers the entry of the plan that was running at the query; if the agent is still on that
  decision with a wrong plan, the plan is replaced by the answer (``replacement``).

Suppression: after a confirmation of the running plan no further query is sent until that plan
ends (``confirm_suppression``); after a correction about a decision none is sent until that
decision is done (``correction_suppression``).

Ablations: ``updates=False`` freezes the cache (no insert, confirmation or correction);
``replacement=False`` never replaces a running plan; with both off no background query is sent
(the paper's static cache).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import ClassVar

from cachesim.engine.sim import ACTIVE, K_MISS, K_RIGHT, K_WRONG, Query, Sim
from cachesim.errors import ConfigError
from cachesim.policies.base import MISS, Policy
from cachesim.strategies.base import STRATEGIES, Strategy

MISS_Q, BACKGROUND = 1, 2


@STRATEGIES.register("agenticcache")
@dataclass(frozen=True)
class AgenticCacheStrategyConfig:
    name: ClassVar[str] = "agenticcache"
    uses_policy: ClassVar[bool] = True
    default_policy: ClassVar[str | None] = "agenticcache"
    updates: bool = True
    replacement: bool = True
    query_period: int | None = None
    period_factor: float = 2.0
    confirm_suppression: bool = True
    correction_suppression: bool = True
    reuse_inflight: bool = True

    def __post_init__(self) -> None:
        if self.query_period is not None and self.query_period < 1:
            raise ConfigError(f"agenticcache strategy: query_period must be >= 1 step or None; got {self.query_period!r}")
        if not self.period_factor > 0:
            raise ConfigError(f"agenticcache strategy: period_factor must be > 0; got {self.period_factor!r}")

    def build(self, policy: Policy | None = None) -> Strategy:
        if policy is None:
            raise ConfigError("agenticcache strategy needs a policy")
        return AgenticCacheStrategy(self, policy)


class AgenticCacheStrategy(Strategy):
    has_cache = True

    def __init__(self, cfg: AgenticCacheStrategyConfig, policy: Policy) -> None:
        self.cfg = cfg
        self.policy = policy
        self.background = cfg.updates or cfg.replacement

    def begin(self, sim: Sim) -> None:
        d = sim.data
        n = sim.n_agents
        self.policy.begin(d, sim.rngs["policy"])
        self.ptype = d.ptype
        self.ctx_used = [0] * n
        self.inflight: list[Query | None] = [None] * n
        self.confirmed = [False] * n
        self.corrected_row = [-1] * n
        self.miss_ctx = [0] * n
        self.forced = [-1] * n
        self.undo = sim.cfg.undo_steps
        if self.cfg.query_period is not None:
            self.period = self.cfg.query_period
        else:
            durs = [x for x in d.dur if x > 0]
            self.period = max(1, int(round(self.cfg.period_factor * statistics.median(durs)))) if durs else 1
        if self.background:
            for a in range(n):
                sim.timer(a, self.period, 0)

    def cache_size(self, agent: int) -> int:
        return self.policy.size(agent)

    def entry_bytes(self) -> int:
        return self.policy.entry_bytes()

    def _run(self, sim: Sim, a: int, ctx: int, t: int) -> None:
        self.ctx_used[a] = ctx
        self.confirmed[a] = False
        self.policy.executed(a, t)
        if t == self.ptype[sim.pending[a]]:
            sim.run_reference(a)
        else:
            sim.run_wrong(a, t)

    def on_decision(self, sim: Sim, a: int) -> None:
        if self.forced[a] != -1:
            t, self.forced[a] = self.forced[a], -1
            self._run(sim, a, self.policy.context(a), t)
            return
        r = sim.pending[a]
        policy = self.policy
        ctx = policy.context(a)
        t = policy.predict(a, ctx, r)
        if t != MISS:
            sim.log_decision(a, K_RIGHT if t == self.ptype[r] else K_WRONG, t)
            self._run(sim, a, ctx, t)
            return
        sim.log_decision(a, K_MISS, -1)
        self.miss_ctx[a] = ctx
        q = self.inflight[a]
        if self.cfg.reuse_inflight and q is not None and q.row == r:
            sim.wait_for(a, q)
        else:
            sim.query(a, r, blocking=True, tag=MISS_Q)

    def on_timer(self, sim: Sim, a: int, tag: int) -> None:
        sim.timer(a, sim.step_now() + self.period, 0)
        if sim.status[a] != ACTIVE or self.inflight[a] is not None:
            return
        r = sim.pending[a]
        if self.cfg.confirm_suppression and self.confirmed[a] and sim.p_type[a] != -1:
            return
        if self.cfg.correction_suppression and self.corrected_row[a] == r:
            return
        running = sim.p_type[a]
        ctx = self.ctx_used[a] if running != -1 else self.policy.context(a)
        ex = sim.executed[a]
        pos = len(ex) - 1 if running != -1 else len(ex)
        self.inflight[a] = sim.query(a, r, blocking=False, tag=BACKGROUND, payload=(ctx, running, pos))

    def on_answer(self, sim: Sim, q: Query) -> None:
        a = q.agent
        policy = self.policy
        if q.tag == MISS_Q:
            if self.cfg.updates:
                policy.insert(a, self.miss_ctx[a], q.row, q.answer)
            self._run(sim, a, policy.context(a), q.answer)
            return
        self.inflight[a] = None
        ctx, running, pos = q.payload
        ans = q.answer
        if ans in sim.executed[a][pos:]:
            if self.cfg.updates:
                policy.confirm(a, ctx, q.row, ans)
            if sim.pending[a] == q.row and sim.p_type[a] == ans:
                self.confirmed[a] = True
            sim.count(a, "confirmations")
        else:
            if self.cfg.updates:
                policy.correct(a, ctx, q.row, ans, running)
            sim.count(a, "corrections")
            if sim.pending[a] == q.row:
                self.corrected_row[a] = q.row
                if (self.cfg.replacement and not q.blocking and sim.p_type[a] != -1
                        and not sim.p_right[a]):
                    sim.interrupt(a)
                    sim.count(a, "replacements")
                    if self.undo:
                        self.forced[a] = ans
                        sim.idle(a, self.undo, undo=True)
                    else:
                        self._run(sim, a, policy.context(a), ans)
                    return
        if q.blocking:
            if self.cfg.updates:
                policy.insert(a, self.miss_ctx[a], q.row, ans)
            self._run(sim, a, policy.context(a), ans)

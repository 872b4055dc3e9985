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

Re-decisions. A wrong plan changes nothing in the model (the task state stays the pending
decision's reference state), so the decision after it sees the same inputs that produced it.
By default the context stays the agent's last reference plans (``context="reference"``: a wrong
plan, like a failed one, is not part of the plan history; ``"executed"`` appends it as the
paper's TDW-MAT agent does) and a plan type that already ran wrong for the pending decision is
not predicted again for it (``retry_wrong=False``): in the environment, running it would have
consumed it (the room explored, the target reached). With every candidate used up, a miss.

Suppression: after a confirmation of the running plan no further query is sent until that plan
ends (``confirm_suppression``); after a correction about a decision none is sent until that
decision is done (``correction_suppression``).

Ablations: ``updates=False`` freezes the cache (no insert, confirmation or correction);
``replacement=False`` never replaces a running plan; with both off no background query is sent
(the paper's static cache).

:func:`cachesim.engine.fast.run_agenticcache` inlines this strategy (with the built-in policies)
for speed; a change here must be made there too (``tests/test_engine_fast.py`` compares them).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

from cachesim.engine.fast import run_agenticcache
from cachesim.engine.sim import ACTIVE, K_MISS, K_RIGHT, K_WRONG, Query, Sim
from cachesim.errors import ConfigError
from cachesim.policies.agenticcache import NgramCache, Oracle
from cachesim.policies.base import MISS, Policy
from cachesim.strategies.base import STRATEGIES, Strategy

MISS_Q, BACKGROUND = 1, 2
CONTEXTS = ("reference", "executed")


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
    context: str = "reference"
    retry_wrong: bool = False

    def __post_init__(self) -> None:
        if self.context not in CONTEXTS:
            raise ConfigError(f"agenticcache strategy: context must be one of {CONTEXTS}; got {self.context!r}")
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
        self.executed_ctx = cfg.context == "executed"
        self.exclude = not cfg.retry_wrong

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
        self.tried_row = [-1] * n
        self.tried = [0] * n
        self.pol_exclude = bool(getattr(self.policy, "accepts_exclude", False))
        self.undo = sim.cfg.undo_steps
        if self.cfg.query_period is not None:
            self.period = self.cfg.query_period
        else:
            self.period = max(1, int(round(self.cfg.period_factor * d.median_dur))) if d.median_dur > 0 else 1
        if self.background:
            for a in range(n):
                sim.timer(a, self.period, 0)

    def cache_size(self, agent: int) -> int:
        return self.policy.size(agent)

    def fused(self) -> Callable[[Sim], None] | None:
        if type(self) is not AgenticCacheStrategy or type(self.policy) not in (NgramCache, Oracle):
            return None
        return functools.partial(run_agenticcache, oracle=type(self.policy) is Oracle)

    def entry_bytes(self) -> int:
        return self.policy.entry_bytes()

    def _run(self, sim: Sim, a: int, ctx: int, t: int) -> None:
        self.ctx_used[a] = ctx
        self.confirmed[a] = False
        r = sim.pending[a]
        if t == self.ptype[r]:
            self.policy.executed(a, t)
            sim.run_reference(a)
            return
        if self.executed_ctx:
            self.policy.executed(a, t)
        if self.tried_row[a] != r:
            self.tried_row[a] = r
            self.tried[a] = 0
        self.tried[a] |= 1 << t
        sim.run_wrong(a, t)

    def on_decision(self, sim: Sim, a: int) -> None:
        if self.forced[a] != -1:
            t, self.forced[a] = self.forced[a], -1
            self._run(sim, a, self.policy.context(a), t)
            return
        r = sim.pending[a]
        policy = self.policy
        ctx = policy.context(a)
        ex = self.tried[a] if self.exclude and self.tried_row[a] == r else 0
        if not ex:
            t = policy.predict(a, ctx, r)
        elif self.pol_exclude:
            t = policy.predict(a, ctx, r, ex)
        else:
            t = policy.predict(a, ctx, r)
            if t != MISS and (ex >> t) & 1:
                t = MISS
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

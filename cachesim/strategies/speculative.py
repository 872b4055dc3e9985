"""``speculative``: a small draft model decides, the planner model verifies in the background.

At each decision the agent waits for the draft model (``draft_model``, default gpt-5-nano) and
at the same moment sends the same query to the target model without waiting. The draft is right
(the reference plan) with probability ``draft_accuracy``, otherwise a uniformly drawn other
executable plan type. The agent runs the draft's plan at once; at most ``depth`` drafted
decisions may be unverified at a time, and a decision beyond that waits for the oldest
verification. When a verification shows a wrong draft while the agent still works on that
decision with a wrong plan, the plan is rolled back: its steps are wasted, the agent spends
``rollback_steps`` undoing it, then runs the verified plan. A verification of the pending
decision that arrives while the agent cannot switch (it waits on a later draft of the same
decision, or is undoing) is kept, and the agent runs the verified plan as soon as it next
decides. Tokens and cost count both models' calls.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cachesim.draws import S_STRATEGY, uniform
from cachesim.engine.layout import (
    ACTIVE,
    BLOCKED,
    K_DRAFT_RIGHT,
    K_DRAFT_WRONG,
    K_WAIT,
    MODEL_DRAFT,
    MODEL_TARGET,
    WAIT_WORLD,
    A,
    C,
    Q,
)
from cachesim.engine.loop import (
    count,
    idle,
    interrupt,
    log_decision,
    query,
    random_type,
    run_reference,
    run_served,
    run_wrong,
    serves,
    wait_for,
)
from cachesim.episode_data import EP_ALL_MASK, R
from cachesim.errors import ConfigError
from cachesim.strategies.base import STRATEGIES

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

DRAFT, VERIFY = 1, 2
K_DEPTH, K_ROLLBACK = 0, 1
F_ACCURACY = 0

SpecData = namedtuple("SpecData", ["unused"])
SpecState = namedtuple("SpecState", ["out", "n_out", "cap_wait", "forced", "known_row"])
"""Per agent: the verifications in flight in issue order (``out[a, :n_out[a]]``), the one the
agent waits for at the depth limit, a pending forced run of the reference after a rollback, and
the row whose verified answer arrived while the agent could not switch to it."""


@STRATEGIES.register("speculative")
@dataclass(frozen=True)
class SpeculativeConfig:
    name: ClassVar[str] = "speculative"
    kernel: ClassVar[str] = __name__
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


def prepare(data, cfg):
    return SpecData(np.zeros(1, dtype=np.int64))


def pack(cfg: SpeculativeConfig) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([cfg.depth, cfg.rollback_steps], dtype=np.int64),
            np.array([cfg.draft_accuracy], dtype=np.float64))


def alloc(sd, ski, skf, n_agents):
    return SpecState(np.zeros((n_agents, ski[K_DEPTH] + 1), dtype=np.int64), np.zeros(n_agents, dtype=np.int64),
                     np.full(n_agents, -1, dtype=np.int64), np.zeros(n_agents, dtype=np.int64),
                     np.full(n_agents, -1, dtype=np.int64))


def begin(j):
    pass


def _draft_choice(j, r):
    ref = j.ep.R[r, R.PTYPE]
    if uniform(j.dr, S_STRATEGY) < j.skf[F_ACCURACY]:
        return ref
    bit = np.int64(1) << ref
    mask = j.ep.R[r, R.AVAIL] & ~bit
    if mask == 0:
        mask = j.ep.I[EP_ALL_MASK] & ~bit
    t = random_type(j, mask)
    return ref if t == -1 else t


def on_decision(j, a):
    ss = j.ss
    r = j.A[a, A.PENDING]
    if ss.forced[a] or ss.known_row[a] == r:
        ss.forced[a] = 0
        run_reference(j, a)
        return
    if ss.n_out[a] >= j.ski[K_DEPTH]:
        q = ss.out[a, 0]
        log_decision(j, a, K_WAIT, -1)
        ss.cap_wait[a] = q
        wait_for(j, a, q, WAIT_WORLD)
        return
    t = _draft_choice(j, r)
    log_decision(j, a, K_DRAFT_RIGHT if serves(j, a, t) >= 0 else K_DRAFT_WRONG, t)
    verify = query(j, a, r, 0, MODEL_TARGET, VERIFY, t, 0, 0)
    if verify < 0:
        return
    ss.out[a, ss.n_out[a]] = verify
    ss.n_out[a] += 1
    query(j, a, r, 1, MODEL_DRAFT, DRAFT, verify, 0, 0)


def on_answer(j, q):
    ss = j.ss
    a = j.Q[q, Q.AGENT]
    if j.Q[q, Q.TAG] == DRAFT:
        t = j.Q[j.Q[q, Q.P0], Q.P0]
        if ss.known_row[a] == j.Q[q, Q.ROW]:
            run_reference(j, a)
            return
        row = serves(j, a, t)
        if row >= 0:
            run_served(j, a, row)
        else:
            run_wrong(j, a, t, -1)
        return
    n = ss.n_out[a]
    for i in range(n):
        if ss.out[a, i] == q:
            for k in range(i, n - 1):
                ss.out[a, k] = ss.out[a, k + 1]
            ss.n_out[a] = n - 1
            break
    waited = ss.cap_wait[a] == q
    if waited:
        ss.cap_wait[a] = -1
    row = j.Q[q, Q.ROW]
    bq = j.A[a, A.BLOCK_Q]
    if j.A[a, A.STATUS] == BLOCKED and bq != -1 and j.Q[bq, Q.TAG] == DRAFT and j.Q[bq, Q.P0] == q:
        ss.known_row[a] = row
        return
    if j.Q[q, Q.P0] != j.Q[q, Q.ANSWER]:
        count(j, a, C.MISMATCHES)
        if j.A[a, A.PENDING] == row:
            if j.A[a, A.PTYPE] != -1 and not j.A[a, A.PRIGHT]:
                interrupt(j, a)
                count(j, a, C.ROLLBACKS)
                if j.ski[K_ROLLBACK]:
                    ss.forced[a] = 1
                    idle(j, a, j.ski[K_ROLLBACK], True)
                else:
                    run_reference(j, a)
                return
            if waited:
                run_reference(j, a)
                return
            ss.known_row[a] = row
    if waited and j.A[a, A.STATUS] == ACTIVE and j.A[a, A.PTYPE] == -1:
        on_decision(j, a)


def on_timer(j, a, tag):
    pass


def on_plan_end(j, a, right):
    pass

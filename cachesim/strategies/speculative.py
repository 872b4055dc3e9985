"""``speculative``: a small draft model decides, the planner model verifies in the background.

At each decision the agent waits for the draft model (``draft_model``, default gpt-5-nano) and
at the same moment sends the same query to the target model without waiting. The draft is right
(the reference plan) with probability ``draft_accuracy``, otherwise a uniformly drawn other
executable plan type. The agent runs the draft's plan at once; at most ``depth`` drafted
decisions may be unverified at a time, and a decision beyond that waits for the oldest
verification. Tokens and cost count both models' calls.

What a verification that disagrees with its draft does is the **loop model** (``loop``; default
``trace``: the episode's, ``docs/model.md``, Loop models): ``textbook`` is the generic rule,
``coela``, ``combo`` and ``coherent`` the artifact's TDW-MAT, TDW-COOK/GAME and BEHAVIOR-1K
agents (``shared/artifact/MECHANICS.md`` 1.4, 2.4, 3.4). A loop model is a row of defaults for
four knobs and two plan-type lists, each of which may be set on its own:

* ``verify``: ``arrival``, a verification is checked when it arrives; ``moving`` (CoELA checks
  only when the last primitive was a move or turn), one that arrives while the agent runs a plan
  of a ``still`` type (a plan without moves or turns) is checked when that plan has ended.
* ``rollback``:

  - ``agent`` (textbook): if the agent still works on the verified decision with a wrong plan,
    the plan is interrupted (its steps wasted), the agent spends ``rollback_steps`` undoing it
    and runs the verified plan. A verification of the pending decision that arrives while the
    agent cannot switch (it waits on a later draft of the same decision, or is undoing) is kept,
    and the agent runs the verified plan as soon as it next decides.
  - ``available`` (CoELA): a disagreeing verification whose plan the agent has run since it was
    issued (a later draft matched) is verified; otherwise, if its plan is executable at the
    agent's current decision, the agent's running plan becomes it (a rollback, no physical undo
    beyond ``rollback_steps``) and the target queries issued after it are invalidated (their
    answers are dropped, their tokens spent); else it is just marked verified.
  - ``joint`` (COMBO, COHERENT): every agent's plans started at or after the step the
    verification was issued are undone (right ones lose their sub-goals and steps, the steps
    become wasted, their decisions are pending again), the drafts in flight and the
    verifications issued since are invalidated, and the environment pauses for the reverse
    steps (``reverse``), outside the step budget, after which the target plans of the mismatch
    step run in one more step outside the budget. If one of the plans to undo is of an
    ``irreversible`` type, nothing is undone and every agent's next decision waits for the
    target model instead of a draft.

* ``reverse`` (``joint``): ``steps``, one environment step per step since the mismatch, then
  every undone agent's target plan (COMBO's joint steps); ``actions``, one step per undone plan
  of any agent, then the mismatching agent's target plan (COHERENT's one reverse action per
  departure).
* ``oracle``: ``sync`` (COHERENT), before drafting a decision with an oracle call the agent
  waits for the oracle (the target model, that part of the row's calls); a decision without a
  recorded call (the oracle addressed another agent) runs without draft or verification; the
  verification asks the target about the agent's own part. ``none``: no oracle.
* ``irreversible`` (COMBO: ``cut``, ``place_on_plate``, ``place_in_puzzle_A``) and ``still``
  (CoELA: ``put into container``, ``send message``): plan type names; a loop's default type the
  trace lacks is skipped, one named explicitly must be the trace's.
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
    DONE,
    K_DRAFT_RIGHT,
    K_DRAFT_WRONG,
    K_FREE,
    K_MISS,
    K_WAIT,
    MODEL_DRAFT,
    MODEL_ORACLE,
    MODEL_OWN,
    MODEL_TARGET,
    WAIT_WORLD,
    A,
    C,
    Q,
    S,
)
from cachesim.engine.loop import (
    alarm,
    count,
    executed_since,
    hold_world,
    idle,
    interrupt,
    log_decision,
    park,
    query,
    query_draft_part,
    random_type,
    run_reference,
    run_reference_instantly,
    run_served,
    run_wrong,
    serves,
    step_now,
    unblock,
    wait_for,
    wake,
)
from cachesim.episode_data import EP_ALL_MASK, EP_LOOP, EP_SPS, R
from cachesim.errors import ConfigError
from cachesim.strategies.base import STRATEGIES, check_loop_knobs, pack_loop_knobs
from cachesim.trace.schema import LOOP_MODELS

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

DRAFT, VERIFY, TARGET_Q, ORACLE_Q, HOLD = 1, 2, 3, 4, 5
K_DEPTH, K_ROLLBACK, K_MODES = 0, 1, 2
F_ACCURACY = 0
LOOPS = ("trace",) + LOOP_MODELS
VERIFIES = ("arrival", "moving")
ROLLBACKS = ("agent", "available", "joint")
REVERSES = ("steps", "actions")
ORACLES = ("none", "sync")
V_ARRIVAL, V_MOVING = range(2)
RB_AGENT, RB_AVAILABLE, RB_JOINT = range(3)
REV_STEPS, REV_ACTIONS = range(2)
OR_NONE, OR_SYNC = range(2)
LOOP_KNOBS = ("verify", "rollback", "reverse", "oracle")
LOOP_DEFAULTS: dict[str, tuple[str, ...]] = {
    "textbook": ("arrival", "agent", "steps", "none"),
    "coela": ("moving", "available", "steps", "none"),
    "combo": ("arrival", "joint", "steps", "none"),
    "coherent": ("arrival", "joint", "actions", "sync"),
}
"""Each loop model's values of :data:`LOOP_KNOBS` (``docs/model.md``, Loop models)."""
_CHOICES = (VERIFIES, ROLLBACKS, REVERSES, ORACLES)
N_M = len(LOOP_KNOBS)
M_VERIFY, M_ROLLBACK, M_REVERSE, M_ORACLE = range(N_M)
TYPES_BY_LOOP: dict[str, dict[str, tuple[str, ...]]] = {
    "still": {"coela": ("put into container", "send message")},
    "irreversible": {"combo": ("cut", "place_on_plate", "place_in_puzzle_A")},
}
"""The plan types of the ``still`` and ``irreversible`` knobs by loop model (none where absent)."""
F_NONE, F_REF, F_TARGET, F_NOW = range(4)
"""``forced[a]``: what the agent's next decision does instead of drafting: run the reference
(after an undo, or a target answer that arrived during a pause), wait for the target model
(after an irreversible mismatch), or run the reference in no step (a joint rollback's target)."""
HN = 16
"""Plans remembered per agent for a joint rollback."""
H_NQ, H_BEFORE, H_SERVED, H_EXEC, H_DUR, H_AHEAD = range(6)

SpecData = namedtuple("SpecData", ["masks"])
"""``masks[0]``: the ``still`` plan types, ``masks[1]``: the ``irreversible`` ones (bit masks)."""
SpecState = namedtuple("SpecState", ["s", "q", "hist", "g"])
"""Per agent ``s[a, X_*]``: the columns below; ``q[a, 0, :s[a, X_NOUT]]``: its verifications in
flight in issue order, ``q[a, 1, :s[a, X_NDEFER]]``: those held while a still plan ran;
``hist[a, k, H_*]``: its last plans (queries issued before it started, pending row before, row
served or -1, plan index, steps); ``g``: the resolved loop knobs (``M_*``), then a joint
rollback's pause: its alarm query (-1: none) and end time."""
(X_NOUT, X_CAP, X_FORCED, X_KNOWN, X_HN, X_NDEFER, X_ORACLE, X_PARKED, N_X) = range(9)
"""``X_CAP``: the verification the agent waits for at the depth limit; ``X_FORCED``: what its next
decision does instead of drafting (``F_*``); ``X_KNOWN``: the row whose verified answer arrived
while it could not switch to it; ``X_ORACLE``: the row the oracle last answered; ``X_PARKED``: it
waits for a joint rollback's pause to end."""
G_HOLD, G_HOLD_END = N_M, N_M + 1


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
    loop: str = "trace"
    verify: str = "loop"
    rollback: str = "loop"
    reverse: str = "loop"
    oracle: str = "loop"
    irreversible: tuple[str, ...] | None = None
    still: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.depth < 1:
            raise ConfigError(f"speculative strategy: depth must be >= 1; got {self.depth!r}")
        if not 0.0 <= self.draft_accuracy <= 1.0:
            raise ConfigError(f"speculative strategy: draft_accuracy must be in [0, 1]; got {self.draft_accuracy!r}")
        if self.rollback_steps < 0:
            raise ConfigError(f"speculative strategy: rollback_steps must be >= 0; got {self.rollback_steps!r}")
        check_loop_knobs("speculative strategy", self, LOOPS, LOOP_KNOBS, _CHOICES)


def _mask(data, cfg, knob):
    names = getattr(cfg, knob)
    explicit = names is not None
    if not explicit:
        loop = data.info.loop if cfg.loop == "trace" else cfg.loop
        names = TYPES_BY_LOOP[knob].get(loop, ())
    m = 0
    for n in names:
        if n in data.info.plan_types:
            m |= 1 << data.info.plan_types.index(n)
        elif explicit:
            raise ConfigError(f"speculative strategy: {knob} type {n!r} is not a plan type of episode "
                              f"{data.info.episode_id!r} ({', '.join(data.info.plan_types)})")
    return m


def prepare(data, cfg):
    return SpecData(np.array([_mask(data, cfg, "still"), _mask(data, cfg, "irreversible")], dtype=np.int64))


def pack(cfg: SpeculativeConfig) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([cfg.depth, cfg.rollback_steps, *pack_loop_knobs(cfg, LOOP_KNOBS, _CHOICES, LOOP_DEFAULTS)],
                     dtype=np.int64),
            np.array([cfg.draft_accuracy], dtype=np.float64))


def alloc(sd, ski, skf, n_agents):
    st = np.zeros((n_agents, N_X), dtype=np.int64)
    for a in range(n_agents):
        st[a, X_CAP] = -1
        st[a, X_KNOWN] = -1
        st[a, X_ORACLE] = -1
    g = np.zeros(N_M + 2, dtype=np.int64)
    g[G_HOLD] = -1
    return SpecState(st, np.zeros((n_agents, 2, ski[K_DEPTH] + 1), dtype=np.int64),
                     np.zeros((n_agents, HN, 6), dtype=np.int64), g)


def begin(j):
    m = j.ss.g
    for i in range(N_M):
        v = j.ski[K_MODES + i]
        m[i] = v if v >= 0 else j.ski[K_MODES + N_M + N_M * j.ep.I[EP_LOOP] + i]


# ---- plans, remembered for a joint rollback ---------------------------------------------------

def _note(j, a, before, served):
    ss = j.ss
    n = ss.s[a, X_HN]
    if n == HN:
        for k in range(HN - 1):
            for c in range(6):
                ss.hist[a, k, c] = ss.hist[a, k + 1, c]
        n -= 1
    ss.hist[a, n, H_NQ] = j.S[S.N_Q]
    ss.hist[a, n, H_BEFORE] = before
    ss.hist[a, n, H_SERVED] = served
    ss.hist[a, n, H_EXEC] = j.A[a, A.N_EXEC] - 1
    ss.hist[a, n, H_DUR] = j.A[a, A.PEND] - j.A[a, A.PSTART]
    ss.hist[a, n, H_AHEAD] = served >= 0 and j.A[a, A.PROW] != j.A[a, A.PENDING]
    ss.s[a, X_HN] = n + 1


def _ref(j, a):
    r = j.A[a, A.PENDING]
    run_reference(j, a)
    _note(j, a, r, r)


def _run(j, a, t):
    """Start a plan of type ``t``: the decision it serves, or a wrong plan."""
    r = j.A[a, A.PENDING]
    row = serves(j, a, t)
    if row >= 0:
        run_served(j, a, row)
        _note(j, a, r, row)
    else:
        run_wrong(j, a, t, -1)
        _note(j, a, r, -1)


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


def _draft(j, a, r):
    t = _draft_choice(j, r)
    log_decision(j, a, K_DRAFT_RIGHT if serves(j, a, t) >= 0 else K_DRAFT_WRONG, t)
    oracle = j.ss.g[M_ORACLE] == OR_SYNC
    verify = query(j, a, r, 0, MODEL_OWN if oracle else MODEL_TARGET, VERIFY, t, 0, j.A[a, A.N_EXEC])
    if verify < 0:
        return
    ss = j.ss
    ss.q[a, 0, ss.s[a, X_NOUT]] = verify
    ss.s[a, X_NOUT] += 1
    if oracle:
        query_draft_part(j, a, r, 1, DRAFT, verify, 0, 0)
    else:
        query(j, a, r, 1, MODEL_DRAFT, DRAFT, verify, 0, 0)


def on_decision(j, a):
    ss = j.ss
    while ss.s[a, X_NDEFER] > 0:
        q = ss.q[a, 1, 0]
        for k in range(ss.s[a, X_NDEFER] - 1):
            ss.q[a, 1, k] = ss.q[a, 1, k + 1]
        ss.s[a, X_NDEFER] -= 1
        _verdict(j, a, q, False)
        if j.A[a, A.STATUS] != ACTIVE or j.A[a, A.PTYPE] != -1:
            return
    if ss.g[G_HOLD] != -1:
        ss.s[a, X_PARKED] = 1
        park(j, a)
        return
    r = j.A[a, A.PENDING]
    f = ss.s[a, X_FORCED]
    if f != F_NONE or ss.s[a, X_KNOWN] == r:
        ss.s[a, X_FORCED] = F_NONE
        if f == F_TARGET:
            log_decision(j, a, K_MISS, -1)
            query(j, a, r, WAIT_WORLD, MODEL_TARGET, TARGET_Q, 0, 0, 0)
        elif f == F_NOW:
            run_reference_instantly(j, a)
            _note(j, a, r, r)
        else:
            _ref(j, a)
        return
    oracle = ss.g[M_ORACLE] == OR_SYNC
    if oracle and j.ep.R[r, R.N_CALLS] == 0:
        log_decision(j, a, K_FREE, -1)
        _ref(j, a)
        return
    if ss.s[a, X_NOUT] >= j.ski[K_DEPTH]:
        q = ss.q[a, 0, 0]
        log_decision(j, a, K_WAIT, -1)
        ss.s[a, X_CAP] = q
        wait_for(j, a, q, WAIT_WORLD)
        return
    if oracle and j.ep.R[r, R.ORACLE_CALLS] > 0 and ss.s[a, X_ORACLE] != r:
        query(j, a, r, WAIT_WORLD, MODEL_ORACLE, ORACLE_Q, 0, 0, 0)
        return
    _draft(j, a, r)


def _drafted(j, a, vq):
    """Whether ``a`` waits on a draft, and of verification ``vq`` if ``vq >= 0``."""
    bq = j.A[a, A.BLOCK_Q]
    return (j.A[a, A.STATUS] == BLOCKED and bq != -1 and j.Q[bq, Q.TAG] == DRAFT
            and (vq < 0 or j.Q[bq, Q.P0] == vq))


def on_answer(j, q):
    ss = j.ss
    a = j.Q[q, Q.AGENT]
    tag = j.Q[q, Q.TAG]
    if tag == DRAFT:
        t = j.Q[j.Q[q, Q.P0], Q.P0]
        if ss.s[a, X_FORCED] == F_TARGET:
            j.Q[j.Q[q, Q.P0], Q.P1] = 1
            on_decision(j, a)
            return
        if ss.s[a, X_KNOWN] == j.Q[q, Q.ROW]:
            _ref(j, a)
            return
        _run(j, a, t)
        return
    if tag == HOLD:
        _resume(j)
        return
    if tag == ORACLE_Q:
        ss.s[a, X_ORACLE] = j.Q[q, Q.ROW]
        on_decision(j, a)
        return
    if tag == TARGET_Q:
        if ss.g[G_HOLD] != -1:
            ss.s[a, X_FORCED] = F_REF
            ss.s[a, X_PARKED] = 1
            park(j, a)
        else:
            _ref(j, a)
        return
    n = ss.s[a, X_NOUT]
    for i in range(n):
        if ss.q[a, 0, i] == q:
            for k in range(i, n - 1):
                ss.q[a, 0, k] = ss.q[a, 0, k + 1]
            ss.s[a, X_NOUT] = n - 1
            break
    waited = ss.s[a, X_CAP] == q
    if waited:
        ss.s[a, X_CAP] = -1
    pt = j.A[a, A.PTYPE]
    if j.Q[q, Q.P1] == 0 and ss.g[M_VERIFY] == V_MOVING and pt != -1 and (j.sd.masks[0] >> pt) & 1:
        ss.q[a, 1, ss.s[a, X_NDEFER]] = q
        ss.s[a, X_NDEFER] += 1
        return
    if j.Q[q, Q.P1] == 0 and _verdict(j, a, q, waited):
        return
    if waited and j.A[a, A.STATUS] == ACTIVE and j.A[a, A.PTYPE] == -1:
        on_decision(j, a)


def _verdict(j, a, q, waited):
    """Act on verification ``q`` of agent ``a``; returns whether the agent has been dealt with
    (else, if it waited for ``q``, it decides)."""
    ss = j.ss
    row = j.Q[q, Q.ROW]
    if _drafted(j, a, q):
        ss.s[a, X_KNOWN] = row
        return True
    if j.Q[q, Q.P0] == j.Q[q, Q.ANSWER]:
        return False
    count(j, a, C.MISMATCHES)
    mode = ss.g[M_ROLLBACK]
    if mode == RB_JOINT:
        return _joint(j, a, q, waited)
    if mode == RB_AVAILABLE:
        return _available(j, a, q, waited)
    if j.A[a, A.PENDING] == row:
        if j.A[a, A.PTYPE] != -1 and not j.A[a, A.PRIGHT]:
            _switch(j, a)
            return True
        if waited:
            _ref(j, a)
            return True
        ss.s[a, X_KNOWN] = row
    return False


def _switch(j, a):
    """Roll back ``a``'s running plan: interrupt it, undo it for ``rollback_steps``, then run the
    pending reference plan."""
    interrupt(j, a)
    count(j, a, C.ROLLBACKS)
    if j.ski[K_ROLLBACK]:
        j.ss.s[a, X_FORCED] = F_REF
        idle(j, a, j.ski[K_ROLLBACK], True)
    else:
        _ref(j, a)


def _available(j, a, q, waited):
    """CoELA's rule (``MECHANICS.md`` 1.4): verified if a draft since matched; else a rollback if
    the target's plan is executable at the agent's current decision."""
    ss = j.ss
    ans = j.Q[q, Q.ANSWER]
    if executed_since(j, a, j.Q[q, Q.P2], ans):
        return False
    if _drafted(j, a, -1) and j.Q[j.Q[j.A[a, A.BLOCK_Q], Q.P0], Q.P0] == ans:
        return False
    r = j.A[a, A.PENDING]
    if not (j.ep.R[r, R.AVAIL] >> ans) & 1:
        return False
    for i in range(ss.s[a, X_NOUT]):
        if ss.q[a, 0, i] > q:
            j.Q[ss.q[a, 0, i], Q.P1] = 1
    row = j.Q[q, Q.ROW]
    if j.A[a, A.PTYPE] != -1:
        if r == row:
            _switch(j, a)
        else:
            interrupt(j, a)
            count(j, a, C.ROLLBACKS)
            _run(j, a, ans)
        return True
    count(j, a, C.ROLLBACKS)
    if waited:
        _run(j, a, ans)
        return True
    if r == row:
        ss.s[a, X_KNOWN] = row
    return False


def _undo(j, b, q):
    """Undo ``b``'s plans started after query ``q`` was issued, newest first; returns how many."""
    ss = j.ss
    n = ss.s[b, X_HN]
    k = n
    while k > 0 and ss.hist[b, k - 1, H_NQ] > q:
        k -= 1
    for i in range(n - 1, k - 1, -1):
        before = ss.hist[b, i, H_BEFORE]
        served = ss.hist[b, i, H_SERVED]
        ahead = ss.hist[b, i, H_AHEAD]
        if j.A[b, A.PTYPE] != -1 and j.A[b, A.N_EXEC] - 1 == ss.hist[b, i, H_EXEC]:
            interrupt(j, b)
        elif served >= 0:
            d = ss.hist[b, i, H_DUR]
            j.C[b, C.RIGHT_STEPS] -= d
            j.C[b, C.WRONG_STEPS] += d
            j.C[b, C.SUBGOALS] -= j.ep.R[served, R.SUBGOALS]
            if ahead:
                j.RD[served] = 0
                j.C[b, C.REORDERED] -= 1
        if not ahead:
            for row in range(before, served):
                if not j.RD[row]:
                    j.C[b, C.SKIPPED] -= 1
        j.A[b, A.PENDING] = before
    ss.s[b, X_HN] = k
    return n - k


def _joint(j, a, q, waited):
    """COMBO's and COHERENT's rollback (``MECHANICS.md`` 2.4, 3.4): every agent's plans since the
    step ``q`` was issued are undone, the environment pausing for the reverse steps."""
    ss = j.ss
    s0 = j.Q[q, Q.ISSUE_STEP]
    n_agents = j.A.shape[0]
    for b in range(n_agents):
        if j.A[b, A.STATUS] == DONE:
            continue
        k = ss.s[b, X_HN]
        while k > 0 and ss.hist[b, k - 1, H_NQ] > q:
            k -= 1
            if (j.sd.masks[1] >> j.EX[b, ss.hist[b, k, H_EXEC]]) & 1:
                for c in range(n_agents):
                    if j.A[c, A.STATUS] != DONE:
                        ss.s[c, X_FORCED] = F_TARGET
                return False
    count(j, a, C.ROLLBACKS)
    actions = 0
    for b in range(n_agents):
        if j.A[b, A.STATUS] == DONE:
            continue
        for i in range(ss.s[b, X_NOUT]):
            if ss.q[b, 0, i] > q or j.Q[ss.q[b, 0, i], Q.ISSUE_STEP] >= s0:
                j.Q[ss.q[b, 0, i], Q.P1] = 1
        stop = False
        if _drafted(j, b, -1):
            dq = j.A[b, A.BLOCK_Q]
            j.Q[dq, Q.CANCELLED] = 1
            j.Q[j.Q[dq, Q.P0], Q.P1] = 1
            unblock(j, b)
            stop = True
        running = j.A[b, A.PTYPE] != -1
        n = _undo(j, b, q)
        actions += n
        if n > 0 and (b == a or ss.g[M_REVERSE] == REV_STEPS):
            ss.s[b, X_FORCED] = F_NOW
        if stop or (running and j.A[b, A.PTYPE] == -1) or (b == a and waited):
            ss.s[b, X_PARKED] = 1
            park(j, b)
    steps = step_now(j) - s0 if ss.g[M_REVERSE] == REV_STEPS else actions
    cost = (max(steps, 0) + 1) * j.ep.I[EP_SPS]
    start = j.S[S.NOW]
    if ss.g[G_HOLD] != -1:
        j.Q[ss.g[G_HOLD], Q.CANCELLED] = 1
        if ss.g[G_HOLD_END] > start:
            start = ss.g[G_HOLD_END]
    else:
        hold_world(j, True)
    ss.g[G_HOLD_END] = start + cost
    ss.g[G_HOLD] = alarm(j, a, ss.g[G_HOLD_END] - j.S[S.NOW], HOLD)
    return True


def _resume(j):
    """A joint rollback's pause ends: the parked agents decide."""
    ss = j.ss
    ss.g[G_HOLD] = -1
    hold_world(j, False)
    for b in range(j.A.shape[0]):
        if ss.s[b, X_PARKED]:
            ss.s[b, X_PARKED] = 0
            wake(j, b, 0)


def on_timer(j, a, tag):
    pass


def on_plan_end(j, a, right):
    pass

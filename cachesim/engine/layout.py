"""The names of the replay kernel's arrays: columns of its state, counters and logs (the
episode's own arrays are named in :mod:`cachesim.episode_data`).

One table per array, shared by the kernel (:mod:`.loop`), the strategies and the metrics
(:mod:`cachesim.metrics`), so that a counter is named once.
"""

from __future__ import annotations

from enum import IntEnum

from cachesim.episode_data import MODEL_DRAFT_OWN, MODEL_ORACLE, MODEL_OWN

__all__ = ["MODEL_DRAFT_OWN", "MODEL_ORACLE", "MODEL_OWN"]

ACTIVE, BLOCKED, DONE = 0, 1, 2
"""An agent's status."""

PLAN_END, IDLE_END, TIMER = 0, 1, 2
"""Step-event kinds."""

WAIT_WORLD, WAIT_AGENT = 1, 2
"""How an agent waits for a query (``Q.BLOCKING``; 0: it does not): the environment pauses
meanwhile (with ``E.WORLD``), or runs on while the agent waits (its steps pass)."""

END_DONE, END_INTERRUPTED, END_BUDGET = 0, 1, 2
END_NAMES: tuple[str, ...] = ("completed", "interrupted", "budget")
"""How a plan of the plan log ended."""

K_RIGHT, K_WRONG, K_MISS, K_PREFETCH, K_DRAFT_RIGHT, K_DRAFT_WRONG, K_FREE, K_WAIT, K_ANSWER = range(9)
KIND_NAMES: tuple[str, ...] = ("hit_right", "hit_wrong", "miss", "prefetch", "draft_right", "draft_wrong", "no_call",
                               "wait", "llm_answer")
"""Kinds of the decision log. ``wait`` is not a decision: the agent waits for the LLM before it
can decide (speculation depth reached); the other kinds are decisions. ``llm_answer``: the plan
is an LLM answer that arrived earlier and was kept for this decision (neither a hit nor a miss)."""

BIG = 1 << 62
"""Stands for an unbounded range end."""


class S(IntEnum):
    """Scalars of one replay job (``S[...]``)."""

    NOW = 0
    RUNNING = 1
    ANCHOR_T = 2
    ANCHOR_S = 3
    PAUSED = 4
    SEQ = 5
    N_ACTIVE = 6
    N_BLOCKED = 7
    """Agents waiting with ``WAIT_WORLD``."""
    N_DONE = 8
    N_EV = 9
    N_PL = 10
    N_Q = 11
    HS_N = 12
    HW_N = 13
    ERR = 14
    ERRV = 15
    END_US = 16
    END_STEP = 17
    BY_BUDGET = 18
    N_EVENTS = 19
    LLM_FREE = 20
    """When the LLM is next free, with serial calls (``E.SERIAL``)."""
    BUDGET = 21
    """The step budget (the episode's, unless the strategy's ``begin`` sets another)."""
    STOP = 22
    """Set by a strategy (``loop.stop``): the episode ends at the current step, as by its budget."""
    TICK_A = 23
    """The agent whose tick comes first (-1: none)."""


N_S = len(S)


class A(IntEnum):
    """Per-agent engine state (``A[agent, ...]``)."""

    STATUS = 0
    PENDING = 1
    ROW_END = 2
    VER = 3
    PTYPE = 4
    PRIGHT = 5
    PSTART = 6
    PEND = 7
    BLOCK_US = 8
    BLOCK_Q = 9
    CUR_KIND = 10
    LAST_EV = 11
    N_EXEC = 12
    PROW = 13
    """The reference decision the running plan serves (``PRIGHT``); the pending one unless the
    plan serves a later decision out of order (``E.REORDER``)."""
    TICK = 14
    """The step of the agent's next tick (``loop.tick``), -1: none."""
    TICK_MUTE = 15
    """0, or the period of the agent's ticks while they do nothing (``loop.mute_ticks``)."""


N_A = len(A)


class C(IntEnum):
    """Per-agent counters (``C[agent, ...]``): what the metrics are computed from."""

    DECISIONS = 0
    RIGHT = 1
    WRONG = 2
    MISS = 3
    WAIT_US = 4
    MISS_WAIT_US = 5
    CALLS = 6
    RIGHT_STEPS = 7
    WRONG_STEPS = 8
    UNDO_STEPS = 9
    SUBGOALS = 10
    REPLACED = 11
    ENTRIES_MAX = 12
    ENTRIES = 13
    IN_TOK_TARGET = 14
    OUT_TOK_TARGET = 15
    IN_TOK_DRAFT = 16
    OUT_TOK_DRAFT = 17
    CONFIRMATIONS = 18
    CORRECTIONS = 19
    REPLACEMENTS = 20
    PREFETCH_STALE = 21
    PREFETCH_LATE = 22
    MISMATCHES = 23
    ROLLBACKS = 24
    ROWS_DONE = 25
    """Reference decisions the agent finished (set at the end)."""
    SKIPPED = 26
    """Unproductive reference decisions skipped by running the next productive plan early."""
    REORDERED = 27
    """Reference decisions served out of order, ahead of the pending one (``E.REORDER``)."""


N_C = len(C)

EXTRA_COUNTERS: tuple[str, ...] = (
    "confirmations", "corrections", "replacements", "prefetch_stale", "prefetch_late", "mismatches", "rollbacks",
    "skipped", "reordered",
)
"""Strategy counters reported as metric columns (0 where a strategy does not use them), in the
order of their :class:`C` columns."""


class Q(IntEnum):
    """An LLM query (``Q[query, ...]``). ``P0..P2`` belong to the strategy that issued it."""

    AGENT = 0
    ROW = 1
    MODEL = 2
    ANSWER = 3
    ISSUE_US = 4
    ISSUE_STEP = 5
    ARRIVE_US = 6
    BLOCKING = 7
    TAG = 8
    P0 = 9
    P1 = 10
    P2 = 11
    CANCELLED = 12


N_Q = len(Q)

MODEL_TARGET, MODEL_DRAFT = 0, 1
"""The two models a query may go to: the planner (target) model and the draft model; also
:data:`~cachesim.episode_data.MODEL_ORACLE` and :data:`~cachesim.episode_data.MODEL_OWN`, the
target answering one part of a row's calls, and :data:`~cachesim.episode_data.MODEL_DRAFT_OWN`,
the draft answering the agent's own part (:func:`cachesim.engine.loop.query_draft_part`)."""




class E(IntEnum):
    """Engine knobs of one lane (``eki[...]``)."""

    WORLD = 0
    UNDO = 1
    RECORD = 2
    MAX_EVENTS = 3
    SERIAL = 4
    """The episode's LLM calls are served one at a time, in the order they are issued."""
    SKIP = 5
    """A plan the reference did not choose may serve the agent's next productive decision."""
    REORDER = 6
    """A plan the reference did not choose may serve a later productive decision of the agent's
    current sub-goal, out of order."""


N_E = len(E)


class H(IntEnum):
    """Capacities of one job's buffers (``hint[...]``); a job that outgrows one is replayed again
    with every capacity doubled."""

    QUERIES = 0
    HEAP = 1
    EXEC = 2
    EVENTS = 3
    PLANS = 4
    POLICY = 5


N_H = len(H)

# errors (S.ERR): NEED means a buffer or a draw buffer ran out
E_OK, E_NEG_LAT, E_ALREADY_BLOCKED, E_MAX_EVENTS, E_ALL_WAIT, E_NOTHING_SCHEDULED, E_NEED = range(7)

EV_COLS = 8
"""Decision log columns: agent, row, kind, predicted type, step, wall us, cache entries, wait us."""
PL_COLS = 7
"""Plan log columns: agent, row, plan type (-1: undo), right, start, end, end reason."""

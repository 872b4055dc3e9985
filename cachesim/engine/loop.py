"""The replay: one event loop over arrays, and the actions strategies take through it.

This module is the single source of the model's clock, queries, plans and counters
(``docs/model.md`` states them in prose). It is written in the subset of Python that numba
compiles, as plain functions: :mod:`cachesim.engine.link` binds it to one strategy, one policy
and one delay model and compiles the result (or runs it as plain Python, the same code, for
debugging and for plug-ins that do not compile). The names ``S_*``, ``P_*`` and ``D_*`` below
are those late-bound hooks; here they are unbound.

Clocks. Environment steps are integers; wall-clock time is integer microseconds. While the
environment runs, step ``s`` begins at wall time ``anchor_t + (s - anchor_s) * sps``. It pauses
(no step passes, wall time goes on) when every agent with work left waits on the LLM, or, with
``world`` blocking, as soon as any agent waits with ``WAIT_WORLD``. Agents act on step boundaries.

Events. Step events ``(step, prio, seq, agent, kind, tag)`` (a plan or an idle period ends, a
strategy timer) and wall events ``(time_us, seq, query)`` (an LLM answer arrives). The next event
is the earlier of the two in wall time; at equal times answers come first. ``seq`` is one
per-job counter, so no two events tie. Besides the queue, each agent has at most one *tick*
(:func:`tick`, a periodic strategy's clock): a step event after every other of its step, ticks of
one step in agent order. A tick its strategy muted passes without a call (:func:`mute_ticks`).

A job is one episode replayed under one configuration (a lane); :func:`run_lanes` replays one
episode for many lanes, each exactly as if it were replayed alone.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.experimental import structref

from cachesim.draws import S_DURATIONS, S_STRATEGY, Draws, uniform
from cachesim.engine.borrow import register_borrowing
from cachesim.engine.heap import pop, push
from cachesim.engine.layout import (
    ACTIVE,
    BLOCKED,
    DONE,
    E_ALL_WAIT,
    E_ALREADY_BLOCKED,
    E_MAX_EVENTS,
    E_NEED,
    E_NEG_LAT,
    E_NOTHING_SCHEDULED,
    END_BUDGET,
    END_DONE,
    END_INTERRUPTED,
    EV_COLS,
    IDLE_END,
    K_MISS,
    K_RIGHT,
    K_WAIT,
    K_WRONG,
    MODEL_DRAFT_OWN,
    N_A,
    N_C,
    N_Q,
    N_S,
    PL_COLS,
    PLAN_END,
    TIMER,
    WAIT_WORLD,
    A,
    C,
    E,
    H,
    Q,
    S,
)
from cachesim.engine.refs import EpRef
from cachesim.episode_data import EP_BUDGET, EP_N_TYPES, EP_SPS, R

S_alloc = S_begin = S_on_decision = S_on_answer = S_on_timer = S_on_plan_end = None
P_alloc = P_context = P_executed = P_predict = P_confirm = P_correct = P_insert = P_size = P_error = None
D_alloc = D_sample = None

REFCOUNTED = ("new_buffers", "new_job", "run_lanes", "run_calls")
"""The functions here that allocate; the others are compiled without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

JOB_FIELDS = ("S", "A", "C", "HS", "HW", "Q", "EX", "EV", "PL", "tmp", "top", "RD", "ep", "eki", "dr",
              "ss", "sd", "ski", "skf", "ps", "pd", "pki", "pkf", "ds", "dki", "dkf")


@register_borrowing
class JobType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Job(structref.StructRefProxy):
    """One job's state and inputs, passed to every action and hook: a numba structure held by
    reference (passing it costs one pointer, where a tuple of its arrays would cost them all)."""


structref.define_proxy(Job, JobType, list(JOB_FIELDS))


class PyJob:
    """The job of the plain-Python kernel (:mod:`.link` puts it in place of :class:`Job`)."""

    __slots__ = JOB_FIELDS

    def __init__(self, *values):
        for name, v in zip(JOB_FIELDS, values, strict=True):
            setattr(self, name, v)



# ---- errors and clock ---------------------------------------------------------------------

def fail(j, code, value):
    """Record the first error of the job (the loop stops at the next event)."""
    if j.S[S.ERR] == 0:
        j.S[S.ERR] = code
        j.S[S.ERRV] = value


def need(j, what):
    fail(j, E_NEED, what)


def step_now(j):
    """The step boundary at or after the current wall time (where an action taken now starts)."""
    s = j.S
    if s[S.RUNNING]:
        return s[S.ANCHOR_S] - ((s[S.ANCHOR_T] - s[S.NOW]) // j.ep.I[EP_SPS])
    return s[S.PAUSED]


def update_running(j):
    s = j.S
    run = 1 if (s[S.N_ACTIVE] > 0 and not (j.eki[E.WORLD] and s[S.N_BLOCKED] > 0)) else 0
    if run == s[S.RUNNING]:
        return
    if run:
        s[S.ANCHOR_T] = s[S.NOW]
        s[S.ANCHOR_S] = s[S.PAUSED]
    else:
        s[S.PAUSED] = s[S.ANCHOR_S] - ((s[S.ANCHOR_T] - s[S.NOW]) // j.ep.I[EP_SPS])
    s[S.RUNNING] = run


def push_step(j, step, prio, a, kind, tag):
    j.S[S.SEQ] += 1
    t = j.tmp
    t[0] = step
    t[1] = prio
    t[2] = j.S[S.SEQ]
    t[3] = a
    t[4] = kind
    t[5] = tag
    if not push(j.HS, j.S, S.HS_N, 3, t):
        need(j, H.HEAP)


def log_plan(j, a, start, end, why):
    if not j.eki[E.RECORD]:
        return
    n = j.S[S.N_PL]
    if n >= j.PL.shape[0]:
        need(j, H.PLANS)
        return
    j.PL[n, 0] = a
    j.PL[n, 1] = j.A[a, A.PROW] if j.A[a, A.PRIGHT] else j.A[a, A.PENDING]
    j.PL[n, 2] = j.A[a, A.PTYPE]
    j.PL[n, 3] = j.A[a, A.PRIGHT]
    j.PL[n, 4] = start
    j.PL[n, 5] = end
    j.PL[n, 6] = why
    j.S[S.N_PL] = n + 1


# ---- actions for strategies -------------------------------------------------------------

def _start_plan(j, a, t, right, duration, row):
    s = step_now(j)
    j.A[a, A.PTYPE] = t
    unmute_ticks(j, a)
    j.A[a, A.PRIGHT] = right
    j.A[a, A.PROW] = row
    j.A[a, A.PSTART] = s
    j.A[a, A.PEND] = s + duration
    n = j.A[a, A.N_EXEC]
    if n >= j.EX.shape[1]:
        need(j, H.EXEC)
        return
    j.EX[a, n] = t
    j.A[a, A.N_EXEC] = n + 1
    push_step(j, s + duration, 1, a, PLAN_END, j.A[a, A.VER])


def run_reference(j, a):
    """Start agent ``a``'s pending reference plan (a right plan) now, for its recorded duration."""
    r = j.A[a, A.PENDING]
    _start_plan(j, a, j.ep.R[r, R.PTYPE], 1, j.ep.R[r, R.DUR], r)


def run_wrong(j, a, t, duration):
    """Start a wrong plan of type ``t`` now; ``duration`` < 0 draws it from the episode's
    durations of that type. Returns the duration in steps."""
    if duration < 0:
        lo = j.ep.TD_OFF[t]
        nd = j.ep.TD_OFF[t + 1] - lo
        duration = j.ep.TD_VAL[lo + np.int64(uniform(j.dr, S_DURATIONS) * nd)]
    if duration < 1:
        duration = 1
    _start_plan(j, a, t, 0, duration, -1)
    return duration


def serves(j, a, t):
    """The reference decision a plan of type ``t`` started now serves: the pending one if ``t``
    is its plan; else, with ``E.SKIP``, the agent's next productive decision if every decision
    before it is unproductive and ``t`` is its plan (running it skips them); else, with
    ``E.REORDER``, if ``t`` is executable at the pending decision, the first productive decision
    of type ``t`` not yet served before the agent's next sub-goal (``R.SEG_END``; none if the
    pending decision earns one itself): served out of order (:func:`out_of_order`); else -1 (a
    wrong plan)."""
    r = j.A[a, A.PENDING]
    R_ = j.ep.R
    if t == R_[r, R.PTYPE]:
        return r
    end = j.A[a, A.ROW_END]
    if j.eki[E.SKIP]:
        nxt = next_open(j, a, r)
        if nxt > r and nxt < end and R_[nxt, R.PTYPE] == t:
            return nxt
    if j.eki[E.REORDER] and (R_[r, R.AVAIL] >> t) & 1:
        for k in range(r + 1, R_[r, R.SEG_END]):
            if R_[k, R.PTYPE] == t and R_[k, R.NEXT_PRODUCTIVE] == k and not j.RD[k]:
                return k
    return -1


def next_open(j, a, r):
    """The agent's first productive decision at or after ``r`` not yet served out of order (its
    ``ROW_END`` if none)."""
    end = j.A[a, A.ROW_END]
    k = j.ep.R[r, R.NEXT_PRODUCTIVE]
    while k < end and j.RD[k]:
        k = j.ep.R[k + 1, R.NEXT_PRODUCTIVE] if k + 1 < end else end
    return k


def out_of_order(j, a, row):
    """Whether ``row`` (:func:`serves`) is served ahead of the agent's pending decision, which
    stays pending (rather than skipping the unproductive decisions before it)."""
    return row > next_open(j, a, j.A[a, A.PENDING])


def run_served(j, a, row):
    """Start the reference plan of ``row`` (:func:`serves`): out of order, or skipping the
    agent's unproductive decisions before it."""
    if out_of_order(j, a, row):
        _start_plan(j, a, j.ep.R[row, R.PTYPE], 1, j.ep.R[row, R.DUR], row)
        return
    r = j.A[a, A.PENDING]
    for k in range(r, row):
        if not j.RD[k]:
            j.C[a, C.SKIPPED] += 1
    j.A[a, A.PENDING] = row
    run_reference(j, a)


def block(j, a, q):
    if j.A[a, A.STATUS] == BLOCKED:
        fail(j, E_ALREADY_BLOCKED, a)
        return
    j.A[a, A.STATUS] = BLOCKED
    unmute_ticks(j, a)
    j.S[S.N_ACTIVE] -= 1
    if j.Q[q, Q.BLOCKING] == WAIT_WORLD:
        j.S[S.N_BLOCKED] += 1
    j.A[a, A.BLOCK_US] = j.S[S.NOW]
    j.A[a, A.BLOCK_Q] = q
    update_running(j)


def _schedule_answer(j, q):
    """Put query ``q``'s arrival on the wall-event heap; False if it is full."""
    j.S[S.SEQ] += 1
    t = j.tmp
    t[0] = j.Q[q, Q.ARRIVE_US]
    t[1] = j.S[S.SEQ]
    t[2] = q
    if not push(j.HW, j.S, S.HW_N, 2, t):
        need(j, H.HEAP)
        return False
    return True


def query(j, a, row, blocking, model, tag, p0, p1, p2):
    """Issue an LLM query about reference decision ``row`` to ``model`` (MODEL_TARGET or
    MODEL_DRAFT; MODEL_ORACLE or MODEL_OWN: the target, about that part of the row's calls); its
    tokens and calls are charged now. ``blocking``: 0, ``a`` goes on;
    ``WAIT_WORLD``, ``a`` waits for it and, with ``E.WORLD``, the environment pauses meanwhile;
    ``WAIT_AGENT``, ``a`` waits while the environment runs on (its steps pass). With serial
    calls the query is served once the previous one has been answered. Returns the query id
    (-1 on error)."""
    lat = D_sample(j.ds, j.dki, j.dkf, j.dr, j.ep, j.S[S.NOW], a, row, model)
    if lat < 0:
        fail(j, E_NEG_LAT, lat)
        return -1
    mc = model if model < 2 else 0
    j.C[a, C.IN_TOK_TARGET + 2 * mc] += j.ep.TOK[row, model, 0]
    j.C[a, C.OUT_TOK_TARGET + 2 * mc] += j.ep.TOK[row, model, 1]
    j.C[a, C.CALLS] += j.ep.TOK[row, model, 2]
    q = j.S[S.N_Q]
    if q >= j.Q.shape[0]:
        need(j, H.QUERIES)
        return -1
    j.S[S.N_Q] = q + 1
    j.Q[q, Q.AGENT] = a
    j.Q[q, Q.ROW] = row
    j.Q[q, Q.MODEL] = model
    j.Q[q, Q.ANSWER] = j.ep.R[row, R.PTYPE]
    j.Q[q, Q.ISSUE_US] = j.S[S.NOW]
    j.Q[q, Q.ISSUE_STEP] = step_now(j)
    arrive = j.S[S.NOW] + lat
    if j.eki[E.SERIAL]:
        if j.S[S.LLM_FREE] > j.S[S.NOW]:
            arrive = j.S[S.LLM_FREE] + lat
        j.S[S.LLM_FREE] = arrive
    j.Q[q, Q.ARRIVE_US] = arrive
    j.Q[q, Q.BLOCKING] = blocking
    j.Q[q, Q.TAG] = tag
    j.Q[q, Q.P0] = p0
    j.Q[q, Q.P1] = p1
    j.Q[q, Q.P2] = p2
    j.Q[q, Q.CANCELLED] = 0
    if not _schedule_answer(j, q):
        return -1
    if blocking:
        block(j, a, q)
    return q


def query_draft_part(j, a, row, blocking, tag, p0, p1, p2):
    """:func:`query` to the draft model about the agent's own part of ``row``'s calls
    (``MODEL_DRAFT_OWN``: without a central oracle's), its tokens charged to the draft."""
    q = query(j, a, row, blocking, MODEL_DRAFT_OWN, tag, p0, p1, p2)
    if q >= 0:
        for k in range(2):
            v = j.ep.TOK[row, MODEL_DRAFT_OWN, k]
            j.C[a, C.IN_TOK_TARGET + k] -= v
            j.C[a, C.IN_TOK_DRAFT + k] += v
    return q


def alarm(j, a, us, tag):
    """A wall-clock event for the strategy: its ``on_answer`` gets query ``q`` (returned; -1 on
    error), tagged ``tag``, ``us`` microseconds from now. A query of no model: no tokens, no
    call, not served by the LLM (with serial calls it does not wait for it); ``a`` goes on."""
    q = j.S[S.N_Q]
    if q >= j.Q.shape[0]:
        need(j, H.QUERIES)
        return -1
    j.S[S.N_Q] = q + 1
    for c in range(N_Q):
        j.Q[q, c] = 0
    j.Q[q, Q.AGENT] = a
    j.Q[q, Q.ROW] = j.A[a, A.PENDING]
    j.Q[q, Q.MODEL] = -1
    j.Q[q, Q.ANSWER] = -1
    j.Q[q, Q.ISSUE_US] = j.S[S.NOW]
    j.Q[q, Q.ISSUE_STEP] = step_now(j)
    j.Q[q, Q.ARRIVE_US] = j.S[S.NOW] + us
    j.Q[q, Q.TAG] = tag
    if not _schedule_answer(j, q):
        return -1
    return q


def hold_world(j, on):
    """``on``: the environment pauses (no step passes) until ``hold_world(j, False)``, whoever
    acts, as if one more agent waited with ``WAIT_WORLD`` (so only with ``E.WORLD``): wall time
    spent outside the step budget (a rollback's reverse steps)."""
    j.S[S.N_BLOCKED] += 1 if on else -1
    update_running(j)


def run_reference_instantly(j, a):
    """Start ``a``'s pending reference plan now and end it at this step boundary, in no step:
    its step ran outside the step budget (a rollback's extra environment step)."""
    r = j.A[a, A.PENDING]
    _start_plan(j, a, j.ep.R[r, R.PTYPE], 1, 0, r)


def wait_for(j, a, q, how):
    """Make agent ``a`` wait for query ``q``, already in flight (no new tokens); ``how`` is
    ``WAIT_WORLD`` or ``WAIT_AGENT`` (see :func:`query`)."""
    j.Q[q, Q.BLOCKING] = how
    block(j, a, q)


def interrupt(j, a):
    """Stop ``a``'s running plan at the current step boundary; its steps are wasted (a right
    plan's too: its reference decision stays pending). Returns the steps it ran."""
    s = step_now(j)
    ran = s - j.A[a, A.PSTART]
    if ran < 0:
        ran = 0
    j.A[a, A.VER] += 1
    j.C[a, C.WRONG_STEPS] += ran
    log_plan(j, a, j.A[a, A.PSTART], s, END_INTERRUPTED)
    j.A[a, A.PTYPE] = -1
    unmute_ticks(j, a)
    j.C[a, C.REPLACED] += 1
    return ran


def idle(j, a, steps, undo):
    """Agent ``a`` acts without a plan (``undo``: undoes one, wasted steps) for ``steps`` steps,
    then decides."""
    s = step_now(j)
    if undo:
        j.C[a, C.UNDO_STEPS] += steps
        j.C[a, C.WRONG_STEPS] += steps
        if j.eki[E.RECORD]:
            n = j.S[S.N_PL]
            if n >= j.PL.shape[0]:
                need(j, H.PLANS)
            else:
                j.PL[n, 0] = a
                j.PL[n, 1] = j.A[a, A.PENDING]
                j.PL[n, 2] = -1
                j.PL[n, 3] = 0
                j.PL[n, 4] = s
                j.PL[n, 5] = s + steps
                j.PL[n, 6] = END_DONE
                j.S[S.N_PL] = n + 1
    push_step(j, s + steps, 1, a, IDLE_END, j.A[a, A.VER])


def park(j, a):
    """Agent ``a`` waits, for no query, until the strategy calls :func:`wake`; the environment
    runs on while another agent acts."""
    if j.A[a, A.STATUS] == BLOCKED:
        fail(j, E_ALREADY_BLOCKED, a)
        return
    j.A[a, A.STATUS] = BLOCKED
    unmute_ticks(j, a)
    j.S[S.N_ACTIVE] -= 1
    j.A[a, A.BLOCK_US] = j.S[S.NOW]
    j.A[a, A.BLOCK_Q] = -1
    update_running(j)


def unblock(j, a):
    """Agent ``a`` stops waiting; its wait is counted."""
    q = j.A[a, A.BLOCK_Q]
    if q >= 0 and j.Q[q, Q.BLOCKING] == WAIT_WORLD:
        j.S[S.N_BLOCKED] -= 1
    j.A[a, A.BLOCK_Q] = -1
    j.A[a, A.STATUS] = ACTIVE
    unmute_ticks(j, a)
    j.S[S.N_ACTIVE] += 1
    w = j.S[S.NOW] - j.A[a, A.BLOCK_US]
    j.C[a, C.WAIT_US] += w
    if j.A[a, A.CUR_KIND] == K_MISS:
        j.C[a, C.MISS_WAIT_US] += w
    if j.eki[E.RECORD] and j.A[a, A.LAST_EV] >= 0:
        j.EV[j.A[a, A.LAST_EV], 7] += w
    update_running(j)


def wake(j, a, after):
    """End agent ``a``'s wait (a :func:`park`, or a wait for a query, whose answer then comes to
    the strategy without waking it) and let it decide ``after`` steps from the next step
    boundary."""
    if j.A[a, A.STATUS] != BLOCKED:
        return
    q = j.A[a, A.BLOCK_Q]
    unblock(j, a)
    if q >= 0:
        j.Q[q, Q.BLOCKING] = 0
    push_step(j, step_now(j) + after, 1, a, IDLE_END, j.A[a, A.VER])


def stop(j):
    """End the episode at the current step boundary, as a spent budget does (a strategy whose
    loop counts its budget otherwise, e.g. in oracle responses, sets ``S[BUDGET]`` out of reach
    in ``begin`` and stops the episode itself)."""
    j.S[S.STOP] = 1


def timer(j, a, step, tag):
    """Call the strategy's ``on_timer(a, tag)`` at step boundary ``step``."""
    push_step(j, step, 2, a, TIMER, tag)


def _first_tick(j):
    best = -1
    for a in range(j.A.shape[0]):
        t = j.A[a, A.TICK]
        if t != -1 and (best == -1 or t < j.A[best, A.TICK]):
            best = a
    j.S[S.TICK_A] = best


def tick(j, a, step):
    """Call the strategy's ``on_timer(a, 0)`` at step boundary ``step``, as agent ``a``'s *tick*
    (in place of the one it had): ticks come after every other event of their step, and ticks
    of one step in the order of their agents. They are kept beside the event queue, one per
    agent, so a strategy that ticks at a fixed period pays no queue operation for them."""
    j.A[a, A.TICK] = step
    unmute_ticks(j, a)
    _first_tick(j)


def mute_ticks(j, a, period):
    """Until ``unmute_ticks`` or ``tick``, or until the engine changes agent ``a``'s state (a plan
    starts or ends, its pending decision moves, it blocks, unblocks or finishes), ``a``'s ticks do
    nothing: each passes as if its ``on_timer`` had only scheduled the next one ``period`` steps
    on (the loop passes those that come before any other event at once). For a strategy whose
    tick, given that state, does nothing until it says otherwise."""
    j.A[a, A.TICK_MUTE] = period


def unmute_ticks(j, a):
    """Agent ``a``'s ticks call its strategy again."""
    j.A[a, A.TICK_MUTE] = 0


def _pass_tick(j, a, budget):
    """Agent ``a``'s tick has come (at ``S[NOW]``). A muted tick passes, and with it every muted
    tick, of any agent, that comes before the next other event (one in the queue, an answer, an
    unmuted tick, the end of the budget)."""
    s = j.S
    p = j.A[a, A.TICK_MUTE]
    if j.A[a, A.STATUS] == DONE or p == 0:
        j.A[a, A.TICK] = -1
        _first_tick(j)
        if j.A[a, A.STATUS] != DONE:
            S_on_timer(j, a, 0)
        return
    j.A[a, A.TICK] += p
    if s[S.RUNNING]:
        sps = j.ep.I[EP_SPS]
        lim = budget
        if s[S.HS_N] > 0 and j.HS[0, 0] - 1 < lim:
            lim = j.HS[0, 0] - 1
        if s[S.HW_N] > 0:
            w = s[S.ANCHOR_S] + (j.HW[0, 0] - s[S.ANCHOR_T] - 1) // sps
            if w < lim:
                lim = w
        n = j.A.shape[0]
        last = -1
        for b in range(n):
            pb = j.A[b, A.TICK_MUTE]
            tb = j.A[b, A.TICK]
            if tb == -1 or pb == 0 or j.A[b, A.STATUS] == DONE:
                continue
            m = lim
            for c in range(n):
                u = j.A[c, A.TICK]
                if c == b or u == -1 or (j.A[c, A.TICK_MUTE] != 0 and j.A[c, A.STATUS] != DONE):
                    continue
                bound = u if b < c else u - 1
                if bound < m:
                    m = bound
            if tb <= m:
                k = (m - tb) // pb
                j.A[b, A.TICK] = tb + (k + 1) * pb
                if tb + k * pb > last:
                    last = tb + k * pb
        if last != -1:
            s[S.NOW] = s[S.ANCHOR_T] + (last - s[S.ANCHOR_S]) * sps
    _first_tick(j)


def log_decision(j, a, kind, predicted):
    """Count one decision of ``a`` (``K_WAIT``: a wait, not a decision) and log it."""
    if kind != K_WAIT:
        j.C[a, C.DECISIONS] += 1
    if kind == K_RIGHT:
        j.C[a, C.RIGHT] += 1
    elif kind == K_WRONG:
        j.C[a, C.WRONG] += 1
    elif kind == K_MISS:
        j.C[a, C.MISS] += 1
    j.A[a, A.CUR_KIND] = kind
    n = P_size(j.ps, a)
    if n > j.C[a, C.ENTRIES_MAX]:
        j.C[a, C.ENTRIES_MAX] = n
    if j.eki[E.RECORD]:
        i = j.S[S.N_EV]
        if i >= j.EV.shape[0]:
            need(j, H.EVENTS)
            return
        j.A[a, A.LAST_EV] = i
        j.EV[i, 0] = a
        j.EV[i, 1] = j.A[a, A.PENDING]
        j.EV[i, 2] = kind
        j.EV[i, 3] = predicted
        j.EV[i, 4] = step_now(j)
        j.EV[i, 5] = j.S[S.NOW]
        j.EV[i, 6] = n
        j.EV[i, 7] = 0
        j.S[S.N_EV] = i + 1


def random_type(j, mask):
    """A plan type drawn uniformly from the bit mask ``mask`` (the strategy's stream); -1 if
    it is empty."""
    n = 0
    for t in range(j.ep.I[EP_N_TYPES]):
        if (mask >> t) & 1:
            n += 1
    if n == 0:
        return -1
    k = np.int64(uniform(j.dr, S_STRATEGY) * n)
    for t in range(j.ep.I[EP_N_TYPES]):
        if (mask >> t) & 1:
            if k == 0:
                return t
            k -= 1
    return -1


def count(j, a, counter):
    j.C[a, counter] += 1


def executed_since(j, a, pos, t):
    """Whether ``a`` started a plan of type ``t`` at or after its ``pos``-th plan."""
    for i in range(pos, j.A[a, A.N_EXEC]):
        if j.EX[a, i] == t:
            return True
    return False


# ---- the loop ---------------------------------------------------------------------------

def finish_agent(j, a):
    if j.A[a, A.STATUS] == ACTIVE:
        j.S[S.N_ACTIVE] -= 1
    elif j.A[a, A.STATUS] == BLOCKED and j.A[a, A.BLOCK_Q] >= 0 and j.Q[j.A[a, A.BLOCK_Q], Q.BLOCKING] == WAIT_WORLD:
        j.S[S.N_BLOCKED] -= 1
    j.A[a, A.STATUS] = DONE
    unmute_ticks(j, a)
    j.S[S.N_DONE] += 1
    update_running(j)


def decide(j, a):
    """Agent ``a`` decides its next plan, unless its rows are done or the step budget is spent
    (at step ``S[BUDGET]`` the episode is over: no plan starts there)."""
    if j.A[a, A.PENDING] >= j.A[a, A.ROW_END]:
        finish_agent(j, a)
        return
    if step_now(j) >= j.S[S.BUDGET]:
        j.S[S.BY_BUDGET] = 1
        finish_agent(j, a)
        return
    S_on_decision(j, a)


def plan_end(j, a):
    right = j.A[a, A.PRIGHT]
    start = j.A[a, A.PSTART]
    end = j.A[a, A.PEND]
    log_plan(j, a, start, end, END_DONE)
    j.A[a, A.PTYPE] = -1
    unmute_ticks(j, a)
    if right and j.A[a, A.PROW] != j.A[a, A.PENDING]:
        j.C[a, C.RIGHT_STEPS] += end - start
        j.RD[j.A[a, A.PROW]] = 1
        j.C[a, C.REORDERED] += 1
        S_on_plan_end(j, a, True)
    elif right:
        r = j.A[a, A.PENDING]
        j.C[a, C.RIGHT_STEPS] += end - start
        j.C[a, C.SUBGOALS] += j.ep.R[r, R.SUBGOALS]
        r += 1
        while r < j.A[a, A.ROW_END] and j.RD[r]:
            r += 1
        j.A[a, A.PENDING] = r
        S_on_plan_end(j, a, True)
        if r >= j.A[a, A.ROW_END]:
            finish_agent(j, a)
            return
        g = j.ep.R[r, R.GAP]
        if g > 0:
            idle(j, a, g, False)
            return
    else:
        j.C[a, C.WRONG_STEPS] += end - start
        S_on_plan_end(j, a, False)
        u = j.eki[E.UNDO]
        if u > 0:
            idle(j, a, u, True)
            return
    decide(j, a)


def end_by_budget(j, b):
    """The episode ends at step ``b`` without every agent done (its budget ran out)."""
    s = j.S
    s[S.BY_BUDGET] = 1
    s[S.END_US] = s[S.NOW]
    s[S.END_STEP] = b
    for a in range(j.A.shape[0]):
        if j.A[a, A.STATUS] == BLOCKED:
            j.C[a, C.WAIT_US] += s[S.NOW] - j.A[a, A.BLOCK_US]
        if j.A[a, A.STATUS] == DONE or j.A[a, A.PTYPE] == -1:
            continue
        ran = b - j.A[a, A.PSTART]
        if ran < 0:
            ran = 0
        if j.A[a, A.PRIGHT]:
            j.C[a, C.RIGHT_STEPS] += ran
        else:
            j.C[a, C.WRONG_STEPS] += ran
        log_plan(j, a, j.A[a, A.PSTART], b, END_BUDGET)


def answer_arrives(j, q):
    a = j.Q[q, Q.AGENT]
    if j.Q[q, Q.BLOCKING] and j.A[a, A.BLOCK_Q] == q:
        unblock(j, a)
    S_on_answer(j, q)


def run_job(j):
    """Replay the episode to its end (every agent done, or the step budget reached); stops
    early on an error (``S[ERR]``)."""
    s = j.S
    ep = j.ep
    n_agents = j.A.shape[0]
    sps = ep.I[EP_SPS]
    S_begin(j)
    budget = s[S.BUDGET]
    for a in range(n_agents):
        if j.A[a, A.PENDING] >= j.A[a, A.ROW_END]:
            finish_agent(j, a)
    for a in range(n_agents):
        if j.A[a, A.STATUS] == DONE:
            continue
        g = ep.R[j.A[a, A.PENDING], R.GAP]
        if g > 0:
            idle(j, a, g, False)
        else:
            decide(j, a)
    ev = j.top
    max_events = j.eki[E.MAX_EVENTS]
    HS = j.HS
    HW = j.HW
    while s[S.N_DONE] < n_agents:
        if s[S.STOP]:
            end_by_budget(j, step_now(j))
            return
        if s[S.ERR] != 0 or P_error(j.ps) != 0 or j.dr.need[0] != 0:
            if s[S.ERR] == 0:
                need(j, H.POLICY)
            return
        s[S.N_EVENTS] += 1
        if s[S.N_EVENTS] > max_events:
            fail(j, E_MAX_EVENTS, max_events)
            return
        have_step = False
        t_step = 0
        ta = s[S.TICK_A]
        from_tick = ta != -1 and (s[S.HS_N] == 0 or j.A[ta, A.TICK] < HS[0, 0])
        scheduled = from_tick or s[S.HS_N] > 0
        s_next = j.A[ta, A.TICK] if from_tick else (HS[0, 0] if s[S.HS_N] > 0 else 0)
        if s[S.RUNNING] and scheduled:
            if s_next > budget:
                t_budget = s[S.ANCHOR_T] + (budget - s[S.ANCHOR_S]) * sps
                if s[S.HW_N] == 0 or HW[0, 0] > t_budget:
                    s[S.NOW] = t_budget
                    end_by_budget(j, budget)
                    return
            else:
                have_step = True
                t_step = s[S.ANCHOR_T] + (s_next - s[S.ANCHOR_S]) * sps
        elif scheduled and s_next <= s[S.PAUSED]:
            have_step = True
            t_step = s[S.NOW]
        if s[S.HW_N] > 0 and (not have_step or HW[0, 0] <= t_step):
            pop(HW, s, S.HW_N, 2, ev)
            s[S.NOW] = ev[0]
            q = ev[2]
            if j.Q[q, Q.CANCELLED]:
                continue
            answer_arrives(j, q)
            continue
        if not have_step:
            if not s[S.RUNNING] and s[S.HW_N] == 0:
                fail(j, E_ALL_WAIT, 0)
                return
            if s[S.RUNNING] and not scheduled:
                fail(j, E_NOTHING_SCHEDULED, 0)
                return
            continue
        s[S.NOW] = t_step
        if from_tick:
            _pass_tick(j, ta, budget)
            continue
        pop(HS, s, S.HS_N, 3, ev)
        a = ev[3]
        kind = ev[4]
        tag = ev[5]
        if kind == TIMER:
            if j.A[a, A.STATUS] != DONE:
                S_on_timer(j, a, tag)
            continue
        if tag != j.A[a, A.VER]:
            continue
        if kind == PLAN_END:
            plan_end(j, a)
        else:
            decide(j, a)
    s[S.END_US] = s[S.NOW]
    s[S.END_STEP] = step_now(j)


def new_buffers(n_agents, HINT, EKI):
    """The heaps, queries, plan history and logs of every lane of one call, each as large as
    the largest lane's ``HINT`` asks: :func:`new_job` gives each lane views of them, so that
    lanes run one after another in the same memory (allocating them per lane was a sixth of
    the kernel's time in a sweep)."""
    mx = np.zeros(HINT.shape[1], dtype=np.int64)
    record = False
    for lane in range(HINT.shape[0]):
        for h in range(HINT.shape[1]):
            if HINT[lane, h] > mx[h]:
                mx[h] = HINT[lane, h]
        if EKI[lane, E.RECORD]:
            record = True
    return (np.empty((mx[H.HEAP], 6), dtype=np.int64), np.empty((mx[H.QUERIES], 3), dtype=np.int64),
            np.empty((mx[H.QUERIES], N_Q), dtype=np.int64), np.empty(n_agents * mx[H.EXEC], dtype=np.int64),
            np.empty((mx[H.EVENTS] if record else 0, EV_COLS), dtype=np.int64),
            np.empty((mx[H.PLANS] if record else 0, PL_COLS), dtype=np.int64))


def new_job(ep, eki, hint, U, Z, sd, ski, skf, pd, pki, pkf, dki, dkf, bufs):
    """A job at the start of the episode, its buffers views of ``bufs`` (:func:`new_buffers`)
    sized by ``hint``. The heaps, queries, plan history and logs are not zeroed (zeroing them was
    a third of a short episode's replay): a row is read only below its buffer's count, and every
    row is written in full when counted, so a buffer a lane before left behind is as good as new."""
    n_agents = ep.AG.shape[0]
    st = np.zeros(N_S, dtype=np.int64)
    ag = np.zeros((n_agents, N_A), dtype=np.int64)
    for a in range(n_agents):
        ag[a, A.PENDING] = ep.AG[a, 0]
        ag[a, A.ROW_END] = ep.AG[a, 1]
        ag[a, A.PTYPE] = -1
        ag[a, A.BLOCK_Q] = -1
        ag[a, A.CUR_KIND] = -1
        ag[a, A.LAST_EV] = -1
        ag[a, A.TICK] = -1
    st[S.N_ACTIVE] = n_agents
    st[S.RUNNING] = 1
    st[S.TICK_A] = -1
    st[S.BUDGET] = ep.I[EP_BUDGET]
    counters = np.zeros((n_agents, N_C), dtype=np.int64)
    hs = bufs[0][:hint[H.HEAP]]
    hw = bufs[1][:hint[H.QUERIES]]
    qs = bufs[2][:hint[H.QUERIES]]
    ex = bufs[3][:n_agents * hint[H.EXEC]].reshape((n_agents, hint[H.EXEC]))
    evs = bufs[4][:hint[H.EVENTS] if eki[E.RECORD] else 0]
    pls = bufs[5][:hint[H.PLANS] if eki[E.RECORD] else 0]
    dr = Draws(U, Z, np.zeros(U.shape[0] + 1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    ss = S_alloc(sd, ski, skf, n_agents)
    ps = P_alloc(pd, pki, pkf, n_agents, hint[H.POLICY])
    ds = D_alloc(dki, dkf, n_agents)
    return Job(st, ag, counters, hs, hw, qs, ex, evs, pls, np.zeros(8, dtype=np.int64), np.zeros(6, dtype=np.int64),
               np.zeros(ep.R.shape[0], dtype=np.int8),
               ep, eki, dr,
               ss, sd, ski, skf, ps, pd, pki, pkf, ds, dki, dkf)


def run_lanes(ep, sd, pd, EKI, SKI, SKF, PKI, PKF, DKI, DKF, U, Z, seed_of, HINT,
              OUT_S, OUT_C, OUT_EV, OUT_PL):
    """Replay one episode once per lane: lane ``l`` has engine knobs ``EKI[l]``, strategy,
    policy and delay knobs ``SKI[l]``/``SKF[l]``..., draws ``U[seed_of[l]]``/``Z[seed_of[l]]``
    and buffer capacities ``HINT[l]``. Writes each lane's scalars, counters (``ENTRIES``: the
    cache size at the end) and logs into ``OUT_*[l]``. The episode is held by reference
    (:mod:`.refs`)."""
    ep = EpRef(ep.R, ep.TOK, ep.AG, ep.TD_OFF, ep.TD_VAL, ep.CALL_LAT, ep.OUTPC, ep.I, ep.F)
    bufs = new_buffers(ep.AG.shape[0], HINT, EKI)
    for lane in range(EKI.shape[0]):
        j = new_job(ep, EKI[lane], HINT[lane], U[seed_of[lane]], Z[seed_of[lane]], sd, SKI[lane], SKF[lane],
                    pd, PKI[lane], PKF[lane], DKI[lane], DKF[lane], bufs)
        run_job(j)
        if j.S[S.ERR] == 0 and (P_error(j.ps) != 0 or j.dr.need[0] != 0):
            need(j, H.POLICY)
        for a in range(j.A.shape[0]):
            n = P_size(j.ps, a)
            j.C[a, C.ENTRIES] = n
            j.C[a, C.ROWS_DONE] = j.A[a, A.PENDING] - ep.AG[a, 0]
            if n > j.C[a, C.ENTRIES_MAX]:
                j.C[a, C.ENTRIES_MAX] = n
        OUT_S[lane, :] = j.S
        OUT_C[lane, :j.C.shape[0], :] = j.C
        n_ev = min(j.S[S.N_EV], OUT_EV.shape[1])
        OUT_EV[lane, :n_ev, :] = j.EV[:n_ev]
        n_pl = min(j.S[S.N_PL], OUT_PL.shape[1])
        OUT_PL[lane, :n_pl, :] = j.PL[:n_pl]


def run_calls(calls, OUT_S, OUT_C, OUT_EV, OUT_PL, OFF):
    """Run :func:`run_lanes` once per prepared call of ``calls`` (a list of its arguments up to
    ``HINT``: one episode and its lanes each), in one kernel call for many episodes. The outputs
    are stacked: call ``k`` with ``n`` lanes of ``n_ag`` agents writes its scalars into rows
    ``OFF[k, 0]:+n`` of ``OUT_S``, its counters into rows ``OFF[k, 1]:+n*n_ag`` of ``OUT_C``,
    its logs into rows ``OFF[k, 2]:+n*OFF[k, 5]`` of ``OUT_EV`` and ``OFF[k, 3]:+n*OFF[k, 6]``
    of ``OUT_PL`` (``OFF[k, 4]``: ``n_ag``; ``OFF[k, 5:7]``: the log capacities per lane)."""
    for k in range(len(calls)):
        ep, sd, pd, EKI, SKI, SKF, PKI, PKF, DKI, DKF, U, Z, seed_of, HINT = calls[k]
        n = EKI.shape[0]
        s0 = OFF[k, 0]
        c0 = OFF[k, 1]
        e0 = OFF[k, 2]
        p0 = OFF[k, 3]
        n_ag = OFF[k, 4]
        cap_ev = OFF[k, 5]
        cap_pl = OFF[k, 6]
        run_lanes(ep, sd, pd, EKI, SKI, SKF, PKI, PKF, DKI, DKF, U, Z, seed_of, HINT,
                  OUT_S[s0:s0 + n], OUT_C[c0:c0 + n * n_ag].reshape((n, n_ag, N_C)),
                  OUT_EV[e0:e0 + n * cap_ev].reshape((n, cap_ev, EV_COLS)),
                  OUT_PL[p0:p0 + n * cap_pl].reshape((n, cap_pl, PL_COLS)))

"""The ``agenticcache`` replay of one episode as a compiled (numba) kernel on integer arrays.

:func:`agenticcache_kernel` is :func:`cachesim.engine.fast.run_agenticcache_py` (the fused
Python loop) transcribed onto flat arrays: the two event heaps, the queries in flight, the plan
caches (entries in a pool, each context's entries a linked list in insertion order, contexts
stamped in the order a Python dict would hold them) and the logs. It draws no random number:
the caller passes the generators' draws in the order the Python loop consumes them (standard
normals for the lognormal delay, or the latency of every query in turn, or per row; uniforms
for tie-breaks and wrong-plan durations). When a buffer runs out the kernel stops with
``S[ERR] = NEED + resource`` and the caller grows that buffer and runs it again from the start
(it keeps no state between calls), so the results never depend on the buffer sizes.

``tests/test_engine_fast.py`` checks it against the generic engine, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

ACTIVE, BLOCKED, DONE = 0, 1, 2
PLAN_END, IDLE_END, TIMER = 0, 1, 2
K_RIGHT, K_WRONG, K_MISS = 0, 1, 2
END_DONE, END_INTERRUPTED, END_BUDGET = 0, 1, 2
MISS_Q, BACKGROUND = 1, 2
BIG = 1 << 62

# scalar state S[...]
(NOW, RUNNING, ANCHOR_T, ANCHOR_S, PAUSED, SEQ, N_ACTIVE, N_BLOCKED, N_DONE, TICK, N_EV, N_PL, N_Q, UI, DI,
 LI, HS_N, HW_N, N_ENT, STAMP, ERR, ERRV, END_US, END_STEP, BY_BUDGET, N_EXEC_MAX) = range(26)
N_STATE = 26

# S[ERR]: 0 ok; errors; NEED + resource: a buffer ran out
E_NEG_LAT, E_ALREADY_BLOCKED, E_MAX_EVENTS, E_ALL_WAIT, E_NOTHING_SCHEDULED = 1, 2, 3, 4, 5
NEED = 100
(R_LAT, R_POLICY_U, R_DUR_U, R_EV, R_PL, R_QUERY, R_ENTRY, R_HEAP, R_EXEC) = range(9)
N_RESOURCES = 9

# per-agent counters C[a, ...]
(C_DECISIONS, C_RIGHT, C_WRONG, C_MISS, C_WAIT, C_MISS_WAIT, C_CALLS, C_RIGHT_STEPS, C_WRONG_STEPS,
 C_UNDO_STEPS, C_SUBGOALS, C_REPLACED, C_ENTRIES_MAX, C_TOK_IN, C_TOK_OUT, C_CONFIRMATIONS, C_CORRECTIONS,
 C_REPLACEMENTS) = range(18)
N_COUNTERS = 18

# per-agent state A[a, ...]
(A_STATUS, A_PENDING, A_ROW_END, A_VER, A_PTYPE, A_PRIGHT, A_PSTART, A_PEND, A_BLOCK_US, A_BLOCK_Q, A_CUR_KIND,
 A_LAST_EV, A_CTX, A_CTX_USED, A_INFLIGHT, A_CONFIRMED, A_CORRECTED_ROW, A_MISS_CTX, A_FORCED, A_TRIED_ROW,
 A_TRIED, A_CACHE, A_N_EXEC) = range(23)
N_AGENT_STATE = 23

# integer knobs K[...]
(K_N_AGENTS, K_N_TYPES, K_WORLD, K_SPS, K_BUDGET, K_RECORD, K_ORACLE, K_UPDATES, K_REPLACEMENT, K_CONFIRM_SUPP,
 K_CORRECT_SUPP, K_REUSE, K_EXECUTED_CTX, K_EXCLUDE, K_PERIOD, K_UNDO, K_B, K_MOD, K_MODE, K_BY_AVAILABLE,
 K_CAPACITY, K_LFU, K_MIN_OBS, K_LAT_KIND, K_MAX_EVENTS, K_N_CACHES) = range(26)
N_KNOBS = 26
LAT_NORMAL, LAT_SEQ, LAT_ROW = 0, 1, 2


@njit(cache=True)
def _lognormal_us(mu, sigma, z):
    """The lognormal delay model's latency for the standard normal ``z``."""
    return np.int64(math.exp(mu + sigma * z))


@njit(cache=True)
def lognormal_us(mu, sigma, z):
    """:func:`_lognormal_us` over an array (what the tests compare with Python's ``math.exp``)."""
    out = np.empty(z.shape[0], dtype=np.int64)
    for i in range(z.shape[0]):
        out[i] = _lognormal_us(mu, sigma, z[i])
    return out


@njit(cache=True)
def _need(S, resource):
    if S[ERR] == 0:
        S[ERR] = NEED + resource


@njit(cache=True)
def _step_now(S, sps):
    if S[RUNNING]:
        return S[ANCHOR_S] - ((S[ANCHOR_T] - S[NOW]) // sps)
    return S[PAUSED]


@njit(cache=True)
def _update_running(S, world, sps):
    run = 1 if (S[N_ACTIVE] > 0 and not (world and S[N_BLOCKED] > 0)) else 0
    if run != S[RUNNING]:
        if run:
            S[ANCHOR_T] = S[NOW]
            S[ANCHOR_S] = S[PAUSED]
        else:
            S[PAUSED] = S[ANCHOR_S] - ((S[ANCHOR_T] - S[NOW]) // sps)
        S[RUNNING] = run


@njit(cache=True)
def _less(H, i, j, nk):
    for c in range(nk):
        if H[i, c] != H[j, c]:
            return H[i, c] < H[j, c]
    return False


@njit(cache=True)
def _push(H, S, n_at, nk, row):
    """Push ``row`` (its first ``nk`` columns are the sort key) onto heap ``H`` of size S[n_at]."""
    n = S[n_at]
    if n >= H.shape[0]:
        _need(S, R_HEAP)
        return
    for c in range(H.shape[1]):
        H[n, c] = row[c]
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if _less(H, i, p, nk):
            for c in range(H.shape[1]):
                H[i, c], H[p, c] = H[p, c], H[i, c]
            i = p
        else:
            break
    S[n_at] = n + 1


@njit(cache=True)
def _pop(H, S, n_at, nk, out):
    n = S[n_at] - 1
    for c in range(H.shape[1]):
        out[c] = H[0, c]
        H[0, c] = H[n, c]
    S[n_at] = n
    i = 0
    while True:
        lft = 2 * i + 1
        if lft >= n:
            break
        m = lft
        if lft + 1 < n and _less(H, lft + 1, lft, nk):
            m = lft + 1
        if _less(H, m, i, nk):
            for c in range(H.shape[1]):
                H[i, c], H[m, c] = H[m, c], H[i, c]
            i = m
        else:
            break


@njit(cache=True)
def _push_step(HS, S, step, prio, a, kind, tag, tmp):
    S[SEQ] += 1
    tmp[0] = step
    tmp[1] = prio
    tmp[2] = S[SEQ]
    tmp[3] = a
    tmp[4] = kind
    tmp[5] = tag
    _push(HS, S, HS_N, 3, tmp)


@njit(cache=True)
def _log_plan(S, PL, a, row, t, right, start, end, why):
    n = S[N_PL]
    if n >= PL.shape[0]:
        _need(S, R_PL)
        return
    PL[n, 0] = a
    PL[n, 1] = row
    PL[n, 2] = t
    PL[n, 3] = right
    PL[n, 4] = start
    PL[n, 5] = end
    PL[n, 6] = why
    S[N_PL] = n + 1


@njit(cache=True)
def _admits(EI, ELO, EHI, M, e, row, min_obs, nf):
    if EI[e, 5] < min_obs:
        return True
    for i in range(nf):
        x = M[row, i]
        if x < ELO[e, i] or x > EHI[e, i]:
            return False
    return True


# entry columns EI[e, ...]: 0 next type, 1 count, 2 last, 3 uses, 4 alive, 5 observations,
# 6 next entry of the group (-1: last), 7 previous (-1: first), 8 context, 9 cache


@njit(cache=True)
def _find(GH, EI, c, ctx, t):
    e = GH[c, ctx]
    while e != -1:
        if EI[e, 0] == t:
            return e
        e = EI[e, 6]
    return -1


@njit(cache=True)
def _append(S, GH, GT, GS, EI, c, ctx):
    """A new entry at the end of group ``ctx`` of cache ``c`` (a new group goes last in the
    group order); -1 when the pool is full."""
    e = S[N_ENT]
    if e >= EI.shape[0]:
        _need(S, R_ENTRY)
        return -1
    S[N_ENT] = e + 1
    tail = GT[c, ctx]
    EI[e, 4] = 1
    EI[e, 6] = -1
    EI[e, 7] = tail
    EI[e, 8] = ctx
    EI[e, 9] = c
    if tail == -1:
        GH[c, ctx] = e
        GS[c, ctx] = S[STAMP]
        S[STAMP] += 1
    else:
        EI[tail, 6] = e
    GT[c, ctx] = e
    return e


@njit(cache=True)
def _remove(GH, GT, GS, EI, NENT, c, e):
    ctx = EI[e, 8]
    nx = EI[e, 6]
    pv = EI[e, 7]
    if pv == -1:
        GH[c, ctx] = nx
    else:
        EI[pv, 6] = nx
    if nx == -1:
        GT[c, ctx] = pv
    else:
        EI[nx, 7] = pv
    EI[e, 4] = 0
    if GH[c, ctx] == -1:
        GS[c, ctx] = -1
    NENT[c] -= 1


@njit(cache=True)
def _evict(GH, GT, GS, EI, NENT, c, mod, lfu):
    """The first entry in group order with the least ``(uses, last)`` (lfu) or ``last`` (lru)."""
    victim = -1
    k1 = 0
    k2 = 0
    vs = 0
    vp = 0
    for ctx in range(mod):
        e = GH[c, ctx]
        pos = 0
        st = GS[c, ctx]
        while e != -1:
            a1 = EI[e, 3] if lfu else EI[e, 2]
            a2 = EI[e, 2] if lfu else 0
            if victim == -1 or a1 < k1 or (a1 == k1 and (a2 < k2 or (a2 == k2 and (st < vs or (st == vs and pos < vp))))):
                victim, k1, k2, vs, vp = e, a1, a2, st, pos
            e = EI[e, 6]
            pos += 1
    if victim != -1:
        _remove(GH, GT, GS, EI, NENT, c, victim)


@njit(cache=True)
def _add_or_raise(S, K, GH, GT, GS, EI, ELO, EHI, NENT, M, clock, c, ctx, row, t):
    S[TICK] += 1
    nf = M.shape[1]
    e = _find(GH, EI, c, ctx, t)
    if e == -1:
        cap = K[K_CAPACITY]
        if cap and NENT[c] >= cap:
            _evict(GH, GT, GS, EI, NENT, c, K[K_MOD], K[K_LFU])
        e = _append(S, GH, GT, GS, EI, c, ctx)
        if e == -1:
            return
        EI[e, 0] = t
        EI[e, 1] = 1
        EI[e, 2] = S[TICK]
        EI[e, 3] = 0
        EI[e, 5] = 1
        for i in range(nf):
            ELO[e, i] = M[row, i]
            EHI[e, i] = M[row, i]
            if clock[i]:
                ELO[e, i] = -BIG
                EHI[e, i] = BIG
        NENT[c] += 1
        return
    EI[e, 1] += 1
    EI[e, 2] = S[TICK]
    # observe: one more observation, ranges widened to the row's state
    EI[e, 5] += 1
    inside = True
    for i in range(nf):
        x = M[row, i]
        if not (ELO[e, i] <= x <= EHI[e, i]):
            inside = False
            break
    if not inside:
        for i in range(nf):
            x = M[row, i]
            lo = ELO[e, i]
            hi = EHI[e, i]
            if x < lo:
                ELO[e, i] = x
            elif x > hi:
                EHI[e, i] = x
            if clock[i]:
                if x < lo:
                    ELO[e, i] = -BIG
                if x > hi:
                    EHI[e, i] = BIG


@njit(cache=True)
def _insert(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, ctx, row, t):
    """:meth:`NgramCache.insert`."""
    NCONF[c, t] += 1
    _add_or_raise(S, K, GH, GT, GS, EI, ELO, EHI, NENT, M, clock, c, ctx, row, t)


@njit(cache=True)
def _confirm(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, ctx, row, t):
    """:meth:`NgramCache.confirm`."""
    NCONF[c, t] += 1
    e = _find(GH, EI, c, ctx, t)
    if e == -1:
        _add_or_raise(S, K, GH, GT, GS, EI, ELO, EHI, NENT, M, clock, c, ctx, row, t)
        return
    S[TICK] += 1
    EI[e, 1] += 1
    EI[e, 2] = S[TICK]


@njit(cache=True)
def _correct(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, ctx, row, answer, wrong):
    """:meth:`NgramCache.correct`."""
    NCONF[c, answer] += 1
    _add_or_raise(S, K, GH, GT, GS, EI, ELO, EHI, NENT, M, clock, c, ctx, row, answer)
    if wrong >= 0 and wrong != answer:
        e = _find(GH, EI, c, ctx, wrong)
        if e != -1:
            EI[e, 1] -= 1
            if EI[e, 1] <= 0:
                _remove(GH, GT, GS, EI, NENT, c, e)


@njit(cache=True)
def _uniform(S, PU):
    i = S[UI]
    if i >= PU.shape[0]:
        _need(S, R_POLICY_U)
        return 0.0
    S[UI] = i + 1
    return PU[i]


@njit(cache=True)
def _predict(S, K, GH, EI, ELO, EHI, M, NCONF, NCAND, pavail, davail, PU, c, ctx, row, ex, min_share):
    n_types = K[K_N_TYPES]
    mode = K[K_MODE]
    by_available = K[K_BY_AVAILABLE]
    min_obs = K[K_MIN_OBS]
    nf = M.shape[1]
    best = -1
    e = GH[c, ctx]
    if e != -1:
        am = pavail[row] & ~ex
        bs = -math.inf
        bc = 0
        ties = 0
        total = 0
        while e != -1:
            if _admits(EI, ELO, EHI, M, e, row, min_obs, nf):
                t = EI[e, 0]
                if (am >> t) & 1:
                    k = NCAND[c, t]
                    cnt = EI[e, 1]
                    if mode == 0:
                        s = cnt * (NCONF[c, t] / k) if k else float(cnt)
                    elif mode == 1:
                        s = float(cnt)
                    else:
                        s = NCONF[c, t] / k if k else 1.0
                    if not by_available:
                        NCAND[c, t] = k + 1
                    total += cnt
                    if s > bs or (s == bs and cnt > bc):
                        best = e
                        bs = s
                        bc = cnt
                        ties = 1
                    elif s == bs and cnt == bc:
                        ties += 1
                        if _uniform(S, PU) * ties < 1.0:
                            best = e
            e = EI[e, 6]
        if best != -1 and min_share != 0.0 and EI[best, 1] < min_share * total:
            best = -1
    if by_available:
        m = davail[row]
        for t in range(n_types):
            if (m >> t) & 1:
                NCAND[c, t] += 1
    if best == -1:
        return -1
    if K[K_CAPACITY]:
        S[TICK] += 1
        EI[best, 2] = S[TICK]
        EI[best, 3] += 1
    return EI[best, 0]


@njit(cache=True)
def _block(S, A, a, q, world, sps):
    if A[a, A_STATUS] == BLOCKED:
        if S[ERR] == 0:
            S[ERR] = E_ALREADY_BLOCKED
            S[ERRV] = a
        return
    A[a, A_STATUS] = BLOCKED
    S[N_ACTIVE] -= 1
    S[N_BLOCKED] += 1
    A[a, A_BLOCK_US] = S[NOW]
    A[a, A_BLOCK_Q] = q
    _update_running(S, world, sps)


@njit(cache=True)
def _finish(S, A, a, world, sps):
    st = A[a, A_STATUS]
    if st == ACTIVE:
        S[N_ACTIVE] -= 1
    elif st == BLOCKED:
        S[N_BLOCKED] -= 1
    A[a, A_STATUS] = DONE
    S[N_DONE] += 1
    _update_running(S, world, sps)


@njit(cache=True)
def _query(S, K, A, C, Q, HW, LAT, lat_mu, lat_sigma, q_in, q_out, q_nc, ptype, a, r, blocking, tag, pctx,
           prun, ppos, tmp):
    kind = K[K_LAT_KIND]
    if kind == LAT_ROW:
        lat = np.int64(LAT[r])
    else:
        i = S[LI]
        if i >= LAT.shape[0]:
            _need(S, R_LAT)
            return -1
        S[LI] = i + 1
        if kind == LAT_NORMAL:
            lat = _lognormal_us(lat_mu, lat_sigma, LAT[i])
        else:
            lat = np.int64(LAT[i])
    if lat < 0:
        if S[ERR] == 0:
            S[ERR] = E_NEG_LAT
            S[ERRV] = lat
        return -1
    C[a, C_TOK_IN] += q_in[r]
    C[a, C_TOK_OUT] += q_out[r]
    C[a, C_CALLS] += q_nc[r]
    q = S[N_Q]
    if q >= Q.shape[0]:
        _need(S, R_QUERY)
        return -1
    S[N_Q] = q + 1
    # query columns: row, answer, tag, blocking, ctx, running type, executed position, agent
    Q[q, 0] = r
    Q[q, 1] = ptype[r]
    Q[q, 2] = tag
    Q[q, 3] = blocking
    Q[q, 4] = pctx
    Q[q, 5] = prun
    Q[q, 6] = ppos
    Q[q, 7] = a
    S[SEQ] += 1
    tmp[0] = S[NOW] + lat
    tmp[1] = S[SEQ]
    tmp[2] = q
    _push(HW, S, HW_N, 2, tmp)
    if blocking:
        _block(S, A, a, q, K[K_WORLD], K[K_SPS])
    return q


@njit(cache=True)
def _run_plan(S, K, A, EX, HS, DU, ptype, dur, td_off, td_val, a, ctx, t, tmp):
    A[a, A_CTX_USED] = ctx
    A[a, A_CONFIRMED] = 0
    r = A[a, A_PENDING]
    s = _step_now(S, K[K_SPS])
    n = A[a, A_N_EXEC]
    if n >= EX.shape[1]:
        _need(S, R_EXEC)
        return
    if t == ptype[r]:
        if not K[K_ORACLE]:
            A[a, A_CTX] = (A[a, A_CTX] * K[K_B] + t) % K[K_MOD]
        A[a, A_PTYPE] = t
        A[a, A_PRIGHT] = 1
        A[a, A_PSTART] = s
        e = s + dur[r]
        A[a, A_PEND] = e
        EX[a, n] = t
        A[a, A_N_EXEC] = n + 1
        _push_step(HS, S, e, 1, a, PLAN_END, A[a, A_VER], tmp)
        return
    if K[K_EXECUTED_CTX] and not K[K_ORACLE]:
        A[a, A_CTX] = (A[a, A_CTX] * K[K_B] + t) % K[K_MOD]
    if A[a, A_TRIED_ROW] != r:
        A[a, A_TRIED_ROW] = r
        A[a, A_TRIED] = 0
    A[a, A_TRIED] |= np.int64(1) << t
    i = S[DI]
    if i >= DU.shape[0]:
        _need(S, R_DUR_U)
        return
    S[DI] = i + 1
    lo = td_off[t]
    nd = td_off[t + 1] - lo
    duration = td_val[lo + np.int64(DU[i] * nd)]
    if duration < 1:
        duration = 1
    A[a, A_PTYPE] = t
    A[a, A_PRIGHT] = 0
    A[a, A_PSTART] = s
    A[a, A_PEND] = s + duration
    EX[a, n] = t
    A[a, A_N_EXEC] = n + 1
    _push_step(HS, S, s + duration, 1, a, PLAN_END, A[a, A_VER], tmp)


@njit(cache=True)
def _log(S, K, A, C, EV, NENT, a, r, kind, predicted):
    C[a, C_DECISIONS] += 1
    A[a, A_CUR_KIND] = kind
    nn = NENT[A[a, A_CACHE]] if not K[K_ORACLE] else 0
    if nn > C[a, C_ENTRIES_MAX]:
        C[a, C_ENTRIES_MAX] = nn
    if K[K_RECORD]:
        n = S[N_EV]
        if n >= EV.shape[0]:
            _need(S, R_EV)
            return
        A[a, A_LAST_EV] = n
        EV[n, 0] = a
        EV[n, 1] = r
        EV[n, 2] = kind
        EV[n, 3] = predicted
        EV[n, 4] = _step_now(S, K[K_SPS])
        EV[n, 5] = S[NOW]
        EV[n, 6] = nn
        EV[n, 7] = 0
        S[N_EV] = n + 1


@njit(cache=True)
def _seed(S, GH, GT, GS, EI, ELO, EHI, seeds_i, seeds_lo, seeds_hi, seed_off):
    """The warm start of every cache, in the order of the Python cache's dict."""
    for c in range(seed_off.shape[0] - 1):
        for j in range(seed_off[c], seed_off[c + 1]):
            e = _append(S, GH, GT, GS, EI, c, seeds_i[j, 0])
            if e == -1:
                return
            EI[e, 0] = seeds_i[j, 1]
            EI[e, 1] = seeds_i[j, 2]
            EI[e, 2] = 0
            EI[e, 3] = 0
            EI[e, 5] = seeds_i[j, 3]
            for i in range(ELO.shape[1]):
                ELO[e, i] = seeds_lo[j, i]
                EHI[e, i] = seeds_hi[j, i]


@njit(cache=True)
def agenticcache_kernel(K, S, A, C, HS, HW, Q, EX, EV, PL, EI, ELO, EHI, GH, GT, GS, NENT, NCONF, NCAND, M, clock,
                        seeds_i, seeds_lo, seeds_hi, seed_off, ptype, dur, gap, subgoals, td_off, td_val, pavail,
                        davail, q_in, q_out, q_nc, LAT, lat_mu, lat_sigma, PU, DU, min_share):
    """Replay one episode (see the module docstring); the state arrays come initialised with the
    engine's start (the strategy's timers already on ``HS``) and hold the end state after."""
    n_agents = K[K_N_AGENTS]
    world = K[K_WORLD]
    sps = K[K_SPS]
    budget = K[K_BUDGET]
    record = K[K_RECORD]
    oracle = K[K_ORACLE]
    updates = K[K_UPDATES]
    undo = K[K_UNDO]
    exclude_on = K[K_EXCLUDE]
    period = K[K_PERIOD]
    tmp = np.zeros(8, dtype=np.int64)
    ev_ = np.zeros(6, dtype=np.int64)
    wv = np.zeros(3, dtype=np.int64)

    _seed(S, GH, GT, GS, EI, ELO, EHI, seeds_i, seeds_lo, seeds_hi, seed_off)
    if S[ERR]:
        return

    for a in range(n_agents):
        if A[a, A_PENDING] >= A[a, A_ROW_END]:
            _finish(S, A, a, world, sps)
    # decisions are taken by the loop below: ``todo`` holds the agent to decide (-1: none)
    todo_first = True
    a0 = 0
    n_events = 0
    while True:
        if S[ERR]:
            return
        # ---- the agent whose decision is due now (the engine's ``decide``), if any
        da = -1
        if todo_first:
            while a0 < n_agents:
                a = a0
                a0 += 1
                if A[a, A_STATUS] == DONE:
                    continue
                g = gap[A[a, A_PENDING]]
                if g > 0:
                    _push_step(HS, S, _step_now(S, sps) + g, 1, a, IDLE_END, A[a, A_VER], tmp)
                    continue
                da = a
                break
            if da == -1:
                todo_first = False
        if da == -1 and not todo_first:
            if S[N_DONE] >= n_agents:
                break
            n_events += 1
            if n_events > K[K_MAX_EVENTS]:
                S[ERR] = E_MAX_EVENTS
                return
            t_step = -1
            has_step = False
            if S[RUNNING] and S[HS_N] > 0:
                s_next = HS[0, 0]
                if s_next > budget:
                    t_budget = S[ANCHOR_T] + (budget - S[ANCHOR_S]) * sps
                    if S[HW_N] == 0 or HW[0, 0] > t_budget:
                        S[NOW] = t_budget
                        _end_by_budget(S, A, C, PL, n_agents, budget, record)
                        return
                else:
                    t_step = S[ANCHOR_T] + (s_next - S[ANCHOR_S]) * sps
                    has_step = True
            elif S[HS_N] > 0 and HS[0, 0] <= S[PAUSED]:
                t_step = S[NOW]
                has_step = True
            if S[HW_N] > 0 and (not has_step or HW[0, 0] <= t_step):
                _pop(HW, S, HW_N, 2, wv)
                t = wv[0]
                q = wv[2]
                a = Q[q, 7]
                S[NOW] = t
                if Q[q, 3] and A[a, A_BLOCK_Q] == q:
                    A[a, A_BLOCK_Q] = -1
                    A[a, A_STATUS] = ACTIVE
                    S[N_BLOCKED] -= 1
                    S[N_ACTIVE] += 1
                    w = t - A[a, A_BLOCK_US]
                    C[a, C_WAIT] += w
                    if A[a, A_CUR_KIND] == K_MISS:
                        C[a, C_MISS_WAIT] += w
                    if record and A[a, A_LAST_EV] >= 0:
                        EV[A[a, A_LAST_EV], 7] += w
                    _update_running(S, world, sps)
                # ---- the answer
                r = Q[q, 0]
                ans = Q[q, 1]
                c = A[a, A_CACHE]
                if Q[q, 2] == MISS_Q:
                    if updates and not oracle:
                        _insert(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, A[a, A_MISS_CTX], r, ans)
                    _run_plan(S, K, A, EX, HS, DU, ptype, dur, td_off, td_val, a, A[a, A_CTX], ans, tmp)
                    continue
                A[a, A_INFLIGHT] = -1
                qctx = Q[q, 4]
                running_t = Q[q, 5]
                pos = Q[q, 6]
                found = False
                for i in range(pos, A[a, A_N_EXEC]):
                    if EX[a, i] == ans:
                        found = True
                        break
                blocking = Q[q, 3]
                if found:
                    if updates and not oracle:
                        _confirm(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, qctx, r, ans)
                    if A[a, A_PENDING] == r and A[a, A_PTYPE] == ans:
                        A[a, A_CONFIRMED] = 1
                    C[a, C_CONFIRMATIONS] += 1
                else:
                    if updates and not oracle:
                        _correct(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, qctx, r, ans, running_t)
                    C[a, C_CORRECTIONS] += 1
                    if A[a, A_PENDING] == r:
                        A[a, A_CORRECTED_ROW] = r
                        if K[K_REPLACEMENT] and not blocking and A[a, A_PTYPE] != -1 and not A[a, A_PRIGHT]:
                            s = _step_now(S, sps)
                            ran = s - A[a, A_PSTART]
                            if ran < 0:
                                ran = 0
                            A[a, A_VER] += 1
                            C[a, C_WRONG_STEPS] += ran
                            if record:
                                _log_plan(S, PL, a, A[a, A_PENDING], A[a, A_PTYPE], A[a, A_PRIGHT], A[a, A_PSTART], s,
                                          END_INTERRUPTED)
                            A[a, A_PTYPE] = -1
                            C[a, C_REPLACED] += 1
                            C[a, C_REPLACEMENTS] += 1
                            if undo:
                                A[a, A_FORCED] = ans
                                C[a, C_UNDO_STEPS] += undo
                                C[a, C_WRONG_STEPS] += undo
                                if record:
                                    _log_plan(S, PL, a, A[a, A_PENDING], -1, 0, s, s + undo, END_DONE)
                                _push_step(HS, S, s + undo, 1, a, IDLE_END, A[a, A_VER], tmp)
                            else:
                                _run_plan(S, K, A, EX, HS, DU, ptype, dur, td_off, td_val, a, A[a, A_CTX], ans, tmp)
                            continue
                if blocking:
                    if updates and not oracle:
                        _insert(S, K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, M, clock, c, A[a, A_MISS_CTX], r, ans)
                    _run_plan(S, K, A, EX, HS, DU, ptype, dur, td_off, td_val, a, A[a, A_CTX], ans, tmp)
                continue
            if not has_step:
                if not S[RUNNING] and S[HW_N] == 0:
                    S[ERR] = E_ALL_WAIT
                    return
                if S[RUNNING] and S[HS_N] == 0:
                    S[ERR] = E_NOTHING_SCHEDULED
                    return
                continue
            _pop(HS, S, HS_N, 3, ev_)
            a = ev_[3]
            kind = ev_[4]
            tag = ev_[5]
            S[NOW] = t_step
            if kind == TIMER:
                if A[a, A_STATUS] != DONE:
                    # ---- the background updater
                    _push_step(HS, S, _step_now(S, sps) + period, 2, a, TIMER, 0, tmp)
                    if A[a, A_STATUS] != ACTIVE or A[a, A_INFLIGHT] != -1:
                        continue
                    r = A[a, A_PENDING]
                    if K[K_CONFIRM_SUPP] and A[a, A_CONFIRMED] and A[a, A_PTYPE] != -1:
                        continue
                    if K[K_CORRECT_SUPP] and A[a, A_CORRECTED_ROW] == r:
                        continue
                    running_t = A[a, A_PTYPE]
                    qctx = A[a, A_CTX_USED] if running_t != -1 else A[a, A_CTX]
                    pos = A[a, A_N_EXEC] - 1 if running_t != -1 else A[a, A_N_EXEC]
                    A[a, A_INFLIGHT] = _query(S, K, A, C, Q, HW, LAT, lat_mu, lat_sigma, q_in, q_out, q_nc, ptype,
                                              a, r, 0, BACKGROUND, qctx, running_t, pos, tmp)
                continue
            if tag != A[a, A_VER]:
                continue
            if kind == PLAN_END:
                start = A[a, A_PSTART]
                end = A[a, A_PEND]
                if record:
                    _log_plan(S, PL, a, A[a, A_PENDING], A[a, A_PTYPE], A[a, A_PRIGHT], start, end, END_DONE)
                A[a, A_PTYPE] = -1
                if A[a, A_PRIGHT]:
                    r = A[a, A_PENDING]
                    C[a, C_RIGHT_STEPS] += end - start
                    C[a, C_SUBGOALS] += subgoals[r]
                    A[a, A_PENDING] = r + 1
                    if r + 1 >= A[a, A_ROW_END]:
                        _finish(S, A, a, world, sps)
                        continue
                    g = gap[r + 1]
                    if g > 0:
                        _push_step(HS, S, _step_now(S, sps) + g, 1, a, IDLE_END, A[a, A_VER], tmp)
                        continue
                else:
                    C[a, C_WRONG_STEPS] += end - start
                    if undo > 0:
                        st = _step_now(S, sps)
                        C[a, C_UNDO_STEPS] += undo
                        C[a, C_WRONG_STEPS] += undo
                        if record:
                            _log_plan(S, PL, a, A[a, A_PENDING], -1, 0, st, st + undo, END_DONE)
                        _push_step(HS, S, st + undo, 1, a, IDLE_END, A[a, A_VER], tmp)
                        continue
            if A[a, A_PENDING] >= A[a, A_ROW_END]:
                _finish(S, A, a, world, sps)
                continue
            da = a
        # ---- decide
        a = da
        if A[a, A_FORCED] != -1:
            t = A[a, A_FORCED]
            A[a, A_FORCED] = -1
            _run_plan(S, K, A, EX, HS, DU, ptype, dur, td_off, td_val, a, A[a, A_CTX], t, tmp)
            continue
        r = A[a, A_PENDING]
        ctx = A[a, A_CTX]
        ex = A[a, A_TRIED] if (exclude_on and A[a, A_TRIED_ROW] == r) else 0
        if oracle:
            t = ptype[r]
            if (ex >> t) & 1:
                t = -1
        else:
            t = _predict(S, K, GH, EI, ELO, EHI, M, NCONF, NCAND, pavail, davail, PU, A[a, A_CACHE], ctx, r, ex,
                         min_share)
        if t != -1:
            if t == ptype[r]:
                C[a, C_RIGHT] += 1
                _log(S, K, A, C, EV, NENT, a, r, K_RIGHT, t)
            else:
                C[a, C_WRONG] += 1
                _log(S, K, A, C, EV, NENT, a, r, K_WRONG, t)
            _run_plan(S, K, A, EX, HS, DU, ptype, dur, td_off, td_val, a, ctx, t, tmp)
            continue
        C[a, C_MISS] += 1
        _log(S, K, A, C, EV, NENT, a, r, K_MISS, -1)
        A[a, A_MISS_CTX] = ctx
        q = A[a, A_INFLIGHT]
        if K[K_REUSE] and q != -1 and Q[q, 0] == r:
            Q[q, 3] = 1
            _block(S, A, a, q, world, sps)
        else:
            _query(S, K, A, C, Q, HW, LAT, lat_mu, lat_sigma, q_in, q_out, q_nc, ptype, a, r, 1, MISS_Q, 0, 0, 0, tmp)
    S[END_US] = S[NOW]
    S[END_STEP] = _step_now(S, sps)


@njit(cache=True)
def _end_by_budget(S, A, C, PL, n_agents, budget, record):
    S[BY_BUDGET] = 1
    S[END_US] = S[NOW]
    S[END_STEP] = budget
    for a in range(n_agents):
        if A[a, A_STATUS] == BLOCKED:
            C[a, C_WAIT] += S[NOW] - A[a, A_BLOCK_US]
        if A[a, A_STATUS] == DONE or A[a, A_PTYPE] == -1:
            continue
        ran = budget - A[a, A_PSTART]
        if ran < 0:
            ran = 0
        if A[a, A_PRIGHT]:
            C[a, C_RIGHT_STEPS] += ran
        else:
            C[a, C_WRONG_STEPS] += ran
        if record:
            _log_plan(S, PL, a, A[a, A_PENDING], A[a, A_PTYPE], A[a, A_PRIGHT], A[a, A_PSTART], budget, END_BUDGET)

"""Fused event loops for the built-in strategies: the same replay as :meth:`Sim.run` with the
strategy's and the policy's handlers inlined, for speed.

A strategy offers its loop through ``Strategy.fused()`` (``sync``, and ``agenticcache`` with the
``agenticcache`` or ``oracle`` policy); :func:`cachesim.replay` uses it unless asked for the
generic engine. A fused loop reads and writes the :class:`Sim`'s
own state, draws from the same generators in the same order and pushes the same heap entries
(same keys, same sequence numbers), so its results are identical to the generic engine's, bit
for bit; ``tests/test_engine_fast.py`` checks that on the golden episodes and the bundled traces.
Nothing here imports a policy or a strategy. What they save is Python's per-call cost: one decision of the generic engine is a dozen method
calls (engine, strategy, policy), here it is a few lines of the loop.

Any change to the semantics of :mod:`cachesim.engine.sim`, :mod:`cachesim.strategies.sync`,
:mod:`cachesim.strategies.agenticcache` or :class:`cachesim.policies.agenticcache.NgramCache`
must be made here too; the equality tests fail otherwise.
"""

from __future__ import annotations

import heapq
import math
from typing import Any

from cachesim.engine.data import row_tokens
from cachesim.engine.sim import (
    ACTIVE,
    BLOCKED,
    DONE,
    END_BUDGET,
    END_DONE,
    END_INTERRUPTED,
    IDLE_END,
    K_FREE,
    K_MISS,
    K_RIGHT,
    K_WRONG,
    PLAN_END,
    TIMER,
    Sim,
)
from cachesim.errors import CachesimError

MISS_Q, BACKGROUND = 1, 2


def _end_by_budget(sim: Sim, now: int) -> None:
    sim.finished_by_budget = True
    b = sim.budget
    sim.end_us = now
    sim.end_step = b
    for a in range(sim.n_agents):
        if sim.status[a] == BLOCKED:
            sim.c_wait_us[a] += now - sim.block_us[a]
        if sim.status[a] == DONE or sim.p_type[a] == -1:
            continue
        ran = max(0, b - sim.p_start[a])
        if sim.p_right[a]:
            sim.c_right_steps[a] += ran
        else:
            sim.c_wrong_steps[a] += ran
        if sim.record:
            sim.pl.append((a, sim.pending[a], sim.p_type[a], sim.p_right[a], sim.p_start[a], b, END_BUDGET))


def run_sync(sim: Sim) -> None:
    """:class:`~cachesim.strategies.sync.SyncStrategy` on :meth:`Sim.run`, fused."""
    d = sim.data
    n_agents = sim.n_agents
    sim.strategy.begin(sim)
    n_calls_l = d.n_calls
    ptype = d.ptype
    dur = d.dur
    gap = d.gap
    subgoals = d.subgoals
    in_tok_l, out_tok_l = d.in_tok, d.out_tok
    planner = d.planner_model
    model = sim.target_model
    other_model = model != planner
    sample = sim.delay.sample
    status = sim.status
    pending = sim.pending
    row_end = sim.row_end
    ver = sim.ver
    p_type, p_right, p_start, p_end = sim.p_type, sim.p_right, sim.p_start, sim.p_end
    block_us, block_q = sim.block_us, sim.block_q
    executed = sim.executed
    c_decisions, c_miss = sim.c_decisions, sim.c_miss
    c_wait_us, c_miss_wait_us, c_calls = sim.c_wait_us, sim.c_miss_wait_us, sim.c_calls
    c_right_steps, c_subgoals = sim.c_right_steps, sim.c_subgoals
    cur_kind, last_ev = sim.cur_kind, sim.last_ev
    record = sim.record
    ev, ev_wait, pl = sim.ev, sim.ev_wait, sim.pl
    tok = sim.tokens.get(model)
    if tok is None:
        tok = sim.tokens[model] = [[0] * n_agents, [0] * n_agents]
    tok_in, tok_out = tok
    world = sim.world
    sps = sim.sps_us
    budget = sim.budget
    step_heap = sim.step_heap
    wall_heap = sim.wall_heap
    push = heapq.heappush
    pop = heapq.heappop
    now = sim.now
    running = sim.running
    anchor_t, anchor_s, paused_step = sim.anchor_t, sim.anchor_s, sim.paused_step
    seq = sim.seq
    n_active, n_blocked, n_done = sim.n_active, sim.n_blocked, sim.n_done

    # one decision of agent a at the current time (the pending row exists)
    def decide(a: int) -> None:
        nonlocal seq, n_active, n_blocked, running, anchor_t, anchor_s, paused_step
        r = pending[a]
        c_decisions[a] += 1
        st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
        if not n_calls_l[r]:
            cur_kind[a] = K_FREE
            if record:
                last_ev[a] = len(ev)
                ev.append((a, r, K_FREE, -1, st, now, 0))
                ev_wait.append(0)
            t = ptype[r]
            p_type[a] = t
            p_right[a] = True
            p_start[a] = st
            e = st + dur[r]
            p_end[a] = e
            executed[a].append(t)
            seq += 1
            push(step_heap, (e, 1, seq, a, PLAN_END, ver[a]))
            return
        c_miss[a] += 1
        cur_kind[a] = K_MISS
        if record:
            last_ev[a] = len(ev)
            ev.append((a, r, K_MISS, -1, st, now, 0))
            ev_wait.append(0)
        lat = sample(now, a, r, model)
        if lat < 0:
            raise CachesimError(f"delay model returned a negative latency {lat!r}")
        if other_model:
            ti, to, nc = row_tokens(d, r, model)
        else:
            ti, to, nc = in_tok_l[r], out_tok_l[r], n_calls_l[r]
        tok_in[a] += ti
        tok_out[a] += to
        c_calls[a] += nc
        seq += 1
        push(wall_heap, (now + lat, 0, seq, a, 0, r))
        if status[a] == BLOCKED:
            raise CachesimError(f"agent {a} is already waiting on the LLM")
        status[a] = BLOCKED
        n_active -= 1
        n_blocked += 1
        block_us[a] = now
        block_q[a] = r
        run = n_active > 0 and not (world and n_blocked > 0)
        if run != running:
            if run:
                anchor_t = now
                anchor_s = paused_step
            else:
                paused_step = anchor_s - ((anchor_t - now) // sps)
            running = run

    def finish(a: int) -> None:
        nonlocal n_active, n_blocked, n_done, running, anchor_t, anchor_s, paused_step
        if status[a] == ACTIVE:
            n_active -= 1
        elif status[a] == BLOCKED:
            n_blocked -= 1
        status[a] = DONE
        n_done += 1
        run = n_active > 0 and not (world and n_blocked > 0)
        if run != running:
            if run:
                anchor_t = now
                anchor_s = paused_step
            else:
                paused_step = anchor_s - ((anchor_t - now) // sps)
            running = run

    for a in range(n_agents):
        if pending[a] >= row_end[a]:
            finish(a)
    for a in range(n_agents):
        if status[a] == DONE:
            continue
        g = gap[pending[a]]
        if g > 0:
            st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
            seq += 1
            push(step_heap, (st + g, 1, seq, a, IDLE_END, ver[a]))
        else:
            decide(a)
    n_events = 0
    max_events = sim.cfg.max_events
    episode = d.info.episode_id
    while n_done < n_agents:
        n_events += 1
        if n_events > max_events:
            raise CachesimError(f"episode {episode!r}: more than {max_events} events; a strategy never lets time advance")
        if running and step_heap:
            s_next = step_heap[0][0]
            if s_next > budget:
                t_budget = anchor_t + (budget - anchor_s) * sps
                if not wall_heap or wall_heap[0][0] > t_budget:
                    now = t_budget
                    _store(sim, now, running, anchor_t, anchor_s, paused_step, seq, n_active, n_blocked, n_done)
                    _end_by_budget(sim, now)
                    return
                t_step = None
            else:
                t_step = anchor_t + (s_next - anchor_s) * sps
        elif step_heap and step_heap[0][0] <= paused_step:
            t_step = now
        else:
            t_step = None
        if wall_heap and (t_step is None or wall_heap[0][0] <= t_step):
            t, _, _, a, _, r = pop(wall_heap)
            now = t
            if block_q[a] == r:
                block_q[a] = None
                status[a] = ACTIVE
                n_blocked -= 1
                n_active += 1
                w = t - block_us[a]
                c_wait_us[a] += w
                if cur_kind[a] == K_MISS:
                    c_miss_wait_us[a] += w
                if record and last_ev[a] >= 0:
                    ev_wait[last_ev[a]] += w
                run = n_active > 0 and not (world and n_blocked > 0)
                if run != running:
                    if run:
                        anchor_t = now
                        anchor_s = paused_step
                    else:
                        paused_step = anchor_s - ((anchor_t - now) // sps)
                    running = run
            st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
            tt = ptype[r]
            p_type[a] = tt
            p_right[a] = True
            p_start[a] = st
            e = st + dur[r]
            p_end[a] = e
            executed[a].append(tt)
            seq += 1
            push(step_heap, (e, 1, seq, a, PLAN_END, ver[a]))
            continue
        if t_step is None:
            if not running and not wall_heap:
                raise CachesimError(f"episode {episode!r}: every agent waits and no answer is in flight")
            if running and not step_heap:
                raise CachesimError(f"episode {episode!r}: an agent is active with nothing scheduled")
            continue
        _s, _, _, a, kind, tag = pop(step_heap)
        now = t_step
        if tag != ver[a]:
            continue
        if kind == PLAN_END:
            start = p_start[a]
            end = p_end[a]
            if record:
                pl.append((a, pending[a], p_type[a], True, start, end, END_DONE))
            p_type[a] = -1
            r = pending[a]
            c_right_steps[a] += end - start
            c_subgoals[a] += subgoals[r]
            pending[a] = r + 1
            if r + 1 >= row_end[a]:
                finish(a)
                continue
            g = gap[r + 1]
            if g > 0:
                st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
                seq += 1
                push(step_heap, (st + g, 1, seq, a, IDLE_END, ver[a]))
                continue
            decide(a)
        else:
            if pending[a] >= row_end[a]:
                finish(a)
            else:
                decide(a)
    _store(sim, now, running, anchor_t, anchor_s, paused_step, seq, n_active, n_blocked, n_done)
    sim.end_us = now
    sim.end_step = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step


def _store(sim: Sim, now: int, running: bool, anchor_t: int, anchor_s: int, paused_step: int, seq: int,
           n_active: int, n_blocked: int, n_done: int) -> None:
    sim.now = now
    sim.running = running
    sim.anchor_t, sim.anchor_s, sim.paused_step = anchor_t, anchor_s, paused_step
    sim.seq = seq
    sim.n_active, sim.n_blocked, sim.n_done = n_active, n_blocked, n_done


def run_agenticcache(sim: Sim, oracle: bool = False) -> None:
    """:class:`~cachesim.strategies.agenticcache.AgenticCacheStrategy` with an
    :class:`~cachesim.policies.agenticcache.NgramCache` policy (``oracle``: the
    :class:`~cachesim.policies.agenticcache.Oracle`) on :meth:`Sim.run`, fused."""
    d = sim.data
    n_agents = sim.n_agents
    strat = sim.strategy
    strat.begin(sim)
    cfg = strat.cfg
    policy = strat.policy
    updates = cfg.updates
    replacement = cfg.replacement
    confirm_suppression = cfg.confirm_suppression
    correction_suppression = cfg.correction_suppression
    reuse_inflight = cfg.reuse_inflight
    executed_ctx = strat.executed_ctx
    exclude_on = strat.exclude
    period = strat.period
    undo = strat.undo
    ctx_used = strat.ctx_used
    inflight = strat.inflight
    confirmed = strat.confirmed
    corrected_row = strat.corrected_row
    miss_ctx = strat.miss_ctx
    forced = strat.forced
    tried_row = strat.tried_row
    tried = strat.tried
    if oracle:
        pctx = [0] * n_agents
        B = mod = 1
        cache_of: list[int] = [0] * n_agents
        groups: list[dict] = [{}]
        ncache = [0]
        nconf_l: list[list[int]] = [[]]
        ncand_l: list[list[int]] = [[]]
        avail = d.avail
        avail_types = d.avail_types
        mode = 0
        score_fn = None
        by_available = False
        min_share = 0.0
        insert = confirm = correct = refresh = None
        capacity = 0
    else:
        capacity = policy.capacity
        pctx = policy.ctx
        B = policy.B
        mod = policy.mod
        cache_of = policy.cache_of
        groups = policy.groups
        ncache = policy.n
        nconf_l = policy.nconf
        ncand_l = policy.ncand
        avail = policy.avail
        avail_types = policy.avail_types
        mode = policy.mode
        score_fn = policy.score_fn
        by_available = policy.by_available
        min_share = policy.min_share
        insert = policy.insert
        confirm = policy.confirm
        correct = policy.correct
        refresh = policy._refresh
    uniform = getattr(policy, "_uniform", None)

    ptype = d.ptype
    dur = d.dur
    gap = d.gap
    subgoals = d.subgoals
    type_durs = d.type_durs
    n_calls_l = d.n_calls
    in_tok_l, out_tok_l = d.in_tok, d.out_tok
    planner = d.planner_model
    model = sim.target_model
    other_model = model != planner
    sample = sim.delay.sample
    durations_rng = None
    dur_u: list[float] = sim._dur_u
    dur_i = sim._dur_i
    status = sim.status
    pending = sim.pending
    row_end = sim.row_end
    ver = sim.ver
    p_type, p_right, p_start, p_end = sim.p_type, sim.p_right, sim.p_start, sim.p_end
    block_us, block_q = sim.block_us, sim.block_q
    executed = sim.executed
    c_decisions, c_right, c_wrong, c_miss = sim.c_decisions, sim.c_right, sim.c_wrong, sim.c_miss
    c_wait_us, c_miss_wait_us, c_calls = sim.c_wait_us, sim.c_miss_wait_us, sim.c_calls
    c_right_steps, c_wrong_steps, c_undo_steps = sim.c_right_steps, sim.c_wrong_steps, sim.c_undo_steps
    c_subgoals, c_replaced, c_entries_max = sim.c_subgoals, sim.c_replaced, sim.c_entries_max
    c_extra = sim.c_extra
    cur_kind, last_ev = sim.cur_kind, sim.last_ev
    record = sim.record
    ev, ev_wait, pl = sim.ev, sim.ev_wait, sim.pl
    tok = sim.tokens.get(model)
    if tok is None:
        tok = sim.tokens[model] = [[0] * n_agents, [0] * n_agents]
    tok_in, tok_out = tok
    world = sim.world
    sps = sim.sps_us
    budget = sim.budget
    step_heap = sim.step_heap
    wall_heap = sim.wall_heap
    push = heapq.heappush
    pop = heapq.heappop
    now = sim.now
    running = sim.running
    anchor_t, anchor_s, paused_step = sim.anchor_t, sim.anchor_s, sim.paused_step
    seq = sim.seq
    n_active, n_blocked, n_done = sim.n_active, sim.n_blocked, sim.n_done
    inf = -math.inf

    def update_running() -> None:
        nonlocal running, anchor_t, anchor_s, paused_step
        run = n_active > 0 and not (world and n_blocked > 0)
        if run != running:
            if run:
                anchor_t = now
                anchor_s = paused_step
            else:
                paused_step = anchor_s - ((anchor_t - now) // sps)
            running = run

    def block(a: int, q: list) -> None:
        nonlocal n_active, n_blocked
        if status[a] == BLOCKED:
            raise CachesimError(f"agent {a} is already waiting on the LLM")
        status[a] = BLOCKED
        n_active -= 1
        n_blocked += 1
        block_us[a] = now
        block_q[a] = q
        update_running()

    def query(a: int, r: int, blocking: bool, tag: int, payload: Any) -> list:
        nonlocal seq
        lat = sample(now, a, r, model)
        if lat < 0:
            raise CachesimError(f"delay model returned a negative latency {lat!r}")
        if other_model or not n_calls_l[r]:
            ti, to, nc = row_tokens(d, r, model)
        else:
            ti, to, nc = in_tok_l[r], out_tok_l[r], n_calls_l[r]
        tok_in[a] += ti
        tok_out[a] += to
        c_calls[a] += nc
        # a query: [row, answer, tag, blocking, payload]
        q = [r, ptype[r], tag, blocking, payload]
        seq += 1
        push(wall_heap, (now + lat, 0, seq, a, 0, q))
        if blocking:
            block(a, q)
        return q

    def run_plan(a: int, ctx: int, t: int) -> None:
        nonlocal seq, dur_u, dur_i, durations_rng
        ctx_used[a] = ctx
        confirmed[a] = False
        r = pending[a]
        s = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
        if t == ptype[r]:
            if not oracle:
                pctx[a] = (pctx[a] * B + t) % mod
            p_type[a] = t
            p_right[a] = True
            p_start[a] = s
            e = s + dur[r]
            p_end[a] = e
            executed[a].append(t)
            seq += 1
            push(step_heap, (e, 1, seq, a, PLAN_END, ver[a]))
            return
        if executed_ctx and not oracle:
            pctx[a] = (pctx[a] * B + t) % mod
        if tried_row[a] != r:
            tried_row[a] = r
            tried[a] = 0
        tried[a] |= 1 << t
        durs = type_durs[t]
        if dur_i >= len(dur_u):
            if durations_rng is None:
                durations_rng = sim.rngs["durations"]
            dur_u = durations_rng.random(64).tolist()
            dur_i = 0
        duration = max(1, int(durs[int(dur_u[dur_i] * len(durs))]))
        dur_i += 1
        p_type[a] = t
        p_right[a] = False
        p_start[a] = s
        p_end[a] = s + duration
        executed[a].append(t)
        seq += 1
        push(step_heap, (s + duration, 1, seq, a, PLAN_END, ver[a]))

    def log(a: int, r: int, kind: int, predicted: int) -> None:
        c_decisions[a] += 1
        cur_kind[a] = kind
        nn = ncache[cache_of[a]] if not oracle else 0
        if nn > c_entries_max[a]:
            c_entries_max[a] = nn
        if record:
            last_ev[a] = len(ev)
            st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
            ev.append((a, r, kind, predicted, st, now, nn))
            ev_wait.append(0)

    def predict(a: int, ctx: int, r: int, ex: int) -> int:
        c = cache_of[a]
        ncand = ncand_l[c]
        group = groups[c].get(ctx)
        best = None
        if group:
            am = avail[r] & ~ex
            nconf = nconf_l[c]
            bs = inf
            bc = 0
            ties = 0
            total = 0
            for e in group:
                adm = e[4]
                if adm is None:
                    adm = refresh(e)
                if not adm[r]:
                    continue
                t = e[0]
                if not (am >> t) & 1:
                    continue
                k = ncand[t]
                cnt = e[1]
                if mode == 0:
                    s = cnt * (nconf[t] / k) if k else float(cnt)
                elif mode == 1:
                    s = float(cnt)
                elif mode == 2:
                    s = nconf[t] / k if k else 1.0
                else:
                    s = float(score_fn(cnt, nconf[t], k))
                if not by_available:
                    ncand[t] = k + 1
                total += cnt
                if s > bs or (s == bs and cnt > bc):
                    best, bs, bc, ties = e, s, cnt, 1
                elif s == bs and cnt == bc:
                    ties += 1
                    if uniform() * ties < 1.0:
                        best = e
            if best is not None and min_share and best[1] < min_share * total:
                best = None
        if by_available:
            for t in avail_types[r]:
                ncand[t] += 1
        if best is None:
            return -1
        if capacity:
            policy.tick += 1
            best[5] = policy.tick
            best[6] += 1
        return best[0]

    def decide(a: int) -> None:
        if forced[a] != -1:
            t = forced[a]
            forced[a] = -1
            run_plan(a, pctx[a], t)
            return
        r = pending[a]
        ctx = pctx[a]
        ex = tried[a] if exclude_on and tried_row[a] == r else 0
        if oracle:
            t = ptype[r]
            if (ex >> t) & 1:
                t = -1
        else:
            t = predict(a, ctx, r, ex)
        if t != -1:
            if t == ptype[r]:
                c_right[a] += 1
                log(a, r, K_RIGHT, t)
            else:
                c_wrong[a] += 1
                log(a, r, K_WRONG, t)
            run_plan(a, ctx, t)
            return
        c_miss[a] += 1
        log(a, r, K_MISS, -1)
        miss_ctx[a] = ctx
        q = inflight[a]
        if reuse_inflight and q is not None and q[0] == r:
            q[3] = True
            block(a, q)
        else:
            query(a, r, True, MISS_Q, None)

    def finish(a: int) -> None:
        nonlocal n_active, n_blocked, n_done
        if status[a] == ACTIVE:
            n_active -= 1
        elif status[a] == BLOCKED:
            n_blocked -= 1
        status[a] = DONE
        n_done += 1
        update_running()

    def count(a: int, key: str) -> None:
        extra = c_extra[a]
        extra[key] = extra.get(key, 0) + 1

    def answer(a: int, q: list) -> None:
        nonlocal seq
        r, ans, tag, blocking, payload = q
        if tag == MISS_Q:
            if updates:
                insert(a, miss_ctx[a], r, ans)
            run_plan(a, pctx[a], ans)
            return
        inflight[a] = None
        ctx, running_t, pos = payload
        if ans in executed[a][pos:]:
            if updates and not oracle:
                confirm(a, ctx, r, ans)
            if pending[a] == r and p_type[a] == ans:
                confirmed[a] = True
            count(a, "confirmations")
        else:
            if updates and not oracle:
                correct(a, ctx, r, ans, running_t)
            count(a, "corrections")
            if pending[a] == r:
                corrected_row[a] = r
                if replacement and not blocking and p_type[a] != -1 and not p_right[a]:
                    s = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
                    ran = max(0, s - p_start[a])
                    ver[a] += 1
                    c_wrong_steps[a] += ran
                    if record:
                        pl.append((a, pending[a], p_type[a], p_right[a], p_start[a], s, END_INTERRUPTED))
                    p_type[a] = -1
                    c_replaced[a] += 1
                    count(a, "replacements")
                    if undo:
                        forced[a] = ans
                        c_undo_steps[a] += undo
                        c_wrong_steps[a] += undo
                        if record:
                            pl.append((a, pending[a], -1, False, s, s + undo, END_DONE))
                        seq += 1
                        push(step_heap, (s + undo, 1, seq, a, IDLE_END, ver[a]))
                    else:
                        run_plan(a, pctx[a], ans)
                    return
        if blocking:
            if updates and not oracle:
                insert(a, miss_ctx[a], r, ans)
            run_plan(a, pctx[a], ans)

    def timer(a: int) -> None:
        nonlocal seq
        s = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
        seq += 1
        push(step_heap, (s + period, 2, seq, a, TIMER, 0))
        if status[a] != ACTIVE or inflight[a] is not None:
            return
        r = pending[a]
        if confirm_suppression and confirmed[a] and p_type[a] != -1:
            return
        if correction_suppression and corrected_row[a] == r:
            return
        running_t = p_type[a]
        ctx = ctx_used[a] if running_t != -1 else pctx[a]
        ex = executed[a]
        pos = len(ex) - 1 if running_t != -1 else len(ex)
        inflight[a] = query(a, r, False, BACKGROUND, (ctx, running_t, pos))

    for a in range(n_agents):
        if pending[a] >= row_end[a]:
            finish(a)
    for a in range(n_agents):
        if status[a] == DONE:
            continue
        g = gap[pending[a]]
        if g > 0:
            st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
            seq += 1
            push(step_heap, (st + g, 1, seq, a, IDLE_END, ver[a]))
        else:
            decide(a)
    n_events = 0
    max_events = sim.cfg.max_events
    episode = d.info.episode_id
    while n_done < n_agents:
        n_events += 1
        if n_events > max_events:
            raise CachesimError(f"episode {episode!r}: more than {max_events} events; a strategy never lets time advance")
        if running and step_heap:
            s_next = step_heap[0][0]
            if s_next > budget:
                t_budget = anchor_t + (budget - anchor_s) * sps
                if not wall_heap or wall_heap[0][0] > t_budget:
                    now = t_budget
                    sim._dur_u, sim._dur_i = dur_u, dur_i
                    _store(sim, now, running, anchor_t, anchor_s, paused_step, seq, n_active, n_blocked, n_done)
                    _end_by_budget(sim, now)
                    return
                t_step = None
            else:
                t_step = anchor_t + (s_next - anchor_s) * sps
        elif step_heap and step_heap[0][0] <= paused_step:
            t_step = now
        else:
            t_step = None
        if wall_heap and (t_step is None or wall_heap[0][0] <= t_step):
            t, _, _, a, _, q = pop(wall_heap)
            now = t
            if q[3] and block_q[a] is q:
                block_q[a] = None
                status[a] = ACTIVE
                n_blocked -= 1
                n_active += 1
                w = t - block_us[a]
                c_wait_us[a] += w
                if cur_kind[a] == K_MISS:
                    c_miss_wait_us[a] += w
                if record and last_ev[a] >= 0:
                    ev_wait[last_ev[a]] += w
                update_running()
            answer(a, q)
            continue
        if t_step is None:
            if not running and not wall_heap:
                raise CachesimError(f"episode {episode!r}: every agent waits and no answer is in flight")
            if running and not step_heap:
                raise CachesimError(f"episode {episode!r}: an agent is active with nothing scheduled")
            continue
        _s, _, _, a, kind, tag = pop(step_heap)
        now = t_step
        if kind == TIMER:
            if status[a] != DONE:
                timer(a)
            continue
        if tag != ver[a]:
            continue
        if kind == PLAN_END:
            start = p_start[a]
            end = p_end[a]
            if record:
                pl.append((a, pending[a], p_type[a], p_right[a], start, end, END_DONE))
            p_type[a] = -1
            if p_right[a]:
                r = pending[a]
                c_right_steps[a] += end - start
                c_subgoals[a] += subgoals[r]
                pending[a] = r + 1
                if r + 1 >= row_end[a]:
                    finish(a)
                    continue
                g = gap[r + 1]
                if g > 0:
                    st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
                    seq += 1
                    push(step_heap, (st + g, 1, seq, a, IDLE_END, ver[a]))
                    continue
            else:
                c_wrong_steps[a] += end - start
                if undo > 0:
                    st = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step
                    c_undo_steps[a] += undo
                    c_wrong_steps[a] += undo
                    if record:
                        pl.append((a, pending[a], -1, False, st, st + undo, END_DONE))
                    seq += 1
                    push(step_heap, (st + undo, 1, seq, a, IDLE_END, ver[a]))
                    continue
            if pending[a] >= row_end[a]:
                finish(a)
            else:
                decide(a)
        else:
            if pending[a] >= row_end[a]:
                finish(a)
            else:
                decide(a)
    sim._dur_u, sim._dur_i = dur_u, dur_i
    _store(sim, now, running, anchor_t, anchor_s, paused_step, seq, n_active, n_blocked, n_done)
    sim.end_us = now
    sim.end_step = (anchor_s - ((anchor_t - now) // sps)) if running else paused_step

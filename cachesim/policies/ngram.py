"""The paper's n-gram plan cache (:class:`~cachesim.policies.agenticcache.AgenticCacheConfig`)
as compiled hooks over arrays, for the single replay engine.

The semantics are those of the former list-based ``NgramCache`` (described in the module
docstring of :mod:`cachesim.policies.agenticcache`; its readable copy is the test oracle
``tests/ngram_oracle.py``): lookup, ranges as evidence with ``min_obs`` and clock fields,
importance ``N_conf / N_cand`` with ``candidates`` ``available`` or ``cache``, the scoring
presets, ``min_share``, shared and per-role caches, ``capacity`` with ``lru``/``lfu`` eviction,
confirm/correct/insert, counts reaching 0 dropping an entry. Two tie rules are explicit instead
of following the order of a Python dict as that cache did:

- **Prediction ties.** A lookup visits the admitted candidates of the context in ascending
  plan-type order. Equal scores go to the larger count; each further candidate tied with the
  current choice on both (the ``ties``-th so far, counting the current choice as the first)
  replaces it when ``u * ties < 1``, ``u`` one uniform of the policy stream
  (:data:`~cachesim.draws.S_POLICY`) drawn per tie met: a uniform choice among the tied
  candidates (reservoir sampling), deterministic for a seed.
- **Eviction.** Inserting into a full cache first evicts the entry with the smallest key, ``(last
  use,)`` under ``lru`` and ``(uses, last use)`` under ``lfu``, ties (only entries never used
  since the warm start can tie) broken by the smallest ``(context, next plan type)``.

Layers. :func:`prepare` (plain Python) compiles one episode's warm start for the structural
knobs into :data:`PolicyData`, read-only arrays and ints. :func:`pack` packs the numeric knobs
that configurations replayed together may vary (:data:`KI_MODE` ... in the int vector ``ki``,
:data:`KF_MIN_SHARE` in the float vector ``kf``). :func:`alloc` builds one replay job's
:data:`PolicyState`; the other hooks change it and allocate nothing.

State. Entries live in a pool (``ei[e, E_*]`` and the ranges ``lo[e]``, ``hi[e]``); the entries of
one (cache, context) form a singly linked list sorted by next plan type, from ``head[cache,
context]`` (dense: there are ``(n_types + 1) ** (order - 1)`` contexts), so a lookup touches only
the entries of its context. Removed entries go to a free list and are reused. The pool holds the
seeds and ``hint`` learned entries; when it runs out, the entry is not added and
:func:`error` says 1, and the engine replays the job again with a larger hint.

A seeded entry's ranges always filter (its observation count starts at :data:`SEEDED`); a learned
entry's filter once it rests on ``min_obs`` observations.

``scoring`` as a function: mode :data:`MODE_FN` calls the module global :func:`score_fn`, which
the engine rebinds to the function in its interpreted mode (``NUMBA_DISABLE_JIT``); compiled,
it returns NaN (never a best score).

Every hook also runs as plain Python (``NUMBA_DISABLE_JIT=1``) with the same results.

Speed (a lookup about 40 ns, a learning update about 30 ns on the bundled TDW-MAT traces, in a
compiled loop). Two things matter. The hooks that allocate nothing are compiled without
reference counting (``_nrt=False``): with it, numba increfs and decrefs every array of a
namedtuple argument it reads, and in a function with branches as many as a lookup's its
reference-count pruning fails, which cost 5-8 times the lookup itself. And the hooks stay small
enough for the compiler to inline them into the caller, doing rare work (a new entry, an
eviction, widening ranges) in helpers that take only the arrays they need: a call that is not
inlined passes every field of every array of its namedtuple arguments. The lookup
(:func:`predict`) is too large for the compiler's own inlining, so numba inlines it
(``inline="always"``): called, 57 % of the deciding function's own time in a moonshot task went to
copying its arguments, and its tasks' kernel took 1.08 times as long (2026-12-25).
"""

from __future__ import annotations

import itertools
import math
from collections import namedtuple

import numpy as np
from numba import njit

from cachesim.draws import S_POLICY, uniform
from cachesim.episode_data import EpisodeData
from cachesim.errors import ConfigError
from cachesim.policies.agenticcache import CANDIDATES, EVICTIONS, SCORINGS, AgenticCacheConfig
from cachesim.policies.base import RELAX_BY_COUNT, RELAX_FAST_RATE1, RELAX_FROZEN
from cachesim.prefill import STEP_FIELD
from cachesim.warmstart import WarmStart

BIG = 1 << 62
"""An unbounded range end."""
SEEDED = 1 << 40
"""The observation count of a seeded entry: enough for any ``min_obs``."""

MODE_CI, MODE_C, MODE_I, MODE_FN = range(4)
# ki: int knobs; kf: float knobs
KI_MODE, KI_MIN_OBS, KI_CAPACITY, KI_LFU, KI_BY_AVAILABLE = range(5)
N_KI = 5
KF_MIN_SHARE = 0
N_KF = 1
# pool entry columns ei[e, ...]
E_NEXT, E_COUNT, E_LAST, E_USES, E_OBS, E_LINK = range(6)
N_E = 6
# scalars s[...]
S_TICK, S_TOP, S_FREE, S_ERR = range(4)
N_S = 4

PolicyData = namedtuple("PolicyData", [
    "n_types",      # plan types T
    "B",            # context base T + 1 (T: before the episode start)
    "mod",          # contexts B ** (order - 1)
    "start_ctx",    # every agent's context at the episode start
    "n_caches",
    "M",            # [rows, fields] the filter fields' values at each decision
    "clock",        # [fields] 1 for a clock field
    "avail",        # [rows] bit mask of the types a lookup may return (all with respect_available off)
    "cand_off",     # [rows + 1] offsets into cand_types
    "cand_types",   # the types each row makes candidates of (N_cand, candidates=available)
    "cache_of",     # [agents] the cache each agent uses
    "cache_role",   # [caches] the warm-start group each cache starts from
    "seed_off",     # [groups + 1] offsets of each group's seeds
    "seed_ctx",     # [seeds] sorted by (context, next) within a group
    "seed_next",
    "seed_count",
    "seed_lo",      # [seeds, fields]
    "seed_hi",
    "nconf0",       # [groups, T] selection statistics: N_conf
    "ncand0",       # [groups, T] N_cand
    "n_seeded",     # seeds over all caches (pool entries the warm start takes)
    "unknown_seeds",  # seeds naming a type or context the episode does not have (not loaded)
    "field_bytes",  # entry_bytes
])
"""Read-only arrays of one (episode, warm start, structural knobs) (see the module docstring)."""

PolicyState = namedtuple("PolicyState", [
    "ctx",       # [agents] current n-gram context
    "cache_of",  # [agents] (pd.cache_of)
    "head",      # [caches, contexts] first entry (-1: none)
    "n",         # [caches] entries
    "nconf",     # [caches, T]
    "ncand",     # [caches, T]
    "ei",        # [pool, N_E] E_* columns
    "lo",        # [pool, fields]
    "hi",        # [pool, fields]
    "s",         # [N_S] S_* scalars
])
"""The mutable caches of one replay job (one episode x one configuration)."""


# ---- Python side: the warm start, the knobs --------------------------------------------------

def _filter_matrix(data: EpisodeData, fields: list[str]) -> np.ndarray:
    info = data.info
    names = list(info.field_names)
    cols = []
    for f in fields:
        if f == STEP_FIELD and f not in names:
            cols.append(np.asarray(data.start, dtype=np.int64))
        elif f in names:
            cols.append(data.meta[:, names.index(f)].astype(np.int64))
        else:
            raise ConfigError(f"agenticcache policy: filter field {f!r} is not recorded by episode "
                              f"{info.episode_id!r} (fields: {', '.join(names) or 'none'}; or {STEP_FIELD!r})")
    if not cols:
        return np.zeros((data.n_rows, 0), dtype=np.int64)
    return np.ascontiguousarray(np.stack(cols, axis=1), dtype=np.int64)


def _role_seeds(data: EpisodeData, warm: WarmStart, cfg: AgenticCacheConfig, fields: list[str],
                role: str | None) -> tuple[list[tuple[int, int, int, list[int], list[int]]], list[int], list[int], int]:
    """The warm start of one role's caches: ``(ctx, next, count, lo, hi)`` rows sorted by
    ``(ctx, next)`` (merged over seeds and context aliases, cut to ``capacity`` by ``(-count,
    ctx, next)``), the selection counts ``N_conf``, ``N_cand`` and the seeds not loaded."""
    T = data.n_types
    B = T + 1
    type_id = {t: i for i, t in enumerate(data.info.plan_types)}
    conf = [0] * T
    cand = [0] * T
    for name, (c, k) in warm.selection_for(role).items():
        t = type_id.get(name)
        if t is not None:
            cand[t] += c
            conf[t] += k

    def context_name(plan_type: str) -> str:
        a = warm.aliases
        return a.get((role, plan_type)) or a.get((None, plan_type)) or plan_type

    unknown = 0
    merged: dict[tuple[int, int], list] = {}
    for seed in warm.seeds_for(role):
        nxt = type_id.get(seed.next)
        if nxt is None or len(seed.context) != cfg.order - 1:
            unknown += 1
            continue
        options: list[list[int]] = []
        for name in seed.context:
            ids = [T] if name is None else [i for t, i in type_id.items() if context_name(t) == name]
            if not ids:
                break
            options.append(ids)
        else:
            lo = [-BIG] * len(fields)
            hi = [BIG] * len(fields)
            for i, f in enumerate(fields):
                r = seed.ranges.get(f)
                if r is not None:
                    lo[i], hi[i] = math.floor(r[0]), math.ceil(r[1])
            for combo in itertools.product(*options):
                ctx = 0
                for t in combo:
                    ctx = ctx * B + t
                old = merged.get((ctx, nxt))
                if old is None:
                    merged[(ctx, nxt)] = [ctx, nxt, seed.count, lo, hi]
                else:
                    old[2] += seed.count
                    old[3] = [min(x, y) for x, y in zip(old[3], lo, strict=True)]
                    old[4] = [max(x, y) for x, y in zip(old[4], hi, strict=True)]
            continue
        unknown += 1
    items = sorted(merged.values(), key=lambda e: (-e[2], e[0], e[1]))
    if cfg.capacity:
        items = items[:cfg.capacity]
    rows = sorted((tuple(e) for e in items), key=lambda e: (e[0], e[1]))
    return rows, conf, cand, unknown


def prepare(data: EpisodeData, warm: WarmStart | None, cfg: AgenticCacheConfig) -> PolicyData:
    """The arrays the hooks read for one episode, warm start and the structural knobs
    (``order``, ``fields``, ``clock_fields``, ``shared``, ``respect_available``, ``capacity``
    for the seeds kept)."""
    if warm is None:
        warm = WarmStart.cold(cfg.order)
    elif warm.order != cfg.order:
        raise ConfigError(f"agenticcache policy: warm start is for order {warm.order}, the cache has order {cfg.order}")
    i64 = np.int64
    T = data.n_types
    B = T + 1
    start_ctx = 0
    for _ in range(cfg.order - 1):
        start_ctx = start_ctx * B + T
    fields = list(cfg.fields) if cfg.fields is not None else list(data.info.field_names)
    M = _filter_matrix(data, fields)
    nf = len(fields)
    clock = np.asarray([1 if f in cfg.clock_fields else 0 for f in fields], dtype=i64)
    avail = np.asarray(data.avail if cfg.respect_available else [data.all_types_mask] * data.n_rows, dtype=i64)
    cand_off = np.zeros(data.n_rows + 1, dtype=i64)
    cand_off[1:] = np.cumsum([len(ts) for ts in data.avail_types], dtype=i64)
    cand_types = np.asarray([t for ts in data.avail_types for t in ts], dtype=i64)

    groups: list[str | None] = [None] if cfg.shared else sorted(set(data.roles))
    if cfg.shared:
        cache_of = np.zeros(data.n_agents, dtype=i64)
        cache_role = np.zeros(1, dtype=i64)
    else:
        cache_of = np.arange(data.n_agents, dtype=i64)
        cache_role = np.asarray([groups.index(r) for r in data.roles], dtype=i64)
    seed_off = np.zeros(len(groups) + 1, dtype=i64)
    rows_all: list[tuple] = []
    nconf0 = np.zeros((len(groups), T), dtype=i64)
    ncand0 = np.zeros((len(groups), T), dtype=i64)
    unknown = 0
    for g, role in enumerate(groups):
        rows, conf, cand, unk = _role_seeds(data, warm, cfg, fields, role)
        rows_all.extend(rows)
        seed_off[g + 1] = seed_off[g] + len(rows)
        nconf0[g] = conf
        ncand0[g] = cand
        unknown += unk
    n = len(rows_all)
    sizes = np.diff(seed_off)
    return PolicyData(
        n_types=T, B=B, mod=B ** (cfg.order - 1), start_ctx=start_ctx, n_caches=len(cache_role),
        M=M, clock=clock, avail=avail, cand_off=cand_off, cand_types=cand_types,
        cache_of=cache_of, cache_role=cache_role, seed_off=seed_off,
        seed_ctx=np.asarray([r[0] for r in rows_all], dtype=i64),
        seed_next=np.asarray([r[1] for r in rows_all], dtype=i64),
        seed_count=np.asarray([r[2] for r in rows_all], dtype=i64),
        seed_lo=np.asarray([r[3] for r in rows_all], dtype=i64).reshape(n, nf),
        seed_hi=np.asarray([r[4] for r in rows_all], dtype=i64).reshape(n, nf),
        nconf0=nconf0, ncand0=ncand0,
        n_seeded=int(sizes[cache_role].sum()),
        unknown_seeds=unknown,
        field_bytes=4 + sum(data.field_sizes.get(f, 4 if f == STEP_FIELD else 0) for f in fields),
    )


def pack(cfg: AgenticCacheConfig) -> tuple[np.ndarray, np.ndarray]:
    """The numeric knobs ``(ki, kf)`` (see :data:`KI_MODE` ...)."""
    ki = np.zeros(N_KI, dtype=np.int64)
    ki[KI_MODE] = MODE_FN if callable(cfg.scoring) else SCORINGS.index(cfg.scoring)
    ki[KI_MIN_OBS] = cfg.min_obs
    ki[KI_CAPACITY] = cfg.capacity or 0
    ki[KI_LFU] = EVICTIONS.index(cfg.eviction)
    ki[KI_BY_AVAILABLE] = int(cfg.candidates == CANDIDATES[0])
    kf = np.zeros(N_KF, dtype=np.float64)
    kf[KF_MIN_SHARE] = cfg.min_share
    return ki, kf


def entry_bytes(pd: PolicyData) -> int:
    """Bytes of one entry: 4 + the filter fields' ``size_bytes`` (``step``: 4)."""
    return pd.field_bytes


def entries(ps: PolicyState, a: int) -> list[tuple[int, int, int, list[int], list[int]]]:
    """Agent ``a``'s cache as ``(context, next, count, lo, hi)`` rows sorted by ``(context, next)``."""
    c = int(ps.cache_of[a])
    ei, lo, hi = ps.ei, ps.lo, ps.hi
    out = []
    for ctx in range(ps.head.shape[1]):
        e = int(ps.head[c, ctx])
        while e != -1:
            out.append((ctx, int(ei[e, E_NEXT]), int(ei[e, E_COUNT]), lo[e].tolist(), hi[e].tolist()))
            e = int(ei[e, E_LINK])
    return out


# ---- compiled hooks --------------------------------------------------------------------------

@njit
def score_fn(count, n_conf, n_cand):
    """The score of ``scoring`` as a function (mode :data:`MODE_FN`): rebound by the engine in its
    interpreted mode; compiled, NaN."""
    return math.nan


@njit
def alloc(pd, ki, kf, n_agents, hint):
    """Fresh caches from the warm start, with room for ``hint`` learned entries. The pool's rows
    past the seeded ones are not zeroed (zeroing them was a sixth of a short replay): a row is
    read only once :func:`_add` has written it in full."""
    nf = pd.M.shape[1]
    size = pd.n_seeded + max(hint, 0)
    ei = np.empty((size, N_E), dtype=np.int64)
    lo = np.empty((size, nf), dtype=np.int64)
    hi = np.empty((size, nf), dtype=np.int64)
    head = np.full((pd.n_caches, pd.mod), -1, dtype=np.int64)
    n = np.zeros(pd.n_caches, dtype=np.int64)
    T = pd.n_types
    nconf = np.zeros((pd.n_caches, T), dtype=np.int64)
    ncand = np.zeros((pd.n_caches, T), dtype=np.int64)
    e = 0
    for c in range(pd.n_caches):
        g = pd.cache_role[c]
        for t in range(T):
            nconf[c, t] = pd.nconf0[g, t]
            ncand[c, t] = pd.ncand0[g, t]
        prev = -1
        prev_ctx = -1
        for j in range(pd.seed_off[g], pd.seed_off[g + 1]):
            ctx = pd.seed_ctx[j]
            ei[e, E_NEXT] = pd.seed_next[j]
            ei[e, E_COUNT] = pd.seed_count[j]
            ei[e, E_LAST] = 0
            ei[e, E_USES] = 0
            ei[e, E_OBS] = SEEDED
            ei[e, E_LINK] = -1
            for i in range(nf):
                lo[e, i] = pd.seed_lo[j, i]
                hi[e, i] = pd.seed_hi[j, i]
            if ctx != prev_ctx:
                head[c, ctx] = e
            else:
                ei[prev, E_LINK] = e
            prev = e
            prev_ctx = ctx
            e += 1
        n[c] = pd.seed_off[g + 1] - pd.seed_off[g]
    s = np.zeros(N_S, dtype=np.int64)
    s[S_TOP] = e
    s[S_FREE] = -1
    ctxs = np.full(n_agents, pd.start_ctx, dtype=np.int64)
    return PolicyState(ctxs, pd.cache_of, head, n, nconf, ncand, ei, lo, hi, s)


@njit(_nrt=False)
def context(ps, a):
    """Agent ``a``'s current n-gram context."""
    return ps.ctx[a]


@njit(_nrt=False)
def executed(ps, pd, ki, a, t):
    """Agent ``a`` started a plan of type ``t``: its context advances."""
    ps.ctx[a] = (ps.ctx[a] * pd.B + t) % pd.mod


@njit(_nrt=False)
def size(ps, a):
    """Entries in the cache agent ``a`` uses."""
    return ps.n[ps.cache_of[a]]


@njit(_nrt=False)
def error(ps):
    """1 when the entry pool ran out (the job must be replayed with a larger hint), else 0."""
    return ps.s[S_ERR]


@njit(_nrt=False, inline="always")
def predict(ps, pd, ki, kf, dr, a, ctx, row, exclude, relax, fast):
    """The best admitted, executable entry of ``ctx`` for decision ``row`` (types in the bit
    mask ``exclude`` are not candidates): its plan type, or -1 (a miss). ``relax``
    (:data:`cachesim.policies.base.RELAX_REPEAT`...): 0, ranges filter; 1, a second lookup after
    a miss, in which ranges admit every state (it repeats the lookup before it, so it counts no
    candidacy); 2, a lookup in which ranges admit every state (a cache without range filters);
    with the flag 4, candidates rank by count alone (``scoring="C"``); with 8, importance is the
    warm start's selection rate (``N_conf / N_cand`` of the seeds; 0.5 for a type they never
    counted) and nothing is counted; with 16, a candidate of importance 1.0 ranks before the
    others, as does any candidate whose type is in the bit mask ``fast``."""
    ei = ps.ei
    lo = ps.lo
    hi = ps.hi
    nconf = ps.nconf
    ncand = ps.ncand
    M = pd.M
    mode = MODE_C if relax & RELAX_BY_COUNT else ki[KI_MODE]
    frozen = relax & RELAX_FROZEN
    rate1 = relax & RELAX_FAST_RATE1
    relax &= RELAX_BY_COUNT - 1
    count_cand = relax != 1 and not frozen
    min_obs = ki[KI_MIN_OBS]
    by_available = ki[KI_BY_AVAILABLE]
    min_share = kf[KF_MIN_SHARE]
    c = ps.cache_of[a]
    g = pd.cache_role[c]
    best = -1
    e = ps.head[c, ctx]
    if e != -1:
        nf = M.shape[1]
        am = pd.avail[row] & ~exclude
        bs = -math.inf
        bc = 0
        bf = False
        ties = 0
        total = 0
        while e != -1:
            t = ei[e, E_NEXT]
            if (am >> t) & 1:
                ok = True
                if relax == 0 and ei[e, E_OBS] >= min_obs:
                    for i in range(nf):
                        x = M[row, i]
                        if x < lo[e, i] or x > hi[e, i]:
                            ok = False
                            break
                if ok:
                    cnt = ei[e, E_COUNT]
                    if frozen:
                        k = pd.ncand0[g, t]
                        nc = pd.nconf0[g, t]
                        rate = nc / k if k else 0.5
                    else:
                        k = ncand[c, t]
                        nc = nconf[c, t]
                        rate = nc / k if k else 1.0
                    if mode == MODE_CI:
                        sc = cnt * rate if (k or frozen) else float(cnt)
                    elif mode == MODE_C:
                        sc = float(cnt)
                    elif mode == MODE_I:
                        sc = rate
                    else:
                        sc = float(score_fn(cnt, nc, k))
                    if not by_available and count_cand:
                        ncand[c, t] = k + 1
                    total += cnt
                    f = ((fast >> t) & 1) == 1 or (rate1 != 0 and k > 0 and nc >= k)
                    if (f and not bf) or (f == bf and (sc > bs or (sc == bs and cnt > bc))):
                        best = e
                        bs = sc
                        bc = cnt
                        bf = f
                        ties = 1
                    elif f == bf and sc == bs and cnt == bc:
                        ties += 1
                        if uniform(dr, S_POLICY) * ties < 1.0:
                            best = e
            e = ei[e, E_LINK]
        if best != -1 and not bf and min_share != 0.0 and ei[best, E_COUNT] < min_share * total:
            best = -1
    if by_available and count_cand:
        for j in range(pd.cand_off[row], pd.cand_off[row + 1]):
            ncand[c, pd.cand_types[j]] += 1
    if best == -1:
        return -1
    if ki[KI_CAPACITY]:
        ps.s[S_TICK] += 1
        ei[best, E_LAST] = ps.s[S_TICK]
        ei[best, E_USES] += 1
    return ei[best, E_NEXT]


@njit(_nrt=False)
def _locate(ei, head, c, ctx, t):
    """``(prev, e)``: the entry ``<ctx -> t>`` of cache ``c`` (-1: none) and the last entry of
    the context before type ``t`` (-1: none)."""
    prev = -1
    e = head[c, ctx]
    while e != -1:
        nx = ei[e, E_NEXT]
        if nx == t:
            return prev, e
        if nx > t:
            break
        prev = e
        e = ei[e, E_LINK]
    return prev, -1


@njit(_nrt=False)
def _unlink(ei, head, n, s, c, ctx, prev, e):
    """Remove entry ``e`` (after ``prev``, -1: the first) of context ``ctx`` of cache ``c``."""
    if prev == -1:
        head[c, ctx] = ei[e, E_LINK]
    else:
        ei[prev, E_LINK] = ei[e, E_LINK]
    ei[e, E_LINK] = s[S_FREE]
    s[S_FREE] = e
    n[c] -= 1


@njit(_nrt=False)
def _evict(ei, head, n, s, c, lfu):
    """Remove the entry of cache ``c`` with the smallest ``(last,)`` (lru) or ``(uses, last)``
    (lfu), ties by the smallest ``(context, next)``."""
    victim = -1
    v_prev = -1
    v_ctx = -1
    k1 = 0
    k2 = 0
    for ctx in range(head.shape[1]):
        prev = -1
        e = head[c, ctx]
        while e != -1:
            a1 = ei[e, E_USES] if lfu else ei[e, E_LAST]
            a2 = ei[e, E_LAST] if lfu else 0
            if victim == -1 or a1 < k1 or (a1 == k1 and a2 < k2):
                victim, v_prev, v_ctx, k1, k2 = e, prev, ctx, a1, a2
            prev = e
            e = ei[e, E_LINK]
    if victim != -1:
        _unlink(ei, head, n, s, c, v_ctx, v_prev, victim)


@njit(_nrt=False)
def _add(ei, lo, hi, head, n, s, M, clock, cap, lfu, c, ctx, row, t, count):
    """Add the absent entry ``<ctx -> t>`` with ``count`` at the state of ``row`` (evicting first
    when the cache is full; the error flag raised when the pool is used up)."""
    if cap and n[c] >= cap:
        _evict(ei, head, n, s, c, lfu)
    prev, _ = _locate(ei, head, c, ctx, t)
    e = s[S_FREE]
    if e != -1:
        s[S_FREE] = ei[e, E_LINK]
    elif s[S_TOP] < ei.shape[0]:
        e = s[S_TOP]
        s[S_TOP] = e + 1
    else:
        s[S_ERR] = 1
        return
    ei[e, E_NEXT] = t
    ei[e, E_COUNT] = count
    ei[e, E_LAST] = s[S_TICK]
    ei[e, E_USES] = 0
    ei[e, E_OBS] = 1
    for i in range(M.shape[1]):
        if clock[i]:
            lo[e, i] = -BIG
            hi[e, i] = BIG
        else:
            lo[e, i] = M[row, i]
            hi[e, i] = M[row, i]
    if prev == -1:
        ei[e, E_LINK] = head[c, ctx]
        head[c, ctx] = e
    else:
        ei[e, E_LINK] = ei[prev, E_LINK]
        ei[prev, E_LINK] = e
    n[c] += 1


@njit(_nrt=False)
def _widen(lo, hi, M, clock, e, row):
    """Widen entry ``e``'s ranges to the state of ``row``; on a clock field a value beyond a
    bound lifts the bound."""
    for i in range(M.shape[1]):
        x = M[row, i]
        if clock[i]:
            if x < lo[e, i]:
                lo[e, i] = -BIG
            if x > hi[e, i]:
                hi[e, i] = BIG
        elif x < lo[e, i]:
            lo[e, i] = x
        elif x > hi[e, i]:
            hi[e, i] = x


@njit(_nrt=False)
def _lower(ei, head, n, s, c, ctx, t, floor):
    """``C - 1`` for ``<ctx -> t>`` if present: dropped at 0 (``floor`` 0), or never below
    ``floor``."""
    prev, e = _locate(ei, head, c, ctx, t)
    if e != -1:
        if floor <= 0:
            ei[e, E_COUNT] -= 1
            if ei[e, E_COUNT] <= 0:
                _unlink(ei, head, n, s, c, ctx, prev, e)
        elif ei[e, E_COUNT] > floor:
            ei[e, E_COUNT] -= 1


# The hooks below stay small so that a caller's compiler inlines them; the work is done by the
# helpers above, which take only the arrays they need (a namedtuple argument is passed as all its
# arrays' fields).

@njit(_nrt=False)
def _learn(ps, pd, ki, c, ctx, row, t, add):
    """Add ``<ctx -> t>`` with count ``add`` at the state of ``row``, or raise its count by ``add``
    and widen its ranges to that state (one more observation)."""
    ei = ps.ei
    M = pd.M
    ps.s[S_TICK] += 1
    _, e = _locate(ei, ps.head, c, ctx, t)
    if e == -1:
        _add(ei, ps.lo, ps.hi, ps.head, ps.n, ps.s, M, pd.clock, ki[KI_CAPACITY], ki[KI_LFU], c, ctx, row, t, add)
        return
    ei[e, E_COUNT] += add
    ei[e, E_LAST] = ps.s[S_TICK]
    ei[e, E_OBS] += 1
    lo = ps.lo
    hi = ps.hi
    for i in range(M.shape[1]):
        x = M[row, i]
        if x < lo[e, i] or x > hi[e, i]:
            _widen(lo, hi, M, pd.clock, e, row)
            break


@njit(_nrt=False)
def confirm(ps, pd, ki, kf, a, ctx, row, t, add):
    """The LLM's answer ``t`` was executed after ``ctx``: ``C + add`` (a new entry if none) and
    ``N_conf + 1``."""
    c = ps.cache_of[a]
    ps.nconf[c, t] += 1
    ei = ps.ei
    _, e = _locate(ei, ps.head, c, ctx, t)
    ps.s[S_TICK] += 1
    if e == -1:
        _add(ei, ps.lo, ps.hi, ps.head, ps.n, ps.s, pd.M, pd.clock, ki[KI_CAPACITY], ki[KI_LFU], c, ctx, row, t, add)
    else:
        ei[e, E_COUNT] += add
        ei[e, E_LAST] = ps.s[S_TICK]


@njit(_nrt=False)
def correct(ps, pd, ki, kf, a, ctx, row, answer, wrong, add, floor):
    """The LLM answered ``answer`` where the cache had ``wrong`` (-1: none): the answer is
    learned at ``row``'s state (``C + add``), the wrong entry's count lowered (dropped at 0, or
    kept at ``floor`` at least)."""
    c = ps.cache_of[a]
    ps.nconf[c, answer] += 1
    _learn(ps, pd, ki, c, ctx, row, answer, add)
    if wrong >= 0 and wrong != answer:
        _lower(ps.ei, ps.head, ps.n, ps.s, c, ctx, wrong, floor)


@njit(_nrt=False)
def insert(ps, pd, ki, kf, a, ctx, row, t, add):
    """A miss answered ``t``: learned at ``row``'s state (``C + add``), ``N_conf + 1``."""
    c = ps.cache_of[a]
    ps.nconf[c, t] += 1
    _learn(ps, pd, ki, c, ctx, row, t, add)

"""The paper's plan cache: n-gram transition entries with counts and metadata ranges.

An entry is ``<context -> next>`` (context: the agent's ``order - 1`` last executed plan types,
a 2-gram ``<P_i -> P_j>`` by default) with a count ``C`` and, per filter field, the min/max of
the task state at which it was seen. A lookup keeps the entries of the context whose ranges
contain the pending decision's state (and whose plan type is executable there, when the trace
records it), scores each ``C * I`` with the importance ``I = N_conf / N_cand`` of its plan type
(``N_cand``: lookups in which the type was a candidate; ``N_conf``: LLM answers that chose it;
``I = 1`` while ``N_cand = 0``), and returns the best; ties are broken uniformly at random with
the run's generator (deterministic for a seed).

Learning: a confirmation raises ``C`` and ``N_conf``; a correction adds the answer's entry (or
raises its ``C`` and widens its ranges to the state) and lowers the wrong entry's ``C`` (an
entry whose count reaches 0 is dropped); a miss inserts the answer like a correction. With a
``capacity``, inserting into a full cache first evicts the least recently used (``lru``) or
least used (``lfu``, ties by recency) entry. Caches are per agent (seeded with the entries of
the agent's role and the role-less ones) or one ``shared`` by all agents of an episode; every
episode starts again from the warm start.

Speed: the range filter is precomputed per entry as a byte per decision row of the episode
(``admit[row]``), recomputed only when the entry's ranges widen, so a lookup costs one byte
read per entry of the context.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cachesim.engine.data import EpisodeData
from cachesim.errors import ConfigError
from cachesim.policies.base import MISS, POLICIES, Policy
from cachesim.policies.prefill_build import Seed, WarmStart
from cachesim.prefill import STEP_FIELD

SCORINGS = ("C*I", "C", "I")
EVICTIONS = ("lru", "lfu")
_BIG = 1 << 62

# entry layout (a list, for speed)
NEXT, COUNT, LO, HI, ADMIT, LAST, USES = range(7)


@POLICIES.register("agenticcache")
@dataclass(frozen=True)
class AgenticCacheConfig:
    """Knobs of the n-gram cache (see the module docstring).

    ``order``: n-gram order 1..3. ``scoring``: ``C*I``, ``C``, ``I`` or a function
    ``(count, n_conf, n_cand) -> float``. ``fields``: the metadata fields that filter (None: all
    of the episode's; ``step`` names the decision's step). ``capacity``: max entries per cache
    (None: unbounded) with ``eviction`` ``lru`` or ``lfu``. ``shared``: one cache for all agents.
    ``respect_available``: skip candidates not executable at the decision (when recorded).
    ``min_share``: predict only when the chosen entry holds at least this share of the
    candidates' counts (0: always predict the best, the paper's rule); below it, a miss.
    """

    name: ClassVar[str] = "agenticcache"
    order: int = 2
    scoring: str | Callable[[int, int, int], float] = "C*I"
    fields: tuple[str, ...] | None = None
    capacity: int | None = None
    eviction: str = "lru"
    shared: bool = False
    respect_available: bool = True
    min_share: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_share <= 1.0:
            raise ConfigError(f"agenticcache policy: min_share must be in [0, 1]; got {self.min_share!r}")
        if self.order not in (1, 2, 3):
            raise ConfigError(f"agenticcache policy: order must be 1, 2 or 3; got {self.order!r}")
        if isinstance(self.scoring, str) and self.scoring not in SCORINGS:
            raise ConfigError(f"agenticcache policy: scoring must be one of {SCORINGS} or a function; got {self.scoring!r}")
        if self.capacity is not None and self.capacity < 1:
            raise ConfigError(f"agenticcache policy: capacity must be >= 1 or None; got {self.capacity!r}")
        if self.eviction not in EVICTIONS:
            raise ConfigError(f"agenticcache policy: eviction must be one of {EVICTIONS}; got {self.eviction!r}")

    def build(self, warm: WarmStart | None) -> Policy:
        if warm is not None and warm.order != self.order:
            raise ConfigError(f"agenticcache policy: warm start is for order {warm.order}, the cache has order {self.order}")
        return NgramCache(self, warm or WarmStart.cold(self.order))


class NgramCache:
    """The policy built from :class:`AgenticCacheConfig`."""

    def __init__(self, cfg: AgenticCacheConfig, warm: WarmStart) -> None:
        self.cfg = cfg
        self.warm = warm
        self.order = cfg.order
        if callable(cfg.scoring):
            self.mode, self.score_fn = 3, cfg.scoring
        else:
            self.mode, self.score_fn = SCORINGS.index(cfg.scoring), None
        self.capacity = cfg.capacity or 0
        self.lfu = cfg.eviction == "lfu"
        self.min_share = cfg.min_share
        self.unknown_seeds = 0
        self._compiled_cache: dict[tuple, tuple] = {}

    # ---- episode start -----------------------------------------------------------------

    def begin(self, data: EpisodeData, rng: np.random.Generator) -> None:
        self.data = data
        info = data.info
        T = data.n_types
        self.B = T + 1
        self.mod = self.B ** (self.order - 1)
        start_ctx = 0
        for _ in range(self.order - 1):
            start_ctx = start_ctx * self.B + T
        self.start_ctx = start_ctx
        names = list(info.field_names)
        fields = list(self.cfg.fields) if self.cfg.fields is not None else names
        cols = []
        for f in fields:
            if f == STEP_FIELD and f not in names:
                cols.append(np.asarray(data.start, dtype=np.int64))
            elif f in names:
                cols.append(data.meta[:, names.index(f)])
            else:
                raise ConfigError(f"agenticcache policy: filter field {f!r} is not recorded by episode "
                                  f"{info.episode_id!r} (fields: {', '.join(names) or 'none'}; or {STEP_FIELD!r})")
        self.fields = fields
        self.M = np.stack(cols, axis=1) if cols else np.zeros((data.n_rows, 0), dtype=np.int64)
        self.ones = b"\x01" * data.n_rows
        self.field_bytes = 4 + sum(data.field_sizes.get(f, 4 if f == STEP_FIELD else 0) for f in fields)
        self.avail = data.avail
        self.all_mask = data.all_types_mask
        self.type_id = {t: i for i, t in enumerate(info.plan_types)}
        n_agents = data.n_agents
        if self.cfg.shared:
            self.cache_of = [0] * n_agents
            roles: list[str | None] = [None]
        else:
            self.cache_of = list(range(n_agents))
            roles = list(data.roles)
        self.groups: list[dict[int, list[list]]] = []
        self.n: list[int] = []
        self.nconf: list[list[int]] = []
        self.ncand: list[list[int]] = []
        self.tick = 0
        self._admits: dict[tuple, list[bytes]] = {}
        for role in roles:
            self._new_cache(role)
        self.ctx = [start_ctx] * n_agents
        self._u: list[float] = []
        self._ui = 0
        self.rng = rng

    def _compiled(self, role: str | None) -> tuple:
        """The warm start for ``role``: ``(ctx, next, count)`` rows, their ranges stacked as
        ``lo``/``hi`` arrays ``[entries, fields]``, and the selection counts; compiled once per
        plan-type list and filter fields."""
        key = (self.data.info.plan_types, tuple(self.fields), role)
        hit = self._compiled_cache.get(key)
        if hit is not None:
            return hit
        T = self.data.n_types
        conf = [0] * T
        cand = [0] * T
        for name, (c, k) in self.warm.selection_for(role).items():
            t = self.type_id.get(name)
            if t is not None:
                cand[t] += c
                conf[t] += k
        merged: dict[tuple[int, int], list] = {}
        for seed in self.warm.seeds_for(role):
            keys = self._seed_keys(seed, role)
            if not keys:
                continue
            lo, hi = self._seed_ranges(seed)
            for ctx, nxt in keys:
                old = merged.get((ctx, nxt))
                if old is None:
                    merged[(ctx, nxt)] = [ctx, nxt, seed.count, lo, hi]
                else:
                    old[2] += seed.count
                    old[3] = np.minimum(old[3], lo)
                    old[4] = np.maximum(old[4], hi)
        items = sorted(merged.values(), key=lambda e: (-e[2], e[0], e[1]))
        if self.capacity:
            items = items[:self.capacity]
        rows = sorted(items, key=lambda e: (e[0], e[1]))
        k = len(self.fields)
        lo = np.stack([e[3] for e in rows]) if rows else np.zeros((0, k), dtype=np.int64)
        hi = np.stack([e[4] for e in rows]) if rows else np.zeros((0, k), dtype=np.int64)
        out = ([(e[0], e[1], e[2]) for e in rows], lo, hi, conf, cand)
        self._compiled_cache[key] = out
        return out

    def _new_cache(self, role: str | None) -> None:
        rows, lo, hi, conf, cand = self._compiled(role)
        akey = (role, id(self.M))
        admits = self._admits.get(akey)
        if admits is None:
            n = self.data.n_rows
            if rows and lo.shape[1]:
                M = self.M[None, :, :]
                flat = ((M >= lo[:, None, :]) & (M <= hi[:, None, :])).all(axis=2).tobytes()
                admits = [flat[i * n:(i + 1) * n] for i in range(len(rows))]
            else:
                admits = [self.ones] * len(rows)
            self._admits[akey] = admits
        groups: dict[int, list[list]] = {}
        for i, (ctx, nxt, count) in enumerate(rows):
            e = [nxt, count, lo[i], hi[i], admits[i], 0, 0]
            g = groups.get(ctx)
            if g is None:
                groups[ctx] = [e]
            else:
                g.append(e)
        self.groups.append(groups)
        self.n.append(len(rows))
        self.nconf.append(list(conf))
        self.ncand.append(list(cand))

    def _seed_keys(self, seed: Seed, role: str | None) -> list[tuple[int, int]]:
        nxt = self.type_id.get(seed.next)
        if nxt is None or len(seed.context) != self.order - 1:
            self.unknown_seeds += 1
            return []
        T = self.data.n_types
        options: list[list[int]] = []
        for name in seed.context:
            if name is None:
                options.append([T])
                continue
            ids = [i for t, i in self.type_id.items() if self._context_name(role, t) == name]
            if not ids:
                self.unknown_seeds += 1
                return []
            options.append(ids)
        out = []
        for combo in itertools.product(*options):
            ctx = 0
            for t in combo:
                ctx = ctx * self.B + t
            out.append((ctx, nxt))
        return out

    def _context_name(self, role: str | None, plan_type: str) -> str:
        a = self.warm.aliases
        return a.get((role, plan_type)) or a.get((None, plan_type)) or plan_type

    def _seed_ranges(self, seed: Seed) -> tuple[np.ndarray, np.ndarray]:
        k = len(self.fields)
        lo = np.full(k, -_BIG, dtype=np.int64)
        hi = np.full(k, _BIG, dtype=np.int64)
        for i, f in enumerate(self.fields):
            r = seed.ranges.get(f)
            if r is not None:
                lo[i] = math.floor(r[0])
                hi[i] = math.ceil(r[1])
        return lo, hi

    def _admit(self, lo: np.ndarray, hi: np.ndarray) -> bytes:
        if lo.size == 0:
            return self.ones
        return ((self.M >= lo) & (self.M <= hi)).all(axis=1).tobytes()

    # ---- the protocol ------------------------------------------------------------------

    def context(self, agent: int) -> int:
        return self.ctx[agent]

    def executed(self, agent: int, plan_type: int) -> None:
        self.ctx[agent] = (self.ctx[agent] * self.B + plan_type) % self.mod

    def predict(self, agent: int, ctx: int, row: int) -> int:
        c = self.cache_of[agent]
        group = self.groups[c].get(ctx)
        if not group:
            return MISS
        am = self.avail[row] if self.cfg.respect_available else self.all_mask
        nconf = self.nconf[c]
        ncand = self.ncand[c]
        mode = self.mode
        best = None
        bs = -math.inf
        ties = 0
        total = 0
        for e in group:
            if not e[4][row]:
                continue
            t = e[0]
            if not (am >> t) & 1:
                continue
            k = ncand[t]
            if mode == 0:
                s = e[1] * (nconf[t] / k) if k else float(e[1])
            elif mode == 1:
                s = float(e[1])
            elif mode == 2:
                s = nconf[t] / k if k else 1.0
            else:
                s = float(self.score_fn(e[1], nconf[t], k))
            ncand[t] = k + 1
            total += e[1]
            if s > bs:
                best, bs, ties = e, s, 1
            elif s == bs:
                ties += 1
                if self._uniform() * ties < 1.0:
                    best = e
        if best is None or (self.min_share and best[COUNT] < self.min_share * total):
            return MISS
        self.tick += 1
        best[LAST] = self.tick
        best[USES] += 1
        return best[NEXT]

    def _uniform(self) -> float:
        if self._ui >= len(self._u):
            self._u = self.rng.random(64).tolist()
            self._ui = 0
        u = self._u[self._ui]
        self._ui += 1
        return u

    def _find(self, c: int, ctx: int, t: int) -> list | None:
        group = self.groups[c].get(ctx)
        if group:
            for e in group:
                if e[NEXT] == t:
                    return e
        return None

    def _add_or_raise(self, c: int, ctx: int, row: int, t: int) -> None:
        self.tick += 1
        e = self._find(c, ctx, t)
        if e is None:
            if self.capacity and self.n[c] >= self.capacity:
                self._evict(c)
            v = self.M[row]
            e = [t, 1, v.copy(), v.copy(), None, self.tick, 0]
            e[ADMIT] = self._admit(e[LO], e[HI])
            self.groups[c].setdefault(ctx, []).append(e)
            self.n[c] += 1
            return
        e[COUNT] += 1
        e[LAST] = self.tick
        if not e[ADMIT][row]:
            v = self.M[row]
            e[LO] = np.minimum(e[LO], v)
            e[HI] = np.maximum(e[HI], v)
            e[ADMIT] = self._admit(e[LO], e[HI])

    def _evict(self, c: int) -> None:
        victim_ctx, victim, key = -1, None, None
        for ctx, group in self.groups[c].items():
            for e in group:
                k = (e[USES], e[LAST]) if self.lfu else (e[LAST],)
                if key is None or k < key:
                    victim_ctx, victim, key = ctx, e, k
        if victim is not None:
            self._remove(c, victim_ctx, victim)

    def _remove(self, c: int, ctx: int, e: list) -> None:
        group = self.groups[c][ctx]
        group.remove(e)
        if not group:
            del self.groups[c][ctx]
        self.n[c] -= 1

    def confirm(self, agent: int, ctx: int, row: int, plan_type: int) -> None:
        c = self.cache_of[agent]
        self.nconf[c][plan_type] += 1
        e = self._find(c, ctx, plan_type)
        if e is None:
            self._add_or_raise(c, ctx, row, plan_type)
            return
        self.tick += 1
        e[COUNT] += 1
        e[LAST] = self.tick

    def correct(self, agent: int, ctx: int, row: int, answer: int, wrong: int) -> None:
        c = self.cache_of[agent]
        self.nconf[c][answer] += 1
        self._add_or_raise(c, ctx, row, answer)
        if wrong >= 0 and wrong != answer:
            e = self._find(c, ctx, wrong)
            if e is not None:
                e[COUNT] -= 1
                if e[COUNT] <= 0:
                    self._remove(c, ctx, e)

    def insert(self, agent: int, ctx: int, row: int, plan_type: int) -> None:
        c = self.cache_of[agent]
        self.nconf[c][plan_type] += 1
        self._add_or_raise(c, ctx, row, plan_type)

    def size(self, agent: int) -> int:
        return self.n[self.cache_of[agent]]

    def entry_bytes(self) -> int:
        return self.field_bytes

    def entries(self, agent: int) -> list[tuple[int, int, int, list[int], list[int]]]:
        """The agent's cache as ``(context, next, count, lo, hi)`` rows (for inspection)."""
        out = []
        for ctx, group in sorted(self.groups[self.cache_of[agent]].items()):
            for e in group:
                out.append((ctx, e[NEXT], e[COUNT], e[LO].tolist(), e[HI].tolist()))
        return out


@POLICIES.register("oracle")
@dataclass(frozen=True)
class OracleConfig:
    """Always predicts the pending reference plan (the upper bound of any cache)."""

    name: ClassVar[str] = "oracle"

    def build(self, warm: WarmStart | None) -> Policy:
        return Oracle()


class Oracle:
    def begin(self, data: EpisodeData, rng: np.random.Generator) -> None:
        self.ptype = data.ptype

    def context(self, agent: int) -> int:
        return 0

    def executed(self, agent: int, plan_type: int) -> None:
        pass

    def predict(self, agent: int, ctx: int, row: int) -> int:
        return self.ptype[row]

    def confirm(self, agent: int, ctx: int, row: int, plan_type: int) -> None:
        pass

    def correct(self, agent: int, ctx: int, row: int, answer: int, wrong: int) -> None:
        pass

    def insert(self, agent: int, ctx: int, row: int, plan_type: int) -> None:
        pass

    def size(self, agent: int) -> int:
        return 0

    def entry_bytes(self) -> int:
        return 0

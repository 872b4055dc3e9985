"""The readable n-gram plan cache: the test oracle of :mod:`cachesim.policies.ngram`.

A copy of the former ``NgramCache`` of :mod:`cachesim.policies.agenticcache` (whose module
docstring describes the cache) on plain lists and dicts, without its speed tricks (admit bytes,
copy on write), and with the two explicit tie rules of :mod:`cachesim.policies.ngram` instead
of dict order:

- a lookup visits the context's entries in ascending plan-type order; a candidate tied with the
  current choice on score and count replaces it when ``u * ties < 1`` (``u`` the next uniform);
- eviction removes the entry with the smallest ``(last,)`` (lru) or ``(uses, last)`` (lfu), ties
  by the smallest ``(context, next)``.

It takes its tie-break uniforms from a callable, so that a test can feed it the same numbers as
the compiled hooks.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

from cachesim.episode_data import EpisodeData
from cachesim.policies.agenticcache import AgenticCacheConfig
from cachesim.prefill import STEP_FIELD
from cachesim.warmstart import WarmStart

BIG = 1 << 62


@dataclass
class Entry:
    next: int
    count: int
    lo: list[int]
    hi: list[int]
    seeded: bool
    obs: int = 1
    last: int = 0
    uses: int = 0


class ReadableNgramCache:
    """One episode's caches of :class:`AgenticCacheConfig` ``cfg`` warm-started from ``warm``."""

    def __init__(self, cfg: AgenticCacheConfig, warm: WarmStart | None, data: EpisodeData,
                 uniform: Callable[[], float]) -> None:
        self.cfg = cfg
        self.warm = warm or WarmStart.cold(cfg.order)
        self.data = data
        self.uniform = uniform
        self.T = data.n_types
        self.B = self.T + 1
        self.mod = self.B ** (cfg.order - 1)
        self.type_id = {t: i for i, t in enumerate(data.info.plan_types)}
        self.fields = list(cfg.fields) if cfg.fields is not None else list(data.info.field_names)
        names = list(data.info.field_names)
        self.state: list[list[int]] = []
        for r in range(data.n_rows):
            self.state.append([int(data.start[r]) if f == STEP_FIELD and f not in names
                               else int(data.meta[r, names.index(f)]) for f in self.fields])
        self.clock = [f in cfg.clock_fields for f in self.fields]
        self.tick = 0
        self.unknown_seeds = 0
        if cfg.shared:
            self.cache_of = [0] * data.n_agents
            roles: list[str | None] = [None]
        else:
            self.cache_of = list(range(data.n_agents))
            roles = list(data.roles)
        self.caches: list[dict[int, list[Entry]]] = []
        self.nconf: list[list[int]] = []
        self.ncand: list[list[int]] = []
        self.nconf0: list[list[int]] = []
        self.ncand0: list[list[int]] = []
        compiled: dict[str | None, tuple] = {}
        for role in sorted(set(roles), key=lambda r: r or ""):
            compiled[role] = self._compile_role(role)
        for role in roles:
            groups, conf, cand = compiled[role]
            self.caches.append({ctx: [Entry(e.next, e.count, list(e.lo), list(e.hi), True) for e in g]
                                for ctx, g in groups.items()})
            self.nconf.append(list(conf))
            self.ncand.append(list(cand))
            self.nconf0.append(list(conf))
            self.ncand0.append(list(cand))
        start = 0
        for _ in range(cfg.order - 1):
            start = start * self.B + self.T
        self.ctx = [start] * data.n_agents

    # ---- the warm start ------------------------------------------------------------------

    def _compile_role(self, role: str | None) -> tuple[dict[int, list[Entry]], list[int], list[int]]:
        conf = [0] * self.T
        cand = [0] * self.T
        for name, (c, k) in self.warm.selection_for(role).items():
            if name in self.type_id:
                cand[self.type_id[name]] += c
                conf[self.type_id[name]] += k
        merged: dict[tuple[int, int], Entry] = {}
        for seed in self.warm.seeds_for(role):
            keys = self._seed_keys(seed, role)
            if keys is None:
                self.unknown_seeds += 1
                continue
            lo = [-BIG] * len(self.fields)
            hi = [BIG] * len(self.fields)
            for i, f in enumerate(self.fields):
                if f in seed.ranges:
                    lo[i] = math.floor(seed.ranges[f][0])
                    hi[i] = math.ceil(seed.ranges[f][1])
            for key in keys:
                if key in merged:
                    old = merged[key]
                    old.count += seed.count
                    old.lo = [min(x, y) for x, y in zip(old.lo, lo, strict=True)]
                    old.hi = [max(x, y) for x, y in zip(old.hi, hi, strict=True)]
                else:
                    merged[key] = Entry(key[1], seed.count, lo, hi, True)
        kept = sorted(merged.items(), key=lambda kv: (-kv[1].count, kv[0]))
        if self.cfg.capacity:
            kept = kept[:self.cfg.capacity]
        groups: dict[int, list[Entry]] = {}
        for (ctx, _), e in sorted(kept, key=lambda kv: kv[0]):
            groups.setdefault(ctx, []).append(e)
        return groups, conf, cand

    def _seed_keys(self, seed, role: str | None) -> list[tuple[int, int]] | None:
        """The ``(ctx, next)`` keys a seed stands for (a context name may alias several types),
        or None when the episode does not know its types."""
        if seed.next not in self.type_id or len(seed.context) != self.cfg.order - 1:
            return None
        aliases = self.warm.aliases
        options = []
        for name in seed.context:
            if name is None:
                options.append([self.T])
                continue
            ids = [i for t, i in self.type_id.items()
                   if (aliases.get((role, t)) or aliases.get((None, t)) or t) == name]
            if not ids:
                return None
            options.append(ids)
        keys = []
        for combo in itertools.product(*options):
            ctx = 0
            for t in combo:
                ctx = ctx * self.B + t
            keys.append((ctx, self.type_id[seed.next]))
        return keys

    # ---- the protocol --------------------------------------------------------------------

    def context(self, agent: int) -> int:
        return self.ctx[agent]

    def executed(self, agent: int, t: int) -> None:
        self.ctx[agent] = (self.ctx[agent] * self.B + t) % self.mod

    def _admits(self, e: Entry, row: int) -> bool:
        if not e.seeded and e.obs < self.cfg.min_obs:
            return True
        return all(lo <= x <= hi for lo, x, hi in zip(e.lo, self.state[row], e.hi, strict=True))

    def _rate(self, c: int, t: int, frozen: bool) -> tuple[int, int, float]:
        """``(N_cand, N_conf, importance)`` of type ``t`` in cache ``c``: live, or the warm
        start's (0.5 for a type it never counted)."""
        if frozen:
            k, conf = self.ncand0[c][t], self.nconf0[c][t]
            return k, conf, conf / k if k else 0.5
        k, conf = self.ncand[c][t], self.nconf[c][t]
        return k, conf, conf / k if k else 1.0

    def _score(self, c: int, t: int, count: int, by_count: bool = False, frozen: bool = False) -> float:
        k, conf, rate = self._rate(c, t, frozen)
        scoring = "C" if by_count else self.cfg.scoring
        if callable(scoring):
            return float(scoring(count, conf, k))
        if scoring == "C*I":
            return count * rate if (k or frozen) else float(count)
        if scoring == "C":
            return float(count)
        return rate

    def predict(self, agent: int, ctx: int, row: int, exclude: int = 0, relax: int = 0, fast: int = 0) -> int:
        by_count = bool(relax & 4)
        frozen = bool(relax & 8)
        rate1 = bool(relax & 16)
        relax &= 3
        count_cand = relax != 1 and not frozen
        c = self.cache_of[agent]
        allowed = (self.data.avail[row] if self.cfg.respect_available else self.data.all_types_mask) & ~exclude
        best: Entry | None = None
        best_score = -math.inf
        best_count = 0
        best_fast = False
        ties = 0
        total = 0
        for e in sorted(self.caches[c].get(ctx, []), key=lambda e: e.next):
            if not (allowed >> e.next) & 1 or not (relax != 0 or self._admits(e, row)):
                continue
            s = self._score(c, e.next, e.count, by_count, frozen)
            k, conf, _ = self._rate(c, e.next, frozen)
            is_fast = bool((fast >> e.next) & 1) or (rate1 and k > 0 and conf >= k)
            if self.cfg.candidates == "cache" and count_cand:
                self.ncand[c][e.next] += 1
            total += e.count
            if (is_fast and not best_fast) or (is_fast == best_fast and (
                    s > best_score or (s == best_score and e.count > best_count))):
                best, best_score, best_count, best_fast, ties = e, s, e.count, is_fast, 1
            elif is_fast == best_fast and s == best_score and e.count == best_count:
                ties += 1
                if self.uniform() * ties < 1.0:
                    best = e
        if best is not None and not best_fast and self.cfg.min_share and best.count < self.cfg.min_share * total:
            best = None
        if self.cfg.candidates == "available" and count_cand:
            for t in self.data.avail_types[row]:
                self.ncand[c][t] += 1
        if best is None:
            return -1
        if self.cfg.capacity:
            self.tick += 1
            best.last = self.tick
            best.uses += 1
        return best.next

    def _find(self, c: int, ctx: int, t: int) -> Entry | None:
        for e in self.caches[c].get(ctx, []):
            if e.next == t:
                return e
        return None

    def _remove(self, c: int, ctx: int, e: Entry) -> None:
        group = self.caches[c][ctx]
        group.remove(e)
        if not group:
            del self.caches[c][ctx]

    def _evict(self, c: int) -> None:
        def key(item: tuple[int, Entry]) -> tuple:
            ctx, e = item
            use = (e.uses, e.last) if self.cfg.eviction == "lfu" else (e.last,)
            return (*use, ctx, e.next)

        everything = [(ctx, e) for ctx, g in self.caches[c].items() for e in g]
        if everything:
            ctx, e = min(everything, key=key)
            self._remove(c, ctx, e)

    def _learn(self, c: int, ctx: int, row: int, t: int, add: int = 1) -> None:
        self.tick += 1
        e = self._find(c, ctx, t)
        v = self.state[row]
        if e is None:
            if self.cfg.capacity and self.size_of(c) >= self.cfg.capacity:
                self._evict(c)
            lo = [-BIG if clk else x for x, clk in zip(v, self.clock, strict=True)]
            hi = [BIG if clk else x for x, clk in zip(v, self.clock, strict=True)]
            group = self.caches[c].setdefault(ctx, [])
            group.append(Entry(t, add, lo, hi, False, last=self.tick))
            group.sort(key=lambda e: e.next)
            return
        e.count += add
        e.last = self.tick
        e.obs += 1
        for i, x in enumerate(v):
            if self.clock[i]:
                if x < e.lo[i]:
                    e.lo[i] = -BIG
                if x > e.hi[i]:
                    e.hi[i] = BIG
            elif x < e.lo[i]:
                e.lo[i] = x
            elif x > e.hi[i]:
                e.hi[i] = x

    def confirm(self, agent: int, ctx: int, row: int, t: int, add: int = 1) -> None:
        c = self.cache_of[agent]
        self.nconf[c][t] += 1
        e = self._find(c, ctx, t)
        if e is None:
            self._learn(c, ctx, row, t, add)
            return
        self.tick += 1
        e.count += add
        e.last = self.tick

    def correct(self, agent: int, ctx: int, row: int, answer: int, wrong: int, add: int = 1, floor: int = 0) -> None:
        c = self.cache_of[agent]
        self.nconf[c][answer] += 1
        self._learn(c, ctx, row, answer, add)
        if wrong >= 0 and wrong != answer:
            e = self._find(c, ctx, wrong)
            if e is not None:
                if floor <= 0:
                    e.count -= 1
                    if e.count <= 0:
                        self._remove(c, ctx, e)
                elif e.count > floor:
                    e.count -= 1

    def insert(self, agent: int, ctx: int, row: int, t: int, add: int = 1) -> None:
        c = self.cache_of[agent]
        self.nconf[c][t] += 1
        self._learn(c, ctx, row, t, add)

    def size_of(self, c: int) -> int:
        return sum(len(g) for g in self.caches[c].values())

    def size(self, agent: int) -> int:
        return self.size_of(self.cache_of[agent])

    def entries(self, agent: int) -> list[tuple[int, int, int, list[int], list[int]]]:
        c = self.cache_of[agent]
        return sorted((ctx, e.next, e.count, list(e.lo), list(e.hi)) for ctx, g in self.caches[c].items() for e in g)

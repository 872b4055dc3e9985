"""Warm starts for cache policies: from training episodes or from a prefill file.

:func:`prefill_from_episodes` builds a :class:`~cachesim.prefill.Prefill` (the 2-gram format the
importers of the paper's cache files also produce) from training traces: per agent role, every
transition ``<prev -> next>`` between consecutive decisions (``prev`` None at the episode start)
with its count and the min/max of every metadata field (and of the decision's step, as
:data:`~cachesim.prefill.STEP_FIELD`) at the decisions that chose ``next``; and per plan type how
often it was a candidate (listed in ``available``, or every decision when the trace does not
record it) and chosen. Unlike the published files, consecutive repeats are kept: the replay's
n-gram context is the executed sequence as it is.

A policy consumes a :class:`WarmStart`: seed entries keyed by a context of ``order - 1`` plan
types, so that n-gram orders other than 2 can be warm-started from episodes directly
(:func:`warm_start_from_episodes`); a 2-gram prefill serves order 2, and order 1 by summing over
``prev`` (:func:`warm_start_from_prefill`). :func:`resolve_warm_start` is the one entry point
(replay, sweeps, analysis and benchmarks call it): it takes whatever names a warm start and
builds it once per set of training Episode values.
"""

from __future__ import annotations

import os
import weakref
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from cachesim.argcheck import PATH, expect_items
from cachesim.errors import ConfigError
from cachesim.prefill import STEP_FIELD, Prefill, SeedEntry, SelectionEntry, Source
from cachesim.trace import episodes_of, read_episodes
from cachesim.trace.episode import META_PREFIX, Episode

Number = int | float


@dataclass(frozen=True)
class Seed:
    """One entry to preload: after ``context`` (oldest first; None = before the episode start)
    an agent of ``role`` (None = any) chose ``next`` ``count`` times within ``ranges``."""

    role: str | None
    context: tuple[str | None, ...]
    next: str
    count: int
    ranges: Mapping[str, tuple[Number, Number]] = field(default_factory=dict)


@dataclass(frozen=True)
class WarmStart:
    """Seeds for an ``order``-gram cache, selection statistics ``(role, plan type) ->
    (candidates, confirmed)``, context aliases ``(role, plan type) -> key`` and a provenance
    line; the empty warm start (``WarmStart.cold(order)``) is a cold start."""

    order: int
    seeds: tuple[Seed, ...] = ()
    selection: Mapping[tuple[str | None, str], tuple[int, int]] = field(default_factory=dict)
    aliases: Mapping[tuple[str | None, str], str] = field(default_factory=dict)
    source: str = "cold start"

    @classmethod
    def cold(cls, order: int) -> WarmStart:
        return cls(order=order)

    def seeds_for(self, role: str | None) -> list[Seed]:
        return [s for s in self.seeds if s.role is None or role is None or s.role == role]

    def selection_for(self, role: str | None) -> dict[str, tuple[int, int]]:
        out: dict[str, tuple[int, int]] = {}
        for (r, t), (c, k) in sorted(self.selection.items(), key=lambda kv: (kv[0][0] is not None, kv[0][0] or "", kv[0][1])):
            if r is None or role is None or r == role:
                c0, k0 = out.get(t, (0, 0))
                out[t] = (c0 + c, k0 + k)
        return out


def _sequences(episodes: Iterable[Episode]) -> list[tuple[str, list[str], list[dict[str, int]], list[list[str] | None]]]:
    """Per agent-episode: role, plan types, ranges row (fields and step) and available lists."""
    out = []
    for ep in episodes:
        info = ep.info
        names = [f.name for f in info.metadata_fields]
        for a, agent in enumerate(info.agents):
            d = ep.decisions.filter(pl.col("agent_idx") == a)
            if d.height == 0:
                continue
            types = d["plan_type"].to_list()
            cols = {n: [int(v) for v in d[META_PREFIX + n].cast(pl.Int64).to_list()] for n in names}
            steps = d["step"].to_list()
            rows = [{**{n: cols[n][i] for n in names}, STEP_FIELD: int(steps[i])} for i in range(d.height)]
            out.append((agent.role, types, rows, d["available"].to_list()))
    return out


def _observe(counts: dict[Any, int], ranges: dict[Any, dict[str, list[int]]], key: Any,
             row: dict[str, int]) -> None:
    """Count one transition ``key`` and widen its per-field [min, max] to the state ``row``."""
    counts[key] = counts.get(key, 0) + 1
    rg = ranges.setdefault(key, {})
    for f, v in row.items():
        cur = rg.get(f)
        if cur is None:
            rg[f] = [v, v]
        else:
            cur[0] = min(cur[0], v)
            cur[1] = max(cur[1], v)


def prefill_from_episodes(episodes: Iterable[Episode], *, per_role: bool = True) -> Prefill:
    """The 2-gram prefill of training episodes (see the module docstring); ``per_role=False``
    pools every agent into role-less entries."""
    eps = expect_items("episodes", episodes, Episode, "Episode values")
    if not eps:
        raise ConfigError("prefill from episodes: no training episode given")
    counts: dict[tuple[str | None, str | None, str], int] = {}
    ranges: dict[tuple[str | None, str | None, str], dict[str, list[int]]] = {}
    sel: dict[tuple[str | None, str], list[int]] = {}
    for role, types, rows, avail in _sequences(eps):
        who = role if per_role else None
        all_types = None
        for i, t in enumerate(types):
            prev = types[i - 1] if i else None
            _observe(counts, ranges, (who, prev, t), rows[i])
            cands = avail[i]
            if cands is None:
                if all_types is None:
                    all_types = sorted(set().union(*[set(e.info.plan_types) for e in eps]))
                cands = all_types
            for c in set(cands) | {t}:
                s = sel.setdefault((who, c), [0, 0])
                s[0] += 1
            sel[(who, t)][1] += 1
    entries = tuple(
        SeedEntry(role=r, prev=p, next=n, count=c, ranges={f: (lo, hi) for f, (lo, hi) in sorted(ranges[(r, p, n)].items())})
        for (r, p, n), c in counts.items()
    )
    selection = tuple(SelectionEntry(r, t, c, k) for (r, t), (c, k) in sel.items())
    sources = tuple(
        Source(path=e.path or e.info.episode_id, format="cachesim-trace", benchmark=e.info.benchmark)
        for e in eps
    )
    return Prefill.combine([Prefill(entries=entries, selection=selection, sources=sources)])


def warm_start_from_prefill(prefill: Prefill, order: int = 2, *, source: str = "prefill") -> WarmStart:
    """A warm start for an ``order``-gram cache from a 2-gram prefill (orders 1 and 2)."""
    if order not in (1, 2):
        raise ConfigError(
            f"a 2-gram prefill can warm-start an order-1 or order-2 cache, not order {order}; "
            "pass training episodes instead (they give any order)"
        )
    merged: dict[tuple[str | None, tuple[str | None, ...], str], Seed] = {}
    for e in prefill.entries:
        if e.after_failure:
            continue
        ctx: tuple[str | None, ...] = (e.prev,) if order == 2 else ()
        key = (e.role, ctx, e.next)
        old = merged.get(key)
        if old is None:
            merged[key] = Seed(e.role, ctx, e.next, e.count, dict(e.ranges))
        else:
            both = set(old.ranges) & set(e.ranges)
            rng = {f: (min(old.ranges[f][0], e.ranges[f][0]), max(old.ranges[f][1], e.ranges[f][1])) for f in sorted(both)}
            merged[key] = Seed(e.role, ctx, e.next, old.count + e.count, rng)
    selection = {(s.role, s.plan_type): (s.candidates, s.confirmed) for s in prefill.selection}
    aliases = {(a.role, a.plan_type): a.context for a in prefill.aliases}
    files = ", ".join(s.path for s in prefill.sources) or "in memory"
    return WarmStart(order=order, seeds=tuple(merged.values()), selection=selection, aliases=aliases,
                     source=f"{source}: {files}")


def warm_start_from_episodes(episodes: Iterable[Episode], order: int = 2, *, per_role: bool = True) -> WarmStart:
    """A warm start for an ``order``-gram cache (1..3) built from training episodes."""
    if order == 2 or order == 1:
        return warm_start_from_prefill(prefill_from_episodes(episodes, per_role=per_role), order,
                                       source="training episodes")
    if order != 3:
        raise ConfigError(f"n-gram order must be 1, 2 or 3; got {order!r}")
    eps = list(episodes)
    base = prefill_from_episodes(eps, per_role=per_role)
    counts: dict[tuple[str | None, tuple[str | None, ...], str], int] = {}
    ranges: dict[tuple[str | None, tuple[str | None, ...], str], dict[str, list[int]]] = {}
    for role, types, rows, _ in _sequences(eps):
        who = role if per_role else None
        for i, t in enumerate(types):
            ctx = (types[i - 2] if i >= 2 else None, types[i - 1] if i >= 1 else None)
            _observe(counts, ranges, (who, ctx, t), rows[i])
    seeds = tuple(Seed(r, c, n, k, {f: (lo, hi) for f, (lo, hi) in sorted(ranges[(r, c, n)].items())})
                  for (r, c, n), k in sorted(counts.items(), key=lambda kv: (kv[0][0] or "", [x or "" for x in kv[0][1]], kv[0][2])))
    selection = {(s.role, s.plan_type): (s.candidates, s.confirmed) for s in base.selection}
    return WarmStart(order=3, seeds=seeds, selection=selection, source="training episodes")


PrefillLike = None | WarmStart | Prefill | str | os.PathLike[str] | Iterable[Episode | str | os.PathLike[str]]
"""What names a warm start: training episodes or their trace paths, a prefill or its JSON file(s),
a ready :class:`WarmStart`, or None (a cold start)."""


_WARM: dict[tuple[tuple[int, ...], int], tuple[list[weakref.ref], WarmStart]] = {}


def resolve_warm_start(prefill: PrefillLike, order: int) -> WarmStart | None:
    """A warm start from training episodes (values or trace paths), a prefill (value or JSON
    file), a ready :class:`WarmStart`, or None (cold start). The warm start of the same
    training Episode values is built once while they live."""
    if prefill is None:
        return None
    if isinstance(prefill, WarmStart):
        return prefill
    if isinstance(prefill, list | tuple) and prefill and all(isinstance(x, Episode) for x in prefill):
        key = (tuple(id(x) for x in prefill), order)
        hit = _WARM.get(key)
        if hit is not None and all(r() is x for r, x in zip(hit[0], prefill, strict=True)):
            return hit[1]
        warm = warm_start_from_episodes(list(prefill), order)
        if len(_WARM) > 256:
            _WARM.clear()
        _WARM[key] = ([weakref.ref(x) for x in prefill], warm)
        return warm
    if isinstance(prefill, Prefill):
        return warm_start_from_prefill(prefill, order)
    if isinstance(prefill, str | os.PathLike):
        p = Path(prefill)
        if p.is_file() and p.suffix.lower() == ".json":
            return warm_start_from_prefill(Prefill.load(p), order, source=f"prefill file {p}")
        return warm_start_from_episodes(read_episodes(p), order)
    items = expect_items("prefill", prefill, (Episode, *PATH),
                         "training Episode values or trace or prefill paths (or a Prefill, a WarmStart)")
    if all(isinstance(x, str | os.PathLike) for x in items) and items and all(
            Path(x).is_file() and Path(x).suffix.lower() == ".json" for x in items):
        return warm_start_from_prefill(Prefill.combine(Prefill.load(x) for x in items), order,
                                       source="prefill files " + ", ".join(map(str, items)))
    eps = episodes_of(items, "prefill")
    if not eps:
        raise ConfigError("prefill: no training episode given")
    return warm_start_from_episodes(eps, order)

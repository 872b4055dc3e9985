"""The prefill (warm-start) format: seed entries for an agent's plan cache.

A :class:`Prefill` is what a policy loads before an episode starts. It is engine-agnostic: a
list of seed transitions ``<prev -> next>`` with a count and metadata ranges, the
candidate/confirmed statistics of each plan type, the key conventions needed to look entries
up, and where it all came from. Both the importers of published files
(:meth:`Prefill.from_table`) and the prefill built from training traces produce this type.

Conventions:

- ``role`` None means the entry applies to every agent;
- ``prev`` None means the episode start;
- ``ranges`` name metadata fields (the ``meta.<name>`` columns of a decision) except
  :data:`STEP_FIELD`, which is the decision's ``step``; a field absent from ``ranges`` is
  unconstrained;
- ``after_failure`` entries are the transitions taken after a failed plan (TDW-COOK/GAME
  ``real_failure``), kept apart from ordinary transitions;
- ``context_aliases`` say under which ``prev`` key a plan type's successors are found, where a
  file strips suffixes from from-keys (TDW-GAME ``pick_from_left_border_A`` is looked up as
  ``pick_from_left_border``); a plan type without an alias is its own key.

The JSON form carries :data:`SCHEMA_VERSION`; it is written atomically and validated on load.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from cachesim.argcheck import expect_path
from cachesim.cachefiles.model import TransitionTable
from cachesim.errors import CacheFileError, ConfigError
from cachesim.fileio import write_text_atomic
from cachesim.jsondoc import JsonDoc, load_json, type_name

SCHEMA_VERSION = 1
KIND = "cachesim-prefill"
STEP_FIELD = "step"
"""The range name that constrains the decision's step (TDW-MAT frame) rather than a metadata
field."""

Number = int | float

TDW_MAT_FIELD_MAP: dict[str, str | None] = {
    "rooms": "rooms",
    "held": "held",
    "container": "container",
    "satisfied": "satisfied",
    "known_targets": "known_targets",
    "known_containers": "known_containers",
    "unexplored_rooms": "unexplored_rooms",
    "action2@frame": STEP_FIELD,
    "steps": STEP_FIELD,
    "action1@frame": None,
}
"""TDW-MAT report field -> metadata field name (None: not a range).

The task-state fields keep their names, which are the metadata fields of TDW-MAT traces
(``cachesim.synth.tdw_mat``): ``rooms`` rooms explored (the report counts fully and partly
explored rooms), ``held`` targets held including those in a held container, ``container``
holding a container, ``satisfied`` targets delivered, ``known_targets`` / ``known_containers``
seen so far, ``unexplored_rooms`` rooms not yet entered. The frame the published cache filters
on is ``action2@frame`` (v1: ``steps``), the frame at which the next plan is chosen, so it
becomes :data:`STEP_FIELD`; ``action1@frame`` is dropped. Fields not listed keep their name.
Pass your own mapping to :meth:`Prefill.from_table` (or ``--map-field`` to ``cachesim
import-cache``) to name them differently.
"""

TDW_MAT_PLAN_NAMES: dict[str, str] = {
    "goto": "go to",
    "gograsp_target": "go grasp target",
    "gograsp_container": "go grasp container",
    "putin": "put into container",
    "sendmessage": "send message",
}
"""The v1 report's plan names -> the names of later reports and of TDW-MAT traces."""

DEFAULT_FIELD_MAPS: dict[str, dict[str, str | None]] = {"tdw-mat-text": TDW_MAT_FIELD_MAP}
DEFAULT_PLAN_MAPS: dict[str, dict[str, str]] = {"tdw-mat-text": TDW_MAT_PLAN_NAMES}


@dataclass(frozen=True)
class SeedEntry:
    """One cache entry to preload: ``<prev -> next>`` seen ``count`` times within ``ranges``."""

    role: str | None
    prev: str | None
    next: str
    count: int
    ranges: dict[str, tuple[Number, Number]] = field(default_factory=dict)
    after_failure: bool = False

    @property
    def key(self) -> tuple[str | None, str | None, str, bool]:
        return (self.role, self.prev, self.next, self.after_failure)


@dataclass(frozen=True)
class SelectionEntry:
    """How often a plan type was a candidate (N_candidate) and was chosen (N_confirmed)."""

    role: str | None
    plan_type: str
    candidates: int
    confirmed: int


@dataclass(frozen=True)
class ContextAlias:
    """A plan type whose successors are keyed under another name (``context``)."""

    role: str | None
    plan_type: str
    context: str


@dataclass(frozen=True)
class Source:
    """One input of a prefill: the file, its format and digest, and the field names mapped."""

    path: str
    format: str
    benchmark: str | None = None
    role: str | None = None
    sha256: str | None = None
    field_map: dict[str, str | None] = field(default_factory=dict)


def _num(x: float) -> Number:
    return int(x) if float(x).is_integer() else float(x)


def _order(e: SeedEntry) -> tuple[Any, ...]:
    return (e.role or "", e.role is not None, e.after_failure, e.prev is not None, e.prev or "", -e.count, e.next)


@dataclass(frozen=True)
class Prefill:
    """Seed entries, selection statistics, key aliases and provenance of a warm start."""

    entries: tuple[SeedEntry, ...]
    selection: tuple[SelectionEntry, ...] = ()
    aliases: tuple[ContextAlias, ...] = ()
    sources: tuple[Source, ...] = ()

    @property
    def roles(self) -> tuple[str | None, ...]:
        seen = {e.role for e in self.entries} | {s.role for s in self.selection}
        return tuple(sorted(seen, key=lambda r: (r is not None, r or "")))

    def entries_for(self, role: str | None) -> tuple[SeedEntry, ...]:
        """Entries that apply to an agent of ``role``: its own and the role-less ones."""
        return tuple(e for e in self.entries if e.role is None or e.role == role)

    def selection_for(self, role: str | None) -> dict[str, SelectionEntry]:
        out = {s.plan_type: s for s in self.selection if s.role is None}
        out.update({s.plan_type: s for s in self.selection if s.role is not None and s.role == role})
        return out

    def context_key(self, role: str | None, plan_type: str) -> str:
        """The ``prev`` key under which the successors of ``plan_type`` are stored."""
        for a in self.aliases:
            if a.plan_type == plan_type and (a.role is None or a.role == role):
                return a.context
        return plan_type

    @classmethod
    def from_table(
        cls,
        table: TransitionTable,
        *,
        field_map: Mapping[str, str | None] | None = None,
        plan_map: Mapping[str, str] | None = None,
        role: str | None = None,
    ) -> Prefill:
        """The prefill of one imported file.

        ``field_map`` renames the file's fields to metadata field names (None drops a field;
        unlisted fields keep their name; default :data:`DEFAULT_FIELD_MAPS` for the format),
        ``plan_map`` renames plan types (default :data:`DEFAULT_PLAN_MAPS`), ``role`` overrides
        the table's agent role.
        """
        fmap = dict(DEFAULT_FIELD_MAPS.get(table.format, {}) if field_map is None else field_map)
        pmap = dict(DEFAULT_PLAN_MAPS.get(table.format, {}) if plan_map is None else plan_map)
        who = role if role is not None else table.role
        used: dict[str, str | None] = {}

        def plan(name: str) -> str:
            return pmap.get(name, name)

        def ranges(fields: Mapping[str, Any], where: str) -> dict[str, tuple[Number, Number]]:
            out: dict[str, tuple[Number, Number]] = {}
            origin: dict[str, str] = {}
            for name, st in fields.items():
                target = fmap.get(name, name)
                used[name] = target
                if target is None or not st.has_range:
                    continue
                if target in out:
                    raise ConfigError(f"{table.source}: {where}: fields {origin[target]!r} and {name!r} "
                                      f"both map to {target!r}; fix the field map")
                out[target] = (_num(st.min), _num(st.max))
                origin[target] = name
            return dict(sorted(out.items()))

        entries: list[SeedEntry] = []
        for failed, blocks in ((False, table.blocks), (True, table.failure_blocks)):
            for key, blk in blocks.items():
                prev = None if (key == table.start_key and not failed) else plan(key)
                for s in blk.successors:
                    entries.append(SeedEntry(
                        role=who, prev=prev, next=plan(s.next), count=s.count,
                        ranges=ranges(s.fields, f"{key!r} -> {s.next!r}"), after_failure=failed,
                    ))
        selection = tuple(
            SelectionEntry(who, plan(name), st.candidates, st.confirmed)
            for name, st in sorted(table.selection.items())
        )
        aliases = tuple(ContextAlias(who, plan(t), plan(k)) for t, k in sorted(table.aliases.items()))
        source = Source(path=table.source, format=table.format, benchmark=table.benchmark, role=who,
                        sha256=table.sha256, field_map=dict(sorted(used.items())))
        return cls.combine([cls(entries=tuple(entries), selection=selection, aliases=aliases,
                                sources=(source,))])

    @classmethod
    def combine(cls, prefills: Iterable[Prefill]) -> Prefill:
        """Merge prefills into one, entries in canonical order.

        Entries with the same (role, prev, next, after_failure) are merged: counts add and
        ranges widen to cover both; a field constrained in only one of them is dropped (the
        other gives no bound). Selection counts for the same (role, plan type) add.
        """
        merged: dict[tuple[str | None, str | None, str, bool], SeedEntry] = {}
        sel: dict[tuple[str | None, str], tuple[int, int]] = {}
        aliases: dict[tuple[str | None, str], ContextAlias] = {}
        sources: list[Source] = []
        for p in prefills:
            for e in p.entries:
                old = merged.get(e.key)
                if old is None:
                    merged[e.key] = e
                    continue
                both = sorted(set(old.ranges) & set(e.ranges))
                rng = {f: (min(old.ranges[f][0], e.ranges[f][0]), max(old.ranges[f][1], e.ranges[f][1]))
                       for f in both}
                merged[e.key] = SeedEntry(e.role, e.prev, e.next, old.count + e.count, rng, e.after_failure)
            for s in p.selection:
                c, k = sel.get((s.role, s.plan_type), (0, 0))
                sel[(s.role, s.plan_type)] = (c + s.candidates, k + s.confirmed)
            for a in p.aliases:
                old_a = aliases.get((a.role, a.plan_type))
                if old_a is not None and old_a.context != a.context:
                    raise ConfigError(f"plan type {a.plan_type!r} (role {a.role!r}) is keyed as "
                                      f"{old_a.context!r} in one prefill and {a.context!r} in another")
                aliases[(a.role, a.plan_type)] = a
            sources.extend(p.sources)

        def rk(role: str | None) -> tuple[bool, str]:
            return (role is not None, role or "")

        return cls(
            entries=tuple(sorted(merged.values(), key=_order)),
            selection=tuple(SelectionEntry(r, t, c, k) for (r, t), (c, k)
                            in sorted(sel.items(), key=lambda kv: (rk(kv[0][0]), kv[0][1]))),
            aliases=tuple(aliases[k] for k in sorted(aliases, key=lambda k: (rk(k[0]), k[1]))),
            sources=tuple(sources),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "kind": KIND,
            "entries": [
                {"role": e.role, "prev": e.prev, "next": e.next, "count": e.count,
                 "ranges": {k: [lo, hi] for k, (lo, hi) in e.ranges.items()},
                 "after_failure": e.after_failure}
                for e in self.entries
            ],
            "selection": [
                {"role": s.role, "plan_type": s.plan_type, "candidates": s.candidates, "confirmed": s.confirmed}
                for s in self.selection
            ],
            "context_aliases": [
                {"role": a.role, "plan_type": a.plan_type, "context": a.context} for a in self.aliases
            ],
            "sources": [
                {"path": s.path, "format": s.format, "benchmark": s.benchmark, "role": s.role,
                 "sha256": s.sha256, "field_map": s.field_map}
                for s in self.sources
            ],
        }

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=2, ensure_ascii=False) + "\n"

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the JSON form atomically (a temporary file beside the target, then renamed)."""
        write_text_atomic(path, self.dumps())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Prefill:
        """Read and validate a prefill file; errors name the file, line and JSON pointer."""
        p = os.fspath(expect_path("path", path))
        try:
            with open(p, "rb") as f:
                raw = f.read()
        except FileNotFoundError:
            raise CacheFileError(p, None, "no such file") from None
        except OSError as exc:
            raise CacheFileError(p, None, f"cannot read: {exc.strerror}") from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CacheFileError(p, raw.count(b"\n", 0, exc.start) + 1, "not UTF-8 text") from None
        if not text.strip():
            raise CacheFileError(p, None, "empty file; expected a prefill JSON object")
        data = load_json(text, p)
        return _from_doc(JsonDoc(p, text, data))

    @classmethod
    def from_json(cls, data: Any, path: str = "<prefill>") -> Prefill:
        """Validate and build from a decoded JSON object (errors name no line)."""
        return _from_doc(JsonDoc(path, None, data))


_ENTRY_KEYS = {"role", "prev", "next", "count", "ranges", "after_failure"}
_SEL_KEYS = {"role", "plan_type", "candidates", "confirmed"}
_ALIAS_KEYS = {"role", "plan_type", "context"}
_SOURCE_KEYS = {"path", "format", "benchmark", "role", "sha256", "field_map"}
_TOP_KEYS = {"schema_version", "kind", "entries", "selection", "context_aliases", "sources"}


class _Check:
    def __init__(self, doc: JsonDoc) -> None:
        self.doc = doc

    def obj(self, v: Any, where: tuple[str | int, ...], what: str, keys: set[str],
            required: set[str]) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise self.doc.error(where, f"{what} must be an object; got {type_name(v)}")
        for k in v:
            if k not in keys:
                raise self.doc.error((*where, k), f"unknown key {k!r} in {what}; expected {sorted(keys)}")
        for k in sorted(required):
            if k not in v:
                raise self.doc.error(where, f"{what} has no {k!r}")
        return v

    def arr(self, v: Any, where: tuple[str | int, ...], what: str) -> list[Any]:
        if not isinstance(v, list):
            raise self.doc.error(where, f"{what} must be an array; got {type_name(v)}")
        return v

    def str_(self, v: Any, where: tuple[str | int, ...], what: str, nullable: bool = False) -> Any:
        if v is None and nullable:
            return None
        if not isinstance(v, str) or not v:
            raise self.doc.error(where, f"{what} must be a non-empty string{' or null' if nullable else ''}; "
                                 f"got {v!r}")
        return v

    def int_(self, v: Any, where: tuple[str | int, ...], what: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_COUNT:
            raise self.doc.error(where, f"{what} must be an integer between 0 and {MAX_COUNT:g}; got {v!r}")
        return v

    def num(self, v: Any, where: tuple[str | int, ...], what: str) -> Number:
        if isinstance(v, bool) or not isinstance(v, int | float) or not -MAX_VALUE <= v <= MAX_VALUE:
            raise self.doc.error(where, f"{what} must be a number between -2**62 and 2**62; got {v!r}")
        return v


MAX_COUNT = 10 ** 12
"""The largest count a prefill may hold: the replay's 64-bit sums over every entry stay exact."""
MAX_VALUE = 2 ** 62
"""The largest magnitude of a range bound (metadata values are 64-bit integers in the replay)."""


def _from_doc(doc: JsonDoc) -> Prefill:
    c = _Check(doc)
    top = c.obj(doc.data, (), "prefill", _TOP_KEYS, {"schema_version", "entries"})
    version = top["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise doc.error(("schema_version",), f"schema_version must be an integer; got {version!r}")
    if version != SCHEMA_VERSION:
        raise doc.error(("schema_version",), f"schema_version {version} is not supported; this cachesim "
                        f"reads version {SCHEMA_VERSION}")
    if top.get("kind", KIND) != KIND:
        raise doc.error(("kind",), f"kind must be {KIND!r}; got {top['kind']!r}")
    entries: list[SeedEntry] = []
    seen: dict[tuple[str | None, str | None, str, bool], int] = {}
    for i, raw in enumerate(c.arr(top["entries"], ("entries",), "'entries'")):
        w: tuple[str | int, ...] = ("entries", i)
        e = c.obj(raw, w, f"entry {i}", _ENTRY_KEYS, {"prev", "next", "count"})
        ranges: dict[str, tuple[Number, Number]] = {}
        rraw = e.get("ranges", {})
        if not isinstance(rraw, dict):
            raise doc.error((*w, "ranges"), f"ranges must be an object; got {type_name(rraw)}")
        for name, pair in rraw.items():
            rw = (*w, "ranges", name)
            if not (isinstance(pair, list) and len(pair) == 2):
                raise doc.error(rw, f"range of {name!r} must be [min, max]; got {pair!r}")
            lo, hi = c.num(pair[0], (*rw, 0), f"{name} min"), c.num(pair[1], (*rw, 1), f"{name} max")
            if lo > hi:
                raise doc.error(rw, f"range of {name!r} has min {lo} > max {hi}")
            ranges[name] = (lo, hi)
        failed = e.get("after_failure", False)
        if not isinstance(failed, bool):
            raise doc.error((*w, "after_failure"), f"after_failure must be true or false; got {failed!r}")
        entry = SeedEntry(
            role=c.str_(e.get("role"), (*w, "role"), "role", nullable=True),
            prev=c.str_(e["prev"], (*w, "prev"), "prev", nullable=True),
            next=c.str_(e["next"], (*w, "next"), "next"),
            count=c.int_(e["count"], (*w, "count"), "count"),
            ranges=ranges,
            after_failure=failed,
        )
        if entry.key in seen:
            raise doc.error(w, f"entry {entry.prev!r} -> {entry.next!r} (role {entry.role!r}) repeats "
                            f"entry {seen[entry.key]}")
        seen[entry.key] = i
        entries.append(entry)
    selection: list[SelectionEntry] = []
    for i, raw in enumerate(c.arr(top.get("selection", []), ("selection",), "'selection'")):
        w = ("selection", i)
        s = c.obj(raw, w, f"selection {i}", _SEL_KEYS, {"plan_type", "candidates", "confirmed"})
        cand = c.int_(s["candidates"], (*w, "candidates"), "candidates")
        conf = c.int_(s["confirmed"], (*w, "confirmed"), "confirmed")
        if conf > cand:
            raise doc.error(w, f"confirmed {conf} exceeds candidates {cand}")
        selection.append(SelectionEntry(c.str_(s.get("role"), (*w, "role"), "role", nullable=True),
                                        c.str_(s["plan_type"], (*w, "plan_type"), "plan_type"), cand, conf))
    aliases: list[ContextAlias] = []
    for i, raw in enumerate(c.arr(top.get("context_aliases", []), ("context_aliases",), "'context_aliases'")):
        w = ("context_aliases", i)
        a = c.obj(raw, w, f"alias {i}", _ALIAS_KEYS, {"plan_type", "context"})
        aliases.append(ContextAlias(c.str_(a.get("role"), (*w, "role"), "role", nullable=True),
                                    c.str_(a["plan_type"], (*w, "plan_type"), "plan_type"),
                                    c.str_(a["context"], (*w, "context"), "context")))
    sources: list[Source] = []
    for i, raw in enumerate(c.arr(top.get("sources", []), ("sources",), "'sources'")):
        w = ("sources", i)
        s = c.obj(raw, w, f"source {i}", _SOURCE_KEYS, {"path", "format"})
        fm = s.get("field_map", {})
        if not (isinstance(fm, dict) and all(v is None or isinstance(v, str) for v in fm.values())):
            raise doc.error((*w, "field_map"), "field_map must map names to a name or null")
        sources.append(Source(
            path=c.str_(s["path"], (*w, "path"), "path"),
            format=c.str_(s["format"], (*w, "format"), "format"),
            benchmark=c.str_(s.get("benchmark"), (*w, "benchmark"), "benchmark", nullable=True),
            role=c.str_(s.get("role"), (*w, "role"), "role", nullable=True),
            sha256=c.str_(s.get("sha256"), (*w, "sha256"), "sha256", nullable=True),
            field_map=dict(fm),
        ))
    return Prefill(entries=tuple(entries), selection=tuple(selection), aliases=tuple(aliases),
                   sources=tuple(sources))

"""The common model of the paper's published cache files: a table of plan-type transitions.

Every importer (TDW-MAT text reports, COOK/GAME and BEHAVIOR-1K JSON, their readable reports)
produces one :class:`TransitionTable`, so that prefill building, summaries and locality
statistics are written once. Names are kept exactly as the file writes them; how a file's
names relate to the plan types an agent executes (episode-start keys, suffix-stripped keys) is
recorded beside them (:attr:`TransitionTable.start_key`, :attr:`TransitionTable.aliases`)
rather than applied, so nothing is lost on import.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cachesim.errors import ConfigError
from cachesim.locality import context_stat, ranked, stats_from_counts

START_KEYS: tuple[str, ...] = ("none", "None", "START", "<start>")
"""From-keys that stand for the episode start in the published files (COOK/GAME write
``none``, BEHAVIOR-1K ``None``)."""


@dataclass(frozen=True)
class FieldStats:
    """Summary statistics of one field over the transitions of an entry, as the file gives
    them; any may be missing (None). ``min``/``max`` are the metadata range the cache filters
    on."""

    min: float | None = None
    max: float | None = None
    mean: float | None = None
    median: float | None = None
    std: float | None = None

    @property
    def has_range(self) -> bool:
        return self.min is not None and self.max is not None


@dataclass(frozen=True)
class Successor:
    """One ``<from -> next>`` entry.

    ``percent`` is the percentage the file prints (None if it prints none); ``fields`` the
    task-state metadata statistics under the file's field names (TDW-MAT: ``rooms``,
    ``action2@frame``, ...; BEHAVIOR-1K: context features decoded from the condition codes);
    ``durations`` plan-duration statistics (TDW-MAT ``action1_dur``/``action2_dur``);
    ``conditions`` the count per condition code (BEHAVIOR-1K ``conditioned_bigrams``);
    ``line`` where the entry is in the file (None for JSON).
    """

    next: str
    count: int
    percent: float | None = None
    fields: dict[str, FieldStats] = field(default_factory=dict)
    durations: dict[str, FieldStats] = field(default_factory=dict)
    conditions: dict[str, int] = field(default_factory=dict)
    line: int | None = None


@dataclass(frozen=True)
class FromBlock:
    """All successors of one from-key, in file order, with the block's declared total (None if
    the file declares none) and its overall statistics (TDW-MAT ``Overall:``)."""

    plan: str
    successors: tuple[Successor, ...]
    total: int | None = None
    fields: dict[str, FieldStats] = field(default_factory=dict)
    durations: dict[str, FieldStats] = field(default_factory=dict)
    line: int | None = None

    @property
    def count(self) -> int:
        return sum(s.count for s in self.successors)

    def successor(self, name: str) -> Successor | None:
        return next((s for s in self.successors if s.next == name), None)


@dataclass(frozen=True)
class SelectionStat:
    """How often a plan type was offered as a candidate and how often it was chosen
    (``selection_rates``: ``total`` = N_candidate, ``chosen`` = N_confirmed)."""

    candidates: int
    confirmed: int

    @property
    def rate(self) -> float | None:
        return self.confirmed / self.candidates if self.candidates else None


@dataclass(frozen=True)
class ShareOfTop:
    """One of the top-k successors of a from-key: its count, its share of all the from-key's
    transitions ``p`` and its share among the top k ``p_top``."""

    next: str
    count: int
    p: float
    p_top: float


@dataclass(frozen=True)
class TransitionTable:
    """The transitions of one published cache file.

    ``blocks`` maps each from-key to its successors; ``failure_blocks`` holds the transitions
    after a failed plan where the file separates them (COOK/GAME ``real_failure``).
    ``start_key`` is the from-key that stands for the episode start (``none``/``None``) or None.
    ``aliases`` maps a plan type to the from-key its successors are counted under, where the
    file strips suffixes from from-keys only (TDW-GAME ``pick_from_left_border_A`` ->
    ``pick_from_left_border``). ``selection`` holds candidate/chosen counts per plan type,
    ``condition_features`` the names decoded from BEHAVIOR-1K condition codes, ``extra`` other
    published figures (episode counts, header lines, instruction-match rates, ...).
    ``warnings`` lists consistency problems found when the table was read with
    ``strict=False``; ``sha256`` is the digest of the file's bytes, for provenance.
    """

    source: str
    format: str
    benchmark: str | None
    role: str | None
    blocks: dict[str, FromBlock]
    failure_blocks: dict[str, FromBlock] = field(default_factory=dict)
    start_key: str | None = None
    aliases: dict[str, str] = field(default_factory=dict)
    selection: dict[str, SelectionStat] = field(default_factory=dict)
    condition_features: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    sha256: str | None = None

    def block(self, plan: str) -> FromBlock:
        """The block of a from-key or of a plan type counted under an alias; KeyError if none."""
        key = plan if plan in self.blocks else self.aliases.get(plan, plan)
        return self.blocks[key]

    def successor_counts(self, plan: str) -> dict[str, int]:
        """Successor counts of a from-key, most frequent first (ties by name)."""
        return dict(ranked({s.next: s.count for s in self.block(plan).successors}))

    def successor_distribution(self, plan: str) -> dict[str, float]:
        """P(next | from) normalised over the listed counts, most frequent first."""
        counts = self.successor_counts(plan)
        total = sum(counts.values())
        return {k: v / total for k, v in counts.items()} if total else {}

    def top_k(self, plan: str, k: int = 3, *, use_percent: bool = False) -> list[ShareOfTop]:
        """The k most frequent successors with their share renormalised over the top k (the
        paper's Figure 4 view). ``use_percent`` renormalises the file's printed (rounded)
        percentages instead of the counts."""
        cs = context_stat(plan, self.successor_counts(plan), k)
        top = [s for s in cs.successors[:k]]
        if not use_percent:
            return [ShareOfTop(s.next, s.count, s.p, s.p_top or 0.0) for s in top]
        blk = self.block(plan)
        pcts = {s.next: s.percent for s in blk.successors}
        if any(pcts[s.next] is None for s in top):
            raise ConfigError(f"{self.source}: block {plan!r} prints no percentages")
        denom = sum(pcts[s.next] or 0.0 for s in top)
        return [
            ShareOfTop(s.next, s.count, (pcts[s.next] or 0.0) / 100, (pcts[s.next] or 0.0) / denom)
            for s in top
        ]

    def total_transitions(self, *, include_start: bool = True, include_failures: bool = False) -> int:
        """Sum of all listed counts (the episode-start block included unless asked not to)."""
        n = sum(b.count for k, b in self.blocks.items() if include_start or k != self.start_key)
        if include_failures:
            n += sum(b.count for b in self.failure_blocks.values())
        return n

    def plan_types(self) -> tuple[str, ...]:
        """Every plan type the file names (from-keys other than the start key, successors,
        failure blocks, selection statistics), sorted."""
        seen: set[str] = set(self.selection)
        for blocks in (self.blocks, self.failure_blocks):
            for key, blk in blocks.items():
                if key != self.start_key:
                    seen.add(key)
                seen.update(s.next for s in blk.successors)
        return tuple(sorted(seen))

    def to_locality_json(self, *, top_k: int = 3, include_start: bool = True) -> dict[str, Any]:
        """The 2-gram locality JSON object (:func:`cachesim.locality.locality_json` shape) of the
        success transitions, contexts and successors named as the file writes them."""
        counts = {
            2: {
                key: {s.next: s.count for s in blk.successors}
                for key, blk in self.blocks.items()
                if include_start or key != self.start_key
            }
        }
        return stats_from_counts(counts, top_k).to_json()

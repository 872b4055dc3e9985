"""Calibration of a synthetic profile against the published 2-gram tables, with noise floors.

The published tables do not all count transitions the same way, so a generated sequence must be
counted the way its file was (:class:`CountingRule`):

- COOK/GAME (COMBO's ``generate_cache_data.py``): every step is a decision, ``wait -> wait``
  included; an agent's first decision comes from ``none``; a transition out of a failed plan is
  not in ``bigrams.success`` (it is the file's ``real_failure`` table); TDW-GAME writes from-keys
  with the ``_A``/``_B`` suffix stripped.
- BEHAVIOR-1K (COHERENT's ``generate_pefa_cache_data.py``): a robot's log has only the steps it
  acted at; a gap between two of its actions counts as ``prev -> wait`` and ``wait -> next``
  once, however long; a gap before the first action is not counted (``None -> first``); the last
  action is followed by ``-> wait``; ``_instruction`` is stripped from from-keys.

The distance is :func:`cachesim.synth.generator.successor_distance`: for every from-key of the
published table, the total variation distance between its published and generated successor
distributions, averaged with the published transition counts as weights (0 = identical, 1 =
disjoint). The published samples are small (8 to 126 transitions), so a perfect model would
not reach 0: :func:`noise_floor` is the distance a sample of the published size drawn *from the
model itself* has to the model (what sampling alone costs), and :func:`bootstrap_distance` the
distance of a bootstrap resample of the published counts to themselves.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cachesim.cachefiles import load_cache_file
from cachesim.errors import ConfigError
from cachesim.synth.base import BenchmarkProfile
from cachesim.synth.generator import Bigrams, SimEpisode, simulate_episode, successor_distance

Step = tuple[str, str]
"""One decision of an agent's sequence: ``(plan type, outcome)``."""


@dataclass(frozen=True)
class CountingRule:
    """How a published table counted its transitions.

    ``start_key`` is the from-key of an agent's first decision (None: the first decision is
    not counted as a successor). ``skip_after_failure`` leaves out transitions from a failed plan
    (COMBO). ``wait_gaps`` treats ``wait`` decisions as gaps in the robot's log (COHERENT).
    ``drop_repeats`` drops consecutive duplicate plan types before counting (the TDW-MAT
    reports). ``from_key_pattern`` is a regular expression removed from a plan type to give the
    from-key it is counted under.
    """

    start_key: str | None
    wait_type: str = "wait"
    skip_after_failure: bool = False
    wait_gaps: bool = False
    drop_repeats: bool = False
    from_key_pattern: str | None = None

    def __post_init__(self) -> None:
        if self.wait_gaps and (self.skip_after_failure or self.drop_repeats or self.start_key is None):
            raise ConfigError("a wait_gaps rule (COHERENT) needs a start_key and takes no other option; "
                              f"got {self!r}")

    def from_key(self, plan_type: str) -> str:
        return re.sub(self.from_key_pattern, "", plan_type) if self.from_key_pattern else plan_type


@dataclass(frozen=True)
class CalibrationSpec:
    """What a profile is calibrated against: per role (``"*"`` for all agents pooled), the
    published file relative to ``shared/artifact``, and the rule its counts follow."""

    files: Mapping[str, str]
    rule: CountingRule


def _add(counts: Bigrams, a: str, b: str) -> None:
    row = counts.setdefault(a, {})
    row[b] = row.get(b, 0) + 1


def count_bigrams(sequences: Iterable[Sequence[Step]], rule: CountingRule) -> Bigrams:
    """2-gram counts of per-agent decision sequences, counted as ``rule`` says."""
    counts: Bigrams = {}
    for seq in sequences:
        prev: str | None = rule.start_key
        if rule.wait_gaps:
            gap = False
            for plan_type, _ in seq:
                if plan_type == rule.wait_type:
                    gap = True
                    continue
                if gap and prev != rule.start_key:
                    _add(counts, prev, rule.wait_type)
                    _add(counts, rule.wait_type, plan_type)
                else:
                    _add(counts, prev, plan_type)
                prev, gap = rule.from_key(plan_type), False
            if prev != rule.start_key:
                _add(counts, prev, rule.wait_type)
        else:
            if rule.drop_repeats:
                seq = [x for k, x in enumerate(seq) if k == 0 or x[0] != seq[k - 1][0]]
            prev_failed = False
            for plan_type, outcome in seq:
                if prev is not None and not (rule.skip_after_failure and prev_failed):
                    _add(counts, prev, plan_type)
                prev, prev_failed = rule.from_key(plan_type), outcome == "failed"
    return counts


def failure_bigrams(sequences: Iterable[Sequence[Step]], rule: CountingRule) -> Bigrams:
    """The transitions out of failed plans (COMBO's ``real_failure`` table)."""
    counts: Bigrams = {}
    for seq in sequences:
        for (a, outcome), (b, _) in zip(seq, seq[1:], strict=False):
            if outcome == "failed":
                _add(counts, rule.from_key(a), b)
    return counts


def total(bigrams: Mapping[str, Mapping[str, int]]) -> int:
    return sum(sum(row.values()) for row in bigrams.values())


def distance(generated: Mapping[str, Mapping[str, int]], published: Mapping[str, Mapping[str, int]]) -> float:
    """Count-weighted total variation distance of generated from published successors."""
    return successor_distance(generated, published)[0]


def pooled_distance(pairs: Iterable[tuple[Mapping[str, Mapping[str, int]], Mapping[str, Mapping[str, int]]]]) -> float:
    """:func:`distance` over several (generated, published) tables, weighted by published size:
    the same as one distance over the union of their from-keys."""
    num = den = 0.0
    for gen, pub in pairs:
        n = total(pub)
        num += n * distance(gen, pub)
        den += n
    if den == 0:
        raise ConfigError("published bigrams are empty")
    return num / den


def unmatched_share(generated: Mapping[str, Mapping[str, int]], published: Mapping[str, Mapping[str, int]]) -> float:
    """Share of generated transitions whose from-key the published table never shows (the
    distance cannot see them)."""
    n = total(generated)
    return sum(sum(r.values()) for k, r in generated.items() if k not in published) / n if n else 0.0


def _resample(dist: Mapping[str, Mapping[str, int]], sizes: Mapping[str, int], rng: np.random.Generator) -> Bigrams:
    out: Bigrams = {}
    for frm, n in sizes.items():
        row = dist.get(frm, {})
        m = sum(row.values())
        if n == 0 or m == 0:
            continue
        names = sorted(row)
        p = np.array([row[k] for k in names], dtype=float) / m
        draw = rng.multinomial(n, p)
        out[frm] = {k: int(c) for k, c in zip(names, draw, strict=True) if c}
    return out


def noise_floor(model: Sequence[tuple[Mapping[str, Mapping[str, int]], Mapping[str, Mapping[str, int]]]],
                rng: np.random.Generator, resamples: int = 500) -> tuple[float, float]:
    """Mean and 95th percentile of the pooled distance between the model's own successor
    distributions and samples of the published sizes drawn from them: the distance a model
    that *is* the true process would show against a published sample of that size.
    ``model`` is a list of (generated, published) table pairs, as for :func:`pooled_distance`."""
    ds = []
    for _ in range(resamples):
        pairs = []
        for gen, pub in model:
            sizes = {k: sum(r.values()) for k, r in pub.items() if k in gen}
            sample = _resample(gen, sizes, rng)
            missing = {k: r for k, r in pub.items() if k not in gen}
            pairs.append((gen, {**sample, **missing}))
        ds.append(pooled_distance(pairs))
    return float(np.mean(ds)), float(np.percentile(ds, 95))


def bootstrap_distance(published: Sequence[Mapping[str, Mapping[str, int]]], rng: np.random.Generator,
                       resamples: int = 500) -> tuple[float, float]:
    """Mean and 95th percentile of the pooled distance of bootstrap resamples (per from-key,
    same size) of the published tables to the tables themselves."""
    ds = []
    for _ in range(resamples):
        pairs = []
        for pub in published:
            sizes = {k: sum(r.values()) for k, r in pub.items()}
            pairs.append((_resample(pub, sizes, rng), pub))
        ds.append(pooled_distance(pairs))
    return float(np.mean(ds)), float(np.percentile(ds, 95))


def load_published(artifact_dir: str | Path, relpath: str) -> Bigrams:
    """The success 2-gram counts of one published cache file, from-keys as the file writes them."""
    table = load_cache_file(Path(artifact_dir) / relpath)
    return {key: {s.next: s.count for s in blk.successors} for key, blk in table.blocks.items()}


def sequences(episodes: Iterable[SimEpisode], roles: Mapping[str, str] | None = None
              ) -> dict[str, list[list[Step]]]:
    """Per role (or ``"*"`` when ``roles`` is None), the decision sequences of every agent of
    every episode, as ``(plan type, outcome)``."""
    out: dict[str, list[list[Step]]] = {}
    for ep in episodes:
        for agent in ep.info.agents:
            seq = [(d.plan_type, d.outcome) for d in ep.decisions if d.agent == agent.id]
            key = "*" if roles is None else roles[agent.id]
            out.setdefault(key, []).append(seq)
    return out


@dataclass(frozen=True)
class CalibrationReport:
    """The distance a profile reaches, its noise floor, and episode outcomes of the run."""

    distance: float
    per_role: dict[str, float]
    published_transitions: int
    noise_floor: tuple[float, float]
    bootstrap: tuple[float, float]
    unmatched_share: float
    success_rate: float
    mean_end_step: float
    generated: dict[str, Bigrams] = field(default_factory=dict)

    def summary(self) -> str:
        return (
            f"distance {self.distance:.3f} over {self.published_transitions} published transitions "
            f"(noise floor {self.noise_floor[0]:.3f}, 95% {self.noise_floor[1]:.3f}; bootstrap of the "
            f"published counts {self.bootstrap[0]:.3f}); unmatched generated share {self.unmatched_share:.3f}; "
            f"success {self.success_rate:.2f}, mean end step {self.mean_end_step:.1f}"
        )


def measure(profile: BenchmarkProfile, spec: CalibrationSpec, artifact_dir: str | Path, *, episodes: int,
            seed: int = 0, model: str = "gpt-5", resamples: int = 300) -> CalibrationReport:
    """Generate ``episodes`` episodes of ``profile`` with ``model`` and compare their 2-grams
    with the published tables of ``spec``."""
    sims = [simulate_episode(profile, model, seed, k) for k in range(episodes)]
    roles = None if set(spec.files) == {"*"} else dict(profile.agents)
    seqs = sequences(sims, roles)
    pairs, per_role, gens = [], {}, {}
    for role, rel in spec.files.items():
        pub = load_published(artifact_dir, rel)
        gen = count_bigrams(seqs.get(role, []), spec.rule)
        pairs.append((gen, pub))
        per_role[role] = distance(gen, pub)
        gens[role] = gen
    rng = np.random.default_rng(seed)
    unmatched = sum(unmatched_share(g, p) * total(g) for g, p in pairs) / max(1, sum(total(g) for g, _ in pairs))
    return CalibrationReport(
        distance=pooled_distance(pairs),
        per_role=per_role,
        published_transitions=sum(total(p) for _, p in pairs),
        noise_floor=noise_floor(pairs, rng, resamples),
        bootstrap=bootstrap_distance([p for _, p in pairs], rng, resamples),
        unmatched_share=unmatched,
        success_rate=float(np.mean([s.info.success for s in sims])),
        mean_end_step=float(np.mean([s.end_step for s in sims])),
        generated=gens,
    )

"""The n-gram cache policy, its warm starts, and plug-in policies and strategies."""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from eager_strategy import EagerConfig
from test_engine import cycle, random_plans, write_episode

from cachesim.draws import N_STREAMS, Draws, draw_buffers
from cachesim.engine.link import plain
from cachesim.episode_data import EpisodeData
from cachesim.errors import ConfigError
from cachesim.policies import (
    MISS,
    POLICIES,
    AgenticCacheConfig,
    Seed,
    WarmStart,
    ngram,
    policy_config,
    prefill_from_episodes,
    warm_start_from_episodes,
    warm_start_from_prefill,
)
from cachesim.policies.base import RELAX_FAST_RATE1, RELAX_FROZEN
from cachesim.prefill import Prefill
from cachesim.replay import replay
from cachesim.strategies import STRATEGIES

X, Y, Z = 0, 1, 2
START = 3


@pytest.fixture
def data(tmp_path: Path) -> EpisodeData:
    """Rows 0..5: x(held 0) y(1) z(2) x(3) y(4) z(5), one agent."""
    plans = [(t, 5, {"held": k}, 0, 1.0, 10, 1) for k, t in enumerate("xyzxyz")]
    return EpisodeData.from_episode(write_episode(tmp_path / "p.mcap", {"a": plans}))


class Cache:
    """The compiled n-gram hooks (:mod:`cachesim.policies.ngram`) behind a small object, for
    closed-form checks of single operations (a Python scoring function runs the hooks as plain
    Python, as the engine does)."""

    def __init__(self, data: EpisodeData, warm: WarmStart, cfg: AgenticCacheConfig, seed: int = 0) -> None:
        self.h = plain(ngram.__name__, {"score_fn": cfg.scoring}) if callable(cfg.scoring) else ngram
        self.pd = ngram.prepare(data, warm, cfg)
        self.ki, self.kf = ngram.pack(cfg)
        self.ps = self.h.alloc(self.pd, self.ki, self.kf, data.n_agents, 64)
        U, Z = draw_buffers(seed, data.info.episode_id, 256)
        self.dr = Draws(U, Z, np.zeros(N_STREAMS + 1, dtype=np.int64), np.zeros(1, dtype=np.int64))
        self.unknown_seeds = self.pd.unknown_seeds

    def predict(self, a, ctx, row, exclude=0, relax=0, fast=0):
        return int(self.h.predict(self.ps, self.pd, self.ki, self.kf, self.dr, a, ctx, row, exclude, relax, fast))

    def confirm(self, a, ctx, row, t, add=1):
        self.h.confirm(self.ps, self.pd, self.ki, self.kf, a, ctx, row, t, add)

    def correct(self, a, ctx, row, answer, wrong, add=1, floor=0):
        self.h.correct(self.ps, self.pd, self.ki, self.kf, a, ctx, row, answer, wrong, add, floor)

    def insert(self, a, ctx, row, t, add=1):
        self.h.insert(self.ps, self.pd, self.ki, self.kf, a, ctx, row, t, add)

    def size(self, a):
        return int(self.h.size(self.ps, a))

    def entries(self, a):
        return ngram.entries(self.ps, a)

    def entry_bytes(self):
        return ngram.entry_bytes(self.pd)

    @property
    def nconf(self):
        return self.ps.nconf.tolist()

    @property
    def ncand(self):
        return self.ps.ncand.tolist()


def cache(data: EpisodeData, seeds=(), selection=None, seed: int = 0, **kw) -> Cache:
    cfg = AgenticCacheConfig(**kw)
    return Cache(data, WarmStart(order=cfg.order, seeds=tuple(seeds), selection=selection or {}), cfg, seed)


def test_lookup_filters_by_range_then_takes_the_best_score(data: EpisodeData) -> None:
    seeds = [Seed(None, ("x",), "y", 5, {"held": (0, 1)}), Seed(None, ("x",), "z", 9, {"held": (3, 9)})]
    p = cache(data, seeds)
    ctx_x = START * 0 + X
    assert p.predict(0, ctx_x, 0) == Y   # held 0: only x->y admits it
    assert p.predict(0, ctx_x, 3) == Z   # held 3: only x->z
    assert p.predict(0, ctx_x, 2) == MISS
    assert p.predict(0, Y, 0) == MISS    # no entry after y


def test_scoring_c_times_importance(data: EpisodeData) -> None:
    seeds = [Seed(None, ("x",), "y", 6, {}), Seed(None, ("x",), "z", 4, {})]
    sel = {(None, "y"): (10, 2), (None, "z"): (10, 8)}   # I(y) = 0.2, I(z) = 0.8
    assert cache(data, seeds, sel).predict(0, X, 0) == Z   # 6*0.2 < 4*0.8
    assert cache(data, seeds, sel, scoring="C").predict(0, X, 0) == Y
    assert cache(data, seeds, sel, scoring="I").predict(0, X, 0) == Z
    assert cache(data, seeds, sel, scoring=lambda c, conf, cand: -c).predict(0, X, 0) == Z
    p = cache(data, seeds, sel)
    p.predict(0, X, 0)
    # N_cand counts the types executable at the lookup (every type: 'available' is not recorded)
    assert p.ncand[0] == [1, 11, 11] and p.nconf[0] == [0, 2, 8]
    p = cache(data, seeds, sel, candidates="cache")
    p.predict(0, X, 0)
    assert p.ncand[0] == [0, 11, 11]                       # the scored entries' types only


def test_frozen_importance_is_the_warm_starts_rate(data: EpisodeData) -> None:
    """``RELAX_FROZEN`` (COMBO): importance is the warm start's selection rate, never updated, a
    type it never counted at 0.5; the lookup counts nothing."""
    seeds = [Seed(None, ("x",), "y", 6, {}), Seed(None, ("x",), "z", 4, {})]
    sel = {(None, "y"): (10, 5)}                          # I(y) = 0.5; z never counted
    assert cache(data, seeds, sel).predict(0, X, 0) == Z                 # live: 6*0.5 < 4*1.0
    p = cache(data, seeds, sel)
    assert p.predict(0, X, 0, relax=RELAX_FROZEN) == Y    # frozen: 6*0.5 > 4*0.5
    assert p.ncand[0] == [0, 10, 0] and p.nconf[0] == [0, 5, 0]
    p.confirm(0, X, 0, Z)                                # C(z) = 5, N_conf(z) = 1
    assert p.predict(0, X, 0, relax=RELAX_FROZEN) == Y    # frozen: 5 * 0.5 < 3.0
    assert p.predict(0, X, 0) == Z                        # live: z's N_cand is 0, so 5 > 3.0
    assert cache(data, seeds, sel, scoring="I").predict(0, X, 0, relax=RELAX_FROZEN) == Y   # 0.5 = 0.5, 6 > 4


def test_fast_candidates_come_before_any_other(data: EpisodeData) -> None:
    """A candidate of a type in ``fast``, or of importance 1.0 with ``RELAX_FAST_RATE1``, is
    taken before the best-scored one; it must still be a candidate."""
    seeds = [Seed(None, ("x",), "y", 9, {}), Seed(None, ("x",), "z", 1, {})]
    sel = {(None, "y"): (10, 9), (None, "z"): (4, 4)}     # I(y) = 0.9, I(z) = 1.0
    assert cache(data, seeds, sel).predict(0, X, 0) == Y
    assert cache(data, seeds, sel).predict(0, X, 0, relax=RELAX_FAST_RATE1) == Z
    assert cache(data, seeds, sel).predict(0, X, 0, relax=RELAX_FAST_RATE1 | RELAX_FROZEN) == Z
    assert cache(data, seeds, sel).predict(0, X, 0, fast=1 << Z) == Z
    assert cache(data, seeds, sel).predict(0, X, 0, fast=1 << X) == Y       # x is no candidate after x
    assert cache(data, seeds, sel).predict(0, X, 0, exclude=1 << Z, fast=1 << Z) == Y
    assert cache(data, seeds, sel, min_share=0.5).predict(0, X, 0, fast=1 << Z) == Z   # a fast track has no share


def test_learned_ranges_filter_after_min_obs_observations(data: EpisodeData) -> None:
    # rows: held = 0..5 at steps 0, 5, ..., 25; 'step' is a clock field
    p = cache(data, fields=("held", "step"))                # min_obs=2
    p.insert(0, X, 1, Y)                                     # one observation: held 1, step 5
    assert p.entries(0) == [(X, Y, 1, [1, -(1 << 62)], [1, 1 << 62])]   # the clock is unbounded
    assert [p.predict(0, X, r) for r in range(6)] == [Y] * 6  # one point is no range yet
    p.correct(0, X, 3, Y, -1)                                # a second: held [1, 3]
    assert [p.predict(0, X, r) for r in range(6)] == [MISS, Y, Y, Y, MISS, MISS]
    strict = cache(data, fields=("held", "step"), min_obs=1, clock_fields=())
    strict.insert(0, X, 1, Y)
    assert [strict.predict(0, X, r) for r in range(6)] == [MISS, Y, MISS, MISS, MISS, MISS]
    strict.insert(0, X, 3, Y)                                # steps [5, 15] now block rows 4 and 5
    assert [strict.predict(0, X, r) for r in range(6)] == [MISS, Y, Y, Y, MISS, MISS]
    strict.insert(0, X, 4, Y)
    assert strict.predict(0, X, 5) == MISS                   # step 25 is beyond every step seen


def test_seeded_ranges_filter_as_given_and_an_observation_lifts_a_clock_bound(data: EpisodeData) -> None:
    seeds = [Seed(None, ("x",), "y", 1, {"held": (0, 5), "step": (0, 10)})]
    p = cache(data, seeds, fields=("held", "step"))
    assert [p.predict(0, X, r) for r in range(6)] == [Y, Y, Y, MISS, MISS, MISS]   # step <= 10
    p.insert(0, X, 3, Y)                                     # chosen at step 15: the upper bound goes
    assert [p.predict(0, X, r) for r in range(6)] == [Y] * 6
    assert p.entries(0)[0][3:] == ([0, 0], [5, 1 << 62])


def test_ties_break_by_the_seeded_generator(data: EpisodeData) -> None:
    seeds = [Seed(None, ("x",), t, 3, {}) for t in "xyz"]
    picks = []
    for seed in range(30):
        picks.append(cache(data, seeds, seed=seed, scoring="C").predict(0, X, 0))
    assert set(picks) == {X, Y, Z}
    again = []
    for seed in range(30):
        again.append(cache(data, seeds, seed=seed, scoring="C").predict(0, X, 0))
    assert picks == again


def test_confirm_correct_insert_update_counts_and_ranges(data: EpisodeData) -> None:
    p = cache(data, min_obs=1)
    p.insert(0, X, 0, Y)                     # x->y at held 0
    assert p.entries(0) == [(X, Y, 1, [0], [0])]
    p.confirm(0, X, 0, Y)
    assert p.entries(0)[0][2] == 2 and p.nconf[0][Y] == 2
    assert p.predict(0, X, 4) == MISS        # held 4 is outside [0, 0]
    p.correct(0, X, 4, Y, -1)                # the answer widens the range to [0, 4]
    assert p.entries(0) == [(X, Y, 3, [0], [4])]
    assert p.predict(0, X, 2) == Y
    p.insert(0, X, 2, Z)
    p.correct(0, X, 2, Y, Z)                 # z lowered to 0 and dropped
    assert [e[1] for e in p.entries(0)] == [Y]
    assert p.size(0) == 1 and p.entry_bytes() == 4 + 1


def test_capacity_evicts_lru_or_lfu(data: EpisodeData) -> None:
    for eviction, survivor in (("lru", {Y, Z}), ("lfu", {X, Z})):
        p = cache(data, capacity=2, eviction=eviction, fields=())
        p.insert(0, START, 0, X)
        p.insert(0, X, 0, Y)
        p.predict(0, START, 0)                 # START->x used twice (LFU keeps it) ...
        p.predict(0, START, 0)
        p.predict(0, X, 0)                     # ... x->y once, but last (LRU keeps it)
        p.insert(0, Y, 0, Z)                  # full: evict
        assert {e[1] for e in p.entries(0)} == survivor, eviction
        assert p.size(0) == 2


def test_orders_and_shared_caches(tmp_path: Path) -> None:
    ep = write_episode(tmp_path / "o.mcap", {"a": cycle(30), "b": cycle(30)}, gaps={"b": 25})
    hits = {}
    for order in (1, 2, 3):
        r = replay(ep, strategy="agenticcache", policy=f"agenticcache:order={order}")
        hits[order] = r.totals
    # order 1 predicts one type for every context: it cannot follow a 3-cycle
    assert hits[1]["wrong_hits"] > 0
    assert hits[2]["wrong_hits"] == 0 and hits[3]["wrong_hits"] == 0
    assert hits[3]["misses"] > hits[2]["misses"]   # more contexts to learn
    per = replay(ep, strategy="agenticcache").totals
    shared = replay(ep, strategy="agenticcache", policy="agenticcache:shared=true").totals
    assert shared["misses"] < per["misses"]           # each agent learns from the other's misses
    with pytest.raises(ConfigError, match="order must be 1, 2 or 3"):
        policy_config("agenticcache:order=4")


def test_available_plans_restrict_candidates(tmp_path: Path) -> None:
    plans = [("x", 5, {"held": 0}, 0, 1.0, 10, 1), ("y", 5, {"held": 0}, 0, 1.0, 10, 1)] * 4
    avail = {"a": [["x", "z"], ["y"]] * 4}
    ep = write_episode(tmp_path / "av.mcap", {"a": plans}, available=avail)
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "z", 9, {}), Seed(None, ("x",), "z", 9, {})))
    r = replay(ep, strategy="agenticcache", prefill=warm)
    assert r.events["predicted"][0] == "z"           # z is executable at row 0: a wrong hit
    kinds = r.events.filter(r.events["row"] == 1)["kind"].to_list()
    assert kinds[0] == "miss"                         # x->z exists but z is not executable at row 1
    r2 = replay(ep, strategy="agenticcache", policy="agenticcache:respect_available=false", prefill=warm)
    assert r2.events.filter(r2.events["row"] == 1)["kind"].to_list()[0] == "hit_wrong"


def test_prefill_from_episodes_counts_transitions_and_ranges(tmp_path: Path) -> None:
    a = write_episode(tmp_path / "t0.mcap", {"a": cycle(6)})
    b = write_episode(tmp_path / "t1.mcap", {"a": cycle(4)}, roles={"a": "chef"})
    pf = prefill_from_episodes([a, b])
    by = {(e.role, e.prev, e.next): e for e in pf.entries}
    assert by[("agent", "x", "y")].count == 2 and by[("agent", "z", "x")].count == 1
    assert by[("agent", None, "x")].ranges["held"] == (0, 0)
    assert by[("agent", "x", "y")].ranges["step"] == (5, 15)
    assert by[("chef", "z", "x")].count == 1
    sel = {(s.role, s.plan_type): (s.candidates, s.confirmed) for s in pf.selection}
    assert sel[("agent", "x")] == (6, 2)               # no 'available' recorded: every decision
    # the JSON round trip gives the same warm start and the same replay
    path = tmp_path / "pf.json"
    pf.save(path)
    loaded = Prefill.load(path)
    assert warm_start_from_prefill(loaded) == warm_start_from_prefill(pf)
    ev = write_episode(tmp_path / "e.mcap", {"a": cycle(12)})
    r1 = replay(ev, strategy="agenticcache", prefill=[a, b])
    r2 = replay(ev, strategy="agenticcache", prefill=str(path))
    assert r1.summary.equals(r2.summary)
    assert r1.totals["misses"] == 0                   # warm: every transition is known
    assert r1.config["prefill"].startswith("training episodes")


def test_order_three_warm_start_needs_episodes(tmp_path: Path) -> None:
    a = write_episode(tmp_path / "t0.mcap", {"a": cycle(9)})
    w3 = warm_start_from_episodes([a], order=3)
    assert w3.order == 3 and all(len(s.context) == 2 for s in w3.seeds)
    assert Seed("agent", ("x", "y"), "z", 3, {"held": (0, 0), "step": (8, 28)}) in w3.seeds
    with pytest.raises(ConfigError, match="order-1 or order-2 cache, not order 3"):
        warm_start_from_prefill(prefill_from_episodes([a]), 3)
    ev = write_episode(tmp_path / "e.mcap", {"a": cycle(9)})
    assert replay(ev, strategy="agenticcache", policy="agenticcache:order=3", prefill=[a]).totals["misses"] == 0


def test_ablations(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    train = write_episode(tmp_path / "t.mcap", {"a": random_plans(rng, 60)})
    ev = write_episode(tmp_path / "e.mcap", {"a": random_plans(rng, 60)})
    res = {}
    for name, opts in {"static": "updates=false,replacement=false", "updates": "replacement=false",
                       "replacement": "updates=false", "full": ""}.items():
        spec = "agenticcache" + (":" + opts if opts else "")
        res[name] = replay(ev, strategy=spec, prefill=[train], delay="lognormal", seed=1).totals
    assert res["static"]["llm_calls"] == res["static"]["misses"]      # no background query
    assert res["static"]["corrections"] == 0 and res["replacement"]["replacements"] > 0
    assert res["updates"]["replacements"] == 0
    assert res["full"]["corrections"] > 0


# -- plug-ins: a policy and a strategy written as hooks in this file ---------------------------

@dataclass(frozen=True)
class FrequencyConfig:
    """A user policy: the most frequent successor of the previous plan type, no filtering."""

    name: ClassVar[str] = "test-frequency"
    kernel: ClassVar[str] = __name__


FreqData = namedtuple("FreqData", ["n_types"])
FreqState = namedtuple("FreqState", ["prev", "counts"])


def prepare(data, warm, cfg):
    return FreqData(data.n_types)


def pack(cfg):
    return np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.float64)


def entry_bytes(pd):
    return 4


def alloc(pd, ki, kf, n_agents, hint):
    return FreqState(np.full(n_agents, pd.n_types, dtype=np.int64),
                     np.zeros((n_agents, pd.n_types + 1, pd.n_types), dtype=np.int64))


def context(ps, a):
    return ps.prev[a]


def executed(ps, pd, ki, a, t):
    ps.prev[a] = t


def predict(ps, pd, ki, kf, dr, a, ctx, row, exclude, relax, fast):
    best = -1
    for t in range(pd.n_types):
        c = ps.counts[a, ctx, t]
        if c > 0 and not (exclude >> t) & 1 and (best == -1 or c > ps.counts[a, ctx, best]):
            best = t
    return best


def confirm(ps, pd, ki, kf, a, ctx, row, t, add):
    ps.counts[a, ctx, t] += add


def correct(ps, pd, ki, kf, a, ctx, row, answer, wrong, add, floor):
    ps.counts[a, ctx, answer] += add
    if wrong >= 0 and wrong != answer and ps.counts[a, ctx, wrong] > max(floor, 0):
        ps.counts[a, ctx, wrong] -= 1


def insert(ps, pd, ki, kf, a, ctx, row, t, add):
    ps.counts[a, ctx, t] += add


def size(ps, a):
    n = 0
    for c in ps.counts[a].ravel():
        n += c > 0
    return n


def error(ps):
    return 0


def entries(ps, a):
    return []


def test_a_user_policy_matches_the_builtin_it_reimplements(tmp_path: Path) -> None:
    POLICIES.add("test-frequency", FrequencyConfig, replace=True)
    ep = write_episode(tmp_path / "f.mcap", {"a": cycle(30), "b": cycle(21)})
    mine = replay(ep, strategy="agenticcache", policy="test-frequency", delay="lognormal", seed=3)
    builtin = replay(ep, strategy="agenticcache", policy="agenticcache:scoring=C,fields=", delay="lognormal", seed=3)
    assert mine.events.equals(builtin.events)
    assert mine.totals == builtin.totals
    plain_python = replay(ep, strategy="agenticcache", policy="test-frequency", delay="lognormal", seed=3, jit=False)
    assert plain_python.totals == mine.totals
    with pytest.raises(ConfigError, match="already registered"):
        POLICIES.add("test-frequency", FrequencyConfig)


def test_a_user_strategy_plugs_in_without_touching_the_engine(tmp_path: Path) -> None:
    STRATEGIES.add("test-eager", EagerConfig, replace=True)
    rng = np.random.default_rng(9)
    ep = write_episode(tmp_path / "u.mcap", {"a": random_plans(rng, 20), "b": random_plans(rng, 20)})
    # plain Python: a plug-in that numba need not compile (the policy above is compiled)
    assert replay(ep, strategy="test-eager", jit=False).totals == replay(ep, strategy="sync:serial_calls=false").totals


def test_min_share_turns_unsure_predictions_into_misses(data: EpisodeData) -> None:
    seeds = [Seed(None, ("x",), "y", 6, {}), Seed(None, ("x",), "z", 4, {})]
    assert cache(data, seeds, scoring="C", min_share=0.6).predict(0, X, 0) == Y     # 6/10
    assert cache(data, seeds, scoring="C", min_share=0.61).predict(0, X, 0) == MISS
    with pytest.raises(ConfigError, match=r"min_share must be in \[0, 1\]"):
        AgenticCacheConfig(min_share=1.5)


def test_the_published_tdw_mat_prefill_warm_starts_the_cache(artifact_dir: Path, tmp_path: Path) -> None:
    from cachesim.cachefiles import load_cache_file

    pf = Prefill.from_table(load_cache_file(artifact_dir / "tdw-mat" / "action_2gram_grouped_by_start_v4.txt"))
    warm = warm_start_from_prefill(pf)
    assert len(warm.seeds) == 35   # the paper's N = 35
    plans = [(t, 50, {"held": 0}, 0, 10.0, 3000, 800) for t in ("go to", "explore", "go grasp target", "transport")]
    ep = write_episode(tmp_path / "m.mcap", {"alice": plans}, sps=0.1, budget=3000,
                       types=("go to", "explore", "go grasp target", "go grasp container", "put into container",
                              "transport", "send message"), benchmark="tdw-mat")
    r = replay(ep, strategy="agenticcache", prefill=warm)
    policy = Cache(EpisodeData.from_episode(ep), warm, AgenticCacheConfig())
    assert policy.unknown_seeds == 0 and policy.size(0) == 35
    assert r.totals["hits"] > 0

"""The compiled n-gram cache hooks (:mod:`cachesim.policies.ngram`) and the oracle policy's
(:mod:`cachesim.policies.oracle_kernel`).

The property test drives the hooks and the readable cache of ``tests/ngram_oracle.py`` with the
same random operation sequences on random small episodes, warm starts and knobs, both drawing
tie-break uniforms from the same buffer, and compares every prediction, every cache's size and
entries, the importance counts and the uniforms consumed after each operation.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ngram_oracle import ReadableNgramCache

from cachesim.draws import N_STREAMS, S_POLICY, Draws
from cachesim.episode_data import EpisodeData
from cachesim.errors import ConfigError
from cachesim.policies import ngram, oracle_kernel
from cachesim.policies.agenticcache import AgenticCacheConfig, OracleConfig
from cachesim.trace import Agent, EpisodeInfo, FieldSpec
from cachesim.warmstart import Seed, WarmStart

FIELDS = (FieldSpec("f0", "int", 1), FieldSpec("f1", "int", 2))


def make_data(n_types: int, roles: list[str], rows: list[tuple[int, int, int, tuple[int, ...], int | None]],
              fields: tuple[FieldSpec, ...] = FIELDS) -> EpisodeData:
    """An episode's integer view from rows ``(agent, type, step, field values, available mask
    or None)`` (only what policies read is meaningful)."""
    types = tuple(f"t{i}" for i in range(n_types))
    info = EpisodeInfo(benchmark="unit", episode_id="ep", planner_model="gpt-5",
                       agents=tuple(Agent(f"a{i}", r) for i, r in enumerate(roles)), step_budget=1000,
                       seconds_per_step=1.0, plan_types=types, metadata_fields=fields, success=True,
                       subgoals_done=0, subgoals_total=0)
    n = len(rows)
    full = (1 << n_types) - 1
    avail = [full if m is None else (m | (1 << t)) & full for _, t, _, _, m in rows]
    z = [0] * n
    return EpisodeData(
        info=info, n_rows=n, n_agents=len(roles), n_types=n_types, agent_lo=[0] * len(roles),
        agent_hi=[n] * len(roles), agent_of=[r[0] for r in rows], ptype=[r[1] for r in rows],
        start=[r[2] for r in rows], end=[r[2] + 1 for r in rows], dur=[1] * n, gap=z, subgoals=z,
        avail=avail, avail_types=[tuple(t for t in range(n_types) if (m >> t) & 1) for m in avail],
        n_calls=z, in_tok=z, out_tok=z, rec_lat_us=z, event_after=[False] * n,
        meta=np.asarray([r[3] for r in rows], dtype=np.int64).reshape(n, len(fields)),
        type_durs=[[1]] * n_types, call_latencies_us=[], roles=list(roles), sps_us=1_000_000, budget=1000,
        family="tdw", planner_model="gpt-5", fallback_in=0, fallback_out=0, subgoals_ref=0,
        fraction_success=False, median_dur=1.0, field_sizes={f.name: f.size_bytes for f in fields},
    )


def draws(u: np.ndarray | list[float]) -> Draws:
    """A lane's draws whose policy stream is ``u``."""
    U = np.zeros((N_STREAMS, len(u)), dtype=np.float64)
    U[S_POLICY] = u
    return Draws(U, np.zeros(1), np.zeros(N_STREAMS + 1, dtype=np.int64), np.zeros(1, dtype=np.int64))


class Hooks:
    """The compiled hooks of one job behind the readable cache's methods (``py``: the hooks'
    Python functions, for a scoring function)."""

    def __init__(self, cfg: AgenticCacheConfig, warm: WarmStart | None, data: EpisodeData, dr: Draws,
                 hint: int, py: bool = False) -> None:
        self.h = {name: getattr(getattr(ngram, name), "py_func", getattr(ngram, name)) if py else getattr(ngram, name)
                  for name in ("alloc", "context", "executed", "predict", "confirm", "correct", "insert", "size", "error")}
        self.pd = ngram.prepare(data, warm, cfg)
        self.ki, self.kf = ngram.pack(cfg)
        self.dr = dr
        self.ps = self.h["alloc"](self.pd, self.ki, self.kf, data.n_agents, hint)

    def context(self, a: int) -> int:
        return int(self.h["context"](self.ps, a))

    def executed(self, a: int, t: int) -> None:
        self.h["executed"](self.ps, self.pd, self.ki, a, t)

    def predict(self, a: int, ctx: int, row: int, exclude: int = 0, relax: int = 0, fast: int = 0) -> int:
        return int(self.h["predict"](self.ps, self.pd, self.ki, self.kf, self.dr, a, ctx, row, exclude, relax, fast))

    def confirm(self, a: int, ctx: int, row: int, t: int, add: int = 1) -> None:
        self.h["confirm"](self.ps, self.pd, self.ki, self.kf, a, ctx, row, t, add)

    def correct(self, a: int, ctx: int, row: int, answer: int, wrong: int, add: int = 1, floor: int = 0) -> None:
        self.h["correct"](self.ps, self.pd, self.ki, self.kf, a, ctx, row, answer, wrong, add, floor)

    def insert(self, a: int, ctx: int, row: int, t: int, add: int = 1) -> None:
        self.h["insert"](self.ps, self.pd, self.ki, self.kf, a, ctx, row, t, add)

    def size(self, a: int) -> int:
        return int(self.h["size"](self.ps, a))

    def error(self) -> int:
        return int(self.h["error"](self.ps))

    def entries(self, a: int) -> list:
        return ngram.entries(self.ps, a)


# ---- random scenarios ------------------------------------------------------------------------

def _score(count: int, n_conf: int, n_cand: int) -> float:
    """A scoring function with many ties."""
    return float((count + n_conf) % 3) - 0.5 * (n_cand > 4)


LOOKUPS = {"predict": 0, "relaxed": 1, "unfiltered": 2, "by_count": 4, "relaxed_by_count": 5, "unfiltered_by_count": 6}
"""``predict``'s ``relax`` for each kind of lookup (``cachesim.policies.base.RELAX_REPEAT``...)."""


@st.composite
def scenarios(draw):
    n_types = draw(st.sampled_from([1, 2, 3, 3, 4]))
    roles = draw(st.lists(st.sampled_from(["r0", "r1"]), min_size=1, max_size=3))
    n_agents = len(roles)
    recorded = draw(st.booleans())
    rows = []
    spread = draw(st.integers(0, 3))    # small: task states repeat, lookups see more candidates
    for _ in range(draw(st.integers(1, 8))):
        rows.append((draw(st.integers(0, n_agents - 1)), draw(st.integers(0, n_types - 1)), draw(st.integers(0, 12)),
                     (draw(st.integers(0, spread)), draw(st.integers(-spread // 2, spread // 2))),
                     draw(st.integers(0, (1 << n_types) - 1)) if recorded else None))
    data = make_data(n_types, roles, rows)
    order = draw(st.sampled_from([1, 1, 2, 2, 3]))
    names = [f"t{i}" for i in range(n_types)] + ["zz"]
    ctx_names = st.sampled_from([*names, None, "A"])
    seeds = []
    for _ in range(draw(st.integers(0, 10))):
        k = order - 1 if draw(st.integers(0, 9)) else draw(st.integers(0, 2))
        ranges = {}
        for f in draw(st.lists(st.sampled_from(["f0", "f1", "step"]), max_size=3, unique=True)):
            a = draw(st.integers(-2, 10))
            ranges[f] = (a + draw(st.sampled_from([0, 0.5])), a + draw(st.integers(0, 4)))
        seeds.append(Seed(draw(st.sampled_from([None, "r0", "r1", "rx"])), tuple(draw(ctx_names) for _ in range(k)),
                          draw(st.sampled_from(names)), draw(st.integers(1, 3)), ranges))
    selection = {(draw(st.sampled_from([None, "r0", "r1"])), draw(st.sampled_from(names))):
                 (draw(st.integers(0, 6)), draw(st.integers(0, 3))) for _ in range(draw(st.integers(0, 5)))}
    aliases = {(draw(st.sampled_from([None, "r0"])), draw(st.sampled_from(names))): "A"
               for _ in range(draw(st.integers(0, 2)))}
    warm = None if draw(st.integers(0, 4)) == 0 else WarmStart(order, tuple(seeds), selection, aliases)
    cfg = AgenticCacheConfig(
        order=order, scoring=draw(st.sampled_from(["C*I", "C", "I", "C", "C", _score])),
        fields=draw(st.sampled_from([None, (), (), ("f0",), ("step",), ("f1", "step"), ("step", "f0", "f1")])),
        capacity=draw(st.sampled_from([None, None, 1, 2, 3, 5])), eviction=draw(st.sampled_from(["lru", "lfu"])),
        shared=draw(st.booleans()), respect_available=draw(st.booleans()),
        min_share=draw(st.sampled_from([0.0, 0.0, 0.3, 0.5, 1.0])), min_obs=draw(st.integers(1, 3)),
        clock_fields=draw(st.sampled_from([("step",), (), ("f0",), ("f1", "step")])),
        candidates=draw(st.sampled_from(["available", "cache"])),
    )
    n_rows = len(rows)
    mod = (n_types + 1) ** (order - 1)
    ops = []
    for _ in range(draw(st.integers(1, 40))):
        kind = draw(st.sampled_from(["executed", "predict", "predict", "predict", "relaxed", "unfiltered", "by_count",
                                     "relaxed_by_count", "unfiltered_by_count", "confirm", "correct", "insert",
                                     "insert"]))
        a = draw(st.integers(0, n_agents - 1))
        ctx = None if draw(st.integers(0, 3)) else draw(st.integers(0, mod - 1))
        ex = draw(st.integers(0, (1 << n_types) - 1)) if draw(st.integers(0, 2)) == 0 else 0
        flags = draw(st.sampled_from([0, 0, 0, 8, 16, 24]))      # RELAX_FROZEN, RELAX_FAST_RATE1
        fast = draw(st.integers(0, (1 << n_types) - 1)) if draw(st.integers(0, 3)) == 0 else 0
        ops.append((kind, a, ctx, draw(st.integers(0, n_rows - 1)), draw(st.integers(0, n_types - 1)),
                    draw(st.integers(-1, n_types - 1)), ex, flags, fast))
    return data, warm, cfg, ops, draw(st.integers(0, 2**32 - 1))


def run_scenario(data, warm, cfg, ops, useed) -> list[int]:
    """Drive the hooks and the readable cache through ``ops``, checking them after each; the
    predictions."""
    u = np.random.default_rng(useed).random(512)
    dr = draws(u)
    used = [0]

    def uniform() -> float:
        used[0] += 1
        return float(u[used[0] - 1])

    fn = callable(cfg.scoring)
    if fn:
        ngram.score_fn = cfg.scoring
    try:
        hooks = Hooks(cfg, warm, data, dr, hint=len(ops), py=fn)
        oracle = ReadableNgramCache(cfg, warm, data, uniform)
        assert hooks.pd.unknown_seeds == oracle.unknown_seeds
        out = []

        def check() -> None:
            for a in range(data.n_agents):
                assert hooks.context(a) == oracle.context(a)
                assert hooks.size(a) == oracle.size(a)
                assert hooks.entries(a) == oracle.entries(a)
                c = oracle.cache_of[a]
                assert hooks.ps.nconf[hooks.ps.cache_of[a]].tolist() == oracle.nconf[c]
                assert hooks.ps.ncand[hooks.ps.cache_of[a]].tolist() == oracle.ncand[c]
            assert int(dr.cur[S_POLICY]) == used[0]
            assert hooks.error() == 0 and int(dr.need[0]) == 0

        check()
        for kind, a, ctx, row, t, wrong, ex, flags, fast in ops:
            if ctx is None:
                ctx = oracle.context(a)
            if kind == "executed":
                hooks.executed(a, t)
                oracle.executed(a, t)
            elif kind in LOOKUPS:
                relax = LOOKUPS[kind] | flags
                got = hooks.predict(a, ctx, row, ex, relax, fast)
                assert got == oracle.predict(a, ctx, row, ex, relax, fast)
                out.append(got)
            else:
                add = 2 if flags & 16 else 1              # reuse the drawn flags: +2 and a floor of 1 now and then
                args = (a, ctx, row, t, wrong, add, 1 if flags & 8 else 0) if kind == "correct" else (a, ctx, row, t, add)
                getattr(hooks, kind)(*args)
                getattr(oracle, kind)(*args)
            check()
        return out
    finally:
        ngram.score_fn = _DEFAULT_SCORE


_DEFAULT_SCORE = ngram.score_fn


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_hooks_match_the_readable_cache(sc) -> None:
    run_scenario(*sc)


# ---- closed forms ----------------------------------------------------------------------------

def _rows_f0(values: list[int]) -> list[tuple]:
    return [(0, 0, 10 * i, (v, 0), None) for i, v in enumerate(values)]


def test_a_seeded_entry_outside_its_range_is_not_predicted() -> None:
    data = make_data(3, ["r0"], _rows_f0([0, 2, 1]))
    warm = WarmStart(2, (Seed(None, (None,), "t1", 5, {"f0": (0, 1)}),))
    h = Hooks(AgenticCacheConfig(), warm, data, draws([0.5]), hint=4)
    start = h.context(0)
    assert [h.predict(0, start, r) for r in range(3)] == [1, -1, 1]
    # a seeded clock range filters as it is: step 20 is outside (0, 10)
    warm = WarmStart(2, (Seed(None, (None,), "t1", 5, {"step": (0, 10)}),))
    h = Hooks(AgenticCacheConfig(fields=("step",)), warm, data, draws([0.5]), hint=4)
    assert [h.predict(0, start, r) for r in range(3)] == [1, 1, -1]


def test_a_learned_entry_filters_after_min_obs_observations() -> None:
    data = make_data(2, ["r0"], _rows_f0([0, 3, 1, 2]))
    h = Hooks(AgenticCacheConfig(order=1, min_obs=2, fields=("f0", "step")), None, data, draws([0.5]), hint=4)
    h.insert(0, 0, 0, 1)
    assert h.entries(0) == [(0, 1, 1, [0, -ngram.BIG], [0, ngram.BIG])]
    assert h.predict(0, 0, 1) == 1                  # one observation: unfiltered
    h.insert(0, 0, 2, 1)                            # two: f0 in [0, 1] filters, step is a clock
    assert h.entries(0) == [(0, 1, 2, [0, -ngram.BIG], [1, ngram.BIG])]
    assert [h.predict(0, 0, r) for r in range(4)] == [1, -1, 1, -1]


def test_eviction_ties_go_to_the_smallest_context_and_type() -> None:
    data = make_data(3, ["r0"], _rows_f0([0, 0, 0]))
    seeds = (Seed(None, ("t1",), "t0", 2), Seed(None, ("t0",), "t2", 2), Seed(None, ("t0",), "t1", 1))
    warm = WarmStart(2, seeds)
    for eviction, predicted_ctx, left in (("lru", None, [(1, 0), (2, 1)]), ("lfu", 0, [(0, 2), (2, 1)])):
        h = Hooks(AgenticCacheConfig(capacity=2, eviction=eviction), warm, data, draws([0.5]), hint=4)
        # capacity keeps the two largest counts: <t0 -> t2> and <t1 -> t0>, never used
        assert [(e[0], e[1]) for e in h.entries(0)] == [(0, 2), (1, 0)]
        if predicted_ctx is not None:
            assert h.predict(0, predicted_ctx, 0) == 2  # lfu: <t0 -> t2> used once
        h.insert(0, 2, 0, 1)                        # <t2 -> t1> into the full cache
        assert [(e[0], e[1]) for e in h.entries(0)] == left
        assert h.size(0) == 2


def test_prediction_ties_follow_the_reservoir_rule_in_type_order() -> None:
    data = make_data(3, ["r0"], _rows_f0([0]))
    warm = WarmStart(1, tuple(Seed(None, (), t, 2) for t in ("t2", "t0", "t1")))
    cfg = AgenticCacheConfig(order=1, scoring="C")
    # t0 first; t1 (ties = 2) replaces it when u * 2 < 1; t2 (ties = 3) when u * 3 < 1
    for u, want in (([0.9, 0.9], 0), ([0.4, 0.9], 1), ([0.9, 0.3], 2), ([0.4, 0.3], 2), ([0.5, 0.34], 0)):
        dr = draws(u)
        h = Hooks(cfg, warm, data, dr, hint=1)
        assert h.predict(0, 0, 0) == want
        assert int(dr.cur[S_POLICY]) == 2
    # a larger count is no tie, and draws nothing
    dr = draws([0.0])
    h = Hooks(cfg, WarmStart(1, (Seed(None, (), "t2", 3), Seed(None, (), "t0", 2))), data, dr, hint=1)
    assert h.predict(0, 0, 0) == 2 and int(dr.cur[S_POLICY]) == 0


def test_an_exhausted_pool_raises_the_error_flag() -> None:
    data = make_data(2, ["r0"], _rows_f0([0, 0]))
    warm = WarmStart(2, (Seed(None, (None,), "t1", 1),))
    h = Hooks(AgenticCacheConfig(), warm, data, draws([0.5]), hint=0)
    assert h.size(0) == 1 and h.error() == 0
    h.confirm(0, h.context(0), 0, 1)                # raises the seed: no new entry
    assert h.error() == 0 and h.entries(0)[0][2] == 2
    h.insert(0, 0, 0, 1)                            # a new entry: no room
    assert h.error() == 1 and h.size(0) == 1
    h = Hooks(AgenticCacheConfig(), warm, data, draws([0.5]), hint=1)
    h.insert(0, 0, 0, 1)
    assert h.error() == 0 and h.size(0) == 2
    # a dropped entry's slot is reused
    h.correct(0, h.context(0), 0, 0, 1)
    h.correct(0, h.context(0), 0, 0, 1)
    assert h.error() == 1 and h.size(0) == 2       # <start -> t0> took the slot; <start -> t1> dropped
    h = Hooks(AgenticCacheConfig(), warm, data, draws([0.5]), hint=1)
    h.correct(0, 0, 0, 0, 1)                        # <t0 -> t0> added, no <t0 -> t1> to lower
    h.correct(0, h.context(0), 0, 0, 1)             # <start -> t0> needs a slot, <start -> t1> drops
    assert h.error() == 1
    h.correct(0, h.context(0), 0, 0, 1)             # now <start -> t1>'s slot is free
    assert h.error() == 1 and [(e[0], e[1]) for e in h.entries(0)] == [(0, 0), (2, 0)]


def test_shared_and_per_role_caches_and_their_warm_start() -> None:
    data = make_data(2, ["r0", "r1", "r0"], _rows_f0([0]))
    seeds = (Seed("r0", (None,), "t0", 2), Seed("r1", (None,), "t1", 3), Seed(None, (None,), "t1", 1),
             Seed("r0", ("nope",), "t1", 1), Seed(None, (None,), "nope", 1))
    warm = WarmStart(2, seeds, selection={("r0", "t0"): (4, 2), (None, "t0"): (1, 1)})
    h = Hooks(AgenticCacheConfig(fields=()), warm, data, draws([0.5]), hint=2)
    assert h.pd.unknown_seeds == 2 + 1          # per role: r0 both unknown seeds, r1 the role-less one
    assert h.entries(0) == [(2, 0, 2, [], []), (2, 1, 1, [], [])]
    assert h.entries(1) == [(2, 1, 4, [], [])]
    assert h.ps.ncand[:, 0].tolist() == [5, 1, 5] and h.ps.nconf[:, 0].tolist() == [3, 1, 3]
    h.insert(0, 0, 0, 1)
    assert h.size(0) == 3 and h.size(2) == 2
    h = Hooks(AgenticCacheConfig(shared=True, fields=()), warm, data, draws([0.5]), hint=2)
    assert h.entries(0) == h.entries(2) == [(2, 0, 2, [], []), (2, 1, 4, [], [])]
    h.insert(1, 0, 0, 1)
    assert h.size(0) == h.size(2) == 3 and h.pd.unknown_seeds == 2
    assert ngram.entry_bytes(h.pd) == 4
    assert ngram.entry_bytes(ngram.prepare(data, warm, AgenticCacheConfig())) == 4 + 1 + 2
    assert ngram.entry_bytes(ngram.prepare(data, warm, AgenticCacheConfig(fields=("step", "f0")))) == 4 + 4 + 1


def test_prepare_rejects_what_the_reference_rejects() -> None:
    data = make_data(2, ["r0"], _rows_f0([0]))
    with pytest.raises(ConfigError, match="order 2"):
        ngram.prepare(data, WarmStart(2), AgenticCacheConfig(order=1))
    with pytest.raises(ConfigError, match="not recorded"):
        ngram.prepare(data, None, AgenticCacheConfig(fields=("nope",)))


def test_a_recorded_trace_and_its_training_warm_start(tmp_path: Path) -> None:
    from test_engine import random_plans, write_episode

    from cachesim.warmstart import warm_start_from_episodes

    rng = np.random.default_rng(5)
    roles = {"a": "r0", "b": "r1"}
    train = [write_episode(tmp_path / f"t{i}.mcap", {"a": random_plans(rng, 20), "b": random_plans(rng, 15)}, roles=roles)
             for i in range(2)]
    ep = write_episode(tmp_path / "e.mcap", {"a": random_plans(rng, 20), "b": random_plans(rng, 20)}, roles=roles)
    data = EpisodeData.from_episode(ep)
    for order in (1, 2, 3):
        warm = warm_start_from_episodes(train, order)
        for cfg, size in ((AgenticCacheConfig(order=order), 4 + 1),
                          (AgenticCacheConfig(order=order, capacity=4, shared=True, min_obs=1, fields=("held", "step")), 4 + 1 + 4)):
            ops = [(kind, data.agent_of[r], None, r, data.ptype[r], -1, 0, 0, 0)
                   for r in range(data.n_rows) for kind in ("predict", "insert", "executed")]
            preds = run_scenario(data, warm, cfg, ops, 0)
            assert any(p >= 0 for p in preds)
            assert ngram.entry_bytes(ngram.prepare(data, warm, cfg)) == size


_SCRIPT = """
import json, sys
sys.path.insert(0, sys.argv[1])
from test_policy_kernel import fixed_scenarios, run_scenario
print(json.dumps([run_scenario(*sc) for sc in fixed_scenarios()]))
"""


def fixed_scenarios() -> list[tuple]:
    """Three scenarios replayed compiled and under ``NUMBA_DISABLE_JIT=1``."""
    out = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        rows = [(int(rng.integers(2)), int(rng.integers(3)), 3 * i, (int(rng.integers(3)), 0), None) for i in range(10)]
        data = make_data(3, ["r0", "r1"], rows)
        warm = WarmStart(2, tuple(Seed(None, (str(rng.choice(["t0", "t1", "t2"])),), str(rng.choice(["t0", "t1", "t2"])),
                                       int(rng.integers(1, 3)), {"f0": (0, int(rng.integers(3)))}) for _ in range(8)))
        cfg = AgenticCacheConfig(scoring="C", capacity=[None, 3, 4][seed], eviction=["lru", "lfu", "lru"][seed],
                                 min_obs=1 + seed % 2)
        ops = []
        for _ in range(60):
            kind = ["executed", "predict", "predict", "confirm", "correct", "insert"][int(rng.integers(6))]
            ops.append((kind, int(rng.integers(2)), None, int(rng.integers(10)), int(rng.integers(3)),
                        int(rng.integers(-1, 3)), int(rng.integers(8)) * int(rng.random() < 0.3),
                        [0, 8, 16, 24][int(rng.integers(4))], int(rng.integers(8)) * int(rng.random() < 0.3)))
        out.append((data, warm, cfg, ops, seed))
    return out


def test_plain_python_gives_the_compiled_results() -> None:
    compiled = [run_scenario(*sc) for sc in fixed_scenarios()]
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", _SCRIPT, str(Path(__file__).parent)], env=env, check=True,
                          capture_output=True, text=True)
    assert json.loads(done.stdout) == compiled
    assert sum(len(p) for p in compiled) > 30


# ---- the oracle policy -----------------------------------------------------------------------

def test_the_oracle_policy_predicts_the_reference_plan() -> None:
    data = make_data(3, ["r0", "r1"], [(0, 2, 0, (0, 0), None), (1, 0, 0, (0, 0), None)])
    pd = oracle_kernel.prepare(data, None, OracleConfig())
    ki, kf = oracle_kernel.pack(OracleConfig())
    ps = oracle_kernel.alloc(pd, ki, kf, 2, 0)
    dr = draws([0.5])
    ctx = oracle_kernel.context(ps, 1)
    assert oracle_kernel.predict(ps, pd, ki, kf, dr, 1, ctx, 0, 0, 0, 0) == 2
    assert oracle_kernel.predict(ps, pd, ki, kf, dr, 1, ctx, 0, 0b100, 0, 0) == -1
    assert oracle_kernel.predict(ps, pd, ki, kf, dr, 0, ctx, 1, 0b110, 0, 0) == 0
    oracle_kernel.executed(ps, pd, ki, 0, 1)
    oracle_kernel.confirm(ps, pd, ki, kf, 0, ctx, 0, 2, 1)
    oracle_kernel.correct(ps, pd, ki, kf, 0, ctx, 0, 2, -1, 1, 0)
    oracle_kernel.insert(ps, pd, ki, kf, 0, ctx, 0, 2, 1)
    assert oracle_kernel.size(ps, 0) == 0 and oracle_kernel.error(ps) == 0
    assert oracle_kernel.entries(ps, 0) == [] and oracle_kernel.entry_bytes(pd) == 0
    assert int(dr.cur[S_POLICY]) == 0

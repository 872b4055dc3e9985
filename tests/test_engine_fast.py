"""The fused loops of :mod:`cachesim.engine.fast` and the compiled kernel of
:mod:`cachesim.engine.jit` give the generic engine's results, bit for bit.

Every metric, the event log and the plan log are compared on the golden episodes (every delay
model, both blocking modes, undo steps, the strategy's and the policy's knobs) and on every
bundled trace folder (several seeds); the kernel's buffer regrowth, its final cache and the
Python loop it falls back to are checked the same way.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_engine_golden import DELAYS, _episodes

from cachesim.delay import delay_config
from cachesim.engine import EngineConfig, fast, jit
from cachesim.engine.sim import Sim
from cachesim.policies import policy_config
from cachesim.replay import episode_data, episode_rngs, replay, resolve_warm_start
from cachesim.strategies import strategy_config
from cachesim.trace import read_episodes

REPO = Path(__file__).resolve().parent.parent
FOLDERS = sorted(d for d in (REPO / "traces").glob("*/gpt-5*") if d.is_dir())

VARIANTS = [
    ("sync", None),
    ("agenticcache", None),
    ("agenticcache", "oracle"),
    ("agenticcache:updates=false,replacement=false", None),
    ("agenticcache:context=executed,retry_wrong=true,query_period=3", "agenticcache:capacity=3,eviction=lfu"),
    ("agenticcache:confirm_suppression=false,correction_suppression=false,reuse_inflight=false",
     "agenticcache:shared=true,scoring=C,candidates=cache,min_share=0.4,min_obs=1"),
    ("agenticcache", "agenticcache:order=3,scoring=I,capacity=4"),
    ("agenticcache", "agenticcache:order=1,respect_available=false,clock_fields="),
    ("agenticcache:replacement=false", "agenticcache:capacity=20,eviction=lru,min_obs=3"),
    ("agenticcache", "agenticcache:scoring=C*I,fields=step"),
]


def _same(kw: dict) -> None:
    fast_r = replay(**kw)
    slow = replay(fast=False, **kw)
    assert fast_r.totals == slow.totals
    for name in ("summary", "episodes", "events", "plans"):
        assert getattr(fast_r, name).equals(getattr(slow, name)), name


def _folder(folder: Path) -> tuple[list, list]:
    """The evaluation episodes and the training episodes (the warm start of any order)."""
    return list(read_episodes(sorted(folder.glob("*.mcap")))), list(read_episodes(folder / "train"))


def test_the_fused_loops_are_used_for_the_builtin_strategies() -> None:
    for spec, policy in VARIANTS:
        s = strategy_config(spec)
        pol = policy_config(policy or "agenticcache").build(None) if s.uses_policy else None
        assert s.build(pol).fused() is not None, (spec, policy)
    assert strategy_config("parallel").build().fused() is None


@pytest.mark.parametrize("delay", list(DELAYS))
def test_golden_episodes(tmp_path: Path, delay: str) -> None:
    eps = _episodes(tmp_path)
    for spec, policy in VARIANTS:
        for engine in (EngineConfig(), EngineConfig(blocking="agent", undo_steps=2)):
            prefill = [eps["train"]] if spec.startswith("agenticcache") and policy != "oracle" else None
            _same(dict(episodes=[eps["duo"], eps["solo"]], strategy=spec, policy=policy, delay=DELAYS[delay],
                       seed=1, prefill=prefill, engine=engine))
        _same(dict(episodes=[eps["duo"], eps["solo"]], strategy=spec, policy=policy, delay=DELAYS[delay], seed=2,
                   target_model="gpt-5-mini", record_events=False))


@pytest.mark.parametrize("folder", FOLDERS, ids=[f"{f.parent.name}/{f.name}" for f in FOLDERS])
def test_bundled_traces(folder: Path) -> None:
    if not any(folder.glob("*.mcap")):
        pytest.fail(f"no bundled traces in {folder}; run `make traces`")
    evals, warm = _folder(folder)
    for i, (spec, policy) in enumerate(VARIANTS):
        engines = (EngineConfig(), EngineConfig(blocking="agent", undo_steps=3)) if i < 4 else (EngineConfig(),)
        for engine in engines:
            _same(dict(episodes=evals, strategy=spec, policy=policy, delay="lognormal", seed=5 + i,
                       prefill=warm if spec.startswith("agenticcache") and policy != "oracle" else None,
                       engine=engine))


def test_the_kernel_gives_the_same_results_whatever_its_first_buffer_sizes(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Every buffer starts at one slot: each run stops on a full buffer and is replayed from the
    start with a larger one, drawing on from the same generators."""
    monkeypatch.setattr(fast, "INITIAL_CAPACITY", {k: 1 for k in ("heap", "query", "log", "exec", "entry")})
    eps = _episodes(tmp_path)
    for spec, policy in VARIANTS[1:]:
        for delay in ("lognormal", "empirical", "recorded"):
            _same(dict(episodes=[eps["duo"], eps["solo"]], strategy=spec, policy=policy, delay=delay, seed=3,
                       prefill=[eps["train"]] if policy != "oracle" else None))
    evals, warm = _folder(REPO / "traces" / "tdw-mat" / "gpt-5")
    _same(dict(episodes=evals, strategy="agenticcache", delay="lognormal", seed=0, prefill=warm))


def _sim(ep, spec: str, policy: str, train: list | None, delay: str = "lognormal") -> Sim:
    p_cfg = policy_config(policy)
    strat = strategy_config(spec).build(p_cfg.build(resolve_warm_start(train, p_cfg.order)))
    data = episode_data(ep)
    rngs = episode_rngs(7, ep.info.episode_id)
    model = delay_config(delay).build()
    model.begin(data, rngs["delay"])
    return Sim(data, strat, model, EngineConfig(), rngs, data.planner_model)


@pytest.mark.parametrize("policy", ["agenticcache", "agenticcache:capacity=5,eviction=lfu,shared=true"])
def test_the_kernel_leaves_the_cache_the_python_loop_leaves(policy: str) -> None:
    evals, warm = _folder(REPO / "traces" / "tdw-game" / "gpt-5")
    for ep in evals:
        compiled, python = _sim(ep, "agenticcache", policy, warm), _sim(ep, "agenticcache", policy, warm)
        fast.run_agenticcache(compiled)
        python.strategy.begin(python)
        fast.run_agenticcache_py(python)
        cp, pp = compiled.strategy.policy, python.strategy.policy
        assert cp.final_entries is not None and pp.final_entries is None
        for a in range(compiled.n_agents):
            assert cp.entries(a) == pp.entries(a)
            assert cp.size(a) == pp.size(a)
        assert (cp.nconf, cp.ncand, cp.tick, cp.ctx) == (pp.nconf, pp.ncand, pp.tick, pp.ctx)
        assert compiled.ev == python.ev and compiled.pl == python.pl and compiled.c_extra == python.c_extra


def test_the_kernel_replays_where_it_applies_and_the_python_loop_elsewhere(monkeypatch: pytest.MonkeyPatch) -> None:
    evals, warm = _folder(REPO / "traces" / "tdw-mat" / "gpt-5")
    used = []
    real = fast.run_agenticcache_py
    monkeypatch.setattr(fast, "run_agenticcache_py", lambda sim, oracle=False: (used.append(1), real(sim, oracle)))
    for delay in ("lognormal", "recorded", "constant", "ttft+tpot", "empirical"):
        replay(evals, strategy="agenticcache", delay=delay, prefill=warm)
    replay(evals, strategy="agenticcache", policy="oracle", delay="lognormal")
    assert not used
    replay(evals, strategy="agenticcache", delay="queue:base=lognormal,slots=1", prefill=warm)
    assert len(used) == len(evals)
    replay(evals, strategy="agenticcache", policy=policy_config("agenticcache:scoring=C").__class__(
        scoring=lambda c, k, n: float(c)), delay="lognormal", prefill=warm)
    assert len(used) == 2 * len(evals)


def test_the_kernel_rounds_lognormal_latencies_as_python_does() -> None:
    """The kernel computes ``int(exp(mu + sigma * z))`` itself; it must be Python's value."""
    z = np.random.default_rng(0).standard_normal(200_000)
    for mu, sigma in ((math.log(12.5e6), 0.6), (math.log(5.2e6), 1.3)):
        got = jit.lognormal_us(mu, sigma, z)
        assert got.tolist() == [int(math.exp(mu + sigma * x)) for x in z.tolist()]


@pytest.mark.parametrize(("policy", "cold"), [
    ("agenticcache", False),
    ("agenticcache:capacity=4,eviction=lru,min_obs=1", False),
    ("agenticcache:capacity=6,eviction=lfu,shared=true,min_obs=3,scoring=C", False),
    ("agenticcache:order=3,capacity=5,scoring=I,candidates=cache,min_share=0.3", False),
    ("agenticcache:order=1,clock_fields=,respect_available=false", False),
    ("agenticcache:scoring=C,respect_available=false,min_obs=3", True),
    ("agenticcache:capacity=3,eviction=lru,respect_available=false,min_obs=4", True),
    ("agenticcache:capacity=20,eviction=lru", False),
    ("agenticcache:capacity=20,eviction=lfu,shared=true", False),
])
def test_the_kernels_cache_follows_the_python_cache_operation_by_operation(policy: str, cold: bool) -> None:
    """Random inserts, confirmations, corrections and lookups on one warm-started cache: the
    kernel's cache functions and :class:`NgramCache` agree after every operation (entries in
    order, counts, selection statistics, tick, predictions and tie-breaks)."""
    evals, train = _folder(REPO / "traces" / "tdw-game" / "gpt-5")
    sim = _sim(evals[0], "agenticcache", policy, None if cold else train)
    sim.strategy.begin(sim)
    py = sim.strategy.policy
    d = sim.data
    py.rng = np.random.default_rng(9)
    py._u, py._ui = [], 0
    st = fast._static(sim, False, fast._tables(d))
    S = st.S0.copy()
    n_cap = st.n_seeds + 4000
    EI = np.zeros((n_cap, 10), dtype=np.int64)
    ELO = np.zeros((n_cap, st.M.shape[1]), dtype=np.int64)
    EHI = np.zeros_like(ELO)
    GH, GT, GS = st.G0.copy()
    NENT, NCONF, NCAND = st.NENT0.copy(), st.NCONF0.copy(), st.NCAND0.copy()
    PU = np.random.default_rng(9).random(64 * 100)
    jit._seed(S, GH, GT, GS, EI, ELO, EHI, st.seeds_i, st.seeds_lo, st.seeds_hi, st.seed_off)
    args = (st.K, GH, GT, GS, EI, ELO, EHI, NENT, NCONF, st.M, st.clock)
    rnd = np.random.default_rng(4)
    T = d.n_types
    # a few contexts, types and states, so that entries collide, tie and get evicted
    ctxs = sorted({ctx for g in py.groups for ctx in g} | {py.start_ctx})[:3]
    types = rnd.choice(T, size=min(T, 4), replace=False).tolist()
    rows = rnd.choice(d.n_rows, size=6, replace=False).tolist()
    for step in range(800):
        a = int(rnd.integers(d.n_agents))
        c = py.cache_of[a]
        ctx = int(rnd.choice(ctxs)) if rnd.random() < 0.9 else int(rnd.integers(py.mod))
        row = int(rnd.choice(rows)) if rnd.random() < 0.9 else int(rnd.integers(d.n_rows))
        t = int(rnd.choice(types)) if rnd.random() < 0.9 else int(rnd.integers(T))
        op = int(rnd.integers(4))
        if op == 0:
            py.insert(a, ctx, row, t)
            jit._insert(S, *args[:9], args[9], args[10], c, ctx, row, t)
        elif op == 1:
            py.confirm(a, ctx, row, t)
            jit._confirm(S, *args[:9], args[9], args[10], c, ctx, row, t)
        elif op == 2:
            wrong = int(rnd.integers(-1, T))
            py.correct(a, ctx, row, t, wrong)
            jit._correct(S, *args[:9], args[9], args[10], c, ctx, row, t, wrong)
        else:
            ex = (1 << int(rnd.choice(types))) if rnd.random() < 0.3 else 0
            got = jit._predict(S, st.K, GH, EI, ELO, EHI, st.M, NCONF, NCAND, st.pavail, fast._tables(d)["avail"], PU,
                               c, ctx, row, ex, float(py.min_share))
            assert got == py.predict(a, ctx, row, ex), step
        assert S[jit.ERR] == 0
        for b in range(d.n_agents):
            assert fast._entries(py.cache_of, EI, ELO, EHI, GH, b) == py.entries(b), (step, op)
        assert NENT.tolist() == py.n and NCONF.tolist() == py.nconf and NCAND.tolist() == py.ncand, step
        assert S[jit.TICK] == py.tick, step

"""The single engine: compiled == plain Python, lanes == separate replays, and the fixed bugs.

The compiled kernel and the plain-Python one are the same source (:mod:`cachesim.engine.link`);
these tests check that they agree on the bundled traces for every strategy and delay model, that
a configuration replayed among others in one kernel call gives exactly what it gives alone, and
pin the three bugs the first engine had.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_engine import cycle, write_episode

from cachesim.engine import EngineConfig
from cachesim.replay import plan_lane, replay, replay_many
from cachesim.strategies.agenticcache import _CHOICES, LOOP_KNOBS, LOOPS
from cachesim.trace import read_episodes
from cachesim.warmstart import resolve_warm_start

TRACES = Path(__file__).resolve().parents[1] / "traces"
DELAYS = ("recorded", "constant:seconds=3", "lognormal", "ttft+tpot", "empirical", "queue:base=recorded,slots=1")
STRATEGIES = ("sync", "parallel", "speculative", "agenticcache")


@pytest.fixture(scope="module")
def corpus() -> tuple[list, list]:
    """Two episodes of each benchmark (gpt-5-mini), and TDW-MAT's training episodes."""
    evals = []
    for b in ("tdw-mat", "tdw-cook", "tdw-game", "behavior-1k"):
        evals.extend(list(read_episodes(TRACES / b / "gpt-5-mini"))[:2])
    return evals, list(read_episodes(TRACES / "tdw-mat" / "gpt-5-mini" / "train"))


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_compiled_and_plain_python_agree_on_the_bundled_traces(corpus: tuple[list, list], strategy: str) -> None:
    evals, train = corpus
    warm = train if strategy == "agenticcache" else None
    for delay in DELAYS:
        fast = replay(evals, strategy=strategy, delay=delay, seed=2, prefill=warm)
        slow = replay(evals, strategy=strategy, delay=delay, seed=2, prefill=warm, jit=False)
        assert fast.totals == slow.totals, delay
        assert fast.events.equals(slow.events) and fast.plans.equals(slow.plans), delay
        assert fast.summary.equals(slow.summary), delay


@pytest.mark.parametrize("loop", ["textbook", "coela", "combo", "coherent", "coherent,miss=block,apply=replace"])
def test_every_loop_model_compiles_to_what_plain_python_gives(corpus: tuple[list, list], loop: str) -> None:
    evals, train = corpus
    fast = replay(evals, strategy=f"agenticcache:loop={loop}", delay="lognormal", seed=3, prefill=train)
    slow = replay(evals, strategy=f"agenticcache:loop={loop}", delay="lognormal", seed=3, prefill=train, jit=False)
    assert fast.totals == slow.totals
    assert fast.events.equals(slow.events) and fast.plans.equals(slow.plans)


@pytest.mark.parametrize("loop", ["textbook", "coela", "combo", "coherent", "combo,reverse=actions,irreversible=",
                                  "coherent,rollback=available,verify=moving"])
def test_every_speculative_loop_compiles_to_what_plain_python_gives(corpus: tuple[list, list], loop: str) -> None:
    evals, _ = corpus
    spec = f"speculative:loop={loop},draft_accuracy=0.4"
    fast = replay(evals, strategy=spec, delay="lognormal", seed=3)
    slow = replay(evals, strategy=spec, delay="lognormal", seed=3, jit=False)
    assert fast.totals == slow.totals
    assert fast.events.equals(slow.events) and fast.plans.equals(slow.plans)


def test_lanes_equal_separate_replays(corpus: tuple[list, list]) -> None:
    evals, train = corpus
    rng = np.random.default_rng(11)
    warm = resolve_warm_start(train, 2)
    lanes = []
    for _ in range(24):
        strategy = STRATEGIES[int(rng.integers(4))]
        knobs = {
            "sync": "sync",
            "parallel": "parallel" + (":events=false" if rng.random() < 0.5 else ""),
            "speculative": f"speculative:depth={int(rng.integers(1, 4))},draft_accuracy={rng.random():.2f},"
                           f"loop={LOOPS[int(rng.integers(len(LOOPS)))]}",
            "agenticcache": f"agenticcache:period_factor={rng.uniform(0.5, 4):.2f},replacement={rng.random() < 0.5},"
                            f"loop={LOOPS[int(rng.integers(len(LOOPS)))]},"
                            + ",".join(f"{k}={c[int(rng.integers(len(c)))]}" for k, c in zip(LOOP_KNOBS, _CHOICES, strict=True)
                                       if rng.random() < 0.4),
        }[strategy].rstrip(",")
        policy = f"agenticcache:scoring={['C*I', 'C', 'I'][int(rng.integers(3))]},min_obs={int(rng.integers(1, 4))}" \
            if strategy == "agenticcache" else None
        delay = DELAYS[int(rng.integers(len(DELAYS)))]
        engine = EngineConfig(undo_steps=int(rng.integers(0, 3)), blocking=("world", "agent")[int(rng.integers(2))])
        lanes.append(plan_lane(knobs, policy, delay, int(rng.integers(3)), warm=warm, engine=engine))
    together = replay_many(evals, lanes)
    for lane, res in zip(lanes, together, strict=True):
        alone = replay_many(evals, [lane])[0]
        assert res.totals == alone.totals
        assert res.events.equals(alone.events)


def test_lanes_that_replay_the_same_run_once(corpus: tuple[list, list]) -> None:
    """Without updates or replacement the updater's period is unused: such lanes differing only in
    it replay once (the moonshot's static ablation), each result still what it gives alone."""
    from cachesim.engine import LaneSet

    evals, train = corpus
    warm = resolve_warm_start(train, 2)
    static = [plan_lane(f"agenticcache:updates=false,replacement=false,loop=textbook,period_factor={p}", None,
                        "lognormal", 0, warm=warm) for p in (0.5, 2.0, 4.0)]
    live = [plan_lane(f"agenticcache:loop=textbook,period_factor={p}", None, "lognormal", 0, warm=warm)
            for p in (0.5, 4.0)]
    lanes = static + live
    ls = LaneSet(lanes)
    assert ls.distinct is not None and len(ls.distinct) == 3 and ls.alias == [0, 0, 0, 1, 2]
    assert LaneSet(live).distinct is None
    together = replay_many(evals, lanes)
    for lane, res in zip(lanes, together, strict=True):
        alone = replay_many(evals, [lane])[0]
        assert res.totals == alone.totals and res.events.equals(alone.events)
        assert res.config["strategy"] == alone.config["strategy"]
    assert together[0].totals == together[2].totals and together[3].totals != together[4].totals


def test_lanes_whose_periods_are_alike_on_an_episode_replay_it_once(corpus: tuple[list, list]) -> None:
    """On an episode whose plans last one step, period factors 1.5, 2.0 and 2.5 are all a period
    of two steps, 3.0 is three; under a loop whose updater does not tick (CoELA's), no period
    matters. Lanes alike on the episode replay it once and share the result, each what it gives
    alone."""
    from cachesim.engine import LaneSet, replay_episodes
    from cachesim.engine import run as engine_run
    from cachesim.replay import episode_data

    evals, train = corpus
    warm = resolve_warm_start(train, 2)
    data = next(d for d in map(episode_data, evals) if d.info.benchmark == "tdw-cook")
    assert data.median_dur == 1.0
    lanes = [plan_lane(f"agenticcache:loop=textbook,period_factor={p}", None, "lognormal", 0, warm=warm)
             for p in (1.5, 2.0, 2.5, 3.0)]
    lanes += [plan_lane(f"agenticcache:loop=coela,period_factor={p}", None, "lognormal", 0, warm=warm)
              for p in (0.5, 4.0)]
    ls = LaneSet(lanes)
    (res,) = replay_episodes([data], ls)
    plan = engine_run._calls(data, ls)
    assert plan.alias == [0, 0, 0, 3, 4, 4]
    assert sorted(i for c in plan.calls for i in c.g.lanes) == [0, 3, 4]
    for lane, r in zip(lanes, res, strict=True):
        ((alone,),) = replay_episodes([data], LaneSet([lane]))
        assert all(np.array_equal(getattr(alone, f), getattr(r, f)) for f in ("s", "c", "ev", "pl"))


def test_the_period_an_episode_resolves_is_the_kernels() -> None:
    """``episode_canonical`` resolves ``period_factor`` to the steps the kernel computes for the
    episode: a lane given that period replays exactly as the factor does, for random factors on
    episodes of long (TDW-MAT, a median of 44 steps) and one-step (TDW-COOK) plans."""
    from cachesim.engine import LaneSet, replay_episodes
    from cachesim.replay import episode_data
    from cachesim.strategies.agenticcache import episode_canonical

    rng = np.random.default_rng(3)
    for bench in ("tdw-mat", "tdw-cook"):
        data = episode_data(next(iter(read_episodes(TRACES / bench / "gpt-5"))))
        for f in (0.5, 2.5, 4.5, *rng.uniform(0.05, 6.0, 3).tolist()):  # ties (x.5 steps) round to even, as rint does
            lane = plan_lane(f"agenticcache:loop=textbook,period_factor={f!r}", None, "lognormal", 1)
            p = episode_canonical(lane.strategy, data).query_period
            fixed = plan_lane(f"agenticcache:loop=textbook,query_period={p}", None, "lognormal", 1)
            ((a,),) = replay_episodes([data], LaneSet([lane]))
            ((b,),) = replay_episodes([data], LaneSet([fixed]))
            assert all(np.array_equal(getattr(a, x), getattr(b, x)) for x in ("s", "c", "ev", "pl")), (bench, f, p)


def test_episodes_replayed_in_one_call_equal_each_alone(corpus: tuple[list, list],
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """replay_episodes (one kernel call for a list of episodes) gives each episode what
    replay_lanes gives it alone: an episode listed twice included, and with buffers too small at
    first (every call replayed again with larger ones, then the kept batch rebuilt)."""
    from cachesim.engine import LaneSet, replay_episodes, replay_lanes
    from cachesim.engine import run as engine_run
    from cachesim.episode_data import EpisodeData

    evals, train = corpus
    warm = resolve_warm_start(train, 2)
    lanes = [plan_lane(s, None, "lognormal", seed, warm=warm if s == "agenticcache" else None)
             for s in ("agenticcache", "speculative") for seed in (0, 1)]

    def same(a, b) -> bool:
        return a.models == b.models and all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("s", "c", "ev", "pl"))

    alone = [replay_lanes(EpisodeData.from_episode(e), LaneSet(lanes)) for e in evals]
    datas = [EpisodeData.from_episode(e) for e in evals]
    hint = engine_run._initial_hint
    monkeypatch.setattr(engine_run, "_initial_hint", lambda d: np.maximum(hint(d) // 16, 1))
    for _ in range(2):
        together = replay_episodes(datas + datas[:1], LaneSet(lanes))
        for i, rs in enumerate(together):
            assert all(same(r, a) for r, a in zip(rs, alone[i % len(datas)], strict=True)), i
    assert all(c.gen > 0 for d in datas for p in d._views["plans"].values() for c in p.calls)


def test_speculative_adopts_a_verification_that_arrives_while_a_later_draft_is_awaited(tmp_path: Path) -> None:
    # one agent, every draft wrong: the verification of the first draft arrives while the agent
    # waits on its second draft for the same decision; the verified plan must then run
    plans = [("x", 2, {"held": 0}, 1, 22.0, 100, 10), ("y", 2, {"held": 0}, 1, 22.0, 100, 10)]
    ep = write_episode(tmp_path / "s.mcap", {"a": plans})
    r = replay(ep, strategy="speculative:draft_accuracy=0,depth=3", delay="recorded")
    t = r.totals
    assert t["success_rate"] == 1.0
    assert t["decisions"] < 20
    assert t["mismatches"] >= 1


def test_a_miss_waiting_on_the_background_query_applies_its_answer_once(tmp_path: Path) -> None:
    # a cold cache: the first background query is in flight when the agent misses on the same
    # decision and waits for it; its answer is that miss's answer, inserted once
    ep = write_episode(tmp_path / "m.mcap", {"a": cycle(2, lat=5.0, durs=(1, 1, 1))})
    r = replay(ep, strategy="agenticcache:query_period=1", policy="agenticcache:min_obs=1", delay="recorded")
    t = r.totals
    assert t["corrections"] == 0 and t["confirmations"] == 0
    assert t["misses"] == 2 and t["llm_calls"] == 2
    assert r.summary["cache_entries"].to_list() == [2]


def test_the_most_entries_is_never_below_the_final_count(corpus: tuple[list, list]) -> None:
    evals, train = corpus
    r = replay(evals, strategy="agenticcache", delay="lognormal", prefill=train)
    s = r.summary
    assert (s["cache_entries_max"] >= s["cache_entries"]).all()
    assert s["cache_entries_max"].mean() >= s["cache_entries"].mean()


def test_replayed_sync_equals_the_wall_clock_the_trace_records() -> None:
    for folder in sorted(p for p in TRACES.glob("*/*") if p.is_dir() and p.parent.name != "babyai"):
        eps = list(read_episodes(folder))
        r = replay(eps, strategy="sync", delay="recorded")
        for ep, lat in zip(eps, r.episodes["latency_s"].to_list(), strict=True):
            wall = ep.info.wall_clock_us
            assert wall is not None, ep.info.episode_id
            assert round(lat * 1_000_000) == wall, ep.info.episode_id


def test_only_modules_that_declare_it_compile_without_reference_counting() -> None:
    # the engine's and built-in plug-ins' functions that allocate keep reference counting, the
    # others go without (cachesim.engine.link.refcounted); a user's module without the
    # declaration keeps it everywhere (test_policies' user policy takes an array view)
    import test_policies

    from cachesim.engine import link, loop
    from cachesim.strategies import agenticcache, sync

    assert not link.refcounted(loop.decide) and not link.refcounted(loop.query)
    assert link.refcounted(loop.new_job) and link.refcounted(loop.run_lanes)
    assert link.refcounted(sync.alloc) and not link.refcounted(agenticcache.on_answer)
    assert link.refcounted(test_policies.size)


def test_repeated_replay_calls_resolve_their_lane_once(corpus: tuple[list, list]) -> None:
    """``replay()`` with the same spec strings, seed and training episodes plans the same Lane again,
    and the engine finds its LaneSet by identity; another seed, another warm start or a change to
    a plug-in registry plans a new one. The results stay those of a fresh call."""
    from cachesim.engine import LaneSet
    from cachesim.replay import _LANES
    from cachesim.strategies import STRATEGIES

    evals, train = corpus
    first = replay(evals, strategy="agenticcache", delay="lognormal", seed=3, prefill=train)
    n = len(_LANES)
    again = replay(evals, strategy="agenticcache", delay="lognormal", seed=3, prefill=train)
    assert len(_LANES) == n and again.totals == first.totals
    lane = next(v[1] for k, v in _LANES.items() if k[:4] == ("agenticcache", None, "lognormal", 3))
    assert LaneSet.of([lane]) is LaneSet.of([lane])
    replay(evals, strategy="agenticcache", delay="lognormal", seed=4, prefill=train)
    assert len(_LANES) == n + 1
    replay(evals, strategy="agenticcache", delay="lognormal", seed=3, prefill=train[:1])
    assert len(_LANES) == n + 2
    STRATEGIES.version += 1
    try:
        fresh = replay(evals, strategy="agenticcache", delay="lognormal", seed=3, prefill=train)
    finally:
        STRATEGIES.version -= 1
    assert len(_LANES) == n + 3 and fresh.totals == first.totals


_UNMUTED = """
import json, sys
from pathlib import Path
import cachesim.strategies.agenticcache as ac
ac.mute_ticks = lambda j, a, period: None
from cachesim.replay import replay
from cachesim.trace import read_episodes
traces, out, spec, delay = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3], sys.argv[4]
evals = []
for b in ("tdw-mat", "tdw-cook", "tdw-game", "behavior-1k"):
    evals.extend(list(read_episodes(traces / b / "gpt-5-mini"))[:2])
train = list(read_episodes(traces / "tdw-mat" / "gpt-5-mini" / "train"))
r = replay(evals, strategy=spec, delay=delay, seed=5, prefill=train, jit=False)
(out / "totals.json").write_text(json.dumps(r.totals, sort_keys=True, default=str))
r.events.write_parquet(out / "events.parquet")
r.plans.write_parquet(out / "plans.parquet")
"""


@pytest.mark.parametrize(("spec", "delay"), [
    ("agenticcache:loop=textbook", "lognormal"),
    ("agenticcache:loop=textbook,query_period=2", "recorded"),
    ("agenticcache:loop=textbook,confirm_suppression=false,correction_suppression=false,period_factor=0.3", "lognormal"),
    ("agenticcache:loop=combo,updater=periodic,period_factor=0.5", "queue:base=recorded,slots=1"),
    ("agenticcache:loop=coherent,updater=periodic,query_period=1", "lognormal"),
])
def test_muted_ticks_pass_as_if_each_had_come(corpus: tuple[list, list], tmp_path: Path, spec: str, delay: str) -> None:
    """The periodic updater mutes its ticks while they can do nothing, and the engine passes them
    without calling it, several at once: the results are exactly those of calling it at every
    tick (plain Python, ``mute_ticks`` disabled, in a fresh process)."""
    import json
    import subprocess
    import sys

    import polars as pl

    evals, train = corpus
    fast = replay(evals, strategy=spec, delay=delay, seed=5, prefill=train)
    subprocess.run([sys.executable, "-c", _UNMUTED, str(TRACES), str(tmp_path), spec, delay], check=True)
    assert json.dumps(fast.totals, sort_keys=True, default=str) == (tmp_path / "totals.json").read_text()
    assert fast.events.equals(pl.read_parquet(tmp_path / "events.parquet"))
    assert fast.plans.equals(pl.read_parquet(tmp_path / "plans.parquet"))


def test_agenticcache_prepare_reads_only_its_structural_knobs(corpus: tuple[list, list]) -> None:
    """Configurations equal in agenticcache's ``structural`` knobs prepare equal arrays on every
    episode, whatever their other knobs (which the engine then lets share one prepared value)."""
    import dataclasses

    from cachesim.engine.run import _content
    from cachesim.replay import episode_data
    from cachesim.strategies import agenticcache as ac

    evals, _ = corpus
    rng = np.random.default_rng(5)
    base = ac.AgenticCacheStrategyConfig()
    others = {"updates": (False, True), "replacement": (False, True), "period_factor": (0.5, 3.0),
              "query_period": (None, 7), "confirm_suppression": (False, True), "reuse_inflight": (False, True),
              "correction_suppression": (False, True),
              "context": ac.CONTEXTS, "retry_wrong": (False, True), "chain_max": (1, 5),
              **{k: ("loop", ac._CHOICES[i][0]) for i, k in enumerate(ac.LOOP_KNOBS)}}
    names = {f.name for f in dataclasses.fields(ac.AgenticCacheStrategyConfig)}
    assert set(others) == names - set(ac.AgenticCacheStrategyConfig.structural)
    for loop in ("trace", *ac.LOOP_DEFAULTS):
        cfg = dataclasses.replace(base, loop=loop)
        for data in map(episode_data, evals):
            want = _content(ac.prepare(data, cfg))
            for _ in range(3):
                knobs = {k: v[rng.integers(len(v))] for k, v in others.items()}
                assert _content(ac.prepare(data, dataclasses.replace(cfg, **knobs))) == want, (loop, knobs)


def _first_plus_rest(v: list[float]) -> float:
    """``v[0] + (v[1] + v[2] + ...)``, added one by one (``sum`` compensates on Python 3.12)."""
    if len(v) == 1:
        return v[0]
    rest = v[1]
    for x in v[2:]:
        rest += x
    return v[0] + rest


def test_an_episodes_float_sums_add_its_first_agent_to_the_others_in_order(tmp_path: Path) -> None:
    """An episode's cost and wait are its first agent's value plus the sum of the others' in
    agent order (docs/model.md), the order of ``np.add.reduceat`` that computed them before (a
    sum in plain agent order changed a sweep's rows in their last digits): for one lane and for
    many lanes replayed together."""
    from cachesim.engine import LaneSet, replay_results
    from cachesim.metrics import Metrics
    from cachesim.pricing import PriceTable
    from cachesim.replay import episode_data

    plans = {a: [("x", 3, {"held": 0}, 1, 1.7 + k, 113, 17), ("y", 2, {"held": 1}, 1, 2.9 + k, 131, 23)] * 3
             for k, a in enumerate("abcde")}
    data = episode_data(write_episode(tmp_path / "five.mcap", plans))
    lanes = [plan_lane("sync", None, f"lognormal:sigma={s}", seed) for s in (0.3, 0.9) for seed in (0, 1)]
    res = replay_results([data, data], LaneSet(lanes))
    m = Metrics(res, PriceTable.default())
    starts = np.arange(0, m.ep_of.size, data.n_agents)
    for col in ("wait_s", "cost_usd"):
        per_agent = m.agent[col].reshape(-1, data.n_agents).tolist()
        want = [_first_plus_rest(v) for v in per_agent]
        assert m.episode[col].tolist() == want
        assert np.array_equal(m.episode[col], np.add.reduceat(m.agent[col], starts))
    one = Metrics(res.lane(1), PriceTable.default())
    assert np.array_equal(one.episode["wait_s"], m.episode["wait_s"][2:4])


def test_replay_sums_compiled_is_its_plain_python_and_the_documented_rule() -> None:
    """The compiled sums of :mod:`cachesim.replay_sums` are bit for bit those of the same
    function run as plain Python (no fused multiply-add, no reordering) and those of the rules
    written out here: per agent ``(in x p_in + out x p_out) / 1e6`` for the target plus the same
    for the draft, wait / 1e6, and the wait per miss x misses; per replay the first agent plus the
    others in order, the wait per miss, wall-clock seconds and success by the episode's rule."""
    from cachesim import replay_sums as RS
    from cachesim.engine.layout import C, S

    rng = np.random.default_rng(7)
    n_agents = rng.integers(0, 11, size=40)
    starts = np.concatenate([[0], np.cumsum(n_agents)[:-1]])
    c = rng.integers(0, 10 ** rng.integers(1, 15), size=(int(n_agents.sum()), len(C)))
    c[rng.random(c.shape[0]) < 0.3, C.MISS] = 0
    c[:, C.SUBGOALS] = rng.integers(0, 3, size=c.shape[0])
    s = rng.integers(0, 10 ** 12, size=(40, len(S)))
    eb = rng.integers(4, 40, size=40)
    rates = rng.random((3, 4)) * 10
    rate_of = rng.integers(0, 3, size=c.shape[0])
    rule = np.stack([rng.integers(0, 2, 40), rng.integers(0, 4, 40), rng.integers(0, 3, 40),
                     rng.integers(0, 3, 40), rng.integers(0, 2, 40)], axis=1)
    args = (c, s, eb, starts, n_agents, rates, rate_of, rule)
    got = RS.replay_sums(*args)
    plain = RS.replay_sums.py_func(*args)
    for x, y in zip(got[:4], plain[:4], strict=True):
        assert np.array_equal(x, y)
    assert got[4] == plain[4] == -1
    f, sc, fs, tot, _ = got
    for k, row in enumerate(c.tolist()):
        p = rates[rate_of[k]].tolist()
        cost = (row[C.IN_TOK_TARGET] * p[0] + row[C.OUT_TOK_TARGET] * p[1]) / 1e6 \
            + (row[C.IN_TOK_DRAFT] * p[2] + row[C.OUT_TOK_DRAFT] * p[3]) / 1e6
        m = row[C.MISS]
        assert f[k].tolist() == [cost, row[C.WAIT_US] / 1e6, row[C.MISS_WAIT_US] / 1e6 / m * m if m else 0.0]
    for r, (first, n) in enumerate(zip(starts.tolist(), n_agents.tolist(), strict=True)):
        sums = [_first_plus_rest(v) if n else 0.0 for v in f[first:first + n].T.tolist()]
        assert fs[r, :3].tolist() == sums
        assert sc[r].tolist() == c[first:first + n].sum(axis=0).tolist()
        m = int(sc[r, C.MISS])
        per_miss = sums[2] / m if m else 0.0
        assert fs[r, RS.PER_MISS] == per_miss and fs[r, RS.FALLBACK_S] == per_miss * m
        assert fs[r, RS.LATENCY_S] == s[r, S.END_US] / 1e6
        fraction, total, ref, ref_rows, reaches = rule[r].tolist()
        done, rows_done = int(sc[r, C.SUBGOALS]), int(sc[r, C.ROWS_DONE])
        if fraction:
            assert fs[r, RS.SUCCESS] == (done / total if total else 0.0)
        else:
            assert fs[r, RS.SUCCESS] == float(bool(reaches) and done >= ref and (ref > 0 or rows_done == ref_rows))
    assert tot[:len(C)].tolist() == c.sum(axis=0).tolist()
    assert tot[RS.FOOTPRINT] == int((sc[:, C.ENTRIES] * eb).sum()) and tot[RS.STEPS] == int(s[:, S.END_STEP].sum())
    c[3, C.WAIT_US] = -1
    assert RS.replay_sums(*args)[4] == 3 * len(C) + int(C.WAIT_US)

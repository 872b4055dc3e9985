"""The fused loops of :mod:`cachesim.engine.fast` give the generic engine's results, bit for bit.

Every metric, the event log and the plan log are compared on the golden episodes (every delay
model, both blocking modes, undo steps, the strategy's and the policy's knobs) and on the
bundled traces of the four benchmarks.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from test_engine_golden import DELAYS, _episodes

from cachesim.engine import EngineConfig
from cachesim.policies import policy_config
from cachesim.replay import replay, resolve_warm_start
from cachesim.strategies import strategy_config
from cachesim.trace import read_episodes

REPO = Path(__file__).resolve().parent.parent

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
]


def _same(kw: dict) -> None:
    fast = replay(**kw)
    slow = replay(fast=False, **kw)
    assert fast.totals == slow.totals
    for name in ("summary", "episodes", "events", "plans"):
        assert getattr(fast, name).equals(getattr(slow, name)), name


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


@pytest.mark.parametrize("benchmark", ["tdw-mat", "tdw-cook", "tdw-game", "behavior-1k"])
def test_bundled_traces(benchmark: str) -> None:
    folder = REPO / "traces" / benchmark / "gpt-5"
    files = sorted(folder.glob("*.mcap"))
    if not files:
        pytest.fail(f"no bundled traces in {folder}; run `make traces`")
    evals = list(read_episodes(files))
    warm = resolve_warm_start(list(read_episodes(folder / "train")), 2)
    for spec, policy in VARIANTS[:4]:
        for engine in (EngineConfig(), EngineConfig(blocking="agent", undo_steps=3)):
            _same(dict(episodes=evals, strategy=spec, policy=policy, delay="lognormal", seed=5,
                       prefill=warm if spec.startswith("agenticcache") and policy != "oracle" else None,
                       engine=engine))

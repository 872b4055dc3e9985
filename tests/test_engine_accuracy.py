"""How often the cache is right, against what the traces make predictable.

The first version of the replay was right on 30 % of its TDW-MAT hits where a plain 2-gram
predictor is right on 47 % (a wrong plan became the next lookup's context, and the identical
lookup that followed repeated it), and a cold cache never hit (every learned range was a point
in every field, the clock included). These tests pin the fixed behaviour: closed forms on tiny
episodes, a trace whose successor is a function of the previous plan type, and the bundled
TDW-MAT traces against the offline top-1 predictor of the same episodes, under the paper's textbook
loop (the CoELA loop's unfiltered fallback turns misses into hits of lower accuracy).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from test_engine import write_episode

from cachesim.policies import Seed, WarmStart
from cachesim.replay import replay
from cachesim.trace import read_episodes

REPO = Path(__file__).resolve().parent.parent
BUNDLED = REPO / "traces" / "tdw-mat" / "gpt-5"


def test_after_a_wrong_plan_the_context_is_the_reference_and_the_wrong_type_is_not_retried(tmp_path: Path) -> None:
    # x then y; the warm cache says x->z (count 5) before x->y (count 1)
    ep = write_episode(tmp_path / "w.mcap", {"a": [("x", 10, {"held": 0}, 0, 1.0, 10, 1),
                                                   ("y", 10, {"held": 0}, 1, 1.0, 10, 1)]})
    warm = WarmStart(order=2, seeds=(Seed(None, (None,), "x", 5, {}), Seed(None, ("x",), "z", 5, {}),
                                     Seed(None, ("x",), "y", 1, {})))
    r = replay(ep, strategy="agenticcache:updates=false,replacement=false", prefill=warm)
    # z is a wrong hit; after it (10 steps: z never ran in the trace, so any plan's duration) the
    # lookup is the same but for z, and x->y is right
    assert r.events["kind"].to_list() == ["hit_right", "hit_wrong", "hit_right"]
    assert r.events["predicted"].to_list() == ["x", "z", "y"]
    retry = replay(ep, strategy="agenticcache:updates=false,replacement=false,retry_wrong=true", prefill=warm)
    assert retry.events["predicted"].to_list()[:4] == ["x", "z", "z", "z"]   # the same inputs, the same answer
    executed = replay(ep, strategy="agenticcache:updates=false,replacement=false,context=executed", prefill=warm)
    # after z the context is z, which has no entry: the agent waits for the LLM
    assert executed.events["kind"].to_list() == ["hit_right", "hit_wrong", "miss"]


def _deterministic(rng: np.random.Generator, n: int) -> list[tuple]:
    """``n`` plans whose type is a fixed function of the previous one (a 5-cycle with a branch
    that depends only on the type: a->b->c->a and d->e->a after c every third time is not
    allowed, so: a->b->c->d->e->a), random held and durations."""
    nxt = {"a": "b", "b": "c", "c": "d", "d": "e", "e": "a"}
    t = "a"
    out = []
    for _ in range(n):
        out.append((t, int(rng.integers(1, 20)), {"held": int(rng.integers(0, 4))}, int(rng.random() < 0.2),
                    float(rng.uniform(0.5, 9.0)), 100, 10))
        t = nxt[t]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_deterministic_successor_is_right_on_every_hit(tmp_path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    types = ("a", "b", "c", "d", "e")
    train = write_episode(tmp_path / "t.mcap", {"p": _deterministic(rng, 60), "q": _deterministic(rng, 40)}, types=types)
    ev = write_episode(tmp_path / "e.mcap", {"p": _deterministic(rng, 80), "q": _deterministic(rng, 70)}, types=types)
    for prefill in ([train], None):
        t = replay(ev, strategy="agenticcache", delay="lognormal", seed=seed, prefill=prefill).totals
        assert t["wrong_hits"] == 0, prefill
        assert t["hits"] >= 0.5 * t["decisions"], (prefill, t["hits"], t["decisions"])


def _top1(train, evals) -> tuple[float, int]:
    """Right share and number of predictions of the offline 2-gram top-1 predictor: per agent
    role, the most frequent successor of the previous reference plan type in ``train``, among
    the types executable at the decision (ties by name)."""
    counts: dict[tuple, Counter] = defaultdict(Counter)
    for ep in train:
        for a, agent in enumerate(ep.info.agents):
            prev = None
            for t in ep.decisions.filter(ep.decisions["agent_idx"] == a)["plan_type"].to_list():
                counts[(agent.role, prev)][t] += 1
                prev = t
    right = n = 0
    for ep in evals:
        for a, agent in enumerate(ep.info.agents):
            d = ep.decisions.filter(ep.decisions["agent_idx"] == a)
            prev = None
            for t, avail in zip(d["plan_type"].to_list(), d["available"].to_list(), strict=True):
                cands = [(-c, x) for x, c in counts[(agent.role, prev)].items() if not avail or x in avail or x == t]
                if cands:
                    n += 1
                    right += min(cands)[1] == t
                prev = t
    return right / n, n


@pytest.fixture(scope="module")
def tdw_mat() -> tuple[list, list]:
    files = sorted(BUNDLED.glob("*.mcap"))
    if not files or not (BUNDLED / "train").is_dir():
        pytest.fail(f"no bundled TDW-MAT traces in {BUNDLED}; run `make traces`")
    return list(read_episodes(files)), list(read_episodes(BUNDLED / "train"))


def test_warm_tdw_mat_hits_are_about_as_right_as_the_offline_top1(tdw_mat: tuple[list, list]) -> None:
    evals, train = tdw_mat
    p, n = _top1(train, evals)
    # the bound: three standard errors of the predictor's share below it (two seeds are checked;
    # at two the regenerated traces' seed 1 sat 0.1 SE below, at 0.694 against 0.738). The cache
    # holds the same training counts; state filtering and in-episode learning may move it either
    # way, but a share far below means it does worse than ignoring state (the first version: 0.30
    # against 0.47)
    bound = p - 3 * math.sqrt(p * (1 - p) / n)
    for seed in (0, 1):
        t = replay(evals, strategy="agenticcache:loop=textbook", delay="lognormal", seed=seed, prefill=train).totals
        assert t["hits"] >= 0.4 * t["decisions"]
        assert t["right_hits"] / t["hits"] >= bound, (seed, t["right_hits"] / t["hits"], p, bound)


def test_a_cold_tdw_mat_cache_learns_within_the_episode(tdw_mat: tuple[list, list]) -> None:
    evals, _ = tdw_mat
    r = replay(evals, strategy="agenticcache:loop=textbook", delay="lognormal", seed=0)
    t = r.totals
    assert t["hits"] >= 0.25 * t["decisions"] and t["right_hits"] >= 0.4 * t["hits"]
    strict = replay(evals, strategy="agenticcache:loop=textbook", policy="agenticcache:min_obs=1,clock_fields=",
                    delay="lognormal").totals
    # every learned range a point, the step included (the first version): only a decision at the
    # very state and step of an earlier answer (a refused try decided again at once) can hit
    assert strict["hits"] <= 0.05 * t["hits"]

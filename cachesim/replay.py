"""``cachesim.replay``: replay recorded episodes through a strategy, a policy and a delay model.

    result = cachesim.replay("traces/tdw-mat", strategy="agenticcache", delay="lognormal",
                             prefill="traces/tdw-mat-train", seed=0)
    result.totals["hit_rate"], result.summary, result.events

The result is a value: per-agent and per-episode metrics as polars frames, aggregates, the
per-decision event log and the plan log, and the resolved configuration that produced them.
Randomness: every episode gets its own generators, derived from ``seed`` and the episode's id
(so an episode replays the same whichever other episodes are replayed with it), one each for
delays, policy tie-breaks, wrong-plan durations and the strategy.
"""

from __future__ import annotations

import dataclasses
import os
import weakref
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from cachesim.argcheck import expect, expect_items
from cachesim.bounded import remember
from cachesim.delay import DELAYS, delay_config
from cachesim.engine import EngineConfig, JobResult, Lane, LaneResults, LaneSet, replay_results
from cachesim.episode_data import EpisodeData
from cachesim.errors import ConfigError
from cachesim.llm_models import MODELS
from cachesim.metrics import Metrics, accuracy_over_steps
from cachesim.policies import POLICIES, policy_config
from cachesim.pricing import PriceTable
from cachesim.seeds import check_seed
from cachesim.spec import config_json
from cachesim.strategies import STRATEGIES, strategy_config
from cachesim.trace import Episode, episodes_of, trace_paths, without_training
from cachesim.version import __version__
from cachesim.warmstart import PrefillLike, WarmStart, resolve_warm_start

EpisodesLike = Episode | str | os.PathLike[str] | Iterable[Episode | str | os.PathLike[str]]


Frame = pl.DataFrame | Callable[[], pl.DataFrame]


class Result:
    """What one strategy did on a set of episodes.

    ``summary``: one row per (episode, agent); ``episodes``: one row per episode; ``totals``:
    aggregates over episodes (:data:`cachesim.metrics.AGGREGATE_KEYS` first); ``events``: one
    row per decision (and per speculation wait); ``plans``: one row per executed plan;
    ``config``: the resolved configuration.

    The four frames may be given as zero-argument functions; each is then built the first time
    it is read (a sweep that only reads ``totals`` never pays for them).
    """

    __slots__ = ("strategy", "totals", "_config", "_frames")

    def __init__(self, strategy: str, summary: Frame, episodes: Frame, totals: dict[str, Any], events: Frame,
                 plans: Frame, config: dict[str, Any] | Callable[[], dict[str, Any]] | None = None) -> None:
        self.strategy = strategy
        self.totals = totals
        self._config = config if config is not None else {}
        self._frames: dict[str, Frame] = {"summary": summary, "episodes": episodes, "events": events, "plans": plans}

    @property
    def config(self) -> dict[str, Any]:
        """The resolved configuration that produced this result."""
        if callable(self._config):
            self._config = self._config()
        return self._config

    def _frame(self, name: str) -> pl.DataFrame:
        f = self._frames[name]
        if not isinstance(f, pl.DataFrame):
            f = self._frames[name] = f()
        return f

    @property
    def summary(self) -> pl.DataFrame:
        return self._frame("summary")

    @property
    def episodes(self) -> pl.DataFrame:
        return self._frame("episodes")

    @property
    def events(self) -> pl.DataFrame:
        return self._frame("events")

    @property
    def plans(self) -> pl.DataFrame:
        return self._frame("plans")

    def __repr__(self) -> str:
        return f"Result(strategy={self.strategy!r}, episodes={self.totals.get('episodes', 0)}, totals={self.totals!r})"

    def accuracy_over_steps(self, episode_id: str, agent: str) -> np.ndarray:
        """Plan execution accuracy of one agent at every step of one episode."""
        ep = self.episodes.filter(pl.col("episode_id") == episode_id)
        if ep.height == 0:
            raise ConfigError(f"no episode {episode_id!r} in this result")
        plans = self.plans.filter((pl.col("episode_id") == episode_id) & (pl.col("agent") == agent))
        return accuracy_over_steps(plans, int(ep["steps"][0]))

    def to_json(self) -> dict[str, Any]:
        """The aggregates and the resolved configuration (what ``cachesim replay --json``
        prints per strategy)."""
        return {**self.totals, "config": self.config}


def _trace_files(x: Any) -> list[Path] | None:
    """The trace files named by ``x`` (paths of files or directories), or None when ``x`` is
    not only paths of traces (Episode values, a prefill, JSON files)."""
    items = [x] if isinstance(x, str | os.PathLike) else list(x) if isinstance(x, list | tuple) else None
    if not items or not all(isinstance(i, str | os.PathLike) for i in items):
        return None
    if any(Path(i).suffix.lower() == ".json" for i in items):
        return None
    return [p.resolve() for p in trace_paths(items)]


def _without_training(episodes: EpisodesLike, prefill: PrefillLike) -> EpisodesLike:
    """``episodes`` without the training traces of ``prefill`` when both are trace paths (a
    directory of evaluation traces may hold its ``train/`` folder), as ``cachesim replay``
    does."""
    evals = _trace_files(episodes)
    train = _trace_files(prefill) if prefill is not None else None
    if not evals or not train:
        return episodes
    keep = without_training(evals, train)
    if len(keep) == len(evals):
        return episodes
    if not keep:
        raise ConfigError("every evaluation trace is also a training trace of the prefill")
    return keep


_DATA: dict[int, tuple[weakref.ref, EpisodeData]] = {}


def episode_data(ep: Episode) -> EpisodeData:
    """The integer view of an episode, built once per Episode value (episodes are immutable)."""
    hit = _DATA.get(id(ep))
    if hit is not None and hit[0]() is ep:
        return hit[1]
    data = EpisodeData.from_episode(ep)
    key = id(ep)
    _DATA[key] = (weakref.ref(ep, lambda _r, k=key: _DATA.pop(k, None)), data)
    return data


_DEFAULT_ENGINE = {True: EngineConfig(), False: EngineConfig(record_events=False)}


def plan_lane(strategy: Any = "agenticcache", policy: Any = None, delay: Any = "recorded", seed: int = 0, *,
              warm: WarmStart | None = None, engine: EngineConfig | None = None, target_model: str | None = None,
              record_events: bool = True) -> Lane:
    """One configuration, resolved: configs from spec strings, the strategy's default policy."""
    expect("warm", warm, (WarmStart, type(None)), "a WarmStart or None")
    expect("engine", engine, (EngineConfig, type(None)), "an EngineConfig or None")
    expect("target_model", target_model, (str, type(None)), "a model name (str) or None")
    expect("record_events", record_events, bool, "True or False")
    s_cfg = strategy_config(strategy)
    d_cfg = delay_config(delay)
    e_cfg = engine or _DEFAULT_ENGINE[record_events]
    if not record_events and e_cfg.record_events:
        e_cfg = dataclasses.replace(e_cfg, record_events=False)
    p_cfg = None
    if getattr(s_cfg, "uses_policy", False):
        p_cfg = policy_config(policy if policy is not None else s_cfg.default_policy)
    elif policy is not None:
        raise ConfigError(f"strategy {s_cfg.name!r} takes no policy; got policy={policy!r}")
    return Lane(s_cfg, p_cfg, warm if p_cfg is not None else None, d_cfg, e_cfg, check_seed(seed), target_model)


def lane_config(lane: Lane, prices: PriceTable, episodes: list[str]) -> dict[str, Any]:
    """The resolved configuration of a lane, as saved with its result."""
    return {
        "cachesim_version": __version__,
        "strategy": {"name": lane.strategy.name, "options": config_json(lane.strategy)},
        "policy": {"name": lane.policy.name, "options": config_json(lane.policy)} if lane.policy is not None else None,
        "prefill": lane.warm.source if lane.warm is not None else ("cold start" if lane.policy is not None else None),
        "delay": {"name": lane.delay.name, "options": config_json(lane.delay)},
        "engine": config_json(lane.engine),
        "seed": lane.seed,
        "target_model": lane.target_model,
        "prices": prices.to_json(),
        "episodes": episodes,
    }


def result_of(lane: Lane, results: LaneResults | list[JobResult], prices: PriceTable) -> Result:
    """The :class:`Result` of one lane from its engine results (one lane's, or one per episode)."""
    m = Metrics(results, prices)
    record = lane.engine.record_events
    return Result(
        strategy=lane.strategy.name,
        summary=m.agent_frame,
        episodes=m.episode_frame,
        totals=m.totals,
        events=m.events_frame if record else pl.DataFrame,
        plans=m.plans_frame if record else pl.DataFrame,
        config=lambda: lane_config(lane, prices, [d.info.episode_id for d in m.res.datas]),
    )


def replay_many(episodes: EpisodesLike, lanes: list[Lane], *, prices: PriceTable | None = None,
                jit: bool | None = None) -> list[Result]:
    """Replay ``episodes`` once per lane (:func:`plan_lane`); each episode goes through the
    kernel once for all lanes, and each lane's result is the one :func:`replay` gives alone."""
    lanes = expect_items("lanes", lanes, Lane, "Lane values (plan_lane)")
    expect("prices", prices, (PriceTable, type(None)), "a PriceTable or None")
    expect("jit", jit, (bool, type(None)), "True, False or None")
    return _replay_many(episodes_of(episodes), lanes, prices or PriceTable.default(), jit)


def _replay_many(eps: list[Episode], lanes: list[Lane], table: PriceTable, jit: bool | None) -> list[Result]:
    """:func:`replay_many` of episodes and lanes already checked."""
    ls = LaneSet.of(lanes, jit=jit)
    res = replay_results([episode_data(ep) for ep in eps], ls)
    return [result_of(lane, res.lane(k), table) for k, lane in enumerate(lanes)]


_LANES: dict[tuple, tuple[Any, Lane]] = {}
_LANES_MAX = 256


def _lane_of(strategy: Any, s_cfg: Any, policy: Any, delay: Any, seed: Any, warm: WarmStart | None,
             engine: EngineConfig | None, target_model: Any, record_events: Any) -> Lane:
    """:func:`plan_lane` of ``replay()``'s arguments, the same Lane again for the same spec strings,
    seed and warm start (while no plug-in registry changed): a user's repeated calls then resolve
    their configuration, and the engine its lanes, once."""
    simple = engine is None and all(x is None or type(x) in (str, int, bool)
                                    for x in (strategy, policy, delay, seed, target_model, record_events))
    key = None
    if simple:
        key = (strategy, policy, delay, seed, id(warm), target_model, record_events, STRATEGIES.version,
               POLICIES.version, DELAYS.version)
        hit = _LANES.get(key)
        if hit is not None and hit[0] is warm:
            return hit[1]
    lane = plan_lane(s_cfg, policy, delay, seed, warm=warm, engine=engine, target_model=target_model,
                     record_events=record_events)
    if key is not None:
        remember(_LANES, key, (warm, lane), _LANES_MAX)
    return lane


def replay(
    episodes: EpisodesLike,
    strategy: Any = "agenticcache",
    policy: Any = None,
    delay: Any = "recorded",
    seed: int = 0,
    *,
    prefill: PrefillLike = None,
    engine: EngineConfig | None = None,
    prices: PriceTable | None = None,
    target_model: str | None = None,
    record_events: bool = True,
    jit: bool | None = None,
) -> Result:
    """Replay ``episodes`` (Episode values, trace files or directories).

    ``strategy``, ``policy`` and ``delay`` are spec strings (``"agenticcache:updates=false"``,
    ``"agenticcache:order=3,capacity=20"``, ``"queue:base=lognormal,slots=2"``) or config
    dataclasses. ``policy`` is used by strategies that take one (default: the strategy's
    ``default_policy``). ``prefill`` warm-starts the policy (training episodes or trace paths,
    a :class:`~cachesim.prefill.Prefill` or its JSON file, a :class:`WarmStart`); None is a cold
    start. When both ``episodes`` and ``prefill`` are trace paths, training traces found among
    the evaluation traces are not replayed (as with ``cachesim replay``).
    ``target_model`` is the planner model queried (default: each episode's recorded planner).
    ``jit=False`` runs the same kernel as plain Python (slower; for debugging).
    """
    eps = episodes_of(_without_training(episodes, prefill))
    s_cfg = strategy_config(strategy)
    warm = None
    if getattr(s_cfg, "uses_policy", False):
        p_cfg = policy_config(policy if policy is not None else s_cfg.default_policy)
        warm = resolve_warm_start(prefill, getattr(p_cfg, "order", 2))
    lane = _lane_of(strategy, s_cfg, policy, delay, seed, warm, engine, target_model, record_events)
    expect("prices", prices, (PriceTable, type(None)), "a PriceTable or None")
    expect("jit", jit, (bool, type(None)), "True, False or None")
    return _replay_many(eps, [lane], prices or _default_prices(), jit)[0]


_PRICES: list[Any] = [None, None]


def _default_prices() -> PriceTable:
    """:meth:`PriceTable.default`, built again only when the model presets changed (the table
    is only read: the result's configuration holds its JSON)."""
    presets = tuple(MODELS.items())
    if _PRICES[0] != presets:
        _PRICES[:] = [presets, PriceTable.default()]
    return _PRICES[1]

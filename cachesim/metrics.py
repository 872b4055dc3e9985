"""Metrics of replays, computed from the engine's result arrays (:class:`cachesim.engine.LaneResults`).

Definitions (``docs/model.md`` states them in prose):

* ``decisions``: times an agent chose a plan (a wrong plan's end is a new decision for the same
  reference decision); ``hits`` = ``right_hits`` + ``wrong_hits`` (the cache returned a plan),
  ``misses`` (the agent waited on the planner model to decide), ``hit_rate`` = hits/decisions.
* ``wait_s``: wall-clock seconds an agent was blocked on an LLM; ``fallback_latency_s``: mean
  wait per miss.
* ``llm_calls``, ``input_tokens``, ``output_tokens``: over every model the strategy called;
  ``cost_usd`` from the price table.
* ``steps``: environment steps of the episode; ``latency_s``: its wall-clock time (steps x
  seconds per step plus the time the environment was paused).
* ``right_steps`` / ``wasted_steps``: steps spent on reference plans / on wrong plans, replaced
  or rolled-back plans and undoing; ``accuracy`` = (right - wasted) / steps, the last value of
  the plan execution accuracy over steps (:func:`accuracy_over_steps`).
* ``success``: the reference sub-goals completed within the step budget, under the episode's
  ``success_rule``: ``fraction`` (TDW-MAT) the finished fraction of its sub-goals, ``all``
  1.0 when every reference decision was served and they finish the task (the recorded run
  succeeded, or its continuation past the budget did, format 1.3), else 0.0;
  ``reference_success`` is the trace's own score under the same rule.
* ``cache_entries`` (at the end) and ``cache_entries_max`` (the most it held at any decision
  or at the end); ``footprint_bytes`` = entries x (4 + sum of the filter fields' ``size_bytes``).

Every column is computed for all agents and episodes at once from the stacked counters; the
polars frames are built only when read.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np
import polars as pl

import cachesim.replay_sums as RS
from cachesim.bounded import remember
from cachesim.engine.layout import END_NAMES, EXTRA_COUNTERS, K_WAIT, KIND_NAMES, C, S
from cachesim.engine.run import JobResult, LaneResults
from cachesim.episode_data import US
from cachesim.errors import ConfigError
from cachesim.pricing import PriceTable

UNDO = "(undo)"
"""The plan type of the steps an agent spends undoing a wrong plan, in the plan log."""

AGGREGATE_KEYS: tuple[str, ...] = (
    "success_rate", "latency_s", "input_tokens", "output_tokens", "cost_usd", "llm_calls", "decisions", "hits",
    "hit_rate", "wrong_hits", "misses",
)
"""The keys of a strategy's aggregate (the CLI's ``--json``); more follow them."""

_EXTRA = [C[k.upper()] for k in EXTRA_COUNTERS]


def _div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(a.shape, dtype=np.float64)
    np.divide(a, b, out=out, where=b != 0)
    return out


def _check_counters(c: np.ndarray, negative: int, ep_of: np.ndarray, episode_of: Callable[[int], str]) -> None:
    """Every counter is a count, a number of tokens or of microseconds, so a negative one means
    64-bit arithmetic wrapped (inputs beyond the format's bounds or a delay model's): refuse it
    rather than report a wrong number (``negative``: the first negative counter, as
    :func:`~cachesim.replay_sums.replay_sums` finds it, -1: none; ``ep_of``: each counter row's
    replay, ``episode_of``: a replay's episode id)."""
    if negative >= 0:
        row, col = divmod(negative, c.shape[1])
        raise ConfigError(f"episode {episode_of(int(ep_of[row]))!r}: the replay's {C(col).name.lower()} counter "
                          f"overflowed ({int(c[row, col])}); the trace or the delay model's parameters are out of range")


class _lazy:
    """``functools.cached_property`` without its lock: Python 3.11 takes an RLock at every first
    read (1.3 us against 0.6 us for a first read here; a ``replay()`` call's totals make four)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn, self.name, self.__doc__ = fn, fn.__name__, fn.__doc__

    def __get__(self, obj: Any, cls: type | None = None) -> Any:
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


_END_US, _END_STEP = int(S.END_US), int(S.END_STEP)
_K = SimpleNamespace(**{m.name: int(m) for m in C})
"""The counters' columns as plain ints (indexing with them is cheaper than with the enum)."""


def _static(data: Any) -> tuple:
    """What the metrics read of an episode, whatever was replayed: agents, reference decisions
    per agent, the success rule's inputs, the trace's own score, the reference decisions of
    the episode, seconds per step, id and benchmark (kept with the episode)."""
    hit = data._views.get("metrics")
    if hit is None:
        info = data.info
        ref_dec = np.asarray(data.agent_hi, dtype=np.int64) - np.asarray(data.agent_lo, dtype=np.int64)
        hit = data._views["metrics"] = (
            data.n_agents, ref_dec, bool(data.fraction_success), info.subgoals_total, data.subgoals_ref,
            bool(data.reaches_goal), float(info.score), int(ref_dec.sum()), data.sps_us, info.episode_id,
            info.benchmark)
    return hit


class _Episodes(NamedTuple):
    """:func:`_static` of a list of episodes, as arrays (``ref_dec``: over their agents)."""

    n_agents: np.ndarray
    ref_dec: np.ndarray
    fraction: np.ndarray
    total: np.ndarray
    ref: np.ndarray
    reaches: np.ndarray
    score: np.ndarray
    rows: np.ndarray
    sps: np.ndarray
    ids: list[str]
    benchmarks: list[str]

    @classmethod
    def of(cls, datas: Sequence[Any]) -> _Episodes:
        st = [_static(d) for d in datas]
        col = list(zip(*st, strict=True)) if st else [()] * 11
        i64 = np.int64
        return cls(np.array(col[0], dtype=i64),
                   np.concatenate(col[1]) if st else np.zeros(0, dtype=i64),
                   np.array(col[2], dtype=bool), np.array(col[3], dtype=i64), np.array(col[4], dtype=i64),
                   np.array(col[5], dtype=bool), np.array(col[6], dtype=np.float64), np.array(col[7], dtype=i64),
                   np.array(col[8], dtype=i64), list(col[9]), list(col[10]))


class _Layout(NamedTuple):
    """Where each replay's rows are, for ``n_lanes`` lanes over a list of episodes: the episodes'
    statics, each replay's episode and agents, each agent row's replay and where each replay's
    agent rows start."""

    eps: _Episodes
    rows: _Episodes
    """:attr:`eps` for each replay (its ``ref_dec`` over every agent row)."""
    ep_row: np.ndarray
    n_ag: np.ndarray
    ep_of: np.ndarray
    starts: np.ndarray
    rule: np.ndarray
    """Each replay's success rule inputs (:data:`cachesim.replay_sums.FRACTION`...)."""
    one_rate: np.ndarray
    """Each agent row's price row when all of them have the same models (zeros)."""
    ref_success: list[float]
    """Each replay's trace score, as a list (what the totals sum)."""
    datas: tuple[Any, ...]
    """The episodes (held, so that no other object takes the id of one while this is kept)."""


_LAYOUTS_KEPT = 8


def _layout(datas: Sequence[Any], n_lanes: int) -> _Layout:
    """The :class:`_Layout` of ``n_lanes`` lanes over ``datas``, kept with the first episode (a
    user's repeated replays of a folder compute it once)."""
    key = (n_lanes, tuple(map(id, datas)))
    kept = datas[0]._views.setdefault("metrics-layout", {}) if datas else {}
    hit = kept.get(key)
    if hit is None:
        eps = _Episodes.of(datas)
        ep_row = np.tile(np.arange(len(datas), dtype=np.int64), n_lanes)
        n_ag = eps.n_agents[ep_row]
        starts = np.zeros(ep_row.size, dtype=np.int64)
        np.cumsum(n_ag[:-1], out=starts[1:])
        rows = _Episodes(n_ag, np.tile(eps.ref_dec, n_lanes), *(x[ep_row] for x in eps[2:9]), eps.ids, eps.benchmarks)
        rule = np.zeros((ep_row.size, 5), dtype=np.int64)
        for col, x in ((RS.FRACTION, rows.fraction), (RS.TOTAL, rows.total), (RS.REF, rows.ref), (RS.ROWS, rows.rows),
                       (RS.REACHES, rows.reaches)):
            rule[:, col] = x
        ep_of = np.repeat(np.arange(ep_row.size, dtype=np.int64), n_ag)
        hit = remember(kept, key, _Layout(eps, rows, ep_row, n_ag, ep_of, starts, rule, np.zeros(ep_of.size, dtype=np.int64),
                                          rows.score.tolist(), tuple(datas)), _LAYOUTS_KEPT)
    return hit


class Metrics:
    """The metrics of replays (:class:`~cachesim.engine.LaneResults`, or one configuration's
    :class:`JobResult` per episode, in episode order): ``agent`` columns (one row per replay and
    agent), ``episode`` columns (one row per replay: lane by lane, each lane's episodes in
    order), and ``totals`` over every replay."""

    def __init__(self, results: LaneResults | Sequence[JobResult], prices: PriceTable) -> None:
        res = results if isinstance(results, LaneResults) else LaneResults.of_jobs(results)
        self.res = res
        lay = _layout(res.datas, res.n_lanes)
        self.eps = lay.eps
        self._rows = lay.rows
        self.n = lay.ep_row.size
        self.ep_row = ep_row = lay.ep_row
        """Each replay's episode (its index in ``res.datas``)."""
        self._n_ag = lay.n_ag
        self._ref_success = lay.ref_success
        self.ep_of = ep_of = lay.ep_of
        """Each agent row's replay."""
        c = res.c
        rate: dict[str, tuple[float, float]] = {}
        per_model = []
        for models in res.models:
            for name in models:
                if name not in rate:
                    rate[name] = (prices.cost_usd(name, 1_000_000, 0), prices.cost_usd(name, 0, 1_000_000))
            per_model.append((*rate[models[0]], *rate[models[1]]))
        rates = np.array(per_model or [(0.0,) * 4], dtype=np.float64)
        rate_of = res.model[ep_of] if len(set(per_model)) > 1 else lay.one_rate
        self._f, self._sc, self._fs, self._tot, neg = RS.replay_sums(c, res.s, res.entry_bytes, lay.starts, lay.n_ag,
                                                                  rates, rate_of, lay.rule)
        _check_counters(c, neg, ep_of, lambda row: res.datas[int(ep_row[row])].info.episode_id)
        self._cost = self._f[:, RS.COST]
        """Each agent row's cost: (target tokens x rates) / 1e6 + (draft tokens x rates) / 1e6."""
        self._c = c
        self._s = res.s
        self._eb = res.entry_bytes

    @_lazy
    def _steps_ep(self) -> np.ndarray:
        return np.maximum(self._s[:, _END_STEP], 0)

    @_lazy
    def totals(self) -> dict[str, Any]:
        """Totals over every replay (:func:`aggregate`), from the columns of the episodes as
        lists (one conversion, not one per column)."""
        cols = self._fs.T.tolist()
        e = {"success": cols[RS.SUCCESS], "latency_s": cols[RS.LATENCY_S], "cost_usd": cols[RS.COST],
             "wait_s": cols[RS.WAIT_S], "fallback_wait_s": cols[RS.FALLBACK_S], "reference_success": self._ref_success}
        return _aggregate(e, self.n, self._sums)

    @_lazy
    def _sums(self) -> dict[str, int]:
        tot = self._tot.tolist()
        sums = {"decisions": tot[_K.DECISIONS], "hits": tot[_K.RIGHT] + tot[_K.WRONG], "right_hits": tot[_K.RIGHT],
                "wrong_hits": tot[_K.WRONG], "misses": tot[_K.MISS], "llm_calls": tot[_K.CALLS],
                "input_tokens": tot[_K.IN_TOK_TARGET] + tot[_K.IN_TOK_DRAFT],
                "output_tokens": tot[_K.OUT_TOK_TARGET] + tot[_K.OUT_TOK_DRAFT], "right_steps": tot[_K.RIGHT_STEPS],
                "wasted_steps": tot[_K.WRONG_STEPS], "subgoals": tot[_K.SUBGOALS], "cache_entries": tot[_K.ENTRIES],
                "footprint_bytes": tot[RS.FOOTPRINT], "steps": tot[RS.STEPS]}
        for k, ci in zip(EXTRA_COUNTERS, _EXTRA, strict=True):
            sums[k] = tot[ci]
        return sums

    @_lazy
    def _core(self) -> dict[str, Any]:
        """The episode columns computed by :mod:`cachesim.replay_sums` (the frames read them)."""
        fs = self._fs
        return {
            "success": fs[:, RS.SUCCESS],
            "latency_s": fs[:, RS.LATENCY_S],
            "reference_success": self._rows.score,
            "cost_usd": fs[:, RS.COST],
            "wait_s": fs[:, RS.WAIT_S],
            "misses": self._sc[:, _K.MISS],
            "fallback_wait_s": fs[:, RS.FALLBACK_S],
            "fallback_latency_s": fs[:, RS.PER_MISS],
        }

    @_lazy
    def agent(self) -> dict[str, Any]:
        """One row per replay and agent (built when first read: totals and episode columns
        come from the counters directly)."""
        c, ep_of, eb = self._c, self.ep_of, self._eb
        hits = c[:, C.RIGHT] + c[:, C.WRONG]
        a: dict[str, Any] = {
            "episode": ep_of.astype(np.int64),
            "decisions": c[:, C.DECISIONS],
            "hits": hits,
            "right_hits": c[:, C.RIGHT],
            "wrong_hits": c[:, C.WRONG],
            "misses": c[:, C.MISS],
            "hit_rate": _div(hits, c[:, C.DECISIONS]),
            "wait_s": c[:, C.WAIT_US] / US,
            "fallback_latency_s": _div(c[:, C.MISS_WAIT_US] / US, c[:, C.MISS]),
            "llm_calls": c[:, C.CALLS],
            "input_tokens": c[:, _K.IN_TOK_TARGET] + c[:, _K.IN_TOK_DRAFT],
            "output_tokens": c[:, _K.OUT_TOK_TARGET] + c[:, _K.OUT_TOK_DRAFT],
            "cost_usd": self._cost,
            "right_steps": c[:, C.RIGHT_STEPS],
            "wasted_steps": c[:, C.WRONG_STEPS],
            "undo_steps": c[:, C.UNDO_STEPS],
            "accuracy": _div((c[:, C.RIGHT_STEPS] - c[:, C.WRONG_STEPS]).astype(np.float64), self._steps_ep[ep_of]),
            "subgoals": c[:, C.SUBGOALS],
            "reference_decisions": self._rows.ref_dec,
            "reference_done": c[:, C.ROWS_DONE],
            "cache_entries": c[:, C.ENTRIES],
            "cache_entries_max": c[:, C.ENTRIES_MAX],
            "footprint_bytes": c[:, C.ENTRIES] * eb[ep_of],
            "footprint_max_bytes": c[:, C.ENTRIES_MAX] * eb[ep_of],
        }
        for k, col in zip(EXTRA_COUNTERS, _EXTRA, strict=True):
            a[k] = c[:, col]
        return a

    @_lazy
    def episode(self) -> dict[str, Any]:
        """One row per replay: the sums of the agent columns and the episode's own."""
        n = self.n
        sc = self._sc
        end_us, end_step = self._s[:, _END_US], self._s[:, _END_STEP]
        core = self._core
        row = self.ep_row
        col = {
            "decisions": sc[:, C.DECISIONS],
            "hits": sc[:, C.RIGHT] + sc[:, C.WRONG],
            "right_hits": sc[:, C.RIGHT],
            "wrong_hits": sc[:, C.WRONG],
            "misses": core["misses"],
            "llm_calls": sc[:, C.CALLS],
            "input_tokens": sc[:, C.IN_TOK_TARGET] + sc[:, C.IN_TOK_DRAFT],
            "output_tokens": sc[:, C.OUT_TOK_TARGET] + sc[:, C.OUT_TOK_DRAFT],
            "right_steps": sc[:, C.RIGHT_STEPS],
            "wasted_steps": sc[:, C.WRONG_STEPS],
            "subgoals": sc[:, C.SUBGOALS],
            "cache_entries": sc[:, C.ENTRIES],
            "footprint_bytes": sc[:, C.ENTRIES] * self._eb,
        }
        for k, ci in zip(EXTRA_COUNTERS, _EXTRA, strict=True):
            col[k] = sc[:, ci]
        e: dict[str, Any] = {
            "episode": np.arange(n, dtype=np.int64),
            "episode_id": pl.Series("episode_id", self.eps.ids, dtype=pl.String).gather(row),
            "benchmark": pl.Series("benchmark", self.eps.benchmarks, dtype=pl.String).gather(row),
            "agents": self._n_ag,
            "steps": end_step.astype(np.int64),
            "latency_s": core["latency_s"],
            "paused_s": np.maximum(0.0, (end_us - self._steps_ep * self._rows.sps) / US),
            "budget_exhausted": self._s[:, S.BY_BUDGET] != 0,
            "success": core["success"],
            "reference_success": core["reference_success"],
        }
        e.update(col)
        e["cost_usd"] = core["cost_usd"]
        e["wait_s"] = core["wait_s"]
        e["hit_rate"] = _div(e["hits"], e["decisions"])
        e["fallback_latency_s"] = core["fallback_latency_s"]
        e["accuracy"] = _div((e["right_steps"] - e["wasted_steps"]).astype(np.float64), e["steps"] * e["agents"])
        return e

    def agent_frame(self) -> pl.DataFrame:
        if not self.n:
            return pl.DataFrame()
        datas = [self.res.datas[e] for e in self.ep_row.tolist()]
        ids = [ag.id for d in datas for ag in d.info.agents]
        roles = [ag.role for d in datas for ag in d.info.agents]
        eid = self.episode["episode_id"]
        cols = {"episode": self.agent["episode"], "episode_id": eid.gather(self.ep_of), "agent": ids, "role": roles}
        cols.update({k: v for k, v in self.agent.items() if k != "episode"})
        return pl.DataFrame(cols)

    def episode_frame(self) -> pl.DataFrame:
        return pl.DataFrame(self.episode) if self.n else pl.DataFrame()

    def events_frame(self) -> pl.DataFrame:
        """One row per decision (and per speculation wait)."""
        if self.res.ev is None:
            return _empty_events()
        parts = []
        for i, e in enumerate(self.ep_row.tolist()):
            ev = self.res.ev[i]
            data = self.res.datas[e]
            info = data.info
            types = np.array([*info.plan_types, None], dtype=object)
            agents = np.array(info.agent_ids, dtype=object)
            ptype = np.asarray(data.ptype, dtype=np.int64)
            a = ev[:, 0]
            kind = ev[:, 2]
            seq = np.zeros(ev.shape[0], dtype=np.int64)
            for k in range(data.n_agents):
                m = a == k
                dec = (kind[m] != K_WAIT).astype(np.int64)
                seq[m] = np.cumsum(dec) - dec
            parts.append(pl.DataFrame({
                "episode": pl.Series(np.full(ev.shape[0], i), dtype=pl.Int32),
                "episode_id": pl.Series([info.episode_id] * ev.shape[0], dtype=pl.String),
                "agent": pl.Series(agents[a].tolist(), dtype=pl.String),
                "seq": pl.Series(seq, dtype=pl.Int32),
                "row": pl.Series(ev[:, 1], dtype=pl.Int32),
                "reference": pl.Series(types[ptype[ev[:, 1]]].tolist(), dtype=pl.String),
                "kind": pl.Series(np.array(KIND_NAMES, dtype=object)[kind].tolist(), dtype=pl.String),
                "predicted": pl.Series(types[ev[:, 3]].tolist(), dtype=pl.String),
                "step": pl.Series(ev[:, 4], dtype=pl.Int64),
                "wall_s": pl.Series(ev[:, 5], dtype=pl.Int64) / US,
                "wait_s": pl.Series(ev[:, 7], dtype=pl.Int64) / US,
                "cache_entries": pl.Series(ev[:, 6], dtype=pl.Int32),
            }))
        return pl.concat(parts) if parts else _empty_events()

    def plans_frame(self) -> pl.DataFrame:
        """One row per executed plan (undo periods as ``(undo)``); ``row``: the reference decision
        a right plan served (the pending one, unless it served a later one out of order), else the
        decision pending while it ran."""
        if self.res.pl is None:
            return _empty_plans()
        parts = []
        for i, e in enumerate(self.ep_row.tolist()):
            p = self.res.pl[i]
            info = self.res.datas[e].info
            types = np.array([*info.plan_types, UNDO], dtype=object)
            agents = np.array(info.agent_ids, dtype=object)
            parts.append(pl.DataFrame({
                "episode": pl.Series(np.full(p.shape[0], i), dtype=pl.Int32),
                "episode_id": pl.Series([info.episode_id] * p.shape[0], dtype=pl.String),
                "agent": pl.Series(agents[p[:, 0]].tolist(), dtype=pl.String),
                "row": pl.Series(p[:, 1], dtype=pl.Int32),
                "plan_type": pl.Series(types[p[:, 2]].tolist(), dtype=pl.String),
                "right": pl.Series(p[:, 3].astype(bool), dtype=pl.Boolean),
                "start": pl.Series(p[:, 4], dtype=pl.Int64),
                "end": pl.Series(p[:, 5], dtype=pl.Int64),
                "ended": pl.Series(np.array(END_NAMES, dtype=object)[p[:, 6]].tolist(), dtype=pl.String),
            }))
        return pl.concat(parts) if parts else _empty_plans()


def _empty_events() -> pl.DataFrame:
    return pl.DataFrame(schema={"episode": pl.Int32, "episode_id": pl.String, "agent": pl.String, "seq": pl.Int32,
                                "row": pl.Int32, "reference": pl.String, "kind": pl.String, "predicted": pl.String,
                                "step": pl.Int64, "wall_s": pl.Float64, "wait_s": pl.Float64,
                                "cache_entries": pl.Int32})


def _empty_plans() -> pl.DataFrame:
    return pl.DataFrame(schema={"episode": pl.Int32, "episode_id": pl.String, "agent": pl.String, "row": pl.Int32,
                                "plan_type": pl.String, "right": pl.Boolean, "start": pl.Int64, "end": pl.Int64,
                                "ended": pl.String})


def aggregate(episodes: pl.DataFrame) -> dict[str, Any]:
    """Totals over the rows of an ``episodes`` frame (see :class:`Metrics`)."""
    e = {k: episodes[k].to_numpy() for k in episodes.columns}
    return _aggregate(e, episodes.height, {k: int(np.sum(e[k])) for k in _SUMMED if k in e})


_SUMMED = ("input_tokens", "output_tokens", "llm_calls", "decisions", "hits", "wrong_hits", "misses", "right_hits",
           "steps", "wasted_steps", "cache_entries", "footprint_bytes", *EXTRA_COUNTERS)
"""The integer columns whose totals are their sums."""


def _fsum(v: Any) -> float:
    return math.fsum(v if isinstance(v, list) else np.asarray(v, dtype=np.float64).tolist())


def _aggregate(e: dict[str, Any], n: int, sums: dict[str, int]) -> dict[str, Any]:
    """Totals over episodes (``e``: their columns; ``sums``: the totals of :data:`_SUMMED`):
    counts, tokens, cost, wall-clock seconds as if run back to back, and means (success rate,
    latency per episode). Floats are summed with :func:`math.fsum`, so the totals do not depend
    on the summation order."""
    if n == 0:
        return {k: 0 for k in AGGREGATE_KEYS} | {"episodes": 0}
    dec, hits, misses = sums["decisions"], sums["hits"], sums["misses"]
    latency = _fsum(e["latency_s"])
    fallback = _fsum(e["fallback_wait_s"]) if "fallback_wait_s" in e else math.fsum(
        (np.asarray(e["fallback_latency_s"]) * np.asarray(e["misses"])).tolist())
    out: dict[str, Any] = {
        "success_rate": _fsum(e["success"]) / n,
        "latency_s": latency,
        "input_tokens": sums["input_tokens"],
        "output_tokens": sums["output_tokens"],
        "cost_usd": _fsum(e["cost_usd"]),
        "llm_calls": sums["llm_calls"],
        "decisions": dec,
        "hits": hits,
        "hit_rate": hits / dec if dec else 0.0,
        "wrong_hits": sums["wrong_hits"],
        "misses": misses,
        "right_hits": sums["right_hits"],
        "episodes": n,
        "latency_s_per_episode": latency / n,
        "steps": sums["steps"],
        "wasted_steps": sums["wasted_steps"],
        "fallback_latency_s": fallback / misses if misses else 0.0,
        "wait_s": _fsum(e["wait_s"]),
        "reference_success_rate": _fsum(e["reference_success"]) / n,
        "cache_entries_per_episode": sums["cache_entries"] / n,
        "footprint_bytes_per_episode": sums["footprint_bytes"] / n,
    }
    for k in EXTRA_COUNTERS:
        out[k] = sums[k]
    return out


def accuracy_over_steps(plans: pl.DataFrame, steps: int) -> np.ndarray:
    """Plan execution accuracy at every step ``t = 1..steps`` of one agent's plans:
    (steps of reference plans - steps of wrong or discarded plans, both up to ``t``) / ``t``."""
    delta = np.zeros(steps + 2, dtype=np.int64)
    for start, end, right, ended in plans.select("start", "end", "right", "ended").iter_rows():
        good = right and ended != "interrupted"
        lo, hi = max(0, start), min(end, steps)
        if hi <= lo:
            continue
        w = 1 if good else -1
        delta[lo] += w
        delta[hi] -= w
    per_step = np.cumsum(delta)[:steps]
    t = np.arange(1, steps + 1)
    return np.cumsum(per_step) / t

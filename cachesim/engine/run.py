"""Replay one episode for many configurations (lanes) in one kernel call.

:func:`replay_lanes` groups the lanes that can share a kernel call (same plug-in modules, same
prepared arrays, same models), packs each lane's knobs, hands the kernel the episode's arrays
and the pre-drawn random numbers of each lane's seed (:mod:`.draws`), and returns each lane's
raw result (:class:`JobResult`): counters and logs as arrays, from which
:mod:`cachesim.metrics` computes every metric. A lane whose buffers run out is replayed again
with larger ones; its result is the same as if they had been large enough from the start.

Per-episode inputs (the kernel's view of the episode, the plug-ins' prepared arrays, the draws)
are built once and kept while the episode lives, so a sweep pays them once per episode, not
once per trial.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import accumulate
from typing import Any

import numpy as np

from cachesim.bounded import memo, remember
from cachesim.draws import draw_buffers
from cachesim.engine import layout as L
from cachesim.engine.link import jit_disabled, kernel, list_functions
from cachesim.engine_config import BLOCKING_MODES, EngineConfig  # noqa: F401 - re-exported by cachesim.engine
from cachesim.episode_data import EpisodeData
from cachesim.errors import CachesimError, ConfigError

NO_POLICY = "cachesim.engine.nopolicy"


@dataclass(frozen=True)
class Lane:
    """One configuration: configs of the strategy, policy (None for strategies without one) and
    delay model, the warm start, the engine settings, the seed and the target model (None: the
    episode's recorded planner)."""

    strategy: Any
    policy: Any
    warm: Any
    delay: Any
    engine: EngineConfig
    seed: int
    target_model: str | None = None


@dataclass
class JobResult:
    """One lane's replay of one episode, as arrays: scalars ``s[layout.S.*]``, counters
    ``c[agent, layout.C.*]``, decision log ``ev[:, layout.EV_COLS]`` and plan log ``pl``; the
    target and draft model names; the bytes of one cache entry."""

    data: EpisodeData
    s: np.ndarray
    c: np.ndarray
    ev: np.ndarray
    pl: np.ndarray
    models: tuple[str, str]
    entry_bytes: int


_NO_LOG = {"ev": np.zeros((0, L.EV_COLS), dtype=np.int64), "pl": np.zeros((0, L.PL_COLS), dtype=np.int64)}


@dataclass
class LaneResults:
    """Every lane's replay of every episode of ``datas``, as stacked arrays: the kernel's outputs,
    from which :mod:`cachesim.metrics` computes every metric without one object per replay.
    Row ``k * len(datas) + e`` is lane ``k`` on episode ``e``: its scalars ``s[row]``, its
    counters ``c[k * A + agent_off[e]:][:n_agents of e]`` (``A``: the agents of all the
    episodes), its target and draft model ``models[model[row]]``, the bytes of one cache entry
    ``entry_bytes[row]`` and its decision and plan logs ``ev[row]``, ``pl[row]`` (None: no lane
    recorded them)."""

    datas: list[EpisodeData]
    n_lanes: int
    s: np.ndarray
    c: np.ndarray
    model: np.ndarray
    models: list[tuple[str, str]]
    entry_bytes: np.ndarray
    ev: list[np.ndarray] | None = None
    pl: list[np.ndarray] | None = None
    n_agents: np.ndarray = None  # type: ignore[assignment]
    """Agents of each episode (computed when not given)."""
    agent_off: list[int] = None  # type: ignore[assignment]
    """Where each episode's agents start among a lane's counters (the last: their number;
    computed when not given)."""

    def __post_init__(self) -> None:
        if self.n_agents is None:
            self.n_agents = np.array([d.n_agents for d in self.datas], dtype=np.int64)
            self.agent_off = [0, *accumulate(self.n_agents.tolist())]

    def lane(self, k: int) -> LaneResults:
        """Lane ``k``'s rows (views of these)."""
        if self.n_lanes == 1 and k == 0:
            return self
        n, a = len(self.datas), self.agent_off[-1]
        rows = slice(k * n, (k + 1) * n)
        return LaneResults(self.datas, 1, self.s[rows], self.c[k * a:(k + 1) * a], self.model[rows], self.models,
                           self.entry_bytes[rows], None if self.ev is None else self.ev[rows],
                           None if self.pl is None else self.pl[rows], self.n_agents, self.agent_off)

    def take_lanes(self, lanes: Sequence[int]) -> LaneResults:
        """The rows of lanes ``lanes``, in that order, as the lanes of a new value."""
        n, a = len(self.datas), self.agent_off[-1]
        idx = np.asarray(lanes, dtype=np.int64)
        rows = (idx[:, None] * n + np.arange(n)).ravel()

        def logs(x: list[np.ndarray] | None) -> list[np.ndarray] | None:
            return None if x is None else [x[r] for r in rows.tolist()]

        return LaneResults(self.datas, len(idx), self.s.reshape(-1, n, L.N_S)[idx].reshape(-1, L.N_S),
                           self.c.reshape(-1, a, L.N_C)[idx].reshape(-1, L.N_C), self.model[rows], self.models,
                           self.entry_bytes[rows], logs(self.ev), logs(self.pl), self.n_agents, self.agent_off)

    def job(self, k: int, e: int) -> JobResult:
        """Lane ``k``'s result on episode ``e``."""
        n = len(self.datas)
        row = k * n + e
        off = k * self.agent_off[-1] + self.agent_off[e]
        return JobResult(self.datas[e], self.s[row], self.c[off:off + self.datas[e].n_agents],
                         _NO_LOG["ev"] if self.ev is None else self.ev[row],
                         _NO_LOG["pl"] if self.pl is None else self.pl[row],
                         self.models[int(self.model[row])], int(self.entry_bytes[row]))

    @classmethod
    def of_jobs(cls, results: Sequence[JobResult]) -> LaneResults:
        """One lane over the episodes of ``results`` (one result each, in order)."""
        rs = list(results)
        models: dict[tuple[str, str], int] = {}
        model = np.array([models.setdefault(r.models, len(models)) for r in rs], dtype=np.int64)
        return cls([r.data for r in rs], 1,
                   np.stack([r.s for r in rs]) if rs else np.zeros((0, L.N_S), dtype=np.int64),
                   np.concatenate([r.c for r in rs]) if rs else np.zeros((0, L.N_C), dtype=np.int64),
                   model, list(models), np.array([r.entry_bytes for r in rs], dtype=np.int64),
                   [r.ev for r in rs], [r.pl for r in rs])


# ---- per-episode inputs, kept while the episode lives ------------------------------------

def _memo(data: EpisodeData, key: Any, make: Callable[[], Any]) -> Any:
    """A value computed from ``data`` once, kept with it (and dropped with it)."""
    store = data._views
    v = store.get(key)
    if v is None:
        v = store[key] = make()
    return v


def kernel_episode(data: EpisodeData, models: tuple[str, str]) -> Any:
    """The episode as the kernel reads it (:meth:`EpisodeData.kernel_view`)."""
    return data.kernel_view(models)


_DRAWS: dict[tuple[int, str], tuple[np.ndarray, np.ndarray]] = {}
_DRAWS_MAX = 4096


def draws(seed: int, episode_id: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The draws of a seed and episode, at least ``n`` per stream (longer buffers start with
    the same numbers)."""
    key = (int(seed), episode_id)
    hit = _DRAWS.get(key)
    if hit is not None and hit[0].shape[1] >= n:
        return hit
    if hit is not None:
        del _DRAWS[key]
    return remember(_DRAWS, key, draw_buffers(seed, episode_id, n), _DRAWS_MAX)


def _structural(cfg: Any) -> Any:
    names = getattr(type(cfg), "structural", None)
    if names is None:
        return cfg
    return (type(cfg), *(getattr(cfg, f) for f in names))


_PACKS: dict[Any, tuple[np.ndarray, np.ndarray]] = {}


def _pack(mod: Any, cfg: Any) -> tuple[np.ndarray, np.ndarray]:
    key = (mod.__name__, cfg)
    hit = _PACKS.get(key)
    if hit is None:
        hit = _PACKS[key] = mod.pack(cfg)
    return hit


def _stack(rows: Sequence[np.ndarray], dtype: Any) -> np.ndarray:
    widths = {len(r) for r in rows}
    if len(widths) == 1 and 0 not in widths:
        return np.array(rows, dtype=dtype).reshape(len(rows), -1)
    width = max(widths, default=1) or 1
    out = np.zeros((len(rows), width), dtype=dtype)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def _module(cfg: Any, kind: str) -> Any:
    name = getattr(cfg, "kernel", None)
    if not isinstance(name, str):
        raise ConfigError(f"{kind} {getattr(cfg, 'name', cfg)!r}: its config has no 'kernel' naming its hook module")
    return importlib.import_module(name)


def _scoring_extra(policy: Any) -> dict[str, dict[str, Any]]:
    fn = getattr(policy, "scoring", None)
    if callable(fn):
        return {policy.kernel: {"score_fn": fn}}
    return {}


@dataclass
class _Group:
    lanes: list[int]
    smod: Any
    pmod: Any
    dmod: Any
    sd: Any
    pd: Any
    models: tuple[str, str]
    compiled: bool
    extra: dict[str, dict[str, Any]]


def _lane_key(lane: Lane) -> tuple:
    return (lane.strategy, lane.policy, id(lane.warm), lane.delay, lane.engine, lane.seed, lane.target_model)


_CANON: dict[Any, Any] = {}
_CANON_MAX = 65536


def canonical_strategy(cfg: Any) -> Any:
    """``cfg`` after its strategy module's optional ``canonical`` (a knob that has no effect under
    the others set to its default): two configurations equal after it replay the same."""
    def make() -> Any:
        canon = getattr(_module(cfg, "strategy"), "canonical", None)
        return cfg if canon is None else canon(cfg)

    return memo(_CANON, cfg, make, _CANON_MAX)


def _replays_as(lane: Lane) -> tuple:
    """A key equal for two lanes whose replays are the same (:func:`canonical_strategy`)."""
    return (canonical_strategy(lane.strategy), *_lane_key(lane)[1:])


_PLANS_KEPT = 8
"""Prepared calls an episode keeps (the most recent lane sets)."""


@dataclass(frozen=True)
class _Static:
    """What a lane's kernel call depends on that no episode changes."""

    smod: Any
    pmod: Any
    dmod: Any
    uses: bool
    extra: dict[str, dict[str, Any]]
    compiled: bool
    skey: Any
    pkey: Any
    draft: Any


_NO_DRAFT = object()


_STATICS: dict[tuple, _Static] = {}
_STATICS_MAX = 65536


def _static(lane: Lane, use_jit: bool) -> _Static:
    return memo(_STATICS, (lane.strategy, lane.policy, type(lane.delay), use_jit), lambda: _resolve_static(lane, use_jit),
                _STATICS_MAX)


def _resolve_static(lane: Lane, use_jit: bool) -> _Static:
    uses = getattr(lane.strategy, "uses_policy", False)
    extra = _scoring_extra(lane.policy) if uses else {}
    return _Static(_module(lane.strategy, "strategy"),
                   _module(lane.policy, "policy") if uses else importlib.import_module(NO_POLICY),
                   _module(lane.delay, "delay model"), uses, extra, use_jit and not extra,
                   _structural(lane.strategy), _structural(lane.policy) if uses else None,
                   getattr(lane.strategy, "draft_model", _NO_DRAFT))


class _PlanKey:
    """A lane set's key in an episode's prepared calls, hashed once (hashing it hashes every
    lane's configs)."""

    __slots__ = ("t", "h")

    def __init__(self, t: tuple) -> None:
        self.t = t
        self.h = hash(t)

    def __hash__(self) -> int:
        return self.h

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _PlanKey) and self.h == other.h and self.t == other.t


_KEYS: dict[_PlanKey, _PlanKey] = {}
_KEYS_MAX = 1024


def _canonical(key: _PlanKey) -> _PlanKey:
    """The one key object equal to ``key``: an episode's prepared calls are then found by
    identity, without comparing every lane's configs again on each episode."""
    return memo(_KEYS, key, lambda: key, _KEYS_MAX)


_LANESETS: dict[_PlanKey, LaneSet] = {}
_LANESETS_MAX = 64
_LANESETS_BY_ID: dict[tuple, tuple[list[Lane], LaneSet]] = {}
"""The lane sets of the very Lane objects given before (frozen values: the same objects, the same
lanes), found without hashing their configs; each entry keeps its lanes alive, so no id is reused
while it stands."""


class LaneSet:
    """Lanes resolved once for all the episodes they replay (:func:`replay_lanes` takes one in
    place of a list of lanes): each lane's hook modules and structural keys, and the packed
    knobs and kernel of each group of lanes, none of which depends on the episode."""

    def __init__(self, lanes: Sequence[Lane], *, jit: bool | None = None) -> None:
        self.lanes = list(lanes)
        self.use_jit = jit if jit is not None else not jit_disabled()
        first: dict[tuple, int] = {}
        owner = [first.setdefault(_replays_as(ln), i) for i, ln in enumerate(self.lanes)]
        self.distinct: LaneSet | None = None
        """With lanes that replay the same (:func:`_replays_as`), the lane set of the first of
        each, which the kernel replays in their place (this one then resolves nothing more);
        ``self.alias[i]``: lane ``i``'s index in it."""
        self.alias: list[int] = []
        if len(first) < len(self.lanes):
            firsts = sorted(first.values())
            at = {lane: k for k, lane in enumerate(firsts)}
            self.alias = [at[o] for o in owner]
            self.distinct = LaneSet([self.lanes[i] for i in firsts], jit=self.use_jit)
            return
        self.key = _canonical(_PlanKey(("plan", self.use_jit, tuple(_lane_key(ln) for ln in self.lanes))))
        self.static = [_static(ln, self.use_jit) for ln in self.lanes]
        self.episodic = _Episodic.of(self)
        """What an episode's own canonical forms need (:func:`_episode_alias`), or None."""
        index: dict[Any, int] = {}
        self.delay_of = [index.setdefault(ln.delay, len(index)) for ln in self.lanes]
        """Each lane's delay config, as an index into :attr:`delays` (the distinct ones): an
        episode packs each once."""
        self.delays = list(index)
        self.delay_keys = [_canonical(_PlanKey(("dk", d))) for d in self.delays]
        """Each distinct delay config's key in an episode's packed delays, hashed once."""
        classes: dict[Any, list[int]] = {}
        for i, (ln, st) in enumerate(zip(self.lanes, self.static, strict=True)):
            key = (st.smod.__name__, st.pmod.__name__, st.dmod.__name__, st.skey, st.pkey,
                   id(ln.warm) if st.uses else None, ln.target_model, None if st.draft is _NO_DRAFT else ("d", st.draft),
                   st.compiled, tuple(id(f) for m in st.extra.values() for f in m.values()))
            classes.setdefault(key, []).append(i)
        self.classes = list(classes.values())
        """Lanes that share a kernel call on any episode, whatever it is."""
        self.class_keys = [self._class_key(c[0]) for c in self.classes]
        """Per class, the key of its strategy's prepared arrays on an episode and the rest of
        its group's key, hashed once (an episode's grouping would otherwise hash each class's
        configs again)."""
        self._packed: dict[tuple[int, ...], tuple[np.ndarray, ...]] = {}

    def _class_key(self, i: int) -> tuple[_PlanKey, _PlanKey]:
        ln, st = self.lanes[i], self.static[i]
        return (_canonical(_PlanKey(("sd", st.smod.__name__, st.skey))),
                _PlanKey((st.smod.__name__, st.pmod.__name__, st.dmod.__name__, st.pkey,
                          id(ln.warm) if st.uses else None, st.compiled,
                          tuple(id(f) for m in st.extra.values() for f in m.values()))))

    @classmethod
    def of(cls, lanes: Sequence[Lane], *, jit: bool | None = None) -> LaneSet:
        """``LaneSet(lanes, jit=jit)``, or the one built before for the same lanes (a user's
        repeated ``replay()`` calls resolve their lanes once)."""
        use_jit = jit if jit is not None else not jit_disabled()
        ids = (use_jit, *map(id, lanes))
        seen = _LANESETS_BY_ID.get(ids)
        if seen is not None and len(seen[0]) == len(lanes) and all(x is y for x, y in zip(seen[0], lanes, strict=True)):
            return seen[1]
        key = _PlanKey(("plan", use_jit, tuple(_lane_key(ln) for ln in lanes)))
        hit = memo(_LANESETS, key, lambda: cls(lanes, jit=use_jit), _LANESETS_MAX)
        remember(_LANESETS_BY_ID, ids, (list(lanes), hit), _LANESETS_MAX)
        return hit

    def __len__(self) -> int:
        return len(self.lanes)

    def packed(self, g: _Group) -> tuple[np.ndarray, ...]:
        """Engine, strategy and policy knobs of the lanes of ``g``, stacked (once per group)."""
        hit = self._packed.get(tuple(g.lanes))
        if hit is not None:
            return hit
        ls = [self.lanes[i] for i in g.lanes]
        eki = np.array([[ln.engine.blocking == "world", ln.engine.undo_steps, ln.engine.record_events,
                         ln.engine.max_events, bool(getattr(ln.strategy, "serial_calls", False)),
                         ln.engine.skip_unproductive, ln.engine.reorder] for ln in ls],
                       dtype=np.int64)
        sk = [_pack(g.smod, ln.strategy) for ln in ls]
        pk = [_pack(g.pmod, ln.policy) for ln in ls] if g.pmod.__name__ != NO_POLICY else [_pack(g.pmod, None)] * len(ls)
        out = self._packed[tuple(g.lanes)] = (
            eki, _stack([k[0] for k in sk], np.int64), _stack([k[1] for k in sk], np.float64),
            _stack([k[0] for k in pk], np.int64), _stack([k[1] for k in pk], np.float64))
        return out


@dataclass(frozen=True)
class _Episodic:
    """The distinct strategy configs of a lane set whose module has ``episode_canonical``
    (a strategy's knobs resolved for one episode: two lanes equal after it replay that episode
    the same), with that hook and each one's key among an episode's kept values (hashed once:
    hashing a config hashes every knob, and a sweep worker looks each one up on every episode
    of every task), and for each lane its strategy's index among them (-1: no hook) and the
    index of the rest of its key among the lanes'."""

    strategies: tuple[Any, ...]
    keys: tuple[_PlanKey, ...]
    hooks: tuple[Callable[[Any, EpisodeData], Any], ...]
    strategy_of: tuple[int, ...]
    rest_of: tuple[int, ...]

    @classmethod
    def of(cls, ls: LaneSet) -> _Episodic | None:
        hooks = [getattr(st.smod, "episode_canonical", None) for st in ls.static]
        if len(ls.lanes) < 2 or not any(hooks):
            return None
        strategies: dict[Any, int] = {}
        fns: list[Callable[[Any, EpisodeData], Any]] = []
        rests: dict[tuple, int] = {}
        sid, rid = [], []
        for ln, h in zip(ls.lanes, hooks, strict=True):
            if h is None:
                sid.append(-1)
            else:
                k = strategies.setdefault(ln.strategy, len(strategies))
                if k == len(fns):
                    fns.append(h)
                sid.append(k)
            rid.append(rests.setdefault(_lane_key(ln)[1:], len(rests)))
        return cls(tuple(strategies), tuple(_canonical(_PlanKey(("episode_canonical", c))) for c in strategies),
                   tuple(fns), tuple(sid), tuple(rid))


def _episode_alias(data: EpisodeData, ls: LaneSet) -> list[int] | None:
    """For each lane, the first lane that replays ``data`` as it does (its strategy's
    ``episode_canonical`` equal, the rest of its configuration the same), whose result it takes;
    None when every lane replays on its own."""
    ep = ls.episodic
    if ep is None:
        return None
    canon: dict[Any, int] = {}
    cid = [canon.setdefault(_memo(data, key, lambda s=s, h=h: _PlanKey(("canonical", h(s, data)))), len(canon))
           for s, key, h in zip(ep.strategies, ep.keys, ep.hooks, strict=True)]
    if len(canon) == len(cid):
        return None
    first: dict[tuple, int] = {}
    alias = [first.setdefault((cid[k], r) if k >= 0 else (-1, i), i)
             for i, (k, r) in enumerate(zip(ep.strategy_of, ep.rest_of, strict=True))]
    return alias if len(first) < len(alias) else None


def replay_lanes(data: EpisodeData, lanes: Sequence[Lane] | LaneSet, *, jit: bool | None = None) -> list[JobResult]:
    """Replay ``data`` once per lane (see the module docstring). ``jit=False`` runs the kernel
    as plain Python (as ``CACHESIM_JIT=0`` does); a policy with a Python scoring function always
    does. The prepared inputs of a lane set are kept with the episode, so replaying it again
    (the same configurations, as a user or a benchmark does) only runs the kernel. Replaying
    many episodes with the same lanes, give them as one :class:`LaneSet` (``jit`` is then the
    lane set's), or all at once to :func:`replay_episodes`."""
    return replay_episodes([data], lanes, jit=jit)[0]


def replay_episodes(datas: Sequence[EpisodeData], lanes: Sequence[Lane] | LaneSet, *,
                    jit: bool | None = None) -> list[list[JobResult]]:
    """:func:`replay_lanes` of each episode of ``datas`` (one list of lane results each): the
    rows of :func:`replay_results`."""
    res = replay_results(datas, lanes, jit=jit)
    return [[res.job(k, e) for k in range(res.n_lanes)] for e in range(len(res.datas))]


def replay_results(datas: Sequence[EpisodeData], lanes: Sequence[Lane] | LaneSet, *,
                   jit: bool | None = None) -> LaneResults:
    """Every lane's replay of each episode of ``datas``, in one kernel call for all of them where
    they share a kernel, as stacked arrays (:class:`LaneResults`). The prepared call of the same
    episodes and lane set is kept with the first episode, so replaying them again (as a user or
    a benchmark does) only runs the kernel."""
    ls = lanes if isinstance(lanes, LaneSet) else LaneSet.of(lanes, jit=jit)
    datas = list(datas)
    if not datas:
        return LaneResults([], len(ls), np.zeros((0, L.N_S), dtype=np.int64), np.zeros((0, L.N_C), dtype=np.int64),
                           np.zeros(0, dtype=np.int64), [], np.zeros(0, dtype=np.int64))
    if ls.distinct is not None:
        return replay_results(datas, ls.distinct).take_lanes(ls.alias)
    key = (ls.key, tuple(id(d) for d in datas))
    kept = datas[0]._views.setdefault("batches", {})
    hit = kept.get(key)
    if hit is None or hit.stale():
        kept.pop(key, None)
        hit = remember(kept, key, _Batch(datas, [_calls(d, ls) for d in datas], len(ls)), _PLANS_KEPT)
    return hit.run()


@dataclass
class _Plan:
    """An episode's prepared kernel calls for a lane set, and which lanes take another's result
    (:func:`_episode_alias`; None: none)."""

    calls: list[_Call]
    alias: list[int] | None


def _calls(data: EpisodeData, ls: LaneSet) -> _Plan:
    """The prepared kernel calls of ``data`` for lane set ``ls`` (kept with the episode)."""
    def make() -> _Plan:
        alias = _episode_alias(data, ls)
        skip = frozenset(i for i, a in enumerate(alias) if a != i) if alias is not None else frozenset()
        return _Plan([_prepare(data, ls, g) for g in _groups(data, ls, skip)], alias)

    return memo(data._views.setdefault("plans", {}), ls.key, make, _PLANS_KEPT)


def _groups(data: EpisodeData, ls: LaneSet, skip: frozenset[int] = frozenset()) -> list[_Group]:
    """The lanes that can share a kernel call (those of ``skip`` left out), with the prepared
    arrays they share."""
    groups: dict[Any, _Group] = {}
    for members, (sd_key, rest) in zip(ls.classes, ls.class_keys, strict=True):
        if skip:
            members = [i for i in members if i not in skip]
            if not members:
                continue
        i = members[0]
        lane, st = ls.lanes[i], ls.static[i]
        smod, pmod = st.smod, st.pmod
        target = lane.target_model or data.planner_model
        models = (target, target if st.draft is _NO_DRAFT else st.draft)
        sd = _memo(data, sd_key, lambda s=smod, c=lane.strategy: _intern(data, s.__name__, s.prepare(data, c)))
        key = (id(sd), rest, models)
        g = groups.get(key)
        if g is None:
            if st.uses:
                warm = lane.warm
                pd = _memo(data, ("pd", pmod.__name__, st.pkey, id(warm)),
                           lambda p=pmod, c=lane.policy, w=warm: (w, p.prepare(data, w, c)))[1]
            else:
                pd = _memo(data, ("pd", NO_POLICY), lambda p=pmod: p.prepare(data, None, None))
            g = groups[key] = _Group([], smod, pmod, st.dmod, sd, pd, models, st.compiled, st.extra)
        g.lanes.extend(members)
    for g in groups.values():
        g.lanes.sort()
    return list(groups.values())


def _content(v: Any) -> Any:
    """A key equal for two prepared values exactly when the kernel cannot tell them apart:
    arrays by dtype, shape and bytes, floats by their bits, other values by identity."""
    if isinstance(v, np.ndarray):
        return ("a", v.dtype.str, v.shape, v.tobytes())
    if isinstance(v, tuple):
        return (type(v), tuple(_content(x) for x in v))
    if isinstance(v, bool | int | str):
        return (type(v), v)
    if isinstance(v, float):
        return ("f", np.float64(v).tobytes())
    return ("id", id(v))


def _intern(data: EpisodeData, module: str, value: Any) -> Any:
    """``value`` (a strategy's prepared arrays), or an equal one prepared before for this episode:
    configurations whose prepared arrays are equal share a kernel call (a strategy whose
    ``prepare`` ignores its knobs need not declare them non-structural)."""
    return _memo(data, ("interned", module, _content(value)), lambda: value)


def _initial_hint(data: EpisodeData) -> np.ndarray:
    n = data.n_rows
    per_agent = max((hi - lo for lo, hi in zip(data.agent_lo, data.agent_hi, strict=True)), default=0)
    h = np.zeros(L.N_H, dtype=np.int64)
    h[L.H.QUERIES] = 4 * n + 64
    h[L.H.HEAP] = 4 * n + 64
    h[L.H.EXEC] = 4 * per_agent + 16
    h[L.H.EVENTS] = 4 * n + 64
    h[L.H.PLANS] = 4 * n + 64
    h[L.H.POLICY] = n + 16
    return h


_ERRORS = {
    L.E_NEG_LAT: "the delay model returned a negative latency ({v})",
    L.E_ALREADY_BLOCKED: "agent {v} was made to wait on the LLM while already waiting",
    L.E_MAX_EVENTS: "more than {v} events; a strategy never lets time advance",
    L.E_ALL_WAIT: "every agent waits and no answer is in flight",
    L.E_NOTHING_SCHEDULED: "an agent is active with nothing scheduled",
}


_EV_PL = [L.H.EVENTS, L.H.PLANS]
_ERR, _N_EV, _N_PL, _E_NEED, _E_OK = int(L.S.ERR), int(L.S.N_EV), int(L.S.N_PL), int(L.E_NEED), int(L.E_OK)
assert _E_OK == 0  # a replay failed where its error is not zero


@dataclass
class _Call:
    """One kernel call prepared: the kernel, the episode's arrays, each lane's packed knobs,
    buffer capacities and seed slot, the draws of its seeds and the output arrays."""

    data: EpisodeData
    fn: Any
    ep: Any
    g: _Group
    seeds: list[int]
    args: tuple
    hint: np.ndarray
    n_draws: int
    U: np.ndarray
    Z: np.ndarray
    seed_of: np.ndarray
    record: bool
    entry_bytes: int
    caps: tuple[int, int] | None = None

    gen: int = 0
    """Bumped when the buffers or the draws grow (a kept :class:`_Batch` is then rebuilt)."""

    def item(self) -> tuple:
        """The arguments of :func:`~cachesim.engine.loop.run_lanes` up to its outputs."""
        g = self.g
        return (self.ep, g.sd, g.pd, *self.args, self.U, self.Z, self.seed_of, self.hint)

    def log_caps(self) -> tuple[int, int]:
        """Rows of the decision and plan logs per lane."""
        if not self.record:
            return 0, 0
        if self.caps is None:
            self.caps = tuple(int(x) for x in self.hint[:, _EV_PL].max(axis=0))
        return self.caps

    def check(self, S: np.ndarray) -> list[int]:
        """The lanes (row ``k`` of ``S``: lane ``k`` of the call) whose buffers ran out, to replay
        again; an error of the replay itself is raised."""
        again = []
        for k, err in enumerate(S[:, _ERR].tolist()):
            if err == _E_NEED:
                again.append(k)
            elif err != _E_OK:
                raise CachesimError(f"episode {self.data.info.episode_id!r}: "
                                    + _ERRORS[err].format(v=int(S[k, L.S.ERRV])))
        return again

    def collect(self, S: np.ndarray, C: np.ndarray, EV: np.ndarray, PL: np.ndarray, out: dict[int, JobResult],
                lanes: Sequence[int]) -> list[int]:
        """Each lane's result from the kernel's outputs (row ``k`` of each: lane ``lanes[k]``) into
        ``out``; the lanes whose buffers ran out, to replay again."""
        data, g = self.data, self.g
        again = self.check(S)
        n_ev = S[:, _N_EV].tolist()
        n_pl = S[:, _N_PL].tolist()
        for k, i in enumerate(lanes):
            if k not in again:
                out[g.lanes[i]] = JobResult(data, S[k], C[k], EV[k, :n_ev[k]], PL[k, :n_pl[k]], g.models,
                                            self.entry_bytes)
        return [lanes[k] for k in again]

    def retry(self, again: list[int], out: dict[int, JobResult]) -> None:
        """Replay the lanes ``again`` with buffers and draws twice as large, until they fit."""
        data = self.data
        while again:
            todo = np.array(again, dtype=np.int64)
            self.hint = self.hint.copy()  # a kept batch's arguments keep the old one, with its offsets
            self.hint[todo] *= 2
            self.caps = None
            self.n_draws *= 2
            self.gen += 1
            self._draw()
            h = self.hint[todo]
            n = todo.size
            cap_ev, cap_pl = (int(x) for x in h[:, _EV_PL].max(axis=0)) if self.record else (0, 0)
            OUT_S = np.zeros((n, L.N_S), dtype=np.int64)
            OUT_C = np.zeros((n, data.n_agents, L.N_C), dtype=np.int64)
            OUT_EV = np.empty((n, cap_ev, L.EV_COLS), dtype=np.int64)
            OUT_PL = np.empty((n, cap_pl, L.PL_COLS), dtype=np.int64)
            g = self.g
            item = (self.ep, g.sd, g.pd, *(x[todo] for x in self.args), self.U, self.Z, self.seed_of[todo], h)
            off = np.array([[0, 0, 0, 0, data.n_agents, cap_ev, cap_pl]], dtype=np.int64)
            self.fn(_lists_of([item], self.fn, self.g.compiled)[0][0], OUT_S, OUT_C.reshape(-1, L.N_C),
                    OUT_EV.reshape(-1, L.EV_COLS), OUT_PL.reshape(-1, L.PL_COLS), off)
            again = self.collect(OUT_S, OUT_C, OUT_EV, OUT_PL, out, todo.tolist())

    def _draw(self) -> None:
        bufs = [draws(s, self.data.info.episode_id, self.n_draws) for s in self.seeds]
        if len(bufs) == 1 and bufs[0][0].shape[1] == self.n_draws:
            self.U, self.Z = bufs[0][0][None], bufs[0][1][None]  # the kernel only reads them: no copy
            return
        self.U = np.stack([b[0][:, :self.n_draws] for b in bufs])
        self.Z = np.stack([b[1][:self.n_draws] for b in bufs])


def _signature(x: Any) -> Any:
    """What numba's type of ``x`` depends on (arrays: dtype, dimensions, layout, flags; tuples:
    their class and items; ints: whether they fit in int64; other values: their class), so that
    two items of equal signatures have the same numba type."""
    if isinstance(x, np.ndarray):
        f = x.flags
        return (x.dtype.str, x.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned)
    if isinstance(x, tuple):
        return (type(x), tuple(_signature(v) for v in x))
    if type(x) is int:
        return (int, -(1 << 63) <= x < (1 << 63))
    return type(x)


def _lists_of(items: list[tuple], fn: Any, compiled: bool) -> list[tuple[Any, int]]:
    """``items`` in the containers kernel ``fn`` takes, in order, with the number of items of
    each: typed lists (compiled) of consecutive items of one numba type each (:func:`_signature`:
    no item is cast to another's type), or one Python list (plain Python)."""
    if not compiled:
        return [(items, len(items))]
    new, append = list_functions(fn)
    out: list[tuple[Any, int]] = []
    last = None
    for it in items:
        sig = _signature(it)
        if sig != last:
            out.append((new(it), 1))
            last = sig
        else:
            append(out[-1][0], it)
            out[-1] = (out[-1][0], out[-1][1] + 1)
    return out


class _Batch:
    """The kernel calls of a list of episodes for one lane set, prepared for one kernel call
    per kernel (:func:`~cachesim.engine.loop.run_calls`): the calls' arguments in one list, the
    offsets of each call's outputs in the stacked output arrays and the rows of
    :class:`LaneResults` they go to. A call replayed again with larger buffers
    (:meth:`_Call.retry`) makes the batch stale; until it is rebuilt its arguments are the
    call's old ones, which only make the kernel ask for larger buffers again."""

    def __init__(self, datas: list[EpisodeData], plans: list[_Plan], n_lanes: int) -> None:
        self.datas = datas
        self.n_lanes = n_lanes
        self.n_episodes = n_e = len(plans)
        n_ag = [d.n_agents for d in datas]
        self.n_agents = np.array(n_ag, dtype=np.int64)
        self.agent_off = a_off = [0, *accumulate(n_ag)]
        n_a = a_off[-1]
        flat = [(e, c) for e, p in enumerate(plans) for c in p.calls]
        self.gens = [(c, c.gen) for _, c in flat]
        self.record = any(c.record for _, c in flat)
        codes: dict[tuple[str, str], int] = {}
        self.model = np.zeros(n_lanes * n_e, dtype=np.int64)
        self.entry_bytes = np.zeros(n_lanes * n_e, dtype=np.int64)
        self.runs: list[tuple[Any, Any, list[tuple[int, _Call]], np.ndarray, tuple[int, int, int, int], np.ndarray,
                              np.ndarray]] = []
        by_fn: dict[int, list[tuple[int, _Call]]] = {}
        for e, c in flat:
            by_fn.setdefault(id(c.fn), []).append((e, c))
            rows = np.asarray(c.g.lanes, dtype=np.int64) * n_e + e
            self.model[rows] = codes.setdefault(c.g.models, len(codes))
            self.entry_bytes[rows] = c.entry_bytes
        self.models = list(codes)

        n_ag_of = np.array(n_ag, dtype=np.int64)
        off_of = np.array(a_off[:-1], dtype=np.int64)

        def agent_rows(lanes: np.ndarray, eps: np.ndarray) -> np.ndarray:
            """The counter rows of lane ``lanes[i]`` on episode ``eps[i]``, for each ``i`` in turn."""
            lens = n_ag_of[eps]
            first = np.repeat(lanes * n_a + off_of[eps] - (np.cumsum(lens) - lens), lens)
            return first + np.arange(first.size, dtype=np.int64)

        self.logs: list[list[tuple[int, int, int]]] = []
        """For each run, where each of its replays' logs go and start: its row of
        :class:`LaneResults`, its first row in the run's decision and plan logs."""
        for part in by_fn.values():
            k = 0
            for lst, n in _lists_of([c.item() for _, c in part], part[0][1].fn, part[0][1].g.compiled):
                calls = part[k:k + n]
                lanes = np.concatenate([np.asarray(c.g.lanes, dtype=np.int64) for _, c in calls])
                eps = np.concatenate([np.full(len(c.g.lanes), e, dtype=np.int64) for e, c in calls])
                run = (part[0][1].fn, lst, *self._offsets(calls), lanes * n_e + eps, agent_rows(lanes, eps))
                self.runs.append(run)
                self.logs.append([(lane * n_e + e, e0 + i * cap_ev, p0 + i * cap_pl)
                                  for (e, c), (_, _, e0, p0, _, cap_ev, cap_pl) in zip(calls, run[3].tolist(), strict=True)
                                  for i, lane in enumerate(c.g.lanes)])
                k += n
        self.whole = len(self.runs) == 1 and bool(np.array_equal(self.runs[0][5], np.arange(n_lanes * n_e))
                                                  and np.array_equal(self.runs[0][6], np.arange(n_lanes * n_a)))
        """Whether one run replays every row in order (its outputs are then the results' arrays)."""
        pairs = np.array([(i, k, e) for e, p in enumerate(plans) if p.alias is not None
                          for i, k in enumerate(p.alias) if k != i], dtype=np.int64).reshape(-1, 3)
        dst, src = pairs[:, 0] * n_e + pairs[:, 2], pairs[:, 1] * n_e + pairs[:, 2]
        self.alias_rows = list(zip(dst.tolist(), src.tolist(), strict=True))
        self.alias_s = (dst, src)
        self.model[dst] = self.model[src]
        self.entry_bytes[dst] = self.entry_bytes[src]
        self.alias_c = (agent_rows(pairs[:, 0], pairs[:, 2]), agent_rows(pairs[:, 1], pairs[:, 2]))

    @staticmethod
    def _offsets(calls: list[tuple[int, _Call]]) -> tuple[list[tuple[int, _Call]], np.ndarray, tuple[int, int, int, int]]:
        off = np.zeros((len(calls), 7), dtype=np.int64)
        t = [0, 0, 0, 0]
        for k, (_, c) in enumerate(calls):
            n = len(c.g.lanes)
            n_ag = c.data.n_agents
            cap_ev, cap_pl = c.log_caps()
            off[k] = (*t, n_ag, cap_ev, cap_pl)
            t[0] += n
            t[1] += n * n_ag
            t[2] += n * cap_ev
            t[3] += n * cap_pl
        return calls, off, (t[0], t[1], t[2], t[3])

    def stale(self) -> bool:
        """Whether a call's buffers or draws grew since (its arguments here are then old)."""
        return any(c.gen != g for c, g in self.gens)

    def run(self) -> LaneResults:
        n_e, n_a = self.n_episodes, self.agent_off[-1]
        if not self.whole:
            S_all = np.empty((self.n_lanes * n_e, L.N_S), dtype=np.int64)
            C_all = np.empty((self.n_lanes * n_a, L.N_C), dtype=np.int64)
        ev = [_NO_LOG["ev"]] * (self.n_lanes * n_e) if self.record else None
        pl = [_NO_LOG["pl"]] * (self.n_lanes * n_e) if self.record else None
        for (fn, lst, calls, off, (n_s, n_c, n_ev, n_pl), dest_s, dest_c), logs in zip(self.runs, self.logs, strict=True):
            OUT_S = np.zeros((n_s, L.N_S), dtype=np.int64)
            OUT_C = np.zeros((n_c, L.N_C), dtype=np.int64)
            OUT_EV = np.empty((n_ev, L.EV_COLS), dtype=np.int64)
            OUT_PL = np.empty((n_pl, L.PL_COLS), dtype=np.int64)
            fn(lst, OUT_S, OUT_C, OUT_EV, OUT_PL, off)
            if self.whole:
                S_all, C_all = OUT_S, OUT_C
            else:
                S_all[dest_s] = OUT_S
                C_all[dest_c] = OUT_C
            if ev is not None and pl is not None:
                heads = OUT_S.tolist()
                for (row, e0, p0), h in zip(logs, heads, strict=True):
                    ev[row] = OUT_EV[e0:e0 + h[_N_EV]]
                    pl[row] = OUT_PL[p0:p0 + h[_N_PL]]
                failed = any(h[_ERR] for h in heads)
            else:
                failed = bool(OUT_S[:, _ERR].any())
                heads = OUT_S.tolist() if failed else []
            if not failed:
                continue
            for (e, c), (s0, *_) in zip(calls, off.tolist(), strict=True):
                lanes = c.g.lanes
                if any(heads[s0 + i][_ERR] != _E_OK for i in range(len(lanes))):
                    again: dict[int, JobResult] = {}
                    c.retry(c.check(OUT_S[s0:s0 + len(lanes)]), again)
                    for lane, r in again.items():
                        row = lane * n_e + e
                        S_all[row] = r.s
                        at = lane * n_a + self.agent_off[e]
                        C_all[at:at + len(r.c)] = r.c
                        if ev is not None and pl is not None:
                            ev[row], pl[row] = r.ev, r.pl
        dst, src = self.alias_s
        if dst.size:
            S_all[dst] = S_all[src]
            C_all[self.alias_c[0]] = C_all[self.alias_c[1]]
            if ev is not None and pl is not None:
                for d, s_ in self.alias_rows:
                    ev[d], pl[d] = ev[s_], pl[s_]
        return LaneResults(self.datas, self.n_lanes, S_all, C_all, self.model, self.models, self.entry_bytes, ev, pl,
                           self.n_agents, self.agent_off)


def _prepare(data: EpisodeData, lanes: LaneSet, g: _Group) -> _Call:
    fn = kernel(g.smod.__name__, g.pmod.__name__, g.dmod.__name__, compiled=g.compiled, extra=g.extra)
    ls = [lanes.lanes[i] for i in g.lanes]
    at: dict[int, int] = {}
    for i in g.lanes:
        at.setdefault(lanes.delay_of[i], len(at))
    dk = [_memo(data, (lanes.delay_keys[u], g.dmod.__name__, g.models),
                lambda c=lanes.delays[u]: g.dmod.pack(c, data, g.models)) for u in at]
    pick = np.array([at[lanes.delay_of[i]] for i in g.lanes], dtype=np.int64)
    packed = lanes.packed(g)
    args = (*packed, _stack([k[0] for k in dk], np.int64)[pick], _stack([k[1] for k in dk], np.float64)[pick])
    seeds = sorted({ln.seed for ln in ls})
    slot = {s: k for k, s in enumerate(seeds)}
    call = _Call(data, fn, kernel_episode(data, g.models), g, seeds, args,
                 np.tile(_memo(data, "hint", lambda: _initial_hint(data)), (len(ls), 1)), 4 * data.n_rows + 64, np.zeros(0), np.zeros(0),
                 np.array([slot[ln.seed] for ln in ls], dtype=np.int64), bool(packed[0][:, L.E.RECORD].any()),
                 g.pmod.entry_bytes(g.pd))
    call._draw()
    return call

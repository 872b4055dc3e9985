"""``agenticcache``: the paper's design; a per-agent plan cache with a background updater.

How the agent's loop runs around the cache is the **loop model** (``loop``; default: the one
the trace names, ``docs/model.md``, Loop models): ``textbook`` is the paper's text, ``coela``,
``combo`` and ``coherent`` the artifact's TDW-MAT, TDW-COOK/GAME and BEHAVIOR-1K agents
(``shared/artifact/MECHANICS.md``). A loop model is a row of defaults for thirteen knobs, each of
which may be set on its own:

* ``fallback``: after a lookup finds nothing, ``unfiltered`` looks again ignoring the state
  filters (CoELA's cache tries every transition from the last plan type; COHERENT's falls back
  from its context-conditioned table to the unconditioned one); ``none`` does not.
* ``ranges``: ``filter``, a lookup admits an entry only where the state is within its ranges
  (the paper; CoELA); ``ignore``, the cache has no range filter at all (COMBO's lookup filters
  only by executability).
* ``ranking``: how a lookup ranks its candidates: by the ``policy``'s scoring, or by ``count``
  alone (CoELA's ``access()`` regroups its candidates by raw count and discards the weight).
* ``miss``: what a decision the cache cannot answer does. ``block``: the agent waits for a
  blocking LLM query (or for its background query in flight about the same decision,
  ``reuse_inflight``), the environment pausing meanwhile under ``blocking="world"``, and runs
  the answer, inserted once. ``random``: the agent runs a uniformly drawn executable plan type
  at once (CoELA v13). ``wait``: the agent waits for its query in flight (or a new one) while
  the environment runs on, its steps passing (COMBO, COHERENT); when every agent with work left
  waits, the environment pauses until an answer arrives.
* ``updater``: ``periodic``, every ``query_period`` steps (default: ``period_factor`` times the
  episode's median plan duration) an acting agent without a query in flight asks about its
  pending decision; ``back_to_back``, an agent keeps one query in flight whenever it is not
  suppressed: a new one goes out at each decision and as soon as an answer has been handled;
  ``at_decision``, the same, but a query goes out only when the agent decides, never on an
  answer's arrival (COMBO submits its query at the end of ``act()``, once per joint step).
* ``stale``: a background answer about a decision the agent has left, not executed since the
  query: ``drop`` it, or ``run`` it if its plan type is executable at the agent's current
  decision (the artifact's agents test only that; it may then be a wrong plan).
* ``apply``: an answer to be run ``replace``-s the running plan at once (CoELA), or is kept for
  the agent's ``next`` decision, where it runs if still executable (COMBO, COHERENT: actions
  are atomic).
* ``requery`` (``back_to_back``, ``at_decision``): ``after_plan``, a confirmation or a correction suppresses
  queries until the agent's next decision (CoELA's ``turn_on_llm``); ``alternate``, no query on
  a decision whose plan came from an answer (COMBO); ``always``, none is suppressed (COHERENT).
* ``oracle``: ``chains`` (COHERENT) adds a central oracle, asked back to back; its first answer
  is awaited by every agent; each answer addresses the agent whose next oracle-planned reference
  decision comes first and hands it an instruction chain, that decision and the agent's
  following productive decisions of the same burst (up to ``chain_max``), which the agent runs
  without a call (a right hit: COHERENT's cache serves the chain, source
  ``cache_oracle_augmented``). The budget counts oracle answers (the trace's step budget), not
  steps. Only the agent holding the latest instruction queries its own LLM (about its own part
  of a decision's calls); another agent that misses waits until the oracle addresses it.
  ``none``: no oracle.
* ``all_wait``: when every agent waits for its query (``miss="wait"``), ``first``: the first
  answer lets its agent act at once (COHERENT sleeps until any result); ``every``: the agents
  wait until every one of those queries has answered, and then lose one step, the all-wait step
  COMBO still takes (``MECHANICS.md`` 2.5). Under ``every`` an agent whose plan is of an
  ``idle_types`` type (COMBO's ``wait``, chosen by the cache or kept from an answer) waits too:
  when every agent waits, either for its query or in such a plan, and a query is in flight, the
  environment pauses until every query in flight has answered, and the idle plans take the
  all-wait step after it.
* ``lower``: whether a correction lowers the entry of the plan that was running at the query:
  ``drop`` (``C - 1``, dropped at 0; the paper's text), ``floor1`` (``C - 1`` but never below 1:
  CoELA's ``miss()``) or ``never`` (COMBO and COHERENT only ever add counts, ``MECHANICS.md``
  2.5, 3.5).
* ``importance``: ``live``, the policy's importance as its counts stand (the paper: ``N_conf /
  N_cand`` counted as the episode goes); ``frozen``, the warm start's selection rate, never
  updated, a type it never counted at 0.5 (COMBO: "existing rates are never changed").
* ``fast``: ``rate1``, a candidate whose importance is 1.0 is taken before any other (COMBO's
  and COHERENT's fast track of rate-1.0 types); ``none``, candidates rank by score alone.
* ``context_failed``: ``skip``, a decision whose recorded plan ended ``failed`` does not enter
  the lookup's context, the next lookup keys on the plan before it (COMBO keys on the last
  non-failed action; its separate table keyed by a failed action is not modelled); ``keep``,
  it does.

``first``: a plan type the cache runs before any lookup whenever it is executable at the pending
decision and has not already run wrong for it (CoELA's "put first": ``put into container``,
the default under the ``coela`` loop; ``""``: none, the other loops' default; ``"loop"``: by
the loop model). A trace without that plan type is unaffected by the loop's default; a type
named explicitly must be one of the trace's.

``fast_types``: plan types taken before any other candidate whenever the lookup finds them
(executable, and listed for the agent's context): ``"a|b"``, ``""`` none, ``"loop"`` (default) by
the loop model: under ``combo`` COMBO's fast tracks, place-on-plate and place-in-puzzle
candidates and on TDW-COOK a "my next" pick (``place_on_plate``, ``place_in_puzzle_A``,
``pick_from_private_region_my_next``, ``pick_from_cutting_board_my_next_ready`` and
``_to_cut``, those the trace has). Unlike ``first``, a fast type the cache does not list for
the context is not run.

``raise_types``: plan types whose answers add 2 to their transition's count instead of 1 (a
confirmation, a correction or a miss's answer): ``"a|b"``, ``""``, or ``"loop"`` (default): under
``coela`` "go grasp target" and "transport" (CoELA's ``hit`` and ``miss``, ``MECHANICS.md`` 1.5).

``wait_types``: plan types the cache never runs from a lookup: when its best candidate is one of
them the decision is a miss (``"a|b"``, ``""``, or ``"loop"``, default: under ``coherent`` every
type ending in ``_instruction``, which COHERENT leaves to the LLM unless the oracle's chain
serves the decision, ``MECHANICS.md`` 3.5).

``context_skip``: plan types that never enter the lookup's context (``"a|b"``, ``""``, or
``"loop"``, default: ``wait`` under ``combo`` and ``coherent``, which key their lookups on the
last non-wait action, ``MECHANICS.md`` 2.5 step 2, 3.5 step 3).

``idle_types``: plan types that do nothing, which count as waiting under ``all_wait="every"``
(``"a|b"``, ``""``, or ``"loop"``, default: ``wait`` under ``combo``).

Decision: a kept answer (``apply="next"``) runs first, if still executable. Otherwise the policy
predicts from the agent's context and the pending decision's state. A prediction is a hit and
runs at once: right if it serves the pending decision, else a wrong plan that runs for real
(duration drawn from the trace's durations of its type). No prediction is a miss (above).

When a background answer arrives:

* confirmation: the answer is among the plans the agent executed since the query was issued;
  the policy raises the entry's ``C`` and the type's ``N_conf``;
* correction: otherwise; the policy adds or raises the answer's entry and widens its ranges,
  and lowers the entry of the plan that was running at the query (``lower="drop"``). The answer runs (``apply``)
  if the agent is still on the queried decision and not running it (textbook: only in place of
  a wrong plan), or, with ``stale="run"``, if it is executable at the agent's current decision;
* an answer a waiting miss receives about its own decision is that miss's answer: inserted
  once, neither a confirmation nor a correction, and run (if the oracle woke the agent before
  it arrived, only inserted).

Re-decisions. A wrong plan changes nothing in the model (the task state stays the pending
decision's reference state), so the decision after it sees the same inputs that produced it.
By default the context stays the agent's last reference plans (``context="reference"``: a wrong
plan, like a failed one, is not part of the plan history; ``"executed"`` appends it as the
paper's TDW-MAT agent does) and a plan type that already ran wrong for the pending decision is
not predicted (or drawn by a random miss) again for it (``retry_wrong=False``). With every
candidate used up, a miss.

Suppression (``periodic``): after a confirmation of the running plan no further query is sent
until that plan ends (``confirm_suppression``); after a correction about a decision none is
sent until that decision is done (``correction_suppression``).

Ablations: ``updates=False`` freezes the cache (no insert, confirmation or correction);
``replacement=False`` never runs a background answer; with both off no background query is sent
(the paper's static cache).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from cachesim.bounded import memo
from cachesim.engine.layout import (
    ACTIVE,
    BLOCKED,
    DONE,
    K_ANSWER,
    K_MISS,
    K_RIGHT,
    K_WRONG,
    MODEL_ORACLE,
    MODEL_OWN,
    MODEL_TARGET,
    WAIT_AGENT,
    WAIT_WORLD,
    A,
    C,
    E,
    Q,
    S,
)
from cachesim.engine.loop import (
    P_confirm,
    P_context,
    P_correct,
    P_executed,
    P_insert,
    P_predict,
    count,
    executed_since,
    idle,
    interrupt,
    log_decision,
    mute_ticks,
    park,
    query,
    random_type,
    run_served,
    run_wrong,
    serves,
    step_now,
    stop,
    tick,
    unblock,
    unmute_ticks,
    wait_for,
    wake,
)
from cachesim.episode_data import EP_BUDGET, EP_LOOP, EP_MEDIAN_DUR, R
from cachesim.errors import ConfigError
from cachesim.policies.base import (
    RELAX_BY_COUNT,
    RELAX_FAST_RATE1,
    RELAX_FROZEN,
    RELAX_NO_RANGES,
    RELAX_REPEAT,
)
from cachesim.strategies.base import STRATEGIES, check_loop_knobs, pack_loop_knobs
from cachesim.trace.schema import LOOP_MODELS

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

MISS_Q, BACKGROUND = 1, 2
CONTEXTS = ("reference", "executed")
LOOPS = ("trace",) + LOOP_MODELS
FALLBACKS = ("none", "unfiltered")
MISSES = ("block", "random", "wait")
UPDATERS = ("periodic", "back_to_back", "at_decision")
STALES = ("drop", "run")
APPLIES = ("replace", "next")
REQUERIES = ("after_plan", "alternate", "always")
ORACLES = ("none", "chains")
ALL_WAITS = ("first", "every")
LOWERS = ("drop", "never", "floor1")
RANGES = ("filter", "ignore")
RANKINGS = ("policy", "count")
IMPORTANCES = ("live", "frozen")
FASTS = ("none", "rate1")
CONTEXT_FAILEDS = ("keep", "skip")
MISS_BLOCK, MISS_RANDOM, MISS_WAIT = range(3)
UPD_PERIODIC, UPD_BACK_TO_BACK, UPD_AT_DECISION = range(3)
STALE_DROP, STALE_RUN = range(2)
APPLY_REPLACE, APPLY_NEXT = range(2)
REQ_AFTER_PLAN, REQ_ALTERNATE, REQ_ALWAYS = range(3)
ORACLE_NONE, ORACLE_CHAINS = range(2)
ALLWAIT_FIRST, ALLWAIT_EVERY = range(2)
LOWER_DROP, LOWER_NEVER, LOWER_FLOOR1 = range(3)
RANGES_FILTER, RANGES_IGNORE = range(2)
RANK_POLICY, RANK_COUNT = range(2)
IMP_LIVE, IMP_FROZEN = range(2)
FAST_NONE, FAST_RATE1 = range(2)
CTXF_KEEP, CTXF_SKIP = range(2)
LOOP_KNOBS = ("fallback", "miss", "updater", "stale", "apply", "requery", "oracle", "all_wait", "lower", "ranges",
              "ranking", "importance", "fast", "context_failed")
LOOP_DEFAULTS: dict[str, tuple[str, ...]] = {
    "textbook": ("none", "block", "periodic", "drop", "replace", "after_plan", "none", "first", "drop", "filter",
                 "policy", "live", "none", "keep"),
    "coela": ("unfiltered", "random", "back_to_back", "run", "replace", "after_plan", "none", "first", "floor1",
              "filter", "count", "live", "none", "keep"),
    "combo": ("none", "wait", "at_decision", "run", "next", "alternate", "none", "every", "never", "ignore",
              "policy", "frozen", "rate1", "skip"),
    "coherent": ("unfiltered", "wait", "back_to_back", "run", "next", "always", "chains", "first", "never",
                 "filter", "policy", "live", "rate1", "keep"),
}
"""Each loop model's values of :data:`LOOP_KNOBS` (``docs/model.md``, Loop models)."""
_CHOICES = (FALLBACKS, MISSES, UPDATERS, STALES, APPLIES, REQUERIES, ORACLES, ALL_WAITS, LOWERS, RANGES, RANKINGS,
            IMPORTANCES, FASTS, CONTEXT_FAILEDS)
N_M = len(LOOP_KNOBS)
(K_UPDATES, K_REPLACEMENT, K_PERIOD, K_CONFIRM_SUPP, K_CORRECT_SUPP, K_REUSE, K_EXECUTED_CTX,
 K_EXCLUDE, K_MODES) = range(9)
"""``ski[K_MODES + i]``: the value of ``LOOP_KNOBS[i]`` (-1: the episode's loop model's), then
``ski[K_MODES + N_M + N_M * m + i]``: loop model ``m``'s."""
(M_FALLBACK, M_MISS, M_UPDATER, M_STALE, M_APPLY, M_REQUERY, M_ORACLE, M_ALL_WAIT, M_LOWER, M_RANGES,
 M_RANKING, M_IMPORTANCE, M_FAST, M_CONTEXT_FAILED) = range(14)
K_CHAIN_MAX = K_MODES + N_M * (1 + len(LOOP_MODELS))
F_PERIOD_FACTOR = 0
ORACLE_Q = 3
(O_ANSWERS, O_QUERY, O_HOLDER, O_CHAIN_LO, O_CHAIN_HI, N_O) = range(6)
"""The oracle's state ``o[...]``: answers so far, the query in flight, the agent holding the latest
instruction and its chain of rows ``[lo, hi)``."""
UNBOUNDED = 1 << 40

CacheData = namedtuple("CacheData", ["next_oracle", "types", "failed"])
"""``next_oracle[row]``: the agent's first decision at or after ``row`` with an oracle call (its
``row_end`` if none); ``types[T_FIRST]``: the plan type id of the ``first`` knob, or -1;
``types[T_FAST]``, ``types[T_RAISE]``, ``types[T_WAIT]``, ``types[T_CONTEXT_SKIP]``,
``types[T_IDLE]``: the bit masks of the plan types of ``fast_types``, ``raise_types``,
``wait_types``, ``context_skip`` and ``idle_types``; ``failed[row]``: 1 if the row's recorded
plan ended ``failed``."""
T_FIRST, T_FAST, T_RAISE, T_WAIT, T_CONTEXT_SKIP, T_IDLE = range(6)
FIRST_BY_LOOP: dict[str, tuple[str, ...]] = {"coela": ("put into container",)}
"""The ``first`` plan types of each loop model that has some, the first of them the trace has: CoELA's
"put first" (``MECHANICS.md`` 1.5, ``access()``)."""
FAST_TYPES_BY_LOOP: dict[str, tuple[str, ...]] = {
    "combo": ("place_on_plate", "place_in_puzzle_A", "pick_from_private_region_my_next",
              "pick_from_cutting_board_my_next_ready", "pick_from_cutting_board_my_next_to_cut")}
"""The ``fast_types`` of each loop model that has some (those the trace has): COMBO's fast
tracks of place-on-plate and place-in-puzzle candidates, and on TDW-COOK of a "my next" pick
(``MECHANICS.md`` 2.5)."""
RAISE_TYPES_BY_LOOP: dict[str, tuple[str, ...]] = {"coela": ("go grasp target", "transport")}
"""The ``raise_types`` of each loop model that has some: CoELA's ``hit`` and ``miss`` add 2 to a
transition into "go grasp target" or "transport", 1 to any other (``MECHANICS.md`` 1.5)."""
RAISE = 2
"""What an answer of a ``raise_types`` type adds to its transition's count."""
WAIT_TYPES_BY_LOOP: dict[str, tuple[str, ...]] = {"coherent": ("*_instruction",)}
"""The ``wait_types`` of each loop model that has some (``*x``: every type of the trace ending in
``x``): COHERENT waits for the LLM when its best bigram is an ``_instruction`` type and no
oracle chain serves the decision (``MECHANICS.md`` 3.5, selection step 7)."""
IDLE_TYPES_BY_LOOP: dict[str, tuple[str, ...]] = {"combo": ("wait",)}
"""The ``idle_types`` of each loop model that has some: COMBO's ``wait`` action, which counts
toward its all-wait sleep (``MECHANICS.md`` 2.5, outer loop)."""
CONTEXT_SKIP_BY_LOOP: dict[str, tuple[str, ...]] = {"combo": ("wait",), "coherent": ("wait",)}
"""The ``context_skip`` of each loop model that has some: COMBO keys its lookup on the last
non-failed non-wait action, COHERENT on the last non-wait one (``MECHANICS.md`` 2.5 step 2,
3.5 step 3)."""
CacheState = namedtuple("CacheState", ["s", "m", "o"])
"""Per agent ``s[a, ...]``: the columns below; ``m[M_*]``: the job's resolved loop knobs; ``o``:
the oracle's state."""
(X_CTX_USED, X_INFLIGHT, X_CONFIRMED, X_CORRECTED_ROW, X_MISS_CTX, X_FORCED, X_TRIED_ROW, X_TRIED, X_PERIOD,
 X_KEPT, X_SUPPRESS, X_HELD, X_IDLE_HELD, N_X) = range(14)
"""``X_FORCED``: a plan to run at the agent's next decision without deciding (after an undo, or an
all-wait hold); ``X_KEPT``: an answer kept for the next decision (``apply="next"``);
``X_SUPPRESS``: no back-to-back query until the next decision; ``X_HELD``: held by the all-wait
rule; ``X_IDLE_HELD``: held in an idle plan by the all-wait rule."""


@STRATEGIES.register("agenticcache")
@dataclass(frozen=True)
class AgenticCacheStrategyConfig:
    name: ClassVar[str] = "agenticcache"
    kernel: ClassVar[str] = __name__
    uses_policy: ClassVar[bool] = True
    default_policy: ClassVar[str | None] = "agenticcache"
    structural: ClassVar[tuple[str, ...]] = ("loop", "first", "fast_types", "raise_types", "wait_types",
                                             "context_skip", "idle_types")
    """The knobs :func:`prepare` reads: configurations that differ in the others share its arrays
    on an episode (prepared once) and a kernel call from the start."""
    updates: bool = True
    replacement: bool = True
    query_period: int | None = None
    period_factor: float = 2.0
    confirm_suppression: bool = True
    correction_suppression: bool = True
    reuse_inflight: bool = True
    context: str = "reference"
    retry_wrong: bool = False
    loop: str = "trace"
    fallback: str = "loop"
    miss: str = "loop"
    updater: str = "loop"
    stale: str = "loop"
    apply: str = "loop"
    requery: str = "loop"
    oracle: str = "loop"
    all_wait: str = "loop"
    lower: str = "loop"
    ranges: str = "loop"
    ranking: str = "loop"
    importance: str = "loop"
    fast: str = "loop"
    context_failed: str = "loop"
    chain_max: int = 5
    first: str = "loop"
    fast_types: str = "loop"
    raise_types: str = "loop"
    wait_types: str = "loop"
    context_skip: str = "loop"
    idle_types: str = "loop"

    def __post_init__(self) -> None:
        if self.context not in CONTEXTS:
            raise ConfigError(f"agenticcache strategy: context must be one of {CONTEXTS}; got {self.context!r}")
        if self.query_period is not None and self.query_period < 1:
            raise ConfigError(f"agenticcache strategy: query_period must be >= 1 step or None; got {self.query_period!r}")
        if not self.period_factor > 0:
            raise ConfigError(f"agenticcache strategy: period_factor must be > 0; got {self.period_factor!r}")
        check_loop_knobs("agenticcache strategy", self, LOOPS, LOOP_KNOBS, _CHOICES)
        if self.chain_max < 1:
            raise ConfigError(f"agenticcache strategy: chain_max must be >= 1; got {self.chain_max!r}")


def prepare(data, cfg):
    loop = data.info.loop if cfg.loop == "trace" else cfg.loop
    names = FIRST_BY_LOOP.get(loop, ()) if cfg.first == "loop" else (cfg.first,)
    name = next((n for n in names if n in data.info.plan_types), names[0] if names else "")
    if name and cfg.first != "loop" and name not in data.info.plan_types:
        raise ConfigError(f"agenticcache strategy: first={name!r} is not a plan type of episode "
                          f"{data.info.episode_id!r} ({', '.join(data.info.plan_types)})")
    first = data.info.plan_types.index(name) if name in data.info.plan_types else -1
    fast = _type_mask(data, "fast_types", cfg.fast_types, FAST_TYPES_BY_LOOP.get(loop, ()))
    raised = _type_mask(data, "raise_types", cfg.raise_types, RAISE_TYPES_BY_LOOP.get(loop, ()))
    waits = _type_mask(data, "wait_types", cfg.wait_types, WAIT_TYPES_BY_LOOP.get(loop, ()))
    skip = _type_mask(data, "context_skip", cfg.context_skip, CONTEXT_SKIP_BY_LOOP.get(loop, ()))
    idle_mask = _type_mask(data, "idle_types", cfg.idle_types, IDLE_TYPES_BY_LOOP.get(loop, ()))
    nxt = np.zeros(data.n_rows, dtype=np.int64)
    for lo, hi in zip(data.agent_lo, data.agent_hi, strict=True):
        k = hi
        for r in range(hi - 1, lo - 1, -1):
            if data.oracle and data.oracle[r][0]:
                k = r
            nxt[r] = k
    failed = np.array(data.failed or [False] * data.n_rows, dtype=np.int64)
    return CacheData(nxt, np.array([first, fast, raised, waits, skip, idle_mask], dtype=np.int64), failed)


def _type_mask(data, knob: str, value: str, by_loop: tuple[str, ...]) -> int:
    """The bit mask of the plan types a type-list knob names (``"a|b"``; ``"loop"``: the loop
    model's, those the trace has, ``*x`` every type ending in ``x``)."""
    types = data.info.plan_types
    if value == "loop":
        names = [n for p in by_loop for n in types if (n.endswith(p[1:]) if p.startswith("*") else n == p)]
    else:
        names = [n for n in value.split("|") if n]
        unknown = [n for n in names if n not in types]
        if unknown:
            raise ConfigError(f"agenticcache strategy: {knob} names {', '.join(map(repr, unknown))}, not plan "
                              f"types of episode {data.info.episode_id!r} ({', '.join(types)})")
    mask = 0
    for n in names:
        mask |= 1 << types.index(n)
    return mask


def canonical(cfg: AgenticCacheStrategyConfig) -> AgenticCacheStrategyConfig:
    """``cfg`` with the knobs that change nothing under its others at their defaults (without
    updates or replacement no query is ever periodic, so the period is unused): lanes equal
    after it replay once (:func:`cachesim.engine.run.replay_episodes`)."""
    if _updating_cfg(cfg):
        return cfg
    return replace(cfg, query_period=None, period_factor=AgenticCacheStrategyConfig.period_factor)


def episode_canonical(cfg: AgenticCacheStrategyConfig, data) -> AgenticCacheStrategyConfig:
    """:func:`canonical` of ``cfg`` as it replays episode ``data``: the updater's period in steps
    (``query_period``) where it is periodic on this episode, resolved from ``period_factor`` and
    the episode's median plan duration exactly as :func:`_period` resolves it; no period where
    the updater is not periodic there (the trace's loop model queries back to back, or at its
    decisions). Configurations equal after it replay this episode once: on episodes whose plans
    last a step, ten period factors from 0.5 to 5 are five periods."""
    loop = data.info.loop if cfg.loop == "trace" else cfg.loop
    return memo(_EPISODE_CANONICAL, (cfg, loop, data.median_dur), lambda: _episode_canonical(cfg, loop, data.median_dur),
                _EPISODE_CANONICAL_KEPT)


_EPISODE_CANONICAL: dict = {}
_EPISODE_CANONICAL_KEPT = 4096
"""Kept :func:`episode_canonical` forms: they depend on the episode only through its loop model
and median plan duration, so a sweep resolves each configuration once per such pair rather than
validating a new copy on every episode."""


def _episode_canonical(cfg: AgenticCacheStrategyConfig, loop: str, md: float) -> AgenticCacheStrategyConfig:
    cfg = canonical(cfg)
    if not _updating_cfg(cfg):
        return cfg
    updater = cfg.updater if cfg.updater != "loop" else LOOP_DEFAULTS[loop][LOOP_KNOBS.index("updater")]
    if updater != "periodic":
        return replace(cfg, query_period=None, period_factor=AgenticCacheStrategyConfig.period_factor)
    period = cfg.query_period
    if period is None:
        period = max(1, round(cfg.period_factor * md)) if md > 0 else 1
    return replace(cfg, query_period=period, period_factor=AgenticCacheStrategyConfig.period_factor)


def _updating_cfg(cfg: AgenticCacheStrategyConfig) -> bool:
    return cfg.updates or cfg.replacement


def pack(cfg: AgenticCacheStrategyConfig) -> tuple[np.ndarray, np.ndarray]:
    ki = np.array([cfg.updates, cfg.replacement, -1 if cfg.query_period is None else cfg.query_period,
                   cfg.confirm_suppression, cfg.correction_suppression, cfg.reuse_inflight,
                   cfg.context == "executed", not cfg.retry_wrong,
                   *pack_loop_knobs(cfg, LOOP_KNOBS, _CHOICES, LOOP_DEFAULTS), cfg.chain_max], dtype=np.int64)
    return ki, np.array([cfg.period_factor], dtype=np.float64)


def alloc(sd, ski, skf, n_agents):
    s = np.zeros((n_agents, N_X), dtype=np.int64)
    for a in range(n_agents):
        s[a, X_INFLIGHT] = -1
        s[a, X_CORRECTED_ROW] = -1
        s[a, X_FORCED] = -1
        s[a, X_TRIED_ROW] = -1
        s[a, X_KEPT] = -1
    o = np.zeros(N_O, dtype=np.int64)
    o[O_QUERY] = -1
    o[O_HOLDER] = -1
    return CacheState(s, np.zeros(N_M, dtype=np.int64), o)


def _period(j):
    if j.ski[K_PERIOD] >= 1:
        return j.ski[K_PERIOD]
    md = j.ep.F[EP_MEDIAN_DUR]
    if md > 0:
        p = np.int64(round(j.skf[F_PERIOD_FACTOR] * md))
        return p if p > 1 else 1
    return 1


def _updating(j):
    return j.ski[K_UPDATES] or j.ski[K_REPLACEMENT]


def begin(j):
    m = j.ss.m
    for i in range(N_M):
        v = j.ski[K_MODES + i]
        m[i] = v if v >= 0 else j.ski[K_MODES + N_M + N_M * j.ep.I[EP_LOOP] + i]
    if m[M_ORACLE] == ORACLE_CHAINS:
        j.S[S.BUDGET] = UNBOUNDED
        _ask_oracle(j)
    if not _updating(j) or m[M_UPDATER] != UPD_PERIODIC:
        return
    p = _period(j)
    for a in range(j.A.shape[0]):
        j.ss.s[a, X_PERIOD] = p
        tick(j, a, p)


def _executable(j, r, t):
    return (j.ep.R[r, R.AVAIL] >> t) & 1


def _run(j, a, ctx, t):
    _run_row(j, a, ctx, t, serves(j, a, t))


def _run_row(j, a, ctx, t, row):
    """Run plan type ``t`` (from context ``ctx``), which serves reference decision ``row``
    (:func:`~cachesim.engine.loop.serves`; -1: a wrong plan)."""
    j.ss.s[a, X_CTX_USED] = ctx
    j.ss.s[a, X_CONFIRMED] = 0
    unmute_ticks(j, a)
    r = j.A[a, A.PENDING]
    keyed = not (j.sd.types[T_CONTEXT_SKIP] >> t) & 1
    if row >= 0:
        if keyed and not (j.ss.m[M_CONTEXT_FAILED] == CTXF_SKIP and j.sd.failed[row]):
            P_executed(j.ps, j.pd, j.pki, a, t)
        run_served(j, a, row)
    else:
        if j.ski[K_EXECUTED_CTX] and keyed:
            P_executed(j.ps, j.pd, j.pki, a, t)
        if j.ss.s[a, X_TRIED_ROW] != r:
            j.ss.s[a, X_TRIED_ROW] = r
            j.ss.s[a, X_TRIED] = 0
        j.ss.s[a, X_TRIED] |= np.int64(1) << t
        run_wrong(j, a, t, -1)


def _idle_check(j, a):
    """After ``a`` decided (and sent its query, if any): the all-wait sleep over idle plans, when
    ``a``'s new plan is one."""
    if j.ss.m[M_ALL_WAIT] != ALLWAIT_EVERY or j.A[a, A.STATUS] != ACTIVE:
        return
    t = j.A[a, A.PTYPE]
    if t != -1 and (j.sd.types[T_IDLE] >> t) & 1 and j.A[a, A.PSTART] == step_now(j):
        _idle_pause(j)


def _idle_pause(j):
    """COMBO's all-wait sleep over idle plans (``all_wait="every"``): when every agent waits, for
    its query or in an idle plan started at this step, and some query is in flight, the agents
    in idle plans are held (their plans resume when the last query in flight has answered, for
    the all-wait step)."""
    now = step_now(j)
    ss = j.ss
    flying = False
    for b in range(j.A.shape[0]):
        st = j.A[b, A.STATUS]
        if st == DONE:
            continue
        if ss.s[b, X_INFLIGHT] != -1 or (st == BLOCKED and j.A[b, A.BLOCK_Q] >= 0):
            flying = True
        if st == BLOCKED:
            continue
        t = j.A[b, A.PTYPE]
        if t == -1 or not (j.sd.types[T_IDLE] >> t) & 1 or j.A[b, A.PSTART] != now:
            return
    if not flying:
        return
    for b in range(j.A.shape[0]):
        if j.A[b, A.STATUS] == ACTIVE:
            ss.s[b, X_IDLE_HELD] = 1
            park(j, b)


def _others_wait(j, a):
    """Whether an agent other than ``a`` still waits for an answer in an all-wait pause: for the
    query it waits on, or held in an idle plan with its query in flight."""
    for b in range(j.A.shape[0]):
        if b != a and ((j.A[b, A.STATUS] == BLOCKED and j.A[b, A.BLOCK_Q] >= 0)
                       or (j.ss.s[b, X_IDLE_HELD] and j.ss.s[b, X_INFLIGHT] != -1)):
            return True
    return False


def _holding(j):
    """Whether an all-wait pause holds some agent. Its last query may be that of an agent whose
    hold ended early (its idle plan ended in the pause, and it went on or finished)."""
    for b in range(j.A.shape[0]):
        if j.ss.s[b, X_HELD] or j.ss.s[b, X_IDLE_HELD]:
            return True
    return False


def _release(j):
    """End an all-wait pause: the held agents decide after the all-wait step, the agents held in
    idle plans take it in them."""
    for b in range(j.A.shape[0]):
        if j.ss.s[b, X_HELD] or j.ss.s[b, X_IDLE_HELD]:
            _resume(j, b, 1)


def _resume(j, b, after):
    """End ``b``'s wait: held in an idle plan, it goes on with the plan; otherwise (an all-wait
    hold ends, if any) it decides ``after`` steps from the next step boundary."""
    if j.ss.s[b, X_IDLE_HELD]:
        j.ss.s[b, X_IDLE_HELD] = 0
        unblock(j, b)
    else:
        j.ss.s[b, X_HELD] = 0
        wake(j, b, after)


def _background(j, a):
    """Send agent ``a``'s background query about its pending decision."""
    running = j.A[a, A.PTYPE]
    ctx = j.ss.s[a, X_CTX_USED] if running != -1 else P_context(j.ps, a)
    n = j.A[a, A.N_EXEC]
    pos = n - 1 if running != -1 else n
    j.ss.s[a, X_INFLIGHT] = query(j, a, j.A[a, A.PENDING], 0, _model(j), BACKGROUND, ctx, running, pos)


def _model(j):
    """What an agent's own query asks: the row's calls, or with an oracle only the agent's part."""
    return MODEL_OWN if j.ss.m[M_ORACLE] == ORACLE_CHAINS else MODEL_TARGET


def _ask_oracle(j):
    """Send the oracle's next query, about the agent whose next oracle-planned decision (after
    the chain it holds, if any) comes first in the reference (ties: the lower agent index); an
    agent with decisions left but none oracle-planned is asked about its pending one."""
    best = -1
    best_row = -1
    o = j.ss.o
    for a in range(j.A.shape[0]):
        if j.A[a, A.STATUS] == DONE:
            continue
        r = j.A[a, A.PENDING]
        if o[O_HOLDER] == a and o[O_CHAIN_HI] > r:
            r = o[O_CHAIN_HI]
        end = j.A[a, A.ROW_END]
        if r >= end:
            continue
        nxt = j.sd.next_oracle[r]
        cand = nxt if nxt < end else r
        if best == -1 or j.ep.R[cand, R.START] < j.ep.R[best_row, R.START]:
            best = a
            best_row = cand
    if best == -1:
        return
    j.ss.o[O_QUERY] = query(j, best, best_row, 0, MODEL_ORACLE, ORACLE_Q, best_row, 0, 0)


def _oracle_answer(j, q):
    o = j.ss.o
    o[O_QUERY] = -1
    o[O_ANSWERS] += 1
    if o[O_ANSWERS] > j.ep.I[EP_BUDGET]:
        stop(j)
        return
    a = j.Q[q, Q.AGENT]
    r0 = j.Q[q, Q.P0]
    hi = r0 + 1
    end = j.A[a, A.ROW_END]
    while (hi < end and hi - r0 < j.ski[K_CHAIN_MAX] and j.ep.R[hi, R.GAP] == 0
           and j.ep.R[hi, R.NEXT_PRODUCTIVE] == hi):
        hi += 1
    o[O_HOLDER] = a
    o[O_CHAIN_LO] = r0
    o[O_CHAIN_HI] = hi
    first = o[O_ANSWERS] == 1
    for b in range(j.A.shape[0]):
        if (b == a or first) and j.A[b, A.STATUS] == BLOCKED:
            _resume(j, b, 0)
    _ask_oracle(j)


def _chain_row(j, a):
    """The row of ``a``'s instruction chain its next plan serves, or -1."""
    o = j.ss.o
    if o[O_HOLDER] != a:
        return -1
    r = j.A[a, A.PENDING]
    lo = o[O_CHAIN_LO]
    if r >= o[O_CHAIN_HI]:
        return -1
    if r >= lo:
        return r
    return serves(j, a, j.ep.R[lo, R.PTYPE]) if lo < j.A[a, A.ROW_END] else -1


def _back_to_back(j, a):
    """With the ``back_to_back`` or ``at_decision`` updater: a new query if ``a`` has none in
    flight and is not suppressed (with an oracle: only the agent holding its latest instruction asks)."""
    if (j.ss.m[M_UPDATER] != UPD_PERIODIC and _updating(j) and j.ss.s[a, X_INFLIGHT] == -1
            and not j.ss.s[a, X_SUPPRESS] and j.A[a, A.STATUS] == ACTIVE
            and j.A[a, A.PENDING] < j.A[a, A.ROW_END]
            and (j.ss.m[M_ORACLE] != ORACLE_CHAINS or j.ss.o[O_HOLDER] == a)):
        _background(j, a)


def on_decision(j, a):
    _decide(j, a)
    _idle_check(j, a)


def _decide(j, a):
    ss = j.ss
    if ss.s[a, X_FORCED] != -1:
        t = ss.s[a, X_FORCED]
        ss.s[a, X_FORCED] = -1
        _run(j, a, P_context(j.ps, a), t)
        return
    r = j.A[a, A.PENDING]
    ctx = P_context(j.ps, a)
    if ss.m[M_ORACLE] == ORACLE_CHAINS:
        if ss.o[O_ANSWERS] == 0:
            park(j, a)
            return
        row = _chain_row(j, a)
        if row >= 0:
            log_decision(j, a, K_RIGHT, j.ep.R[row, R.PTYPE])
            _run(j, a, ctx, j.ep.R[row, R.PTYPE])
            _back_to_back(j, a)
            return
    kept = ss.s[a, X_KEPT]
    if kept != -1:
        ss.s[a, X_KEPT] = -1
        if _executable(j, r, kept):
            log_decision(j, a, K_ANSWER, kept)
            _run(j, a, ctx, kept)
            if ss.m[M_REQUERY] != REQ_ALTERNATE:
                ss.s[a, X_SUPPRESS] = 0
                _back_to_back(j, a)
            return
    ss.s[a, X_SUPPRESS] = 0
    ex = ss.s[a, X_TRIED] if (j.ski[K_EXCLUDE] and ss.s[a, X_TRIED_ROW] == r) else 0
    t = j.sd.types[T_FIRST]
    if t >= 0 and _executable(j, r, t) and not (ex >> t) & 1:
        row = serves(j, a, t)
        log_decision(j, a, K_RIGHT if row >= 0 else K_WRONG, t)
        _run_row(j, a, ctx, t, row)
        _back_to_back(j, a)
        return
    rank = RELAX_BY_COUNT if ss.m[M_RANKING] == RANK_COUNT else 0
    if ss.m[M_IMPORTANCE] == IMP_FROZEN:
        rank |= RELAX_FROZEN
    if ss.m[M_FAST] == FAST_RATE1:
        rank |= RELAX_FAST_RATE1
    relax = RELAX_NO_RANGES if ss.m[M_RANGES] == RANGES_IGNORE else 0
    fast = j.sd.types[T_FAST]
    t = P_predict(j.ps, j.pd, j.pki, j.pkf, j.dr, a, ctx, r, ex, relax | rank, fast)
    if t == -1 and ss.m[M_FALLBACK] and relax == 0:
        t = P_predict(j.ps, j.pd, j.pki, j.pkf, j.dr, a, ctx, r, ex, RELAX_REPEAT | rank, fast)
    if t != -1 and (j.sd.types[T_WAIT] >> t) & 1:
        t = -1
    if t != -1:
        row = serves(j, a, t)
        log_decision(j, a, K_RIGHT if row >= 0 else K_WRONG, t)
        _run_row(j, a, ctx, t, row)
        _back_to_back(j, a)
        return
    miss = ss.m[M_MISS]
    if miss == MISS_RANDOM:
        t = random_type(j, j.ep.R[r, R.AVAIL] & ~ex)
        if t == -1:
            t = random_type(j, j.ep.R[r, R.AVAIL])
        log_decision(j, a, K_MISS, t)
        _run(j, a, ctx, t)
        _back_to_back(j, a)
        return
    log_decision(j, a, K_MISS, -1)
    ss.s[a, X_MISS_CTX] = ctx
    q = ss.s[a, X_INFLIGHT]
    if miss == MISS_WAIT:
        if q != -1:
            wait_for(j, a, q, WAIT_AGENT)
        elif ss.m[M_ORACLE] == ORACLE_CHAINS and ss.o[O_HOLDER] != a:
            park(j, a)
        else:
            ss.s[a, X_INFLIGHT] = query(j, a, r, WAIT_AGENT, _model(j), BACKGROUND, ctx, -1, j.A[a, A.N_EXEC])
        return
    if j.ski[K_REUSE] and q != -1 and j.Q[q, Q.ROW] == r:
        wait_for(j, a, q, WAIT_WORLD)
    else:
        query(j, a, r, WAIT_WORLD, MODEL_TARGET, MISS_Q, 0, 0, 0)


def on_timer(j, a, tag):
    """The periodic updater's tick: a background query every ``period`` steps, unless one is in
    flight or the agent is suppressed or not acting: then the ticks do nothing until its state
    changes (an answer, a plan, a decision)."""
    p = j.ss.s[a, X_PERIOD]
    tick(j, a, step_now(j) + p)
    r = j.A[a, A.PENDING]
    if (j.ss.s[a, X_INFLIGHT] != -1 or j.A[a, A.STATUS] != ACTIVE
            or (j.ski[K_CONFIRM_SUPP] and j.ss.s[a, X_CONFIRMED] and j.A[a, A.PTYPE] != -1)
            or (j.ski[K_CORRECT_SUPP] and j.ss.s[a, X_CORRECTED_ROW] == r)):
        mute_ticks(j, a, p)
        return
    _background(j, a)


def _answer_runs(j, a, row, ans):
    """Whether a correction's answer ``ans`` about ``row`` is to run for agent ``a`` now."""
    if not j.ski[K_REPLACEMENT]:
        return False
    r = j.A[a, A.PENDING]
    if j.ss.m[M_STALE] == STALE_DROP:
        return r == row and j.A[a, A.PTYPE] != -1 and not j.A[a, A.PRIGHT]
    return j.A[a, A.PTYPE] != ans and (r == row or _executable(j, r, ans))


def _apply(j, a, ans):
    """Run the answer ``ans`` in place of the running plan, or keep it for the next decision."""
    if j.ss.m[M_APPLY] == APPLY_NEXT or j.A[a, A.PTYPE] == -1:
        j.ss.s[a, X_KEPT] = ans
        return
    interrupt(j, a)
    count(j, a, C.REPLACEMENTS)
    u = j.eki[E.UNDO]
    if u:
        j.ss.s[a, X_FORCED] = ans
        idle(j, a, u, True)
    else:
        _run(j, a, P_context(j.ps, a), ans)


def on_answer(j, q):
    if j.Q[q, Q.TAG] == ORACLE_Q:
        _oracle_answer(j, q)
        return
    ss = j.ss
    a = j.Q[q, Q.AGENT]
    row = j.Q[q, Q.ROW]
    ans = j.Q[q, Q.ANSWER]
    updates = j.ski[K_UPDATES]
    waited = j.Q[q, Q.BLOCKING] != 0
    unmute_ticks(j, a)
    if j.Q[q, Q.TAG] == BACKGROUND:
        ss.s[a, X_INFLIGHT] = -1
    if j.Q[q, Q.TAG] == MISS_Q or (waited and row == j.A[a, A.PENDING]):
        if updates:
            P_insert(j.ps, j.pd, j.pki, j.pkf, a, ss.s[a, X_MISS_CTX], row, ans, _added(j, ans))
        if waited and not _all_wait(j, a, ans):
            _run(j, a, P_context(j.ps, a), ans)
            if ss.m[M_REQUERY] == REQ_ALWAYS:
                _back_to_back(j, a)
            _idle_check(j, a)
        return
    ctx = j.Q[q, Q.P0]
    running = j.Q[q, Q.P1]
    req = ss.m[M_REQUERY]
    if executed_since(j, a, j.Q[q, Q.P2], ans):
        if updates:
            P_confirm(j.ps, j.pd, j.pki, j.pkf, a, ctx, row, ans, _added(j, ans))
        if j.A[a, A.PENDING] == row and j.A[a, A.PTYPE] == ans:
            ss.s[a, X_CONFIRMED] = 1
        count(j, a, C.CONFIRMATIONS)
        if req == REQ_AFTER_PLAN:
            ss.s[a, X_SUPPRESS] = 1
    else:
        if updates:
            lower = ss.m[M_LOWER]
            P_correct(j.ps, j.pd, j.pki, j.pkf, a, ctx, row, ans, -1 if lower == LOWER_NEVER else running,
                      _added(j, ans), 1 if lower == LOWER_FLOOR1 else 0)
        count(j, a, C.CORRECTIONS)
        if j.A[a, A.PENDING] == row:
            ss.s[a, X_CORRECTED_ROW] = row
        if req == REQ_AFTER_PLAN:
            ss.s[a, X_SUPPRESS] = 1
        if not waited and _answer_runs(j, a, row, ans):
            if req == REQ_ALTERNATE:
                ss.s[a, X_SUPPRESS] = 1
            _apply(j, a, ans)
    held = ss.s[a, X_IDLE_HELD]
    if _holding(j) and not _others_wait(j, a):
        _release(j)
    if held:
        return
    if j.A[a, A.STATUS] == BLOCKED and j.A[a, A.BLOCK_Q] == -1 and not ss.s[a, X_HELD]:
        wake(j, a, 0)
        return
    if waited and j.A[a, A.STATUS] == ACTIVE and j.A[a, A.PTYPE] == -1:
        r = j.A[a, A.PENDING]
        if ss.m[M_STALE] == STALE_RUN and _executable(j, r, ans) and not executed_since(j, a, j.Q[q, Q.P2], ans):
            ss.s[a, X_KEPT] = ans
        if not _all_wait(j, a, -1):
            on_decision(j, a)
        return
    if ss.m[M_UPDATER] == UPD_BACK_TO_BACK:
        _back_to_back(j, a)


def _added(j, t):
    """What an answer of plan type ``t`` adds to its transition's count (``raise_types``)."""
    return RAISE if (j.sd.types[T_RAISE] >> t) & 1 else 1


def _all_wait(j, a, forced):
    """With ``all_wait="every"``, when the answer that woke ``a`` ends a pause in which every
    agent waited: ``a`` waits on (its plan ``forced`` kept) while another agent still waits for a
    query; the last answer releases them all one step later (the all-wait step). Returns whether
    ``a``'s next plan was deferred."""
    ss = j.ss
    if ss.m[M_ALL_WAIT] != ALLWAIT_EVERY or j.S[S.N_ACTIVE] != 1:
        return False
    if forced >= 0:
        ss.s[a, X_FORCED] = forced
    if _others_wait(j, a):
        ss.s[a, X_HELD] = 1
        park(j, a)
        return True
    _release(j)
    idle(j, a, 1, False)
    return True


def on_plan_end(j, a, right):
    if j.ss.s[a, X_IDLE_HELD]:
        # the environment ran on before the all-wait sleep ended (an oracle's answer woke an
        # agent): the idle plan has had its step
        _resume(j, a, 0)

"""``parallel``: query the next plan while the current one runs (prefetch).

When a plan starts, the agent asks the LLM for the plan after it (the reference plan of the next
decision), without waiting. At the next decision the prefetched answer is used at once if it
has arrived and is still valid, or waited for if it is valid but late; a stale prefetch makes
the agent re-plan with a blocking query. When a prefetch is stale is the ``staleness`` rule,
by default the episode's loop model's (``docs/model.md``, Loop models):

* ``state`` (textbook): the task state changed between the two decisions (any of
  ``stale_fields``; default: every metadata field but a clock field named ``step``) or an
  environment event aimed at the agent (or at all agents) happened in between (``events=False``
  ignores events);
* ``membership`` (CoELA, COMBO): the prefetched plan is not executable at the decision; the
  artifact's agents test only that (CoELA also whether it already ran). The prefetch names the
  reference plan of the decision, which is executable there, so in this model it is never stale
  and is taken as right, whatever changed in between (the artifact runs a prefetch computed on
  the previous state if it passes; how often that state made it wrong the traces cannot say);
* ``switch`` (COHERENT): the agent's next decision is not the next turn the oracle gives it
  in the same burst (a prefetched robot plan is used only if the oracle picks the same robot at
  the next step): the decision or the one before it has no oracle call, or a gap lies between
  them. An episode without oracle calls falls back to ``state``.

Every prefetch costs a full call, used or not, so the strategy spends at least the tokens of
``sync``.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cachesim.engine.layout import K_MISS, K_PREFETCH, MODEL_TARGET, WAIT_WORLD, A, C, Q, S
from cachesim.engine.loop import count, log_decision, query, run_reference, wait_for
from cachesim.errors import ConfigError
from cachesim.prefill import STEP_FIELD
from cachesim.strategies.base import STRATEGIES, no_knobs

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

PREFETCH, REPLAN = 1, 2
STALENESS = ("state", "membership", "switch")
LOOP_STALENESS: dict[str, str] = {"textbook": "state", "coela": "membership", "combo": "membership",
                                  "coherent": "switch"}
"""The staleness rule of each loop model (``staleness="loop"``)."""

ParallelData = namedtuple("ParallelData", ["stale"])
ParallelState = namedtuple("ParallelState", ["prefetch"])


@STRATEGIES.register("parallel")
@dataclass(frozen=True)
class ParallelConfig:
    name: ClassVar[str] = "parallel"
    kernel: ClassVar[str] = __name__
    uses_policy: ClassVar[bool] = False
    default_policy: ClassVar[str | None] = None
    stale_fields: tuple[str, ...] | None = None
    events: bool = True
    staleness: str = "loop"

    def __post_init__(self) -> None:
        if self.staleness != "loop" and self.staleness not in STALENESS:
            raise ConfigError(f"parallel strategy: staleness must be 'loop' or one of {STALENESS}; got {self.staleness!r}")


def prepare(data, cfg: ParallelConfig) -> ParallelData:
    """Whether the prefetch for each row is stale (the knobs are structural: they decide this
    array, so configurations replayed together share them)."""
    names = list(data.info.field_names)
    fields = list(cfg.stale_fields) if cfg.stale_fields is not None else [f for f in names if f != STEP_FIELD]
    for f in fields:
        if f not in names:
            raise ConfigError(f"parallel strategy: stale field {f!r} is not recorded (fields: {', '.join(names) or 'none'})")
    rule = cfg.staleness if cfg.staleness != "loop" else LOOP_STALENESS[data.info.loop]
    oracle = np.asarray([o[0] > 0 for o in data.oracle] if data.oracle else [False] * data.n_rows, dtype=bool)
    if rule == "switch" and not oracle.any():
        rule = "state"
    idx = [names.index(f) for f in fields]
    n = data.n_rows
    stale = np.zeros(n, dtype=np.int64)
    if n > 1:
        agent = np.asarray(data.agent_of, dtype=np.int64)
        same = agent[1:] == agent[:-1]
        if rule == "state":
            changed = (data.meta[1:, idx] != data.meta[:-1, idx]).any(axis=1) if idx else np.zeros(n - 1, dtype=bool)
            if cfg.events:
                changed = changed | np.asarray(data.event_after[:-1], dtype=bool)
        elif rule == "membership":
            changed = np.zeros(n - 1, dtype=bool)
        else:
            gap = np.asarray(data.gap[1:], dtype=np.int64) > 0
            changed = ~oracle[1:] | ~oracle[:-1] | gap
        stale[1:] = same & changed
    return ParallelData(stale)


pack = no_knobs


def alloc(sd, ski, skf, n_agents):
    return ParallelState(np.full(n_agents, -1, dtype=np.int64))


def begin(j):
    pass


def _start(j, a):
    run_reference(j, a)
    nxt = j.A[a, A.PENDING] + 1
    if nxt < j.A[a, A.ROW_END]:
        j.ss.prefetch[a] = query(j, a, nxt, 0, MODEL_TARGET, PREFETCH, 0, 0, 0)
    else:
        j.ss.prefetch[a] = -1


def on_decision(j, a):
    r = j.A[a, A.PENDING]
    q = j.ss.prefetch[a]
    j.ss.prefetch[a] = -1
    if q != -1 and j.Q[q, Q.ROW] == r:
        if not j.sd.stale[r]:
            log_decision(j, a, K_PREFETCH, j.Q[q, Q.ANSWER])
            if j.Q[q, Q.ARRIVE_US] <= j.S[S.NOW]:
                _start(j, a)
            else:
                count(j, a, C.PREFETCH_LATE)
                wait_for(j, a, q, WAIT_WORLD)
            return
        count(j, a, C.PREFETCH_STALE)
    log_decision(j, a, K_MISS, -1)
    query(j, a, r, 1, MODEL_TARGET, REPLAN, 0, 0, 0)


def on_answer(j, q):
    if j.Q[q, Q.BLOCKING]:
        _start(j, j.Q[q, Q.AGENT])


def on_timer(j, a, tag):
    pass


def on_plan_end(j, a, right):
    pass

"""``sync``: wait for the planner LLM at every decision (the recorded run's own planner).

A decision whose reference has no recorded LLM call (the planner decided without one) runs
without waiting, so that on an unmodified trace the strategy spends exactly the trace's tokens.

``serial_calls`` (default on): the episode's calls are served one at a time, in the order they
are issued, as the artifact's synchronous loops make them (one process asks each agent's planner
in turn: TDW-MAT agent 0 then agent 1, COOK/GAME every agent of a joint step, BEHAVIOR-1K the
oracle then the chosen robot). With the ``recorded`` delay model a replay then takes exactly the
wall clock the trace records. Off, agents that decide at the same step wait side by side (the
first engine's rule, 34-64 % faster than the traces on COOK/GAME).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cachesim.engine.layout import K_FREE, K_MISS, MODEL_TARGET, A, Q
from cachesim.engine.loop import log_decision, query, run_reference
from cachesim.episode_data import R
from cachesim.strategies.base import STRATEGIES, no_knobs

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

SyncData = namedtuple("SyncData", ["unused"])
SyncState = namedtuple("SyncState", ["unused"])


@STRATEGIES.register("sync")
@dataclass(frozen=True)
class SyncConfig:
    """The baseline; ``serial_calls``: see the module docstring."""

    name: ClassVar[str] = "sync"
    kernel: ClassVar[str] = __name__
    uses_policy: ClassVar[bool] = False
    default_policy: ClassVar[str | None] = None
    serial_calls: bool = True


def prepare(data, cfg):
    return SyncData(np.zeros(1, dtype=np.int64))


pack = no_knobs


def alloc(sd, ski, skf, n_agents):
    return SyncState(np.zeros(1, dtype=np.int64))


def begin(j):
    pass


def on_decision(j, a):
    r = j.A[a, A.PENDING]
    if j.ep.R[r, R.N_CALLS] == 0:
        log_decision(j, a, K_FREE, -1)
        run_reference(j, a)
        return
    log_decision(j, a, K_MISS, -1)
    query(j, a, r, 1, MODEL_TARGET, 0, 0, 0, 0)


def on_answer(j, q):
    run_reference(j, j.Q[q, Q.AGENT])


def on_timer(j, a, tag):
    pass


def on_plan_end(j, a, right):
    pass

"""The engine's modelling choices (:class:`EngineConfig`), in a module of their own.

A plain dataclass that imports nothing but :mod:`cachesim.errors` and :mod:`cachesim.argcheck`, so that what only describes
a configuration (``cachesim replay --help``'s choices and defaults, a sweep file's checks) does
not load the engine, whose import compiles or loads numba kernels. :mod:`cachesim.engine`
re-exports both names; code that replays imports them from there.
"""

from __future__ import annotations

from dataclasses import dataclass

from cachesim.argcheck import check_fields
from cachesim.errors import ConfigError

BLOCKING_MODES = ("agent", "world")


@dataclass(frozen=True)
class EngineConfig:
    """Engine-level modelling choices.

    ``blocking``: ``agent`` (only the waiting agent idles; the environment pauses when every
    agent with work left waits on the LLM) or ``world`` (any blocking wait pauses the
    environment for all agents, as the recorded synchronous planner did). ``undo_steps``: steps
    an agent spends undoing after a wrong plan ends or is replaced. ``record_events``: keep the
    per-decision event log and the plan log. ``max_events``: a guard against a strategy that
    never lets time advance. ``skip_unproductive``: a plan the recorded planner did not choose
    (a cache hit, a draft) that is the agent's next productive reference plan, with only
    unproductive decisions before it, serves that decision and skips them, their steps and their
    calls (``docs/model.md``, the imperfect reference); off, it is a wrong plan (the first rule).
    ``reorder``: such a plan that matches neither may serve, out of order, a later productive
    decision of the agent before its next sub-goal (``docs/model.md``, another order); off, it
    is a wrong plan.
    """

    blocking: str = "world"
    undo_steps: int = 0
    record_events: bool = True
    max_events: int = 50_000_000
    skip_unproductive: bool = True
    reorder: bool = True

    def __post_init__(self) -> None:
        check_fields(self, "engine")
        if self.blocking not in BLOCKING_MODES:
            raise ConfigError(f"engine: blocking must be one of {BLOCKING_MODES}; got {self.blocking!r}")
        if self.undo_steps < 0:
            raise ConfigError(f"engine: undo_steps must be >= 0; got {self.undo_steps!r}")

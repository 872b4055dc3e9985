"""The strategy registry and what a strategy is.

A strategy is a frozen config dataclass registered in :data:`STRATEGIES` whose ``kernel`` names
the module holding its replay hooks (usually its own module). The module defines, in plain
Python that numba compiles (see ``docs/plugins.md``):

``prepare(data, cfg)``              per episode, in Python: read-only arrays (a namedtuple) from
                                    :class:`~cachesim.episode_data.EpisodeData` and the
                                    structural knobs; cached per episode and config
``pack(cfg)``                       the numeric knobs as ``(int64 vector, float64 vector)``:
                                    what may differ between lanes replayed together
``alloc(sd, ski, skf, n_agents)``   fresh per-job state (a namedtuple of arrays)
``begin(j)``                        the episode starts (set timers)
``on_decision(j, agent)``           the agent needs a plan for its pending row: log the decision
                                    (``log_decision``), then start a plan (``run_reference`` /
                                    ``run_wrong``) or wait (``query(..., blocking=1, ...)`` /
                                    ``wait_for``)
``on_answer(j, q)``                 a query it issued has arrived
``on_timer(j, agent, tag)``         a timer it set with ``timer`` fired
``on_plan_end(j, agent, right)``    a plan ended (before the next decision)
``canonical(cfg)`` (optional)       ``cfg`` with the knobs that change nothing under its others
                                    reset: lanes equal after it replay once
``episode_canonical(cfg, data)``    (optional) the same for one episode: knobs it makes
                                    irrelevant reset, or resolved to the value they take there
                                    (agenticcache: the updater's period in steps); lanes equal
                                    after it replay that episode once

``j`` is the job (:data:`cachesim.engine.loop.Job`); the actions are the functions of
:mod:`cachesim.engine.loop`. ``uses_policy`` says whether the strategy consults a policy (the
``P_*`` hooks) and ``default_policy`` which one when none is named.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cachesim.errors import ConfigError
from cachesim.registry import Registry
from cachesim.trace.schema import LOOP_MODELS

STRATEGIES: Registry[type] = Registry("strategy")
"""Strategy name -> its config dataclass."""


def no_knobs(cfg: object) -> tuple[np.ndarray, np.ndarray]:
    """``pack`` of a plug-in without numeric knobs."""
    return np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.float64)


def check_loop_knobs(what: str, cfg: Any, loops: tuple[str, ...], knobs: tuple[str, ...],
                     choices: tuple[tuple[str, ...], ...]) -> None:
    """Refuse a ``loop`` not in ``loops`` and a loop knob neither ``"loop"`` nor one of its choices."""
    loop = cfg.loop
    if loop not in loops:
        raise ConfigError(f"{what}: loop must be one of {loops}; got {loop!r}")
    for name, ch in zip(knobs, choices, strict=True):
        v = getattr(cfg, name)
        if v != "loop" and v not in ch:
            raise ConfigError(f"{what}: {name} must be 'loop' or one of {ch}; got {v!r}")


def pack_loop_knobs(cfg: Any, knobs: tuple[str, ...], choices: tuple[tuple[str, ...], ...],
                    defaults: dict[str, tuple[str, ...]]) -> list[int]:
    """A strategy's loop knobs as integers: each knob's choice index (-1: the episode's loop
    model's, when ``loop`` is ``trace`` and the knob ``loop``), then every loop model's row of
    :data:`~cachesim.trace.schema.LOOP_MODELS` order (read by the kernel with the episode's
    ``EP_LOOP``)."""
    loop = cfg.loop
    own = []
    for i, (name, ch) in enumerate(zip(knobs, choices, strict=True)):
        v = getattr(cfg, name)
        if v == "loop" and loop != "trace":
            v = defaults[loop][i]
        own.append(-1 if v == "loop" else ch.index(v))
    return own + [ch.index(defaults[m][i]) for m in LOOP_MODELS for i, ch in enumerate(choices)]

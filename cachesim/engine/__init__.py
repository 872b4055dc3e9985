"""The replay engine: one event loop over arrays (:mod:`.loop`), bound to a strategy, a policy
and a delay model and compiled (:mod:`.link`), run for many configurations of one episode at
once (:mod:`.run`).

Nothing here imports a policy, a strategy or a delay model; their configs name the modules of
their hooks.
"""

from cachesim.engine.layout import KIND_NAMES
from cachesim.engine.run import (
    BLOCKING_MODES,
    EngineConfig,
    JobResult,
    Lane,
    LaneResults,
    LaneSet,
    replay_episodes,
    replay_lanes,
    replay_results,
)

__all__ = ["BLOCKING_MODES", "KIND_NAMES", "EngineConfig", "JobResult", "Lane", "LaneResults", "LaneSet",
           "replay_episodes", "replay_lanes", "replay_results"]

"""Calibrated synthetic episodes: benchmark profiles (task models) and the generator that drives them.

:data:`PROFILES` maps a benchmark name (``tdw-mat``, ``tdw-cook``, ``tdw-game``,
``behavior-1k``) to the factory of its :class:`~cachesim.synth.base.BenchmarkProfile`. Each
profile module registers itself when imported; a user's profile does the same with
``@PROFILES.register("name")``.
"""

from __future__ import annotations

from cachesim.synth import behavior_1k, tdw_cook, tdw_game, tdw_mat  # noqa: F401 - they register themselves
from cachesim.synth.base import PROFILES, BenchmarkProfile

PROFILE_MODULES: tuple[str, ...] = ("tdw_mat", "tdw_cook", "tdw_game", "behavior_1k")


def get_profile(name: str) -> BenchmarkProfile:
    """The profile of benchmark ``name``; an unknown name lists the registered ones."""
    return PROFILES.get(name)()


def benchmark_names() -> list[str]:
    return PROFILES.names()


__all__ = ["PROFILES", "PROFILE_MODULES", "BenchmarkProfile", "benchmark_names", "get_profile"]

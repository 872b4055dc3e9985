"""Calibrated synthetic episodes: benchmark profiles (task models) and the generator that drives them.

:data:`PROFILES` maps a benchmark name (``tdw-mat``, ``tdw-cook``, ``tdw-game``,
``behavior-1k``) to the factory of its :class:`~cachesim.synth.base.BenchmarkProfile`. Each
profile module registers itself when imported; this package imports those that are present.
"""

from __future__ import annotations

import importlib
import importlib.util

from cachesim.synth.base import PROFILES, BenchmarkProfile

PROFILE_MODULES: tuple[str, ...] = ("tdw_mat", "tdw_cook", "tdw_game", "behavior_1k")

for _name in PROFILE_MODULES:
    if importlib.util.find_spec(f"{__name__}.{_name}") is not None:
        importlib.import_module(f"{__name__}.{_name}")


def get_profile(name: str) -> BenchmarkProfile:
    """The profile of benchmark ``name``; an unknown name lists the registered ones."""
    return PROFILES.get(name)()


def benchmark_names() -> list[str]:
    return PROFILES.names()


__all__ = ["PROFILES", "PROFILE_MODULES", "BenchmarkProfile", "benchmark_names", "get_profile"]

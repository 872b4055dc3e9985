"""Bounded memo dicts: derived values kept for repeated calls, the oldest dropped first.

The engine and the sweep keep many small caches (a strategy's canonical form, a lane's statics,
prepared kernel calls, draws, warm starts); each holds at most a fixed number of entries, so a
long session or sweep does not grow without bound.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

V = TypeVar("V")


def remember(cache: dict[Any, V], key: Hashable, value: V, cap: int) -> V:
    """Keep ``value`` under ``key``, first dropping the oldest entry when ``cache`` holds ``cap``;
    returns ``value``."""
    if len(cache) >= cap:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


def memo(cache: dict[Any, V], key: Any, make: Callable[[], V], cap: int) -> V:
    """The value kept under ``key``, or ``make()`` kept there (:func:`remember`). An unhashable
    key (a config holding a list) is computed every time and not kept."""
    try:
        hit = cache.get(key)
    except TypeError:
        return make()
    return hit if hit is not None else remember(cache, key, make(), cap)

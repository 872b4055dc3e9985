"""Name -> plug-in registries for policies, strategies and delay models.

A plug-in is one decorated class (or factory) in one file: ``@POLICIES.register("lru")``.
A duplicate name raises; an unknown name lists the valid ones and suggests the closest.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from cachesim.argcheck import checked_config
from cachesim.errors import ConfigError

T = TypeVar("T")


class Registry(Generic[T]):
    """A named collection of plug-ins of one kind (``kind`` names it in error messages)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}
        self.version = 0
        """Counts changes (spec strings resolved earlier are resolved again after one)."""
        self._types: tuple[int, tuple[type, ...]] | None = None

    def register(self, name: str, *, replace: bool = False) -> Callable[[T], T]:
        """Decorator that adds ``obj`` under ``name``; ``replace=True`` overrides on purpose."""

        def deco(obj: T) -> T:
            self.add(name, obj, replace=replace)
            return obj

        return deco

    def add(self, name: str, obj: T, *, replace: bool = False) -> None:
        if not name or name != name.strip():
            raise ConfigError(f"{self.kind} name must be a non-empty string without surrounding spaces; got {name!r}")
        if name in self._items and not replace:
            raise ConfigError(f"{self.kind} {name!r} is already registered (pass replace=True to override)")
        if isinstance(obj, type):
            # a config dataclass: its fields are checked against their declared types when one is
            # built, so a wrong-typed field is a ConfigError naming it (cachesim.argcheck)
            obj = checked_config(obj, f"{self.kind} {name!r}")
        self._items[name] = obj
        self.version += 1

    def get(self, name: str) -> T:
        try:
            return self._items[name]
        except KeyError:
            close = difflib.get_close_matches(name, list(self._items), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown {self.kind} {name!r}{hint} (known: {', '.join(sorted(self._items)) or 'none'})"
            ) from None

    def names(self) -> list[str]:
        return sorted(self._items)

    def config_types(self) -> tuple[type, ...]:
        """The registered config classes (what a config instance of this kind is one of)."""
        hit = self._types
        if hit is None or hit[0] != self.version:
            hit = self._types = (self.version, tuple(c for c in map(self.get, self.names()) if isinstance(c, type)))
        return hit[1]

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._items)

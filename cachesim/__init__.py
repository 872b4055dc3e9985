"""cachesim: replay recorded embodied-agent episodes through plan caches and LLM delay models.

The names below are imported when first used, not with the package: ``import cachesim`` (and so
``cachesim --version`` and ``--help``) loads neither polars nor numba. The trace layer is
importable at no cost beyond numpy, polars and mcap; nothing here imports matplotlib or
:mod:`analysis`.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from cachesim.errors import CachesimError, ConfigError, TraceError, UnsupportedVersionError
from cachesim.version import __version__

if TYPE_CHECKING:
    from cachesim.replay import Result, replay
    from cachesim.trace import (
        Agent,
        Episode,
        EpisodeInfo,
        FieldSpec,
        TraceWriter,
        read_episode,
        read_episodes,
    )

_LAZY: dict[str, str] = {
    "Result": "cachesim.replay",
    "replay": "cachesim.replay",
    "Agent": "cachesim.trace",
    "Episode": "cachesim.trace",
    "EpisodeInfo": "cachesim.trace",
    "FieldSpec": "cachesim.trace",
    "TraceWriter": "cachesim.trace",
    "read_episode": "cachesim.trace",
    "read_episodes": "cachesim.trace",
}
"""Public name -> the module it comes from."""


class _Package(types.ModuleType):
    """This package's module type: names of :data:`_LAZY` are imported on first access, and
    ``cachesim.replay`` stays the function (as it was when the package imported it eagerly),
    even after the submodule of the same name is imported and the import system sets the
    package's attribute to the module."""

    def __getattr__(self, name: str) -> Any:
        module = _LAZY.get(name)
        if module is None:
            raise AttributeError(f"module 'cachesim' has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        types.ModuleType.__setattr__(self, name, value)
        return value

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "replay" and isinstance(value, types.ModuleType):
            value = value.replay
        super().__setattr__(name, value)

    def __dir__(self) -> list[str]:
        return sorted({*super().__dir__(), *_LAZY})


sys.modules[__name__].__class__ = _Package

__all__ = [
    "Agent",
    "CachesimError",
    "ConfigError",
    "Episode",
    "EpisodeInfo",
    "FieldSpec",
    "Result",
    "TraceError",
    "TraceWriter",
    "UnsupportedVersionError",
    "__version__",
    "read_episode",
    "read_episodes",
    "replay",
]

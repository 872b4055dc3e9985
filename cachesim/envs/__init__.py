"""Recorders that run third-party embodied environments and write their plan streams as v1 traces.

Synthetic traces say what our own task models say; these modules run environments that no one
here wrote, with their own planners, and record every high-level planning decision. Each
environment is an optional extra (``pip install -e '.[envs]'`` in the checkout; cachesim is not on PyPI): nothing here imports it
until a recording starts, so cachesim imports and runs without it.

* :mod:`cachesim.envs.babyai`: the BabyAI levels of ``minigrid`` planned by its ``BabyAIBot``.

A recorder sits beside the synthetic generator: it builds the generator's in-memory episode
(:class:`cachesim.synth.generator.SimEpisode`) and writes it with the same writer, so recorded
and synthetic traces share one clock and message order.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from cachesim.errors import ConfigError

EXTRA = "envs"
INSTALL_HINT = f"pip install -e '.[{EXTRA}]'"
"""How to install the extra, run in the cachesim checkout (cachesim is not on PyPI, so
``cachesim[envs]`` names nothing pip can find)."""


class MissingExtraError(ConfigError):
    """An optional environment package is not installed; the message says how to install it."""


def import_extra(module: str, purpose: str) -> ModuleType:
    """Import ``module`` of an optional environment, or raise :class:`MissingExtraError`."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{purpose} needs the {module.split('.')[0]!r} package, which is not installed "
            f"({exc}); install the optional extra: {INSTALL_HINT} (in the cachesim checkout)"
        ) from None

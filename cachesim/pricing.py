"""Token prices: USD per 1M input and output tokens, per model name.

The defaults are the presets of :mod:`cachesim.llm_models` (the paper's October 2025 table:
gpt-5 1.25/10.00, gpt-5-mini 0.25/2.00, gpt-5-nano 0.05/0.40). A user extends or overrides
them without touching the presets: ``PriceTable.default().with_prices({"my-model": (0.1, 0.4)})``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cachesim.argcheck import expect, expect_path
from cachesim.errors import ConfigError
from cachesim.llm_models import MODELS


@dataclass(frozen=True)
class PriceTable:
    """``prices[model] = (USD per 1M input tokens, USD per 1M output tokens)``."""

    prices: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        expect("prices", self.prices, Mapping, "a mapping of model name -> (USD per 1M input, per 1M output)")

    @classmethod
    def default(cls) -> PriceTable:
        return cls({name: (p.price_in_per_m, p.price_out_per_m) for name, p in sorted(MODELS.items())})

    def with_prices(self, extra: Mapping[str, tuple[float, float]]) -> PriceTable:
        """A copy with ``extra`` added (or replacing entries of the same name)."""
        expect("extra", extra, Mapping, "a mapping of model name -> (USD per 1M input, per 1M output)")
        merged = dict(self.prices)
        for name, pair in extra.items():
            merged[str(name)] = _check_pair(name, pair)
        return PriceTable(merged)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PriceTable:
        """The defaults extended by a JSON file ``{"model": [in_per_m, out_per_m], ...}``."""
        expect_path("path", path)
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"price table {str(path)!r} is unreadable: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"price table {str(path)!r} must be a JSON object of model -> [in, out]; got {type(data).__name__}")
        return cls.default().with_prices(data)

    def cost_usd(self, model: str, input_tokens: int, output_tokens: int) -> float:
        try:
            p_in, p_out = self.prices[model]
        except KeyError:
            raise ConfigError(
                f"no price for model {model!r} (known: {', '.join(sorted(self.prices))}); "
                "add it with PriceTable.with_prices, --prices FILE or --model-file MODEL.toml"
            ) from None
        return (input_tokens * p_in + output_tokens * p_out) / 1e6

    def to_json(self) -> dict[str, Any]:
        return {name: list(pair) for name, pair in sorted(self.prices.items())}


MAX_PRICE = 1e6
"""USD per 1M tokens a price may reach (a typo's bound: today's prices are below 100)."""


def _check_pair(name: Any, pair: Any) -> tuple[float, float]:
    try:
        p_in, p_out = (float(x) for x in pair)
    except (TypeError, ValueError):
        raise ConfigError(f"price of {name!r} must be a pair [in_per_m, out_per_m]; got {pair!r}") from None
    if not (0 <= p_in <= MAX_PRICE and 0 <= p_out <= MAX_PRICE):   # NaN fails every comparison
        raise ConfigError(f"price of {name!r} must be finite, >= 0 and at most {MAX_PRICE:g} USD per 1M tokens; "
                          f"got {pair!r}")
    return (p_in, p_out)

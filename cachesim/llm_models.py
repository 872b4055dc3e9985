"""Presets of the planner LLMs the paper evaluates: latency, token counts, price, plan quality.

One table shared by the synthetic trace generator (which draws recorded calls from it) and the
replay engine's delay models and cost accounting, so the two never disagree.

Sources and assumptions
-----------------------
* Prices (USD per 1M tokens, input/output, October 2025): the AgenticCache paper's cost table,
  as quoted in ``shared/artifact/README.md``: gpt-5 1.25/10.00, gpt-5-mini 0.25/2.00,
  gpt-5-nano 0.05/0.40.
* Latency: the paper measured 9-29 s per LLM call on the TDW tasks (vision-language prompts)
  and 5.2-7.1 s on BEHAVIOR-1K (its Figure 8b fallback latency). We place gpt-5 at the top of
  each range and gpt-5-nano at the bottom, with gpt-5-mini between; the ordering follows the
  models' reasoning depth. The spread is lognormal (right-skewed), with ``sigma`` chosen so that
  the 5th-95th percentile band of the three models together covers the measured range. These
  per-model medians are our assumption, not a measurement.
* Time to first token and time per output token (for the ``ttft+tpot`` delay model) are set so
  that ``ttft + tpot * median output tokens`` equals the median latency above; the split (most
  of the time before the first visible token, as with reasoning models) is an assumption.
* Token counts: CoELA/COMBO-style prompts carry the task description, the agent's history and
  the available plans, a few thousand tokens; outputs include reasoning tokens. Medians are
  assumptions sized to give the paper's ~50 % token saving a realistic base; they are
  lognormal too.
* Plan quality: the probability that a recorded decision is a wasted plan (one that fails or is
  canceled without progress). Smaller models waste more; the values are assumptions that make
  gpt-5-nano's success clearly lower, as the paper reports for smaller models.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cachesim.errors import ConfigError

LATENCY_FAMILIES: tuple[str, ...] = ("tdw", "behavior")
"""``tdw``: TDW-MAT, TDW-COOK, TDW-GAME (vision-language prompts); ``behavior``: BEHAVIOR-1K."""


@dataclass(frozen=True)
class Lognormal:
    """A lognormal distribution by its median and the sigma of its log."""

    median: float
    sigma: float

    @property
    def mu(self) -> float:
        return math.log(self.median)

    @property
    def mean(self) -> float:
        return self.median * math.exp(self.sigma**2 / 2)


@dataclass(frozen=True)
class ModelPreset:
    """Everything cachesim assumes about one planner model."""

    name: str
    price_in_per_m: float
    price_out_per_m: float
    latency: dict[str, Lognormal]
    ttft_s: dict[str, float]
    input_tokens: dict[str, Lognormal]
    output_tokens: Lognormal
    waste_rate: float

    def tpot_s(self, family: str) -> float:
        """Seconds per output token such that ttft + tpot * median tokens = median latency."""
        return (self.latency[family].median - self.ttft_s[family]) / self.output_tokens.median

    def cost_usd(self, input_tokens: float, output_tokens: float) -> float:
        return (input_tokens * self.price_in_per_m + output_tokens * self.price_out_per_m) / 1e6


MODELS: dict[str, ModelPreset] = {
    "gpt-5": ModelPreset(
        name="gpt-5", price_in_per_m=1.25, price_out_per_m=10.00,
        latency={"tdw": Lognormal(22.0, 0.25), "behavior": Lognormal(7.1, 0.20)},
        ttft_s={"tdw": 14.0, "behavior": 4.0},
        input_tokens={"tdw": Lognormal(3200, 0.20), "behavior": Lognormal(2400, 0.20)},
        output_tokens=Lognormal(900, 0.45),
        waste_rate=0.05,
    ),
    "gpt-5-mini": ModelPreset(
        name="gpt-5-mini", price_in_per_m=0.25, price_out_per_m=2.00,
        latency={"tdw": Lognormal(15.0, 0.25), "behavior": Lognormal(6.1, 0.20)},
        ttft_s={"tdw": 9.0, "behavior": 3.4},
        input_tokens={"tdw": Lognormal(3200, 0.20), "behavior": Lognormal(2400, 0.20)},
        output_tokens=Lognormal(700, 0.45),
        waste_rate=0.10,
    ),
    "gpt-5-nano": ModelPreset(
        name="gpt-5-nano", price_in_per_m=0.05, price_out_per_m=0.40,
        latency={"tdw": Lognormal(11.0, 0.25), "behavior": Lognormal(5.2, 0.20)},
        ttft_s={"tdw": 6.0, "behavior": 2.8},
        input_tokens={"tdw": Lognormal(3200, 0.20), "behavior": Lognormal(2400, 0.20)},
        output_tokens=Lognormal(600, 0.50),
        waste_rate=0.18,
    ),
}


def get_model(name: str) -> ModelPreset:
    """The preset of a model by name; an unknown name lists the known ones."""
    try:
        return MODELS[name]
    except KeyError:
        raise ConfigError(f"unknown model {name!r} (known: {', '.join(sorted(MODELS))})") from None


def register_model(preset: ModelPreset, *, replace: bool = False) -> None:
    """Add a user's model preset (for example another provider's prices)."""
    if preset.name in MODELS and not replace:
        raise ConfigError(f"model {preset.name!r} already has a preset (pass replace=True to override)")
    MODELS[preset.name] = preset

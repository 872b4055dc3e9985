"""Presets of the planner LLMs the paper evaluates: latency, token counts, price, plan quality.

One table shared by the synthetic trace generator (which draws recorded calls from it) and the
replay engine's delay models and cost accounting, so the two never disagree.

Sources and assumptions
-----------------------
* Prices (USD per 1M tokens, input/output, October 2025): the AgenticCache paper's cost table,
  as quoted in ``shared/artifact/README.md``: gpt-5 1.25/10.00, gpt-5-mini 0.25/2.00,
  gpt-5-nano 0.05/0.40.
* Latency per call, by latency family (``tdw``: TDW-MAT, TDW-COOK, TDW-GAME; ``behavior``:
  BEHAVIOR-1K): the paper measured 9-29 s per call on the TDW tasks and 5.2-7.1 s on
  BEHAVIOR-1K (its Figure 8b fallback latency); no per-call latency was ever logged
  (``MECHANICS.md`` section 0). Within those ranges each model's median is **fitted** on the
  per-episode wall clock of the measured synchronous baselines (``table2_sync.csv``, divided by
  ``episodes``), given the number of calls and steps the calibrated task models make
  (:mod:`cachesim.synth.calibration` states the fit and what it reaches). The fit puts gpt-5 at
  the top of both ranges; gpt-5-nano, whose calls carry the most output (reasoning) tokens, is
  slower than gpt-5-mini, which is what the table's wall clocks say once the task models fix
  the number of calls (the first version assumed the opposite order, gpt-5 > mini > nano). The spread is lognormal (right-skewed);
  ``sigma`` is an assumption (0.25 on TDW, 0.2 on BEHAVIOR-1K) that keeps the 5th-95th
  percentiles of the three models inside the measured range.
* Time to first token and time per output token (for the ``ttft+tpot`` delay model) are set so
  that ``ttft + tpot * median output tokens`` equals the median latency above; the split (most
  of the time before the first visible token, as with reasoning models) is an assumption.
* Tokens per call, by *prompt family* (the agent framework whose prompt a call carries:
  ``coela`` for TDW-MAT's CoELA agents, ``combo`` for TDW-COOK and TDW-GAME's COMBO agents,
  whose prompt holds an image, ``coherent`` for BEHAVIOR-1K's COHERENT robots and oracle) and
  purpose (``plan``; ``message``, the second call of a CoELA message decision;
  ``oracle``, COHERENT's oracle call): **fitted** on the measured baselines' tokens per episode
  divided by the task models' calls per episode. The input side is one prompt per framework
  (the same for every model); the output side (which counts reasoning tokens) is the model's.
  COOK and GAME share one preset, so the two benchmarks check each other. The artifact sums
  tokens over every log line of a run folder, a few episodes more than it times for COMBO and
  COHERENT (``README.md``), which the fit absorbs. Counts are lognormal (sigma 0.2 input,
  0.45 output, assumed).
* The fitted values (medians; generator 2.0, seed 0, the paper-sized corpus of
  ``cachesim synth --preset paper``), each with the cells it is fitted on:

  ============  ==========================  ==============================================
  model         latency tdw / behavior (s)  output tokens coela / combo / coherent
  ============  ==========================  ==============================================
  gpt-5         27.5 / 6.9                  570 / 780 / 700
  gpt-5-mini    16.0 / 5.2                  200 / 300 / 800
  gpt-5-nano    18.3 / 6.85                 740 / 1970 / 3560
  ============  ==========================  ==============================================

  Input tokens: 700 (coela), 1500 (combo, coherent) for every model. ``tdw`` latency is fitted
  on the wall clocks of TDW-MAT, TDW-COOK and TDW-GAME together (one value per model for the
  three: the spread of the three cells' ratios is what is left within 1.25x); ``behavior`` on
  BEHAVIOR-1K's (gpt-5 and gpt-5-nano at the top of the paper's range: a mean per call of
  7.1 s is its bound; nano a little below gpt-5, which keeps the models' order on BabyAI; gpt-5-nano's wall clock is not reachable within it, see
  :mod:`cachesim.synth.behavior_1k`). Output tokens are fitted on each cell's tokens per call.
* Plan quality: ``waste_rate`` is the probability that a recorded decision is a wasted plan,
  the fallback for a benchmark whose task model has no measure of its own. The calibrated task
  models have one per model (:attr:`cachesim.synth.base.BenchmarkProfile.planner_waste`, fitted
  on each benchmark's measured success rate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from cachesim.errors import ConfigError

LATENCY_FAMILIES: tuple[str, ...] = ("tdw", "behavior")
"""``tdw``: TDW-MAT, TDW-COOK, TDW-GAME (vision-language prompts); ``behavior``: BEHAVIOR-1K."""

PROMPT_FAMILIES: dict[str, str] = {"coela": "tdw", "combo": "tdw", "coherent": "behavior"}
"""Prompt family (agent framework) -> its latency family."""

DEFAULT_PROMPT: dict[str, str] = {"tdw": "combo", "behavior": "coherent"}
"""The prompt family a latency family's token counts default to."""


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
class CallTokens:
    """Token counts of one kind of call: input (the prompt) and output (with reasoning)."""

    input: Lognormal
    output: Lognormal


def _tokens(inp: float, out: float) -> CallTokens:
    return CallTokens(Lognormal(inp, 0.20), Lognormal(out, 0.45))


@dataclass(frozen=True)
class ModelPreset:
    """Everything cachesim assumes about one planner model.

    ``tokens`` maps a prompt family (``coela``, ``combo``, ``coherent``, or a latency family)
    to the planning call's token counts, and ``<family>/<purpose>`` to another purpose's
    (``coela/message``, ``coherent/oracle``); a purpose without an entry counts as a planning
    call."""

    name: str
    price_in_per_m: float
    price_out_per_m: float
    latency: dict[str, Lognormal]
    ttft_s: dict[str, float]
    tokens: dict[str, CallTokens]
    waste_rate: float
    notes: dict[str, str] = field(default_factory=dict)

    def tokens_for(self, family: str) -> Mapping[str, CallTokens]:
        """Token counts by call purpose (``plan``, ``message``, ``oracle``) for a prompt family
        (or a latency family, which means its default prompt family)."""
        family = family if family in self.tokens else DEFAULT_PROMPT.get(family, family)
        if family not in self.tokens:
            raise ConfigError(f"model {self.name!r} has no token counts for {family!r} (known: {', '.join(sorted(self.tokens))})")
        plan = self.tokens[family]
        return {p: self.tokens.get(f"{family}/{p}", plan) for p in ("plan", "message", "oracle")}

    @property
    def input_tokens(self) -> dict[str, Lognormal]:
        """Planning-call input tokens per latency family (its default prompt family)."""
        return {f: self.tokens_for(f)["plan"].input for f in LATENCY_FAMILIES}

    @property
    def output_tokens(self) -> Lognormal:
        """Planning-call output tokens of the ``tdw`` family's default prompt (COMBO)."""
        return self.tokens_for("tdw")["plan"].output

    def tpot_s(self, family: str) -> float:
        """Seconds per output token such that ttft + tpot * median tokens = median latency."""
        return (self.latency[family].median - self.ttft_s[family]) / self.tokens_for(family)["plan"].output.median

    def cost_usd(self, input_tokens: float, output_tokens: float) -> float:
        return (input_tokens * self.price_in_per_m + output_tokens * self.price_out_per_m) / 1e6


MODELS: dict[str, ModelPreset] = {
    "gpt-5": ModelPreset(
        name="gpt-5", price_in_per_m=1.25, price_out_per_m=10.00,
        latency={"tdw": Lognormal(27.5, 0.25), "behavior": Lognormal(6.9, 0.20)},
        ttft_s={"tdw": 17.0, "behavior": 4.0},
        tokens={"coela": _tokens(700, 570), "combo": _tokens(1500, 780), "coherent": _tokens(1500, 700)},
        waste_rate=0.05,
    ),
    "gpt-5-mini": ModelPreset(
        name="gpt-5-mini", price_in_per_m=0.25, price_out_per_m=2.00,
        latency={"tdw": Lognormal(16.0, 0.25), "behavior": Lognormal(5.2, 0.20)},
        ttft_s={"tdw": 9.0, "behavior": 3.0},
        tokens={"coela": _tokens(700, 200), "combo": _tokens(1500, 300), "coherent": _tokens(1500, 800)},
        waste_rate=0.10,
    ),
    "gpt-5-nano": ModelPreset(
        name="gpt-5-nano", price_in_per_m=0.05, price_out_per_m=0.40,
        latency={"tdw": Lognormal(18.3, 0.25), "behavior": Lognormal(6.85, 0.20)},
        ttft_s={"tdw": 8.0, "behavior": 3.0},
        tokens={"coela": _tokens(700, 740), "combo": _tokens(1500, 1970), "coherent": _tokens(1500, 3560)},
        waste_rate=0.18,
    ),
}


PRESET_NAMES: frozenset[str] = frozenset(MODELS)
"""The models the paper measured; a model file (:mod:`cachesim.model_files`) may not take their names."""
_PRESETS: dict[str, ModelPreset] = dict(MODELS)


def is_preset(name: str) -> bool:
    """Whether ``name`` is one of the built-in presets."""
    return name in PRESET_NAMES


def user_models() -> dict[str, ModelPreset]:
    """The models registered in this process beyond (or in place of) the built-in presets, by
    name: what a sweep hands its worker processes and hashes into its trial ids."""
    return {n: p for n, p in sorted(MODELS.items()) if _PRESETS.get(n) is not p}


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

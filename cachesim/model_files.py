"""Planner models described in a TOML file (``--model-file`` of ``replay``, ``sweep``, ``synth``).

The three presets of :mod:`cachesim.llm_models` are the models the paper measured. Another
model (another provider, a local server, a what-if) is one small file, ``docs/models.md``::

    name = "my-model"
    like = "gpt-5-mini"          # token counts (scaled below) and waste_rate come from this preset
    price_in_per_m = 0.40        # USD per 1M input tokens
    price_out_per_m = 1.60       # USD per 1M output tokens
    waste_rate = 0.12            # optional (default: the like-preset's)

    [latency.tdw]                # TDW-MAT, TDW-COOK, TDW-GAME calls: lognormal
    median_s = 12.0
    sigma = 0.25
    ttft_s = 7.0                 # time to first token (the ttft+tpot delay model), < median_s

    [latency.behavior]           # BEHAVIOR-1K (and BabyAI) calls
    median_s = 4.0
    sigma = 0.20
    ttft_s = 2.5

    [tokens]                     # optional
    input_scale = 1.0            # the like-preset's input tokens per call, times this
    output_scale = 0.8           # and its output (reasoning) tokens, times this

Loading a file registers the model under its name (:func:`cachesim.llm_models.register_model`)
for the rest of the process, where every model name is accepted: ``--model``, a sweep's
``target_model``, ``synth --model``, the price table. Nothing in a file is random: the same file,
inputs and seed give the same results. A file may not take a preset's name (the paper's numbers
stay what they are); loading a file again, or another with the same name, replaces the model
loaded before (a process runs one command: the last file named is the model meant).
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cachesim.errors import ConfigError
from cachesim.llm_models import (
    LATENCY_FAMILIES,
    MODELS,
    CallTokens,
    Lognormal,
    ModelPreset,
    is_preset,
    register_model,
)

TOP_KEYS = ("name", "like", "price_in_per_m", "price_out_per_m", "waste_rate", "latency", "tokens")
LATENCY_KEYS = ("median_s", "sigma", "ttft_s")
TOKEN_KEYS = ("input_scale", "output_scale")
REQUIRED = ("name", "like", "price_in_per_m", "price_out_per_m", "latency")


class _File:
    """Checks of one file's values, each error naming the file and the TOML key."""

    def __init__(self, path: str) -> None:
        self.path = path

    def error(self, key: str, what: str) -> ConfigError:
        return ConfigError(f"{self.path}: {key}: {what}")

    def keys(self, table: Mapping[str, Any], known: tuple[str, ...], where: str) -> None:
        for k in table:
            if k not in known:
                raise self.error(f"{where}{k}", f"unknown key (known: {', '.join(known)})")

    def table(self, doc: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
        v = doc[key]
        if not isinstance(v, dict):
            raise self.error(f"{where}{key}", f"expected a table; got {v!r}")
        return v

    def number(self, table: Mapping[str, Any], key: str, where: str, *, positive: bool = False) -> float:
        if key not in table:
            raise self.error(f"{where}{key}", "missing")
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.error(f"{where}{key}", f"expected a number; got {v!r}")
        if v < 0 or (positive and v == 0):
            raise self.error(f"{where}{key}", f"must be {'> 0' if positive else '>= 0'}; got {v!r}")
        return float(v)


def parse_model(doc: Mapping[str, Any], source: str = "<model>") -> ModelPreset:
    """The preset a decoded model file describes; ``source`` names it in errors."""
    f = _File(source)
    f.keys(doc, TOP_KEYS, "")
    for k in REQUIRED:
        if k not in doc:
            raise f.error(k, "missing")
    name = doc["name"]
    if not isinstance(name, str) or not name.strip() or name != name.strip():
        raise f.error("name", f"expected a non-empty name without surrounding spaces; got {name!r}")
    if is_preset(name):
        raise f.error("name", f"{name!r} is a built-in preset; give the model a name of its own")
    like = doc["like"]
    if not isinstance(like, str) or like not in MODELS or not is_preset(like):
        known = ", ".join(sorted(n for n in MODELS if is_preset(n)))
        raise f.error("like", f"expected the name of a built-in preset ({known}); got {like!r}")
    base = MODELS[like]
    p_in = f.number(doc, "price_in_per_m", "")
    p_out = f.number(doc, "price_out_per_m", "")
    waste = f.number(doc, "waste_rate", "") if "waste_rate" in doc else base.waste_rate
    if not waste < 1:
        raise f.error("waste_rate", f"must be in [0, 1); got {waste!r}")

    lat_doc = f.table(doc, "latency", "")
    f.keys(lat_doc, LATENCY_FAMILIES, "latency.")
    latency: dict[str, Lognormal] = {}
    ttft: dict[str, float] = {}
    for fam in LATENCY_FAMILIES:
        if fam not in lat_doc:
            raise f.error(f"latency.{fam}", "missing (every latency family needs median_s, sigma and ttft_s)")
        t = f.table(lat_doc, fam, "latency.")
        where = f"latency.{fam}."
        f.keys(t, LATENCY_KEYS, where)
        median = f.number(t, "median_s", where, positive=True)
        latency[fam] = Lognormal(median, f.number(t, "sigma", where))
        ttft[fam] = f.number(t, "ttft_s", where)
        if not ttft[fam] < median:
            raise f.error(f"{where}ttft_s", f"must be below median_s ({median:g}): the rest is the output "
                                            f"tokens' time; got {ttft[fam]:g}")

    tok_doc = f.table(doc, "tokens", "") if "tokens" in doc else {}
    f.keys(tok_doc, TOKEN_KEYS, "tokens.")
    s_in = f.number(tok_doc, "input_scale", "tokens.", positive=True) if "input_scale" in tok_doc else 1.0
    s_out = f.number(tok_doc, "output_scale", "tokens.", positive=True) if "output_scale" in tok_doc else 1.0
    tokens = {k: CallTokens(Lognormal(c.input.median * s_in, c.input.sigma),
                            Lognormal(c.output.median * s_out, c.output.sigma))
              for k, c in base.tokens.items()}
    return ModelPreset(
        name=name, price_in_per_m=p_in, price_out_per_m=p_out, latency=latency, ttft_s=ttft, tokens=tokens,
        waste_rate=waste,
        notes={"source": f"model file {Path(source).name}", "like": like,
               "tokens": f"{like}'s, input x {s_in:g}, output x {s_out:g}"},
    )


def load_model_file(path: str | os.PathLike[str]) -> ModelPreset:
    """Read and check one model file (not registered: :func:`load_model_files` does that)."""
    p = str(path)
    try:
        with open(p, "rb") as fh:
            doc = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the model file: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return parse_model(doc, p)


def load_model_files(paths: Iterable[str | os.PathLike[str]]) -> list[ModelPreset]:
    """Read every file, then register them all (none if any is bad); two files of one command
    may not name the same model."""
    presets: list[ModelPreset] = []
    seen: dict[str, str] = {}
    for path in paths:
        m = load_model_file(path)
        if m.name in seen:
            raise ConfigError(f"{path}: name: model {m.name!r} is also defined by {seen[m.name]}")
        seen[m.name] = str(path)
        presets.append(m)
    for m in presets:
        register_model(m, replace=True)
    return presets


def preset_json(preset: ModelPreset) -> dict[str, Any]:
    """A preset's numbers as plain JSON values, without its ``notes`` (which name the file): what a
    sweep's trial id hashes for a user's model, so that renaming the file keeps the ids."""
    doc = asdict(preset)
    del doc["notes"]
    return doc

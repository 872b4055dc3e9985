"""Importers: agent logs in, one validated trace per episode out (``cachesim import-log``).

Each format is a reader that turns a source (a run folder, or a log file) into a
:class:`~cachesim.importers.model.Found`: what it is, and per episode the decisions and calls
read, or the error that names the file, line and field it could not understand. Writing, the
latency rule and the overwrite rule are shared (:mod:`cachesim.importers.model`).

Formats (``docs/import.md``):

``agenticcache``  the AgenticCache artifact's baseline run folders of CoELA (TDW-MAT), COMBO
                  (TDW-COOK, TDW-GAME) and COHERENT (BEHAVIOR-1K), detected by their layout.
``decision-log``  a JSONL, CSV or Parquet file, one row per decision, with a TOML mapping
                  (``--map``) that names its columns.
``otel``          OpenTelemetry GenAI spans in OTLP JSON (a collector's file exporter), with
                  optional ``[otel]`` settings in the ``--map`` file.

A layer on the trace layer: imports :mod:`cachesim.trace` and :mod:`cachesim.errors`, never
the engine or analysis.
"""

from __future__ import annotations

import os
from pathlib import Path

from cachesim.errors import ConfigError
from cachesim.importers import agenticcache, decision_log, otel
from cachesim.importers.model import IMPORTER, Found, ImportedEpisode, LatencyRule, write_episode

FORMATS: tuple[str, ...] = ("agenticcache", "decision-log", "otel")
"""Every ``--format`` name; detection tries them in this order."""


def find(source: str | os.PathLike[str], fmt: str | None = None, *,
         seconds_per_step: float | None = None, mapping: str | os.PathLike[str] | None = None) -> list[Found]:
    """Everything importable under ``source``: an OTLP JSON file, a decision-log file (with its
    ``mapping``), a run folder itself, or the run folders below it (a folder that is one is not
    searched further). ``fmt`` restricts the formats tried."""
    if fmt is not None and fmt not in FORMATS:
        raise ConfigError(f"--format must be one of {FORMATS}; got {fmt!r}")
    root = Path(source)
    if not root.exists():
        raise ConfigError(f"{root}: no such file or directory")
    if fmt == "otel" or (fmt is None and root.is_file() and otel.is_otlp(root)):
        return [otel.read_otlp(root, None if mapping is None else Path(mapping), seconds_per_step)]
    if root.is_file() or fmt == "decision-log":
        if mapping is None or root.suffix not in decision_log.SUFFIXES:
            raise ConfigError(f"{root}: a decision log is a {', '.join(decision_log.SUFFIXES)} file read with "
                              "--map MAPPING.toml (docs/import.md)")
        return [decision_log.read_decision_log(root, Path(mapping), seconds_per_step)]
    found: list[Found] = []
    for here, dirs, _ in os.walk(root):
        dirs.sort()
        reader = agenticcache.detect(Path(here))
        if reader is not None:
            found.append(reader(Path(here), seconds_per_step))
            dirs.clear()
    if not found:
        raise ConfigError(f"{root}: no run folder of a known format found (tried {', '.join(FORMATS)}; "
                          "see docs/import.md for the layouts)")
    return found


__all__ = ["FORMATS", "IMPORTER", "Found", "ImportedEpisode", "LatencyRule", "find", "write_episode"]

"""Subcommands of the ``cachesim`` command line, one module each.

Each module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed arguments and returning the exit code. Add a module name and its
one-line help to :data:`COMMANDS` to expose a new subcommand.
"""

from __future__ import annotations

import argparse

COMMANDS: dict[str, str] = {
    "info": "summarise trace files without reading their messages",
    "validate": "check trace files against the format and its rules",
    "synth": "generate synthetic episode traces",
    "locality": "n-gram locality statistics of plan types in traces",
    "import_cache": "read the paper's published cache files; summarise them or write a prefill",
    "replay": "replay traces through planning strategies and print the Table 2 comparison",
    "record": "record episodes of a third-party environment as traces",
    "sweep": "run a policy sweep from a TOML file into a resumable Parquet dataset",
    "import_log": "convert agent logs into traces, one per episode",
}
"""Module name -> one-line help. Kept here, not only in the modules, so that ``cachesim --help``
lists the commands without importing any of them (they pull in polars and numba)."""


def add_model_file_option(parser: argparse.ArgumentParser) -> None:
    """``--model-file FILE`` (repeatable), the same for every command that names planner models."""
    parser.add_argument(
        "--model-file", dest="model_files", action="append", default=[], metavar="MODEL.toml",
        help="a planner model described in a TOML file (name, prices, latency, token scale; docs/models.md), "
             "usable wherever a model name is; repeat for more")


def load_model_files(args: argparse.Namespace) -> None:
    """Register the models of ``args.model_files`` before anything reads a model name."""
    files = getattr(args, "model_files", None)
    if files:
        from cachesim.model_files import load_model_files as load

        load(files)

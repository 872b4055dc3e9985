"""The ``cachesim`` command line: a thin dispatcher over :mod:`cachesim.commands`."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from cachesim import __version__
from cachesim.commands import COMMANDS
from cachesim.errors import CachesimError


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The full parser, or with ``only`` the parser of that one subcommand (so that running a
    command imports just its module)."""
    parser = argparse.ArgumentParser(
        prog="cachesim",
        description="Trace-driven simulator for plan caching in LLM-driven embodied agents.",
    )
    parser.add_argument("--version", action="version", version=f"cachesim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f"cachesim.commands.{name}").register(sub)
    return parser


def _command_name(argv: Sequence[str]) -> str | None:
    first = next((a for a in argv if not a.startswith("-")), None)
    module = first.replace("-", "_") if first else None
    return module if module in COMMANDS else None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_name(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CachesimError as exc:
        print(f"cachesim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ``cachesim`` command line: a thin dispatcher over :mod:`cachesim.commands`.

Importing this module loads no command and nothing heavy (polars, numba): ``cachesim --version``
and ``cachesim --help`` answer at once, and a command imports only its own module.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from cachesim.commands import COMMANDS
from cachesim.errors import CachesimError
from cachesim.version import __version__


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """With ``only``, the parser of that one subcommand (importing just its module); without,
    every command listed by name and one-line help but none imported, which is all the top-level
    ``--help``, ``--version`` and an unknown command's error need."""
    parser = argparse.ArgumentParser(
        prog="cachesim",
        description="Trace-driven simulator for plan caching in LLM-driven embodied agents.",
    )
    parser.add_argument("--version", action="version", version=f"cachesim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    if only is not None:
        importlib.import_module(f"cachesim.commands.{only}").register(sub)
        return parser
    for name, text in COMMANDS.items():
        sub.add_parser(name.replace("_", "-"), help=text)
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

"""The ``cachesim`` command line: a thin dispatcher over :mod:`cachesim.commands`.

Importing this module loads no command and nothing heavy (polars, numba): ``cachesim --version``
and ``cachesim --help`` answer at once, and a command imports only its own module.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence

from cachesim.commands import COMMANDS
from cachesim.errors import REQUIRE_CRC_ENV, CachesimError
from cachesim.version import __version__

EXIT_BROKEN_PIPE = 141
"""Exit status when standard output is closed before a command has printed everything."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C: that of a process killed by SIGINT (128 + 2)."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """With ``only``, the parser of that one subcommand (importing just its module); without,
    every command listed by name and one-line help but none imported, which is all the top-level
    ``--help``, ``--version`` and an unknown command's error need."""
    parser = argparse.ArgumentParser(
        prog="cachesim",
        description="Trace-driven simulator for plan caching in LLM-driven embodied agents.",
    )
    parser.add_argument("--version", action="version", version=f"cachesim {__version__}")
    parser.add_argument("--require-crc", action="store_true",
                        help="refuse trace files that carry no checksums (default: read them with a warning)")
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


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: object = None, line: str | None = None) -> None:
    """Warnings as one line each, ``cachesim: warning: what``, without the source location."""
    print(f"cachesim: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_name(argv))
    args = parser.parse_args(argv)
    shown = warnings.showwarning
    before = os.environ.get(REQUIRE_CRC_ENV)
    if args.require_crc:
        os.environ[REQUIRE_CRC_ENV] = "1"   # inherited by sweep workers
    warnings.showwarning = _show_warning
    try:
        return _run(args)
    finally:
        warnings.showwarning = shown
        if args.require_crc:
            if before is None:
                os.environ.pop(REQUIRE_CRC_ENV, None)
            else:
                os.environ[REQUIRE_CRC_ENV] = before


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args) or 0)
    except CachesimError as exc:
        print(f"cachesim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of our output went away (``cachesim validate DIR | head``): what the command
        # found was not all delivered, so this is never success. Exit as a process killed by
        # SIGPIPE does (128 + 13), and point stdout at /dev/null so that Python's final flush
        # prints no second error.
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        # A place the system refuses (a read-only folder, a full disk, a folder where a file is
        # wanted): say which and why, as for any other bad input.
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cachesim {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cachesim {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())

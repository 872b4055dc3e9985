"""Subcommands of the ``cachesim`` command line, one module each.

Each module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed arguments and returning the exit code. Add a module name to
:data:`COMMANDS` to expose a new subcommand.
"""

COMMANDS: tuple[str, ...] = ("info", "validate", "synth", "locality", "import_cache", "replay", "record", "sweep", "import_log")

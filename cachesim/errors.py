"""One error family for cachesim; every message names the file, the record and the rule."""

from __future__ import annotations


class CachesimError(Exception):
    """Base of every error cachesim raises on bad input or bad configuration."""


class TraceError(CachesimError):
    """A trace file is unreadable or breaks the format.

    ``path`` is the file, ``record`` where in it (``header``, ``chunk at byte 120``,
    ``/decisions/alice #12``), ``message`` what is wrong.
    """

    def __init__(self, path: str, record: str, message: str) -> None:
        self.path = str(path)
        self.record = record
        self.message = message
        super().__init__(f"{self.path}: {record}: {message}" if record else f"{self.path}: {message}")

    def __reduce__(self) -> tuple[type, tuple[str, str, str]]:
        # Rebuilt from its parts, so that an error raised in a sweep worker process reaches the
        # main process as itself (the default pickling passes only the joined text).
        return type(self), (self.path, self.record, self.message)


class UnsupportedVersionError(TraceError):
    """The trace declares a format major version this cachesim cannot read."""


class ConfigError(CachesimError):
    """A configuration value (strategy, policy, delay model, knob) is invalid."""


class CacheFileError(CachesimError):
    """A published cache file (or a prefill file) is unreadable or breaks its format.

    ``path`` is the file, ``line`` the 1-based line where the problem is (or None when no line
    applies, for example an empty file), ``record`` an optional locator inside the file (a JSON
    pointer such as ``/bigrams/success/wait/0``), ``message`` what is wrong.
    """

    def __init__(self, path: str, line: int | None, message: str, record: str | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.record = record
        self.message = message
        where = [self.path]
        if line is not None:
            where.append(f"line {line}")
        if record:
            where.append(record)
        super().__init__(": ".join([*where, message]))

    def __reduce__(self) -> tuple[type, tuple[str, int | None, str, str | None]]:
        return type(self), (self.path, self.line, self.message, self.record)


class LogError(CachesimError):
    """An agent log given to ``cachesim import-log`` cannot be understood.

    ``path`` is the log file, ``line`` the 1-based line (None when no line applies, e.g. a
    missing file or a whole-file count), ``field`` the field or key that is wrong (None when
    none applies), ``message`` what is wrong and what was expected.
    """

    def __init__(self, path: str, line: int | None, field: str | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.field = field
        self.message = message
        where = [self.path]
        if line is not None:
            where.append(f"line {line}")
        if field:
            where.append(f"field {field!r}")
        super().__init__(": ".join([*where, message]))

    def __reduce__(self) -> tuple[type, tuple[str, int | None, str | None, str]]:
        return type(self), (self.path, self.line, self.field, self.message)


class UncheckedTraceWarning(UserWarning):
    """A trace was read that carries no checksums, so damage to it could go unnoticed
    (``cachesim --require-crc`` refuses such files instead)."""


REQUIRE_CRC_ENV = "CACHESIM_REQUIRE_CRC"
"""Set to ``1`` (``cachesim --require-crc``) to refuse traces without checksums instead of
warning (:func:`cachesim.trace.records.require_crc`). An environment variable, so that sweep
worker processes inherit it."""

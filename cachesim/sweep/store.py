"""The results of a sweep: a folder of Parquet part files, one row per trial x episode.

Each part holds the complete rows of one or more finished trials. It is written under a hidden
temporary name and renamed into place (``os.replace``), so a part is either whole or absent: a
run killed at any moment leaves a readable dataset missing only the trials it had not written.
Which trials are done is read from the parts themselves (their ``trial_id`` column); there is
no separate manifest to fall out of step. An OS lock on a lock file keeps two runs from writing
one folder; reading counts a (trial, episode) row once even if two parts hold it.

Every part of a folder has the same schema (the same columns, types and order; a knob that does
not apply to a trial is null), so any Parquet reader reads the folder whole: pandas, polars,
pyarrow and DuckDB take one file's schema for all of them, and drop or refuse columns the first
file lacks. A run declares the columns of all its trials before writing (:meth:`ResultStore.reserve`);
a part that brings a column the folder lacks (a later sweep into the same folder, or a folder
written before parts were aligned) makes the store rewrite the older parts with it, each
atomically, so the folder is uniform after every write.
"""

from __future__ import annotations

import fcntl
import os
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from cachesim.bounded import memo
from cachesim.errors import ConfigError

PART_PREFIX = "part-"
PART_SUFFIX = ".parquet"
TMP_PREFIX = ".tmp-"
STAGED_PREFIX = f"{TMP_PREFIX}{PART_PREFIX}staged-"
"""Parts a worker wrote (:func:`stage`), until the run adopts them."""
LOCK_NAME = ".lock"
KEY_COLUMNS = ("trial_id", "episode")
FRONT_COLUMNS = ("trial_id", "config_id", "corpus", "episode", "episode_id")
"""Columns a folder holds first, in this order; the rest follow sorted by name."""


class ResultStore:
    """One sweep's results folder (created when first written)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self._n: int | None = None
        self._lock_fd: int | None = None
        self._schema: dict[str, pl.DataType] | None = None
        self._reserved: dict[str, pl.DataType] = {}

    def parts(self) -> list[Path]:
        """The finished part files, in the order they were written (names carry a running
        number and a random suffix)."""
        if not self.root.is_dir():
            return []
        return sorted(p for p in self.root.glob(f"{PART_PREFIX}*{PART_SUFFIX}") if p.is_file())

    def done(self) -> set[str]:
        """Ids of the trials whose rows are in the dataset."""
        out: set[str] = set()
        for p in self.parts():
            out.update(_read_part(p, ["trial_id"])["trial_id"].unique().to_list())
        return out

    def reserve(self, schema: Mapping[str, pl.DataType]) -> None:
        """Columns the parts about to be written may hold (a run's trial columns), so the first
        part already has them all and no part is rewritten during a run."""
        self._reserved = unify_schemas(self._reserved, schema)

    def schema(self) -> dict[str, pl.DataType]:
        """The folder's schema: the union of its parts' columns, in :func:`column_order`
        (a folder written before parts were aligned may hold parts with fewer columns)."""
        out: dict[str, pl.DataType] = {}
        for p in self.parts():
            out = unify_schemas(out, _part_schema(p))
        return ordered(out)

    def write(self, rows: pl.DataFrame) -> Path:
        """Add a part holding ``rows`` (complete trials) atomically, with the folder's schema
        (widened by any column ``rows`` or :meth:`reserve` brings, older parts rewritten to
        match); returns its path."""
        target = self._target(rows.schema)
        return self._write_part(self._next_name(), conform(rows, target))

    def sink(self) -> PartSink:
        """Where another process of this machine writes parts for this folder (:func:`stage`),
        for :meth:`adopt` to add: the folder and the schema its parts have so far (with the
        reserved columns)."""
        self._start()
        return PartSink(str(self.root), tuple(unify_schemas(self._schema or {}, self._reserved).items()))

    def adopt(self, staged: str | os.PathLike[str], schema: Mapping[str, pl.DataType]) -> Path:
        """Add the part :func:`stage` wrote (``schema``: its columns) as :meth:`write` would add
        its rows: renamed into place when it has the folder's schema, rewritten to it otherwise."""
        staged = Path(staged)
        if staged.parent.resolve() != self.root.resolve() or not staged.name.startswith(STAGED_PREFIX):
            raise ValueError(f"{staged}: not a part staged for {self.root}")
        target = self._target(schema)
        name = self._next_name()
        if list(dict(schema).items()) == list(target.items()):
            final = self.root / name
            os.replace(staged, final)
            return final
        out = self._write_part(name, conform(_read_part(staged), target))
        staged.unlink(missing_ok=True)
        return out

    def _start(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        if self._n is None:
            self._n = len(self.parts())
        if self._schema is None:
            self._schema = self.schema()
            self._align(self._schema)

    def _target(self, schema: Mapping[str, pl.DataType]) -> dict[str, pl.DataType]:
        """The folder's schema with ``schema``'s columns (older parts rewritten if it widens)."""
        self._start()
        assert self._schema is not None
        target = ordered(unify_schemas(unify_schemas(self._schema, self._reserved), schema))
        if list(target.items()) != list(self._schema.items()):
            self._align(target)
            self._schema = target
        return target

    def _next_name(self) -> str:
        assert self._n is not None
        self._n += 1
        return f"{PART_PREFIX}{self._n:08d}-{uuid.uuid4().hex[:12]}{PART_SUFFIX}"

    def _align(self, schema: dict[str, pl.DataType]) -> None:
        """Rewrite every part whose schema is not ``schema`` (each atomically, same name)."""
        for p in self.parts():
            if list(_part_schema(p).items()) != list(schema.items()):
                self._write_part(p.name, conform(_read_part(p), schema))

    def _write_part(self, name: str, rows: pl.DataFrame) -> Path:
        tmp = self.root / f"{TMP_PREFIX}{name}"
        _write_file(tmp, rows)
        final = self.root / name
        os.replace(tmp, final)
        return final

    def read(self, trial_ids: Iterable[str] | None = None) -> pl.DataFrame:
        """Every row (or those of ``trial_ids``), sorted by trial id and episode, with the
        columns in a fixed order (keys, then the rest by name)."""
        keep = set(trial_ids) if trial_ids is not None else None
        frames = []
        for p in self.parts():
            f = _read_part(p)
            if keep is not None:
                f = f.filter(pl.col("trial_id").is_in(list(keep)))
            if f.height:
                frames.append(f)
        if not frames:
            return pl.DataFrame()
        out = pl.concat(frames, how="diagonal_relaxed")
        # A row is a (trial, episode): should two parts hold the same one (a folder written
        # before the lock was an OS lock, or copied together by hand), it counts once.
        out = out.unique(subset=list(KEY_COLUMNS), keep="first", maintain_order=True)
        return out.select(column_order(out.columns)).sort(list(KEY_COLUMNS))

    # ---- one writer at a time -------------------------------------------------------------

    def lock(self) -> None:
        """Take the folder for this process, with an OS lock (``flock``) on its lock file, held
        until :meth:`unlock` or this process ends: the kernel releases it when the holder dies,
        so there is no stale lock to judge and no window in which two runs both take it. The
        file also names the holder's process id, for the message a second run gets. Then
        removes the temporary part files a killed run left (only those: the store's own names)."""
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / LOCK_NAME
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ConfigError(f"cannot lock {self.root}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            pid = _read_pid(path)
            raise ConfigError(f"{self.root} is in use by another sweep"
                              + (f" (process {pid})" if pid is not None else "")) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._lock_fd = fd
        for tmp in self.root.glob(f"{TMP_PREFIX}{PART_PREFIX}*{PART_SUFFIX}"):
            tmp.unlink(missing_ok=True)

    def unlock(self) -> None:
        """Release the lock (the lock file stays: removing it would let a third run lock a new
        file while a second still waits on the old one)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None


@dataclass(frozen=True)
class PartSink:
    """A results folder as a worker process sees it (:meth:`ResultStore.sink`)."""

    folder: str
    schema: tuple[tuple[str, pl.DataType], ...]


_TARGETS: dict[tuple, dict[str, pl.DataType]] = {}
_TARGETS_KEPT = 64
"""A worker's part schemas by (folder schema, rows' schema): each task's rows have the same
columns, and unifying them with polars each time was 7 ms a task."""


def stage(sink: PartSink, rows: pl.DataFrame) -> tuple[Path, dict[str, pl.DataType]]:
    """Write ``rows`` for :meth:`ResultStore.adopt`, in the folder's schema widened by their own
    columns, under a temporary name of the folder (a run that stops before adopting it leaves
    it to the next run's :meth:`ResultStore.lock`, which removes it): the part is then written
    where its rows were computed instead of being sent to the process that holds the folder.
    Returns the file and its schema."""
    key = (sink.schema, tuple(rows.schema.items()))
    target = memo(_TARGETS, key, lambda: ordered(unify_schemas(dict(sink.schema), rows.schema)), _TARGETS_KEPT)
    path = Path(sink.folder) / f"{STAGED_PREFIX}{uuid.uuid4().hex}{PART_SUFFIX}"
    _write_file(path, conform(rows, target))
    return path, dict(target)


def _write_file(path: Path, rows: pl.DataFrame) -> None:
    rows.write_parquet(path, compression="zstd", compression_level=1, statistics=True)
    with open(path, "rb+") as f:      # on disk before it is renamed: a crash leaves it whole or absent
        os.fsync(f.fileno())


def column_order(names: Iterable[str]) -> list[str]:
    """``names`` in a folder's order: :data:`FRONT_COLUMNS` present, then the rest by name."""
    names = list(names)
    front = [c for c in FRONT_COLUMNS if c in names]
    return front + sorted(c for c in names if c not in front)


def ordered(schema: Mapping[str, pl.DataType]) -> dict[str, pl.DataType]:
    return {n: schema[n] for n in column_order(schema)}


def unify_schemas(a: Mapping[str, pl.DataType], b: Mapping[str, pl.DataType]) -> dict[str, pl.DataType]:
    """The columns of both; a column typed differently gets the type that holds both (polars'
    supertype, as ``diagonal_relaxed`` concatenation gives: Int64 and Float64 -> Float64)."""
    if not b:
        return dict(a)
    if not a:
        return dict(b)
    if all(a.get(n) == t for n, t in b.items()):
        return dict(a)
    return dict(pl.concat([pl.DataFrame(schema=dict(a)), pl.DataFrame(schema=dict(b))],
                          how="diagonal_relaxed").schema)


def conform(rows: pl.DataFrame, schema: Mapping[str, pl.DataType]) -> pl.DataFrame:
    """``rows`` with exactly ``schema``'s columns, types and order (missing columns null)."""
    extra = set(rows.columns) - set(schema)
    if extra:
        raise ValueError(f"rows hold columns outside the folder's schema: {sorted(extra)}")
    have = rows.schema
    if len(have) == len(schema) and all(have.get(n) == t for n, t in schema.items()):
        return rows if list(have) == list(schema) else rows.select(list(schema))
    return rows.select([pl.col(n).cast(t) if n in rows.columns else pl.lit(None, dtype=t).alias(n)
                        for n, t in schema.items()])


def _part_schema(path: Path) -> dict[str, pl.DataType]:
    return _keyed(path, dict(_part(path, lambda: pl.read_parquet_schema(path))))


def _read_part(path: Path, columns: list[str] | None = None) -> pl.DataFrame:
    frame = _part(path, lambda: pl.read_parquet(path, columns=columns))
    return frame if columns is not None else _keyed(path, frame)


def _part(path: Path, read: Any) -> Any:
    """``read()`` of one part file; a damaged one (cut short, flipped bytes, not Parquet) is
    refused with the file named, not a traceback from the Parquet reader."""
    try:
        return read()
    except Exception as exc:  # noqa: BLE001 - polars and the OS raise several kinds
        raise ConfigError(f"{path}: not a readable results part ({type(exc).__name__}: {exc}); move it out of "
                          "the results folder") from None


def _keyed(path: Path, part: Any) -> Any:
    """``part`` (a frame or a schema) when it holds the key columns; a Parquet file that is not
    a results part is refused with the file named."""
    missing = [c for c in KEY_COLUMNS if c not in (part.columns if isinstance(part, pl.DataFrame) else part)]
    if missing:
        raise ConfigError(f"{path}: not a results part (no {', '.join(missing)} column); move it out of the "
                          "results folder")
    return part


def _read_pid(path: Path) -> int | None:
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None

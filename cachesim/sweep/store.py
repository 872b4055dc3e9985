"""The results of a sweep: a folder of Parquet part files, one row per trial x episode.

Each part holds the complete rows of one or more finished trials. It is written under a hidden
temporary name and renamed into place (``os.replace``), so a part is either whole or absent: a
run killed at any moment leaves a readable dataset missing only the trials it had not written.
Which trials are done is read from the parts themselves (their ``trial_id`` column); there is
no separate manifest to fall out of step. A lock file keeps two runs from writing one folder.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable
from pathlib import Path

import polars as pl

from cachesim.errors import ConfigError

PART_PREFIX = "part-"
PART_SUFFIX = ".parquet"
TMP_PREFIX = ".tmp-"
LOCK_NAME = ".lock"
KEY_COLUMNS = ("trial_id", "episode")


class ResultStore:
    """One sweep's results folder (created when first written)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self._n: int | None = None
        self._locked = False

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
            out.update(pl.read_parquet(p, columns=["trial_id"])["trial_id"].unique().to_list())
        return out

    def write(self, rows: pl.DataFrame) -> Path:
        """Add a part holding ``rows`` (complete trials) atomically; returns its path."""
        self.root.mkdir(parents=True, exist_ok=True)
        if self._n is None:
            self._n = len(self.parts())
        self._n += 1
        name = f"{PART_PREFIX}{self._n:08d}-{uuid.uuid4().hex[:12]}{PART_SUFFIX}"
        tmp = self.root / f"{TMP_PREFIX}{name}"
        rows.write_parquet(tmp, compression="zstd", statistics=True)
        final = self.root / name
        os.replace(tmp, final)
        return final

    def read(self, trial_ids: Iterable[str] | None = None) -> pl.DataFrame:
        """Every row (or those of ``trial_ids``), sorted by trial id and episode, with the
        columns in a fixed order (keys, then the rest by name)."""
        keep = set(trial_ids) if trial_ids is not None else None
        frames = []
        for p in self.parts():
            f = pl.read_parquet(p)
            if keep is not None:
                f = f.filter(pl.col("trial_id").is_in(list(keep)))
            if f.height:
                frames.append(f)
        if not frames:
            return pl.DataFrame()
        out = pl.concat(frames, how="diagonal_relaxed")
        front = [c for c in ("trial_id", "config_id", "corpus", "episode", "episode_id") if c in out.columns]
        return out.select(*front, *sorted(c for c in out.columns if c not in front)).sort(list(KEY_COLUMNS))

    # ---- one writer at a time -------------------------------------------------------------

    def lock(self) -> None:
        """Take the folder for this process; a lock left by a dead process is taken over.
        Also removes temporary files left by a killed run."""
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / LOCK_NAME
        for _ in range(2):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = _read_pid(path)
                if pid is not None and _alive(pid):
                    raise ConfigError(f"{self.root} is in use by another sweep (process {pid}); "
                                      f"remove {path} if that process is gone") from None
                path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            self._locked = True
            break
        else:
            raise ConfigError(f"cannot lock {self.root}")
        for tmp in self.root.glob(f"{TMP_PREFIX}*"):
            tmp.unlink(missing_ok=True)

    def unlock(self) -> None:
        if self._locked:
            (self.root / LOCK_NAME).unlink(missing_ok=True)
            self._locked = False


def _read_pid(path: Path) -> int | None:
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

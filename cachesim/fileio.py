"""Writing output files without losing what a user had: the one place for the rules.

* :func:`check_output` refuses an output path that is one of the command's inputs, or an
  existing file that is not of the kind the command writes (a trace given as ``--events``
  would otherwise be replaced by a Parquet file);
* :func:`atomic_write` writes into a temporary file beside the target, flushes it to disk and
  renames it into place, so a reader, a crash or a full disk never leaves a half-written
  file under the target's name.

Imports nothing of cachesim but :mod:`cachesim.errors` (any layer may use it).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from cachesim.errors import ConfigError

PARQUET_MAGIC = b"PAR1"


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def check_output(path: str | os.PathLike[str], *, option: str, inputs: Iterable[str | os.PathLike[str]] = (),
                 magic: bytes | None = None, kind: str = "") -> Path:
    """``path`` as a Path, after checking that writing it loses nothing: it is none of
    ``inputs`` (the files the command reads), is not a folder, and, when
    it exists, starts with ``magic`` (the kind of file the command writes, ``kind`` in the
    message). Raises :class:`ConfigError` naming ``option`` and the path."""
    target = Path(path)
    for given in inputs:
        g = Path(given)
        if _same_file(target, g):
            raise ConfigError(f"{option} {path}: is also an input ({given}); it would be overwritten")
    if target.is_dir():
        raise ConfigError(f"{option} {path}: is a folder; give a file name")
    if target.exists():
        if not target.is_file():
            raise ConfigError(f"{option} {path}: exists and is not a regular file")
        if magic is not None:
            try:
                with open(target, "rb") as f:
                    head = f.read(len(magic))
            except OSError as exc:
                raise ConfigError(f"{option} {path}: cannot read the existing file ({exc.strerror or exc})") from None
            if head != magic:
                raise ConfigError(f"{option} {path}: exists and is not a {kind or 'file this command writes'}; "
                                  f"refusing to overwrite it (remove it or give another name)")
    return target


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` to write a temporary file beside ``path``, flush it to disk and
    rename it to ``path`` (replacing it whole); on any failure the temporary file is removed and
    ``path`` is untouched. The new file gets the permissions a plain ``open`` would give."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    tmp = Path(name)
    try:
        os.close(fd)
        write(tmp)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` with :func:`atomic_write`."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))

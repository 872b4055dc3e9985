"""A corpus folder's manifest: which trace files a finished ``cachesim synth --out`` wrote.

``synth`` writes the manifest twice: first marked unfinished (before any trace, replacing an
older manifest), and last, once every file is written, with each file's path and size. A
folder whose manifest says unfinished was left by a killed run (209 of 300 episodes and no
``train/`` looked like a complete corpus before); one whose files differ from the list was
changed since. Reading a folder (:func:`cachesim.trace.reader.trace_paths`, so ``validate``,
``replay``, ``locality`` and sweeps) checks its manifest when it has one; a folder without a
manifest (written by hand, by an importer, the bundled ``traces/``) is read as it is.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

from cachesim.errors import TraceError
from cachesim.fileio import write_text_atomic

MANIFEST_NAME = "cachesim-manifest.json"
MANIFEST_VERSION = 1


def _write(folder: Path, doc: dict) -> Path:
    return write_text_atomic(folder / MANIFEST_NAME, json.dumps(doc, indent=2, sort_keys=True) + "\n")


def begin(folder: str | os.PathLike[str]) -> Path:
    """Mark ``folder`` as being written (before the first trace file)."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    return _write(root, {"manifest_version": MANIFEST_VERSION, "complete": False})


def finish(folder: str | os.PathLike[str], paths: Iterable[str | os.PathLike[str]]) -> Path:
    """Record ``paths`` (trace files under ``folder``) as the finished corpus (after the last)."""
    root = Path(folder)
    files = sorted((Path(p).relative_to(root).as_posix(), Path(p).stat().st_size) for p in paths)
    return _write(root, {"manifest_version": MANIFEST_VERSION, "complete": True,
                         "files": [{"path": rel, "bytes": size} for rel, size in files]})


def check(folder: str | os.PathLike[str], found: Iterable[str | os.PathLike[str]]) -> None:
    """When ``folder`` has a manifest, check that ``found`` (every trace file under it, the
    ``train/`` ones too) is what it lists, with the listed sizes; raises TraceError."""
    root = Path(folder)
    path = root / MANIFEST_NAME
    if not path.is_file():
        return
    where = str(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        complete = doc["complete"]
        listed = {} if not complete else {f["path"]: int(f["bytes"]) for f in doc["files"]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TraceError(where, "", f"manifest is unreadable ({exc}); remove it or write the corpus again") from None
    if complete is not True:
        raise TraceError(where, "", "the corpus in this folder was never finished (a `cachesim synth --out` was "
                                    "stopped before writing every file); run it again")
    have = {Path(p).relative_to(root).as_posix(): Path(p) for p in found}
    for rel in sorted(set(listed) - set(have)):
        raise TraceError(where, rel, "listed in the manifest but missing: the corpus is incomplete")
    for rel in sorted(set(have) - set(listed)):
        raise TraceError(where, rel, "not in the manifest: the file was added after the corpus was written")
    for rel, size in sorted(listed.items()):
        actual = have[rel].stat().st_size
        if actual != size:
            raise TraceError(where, rel, f"is {actual} bytes, the manifest says {size}: it changed after the corpus "
                                         "was written")

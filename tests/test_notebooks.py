"""Every notebook runs headless, top to bottom, without an error, in under a minute.

The notebooks read the bundled traces (``traces/``, a few episodes per folder) and write their
figures to a temporary folder. Each is executed by nbclient in a ``python3`` kernel (jupyter_client
starts it with the running interpreter), with ``notebooks/`` as its working directory;
``CACHESIM_TRACES`` points the test at another bundle. Committed notebooks carry no outputs.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = REPO / "notebooks"
NAMES = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))
NEEDS: dict[str, tuple[str, ...]] = {"babyai.ipynb": ("minigrid",)}
"""Optional extras a notebook records with (skipped without them locally, required under CI)."""
TIMEOUT_S = 60


def _require(module: str):
    """Import a notebook-runner dependency; a local run without it skips, CI fails."""
    try:
        return __import__(module)
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{module} is required to execute the notebooks under CI")
        pytest.skip(f"{module} is not installed")


def _has_bundle(root: Path) -> bool:
    return root.is_dir() and any(root.glob("*/*/*.mcap"))


@pytest.fixture(scope="module")
def traces() -> Path:
    root = Path(os.environ.get("CACHESIM_TRACES", REPO / "traces"))
    if not _has_bundle(root):
        pytest.fail(f"no bundled traces under {root}; generate them with `make traces`")
    return root


def test_notebooks_are_listed() -> None:
    assert {"locality.ipynb", "strategies.ipynb", "cache.ipynb", "sensitivity.ipynb", "babyai.ipynb", "sweep.ipynb"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_committed_without_outputs(name: str) -> None:
    nbformat = _require("nbformat")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name}: clear the outputs before committing"


@pytest.mark.parametrize("name", NAMES)
def test_writes_to_its_own_folder_not_figures(name: str) -> None:
    """Run by hand (no CACHESIM_FIGURES), a notebook writes under notebooks/out: a few-episode
    figure must not replace what `make figures` wrote in figures/ (and leave its manifest stale)."""
    import json

    code = "\n".join("".join(c["source"]) for c in json.loads((NOTEBOOKS / name).read_text())["cells"]
                     if c["cell_type"] == "code")
    assert "figures" not in code.replace("CACHESIM_FIGURES", ""), f"{name} names the figures/ folder"
    assert 'os.environ.get("CACHESIM_FIGURES", "out")' in code, f"{name}: OUT should default to notebooks/out"


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs(name: str, traces: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    nbformat = _require("nbformat")
    nbclient = _require("nbclient")
    _require("ipykernel")
    for module in NEEDS.get(name, ()):
        _require(module)
    monkeypatch.setenv("CACHESIM_TRACES", str(traces))
    monkeypatch.setenv("CACHESIM_FIGURES", str(tmp_path))
    monkeypatch.setenv("CACHESIM_LIMIT", "3")
    monkeypatch.setenv("CACHESIM_ARTIFACT", str((REPO / ".." / "shared" / "artifact").resolve()))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    start = time.perf_counter()
    client.execute()
    elapsed = time.perf_counter() - start
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors, f"{name}: {errors[0]['ename']}: {errors[0]['evalue']}"
    assert elapsed < TIMEOUT_S, f"{name} took {elapsed:.1f} s (limit {TIMEOUT_S} s)"
    written = sorted(p.name for p in tmp_path.iterdir())
    assert any(n.endswith(".png") for n in written) or any(n.endswith(".md") for n in written), written


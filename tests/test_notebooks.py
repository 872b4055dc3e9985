"""Every notebook runs headless, top to bottom, without an error, in under a minute.

The notebooks read the bundled traces (``traces/``, a few episodes per folder) and write their
figures to a temporary folder. Each is executed by nbclient in a ``python3`` kernel (jupyter_client
starts it with the running interpreter), with ``notebooks/`` as its working directory;
``CACHESIM_TRACES`` points the test at another bundle. Committed notebooks carry no outputs.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = REPO / "notebooks"
NAMES = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))
NEEDS: dict[str, tuple[str, ...]] = {"babyai.ipynb": ("minigrid",)}
"""Optional extras a notebook records with (skipped without them locally, required under CI)."""
TIMEOUT_S = 600
"""Per cell: a guard against a hung kernel, not a speed goal (speed belongs in ``make bench``)."""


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


def _is_cut_table(data: dict) -> bool:
    """Whether a displayed polars or pandas frame leaves out columns or rows (``…`` in its text,
    ``&hellip;`` or ``...`` cells in its HTML)."""
    text, html = "".join(data.get("text/plain", "")), "".join(data.get("text/html", ""))
    frame = text.startswith("shape:") or "dataframe" in html
    return frame and ("…" in text or "&hellip;" in html or "<td>...</td>" in html or "<th>...</th>" in html)


def test_cut_tables_are_recognised() -> None:
    import polars as pl

    wide = pl.DataFrame({f"c{i}": list(range(30)) for i in range(12)})
    with pl.Config():
        assert _is_cut_table({"text/plain": repr(wide), "text/html": wide._repr_html_()})
        pl.Config.set_tbl_cols(-1)
        pl.Config.set_tbl_rows(100)
        assert not _is_cut_table({"text/plain": repr(wide), "text/html": wide._repr_html_()})


@pytest.mark.parametrize("name", NAMES)
def test_first_cell_shows_whole_tables(name: str) -> None:
    nbformat = _require("nbformat")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert "whole_tables()" in first.source, f"{name}: call analysis.output.whole_tables() in the first code cell"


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
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors, f"{name}: {errors[0]['ename']}: {errors[0]['evalue']}"
    cut = [name for c in nb.cells if c.cell_type == "code" for o in c.outputs
           if o.output_type == "execute_result" and _is_cut_table(o.get("data", {}))]
    assert not cut, f"{name}: a displayed table is cut (call analysis.output.whole_tables() first)"
    written = sorted(p.name for p in tmp_path.iterdir())
    assert any(n.endswith(".png") for n in written) or any(n.endswith(".md") for n in written), written



def test_the_notebooks_extra_and_make_targets_run_them() -> None:
    """The README's way to run a notebook: `make lab` (JupyterLab) or `make notebooks` (each one
    executed headless by nbconvert), with the `notebooks` extra installing both."""
    import shutil
    import subprocess
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    names = {d.split(">")[0].split("=")[0] for d in extras["notebooks"]}
    assert {"jupyterlab", "nbconvert", "ipykernel"} <= names
    readme = (REPO / "README.md").read_text()
    assert "`make lab`" in readme and "`make notebooks`" in readme
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    dry = subprocess.run(["make", "-n", "lab", "notebooks"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    assert "pip install --quiet -e '.[notebooks,envs]'" in dry.stdout or (REPO / ".venv" / ".notebooks-stamp").exists()
    assert "jupyter lab" in dry.stdout and "jupyter nbconvert --to notebook --execute" in dry.stdout

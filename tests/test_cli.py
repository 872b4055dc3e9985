"""The ``cachesim`` dispatcher: ``--version`` and ``--help`` import nothing heavy, and the lazy
package keeps its public names (``cachesim.replay`` the function, not the submodule)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("polars", "numba", "pandas", "pyarrow", "matplotlib", "mcap", "jsonschema")

PROBE = """
import json, sys
from cachesim.cli import main
try:
    main({argv!r})
except SystemExit as e:
    code = e.code
print(json.dumps({{"code": code, "loaded": sorted(m for m in {heavy!r} if m in sys.modules)}}), file=sys.stderr)
"""


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["not-a-command"]])
def test_version_and_help_import_no_heavy_module(argv: list[str]) -> None:
    """What makes ``--version`` and ``--help`` take seconds is importing polars and numba; check
    they are not in ``sys.modules`` afterwards (in a fresh interpreter; timing would be flaky)."""
    proc = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv, heavy=HEAVY)], capture_output=True,
                          text=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""}, timeout=60)
    report = json.loads(proc.stderr.strip().splitlines()[-1])
    assert report["loaded"] == [], report
    assert report["code"] == (2 if argv == ["not-a-command"] else 0)
    if argv == ["--help"]:
        for name in ("replay", "sweep", "import-cache", "import-log", "validate"):
            assert f"\n    {name}" in proc.stdout


def test_the_package_imports_its_names_on_first_use() -> None:
    code = """
import sys, cachesim
assert "polars" not in sys.modules and "numba" not in sys.modules
from cachesim.replay import plan_lane   # the submodule, imported first, must not shadow the function
import cachesim.replay as r
assert callable(cachesim.replay) and cachesim.replay.__name__ == "replay" and r is cachesim.replay
assert cachesim.Result.__name__ == "Result" and cachesim.read_episodes.__module__.startswith("cachesim.trace")
assert set(cachesim.__all__) <= set(dir(cachesim))
try:
    cachesim.no_such_name
except AttributeError as e:
    assert "no_such_name" in str(e)
else:
    raise SystemExit("no AttributeError")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                          env={"PYTHONPATH": str(REPO), "PATH": "", "CACHESIM_JIT": "0"}, timeout=120)
    assert proc.returncode == 0, proc.stderr

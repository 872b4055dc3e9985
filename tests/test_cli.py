"""The ``cachesim`` dispatcher: ``--version``, ``--help`` and each subcommand's ``--help`` import
nothing heavy, and the lazy package keeps its public names (``cachesim.replay`` the function, not
the submodule)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cachesim.commands import COMMANDS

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


SUBCOMMAND_HELP = [[name.replace("_", "-"), "--help"] for name in COMMANDS] + [["record", "babyai", "--help"]]


@pytest.mark.parametrize("argv", SUBCOMMAND_HELP, ids=" ".join)
def test_each_subcommand_help_imports_no_heavy_module(argv: list[str]) -> None:
    """``cachesim replay --help`` and the like build the subcommand's parser, and nothing else:
    the modules that run the command (the trace reader, the engine and its numba kernels) are
    imported by the command when it runs."""
    proc = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv, heavy=HEAVY + ("numpy",))],
                          capture_output=True, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""},
                          timeout=60)
    report = json.loads(proc.stderr.strip().splitlines()[-1])
    assert report == {"code": 0, "loaded": []}, report
    assert proc.stdout.startswith(f"usage: cachesim {' '.join(argv[:-1])}")


def test_choices_spelled_in_the_commands_are_the_librarys() -> None:
    """``locality --by`` and ``import-log --format`` spell their choices so that building the
    parser imports nothing; they must stay those of the library."""
    from cachesim.commands.import_log import LOG_FORMATS
    from cachesim.commands.locality import BY_KEYS
    from cachesim.importers import FORMATS
    from cachesim.locality import GROUP_KEYS

    assert BY_KEYS == GROUP_KEYS and LOG_FORMATS == FORMATS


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

"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ARTIFACT = (REPO / ".." / "shared" / "artifact").resolve()


@pytest.fixture(scope="session")
def artifact() -> Path:
    """The paper's published data folder (``../shared/artifact`` from the repository root).

    Tests that read it skip when it is absent, except under CI (``CI=true``), where its
    absence is a failure: CI must not silently skip the checks against the real data.
    """
    if not ARTIFACT.is_dir():
        if os.environ.get("CI") == "true":
            pytest.fail(f"published artifact folder {ARTIFACT} is missing (required when CI=true)")
        pytest.skip(f"published artifact folder {ARTIFACT} is not present")
    return ARTIFACT


@pytest.fixture(scope="session")
def artifact_dir(artifact: Path) -> Path:
    """Another name for :func:`artifact`."""
    return artifact

"""The Ray executor gives the rows of the local one (a local Ray with 2 CPUs).

Runs when Ray is installed (``pip install -e '.[ray]'``); skipped otherwise, except under
CI (``CI=true``), which installs the extra and must not skip this.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest
from polars.testing import assert_frame_equal

from cachesim.sweep import plan_from_dict, run_sweep
from cachesim.synth.generator import generate


@pytest.fixture(scope="module")
def ray_available() -> None:
    if importlib.util.find_spec("ray") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("ray is not installed (CI installs the ray extra; this test must run there)")
        pytest.skip("ray is not installed (pip install -e '.[ray]')")


def test_ray_rows_equal_local_rows(ray_available: None, tmp_path: Path) -> None:
    corpus = tmp_path / "mat"
    generate("tdw-mat", "gpt-5", 4, 0, corpus, train_episodes=2)
    cook = tmp_path / "cook"
    generate("tdw-cook", "gpt-5", 2, 0, cook)
    plan = plan_from_dict({
        "corpus": [{"name": "mat", "traces": str(corpus / "*.mcap"), "prefill": str(corpus / "train")},
                   {"name": "cook", "traces": str(cook / "*.mcap")}],
        "strategy": [{"name": "sync"}, {"name": "agenticcache", "updates": [False, True]}],
        "delay": {"name": "lognormal", "sigma": [0.2, 0.6]},
    })
    local = run_sweep(plan, tmp_path / "local", workers=1).results()
    remote = run_sweep(plan, tmp_path / "ray", executor="ray", workers=2, chunk=1)
    assert remote.executor == "ray" and remote.workers == 2
    assert (remote.ran, remote.skipped) == (len(plan.trials), 0)
    assert_frame_equal(remote.results(), local)
    import ray

    assert not ray.is_initialized()

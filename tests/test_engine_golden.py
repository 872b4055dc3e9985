"""Golden metrics: every (strategy, delay model) on the tiny episodes of
``tests/data/golden/episodes.json``, compared with ``tests/data/golden/<strategy>__<delay>.json``.

Any change to a number shows up as a diff of these files in review. After an intended change,
regenerate them and review the diff:

    CACHESIM_REGEN_GOLDEN=1 /tmp/v/bin/python -m pytest tests/test_engine_golden.py -q
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
from test_engine import write_episode

from cachesim.replay import replay

GOLDEN = Path(__file__).parent / "data" / "golden"
STRATEGIES = ("sync", "parallel", "speculative", "agenticcache")
DELAYS = {
    "recorded": "recorded",
    "constant": "constant:seconds=3",
    "lognormal": "lognormal",
    "ttft+tpot": "ttft+tpot",
    "empirical": "empirical",
    "queue": "queue:base=recorded,slots=1",
}


def _episodes(tmp_path: Path) -> dict[str, Any]:
    spec = json.loads((GOLDEN / "episodes.json").read_text())["episodes"]
    out = {}
    for name, e in spec.items():
        plans = {a: [(t, d, {"held": h}, g, lat, ti, to) for t, d, h, g, lat, ti, to in seq]
                 for a, seq in e["agents"].items()}
        out[name] = write_episode(tmp_path / f"{name}.mcap", plans, sps=e["seconds_per_step"], budget=e["step_budget"],
                                  benchmark=e["benchmark"], events=e["events"], subgoals_total=e.get("subgoals_total"),
                                  success_rule=e.get("success_rule", "all"))
    return out


def _canonical(strategy: str, delay: str, eps: dict[str, Any]) -> str:
    r = replay([eps["duo"], eps["solo"]], strategy=strategy, delay=DELAYS[delay], seed=1,
               prefill=[eps["train"]] if strategy == "agenticcache" else None)
    doc = {
        "strategy": strategy, "delay": DELAYS[delay], "seed": 1,
        "totals": r.totals,
        "episodes": r.episodes.to_dicts(),
        "agents": r.summary.to_dicts(),
        "kinds": r.events.group_by("kind").len().sort("kind").to_dicts(),
    }
    return json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n"


@pytest.mark.parametrize("delay", list(DELAYS))
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_golden(tmp_path: Path, strategy: str, delay: str) -> None:
    text = _canonical(strategy, delay, _episodes(tmp_path))
    path = GOLDEN / f"{strategy}__{delay}.json"
    if os.environ.get("CACHESIM_REGEN_GOLDEN"):
        path.write_text(text)
    if not path.exists():
        pytest.fail(f"missing golden file {path}; run with CACHESIM_REGEN_GOLDEN=1 to create it")
    assert text == path.read_text(), f"metrics changed for {strategy} x {delay}: regenerate and review the diff"

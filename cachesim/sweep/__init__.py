"""Policy sweeps: a TOML file of knob lists and ranges, expanded to trials and replayed at scale.

    plan = load_sweep("examples/ablation.toml")       # validated; every trial has a stable id
    run = run_sweep(plan, out="sweeps/ablation", executor="local", workers=2)
    rows = run.results()                              # one row per trial x episode (polars)
    print(summarize(rows).render(plan.name))

Modules: :mod:`.grid` (knob values and ranges), :mod:`.config` (the file -> trials),
:mod:`.worker` (what a worker replays), :mod:`.executors` (local process pool, Ray),
:mod:`.store` (the Parquet dataset), :mod:`.progress`, :mod:`.summary`, :mod:`.run`,
:mod:`.bench` (``make bench``'s sweep and scale rows). ``docs/sweeps.md`` is the user guide.
"""

from __future__ import annotations

import os

import polars as pl

from cachesim.argcheck import expect_path
from cachesim.sweep.config import Corpus, SweepPlan, Trial, load_sweep, plan_from_dict
from cachesim.sweep.run import SweepRun, run_sweep
from cachesim.sweep.store import ResultStore
from cachesim.sweep.summary import Summary, summarize


def read_results(out: str | os.PathLike[str], plan: SweepPlan | None = None) -> pl.DataFrame:
    """The rows in a results folder (only those of ``plan``'s trials when given)."""
    return ResultStore(expect_path("out", out)).read(plan.trial_ids() if plan is not None else None)


__all__ = [
    "Corpus", "ResultStore", "Summary", "SweepPlan", "SweepRun", "Trial", "load_sweep", "plan_from_dict",
    "read_results", "run_sweep", "summarize",
]

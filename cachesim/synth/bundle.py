"""The bundled example corpus: ``python -m cachesim.synth.bundle DIR`` (``make traces``).

For every registered benchmark and each planner model the paper compares, a few evaluation
episodes in ``DIR/<benchmark>/<model>/`` and the training episodes the paper prefills the cache
from in ``DIR/<benchmark>/<model>/train/`` (4 / 2 / 1 / 4 for TDW-MAT / COOK / GAME /
BEHAVIOR-1K). Seed 0; rerunning rewrites the same bytes, and removes ``.mcap`` files in those
folders that the bundle no longer holds. ``--preset paper`` (:data:`PAPER`, ``cachesim synth
--preset paper``, ``make traces-paper``) writes the paper's sizes instead: 44 / 18 / 9 / 36
evaluation episodes per model, in the same layout.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cachesim.synth import benchmark_names
from cachesim.synth.generator import CONTINUATION, generate

BUNDLE_MODELS: tuple[str, ...] = ("gpt-5", "gpt-5-mini", "gpt-5-nano")
TRAIN_EPISODES: dict[str, int] = {"tdw-mat": 4, "tdw-cook": 2, "tdw-game": 1, "behavior-1k": 4}
"""Prefill episodes per benchmark, as in the paper."""
PAPER_EVAL_EPISODES: dict[str, int] = {"tdw-mat": 44, "tdw-cook": 18, "tdw-game": 9, "behavior-1k": 36}
"""Evaluation episodes per benchmark and model, as in the paper (its Table 2)."""


@dataclass(frozen=True)
class BundleConfig:
    """What the bundle holds; the defaults are the shipped corpus. ``eval_episodes`` is one
    count for every benchmark or a count per benchmark (``default_eval_episodes`` for others)."""

    eval_episodes: int | dict[str, int] = 5
    seed: int = 0
    continuation: float = CONTINUATION
    """How far failed evaluation episodes are continued, in budgets (format 1.3; 0: not at all)."""
    models: tuple[str, ...] = BUNDLE_MODELS
    train_episodes: dict[str, int] = field(default_factory=lambda: dict(TRAIN_EPISODES))
    default_train_episodes: int = 2
    default_eval_episodes: int = 5

    def eval_for(self, bench: str) -> int:
        if isinstance(self.eval_episodes, int):
            return self.eval_episodes
        return self.eval_episodes.get(bench, self.default_eval_episodes)


PRESETS: dict[str, BundleConfig] = {
    "bundle": BundleConfig(),
    "paper": BundleConfig(eval_episodes=dict(PAPER_EVAL_EPISODES)),
}
"""Named corpora: ``bundle`` (the shipped ``traces/``, 5 evaluation episodes per cell) and
``paper`` (:data:`PAPER_EVAL_EPISODES`)."""
PAPER = PRESETS["paper"]


def build_bundle(out_dir: str | Path, cfg: BundleConfig | None = None,
                 benchmarks: Sequence[str] | None = None) -> list[Path]:
    """Write the corpus under ``out_dir`` for ``benchmarks`` (default: every registered one)."""
    cfg = cfg or BundleConfig()
    root = Path(out_dir)
    written: list[Path] = []
    for bench in benchmarks or benchmark_names():
        n_train = cfg.train_episodes.get(bench, cfg.default_train_episodes)
        for model in cfg.models:
            folder = root / bench / model
            paths = generate(bench, model, cfg.eval_for(bench), cfg.seed, folder, train_episodes=n_train,
                             continuation=cfg.continuation)
            keep = set(paths)
            for sub in (folder, folder / "train"):
                for stale in sub.glob("*.mcap"):
                    if stale not in keep:
                        stale.unlink()
            written += paths
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cachesim.synth.bundle", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, metavar="DIR", help="corpus root (the repository's traces/)")
    parser.add_argument("--benchmark", action="append", metavar="NAME",
                        help="only this benchmark (repeatable; default: all registered)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="bundle",
                        help="bundle: the shipped corpus (default); paper: the paper's episode counts")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    paths = build_bundle(args.out, PRESETS[args.preset], benchmarks=args.benchmark)
    size = sum(p.stat().st_size for p in paths)
    benches = sorted({p.relative_to(args.out).parts[0] for p in paths})
    print(f"wrote {len(paths)} episodes ({size / 1e6:.1f} MB) of {', '.join(benches)} to {args.out} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

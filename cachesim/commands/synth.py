"""``cachesim synth``: write calibrated synthetic episodes of one benchmark and planner model."""

from __future__ import annotations

import argparse
from pathlib import Path

from cachesim.errors import ConfigError
from cachesim.llm_models import MODELS
from cachesim.synth import benchmark_names
from cachesim.synth.generator import generate


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth", help="generate synthetic episode traces",
        description="Generate seeded, deterministic episodes from a benchmark's calibrated task model. "
                    "Episode k is the same whatever --episodes is; training episodes (for cache "
                    "prefill) come from a disjoint seed stream and go to OUT/train.",
    )
    p.add_argument("--benchmark", required=True, metavar="NAME",
                   help=f"benchmark profile ({', '.join(benchmark_names()) or 'none registered'})")
    p.add_argument("--model", default="gpt-5", metavar="NAME",
                   help=f"planner model preset ({', '.join(sorted(MODELS))}; default gpt-5)")
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    p.add_argument("--train-episodes", type=int, default=0, metavar="N",
                   help="training episodes for cache prefill, written to OUT/train (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0; got {args.seed}")
    paths = generate(args.benchmark, args.model, args.episodes, args.seed, args.out,
                     train_episodes=args.train_episodes)
    for path in paths:
        print(path)
    n_train = args.train_episodes
    print(f"wrote {len(paths) - n_train} evaluation and {n_train} training episodes of "
          f"{args.benchmark} ({args.model}, seed {args.seed}) to {args.out}")
    return 0

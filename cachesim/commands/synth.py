"""``cachesim synth``: write calibrated synthetic episodes of one benchmark and planner model."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from cachesim.commands import COMMANDS, add_model_file_option, load_model_files
from cachesim.errors import ConfigError
from cachesim.llm_models import MODELS
from cachesim.seeds import seed_arg

# The generator and the benchmark profiles (polars, the trace writer) are imported by run():
# ``cachesim synth --help`` loads neither.


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth", help=COMMANDS["synth"],
        description="Generate seeded, deterministic episodes from a benchmark's calibrated task model. "
                    "Episode k is the same whatever --episodes is; training episodes (for cache "
                    "prefill) come from a disjoint seed stream and go to OUT/train.",
    )
    p.add_argument("--benchmark", metavar="NAME",
                   help="benchmark profile (tdw-mat, tdw-cook, tdw-game, behavior-1k, or a registered one; an "
                        "unknown name lists them); required without --preset, which otherwise writes every benchmark")
    p.add_argument("--preset", metavar="NAME",
                   help="a whole corpus, every benchmark x model in OUT/<benchmark>/<model>/ with train/ "
                        "episodes: 'paper' (44 / 18 / 9 / 36 evaluation and 4 / 2 / 1 / 4 training "
                        "episodes for tdw-mat / tdw-cook / tdw-game / behavior-1k) or 'bundle' (the shipped "
                        "traces/); --seed applies, --model/--episodes/--train-episodes do not")
    p.add_argument("--model", default="gpt-5", metavar="NAME",
                   help=f"planner model preset ({', '.join(sorted(MODELS))}; default gpt-5), or one of --model-file")
    add_model_file_option(p)
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes (default 20)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    p.add_argument("--train-episodes", type=int, default=0, metavar="N",
                   help="training episodes for cache prefill, written to OUT/train (default 0)")
    p.add_argument("--continuation", type=float, default=None, metavar="BUDGETS",
                   help="continue an evaluation episode that runs out of budget to BUDGETS x its step budget "
                        "(format 1.3: what its planner would have done with more budget, so that a strategy "
                        "spending fewer steps can finish the task; 0: do not; default 4, the generator's CONTINUATION)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cachesim.synth import get_profile
    from cachesim.synth.bundle import PRESETS, build_bundle
    from cachesim.synth.generator import CONTINUATION, check_continuation, check_request, generate
    from cachesim.trace import manifest
    from cachesim.trace.reader import trace_paths

    continuation = CONTINUATION if args.continuation is None else args.continuation
    load_model_files(args)
    if args.preset is None and args.benchmark is None:
        raise ConfigError("--benchmark is required without --preset")
    # Refuse a bad request before anything is written.
    if args.preset is None:
        check_request(args.benchmark, args.model, args.episodes, args.train_episodes, continuation)
    elif args.preset not in PRESETS:
        raise ConfigError(f"--preset: unknown preset {args.preset!r} (known: {', '.join(sorted(PRESETS))})")
    else:
        check_continuation(continuation)
        if args.benchmark is not None:
            get_profile(args.benchmark)
    manifest.begin(args.out)   # a run stopped from here on leaves a folder marked unfinished
    if args.preset is not None:
        cfg = dataclasses.replace(PRESETS[args.preset], seed=args.seed, continuation=continuation)
        paths = build_bundle(args.out, cfg, benchmarks=[args.benchmark] if args.benchmark else None)
        manifest.finish(args.out, trace_paths(args.out, include_train=True, check_manifest=False))
        n_train = sum(1 for p in paths if p.parent.name == "train")
        print(f"wrote {len(paths) - n_train} evaluation and {n_train} training episodes (preset {args.preset}, "
              f"seed {args.seed}) to {args.out}")
        return 0
    paths = generate(args.benchmark, args.model, args.episodes, args.seed, args.out,
                     train_episodes=args.train_episodes, continuation=continuation)
    manifest.finish(args.out, trace_paths(args.out, include_train=True, check_manifest=False))
    for path in paths:
        print(path)
    n_train = args.train_episodes
    print(f"wrote {len(paths) - n_train} evaluation and {n_train} training episodes of "
          f"{args.benchmark} ({args.model}, seed {args.seed}) to {args.out}")
    return 0

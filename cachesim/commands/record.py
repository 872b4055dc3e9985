"""``cachesim record SOURCE ...``: record episodes of a third-party environment as v1 traces.

``cachesim record babyai --level BabyAI-BossLevel-v0 --episodes 50 --seed 0 --model gpt-5
--out DIR`` runs minigrid's BabyAI level with its ``BabyAIBot`` as the planner and writes one
MCAP episode per run (see :mod:`cachesim.envs.babyai`). The environment is an optional extra;
without it the command says how to install it and exits 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

from cachesim.commands import COMMANDS
from cachesim.errors import ConfigError
from cachesim.llm_models import MODELS
from cachesim.seeds import seed_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help=COMMANDS["record"],
                       description="Run a third-party embodied environment with its own planner and "
                                   "write one v1 MCAP trace per episode.")
    sources = p.add_subparsers(dest="source", metavar="SOURCE")
    sources.required = True
    b = sources.add_parser(
        "babyai", help="BabyAI levels (minigrid) planned by BabyAIBot",
        description="Record BabyAI episodes planned by minigrid's BabyAIBot: every change of the bot's "
                    "active subgoal is a decision; the LLM calls are simulated from the named model's "
                    "preset (and say so in each episode's provenance). Needs pip install -e '.[envs]' in the cachesim checkout.")
    b.add_argument("--level", action="append", metavar="LEVEL",
                   help="a BabyAI level id that minigrid registers (repeat for several); "
                        "default BabyAI-BossLevel-v0")
    b.add_argument("--episodes", type=int, default=10, help="episodes per level (default 10)")
    b.add_argument("--seed", type=seed_arg, default=0, help="base seed; episode k uses (seed, k, level) (default 0)")
    b.add_argument("--model", default="gpt-5", choices=sorted(MODELS),
                   help="planner model whose preset draws the simulated LLM calls (default gpt-5)")
    b.add_argument("--error-rate", default="0", metavar="RATE",
                   help="probability of a wrong answer before each of the bot's decisions, or 'model' "
                        "for the model preset's waste_rate (default 0)")
    b.add_argument("--latency-family", default="behavior",
                   help="latency preset family: behavior (text prompts, default) or tdw")
    b.add_argument("--seconds-per-step", type=float, default=1.0,
                   help="assumed duration of one primitive action, seconds (default 1.0)")
    b.add_argument("--out", metavar="DIR", help="output directory for the .mcap files")
    b.add_argument("--list-levels", action="store_true", help="print every BabyAI level id and exit")
    b.set_defaults(func=run_babyai)


def _error_rate(text: str, model: str) -> float:
    from cachesim.envs.babyai import error_rate_of

    if text == "model":
        return error_rate_of(model)
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--error-rate must be a number in [0, 1) or 'model'; got {text!r}") from None


def run_babyai(args: argparse.Namespace) -> int:
    from cachesim.envs.babyai import (
        DEFAULT_LEVEL,
        BabyAIConfig,
        babyai_levels,
        check_level,
        record_babyai,
    )

    if args.list_levels:
        print("\n".join(babyai_levels()))
        return 0
    if not args.out:
        raise ConfigError("--out DIR is required (where the .mcap files go)")
    levels = args.level or [DEFAULT_LEVEL]
    for level in levels:
        check_level(level)
    base = BabyAIConfig(level=levels[0], episodes=args.episodes, seed=args.seed, model=args.model,
                        error_rate=_error_rate(args.error_rate, args.model),
                        latency_family=args.latency_family, seconds_per_step=args.seconds_per_step)
    for level in levels:
        start = time.perf_counter()
        paths = record_babyai(replace(base, level=level), args.out)
        took = time.perf_counter() - start
        rate = f", {len(paths) / took:.1f} episodes/s" if took > 0 and paths else ""
        print(f"{level}: {len(paths)} episodes -> {args.out} ({took:.2f} s{rate})", file=sys.stderr)
    return 0

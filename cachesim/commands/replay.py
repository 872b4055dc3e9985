"""``cachesim replay TRACES... --strategy sync,parallel,speculative,agenticcache``: Table 2.

Replays every trace with each strategy and prints one row per strategy (success rate, wall-clock
latency in hours, tokens, cost, cache hit rate), then one row per benchmark x model x strategy
(and each strategy pooled) with the mean per episode of success, latency and tokens, their 95 %
confidence intervals over episodes and the p50/p90/p99 of per-episode latency
(:mod:`cachesim.report`). ``--json`` prints one JSON object with a ``schema_version``, under
``strategies`` each strategy's aggregates and resolved configuration, under ``groups`` and
``pooled`` the same rows. ``--out DIR`` writes a run folder: ``config.json`` (the arguments and
each strategy's resolved configuration), ``totals.json`` (the JSON object), ``episodes.parquet``,
``agents.parquet``, ``groups.parquet`` and, with ``--events``, ``events.parquet``. The same
arguments and seed print and write the same bytes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cachesim.commands import COMMANDS, add_model_file_option, load_model_files
from cachesim.engine_config import BLOCKING_MODES, EngineConfig
from cachesim.errors import ConfigError
from cachesim.fileio import PARQUET_MAGIC, atomic_write, check_output
from cachesim.seeds import seed_arg

if TYPE_CHECKING:
    import polars as pl

# What replays (polars, the trace reader, the engine and its numba kernels) is imported by the
# functions that need it: ``cachesim replay --help`` loads none of it.

SCHEMA_VERSION = 1
DEFAULT_STRATEGIES = "sync,parallel,speculative,agenticcache"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", help=COMMANDS["replay"],
        description="Replay recorded episodes through planning strategies (sync, parallel, speculative, "
                    "agenticcache, or a registered plug-in) with a simulated LLM delay model, and compare "
                    "success rate, wall-clock latency, tokens, cost and cache hit rate.")
    p.add_argument("traces", nargs="+", metavar="TRACES", help="trace files, or directories searched for *.mcap")
    p.add_argument("--strategy", default=DEFAULT_STRATEGIES,
                   help=f"comma-separated strategy names (default: {DEFAULT_STRATEGIES})")
    p.add_argument("--policy", default=None,
                   help="policy spec for strategies that use one, e.g. 'agenticcache:order=3;capacity=20' "
                        "(options separated by ';'), or 'oracle' (default: the strategy's own)")
    # One value per --prefill (repeatable): a list-taking option would swallow the TRACES after it.
    p.add_argument("--prefill", action="append", default=None, metavar="TRAIN",
                   help="warm-start the cache from training traces (a file or directory) or a prefill JSON file; "
                        "repeat for more; training traces found under TRACES are not replayed (default: cold start)")
    p.add_argument("--delay", default="recorded",
                   help="LLM delay model spec: recorded, constant[:seconds=S], lognormal, ttft+tpot, empirical, "
                        "queue:base=MODEL,slots=K|rpm=R (default: recorded)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of every random draw (default: 0)")
    p.add_argument("--set", dest="options", action="append", default=[], metavar="STRATEGY.KEY=VALUE",
                   help="a strategy option, e.g. agenticcache.updates=false or speculative.depth=2 (repeatable)")
    p.add_argument("--blocking", choices=BLOCKING_MODES, default=EngineConfig().blocking,
                   help="world: a blocking LLM wait pauses the environment for every agent (the recorded "
                        "synchronous loop); agent: only the waiting agent idles (default: %(default)s)")
    p.add_argument("--undo-steps", type=int, default=0, help="steps spent undoing a wrong plan (default: 0)")
    p.add_argument("--skip-unproductive", action=argparse.BooleanOptionalAction, default=EngineConfig().skip_unproductive,
                   help="a plan the recorded planner did not choose that is the agent's next productive one "
                        "serves it and skips the unproductive decisions before it (docs/model.md; default: on)")
    p.add_argument("--reorder", action=argparse.BooleanOptionalAction, default=EngineConfig().reorder,
                   help="such a plan may serve a later productive decision before the agent's next sub-goal, out "
                        "of order (docs/model.md; default: on)")
    p.add_argument("--model", default=None, help="planner model queried (default: each trace's own)")
    add_model_file_option(p)
    p.add_argument("--prices", default=None, metavar="FILE", help="JSON {model: [usd_in_per_1M, usd_out_per_1M]} added to the defaults")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--events", default=None, metavar="OUT.parquet", help="write the per-decision event log of every strategy")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write a run folder: config.json, totals.json, episodes/agents/groups.parquet "
                        "(and events.parquet with --events); DIR must not exist or be empty")
    p.set_defaults(func=run)


def _options(items: list[str], strategies: list[str]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {s: {} for s in strategies}
    for item in items:
        key, eq, value = item.partition("=")
        name, dot, opt = key.partition(".")
        if not eq or not dot or not opt:
            raise ConfigError(f"--set expects STRATEGY.KEY=VALUE; got {item!r}")
        if name not in out:
            raise ConfigError(f"--set {item!r}: strategy {name!r} is not among --strategy ({', '.join(strategies)})")
        out[name][opt.strip()] = value.strip()
    return out


def _spec(name: str, opts: dict[str, str]) -> str:
    return name if not opts else name + ":" + ",".join(f"{k}={v}" for k, v in opts.items())


def table2(rows: dict[str, dict[str, Any]], has_cache: dict[str, bool]) -> str:
    head = ("strategy", "SR", "latency h", "tokens", "in", "out", "cost $", "calls", "hit rate", "wrong", "misses")
    body = []
    for name, t in rows.items():
        body.append((
            name, f"{t['success_rate']:.3f}", f"{t['latency_s'] / 3600:.2f}",
            f"{t['input_tokens'] + t['output_tokens']:,}", f"{t['input_tokens']:,}", f"{t['output_tokens']:,}",
            f"{t['cost_usd']:.2f}", f"{t['llm_calls']:,}",
            f"{t['hit_rate']:.3f}" if has_cache[name] else "-",
            f"{t['wrong_hits']:,}" if has_cache[name] else "-", f"{t['misses']:,}",
        ))
    widths = [max(len(r[k]) for r in [head, *body]) for k in range(len(head))]

    def fmt(r: tuple[str, ...]) -> str:
        return "  ".join(c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(r, widths, strict=True)))

    return "\n".join([fmt(head), *map(fmt, body)])


def _ci(mean: float, lo: float | None, hi: float | None, fmt: str) -> tuple[str, str]:
    return fmt.format(mean), "-" if lo is None or hi is None else "±" + fmt.format((hi - lo) / 2)


def groups_table(rows: list[dict[str, Any]]) -> str:
    """The per-group rows as text: means per episode with the half-width of their 95 % interval
    (the t interval is symmetric), and latency percentiles in seconds."""
    head = ("benchmark", "model", "strategy", "n", "SR", "±", "latency s", "±", "tokens", "±",
            "p50 s", "p90 s", "p99 s")
    body = []
    for r in rows:
        body.append((
            r["benchmark"] or "all", r["model"] or "all", r["strategy"], str(r["episodes"]),
            *_ci(r["success"], r["success_lo"], r["success_hi"], "{:.3f}"),
            *_ci(r["latency_s"], r["latency_s_lo"], r["latency_s_hi"], "{:,.0f}"),
            *_ci(r["tokens"], r["tokens_lo"], r["tokens_hi"], "{:,.0f}"),
            *(f"{r[f'latency_p{q}']:,.0f}" for q in (50, 90, 99)),
        ))
    widths = [max(len(x[k]) for x in [head, *body]) for k in range(len(head))]

    def fmt(r: tuple[str, ...]) -> str:
        return "  ".join(c.ljust(w) if k < 3 else c.rjust(w) for k, (c, w) in enumerate(zip(r, widths, strict=True)))

    return "\n".join([fmt(head), *map(fmt, body)])


def _frames(results: dict[str, Any], models: list[str]) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Every strategy's per-episode and per-agent frames in one each, with ``strategy`` and
    ``model`` (the planner queried: ``--model`` or each trace's own) in front."""
    import polars as pl

    eps, agents = [], []
    for n, r in results.items():
        e = r.episodes.with_columns(pl.lit(n).alias("strategy"), pl.Series("model", models))
        eps.append(e.select("strategy", "benchmark", "model", *[c for c in e.columns if c not in ("strategy", "benchmark", "model")]))
        per_ep = e.select("episode", "benchmark", "model")
        a = r.summary.join(per_ep, on="episode", how="left", maintain_order="left").with_columns(pl.lit(n).alias("strategy"))
        agents.append(a.select("strategy", "benchmark", "model", *[c for c in a.columns if c not in ("strategy", "benchmark", "model")]))
    return pl.concat(eps), pl.concat(agents)


def _stats(episodes: pl.DataFrame) -> pl.DataFrame:
    """Rows per benchmark x model x strategy, then each strategy pooled (benchmark and model null)."""
    import polars as pl

    from cachesim.report import episode_stats

    keys = ["benchmark", "model", "strategy"]
    first_seen = [pl.col(c).replace_strict({v: k for k, v in enumerate(dict.fromkeys(episodes[c].to_list()))},
                                           return_dtype=pl.Int64) for c in keys]
    groups = episode_stats(episodes, keys).sort(first_seen)   # traces' order, then --strategy's
    pooled = episode_stats(episodes, ["strategy"]).with_columns(
        pl.lit(None, dtype=pl.String).alias("benchmark"), pl.lit(None, dtype=pl.String).alias("model"))
    return pl.concat([groups, pooled.select(groups.columns)])


def write_run_folder(out: str, config: dict[str, Any], doc: dict[str, Any], frames: dict[str, pl.DataFrame]) -> Path:
    """Write the run folder ``out`` whole or not at all: every file goes into a temporary folder
    beside it, renamed to ``out`` at the end. ``out`` must not exist, or be an empty folder."""
    import os
    import tempfile

    final = Path(out)
    if final.exists() and (not final.is_dir() or any(final.iterdir())):
        raise ConfigError(f"--out {out}: exists and is not an empty folder; give a new folder for each run")
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)
        for name, obj in (("config", config), ("totals", doc)):
            (tmp / f"{name}.json").write_text(json.dumps(obj, sort_keys=True, indent=2, allow_nan=False) + "\n",
                                              encoding="utf-8")
        for name, frame in frames.items():
            frame.write_parquet(tmp / f"{name}.parquet")
        if final.exists():
            final.rmdir()
        os.replace(tmp, final)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def run(args: argparse.Namespace) -> int:
    import polars as pl

    from cachesim.metrics import AGGREGATE_KEYS
    from cachesim.pricing import PriceTable
    from cachesim.replay import replay
    from cachesim.strategies import STRATEGIES
    from cachesim.trace import read_episodes, trace_paths, without_training
    from cachesim.trace.reader import some_traces

    load_model_files(args)

    names = [s.strip() for s in args.strategy.split(",") if s.strip()]
    if not names:
        raise ConfigError("--strategy: give at least one strategy name")
    if len(set(names)) != len(names):
        raise ConfigError(f"--strategy names must be distinct; got {args.strategy!r}")
    for n in names:
        STRATEGIES.get(n)
    opts = _options(args.options, names)
    paths = trace_paths(args.traces)
    if args.prefill:
        paths = without_training(paths, trace_paths([x for x in args.prefill if not str(x).lower().endswith(".json")]))
    if args.events:
        inputs = [*paths, *(args.prefill or []), *([args.prices] if args.prices else [])]
        check_output(args.events, option="--events", inputs=inputs, magic=PARQUET_MAGIC, kind="Parquet file")
    episodes = list(read_episodes(some_traces(paths, args.traces)))
    prices = PriceTable.load(args.prices) if args.prices else None
    engine = EngineConfig(blocking=args.blocking, undo_steps=args.undo_steps, skip_unproductive=args.skip_unproductive,
                          reorder=args.reorder)
    policy = args.policy.replace(";", ",") if args.policy else None
    results = {}
    for n in names:
        cfg_cls = STRATEGIES.get(n)
        uses_policy = getattr(cfg_cls, "uses_policy", False)
        results[n] = replay(
            episodes, strategy=_spec(n, opts[n]), policy=policy if uses_policy else None, delay=args.delay,
            seed=args.seed, prefill=args.prefill if uses_policy else None, engine=engine, prices=prices,
            target_model=args.model, record_events=bool(args.events),
        )
    events = None
    if args.events:
        frames = [r.events.with_columns(pl.lit(n).alias("strategy")).select("strategy", *r.events.columns)
                  for n, r in results.items() if r.events.height]
        events = pl.concat(frames) if frames else pl.DataFrame()
        atomic_write(args.events, events.write_parquet)
    totals = {n: r.totals for n, r in results.items()}
    models = [args.model or ep.info.planner_model for ep in episodes]
    per_episode, per_agent = _frames(results, models)
    stats = _stats(per_episode)
    rows = stats.to_dicts()
    doc = {
        "schema_version": SCHEMA_VERSION,
        "traces": list(args.traces),
        "episodes": len(episodes),
        "seed": args.seed,
        "delay": args.delay,
        "blocking": args.blocking,
        "keys": list(AGGREGATE_KEYS),
        "strategies": {n: r.to_json() for n, r in results.items()},
        "groups": [r for r in rows if r["benchmark"] is not None],
        "pooled": {r["strategy"]: {k: v for k, v in r.items() if k not in ("benchmark", "model", "strategy")}
                   for r in rows if r["benchmark"] is None},
    }
    if args.out:
        config = {"arguments": {k: v for k, v in sorted(vars(args).items()) if k not in ("func", "json", "out")},
                  "strategies": {n: r.config for n, r in results.items()}}
        frames = {"episodes": per_episode, "agents": per_agent, "groups": stats}
        if events is not None:
            frames["events"] = events
        write_run_folder(args.out, config, doc, frames)
    if args.json:
        json.dump(doc, sys.stdout, sort_keys=True, indent=2, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    has_cache = {n: bool(results[n].config.get("policy")) for n in names}
    print(f"{len(episodes)} episodes, delay {args.delay}, blocking {args.blocking}, seed {args.seed}")
    print(table2(totals, has_cache))
    print()
    print("per episode: mean ± half-width of the 95 % confidence interval over episodes; latency percentiles")
    print(groups_table(rows))
    return 0

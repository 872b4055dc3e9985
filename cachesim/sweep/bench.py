"""Sweep and scale benchmarks: the ``sweep`` and ``scale`` rows of ``make bench``.

    python -m cachesim.sweep.bench [--workdir DIR] [--only sweep|scale|moonshot] [--scales 1,10,100] [--profile]

``sweep``: 100 configurations (the AgenticCache ablation, 4, x 25 LLM latency scales) on 50
TDW-MAT-like episodes of 3000 steps (``cachesim synth``, gpt-5, seed 0, warm start from 4
training episodes), run by :func:`~cachesim.sweep.run_sweep` with 1 and with 2 workers, each
into a fresh results folder, timed end to end (pool start, decoding, replay, Parquet writes).
Each figure is the best of ``--repeat`` runs (3), interleaved, except the first 2-worker run of
the process, reported on its own: it includes starting the pool's server process, which imports
cachesim once. A 400-configuration sweep (100 latency scales) is timed once with 1 and 2
workers, to show the scaling once starting the workers weighs less. The 100 x 50 figure is the whole ``cachesim sweep --workers 2`` command, timed
from outside (interpreter start, imports, validation, the run and the summary).
The reference of the 1-worker figure is the same 100 replays called in a plain loop on episodes
decoded beforehand (the engine alone); of the 2-worker figure, the 1-worker run (scaling
efficiency = speedup / 2). What the machine itself gives two processes is measured alongside:
two such loops in two processes started together, against one (a virtual machine's two cores,
or a neighbour's load, can give well under 2x). ``--profile`` prints where the 1-worker run
spends its time.

``scale``: the bundled corpus (``make traces``: 4 benchmarks x 3 models) generated with 10x and
100x its evaluation episodes, swept with Sync and AgenticCache (2 trials per corpus) on one
worker, in a fresh process each (peak memory is the process's maximum resident set during the
sweep, before its rows are read back), once
streaming (episodes decoded a batch at a time) and once keeping every corpus decoded. Time per
decision and peak memory are compared with the 1x corpus: linear cost is a time-per-decision
ratio near 1, flat memory a memory ratio near 1.

``moonshot``: 10,000 configurations (:data:`MOONSHOT_TOML`) over the paper-sized corpus
(``cachesim synth --preset paper``: 44 / 18 / 9 / 36 evaluation episodes per model), run by
:func:`~cachesim.sweep.run_sweep` with 2 workers; the goal is 60 s.

Generated corpora are kept in ``--workdir`` (default: a temporary folder) and reused when the
folder already holds them. Nothing here asserts a speed; the numbers are printed.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

SWEEP_EPISODES = 50
SWEEP_TRAIN = 4
SCALES = (1, 10, 100)
COLUMNS = ("part", "case", "figure", "reference", "ratio")


SWEEP_TOML = """
[sweep]
name = "bench"

[[corpus]]
name = "tdw-mat"
traces = "{corpus}/*.mcap"
prefill = "{corpus}/train"

[[strategy]]
name = "agenticcache"
updates = [false, true]
replacement = [false, true]

[[delay]]
name = "recorded"
scale = {{ start = 0.25, stop = 4.0, num = {scales}, log = true }}
"""
"""The sweep: 4 ablation settings x ``scales`` latency scales (25: 100 configurations)."""
LARGE_SCALES = 100
"""The larger sweep (400 configurations), where starting the workers weighs less."""


def sweep_toml(corpus: Path, scales: int = 25) -> str:
    return SWEEP_TOML.format(corpus=corpus.resolve().as_posix(), scales=scales)


def sweep_doc(corpus: Path, scales: int = 25) -> dict[str, Any]:
    return tomllib.loads(sweep_toml(corpus, scales))


def scale_doc(bundle: Path) -> dict[str, Any]:
    return {
        "sweep": {"name": "scale"},
        "corpus": [{"each": str(bundle / "*" / "*"), "prefill": "train"}],
        "strategy": [{"name": "sync"}, {"name": "agenticcache"}],
    }


def ensure_sweep_corpus(work: Path) -> Path:
    from cachesim.synth.generator import generate

    root = work / f"tdw-mat-{SWEEP_EPISODES}"
    if len(list(root.glob("*.mcap"))) != SWEEP_EPISODES or len(list((root / "train").glob("*.mcap"))) != SWEEP_TRAIN:
        shutil.rmtree(root, ignore_errors=True)
        generate("tdw-mat", "gpt-5", SWEEP_EPISODES, 0, root, train_episodes=SWEEP_TRAIN)
    return root


def ensure_bundle(work: Path, factor: int) -> Path:
    from cachesim.synth.bundle import BundleConfig, build_bundle

    cfg = BundleConfig()
    cfg = BundleConfig(eval_episodes=cfg.eval_episodes * factor)
    root = work / f"bundle-x{factor}"
    stamp = root / ".complete"
    if not stamp.is_file() or stamp.read_text() != repr(cfg):
        shutil.rmtree(root, ignore_errors=True)
        build_bundle(root, cfg)
        stamp.write_text(repr(cfg))
    return root


# -- sweep ---------------------------------------------------------------------------------------


def replay_loop(corpus: Path) -> tuple[float, int, int]:
    """The sweep's replays in a plain loop in this process, on episodes decoded beforehand:
    ``(seconds, trials, decisions)``."""
    from cachesim.replay import replay
    from cachesim.sweep import plan_from_dict
    from cachesim.trace import read_episodes

    plan = plan_from_dict(sweep_doc(corpus))
    eps = list(read_episodes(sorted(corpus.glob("*.mcap"))))
    warm = plan.warm_starts[("tdw-mat", 2)]
    t0 = time.perf_counter()
    decisions = 0
    for t in plan.trials:
        r = replay(eps, strategy=t.strategy, policy=t.policy, delay=t.delay, seed=t.seed, prefill=warm,
                   engine=t.engine, record_events=False)
        decisions += r.totals["decisions"]
    return time.perf_counter() - t0, len(plan.trials), decisions


def _loops_at_once(corpus: Path, n: int) -> list[float]:
    """``n`` replay loops in ``n`` fresh processes started together: each one's seconds."""
    procs = [subprocess.Popen([sys.executable, "-m", "cachesim.sweep.bench", "--loop", str(corpus)],
                              stdout=subprocess.PIPE, text=True) for _ in range(n)]
    out = []
    for p in procs:
        stdout, _ = p.communicate()
        if p.returncode:
            raise RuntimeError("replay loop process failed")
        out.append(json.loads(stdout.strip().splitlines()[-1])["seconds"])
    return out


def warm_up(corpus: Path) -> None:
    """Replay one episode with each engine path once, so that a compiled kernel's first-call
    cost (compiling, or loading it from the on-disk cache) is not timed."""
    from cachesim.replay import replay

    ep = sorted(corpus.glob("*.mcap"))[:1]
    for strategy in ("sync", "agenticcache"):
        replay(ep, strategy=strategy, prefill=corpus / "train", record_events=False)


def bench_sweep(work: Path, profile: bool = False, repeat: int = 3) -> list[tuple[str, ...]]:
    from cachesim.sweep import plan_from_dict, run_sweep

    corpus = ensure_sweep_corpus(work)
    warm_up(corpus)
    plan = plan_from_dict(sweep_doc(corpus))
    n = len(plan.trials)

    def sweep(workers: int, prof: cProfile.Profile | None = None, which: Any = plan) -> float:
        out = work / f"sweep-out-{workers}"
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        if prof is not None:
            prof.enable()
        res = run_sweep(which, out, workers=workers)
        if prof is not None:
            prof.disable()
        elapsed = time.perf_counter() - t0
        shutil.rmtree(out, ignore_errors=True)
        if res.ran != len(which.trials):
            raise RuntimeError(f"sweep ran {res.ran} of {len(which.trials)} trials")
        return elapsed

    toml = work / "bench.toml"
    toml.write_text(sweep_toml(corpus), encoding="utf-8")
    out = work / "sweep-out-cli"
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "cachesim.cli", "sweep", str(toml), "--out", str(out), "--workers", "2",
                    "--quiet"], check=True, capture_output=True)
    command = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    cold = sweep(2)
    times: dict[str, list[float]] = {"loop": [], "pair": [], "1": [], "2": []}
    decisions = 0
    for _ in range(repeat):
        loop_s, _, decisions = replay_loop(corpus)
        times["loop"].append(loop_s)
        times["pair"].append(max(_loops_at_once(corpus, 2)))
        times["1"].append(sweep(1))
        times["2"].append(sweep(2))
    large = plan_from_dict(sweep_doc(corpus, LARGE_SCALES))
    big1, big2 = sweep(1, which=large), sweep(2, which=large)
    if profile:
        prof = cProfile.Profile()
        sweep(1, prof)
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(25)
        print(buf.getvalue(), file=sys.stderr)
    best = {k: min(v) for k, v in times.items()}
    what = f"{n} trials x {SWEEP_EPISODES} ep"
    rl, rpair, r1, r2, rc = n / best["loop"], 2 * n / best["pair"], n / best["1"], n / best["2"], n / cold
    s2, sc, spair = r2 / r1, rc / r1, rpair / rl
    return [
        ("sweep", f"1 worker, {what}", f"{r1:.2f} trials/s", f"replay loop {rl:.2f} trials/s", f"{r1 / rl:.2f}"),
        ("sweep", f"2 workers, {what}", f"{r2:.2f} trials/s", f"1 worker {r1:.2f} trials/s",
         f"{s2:.2f} (efficiency {s2 / 2:.2f})"),
        ("sweep", "2 workers, first pool of the process", f"{rc:.2f} trials/s", f"1 worker {r1:.2f} trials/s",
         f"{sc:.2f} (efficiency {sc / 2:.2f})"),
        ("sweep", f"2 workers, {len(large.trials)} trials x {SWEEP_EPISODES} ep", f"{len(large.trials) / big2:.2f} trials/s",
         f"1 worker {len(large.trials) / big1:.2f} trials/s", f"{big1 / big2:.2f} (efficiency {big1 / big2 / 2:.2f})"),
        ("sweep", "machine: 2 replay loops at once", f"{rpair:.2f} trials/s", f"1 loop {rl:.2f} trials/s",
         f"{spair:.2f} (efficiency {spair / 2:.2f})"),
        ("sweep", f"`cachesim sweep`, {what} x 3000 steps, 2 workers", f"{command:.1f} s", "goal 60 s",
         f"{command / 60:.2f}"),
        ("sweep", "replay loop, 1 core", f"{decisions / best['loop']:,.0f} decisions/s", f"{decisions:,} decisions",
         "-"),
    ]


# -- scale ---------------------------------------------------------------------------------------


def scale_child(bundle: Path, stream: bool) -> dict[str, Any]:
    """One scale measurement, in this (fresh) process."""
    from cachesim.sweep import plan_from_dict, run_sweep

    warm_up(next(d for d in sorted(bundle.glob("*/*")) if d.is_dir()))
    base_mb = _maxrss_mb()
    plan = plan_from_dict(scale_doc(bundle))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(plan, Path(tmp) / "out", workers=1, stream=stream)
        elapsed = time.perf_counter() - t0
        peak = _maxrss_mb()
    return {"elapsed_s": elapsed, "decisions": res.decisions, "trials": res.ran,
            "episodes": sum(len(c.traces) for c in plan.corpora.values()), "peak_mb": peak, "import_mb": base_mb}


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def bench_scale(work: Path, scales: Sequence[int]) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    for mode in ("stream", "cached"):
        ref: dict[str, Any] | None = None
        for k in scales:
            bundle = ensure_bundle(work, k)
            out = subprocess.run([sys.executable, "-m", "cachesim.sweep.bench", "--child", str(bundle), "--mode", mode],
                                 check=True, capture_output=True, text=True)
            m = json.loads(out.stdout.strip().splitlines()[-1])
            us = m["elapsed_s"] / m["decisions"] * 1e6
            case = f"x{k} {mode}: {m['episodes']} ep, {m['trials']} trials"
            fig = f"{m['elapsed_s']:.1f} s, {us:.1f} us/decision, {m['peak_mb']:.0f} MB peak"
            if ref is None:
                ref = m
                rows.append(("scale", case, fig, f"{m['decisions']:,} decisions", "-"))
                continue
            ref_us = ref["elapsed_s"] / ref["decisions"] * 1e6
            rows.append(("scale", case, fig, f"x{scales[0]}: {ref_us:.1f} us/decision, {ref['peak_mb']:.0f} MB",
                         f"time/decision {us / ref_us:.2f}, memory {m['peak_mb'] / ref['peak_mb']:.2f}"))
    return rows


# -- table ---------------------------------------------------------------------------------------


# -- the moonshot: 10,000 configurations over the paper-sized corpus ----------------------------

MOONSHOT_TOML = """
[sweep]
name = "moonshot"

[[corpus]]
each = "{root}/*/*"

[[strategy]]
name = "agenticcache"
loop = "textbook"
updates = [false, true]
replacement = [false, true]
period_factor = {{ start = 0.5, stop = 5.0, num = 10 }}

[[delay]]
name = "recorded"
scale = {{ start = 0.25, stop = 4.0, num = {scales}, log = true }}
"""
"""4 ablation settings x 10 updater periods x ``scales`` latency scales (250: 10,000
configurations), each over every benchmark x model corpus. The textbook loop, whose periodic
updater the periods steer (the artifact's loops query back to back and ignore them), as in the
measurements before the loop models."""


def ensure_paper_corpus(work: Path) -> Path:
    """The paper-sized corpus (``cachesim synth --preset paper``, seed 0), generated once per
    generator version (a corpus of an older generator is written afresh)."""
    from cachesim.synth.generator import GENERATOR_VERSION

    root = work / "paper"
    stamp = root / ".complete"
    want = f"paper seed 0 generator {GENERATOR_VERSION}\n"
    if not stamp.is_file() or stamp.read_text() != want:
        shutil.rmtree(root, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "cachesim.cli", "synth", "--preset", "paper", "--seed", "0", "--out",
                        str(root)], check=True, capture_output=True)
        stamp.write_text(want)
    return root


def bench_moonshot(work: Path, scales: int = 250, workers: int = 2) -> list[tuple[str, ...]]:
    from cachesim.sweep import plan_from_dict, run_sweep

    root = ensure_paper_corpus(work)
    plan = plan_from_dict(tomllib.loads(MOONSHOT_TOML.format(root=root.resolve().as_posix(), scales=scales)))
    configs = len(plan.trials) // max(1, len({t.corpus for t in plan.trials}))
    out = work / "moonshot-out"
    shutil.rmtree(out, ignore_errors=True)
    warm_up(next(d for d in sorted(root.glob("*/*")) if d.is_dir()))
    print(f"[moonshot] start: {configs} configurations x {len(plan.corpora)} corpora = {len(plan.trials)} trials, "
          f"{workers} workers", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    res = run_sweep(plan, out, workers=workers)
    elapsed = time.perf_counter() - t0
    print(f"[moonshot] end: {elapsed:.1f} s", file=sys.stderr, flush=True)
    import polars as pl

    decisions = int(pl.read_parquet(out / "*.parquet")["decisions"].sum())
    shutil.rmtree(out, ignore_errors=True)
    if res.ran != len(plan.trials):
        raise RuntimeError(f"moonshot ran {res.ran} of {len(plan.trials)} trials")
    return [("moonshot", f"{configs} configs x paper corpus ({decisions / configs:,.0f} decisions each), "
             f"{workers} workers", f"{elapsed:.1f} s ({decisions / elapsed:,.0f} decisions/s)", "goal 60 s",
             f"{elapsed / 60:.2f}")]


def table(rows: list[tuple[str, ...]]) -> str:
    widths = [max(len(r[i]) for r in [COLUMNS, *rows]) for i in range(len(COLUMNS))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in [COLUMNS, *rows])


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cachesim.sweep.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--workdir", type=Path, default=None, help="keep generated corpora here (default: a temporary folder)")
    p.add_argument("--only", choices=("sweep", "scale", "moonshot"), default=None)
    p.add_argument("--moonshot-scales", type=int, default=250,
                   help="latency scales of the moonshot (250: 10,000 configurations)")
    p.add_argument("--scales", default=",".join(map(str, SCALES)), help="corpus factors (default 1,10,100)")
    p.add_argument("--profile", action="store_true", help="print a profile of the 1-worker sweep to stderr")
    p.add_argument("--repeat", type=int, default=3, help="runs per sweep figure, the best is kept (default 3)")
    p.add_argument("--child", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--loop", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--mode", choices=("stream", "cached"), default="stream", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.loop is not None:
        seconds, trials, decisions = replay_loop(args.loop)
        print(json.dumps({"seconds": seconds, "trials": trials, "decisions": decisions}))
        return 0
    if args.child is not None:
        print(json.dumps(scale_child(args.child, args.mode == "stream")))
        return 0
    scales = [int(x) for x in args.scales.split(",") if x.strip()]
    tmp = None
    if args.workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="cachesim-bench-")
        work = Path(tmp.name)
    else:
        work = args.workdir
        work.mkdir(parents=True, exist_ok=True)
    try:
        load = os.getloadavg()[0]
        print(f"sweep/scale benchmark on {os.cpu_count()} cores (load average {load:.2f} at start)", file=sys.stderr)
        rows: list[tuple[str, ...]] = []
        if args.only in (None, "sweep"):
            print("[sweep] start", file=sys.stderr, flush=True)
            rows += bench_sweep(work, profile=args.profile, repeat=max(1, args.repeat))
            print("[sweep] end", file=sys.stderr, flush=True)
        if args.only in (None, "scale"):
            print("[scale] start", file=sys.stderr, flush=True)
            rows += bench_scale(work, scales)
            print("[scale] end", file=sys.stderr, flush=True)
        if args.only in (None, "moonshot"):
            rows += bench_moonshot(work, scales=args.moonshot_scales)
        print(table(rows))
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())

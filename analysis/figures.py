"""Every figure and table of the paper that cachesim reproduces, from the bundled traces:
Figures 4, 5, 8, 9 and 10, Tables 2-6, a locality table and a latency-scaling figure and table
(not Figure 2 or Table 1).

    python -m analysis.figures figures/ [--traces traces] [--artifact DIR] [--limit N] [--seed 0]
                                        [--fidelity docs/fidelity.md] [--fidelity-corpus DIR]

Writes PNG + PDF per figure and Markdown + LaTeX per table under the output folder, and
``manifest.json`` (the inputs, the cachesim version and every file written). The published
cache files (``--artifact``, default ``../shared/artifact`` beside the repository) add the
paper's own successor counts to Figure 4 and the locality table; without them those show the
traces alone. The command line also rewrites ``docs/fidelity.md`` (:mod:`analysis.fidelity`),
computed on the paper-sized corpus (``.cache/traces-paper``) when it exists, else on the bundled
traces; :func:`main` writes it only when given ``fidelity_out``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import polars as pl

from analysis import (
    ablation,
    accuracy,
    cache,
    fidelity,
    locality,
    sensitivity,
    strategies,
    warmstart,
)
from analysis.output import save_figure, save_json, save_table
from analysis.runs import Bundle
from cachesim import __version__
from cachesim.errors import CachesimError

REPO = Path(__file__).resolve().parent.parent
DEFAULT_ARTIFACT = (REPO / ".." / "shared" / "artifact").resolve()
FIGURE4_MODEL = "gpt-5"
"""The published counts come from GPT-5 runs, so Figure 4 compares them with GPT-5 traces."""


def relative_to(path: str | os.PathLike[str], folder: str | os.PathLike[str]) -> str:
    """``path`` relative to ``folder`` (``../traces`` for the bundle seen from ``figures/``),
    with forward slashes."""
    return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main(out_dir: str | os.PathLike[str], *, traces: str | os.PathLike[str] = REPO / "traces",
         artifact: str | os.PathLike[str] | None = DEFAULT_ARTIFACT, limit: int | None = None, seed: int = 0,
         long_factor: float = 2.0, scale_models: tuple[str, ...] = ("gpt-5",),
         fidelity_out: str | os.PathLike[str] | None = None,
         fidelity_corpus: str | os.PathLike[str] | None = None) -> list[Path]:
    """Write every figure and table under ``out_dir``; returns the files written.

    ``limit``: use only the first ``limit`` evaluation episodes of each benchmark x model
    folder. ``artifact``: the published data folder, or None to leave it out (a missing folder
    is left out too, with a note). ``long_factor``: step-budget factor of Table 4's
    long-horizon episodes. ``scale_models``: the models of the latency-scaling figure.
    ``fidelity_out``: also write the fidelity page there (:func:`analysis.fidelity.write_fidelity`),
    computed on ``fidelity_corpus`` (default: :func:`analysis.fidelity.default_corpus`)."""
    out = Path(out_dir)
    art = Path(artifact) if artifact is not None else None
    if art is not None and not art.is_dir():
        _log(f"note: published data folder {art} not found; Figure 4 and the locality table show the traces only")
        art = None
    bundle = Bundle(Path(traces), limit=limit)
    sets = bundle.sets()
    if not sets:
        raise CachesimError(f"no traces under {traces} (generate them with `make traces`)")
    n_eps = {f"{s.benchmark}/{s.model}": len(bundle.episodes(s.benchmark, s.model)) for s in sets}
    lo, hi = min(n_eps.values()), max(n_eps.values())
    # Paths relative to the output folder, so captions and the manifest do not carry the
    # layout of the machine that made them.
    where = (f"{relative_to(traces, out)}, {lo if lo == hi else f'{lo}-{hi}'} evaluation episodes per benchmark x model "
             f"({len(sets)} folders), replay seed {seed}")
    written: list[Path] = []
    t0 = time.perf_counter()

    def fig(f: Any, name: str) -> None:
        written.extend(save_figure(f, out, name))
        _log(f"  {name} ({time.perf_counter() - t0:.1f} s)")

    def tab(df: pl.DataFrame, name: str, caption: str) -> None:
        written.extend(save_table(df, out, name, f"{caption} Source: {where}."))
        _log(f"  {name} ({time.perf_counter() - t0:.1f} s)")

    benches = list(dict.fromkeys(s.benchmark for s in sets))
    for bench in benches:
        models = [s.model for s in sets if s.benchmark == bench]
        model = FIGURE4_MODEL if FIGURE4_MODEL in models else models[0]
        eps = bundle.episodes(bench, model)
        name = "fig04_successors" if bench == "tdw-mat" else f"fig04_successors_{bench}"
        title = f"Figure 4{'' if bench == 'tdw-mat' else f' ({bench})'}: successor distributions of the most frequent plans"
        if art is not None and bench in locality.PUBLISHED and len(locality.PUBLISHED[bench]) == 1:
            frame = locality.figure4_frame(eps, art, bench, trace_source=f"synthetic traces ({model})")
        else:
            collapse = bool(locality.PUBLISHED.get(bench)) and locality.PUBLISHED[bench][0].collapsed
            frame = locality.trace_successors(eps, source=f"synthetic traces ({model})", collapse=collapse)
        fig(locality.figure4(frame, title=title), name)
    tab(locality.bundle_locality_table(((s.benchmark, s.model, bundle.episodes(s.benchmark, s.model)) for s in sets), art),
        "tab_locality", "Plan-type locality: transitions, contexts, entropy of the next plan type (bits) alone and "
        "given the previous one, and the in-sample top-1 predictability of 2- and 3-gram contexts.")

    strat = strategies.run_strategies(bundle, seed=seed)
    tab(strategies.table2(strat), "tab02_strategies",
        "Table 2: success rate, wall-clock latency (hours, summed over episodes), tokens (millions, input + output) "
        "and cost (USD) per strategy, benchmark and planner model.")
    fig(strategies.figure8(strategies.hit_miss_frame(strat)), "fig08_hits_fallback")
    fig(accuracy.figure10(accuracy.accuracy_curves(strat)), "fig10_accuracy")
    tab(cache.table5(strat, ["agenticcache"]), "tab05_cache_size",
        "Table 5: AgenticCache entries per agent cache (N) at the end of an episode and at most, and the footprint "
        "N x (4 + sum of field sizes) in bytes.")

    abl = ablation.run_ablation(bundle, seed=seed)
    af = ablation.ablation_frame(abl)
    fig(ablation.figure5(af), "fig05_pattern_only")
    fig(ablation.figure9(af), "fig09_ablation")

    ws = warmstart.run_warmstart(bundle, seed=seed)
    tab(warmstart.warmstart_table(ws), "tab03_warmstart",
        "Table 3: AgenticCache from a cold start (empty cache) and warm-started from the training episodes, "
        "standard episodes.")
    tab(cache.table6(ws), "tab06_cache_growth",
        "Table 6: mean entries N per agent cache at 0, 25, 50, 75 and 100 % of each episode's steps, "
        "from a cold and a warm start.")
    with tempfile.TemporaryDirectory(prefix="cachesim-long-") as tmp:
        long = warmstart.long_horizon_bundle(bundle, tmp, factor=long_factor)
        tab(warmstart.warmstart_table(warmstart.run_warmstart(long, seed=seed)), "tab04_warmstart_long",
            f"Table 4: cold against warm start on long-horizon episodes (the same episodes regenerated with "
            f"{long_factor:g}x the step budget; warm start from the standard training episodes).")

    sc = sensitivity.latency_scale_frame(sensitivity.run_latency_scale(bundle, models=list(scale_models), seed=seed))
    fig(sensitivity.figure_latency_scale(sc), "fig_extra_latency_scale")
    sp = sensitivity.speedup_frame(sc).select(
        "benchmark", "model", "scale", "speedup", pl.col("cost_ratio").alias("cost vs sync"),
        (100 * pl.col("success_rate")).alias("success (%)"), (100 * pl.col("hit_rate")).alias("hit rate (%)"))
    tab(sp, "tab_extra_latency_scale",
        "Extra table: AgenticCache against Sync as every recorded LLM latency is scaled; speedup = Sync latency / "
        "AgenticCache latency, cost vs sync = AgenticCache cost / Sync cost.")

    fid_corpus = None
    if fidelity_out is not None:
        fid_corpus = Path(fidelity_corpus) if fidelity_corpus is not None else fidelity.default_corpus(REPO)
        written.append(fidelity.write_fidelity(fid_corpus, fidelity_out, seed=seed))
        _log(f"  {Path(fidelity_out).name} from {fid_corpus} ({time.perf_counter() - t0:.1f} s)")

    manifest = {
        "cachesim_version": __version__, "traces": relative_to(traces, out), "limit": limit, "seed": seed,
        "artifact": relative_to(art, out) if art is not None else None, "long_factor": long_factor,
        "scale_models": list(scale_models), "episodes": n_eps,
        "fidelity_corpus": relative_to(fid_corpus, out) if fid_corpus is not None else None,
        "outputs": sorted(p.name for p in written),
    }
    written.append(save_json(manifest, out, "manifest"))
    _log(f"wrote {len(written)} files to {out} in {time.perf_counter() - t0:.1f} s")
    return written


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.figures", description=__doc__.split("\n\n")[0])
    p.add_argument("out_dir", help="output folder (created)")
    p.add_argument("--traces", default=str(REPO / "traces"), help="trace bundle (default: the repository's traces/)")
    p.add_argument("--artifact", default=str(DEFAULT_ARTIFACT), help="published data folder ('' to leave it out)")
    p.add_argument("--limit", type=int, default=None, help="first N evaluation episodes per benchmark x model")
    p.add_argument("--seed", type=int, default=0, help="replay seed (default 0)")
    p.add_argument("--fidelity", default=str(fidelity.DEFAULT_OUT),
                   help="where to write the fidelity page (default: docs/fidelity.md; '' to skip it)")
    p.add_argument("--fidelity-corpus", default=None,
                   help="corpus of the fidelity page (default: .cache/traces-paper if it exists, else traces/)")
    args = p.parse_args(argv)
    try:
        main(args.out_dir, traces=args.traces, artifact=args.artifact or None, limit=args.limit, seed=args.seed,
             fidelity_out=args.fidelity or None, fidelity_corpus=args.fidelity_corpus)
    except CachesimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(cli())

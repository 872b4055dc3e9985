"""Figure and table recipes for the paper's results, built on cachesim's values.

Each recipe is a function from traces or replay results to a matplotlib figure or a polars
table; :mod:`analysis.output` saves them (PNG and PDF; Markdown and LaTeX). Notebooks call these
recipes and hold no logic of their own. This package imports matplotlib (Agg backend); cachesim
never imports this package.

==========================  ==================================================================
paper                       recipe (input -> output)
==========================  ==================================================================
Figure 4                    ``locality.figure4_frame`` / ``trace_successors`` /
                            ``published_successors`` -> ``locality.figure4``
locality table              ``locality.bundle_locality_table``
Table 2                     ``strategies.run_strategies`` -> ``strategies.table2``
Figure 8                    ``strategies.hit_miss_frame`` -> ``strategies.figure8``
Figure 10                   ``accuracy.accuracy_curves`` -> ``accuracy.figure10``
Tables 5, 6                 ``cache.table5``, ``cache.table6`` (on AgenticCache results)
Figures 5, 9                ``ablation.run_ablation`` -> ``ablation.ablation_frame`` ->
                            ``ablation.figure5``, ``ablation.figure9``
Tables 3, 4                 ``warmstart.run_warmstart`` (on ``warmstart.long_horizon_bundle``
                            for Table 4) -> ``warmstart.warmstart_table``
latency scaling (new)       ``sensitivity.run_latency_scale`` -> ``latency_scale_frame`` ->
                            ``sensitivity.figure_latency_scale``
BabyAI (new)                ``babyai.record_corpus`` -> ``babyai.locality_frame`` /
                            ``babyai.figure_locality``; ``babyai.level_frame`` ->
                            ``babyai.figure_levels``, ``babyai.verdict``
sample sweep (new)          ``cachesim.sweep.run_sweep`` rows -> ``sweep.ablation_frame`` /
                            ``sweep.config_frame`` -> ``sweep.figure_ablation``,
                            ``figure_scale``, ``figure_pareto``, ``pareto_table``, ``conclusion``
everything                  ``python -m analysis.figures OUT_DIR`` (:func:`analysis.figures.main`)
==========================  ==================================================================

:mod:`analysis.runs` computes the replays (a :class:`~analysis.runs.Bundle` of trace folders, a
grid of :class:`~analysis.runs.Variant` replays); :mod:`analysis.traceset` keeps a folder's
evaluation and ``train/`` episodes apart.
"""

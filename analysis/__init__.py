"""Figure and table recipes for the paper's results, built on cachesim's values.

Each recipe is a function from traces or replay results to a matplotlib figure or a polars
table; :mod:`analysis.output` saves them (PNG and PDF; Markdown and LaTeX). Notebooks call these
recipes and hold no logic of their own. This package imports matplotlib; cachesim never imports
this package.
"""

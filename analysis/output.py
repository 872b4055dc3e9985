"""Saving figures and tables, and the house style that keeps them readable in greyscale."""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import polars as pl  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

COLORS: tuple[str, ...] = ("#1b1b1b", "#4c72b0", "#dd8452", "#8c8c8c", "#55a868", "#c44e52", "#937860")
"""Dark-to-light order with distinct luminance, so series stay apart when printed in grey."""
HATCHES: tuple[str, ...] = ("", "//", "..", "xx", "\\\\", "--", "oo")
MARKERS: tuple[str, ...] = ("o", "s", "^", "D", "v", "P", "X")
LINESTYLES: tuple[str, ...] = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), (0, (1, 1)))

STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 200,
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "savefig.bbox": "tight",
    "pdf.fonttype": 42,
    "svg.hashsalt": "cachesim",
    "path.simplify": False,
}


def styled(recipe: Callable[..., Figure]) -> Callable[..., Figure]:
    """Run a figure recipe inside the house style, so that every text it adds (titles, labels,
    annotations, legends) gets the style's sizes, not only what :func:`new_figure` creates."""

    @functools.wraps(recipe)
    def wrapper(*args, **kwargs):
        with plt.rc_context(STYLE):
            return recipe(*args, **kwargs)

    return wrapper


def new_figure(width: float = 6.0, height: float = 3.2, ncols: int = 1, nrows: int = 1, **kw):
    """A figure in the house style; returns ``(fig, axes)`` like ``plt.subplots``."""
    with plt.rc_context(STYLE):
        return plt.subplots(nrows, ncols, figsize=(width, height), **kw)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``, with
    the mode any new file gets (0644 under the usual umask; ``mkstemp`` makes its files 0600,
    which left figures unreadable to others)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_figure(fig: Figure, out_dir: str | os.PathLike[str], name: str) -> list[Path]:
    """Write ``name.png`` and ``name.pdf`` under ``out_dir`` (atomically); returns the paths."""
    out = Path(out_dir)
    paths = []
    with plt.rc_context(STYLE):
        for ext in ("png", "pdf"):
            p = out / f"{name}.{ext}"
            atomic_write(p, lambda tmp, ext=ext: fig.savefig(tmp, format=ext, metadata=_METADATA[ext]))
            paths.append(p)
    plt.close(fig)
    return paths


_METADATA = {"png": {"Software": None}, "pdf": {"CreationDate": None, "ModDate": None, "Producer": None}}


def markdown_table(df: pl.DataFrame, float_fmt: str = "{:.3g}") -> str:
    cols = df.columns
    rows = [[_fmt(v, float_fmt) for v in r] for r in df.iter_rows()]
    out = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def latex_table(df: pl.DataFrame, caption: str, label: str, float_fmt: str = "{:.3g}") -> str:
    esc = lambda s: str(s).replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")  # noqa: E731
    cols = df.columns
    lines = [r"\begin{table}[t]", r"\centering", f"\\caption{{{esc(caption)}}}", f"\\label{{{label}}}",
             r"\begin{tabular}{" + "l" * 1 + "r" * (len(cols) - 1) + "}", r"\toprule",
             " & ".join(esc(c) for c in cols) + r" \\", r"\midrule"]
    lines += [" & ".join(esc(_fmt(v, float_fmt)) for v in r) + r" \\" for r in df.iter_rows()]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def _fmt(v, float_fmt: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if v != v:
            return "-"
        text = float_fmt.format(v)
        return f"{v:.0f}" if "e+" in text else text
    return str(v)


def save_table(df: pl.DataFrame, out_dir: str | os.PathLike[str], name: str, caption: str,
               float_fmt: str = "{:.3g}") -> list[Path]:
    """Write ``name.md`` (caption as a heading) and ``name.tex`` under ``out_dir``."""
    out = Path(out_dir)
    md = out / f"{name}.md"
    tex = out / f"{name}.tex"
    atomic_write(md, lambda tmp: Path(tmp).write_text(f"**{caption}**\n\n" + markdown_table(df, float_fmt)))
    atomic_write(tex, lambda tmp: Path(tmp).write_text(latex_table(df, caption, f"tab:{name}", float_fmt)))
    return [md, tex]


def bar_groups(ax, labels: Sequence[str], series: dict[str, Sequence[float]], *, width: float = 0.8,
               mark_empty: bool = True) -> None:
    """Grouped bars: one group per label, one bar per series, colour and hatch per series.

    ``mark_empty`` writes ``0`` over a bar of height zero and ``n/a`` where the value is NaN, so
    that a zero is not read as a missing bar."""
    n = len(series)
    w = width / max(n, 1)
    for k, (name, values) in enumerate(series.items()):
        xs = [i - width / 2 + w * (k + 0.5) for i in range(len(labels))]
        ax.bar(xs, values, w, label=name, color=COLORS[k % len(COLORS)], hatch=HATCHES[k % len(HATCHES)],
               edgecolor="white" if k == 0 else "#1b1b1b", linewidth=0.5)
        if mark_empty:
            for x, v in zip(xs, values, strict=True):
                if v != v or v == 0:
                    ax.annotate("n/a" if v != v else "0", xy=(x, 0), xytext=(0, 2), textcoords="offset points",
                                ha="center", va="bottom", fontsize=6)
    ax.set_xticks(range(len(labels)), labels)


def nested_xticks(ax, groups: Sequence[tuple[str, Sequence[str]]], *, gap: float = 0.6) -> list[list[float]]:
    """Lay out one bar per (group, member) along x, members labelled under their bar and groups
    under their members; returns the x position of every member, group by group."""
    xs: list[list[float]] = []
    x = 0.0
    ticks: list[float] = []
    labels: list[str] = []
    for _, members in groups:
        pos = [x + i for i in range(len(members))]
        xs.append(pos)
        ticks += pos
        labels += list(members)
        x = (pos[-1] if pos else x) + 1 + gap
    ax.set_xticks(ticks, labels, rotation=0)
    for (name, _), pos in zip(groups, xs, strict=True):
        if pos:
            ax.annotate(name, xy=((pos[0] + pos[-1]) / 2, 0), xycoords=("data", "axes fraction"),
                        xytext=(0, -24), textcoords="offset points", ha="center", va="top", fontweight="bold")
    ax.set_xlim(-0.6, x - gap - 0.4)
    return xs


def save_json(obj: object, out_dir: str | os.PathLike[str], name: str) -> Path:
    """Write ``name.json`` under ``out_dir`` (atomically, keys sorted, indented)."""
    import json

    p = Path(out_dir) / f"{name}.json"
    atomic_write(p, lambda tmp: Path(tmp).write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n"))
    return p


TABLE_ROWS = 200
"""Rows a displayed table shows whole (the paper's tables have at most a few dozen); a longer
frame shows its first and last rows, as polars and pandas do by default."""


def whole_tables(rows: int = TABLE_ROWS) -> None:
    """Make polars and pandas display every column of a table, up to ``rows`` rows, and cells
    unabridged, in a notebook's HTML and in text. Their defaults cut what a recipe returns:
    polars shows 8 columns in text (Table 2's ``success (%)`` became ``…``) and 25 rows in HTML
    (Table 2 has 48), and wraps or shortens long cells. A notebook calls it once, first."""
    import pandas as pd

    pl.Config.set_tbl_cols(-1)
    pl.Config.set_tbl_rows(rows)
    pl.Config.set_fmt_str_lengths(1000)
    pl.Config.set_tbl_width_chars(10_000)
    pd.set_option("display.max_columns", None)
    pd.set_option("display.max_rows", rows)
    pd.set_option("display.max_colwidth", None)
    pd.set_option("display.width", 10_000)


def show(fig: Figure, out_dir: str | os.PathLike[str], name: str):
    """Save ``fig`` (:func:`save_figure`) and return the PNG as an IPython image, so that a
    notebook cell shows exactly the file that was written (the Agg backend draws nothing on
    screen); returns the paths outside IPython."""
    paths = save_figure(fig, out_dir, name)
    try:
        from IPython.display import Image
    except ImportError:
        return paths
    return Image(filename=str(paths[0]))

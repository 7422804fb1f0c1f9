"""The paper's published Tables II and III as data, and our numbers beside them (table and figure).

:func:`published` gives the paper's single-run count per cell of Table II (``tab:res_learning``) or III
(``tab:res_tlearning``) as a polars frame, in kamlog's row labels and object names; :func:`compare` joins a
summary over seeds to it (beside the mean: the seeds' median and 10–90 % range, and whether the paper's
count lies in that range; :mod:`kamlog.analysis.spread`), :func:`wide`, :func:`document`, :func:`draw` and
:func:`figure` render the comparison. The paper names no transfer objects: the upper half of Table III maps
to ``pitcher_tall``, ``pan_small``, ``soup_plate``, the lower to ``pitcher_tall_wide``, ``pan_large``,
``plate_large``; its first [0, z] row of a half is z from burn-in 1000, the second from 2000. Why this
reading: docs/reproduce.md.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

import kamlog.analysis.spread as spread
from kamlog.analysis.grasps import DEFAULT_TOLERANCE
from kamlog.analysis.published import COLUMNS, TITLES, published
from kamlog.analysis.published import PUBLISHED as PUBLISHED  # the paper's numbers, also as paper.PUBLISHED
from kamlog.analysis.stats import TABLE2_ROWS, TABLE3_ROWS  # one source for the row labels

if TYPE_CHECKING:
    from matplotlib.figure import Figure

TABLES = ("table2", "table3")

RW = TABLE2_ROWS[0]
ROWS = {"table2": TABLE2_ROWS, "table3": TABLE3_ROWS}


def compare(ours: pl.DataFrame, table: str) -> pl.DataFrame:
    """Join our summary to the paper's numbers, in the paper's row and column order.

    Args:
        ours: one row per (object, configuration) with ``mean``, ``sd``, ``n`` and ``values`` (the
            per-seed counts), as :func:`kamlog.analysis.experiments.summarise_runs` returns.
        table: ``table2`` or ``table3``.

    Returns:
        configuration, object, mean, sd, n, values, median, q10, q90 (the seeds' quantiles,
        :func:`kamlog.analysis.spread.columns`), paper, in_range and within_3
        (:func:`kamlog.analysis.spread.marks`); cells we did not run have n = 0 and nulls.
    """
    row_rank = {c: i for i, c in enumerate(ROWS[table])}
    col_rank = {o: i for i, o in enumerate(COLUMNS[table])}
    joined = published(table).join(ours, on=["configuration", "object"], how="left")
    return (
        joined.with_columns(pl.col("n").fill_null(0))
        .with_columns(
            pl.col("configuration").replace_strict(row_rank, return_dtype=pl.Int64).alias("_r"),
            pl.col("object").replace_strict(col_rank, return_dtype=pl.Int64).alias("_c"),
        )
        .sort("_r", "_c")
        .drop("_r", "_c")
        .select(
            "configuration",
            "object",
            "mean",
            "sd",
            "n",
            "values",
            *spread.columns("values"),
            *(["distinct"] * ("distinct" in ours.columns)),
            "paper",
        )
        .with_columns(spread.marks("paper", "mean"))
    )


OURS = f"ours: mean ± sd over seeds [mean distinct feasible grasps at {DEFAULT_TOLERANCE.describe()}]"
"""What our cells hold (the tables' captions)."""


def cell(mean: float | None, sd: float | None, n: int) -> str:
    """``mean ± sd`` (``mean`` alone for one seed, ``–`` when nothing ran)."""
    if not n or mean is None:
        return "–"
    if n == 1 or sd is None or math.isnan(sd):
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {sd:.1f}"


def wide(comparison: pl.DataFrame, table: str) -> pl.DataFrame:
    """Rows configurations; per object three columns: ours (``mean ± sd``), ``<object> median [10–90 %]``
    (:func:`kamlog.analysis.spread.range_cell`) and ``<object> paper`` with its marks
    (:func:`kamlog.analysis.spread.paper_cell`)."""
    rows = []
    for configuration in ROWS[table]:
        part = comparison.filter(pl.col("configuration") == configuration)
        row: dict[str, str] = {"configuration": configuration}
        for item in part.iter_rows(named=True):
            row[item["object"]] = cell(item["mean"], item["sd"], item["n"])
            if item.get("distinct") is not None and item["n"]:  # the second value: distinct grasps
                row[item["object"]] += f" [{item['distinct']:.1f}]"
            row[f"{item['object']} {spread.RANGE_HEADER}"] = spread.range_cell(
                item["median"], item["q10"], item["q90"], item["n"]
            )
            row[f"{item['object']} paper"] = spread.paper_cell(item["paper"], item["in_range"], item["within_3"])
        rows.append(row)
    return pl.DataFrame(rows)


def document(table: str, frame: pl.DataFrame, *, options: str = "") -> str:
    """``<table>.md``: the title (with the method options every run changed from Table I, if any), what the
    cells hold, the :func:`wide` table and what its marks mean."""
    shown = f"; {options}" if options else ""
    return f"{TITLES[table]} ({OURS}{shown})\n\n{markdown(frame)}\n\n{spread.NOTE}.\n"


def markdown(frame: pl.DataFrame) -> str:
    """A GitHub markdown table of a small string frame."""
    header = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.iter_rows()]
    return "\n".join([header, rule, *body])


def figure(comparison: pl.DataFrame, table: str, out: str | Path, *, subtitle: str = "") -> Path:
    """:func:`draw` saved as a PNG at ``out`` (its folder made); returns ``out``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    draw(comparison, table, subtitle=subtitle).savefig(out, dpi=110)
    return out


def draw(comparison: pl.DataFrame, table: str, *, subtitle: str = "") -> Figure:
    """Per object, per row: the paper's count, our single runs as dots, their mean with a 95 % bootstrap
    interval, and their median with the 10–90 % range (artists with ``gid`` ``range``, ``median`` and
    ``paper``).

    Intervals suit counts: a percentile bootstrap of the mean (:func:`kamlog.analysis.claims.mean_ci`,
    seeded by the cell) never leaves [min, max] of the runs, so it never dips below zero as ± sd did.
    The paper's count is a red bar when it lies inside our 10–90 % range, a red cross when outside it, a grey
    bar in a cell we did not run. The
    y axis is symmetric-logarithmic (linear below 1) so that means of 0.2 and the paper's 115 are both
    readable. Uses matplotlib's object API (``Figure`` + Agg canvas): no pyplot, no global backend state.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import FixedLocator, NullFormatter

    objects = COLUMNS[table]
    rows = ROWS[table]
    ncols = 3
    nrows = math.ceil(len(objects) / ncols)
    fig = Figure(figsize=(4.6 * ncols, 3.8 * nrows + 0.9), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    short = [r.replace("MCMC Kameleon ", "") for r in rows]
    top = max(
        [1.0]
        + [float(v) for v in comparison["paper"].to_list()]
        + [float(v) for vs in comparison["values"].to_list() if vs for v in vs if v is not None]
    )
    for ax, obj in zip(axes.flat, objects, strict=False):  # the grid may have spare axes
        by_row = {r["configuration"]: r for r in comparison.filter(pl.col("object") == obj).iter_rows(named=True)}
        for x, r in enumerate(rows):
            _cell_marks(ax, x, by_row[r], key=f"{table}|{obj}|{r}")
        ax.set_title(obj)
        ax.set_yscale("symlog", linthresh=1.0, linscale=0.6)
        ticks = [t for t in (0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000) if t <= 1.5 * top]
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.yaxis.set_major_formatter(lambda v, _: f"{v:g}")
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylim(-0.3, 1.5 * top)
        ax.grid(axis="y", color="#e5e5e5", linewidth=0.6)
        ax.set_axisbelow(True)
        ax.set_xticks(list(range(len(rows))), short, rotation=30, ha="right", fontsize=8)
        ax.set_xlim(-0.6, len(rows) - 0.4)
    for ax in axes[:, 0]:
        ax.set_ylabel("feasible grasps per run")
    for ax in list(axes.flat)[len(objects) :]:
        ax.set_visible(False)
    fig.suptitle(TITLES[table] + (f" — {subtitle}" if subtitle else ""))
    labels: dict[str, Any] = {}
    for ax in axes.flat[: len(objects)]:  # a mark may first appear on any object (e.g. "outside")
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    order = sorted(labels, key=_LEGEND.index)
    fig.legend([labels[k] for k in order], order, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    return fig


_LEGEND = (
    "kamlog: one run per seed",
    "kamlog: mean, 95 % bootstrap CI",
    "kamlog: 10–90 % of the seeds (tick: median)",
    "paper: one run, inside our 10–90 %",
    "paper: one run, outside it",
    "paper: one run (a cell we did not run)",
)
"""The figure's legend entries, in order (a mark gets a label only where it first appears)."""


def _cell_marks(ax, x: int, item: dict, *, key: str) -> None:
    """One row of one object: the paper at x − 0.32, the runs around x − 0.05, the mean at x + 0.17, the
    median and range at x + 0.32. Each label is set on every drawing; the legend keeps the first of each."""
    from kamlog.analysis.claims import mean_ci

    values = [v for v in (item["values"] or []) if v is not None]
    if values:
        jitter = [0.0] if len(values) == 1 else [-0.17 + 0.24 * i / (len(values) - 1) for i in range(len(values))]
        ax.scatter(
            [x + j for j in jitter], values, s=9, color="black", alpha=0.55, zorder=3, linewidths=0, label=_LEGEND[0]
        )
        ci = mean_ci(values, key=key)
        assert ci is not None  # values is not empty
        mean = item["mean"]
        ax.errorbar(
            [x + 0.17],
            [mean],
            yerr=[[mean - ci[0]], [ci[1] - mean]],
            fmt="D",
            color="#3a76af",
            markersize=5,
            capsize=3,
            zorder=4,
            label=_LEGEND[1],
        )
        ax.vlines(
            [x + 0.32],
            item["q10"],
            item["q90"],
            color="#e08a1e",
            linewidth=4,
            alpha=0.75,
            zorder=3,
            label=_LEGEND[2],
            gid="range",
        )
        ax.scatter(
            [x + 0.32], [item["median"]], marker="_", s=90, linewidths=2, color="#7a4300", zorder=5, gid="median"
        )
    outside = item["in_range"] is False
    label = _LEGEND[4] if outside else _LEGEND[3] if item["in_range"] else _LEGEND[5]
    ax.scatter(
        [x - 0.32],
        [item["paper"]],
        marker="X" if outside else "_",
        s=60 if outside else 220,
        linewidths=0 if outside else 2.5,
        color="#d62728" if item["in_range"] is not None else "#999999",
        zorder=4,
        label=label,
        gid="paper",
    )

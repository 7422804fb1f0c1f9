"""The seeds of a cell beside its mean: their median and 10–90 % range, and the paper's count against them.

The paper reports one run per cell, while a cell's seeds spread as widely as their mean; a mean
within a factor of 3 of the paper's count is a weak test, so the tables also say whether that count
lies inside the range of our seeds. Quantiles are over the seeds of a cell, by polars'
``quantile(q, "linear")``: the value at position q·(n − 1) of the sorted values, linearly
interpolated between its neighbours (numpy's default; polars' own default, ``"nearest"``, is not
used). One seed's range is that run's value; a cell without runs has none. :func:`columns` computes
the figures from a list column of per-seed values, :func:`marks` compares the paper's count,
:func:`range_cell` and :func:`paper_cell` render them for the tables.
"""

from __future__ import annotations

from typing import Literal

import polars as pl

import kamlog.analysis.published as paper_counts

LOW, HIGH = 0.1, 0.9
"""The quantiles that bound a cell's range."""
METHOD: Literal["linear"] = "linear"
"""polars' quantile interpolation."""
FACTOR = 3.0
"""The within-a-factor test of a mean against the paper's count."""
RANGE_HEADER = "median [10–90 %]"
"""The heading of a range column (after the object's name)."""
RANGE_NOTE = (
    "median [10–90 %]: the median and the 10 % and 90 % quantiles of a cell's seeds (linear interpolation, "
    "numpy's default; one seed: its value)"
)
"""What the range column means (under every table that shows it)."""
NOTE = (
    f"{RANGE_NOTE}; paper: its one run, 'inside' or 'outside' that range; "
    f"✓{FACTOR:g}× / ✗{FACTOR:g}×: our mean within a factor of {FACTOR:g} of it or not (paper above 0)"
)
"""What the range column and the paper's marks mean (under every table that shows them)."""


def columns(values: str = "values") -> list[pl.Expr]:
    """``median``, ``q10`` and ``q90`` of the list column ``values`` (nulls ignored; null for no value)."""

    def quantile(q: float) -> pl.Expr:
        return pl.col(values).list.eval(pl.element().cast(pl.Float64).quantile(q, METHOD)).list.first()

    return [quantile(0.5).alias("median"), quantile(LOW).alias("q10"), quantile(HIGH).alias("q90")]


def marks(paper: str = "paper", mean: str = "mean") -> list[pl.Expr]:
    """``in_range`` (q10 ≤ paper ≤ q90) and ``within_3`` (mean within :data:`FACTOR` of a paper count
    above 0); both null for a cell without runs, ``within_3`` also for a paper count of 0."""
    count = pl.col(paper).cast(pl.Float64)
    ours = pl.col(mean)
    in_range = pl.when(pl.col("q10").is_not_null()).then((pl.col("q10") <= count) & (count <= pl.col("q90")))
    within = pl.when(ours.is_not_null() & (count > 0)).then((ours >= count / FACTOR) & (ours <= count * FACTOR))
    return [in_range.alias("in_range"), within.alias("within_3")]


def number(value: float, integer: bool = True) -> str:
    """A quantile as text: one decimal at most for counts (``4``, ``1.6``), 4 significant digits else."""
    return f"{round(value, 1):g}" if integer else f"{value:.4g}"


def range_cell(median: float | None, low: float | None, high: float | None, n: int, integer: bool = True) -> str:
    """``median [q10–q90]``; ``(one seed)`` after a single run's; ``–`` without a value."""
    if median is None or low is None or high is None:
        return "–"
    text = f"{number(median, integer)} [{number(low, integer)}–{number(high, integer)}]"
    return text + " (one seed)" if n == 1 else text


def paper_cell(paper: int, in_range: bool | None, within: bool | None) -> str:
    """The paper's count and its marks: ``12 inside, ✓3×``, ``3 outside, ✗3×``, ``0 outside``."""
    if in_range is None:  # nothing ran: nothing to compare
        return str(paper)
    text = f"{paper} {'inside' if in_range else 'outside'}"
    if within is not None:
        text += f", {'✓' if within else '✗'}{FACTOR:g}×"
    return text


def object_groups(columns: list[str]) -> tuple[tuple[str, ...], ...]:
    """The columns after the first, grouped by object: an object's column and those named
    ``<object> ...`` after it (for a terminal to fold whole objects)."""
    groups: list[list[str]] = []
    for column in columns[1:]:
        if groups and column.startswith(groups[-1][0] + " "):
            groups[-1].append(column)
        else:
            groups.append([column])
    return tuple(tuple(g) for g in groups)


def layout_columns(
    rows: pl.DataFrame, kind: str, value: str, configurations: list[str], integer: bool
) -> dict[str, dict[str, list[str]]]:
    """The columns a ``kamlog stats --layout`` adds after each object's: ``<object> median [10–90 %]`` of
    ``value`` over its seeds and, for feasible proposals on an object of the paper's table,
    ``<object> paper`` with its marks (``–`` in a row the paper does not have).

    Args:
        rows: the layout's runs (``object``, ``configuration`` and ``value``).
        kind: ``table2`` or ``table3``.
        value: the column shown.
        configurations: the layout's rows, in order.
        integer: ``value`` is a count (quantiles with one decimal at most).

    Returns:
        ``{object: {column: one cell per configuration}}``.
    """
    groups = (
        rows.group_by("object", "configuration")
        .agg(pl.col(value).cast(pl.Float64).mean().alias("mean"), pl.col(value).drop_nulls().alias("values"))
        .with_columns(pl.col("values").list.len().alias("n"), *columns("values"))
    )
    from kamlog.method_options import row_label

    published = paper_counts.PUBLISHED[kind] if value == "feasible" else {}
    if published:  # a variant of a paper row (``... approach=none``) stands beside that row's count
        rows_of = pl.col("configuration").map_elements(row_label, return_dtype=pl.String)
        groups = (
            groups.with_columns(rows_of.alias("_row"))
            .join(paper_counts.published(kind).rename({"configuration": "_row"}), on=["_row", "object"], how="left")
            .with_columns(marks("paper", "mean"))
        )
    cells = {(g["object"], g["configuration"]): g for g in groups.iter_rows(named=True)}
    out: dict[str, dict[str, list[str]]] = {}
    for obj in dict.fromkeys(groups["object"].to_list()):
        mine = [cells.get((obj, c)) for c in configurations]
        extra = {
            f"{obj} {RANGE_HEADER}": [
                "–" if g is None else range_cell(g["median"], g["q10"], g["q90"], g["n"], integer) for g in mine
            ]
        }
        papers = [published.get(row_label(c), {}).get(obj) for c in configurations]
        if any(v is not None for v in papers):
            extra[f"{obj} paper"] = [
                "–"
                if v is None
                else paper_cell(v, None, None)
                if g is None
                else paper_cell(v, g["in_range"], g["within_3"])
                for v, g in zip(papers, mine, strict=True)
            ]
        out[obj] = extra
    return out


__all__ = [
    "FACTOR",
    "HIGH",
    "LOW",
    "METHOD",
    "NOTE",
    "RANGE_HEADER",
    "RANGE_NOTE",
    "columns",
    "layout_columns",
    "marks",
    "object_groups",
    "paper_cell",
    "range_cell",
]

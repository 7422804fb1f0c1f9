"""Where proposals fail: the reason breakdown and the rim-distance distribution, per phase, run or group.

The two views of ``kamlog stats --view``, each a polars table and a matplotlib figure: :func:`reasons_table`
(per run or ``by`` group and phase, the count and share of each ``/sim/evaluation.reason``) with
:func:`reasons_figure`, and :func:`rim_table` (quantiles :data:`QUANTILES` of d, the grasp frame's distance
to the nearest rim point, for every proposal, the accepted ones and the chain's state) with
:func:`rim_figure`. d is computed from the recorded poses and rim points, so it exists where the recorded
``rim_distance`` is null; analytic runs give n = 0. Counts as in ``stats_table`` (a truncated recording up to
its last complete chunk). Pure functions over recordings or frames; the details: docs/analysis.md.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import cast

import polars as pl

from kamlog.analysis.evaluations import EVALUATION_FRAME, run_evaluations
from kamlog.analysis.terminal import TerminalTable, middle_ellipsis
from kamlog.errors import KamlogError
from kamlog.evaluation import REASONS
from kamlog.outputs import check_output, write_whole

PHASES = ("burn_in", "sampling")
KINDS = ("proposal", "accepted", "state")
QUANTILES = (10, 25, 50, 75, 90)
"""The rim-distance quantiles (per cent) of :func:`rim_table`."""
REASON_ORDER = REASONS
"""Reasons in the order the simulator's checks reach them (unknown reasons follow, alphabetically)."""
RUN_GROUP = ("run", "path")
"""The grouping of a per-run view: the run's name, and its path (two folders may hold equal names)."""

# --------------------------------------------------------------------------------------------------
# One row per evaluation (read by kamlog.analysis.evaluations)
# --------------------------------------------------------------------------------------------------


def evaluation_frame(
    paths: Iterable[str | os.PathLike] | str | os.PathLike, by: Sequence[str] | None = None
) -> pl.DataFrame:
    """One row per evaluation of every run recording under ``paths``, with the run's grouping columns.

    Args:
        paths: recordings and/or folders, as :func:`kamlog.analysis.stats.stats_table` takes them.
        by: columns of the stats table to carry (default: ``run`` and ``path``).

    Returns:
        Columns: the ``by`` columns (and ``run``, ``path``), ``iteration``, ``phase`` (``burn_in`` or
        ``sampling``), ``reason``, ``accepted``, ``proposal_rim_distance`` and ``state_rim_distance``
        (m; null without rims).

    Raises:
        KamlogError: as :func:`stats_table`, or an unknown ``by`` column.
    """
    return _evaluations(paths, by)[0]


def _evaluations(paths, by: Sequence[str] | None) -> tuple[pl.DataFrame, pl.DataFrame]:
    """:func:`evaluation_frame` and the stats table of the runs it read (their status says any damage)."""
    from kamlog.analysis.run_rows import stats_table

    runs = stats_table([paths] if isinstance(paths, (str, os.PathLike)) else paths)  # one path is not its characters
    return runs_evaluations(runs, by), runs


def runs_evaluations(runs: pl.DataFrame, by: Sequence[str] | None = None) -> pl.DataFrame:
    """:func:`evaluation_frame` of the runs of a stats table already made (each recording read once more).

    Raises:
        KamlogError: an unknown ``by`` column.
    """
    by = _group(by)
    unknown = [c for c in by if c not in runs.columns]
    if unknown:
        raise KamlogError(f"--by: unknown column(s) {', '.join(unknown)}; known: {', '.join(runs.columns)}")
    labels = runs.select(list(dict.fromkeys([*RUN_GROUP, *by])))
    frames = [run_evaluations(row["path"], row["burn_in"] or 0) for row in runs.iter_rows(named=True)]
    rows = pl.concat(frames) if frames else pl.DataFrame(schema=EVALUATION_FRAME)
    return labels.join(rows, on="path", how="inner", maintain_order="left")


def _group(by: Sequence[str] | str | None) -> list[str]:
    if by is None:
        return list(RUN_GROUP)
    return [by] if isinstance(by, str) else list(by)


def _frame_for(source, by: list[str]) -> pl.DataFrame:
    if isinstance(source, pl.DataFrame):
        missing = [c for c in by if c not in source.columns]
        if missing:
            raise KamlogError(f"--by: column(s) {', '.join(missing)} not in the evaluation frame")
        return source
    return evaluation_frame(source, by)


def _ordered(table: pl.DataFrame, frame: pl.DataFrame, by: list[str], then: list[pl.Expr]) -> pl.DataFrame:
    """Sort the groups of ``table`` like :func:`kamlog.analysis.stats.summarise` (the paper's objects and
    rows first; otherwise, and for runs, in the order they first appear in ``frame``)."""
    from kamlog.analysis.stats import configuration_key, table_objects

    objects = {name: i for i, name in enumerate(table_objects("table2") + table_objects("table3"))}
    groups = frame.select(by).unique(maintain_order=True)

    def key(row: dict) -> tuple:
        parts: list[tuple] = []
        for column in by:
            value = row[column]
            if column == "object":
                parts.append((objects.get(value, len(objects)), str(value)))
            elif column == "configuration":
                parts.append(configuration_key(str(value)))
            elif column in RUN_GROUP:
                parts.append((0, 0))  # runs keep the stats table's (path) order
            else:
                parts.append((value is None, value if value is not None else 0))
        return tuple(parts)

    order = sorted(range(groups.height), key=lambda i: key(groups.row(i, named=True)))
    ranks = groups[order].with_row_index("_group")
    return table.join(ranks, on=by, how="left", nulls_equal=True).sort(["_group", *then]).drop("_group")


def _phase_rank() -> pl.Expr:
    return pl.col("phase").replace_strict({p: i for i, p in enumerate(PHASES)}, return_dtype=pl.Int64)


# --------------------------------------------------------------------------------------------------
# The two views
# --------------------------------------------------------------------------------------------------


def reasons_table(
    source: Iterable[str | os.PathLike] | str | os.PathLike | pl.DataFrame, by: Sequence[str] | str | None = None
) -> pl.DataFrame:
    """Why proposals ended as they did, per run or group and phase.

    Args:
        source: recordings/folders, or a frame from :func:`evaluation_frame`.
        by: grouping columns of the stats table (default: per run).

    Returns:
        Columns: the group columns, ``phase``, ``reason``, ``runs`` (runs in the group), ``count``
        (proposals, summed over the runs), ``share`` (of the group's proposals in that phase) and
        ``per_run`` (count / runs). Groups in the paper's order, phases burn-in first, reasons by
        count, largest first.

    Raises:
        KamlogError: as :func:`evaluation_frame`.
    """
    by = _group(by)
    frame = _frame_for(source, by)
    runs = frame.group_by(by).agg(pl.col("path").n_unique().alias("runs"))
    counts = frame.group_by([*by, "phase", "reason"]).agg(pl.len().cast(pl.Int64).alias("count"))
    table = (
        counts.join(runs, on=by, how="left", nulls_equal=True)
        .with_columns(
            (pl.col("count") / pl.col("count").sum().over([*by, "phase"])).alias("share"),
            (pl.col("count") / pl.col("runs")).alias("per_run"),
        )
        .select(*by, "phase", "reason", pl.col("runs").cast(pl.Int64), "count", "share", "per_run")
    )
    return _ordered(table, frame, by, [_phase_rank(), pl.col("count").neg(), pl.col("reason")])


def rim_table(
    source: Iterable[str | os.PathLike] | str | os.PathLike | pl.DataFrame, by: Sequence[str] | str | None = None
) -> pl.DataFrame:
    """Quantiles of the rim distance d (cm) of proposals, accepted proposals and chain states, per phase.

    Args:
        source: recordings/folders, or a frame from :func:`evaluation_frame`.
        by: grouping columns of the stats table (default: per run).

    Returns:
        Columns: the group columns, ``phase``, ``kind`` (``proposal``, ``accepted``, ``state``; see
        docs/analysis.md), ``runs``, ``n`` (values with a distance) and ``q10_cm`` … ``q90_cm`` (linear
        interpolation; null when n = 0).

    Raises:
        KamlogError: as :func:`evaluation_frame`.
    """
    by = _group(by)
    frame = _frame_for(source, by)
    columns = {"proposal": "proposal_rim_distance", "state": "state_rim_distance"}
    parts = []
    for kind in KINDS:
        column = columns.get(kind, "proposal_rim_distance")
        subset = frame.filter(pl.col("accepted").fill_null(False)) if kind == "accepted" else frame
        # Every (group, phase) gets a row for every kind, also when the subset is empty there.
        keys = frame.select(*by, "phase").unique()
        stats = subset.group_by([*by, "phase"]).agg(
            pl.col(column).count().cast(pl.Int64).alias("n"),
            *(pl.col(column).quantile(q / 100, "linear").mul(100).alias(f"q{q}_cm") for q in QUANTILES),
        )
        parts.append(
            keys.join(stats, on=[*by, "phase"], how="left", nulls_equal=True).with_columns(
                pl.lit(kind).alias("kind"), pl.col("n").fill_null(0)
            )
        )
    runs = frame.group_by(by).agg(pl.col("path").n_unique().cast(pl.Int64).alias("runs"))
    table = (
        pl.concat(parts, how="diagonal_relaxed")
        .join(runs, on=by, how="left", nulls_equal=True)
        .select(*by, "phase", "kind", "runs", "n", *(f"q{q}_cm" for q in QUANTILES))
    )
    kind_rank = pl.col("kind").replace_strict({k: i for i, k in enumerate(KINDS)}, return_dtype=pl.Int64)
    return _ordered(table, frame, by, [_phase_rank(), kind_rank])


VIEWS = {"reasons": reasons_table, "rim": rim_table}


# --------------------------------------------------------------------------------------------------
# For a terminal, and as figures
# --------------------------------------------------------------------------------------------------


def _label_columns(table: pl.DataFrame) -> list[str]:
    """The group columns to show: ``path`` only when two runs share a name."""
    by = [
        c
        for c in table.columns
        if c not in ("phase", "reason", "kind", "runs", "count", "share", "per_run", "n") and not c.startswith("q")
    ]
    if "path" in by and "run" in by and table.select("run", "path").unique().height == table["run"].n_unique():
        by.remove("path")
    return by


def reasons_wide(table: pl.DataFrame) -> pl.DataFrame:
    """A terminal view of :func:`reasons_table`: one row per group and phase, a ``count (share)`` cell per reason."""
    by = [c for c in table.columns if c not in ("phase", "reason", "runs", "count", "share", "per_run")]
    shown = _label_columns(table)
    reasons = _reason_order(table["reason"].unique().to_list())
    rows = []
    for key, part in table.group_by([*by, "phase"], maintain_order=True):
        row = dict(zip([*by, "phase"], key, strict=True))
        row = {c: row[c] for c in [*shown, "phase"]}
        row["runs"] = part["runs"][0]
        row["proposals"] = int(part["count"].sum())
        cells = {r: (c, s) for r, c, s in part.select("reason", "count", "share").iter_rows()}
        for reason in reasons:
            count, share = cells.get(reason, (0, 0.0))
            row[reason] = f"{count} ({100 * share:.1f}%)" if count else "–"
        rows.append(row)
    return pl.DataFrame(rows)


def rim_display(table: pl.DataFrame) -> pl.DataFrame:
    """A terminal view of :func:`rim_table` (``path`` dropped when run names are unique, one decimal)."""
    shown = _label_columns(table)
    quantiles = [
        pl.col(f"q{q}_cm").map_elements(lambda v: f"{v:.1f}", return_dtype=pl.String).fill_null("–").alias(f"q{q}_cm")
        for q in QUANTILES
    ]
    return table.select(*shown, "phase", "kind", "runs", "n", *quantiles)


def display(view: str, table: pl.DataFrame) -> pl.DataFrame:
    return reasons_wide(table) if view == "reasons" else rim_display(table)


RUN_LABEL = 24
"""The longest run name a fitted view shows (the full name is in csv/json and with --wide)."""


def terminal_table(view: str, table: pl.DataFrame, *, wide: bool = False) -> TerminalTable:
    """What ``kamlog stats --view VIEW`` prints: :func:`display`, its rows named by their group columns and
    phase (and kind), fitted to the terminal; the reasons in their order of importance."""
    shown = display(view, table)
    keep = shown.columns.index("phase") + (2 if view == "rim" else 1)
    notes: tuple[str, ...] = ()
    if not wide and "run" in shown.columns:
        names = shown["run"].to_list()
        labels = [middle_ellipsis(str(name), RUN_LABEL) for name in names]
        if labels != names and len(set(labels)) == len(set(names)):  # shortened, and still tell runs apart
            shown = shown.with_columns(pl.Series("run", labels, dtype=pl.String))
            notes = ("run: names shortened; full names: --wide",)
    return TerminalTable(shown, keep=keep, notes=notes)


def _reason_order(reasons: Iterable[str]) -> list[str]:
    reasons = set(reasons)
    return [r for r in REASON_ORDER if r in reasons] + sorted(reasons - set(REASON_ORDER))


def _group_names(table: pl.DataFrame, shown: list[str]) -> list[tuple[tuple, str]]:
    keys = table.select(shown).unique(maintain_order=True).rows()
    return [(k, " · ".join("–" if v is None else str(v) for v in k)) for k in keys]


def _save(fig, out: str | os.PathLike, force: bool) -> Path:
    target = check_output(out, force=force)
    if target is None:
        raise KamlogError("--figure: give a file name (OUT.png)")
    write_whole(target, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    return target


# Distinct colours per reason, from failure kinds (geometry: greys/blues; hold: oranges) to feasible (green).
_REASON_COLOURS = {
    "invalid_pose": "#dddddd",
    "outside_reach_box": "#bdbdbd",
    "out_of_reach": "#8c8c8c",
    "collision": "#6baed6",
    "no_contact": "#2171b5",
    "non_fingertip_contact": "#9e9ac8",
    "too_few_fingers": "#6a51a3",
    "low_quality": "#fdae6b",
    "dropped": "#e6550d",
    "slipped": "#a63603",
    "diverged": "#000000",
    "feasible": "#31a354",
    "analytic": "#f0f0f0",
}


def reasons_figure(table: pl.DataFrame, out: str | os.PathLike, *, force: bool = False, title: str = "") -> Path:
    """Stacked horizontal bars: each reason's share of the proposals, one bar per group and phase.

    Shares below 2 % get no label; the count of every ``feasible`` segment is written at the bar's end
    (feasible proposals are rare, and the count is what the paper reports).

    Raises:
        KamlogError: ``out`` exists without ``force``, or is unusable.
    """
    from matplotlib.figure import Figure

    shown = _label_columns(table)
    reasons = _reason_order(table["reason"].unique().to_list())
    groups = _group_names(table, shown)
    bars = [
        (key, name, phase)
        for key, name in groups
        for phase in PHASES
        if table.filter(_match(shown, key) & (pl.col("phase") == phase)).height
    ]
    names = [f"{name}  [{phase.replace('_', '-')}]" for _, name, phase in bars]
    top = 0.2 + 0.2 * math.ceil(len(reasons) / 7) + (0.35 if title else 0)
    fig = Figure(figsize=(11, top + 0.65 + 0.36 * len(bars) + 0.15))
    _fixed_layout(fig, names, top=top, bottom=0.65)
    ax = fig.subplots()
    for y, (key, _name, phase) in enumerate(bars):
        part = table.filter(_match(shown, key) & (pl.col("phase") == phase))
        cells = {r: (c, s) for r, c, s in part.select("reason", "count", "share").iter_rows()}
        left = 0.0
        for reason in reasons:
            count, share = cells.get(reason, (0, 0.0))
            if not count:
                continue
            ax.barh(y, share, left=left, color=_REASON_COLOURS.get(reason, "#e7298a"), edgecolor="white", linewidth=0.5)
            if share >= 0.02:
                ax.text(
                    left + share / 2,
                    y,
                    f"{100 * share:.0f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white"
                    if reason in ("no_contact", "too_few_fingers", "dropped", "slipped", "diverged", "feasible")
                    else "black",
                )
            left += share
        feasible = cells.get("feasible", (0, 0.0))[0]
        ax.text(1.01, y, f"{int(part['count'].sum())} proposals, {feasible} feasible", va="center", fontsize=7)
    ax.set_yticks(range(len(bars)), names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.28)
    ax.set_xticks([0, 0.25, 0.5, 0.75, 1.0], ["0", "25", "50", "75", "100 %"])
    ax.set_xlabel("share of the phase's proposals, by reason (labels: per cent)")
    from matplotlib.patches import Patch

    handles = [Patch(color=_REASON_COLOURS.get(r, "#e7298a"), label=r) for r in reasons]  # in the checks' order
    ax.legend(
        handles=handles,
        loc="lower center",
        bbox_to_anchor=(0.5, 1.0),
        ncol=min(7, len(reasons)),
        fontsize=7,
        frameon=False,
    )
    if title:
        fig.suptitle(title)
    return _save(fig, out, force)


def _fixed_layout(fig, labels: list[str], *, top: float, bottom: float, right: float = 0.3) -> None:
    """Margins in inches: the left one fits the longest y label (8 pt); the top one, the legend and title.
    matplotlib's constrained layout would double the time to draw the figure (``kamlog report`` draws two)."""
    width, height = fig.get_size_inches()
    left = 0.3 + 0.6 * 8 / 72 * max((len(label) for label in labels), default=0)
    fig.subplots_adjust(left=left / width, right=1 - right / width, top=1 - top / height, bottom=bottom / height)


def _match(columns: list[str], key: tuple) -> pl.Expr:
    expr = pl.lit(True)
    for column, value in zip(columns, key, strict=True):
        expr = expr & (pl.col(column).is_null() if value is None else pl.col(column) == value)
    return expr


_KIND_COLOURS = {"proposal": "#7f7f7f", "accepted": "#ff7f0e", "state": "#1f77b4"}


def rim_figure(table: pl.DataFrame, out: str | os.PathLike, *, force: bool = False, title: str = "") -> Path:
    """Per group and phase, the rim-distance quantiles of each kind as a box (25–75 %), whiskers (10–90 %)
    and a median tick, on a common logarithmic centimetre axis.

    Raises:
        KamlogError: ``out`` exists without ``force``, or is unusable.
    """
    from matplotlib.figure import Figure

    shown = _label_columns(table)
    groups = _group_names(table, shown)
    names = [f"{name}  [{phase.replace('_', '-')}]" for _, name in groups for phase in PHASES]
    top = 0.45 + (0.35 if title else 0)
    fig = Figure(figsize=(10, top + 0.85 + 0.75 * len(groups) * len(PHASES)))
    _fixed_layout(fig, names, top=top, bottom=0.85)
    ax = fig.subplots()
    y = 0.0
    ticks, labels = [], []
    height = 0.22
    for key, name in groups:
        for phase in PHASES:
            part = table.filter(_match(shown, key) & (pl.col("phase") == phase))
            if part.is_empty():
                continue
            for i, kind in enumerate(KINDS):
                row = part.filter(pl.col("kind") == kind)
                yy = y + (i - 1) * (height + 0.04)
                if row.is_empty() or not row["n"][0]:
                    continue
                q = {p: row[f"q{p}_cm"][0] for p in QUANTILES}
                colour = _KIND_COLOURS[kind]
                ax.plot([q[10], q[90]], [yy, yy], color=colour, linewidth=1)
                ax.barh(
                    yy,
                    q[75] - q[25],
                    left=q[25],
                    height=height,
                    color=colour,
                    alpha=0.45,
                    edgecolor=colour,
                    label=kind if kind not in ax.get_legend_handles_labels()[1] else None,
                )
                ax.plot([q[50], q[50]], [yy - height / 2, yy + height / 2], color="black", linewidth=1.5)
                ax.text(q[90], yy, f"  n={row['n'][0]}", va="center", fontsize=6, color="#444444")
            ticks.append(y)
            labels.append(f"{name}  [{phase.replace('_', '-')}]")
            y += 1.0
    ax.set_yticks(ticks, labels, fontsize=8)
    ax.invert_yaxis()
    # Log scale: the chains sit within centimetres of a rim while stray proposals land metres away.
    ax.set_xscale("log")
    lowest = cast("float | None", table["q10_cm"].drop_nulls().min())
    highest = cast("float | None", table["q90_cm"].drop_nulls().max())
    left = max(0.05, 0.7 * lowest) if lowest is not None else 0.1
    right = 2.0 * highest if highest is not None else 100.0  # room for the n labels
    ticks_cm = [t for t in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000) if left <= t <= right]
    ax.set_xticks(ticks_cm, [f"{t:g}" for t in ticks_cm])
    ax.set_xlim(left, right)
    ax.minorticks_off()
    ax.set_xlabel(
        "distance from the grasp frame to the nearest rim point (cm, log scale)\n"
        "box 25–75 %, whiskers 10–90 %, tick median"
    )
    ax.grid(axis="x", color="#dddddd", linewidth=0.5)
    ax.set_axisbelow(True)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    return _save(fig, out, force)


FIGURES = {"reasons": reasons_figure, "rim": rim_figure}


def view_report(
    paths, view: str, *, by: Sequence[str] | None = None, figure: str | os.PathLike | None = None, force: bool = False
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """What ``kamlog stats --view reasons|rim`` shows: the view's table, and its figure when ``figure`` is given.

    Returns:
        The view's table, and the stats table of the runs it read (``status`` and ``truncated`` say which
        were damaged or truncated, for the caller to say so).

    Raises:
        KamlogError: an unknown view, ``figure`` in the way (without ``force``), or as :func:`evaluation_frame`.
    """
    if view not in VIEWS:
        raise KamlogError(f"--view: must be runs, {' or '.join(VIEWS)} (got {view!r})")
    check_output(figure, force=force)  # before reading anything
    evaluations, runs = _evaluations(paths, _group(by or None))
    table = VIEWS[view](evaluations, by or None)
    if figure is not None:
        title = {"reasons": "Why proposals ended as they did, per phase", "rim": "Rim distance d per phase"}[view]
        FIGURES[view](table, figure, force=force, title=title)
    return table, runs


__all__ = [
    "FIGURES",
    "KINDS",
    "PHASES",
    "QUANTILES",
    "VIEWS",
    "display",
    "evaluation_frame",
    "reasons_figure",
    "reasons_table",
    "reasons_wide",
    "rim_display",
    "rim_figure",
    "rim_table",
    "terminal_table",
    "view_report",
]

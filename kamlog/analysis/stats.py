"""Run statistics over seeds, and the paper's Table II/III layouts, from a table of run rows.

Input: a table of :mod:`kamlog.analysis.run_rows` rows (one per recording). :func:`summarise` gives mean, sd
and n over the runs (seeds) of each group, in the paper's object and configuration order; :func:`layout`
pivots them into Table II or Table III with ``mean ± sd`` cells; :func:`report` is what ``kamlog stats``
shows, :func:`display_frame` and :func:`format_table` how (aligned text, csv, json or parquet). All are pure
functions of polars frames; an unknown layout, format or column is a ``KamlogError``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Sequence

import orjson
import polars as pl

import kamlog.analysis.spread as spread
from kamlog.analysis.run_rows import RULE_COUNTS, stats_table
from kamlog.analysis.terminal import TerminalTable, middle_ellipsis
from kamlog.errors import KamlogError
from kamlog.method_options import row_label
from kamlog.outputs import check_output, write_whole

TABLE2_ROWS = (
    "RW MCMC",
    "MCMC Kameleon [1000,np]",
    "MCMC Kameleon [1000,p]",
    "MCMC Kameleon [2000,np]",
    "MCMC Kameleon [2000,p]",
)
"""Table II's rows, in the paper's order."""
TABLE3_ROWS = (
    "MCMC Kameleon [1000,c]",
    "MCMC Kameleon [0,z from 1000]",
    "MCMC Kameleon [2000,c]",
    "MCMC Kameleon [0,z from 2000]",
)
"""Table III's rows, in the paper's order. The paper labels both z rows "[0, z]"; the first uses the z
of a burn-in-1000 run (4000 iterations), the second that of a burn-in-2000 run (3000 iterations)."""
TABLE2_OBJECTS_FALLBACK = ("pitcher", "pan", "plate")

NUMERIC = (
    "feasible",
    "feasible_sampling",
    *RULE_COUNTS,
    "distinct_feasible_accepted",
    "distinct_feasible",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
    "evals_per_second",
    "wall_seconds",
    "iterations_completed",
)
"""The columns :func:`summarise` averages over seeds."""

FORMATS = ("table", "csv", "json", "parquet")
LAYOUTS = ("table2", "table3")

# --------------------------------------------------------------------------------------------------
# Over seeds, and the paper's layouts
# --------------------------------------------------------------------------------------------------


def table_objects(kind: str) -> tuple[str, ...]:
    """The objects of ``"table2"`` (learning set) or ``"table3"`` (transfer set) in the paper's column order."""
    try:
        from kamlog.sim.catalogue import LEARNING_OBJECTS, SIMILAR, TRANSFER_OBJECTS
    except ImportError:  # the simulator is optional for analysis; fall back to the paper's names
        return TABLE2_OBJECTS_FALLBACK if kind == "table2" else ()
    learning = tuple(name for name in TABLE2_OBJECTS_FALLBACK if name in LEARNING_OBJECTS)
    learning += tuple(name for name in LEARNING_OBJECTS if name not in learning)
    if kind == "table2":
        return learning
    # Table III's columns are grouped by the learning object they are similar to.
    rank = {name: i for i, name in enumerate(learning)}
    return tuple(sorted(TRANSFER_OBJECTS, key=lambda n: rank.get(SIMILAR.get(n, ""), len(rank))))


def _configuration_order() -> tuple[str, ...]:
    return TABLE2_ROWS + TABLE3_ROWS


_PRIOR_ORDER = ("rw", "np", "p", "c", "z")


def configuration_key(label: str) -> tuple:
    """Sort key: the paper's rows first, in order; then other labels by sampler, burn-in and prior; a row's
    labels with method options that differ (``... approach=none``) right after the row's own."""
    row = row_label(label)
    differences = label[len(row) :].strip()
    order = _configuration_order()
    if row in order:
        return (0, order.index(row), 0, 0, row, differences)
    match = re.search(r"\[(\d+),(\w+)", row)
    if match is None:
        return (1, 0, 0, 0, row, differences)
    prior = match.group(2)
    rank = _PRIOR_ORDER.index(prior) if prior in _PRIOR_ORDER else len(_PRIOR_ORDER)
    return (1, 1 if row.startswith("MCMC Kameleon") else 0, int(match.group(1)), rank, row, differences)


def summarise(table: pl.DataFrame, by: Sequence[str] = ("object", "configuration")) -> pl.DataFrame:
    """Mean, sd and n over the runs (seeds) of each group.

    Args:
        table: a :func:`stats_table`.
        by: the grouping columns.

    Returns:
        One row per group: the ``by`` columns, ``n`` (runs), ``n_truncated``, and ``<col>_mean`` and
        ``<col>_sd`` (sample standard deviation, null for n = 1) of every :data:`NUMERIC` column;
        sorted by the paper's object and configuration order where those are grouping columns.

    Raises:
        KamlogError: an unknown grouping column.
    """
    by = [by] if isinstance(by, str) else list(by)
    unknown = [c for c in by if c not in table.columns]
    if not by or unknown:
        raise KamlogError(
            f"--by: unknown column(s) {', '.join(unknown) or '(none given)'}; known: {', '.join(table.columns)}"
        )
    numeric = [c for c in NUMERIC if c in table.columns and c not in by]
    aggregates = (
        [pl.len().alias("n"), pl.col("truncated").sum().alias("n_truncated")]
        if "truncated" in table.columns
        else [pl.len().alias("n")]
    )
    for column in numeric:
        values = pl.col(column).cast(pl.Float64)
        aggregates += [values.mean().alias(f"{column}_mean"), values.std(ddof=1).alias(f"{column}_sd")]
    out = table.group_by(by, maintain_order=True).agg(aggregates)
    object_order = table_objects("table2") + table_objects("table3")
    object_key = {name: i for i, name in enumerate(object_order)}

    def key(row: dict) -> tuple:
        parts: list[tuple] = []
        for column in by:
            value = row[column]
            if column == "object":
                parts.append((object_key.get(value, len(object_key)), str(value)))
            elif column == "configuration":
                parts.append(configuration_key(str(value)))
            else:
                parts.append((value is None, value if value is not None else 0))
        return tuple(parts)

    ranks = sorted(range(len(out)), key=lambda i: key(out.row(i, named=True)))
    return out[ranks]


def _cell(mean: float | None, sd: float | None, n: int, truncated: int, integer: bool) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        text = "–"
    elif n == 1 or sd is None:  # sd is None when only one run has a value (e.g. best ε of one run)
        text = f"{round(mean)}" if integer else f"{mean:.4g}"
    elif integer:
        text = f"{mean:.1f} ± {sd:.1f}"
    else:
        text = f"{mean:.4g} ± {sd:.2g}"
    return text + ("†" if truncated else "")


def layout(table: pl.DataFrame, kind: str = "table2", *, value: str = "feasible") -> pl.DataFrame:
    """The paper's layout: rows = configurations (paper order), columns = objects (paper order).

    Table II holds the learning rows (RW MCMC, Kameleon [b, np] and [b, p]); Table III the transfer
    rows (Kameleon [b, c] and [0, z]). Objects the catalogue does not know (a user mesh) follow the
    catalogue's, alphabetically; only objects and rows present in ``table`` appear. Runs of analytic
    targets appear only in a table without grasp runs (they have no grasps to count).

    Args:
        table: a :func:`stats_table`.
        kind: ``"table2"`` or ``"table3"``.
        value: the numeric column shown (default: feasible proposals over the whole run).

    Returns:
        A frame of strings: ``configuration`` and per object its column, ``<object> median [10–90 %]``
        and, for feasible proposals in the paper's cells, ``<object> paper`` with the marks of
        :mod:`kamlog.analysis.spread`. An object's cell is the plain value for a single run,
        ``mean ± sd`` over several runs (seeds), ``–`` when empty, and ends with ``†`` when it includes
        truncated runs.

    Raises:
        KamlogError: unknown layout or value column, or no run of that table in ``table``.
    """
    if kind not in LAYOUTS:
        raise KamlogError(f"--layout: must be table2 or table3 (got {kind!r})")
    if value not in table.columns or value not in NUMERIC:
        raise KamlogError(
            f"--value: {value!r} is not a numeric stats column; use one "
            f"of {', '.join(c for c in NUMERIC if c in table.columns)}"
        )
    kinds = ("rw", "np", "p") if kind == "table2" else ("c", "z")
    rows = table.filter(pl.col("prior_kind").is_in(kinds))
    if "target" in rows.columns and (rows["target"] == "grasp").any():  # the tables count grasps: not a target's
        rows = rows.filter(pl.col("target") == "grasp")
    if rows.is_empty():
        label = "RW MCMC / Kameleon [b,np] / [b,p]" if kind == "table2" else "Kameleon [b,c] / [0,z]"
        raise KamlogError(f"--layout {kind}: none of the {len(table)} run(s) is a {label} run")
    groups = summarise(rows, by=("object", "configuration"))
    objects = [o for o in table_objects(kind) if o in set(groups["object"])]
    objects += sorted(set(groups["object"]) - set(objects))
    configurations = sorted(set(groups["configuration"]), key=configuration_key)
    integer = table.schema[value].is_integer()
    cells: dict[tuple[str, str], str] = {}
    for g in groups.iter_rows(named=True):
        cells[(g["configuration"], g["object"])] = _cell(
            g[f"{value}_mean"], g[f"{value}_sd"], g["n"], g.get("n_truncated", 0), integer
        )
    extra = spread.layout_columns(rows, kind, value, configurations, integer)  # median [10–90 %], paper
    data = {"configuration": configurations}
    for obj in objects:
        data[obj] = [cells.get((c, obj), "–") for c in configurations]
        data.update(extra.get(obj, {}))
    return pl.DataFrame(data, schema=dict.fromkeys(data, pl.String))


# --------------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------------


def report(
    paths: Iterable[str | os.PathLike],
    *,
    by: Sequence[str] | None = None,
    layout_kind: str | None = None,
    value: str = "feasible",
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """What ``kamlog stats`` shows: the run table, grouped by ``by``, or pivoted into a paper layout.

    Returns:
        ``(shown, runs)``: the frame to print and the per-run table it came from.

    Raises:
        KamlogError: bad paths or recordings, both ``by`` and ``layout_kind``, an unknown column or layout.
    """
    if by and layout_kind:
        raise KamlogError("--by and --layout: a layout groups by object and configuration itself; give one")
    if layout_kind is not None and layout_kind not in LAYOUTS:
        raise KamlogError(f"--layout: must be table2 or table3 (got {layout_kind!r})")
    runs = stats_table(paths)
    if layout_kind:
        return layout(runs, layout_kind, value=value), runs
    if by:
        return summarise(runs, by), runs
    return runs, runs


RUN_DISPLAY = (
    "run",
    "object",
    "configuration",
    "rng_seed",
    "status",
    "iterations_completed",
    "feasible",
    "feasible_sampling",
    "distinct_feasible_accepted",
    "distinct_feasible",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
    "evals_per_second",
)
"""The columns of a run table shown on a terminal (the csv/json/parquet outputs hold all of them)."""
RUN_PRIORITY = (
    "feasible",
    "status",
    "rng_seed",
    "distinct_feasible",
    "feasible_sampling",
    "best_epsilon",
    "distinct_feasible_accepted",
    "acceptance_sampling",
    "acceptance_burn_in",
    "iterations_completed",
    "ess_log_density",
    "evals_per_second",
)
"""Which of them a narrow terminal shows first, after run, object and configuration."""
SUMMARY_DISPLAY = (
    "feasible",
    "feasible_sampling",
    "distinct_feasible_accepted",
    "distinct_feasible",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
)
SHORT_LABEL = 16
"""The longest run label a fitted table shows (the full name is in csv/json and with --wide)."""


def _is_summary(df: pl.DataFrame) -> bool:
    return "n" in df.columns and any(c.endswith("_mean") for c in df.columns)


def display_frame(df: pl.DataFrame, *, wide: bool = False) -> pl.DataFrame:
    """A terminal view: key columns of a run table with short run labels, ``mean ± sd`` cells of a summary.

    With ``wide``: every column, full run names (a summary: every averaged column as ``mean ± sd``).
    """
    if _is_summary(df):
        by = [c for c in df.columns if c not in ("n", "n_truncated") and not c.endswith(("_mean", "_sd"))]
        columns: dict[str, list] = {c: df[c].to_list() for c in by}
        columns["n"] = df["n"].to_list()
        truncated = df["n_truncated"].to_list() if "n_truncated" in df.columns else [0] * len(df)
        for name in NUMERIC if wide else SUMMARY_DISPLAY:
            if f"{name}_mean" not in df.columns:
                continue
            integer = name in ("feasible", "feasible_sampling", "distinct_feasible_accepted", "distinct_feasible")
            integer = integer or name in RULE_COUNTS
            columns[name] = [
                _cell(m, s, n, t, integer)
                for m, s, n, t in zip(df[f"{name}_mean"], df[f"{name}_sd"], df["n"], truncated, strict=True)
            ]
        return pl.DataFrame(columns)
    if "run" in df.columns and "feasible" in df.columns:
        if wide:
            return df
        shown = df.select([c for c in RUN_DISPLAY if c in df.columns])
        return shown.with_columns(pl.Series("run", short_run_labels(df), dtype=pl.String))
    return df


def _tolerance_note(shown: pl.DataFrame) -> tuple[str, ...]:
    """The distinct-grasp column's clustering tolerance, named under the table."""
    from kamlog.analysis.grasps import DEFAULT_TOLERANCE

    if "distinct_feasible" not in shown.columns:
        return ()
    return (f"distinct_feasible: feasible grasps clustered within {DEFAULT_TOLERANCE.describe()}",)


def short_run_labels(runs: pl.DataFrame) -> list[str]:
    """Run names of at most :data:`SHORT_LABEL` characters, for a table that shows object, configuration and seed.

    A longer name loses the words those columns show: a default name (``plate_kameleon_b1000_np_n5000_seed7``)
    repeats the object, the configuration and the seed, and what is left (``n5000``, a user's own word)
    tells the runs apart. What is still too long loses its middle.
    """
    labels = []
    for row in runs.iter_rows(named=True):
        name = str(row["run"])
        if len(name) <= SHORT_LABEL:
            labels.append(name)
            continue
        obj = str(row.get("object") or "").lower()
        rest = name[len(obj) + 1 :] if obj and name.lower().startswith(obj + "_") else name  # plate_large_...
        shown = {obj, f"seed{row.get('rng_seed')}"}
        words = set(re.split(r"[^0-9a-z]+", str(row.get("configuration") or "").lower())) - {""}
        kept = [
            token
            for token in rest.split("_")
            if token.lower() not in shown
            and token.lower() not in words
            and token.lower().lstrip("b") not in words
            and not set(re.split(r"[^0-9a-z]+", token.lower())) - {""} <= words  # approach-none: approach=none
        ]
        labels.append(middle_ellipsis("_".join(kept) or name, SHORT_LABEL))
    return _unambiguous(labels, runs)


def _unambiguous(labels: list[str], runs: pl.DataFrame) -> list[str]:
    """Short labels that tell the runs apart beside their object and configuration columns: a label two such
    runs share keeps the run's seed, then the full name where even that is not enough."""
    rows = list(runs.iter_rows(named=True))

    def shared(labels: list[str]) -> list[bool]:
        keys = [(label, row.get("object"), row.get("configuration")) for label, row in zip(labels, rows, strict=True)]
        return [keys.count(key) > 1 for key in keys]

    labels = [
        middle_ellipsis(f"{label}_seed{row.get('rng_seed')}", SHORT_LABEL) if twin else label
        for label, row, twin in zip(labels, rows, shared(labels), strict=True)
    ]
    return [str(row["run"]) if twin else label for label, row, twin in zip(labels, rows, shared(labels), strict=True)]


def terminal_table(df: pl.DataFrame, *, wide: bool = False) -> TerminalTable:
    """What ``kamlog stats`` prints for ``df`` (a run table, a summary or a layout): its view and how it fits."""
    shown = display_frame(df, wide=wide)
    if _is_summary(df):
        return TerminalTable(
            shown, keep=shown.columns.index("n"), priority=("n", *SUMMARY_DISPLAY), notes=_tolerance_note(shown)
        )
    if "run" in df.columns and "feasible" in df.columns:
        keep = sum(c in shown.columns for c in ("run", "object", "configuration"))
        shortened = not wide and shown["run"].to_list() != df["run"].to_list()
        note = ("run: names shortened (object, configuration and seed have columns); full names: --wide",) * shortened
        return TerminalTable(shown, keep=keep, priority=RUN_PRIORITY, notes=note + _tolerance_note(shown))
    if any(c.endswith(spread.RANGE_HEADER) for c in shown.columns):  # a layout: fold whole objects
        note = spread.NOTE if any(c.endswith(" paper") for c in shown.columns) else spread.RANGE_NOTE
        return TerminalTable(shown, keep=1, notes=(note,), groups=spread.object_groups(shown.columns))
    return TerminalTable(shown, keep=1)


def format_table(
    df: pl.DataFrame | TerminalTable,
    fmt: str = "table",
    out: str | os.PathLike | None = None,
    *,
    force: bool = False,
    wide: bool = False,
    columns: Sequence[str] | None = None,
    width: int | None = None,
) -> str | None:
    """Render a stats frame as text, or write it to a file.

    Args:
        df: any frame from this module, or its :func:`terminal_table` for ``fmt="table"``.
        fmt: ``table`` (aligned text that fits ``width``), ``csv``, ``json`` (a list of row objects) or
            ``parquet``; the last three hold every column of a frame.
        out: the output file; None returns the text (``parquet`` needs a file).
        force: overwrite an existing ``out``.
        wide, columns, width: for ``table``: every column; only these columns; the width to fit
            (default: the terminal's, 100 when piped).

    Returns:
        The text when ``out`` is None, else None.

    Raises:
        KamlogError: unknown format or column, parquet without a file, or ``out`` exists without ``force``;
            ``RecordingWriteError`` when ``out`` cannot be written.
    """
    if fmt not in FORMATS:
        raise KamlogError(f"--format: must be one of {', '.join(FORMATS)} (got {fmt!r})")
    out = check_output(out, force=force)
    frame = df.frame if isinstance(df, TerminalTable) else df
    if fmt == "parquet":
        if out is None:
            raise KamlogError("--format parquet: writes a binary file; give -o FILE")
        write_whole(out, frame.write_parquet)
        return None
    if fmt == "csv":
        text = frame.write_csv()
    elif fmt == "json":
        text = orjson.dumps(frame.to_dicts(), option=orjson.OPT_INDENT_2).decode() + "\n"
    else:
        table = df if isinstance(df, TerminalTable) else TerminalTable(df, keep=1)
        text = table.text(width=width, wide=wide, columns=columns)
    if out is None:
        return text
    write_whole(out, lambda tmp: tmp.write_text(text))
    return None


__all__ = [
    "FORMATS",
    "LAYOUTS",
    "NUMERIC",
    "TABLE2_ROWS",
    "TABLE3_ROWS",
    "display_frame",
    "format_table",
    "layout",
    "report",
    "short_run_labels",
    "summarise",
    "terminal_table",
]


def damage_notes(runs: pl.DataFrame) -> list[str]:
    """One note line per kind of damage among the runs a table was built from (``kamlog stats`` prints them)."""
    notes = []
    if (runs["status"] == "damaged").any():
        notes.append(
            f"kamlog: note: {int((runs['status'] == 'damaged').sum())} damaged recording(s) counted from their "
            "intact chunks only (status damaged)"
        )
    if runs["truncated"].any():
        notes.append(
            f"kamlog: note: {int(runs['truncated'].sum())} truncated recording(s) counted up to their last complete "
            "chunk (status truncated; † in layouts)"
        )
    return notes

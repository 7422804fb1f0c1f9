"""The bodies of ``kamlog stats`` and ``kamlog grasps``: their options checked, the work, and what they print.

:func:`stats_command` and :func:`grasps_command` take the commands' options as the command line gives them
and return a :class:`Printed`: the text for stdout and the lines for stderr (notes, ``wrote …``), which
``kamlog.cli`` echoes. Bad options are a ``KamlogError``, raised before any recording is read or file written.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

from kamlog.errors import KamlogError

DEFAULT_INPUT = Path("recordings")
EXTENSIONS = {"table": "txt", "csv": "csv", "json": "json", "parquet": "parquet", "netcdf": "nc"}
"""The file name extension of each ``--format``, for an output named by its folder (``-o DIR/``)."""


@dataclass
class Printed:
    """What a command prints: ``out`` on stdout (each item as it is), then the ``err`` lines on stderr."""

    out: list[str] = field(default_factory=list)
    err: list[str] = field(default_factory=list)

    def written(self, text: str | None, out: Path | None) -> None:
        """A table's text on stdout, or ``wrote OUT`` when it went to the file ``out``."""
        self.out.append(text if text is not None else f"wrote {out}\n")


def _table_options(fmt: str, out: Path | None, wide: bool, columns: str | None) -> list[str] | None:
    """``--columns`` as a list; refuses ``--wide`` or ``--columns`` without a table, a binary format without a file."""
    picked = [c.strip() for c in columns.split(",") if c.strip()] if columns else None
    if (wide or picked) and fmt != "table":
        raise KamlogError(f"--wide and --columns shape the terminal table; --format {fmt} holds every column")
    if fmt in ("parquet", "netcdf") and out is None:
        raise KamlogError(f"--format {fmt}: writes a binary file; give -o FILE")
    return picked


def stats_command(
    paths: Sequence[Path] | None,
    *,
    by: Sequence[str] | None,
    layout: str | None,
    value: str,
    view: str,
    figure: Path | None,
    fmt: str,
    out_arg: str | None,
    force: bool,
    wide: bool,
    columns: str | None,
    phase: str,
) -> Printed:
    """``kamlog stats``: the run table, a grouping or layout of it, a ``--view``, or the ArviZ export."""
    from kamlog.analysis import stats as st
    from kamlog.analysis.inputs import recording_paths
    from kamlog.analysis.stats import damage_notes
    from kamlog.outputs import check_output, output_path

    inputs = list(paths or [DEFAULT_INPUT])
    printed = Printed()
    name = "runs" if fmt == "netcdf" else "stats" if view == "runs" else view
    out = output_path(out_arg, f"{name}.{EXTENSIONS.get(fmt, fmt)}")
    read = list(paths or []) + recording_paths(inputs)
    for target in (out, figure):
        check_output(target, force=force, inputs=read)
    picked = _table_options(fmt, out, wide, columns)
    if fmt == "netcdf" or view == "mcmc":
        _stats_arviz(
            printed,
            inputs,
            view,
            fmt,
            out,
            force,
            phase,
            by=by,
            layout=layout,
            figure=figure,
            wide=wide,
            columns=picked,
        )
        return printed
    if view != "runs" or figure is not None:
        from kamlog.analysis import breakdown

        if view == "runs" or layout:
            raise KamlogError(
                "--figure needs --view reasons or rim" if view == "runs" else "--view and --layout: give one"
            )
        table, runs = breakdown.view_report(inputs, view, by=by, figure=figure, force=force)
        shown = breakdown.terminal_table(view, table, wide=wide or bool(picked)) if fmt == "table" else table
        printed.written(st.format_table(shown, fmt, out, force=force, wide=wide, columns=picked), out)
        if figure is not None:
            printed.err.append(f"wrote {figure}")
        printed.err += damage_notes(runs)
        return printed
    frame, runs = st.report(inputs, by=by, layout_kind=layout, value=value)
    shown = st.terminal_table(frame, wide=wide or bool(picked)) if fmt == "table" else frame
    printed.written(st.format_table(shown, fmt, out, force=force, wide=wide, columns=picked), out)
    printed.err += damage_notes(runs)
    analytic = runs.filter(pl.col("target") != "grasp")
    if layout and len(analytic) < len(runs) and len(analytic):
        printed.err.append(
            f"kamlog: note: {len(analytic)} run(s) of analytic targets left out of the layout (they have no "
            f"grasps): {', '.join(analytic['object'].unique(maintain_order=True))}"
        )
    return printed


def _stats_arviz(printed: Printed, paths, view, fmt, out, force, phase, *, by, layout, figure, wide, columns) -> None:
    """``kamlog stats --format netcdf`` (the runs as an ArviZ DataTree) and ``--view mcmc`` (its summary)."""
    from kamlog.analysis import datatree
    from kamlog.analysis import stats as st
    from kamlog.analysis.terminal import TerminalTable

    if by or layout or figure is not None:
        raise KamlogError("--format netcdf and --view mcmc take no --by, --layout or --figure")
    if fmt == "netcdf":
        if view not in ("runs", "mcmc"):
            raise KamlogError(f"--format netcdf writes the runs themselves; --view {view} is a table")
        printed.out.append(f"wrote {datatree.write_netcdf(datatree.to_datatree(paths, phase=phase), out)}\n")
        return
    summary = datatree.mcmc_summary(paths, phase=phase)
    # the view's point is R-hat: the frame's order (R-hat, the ESS, ...) is the order a narrow terminal keeps
    shown = TerminalTable(summary, keep=3) if fmt == "table" else summary
    printed.written(st.format_table(shown, fmt, out, force=force, wide=wide, columns=columns), out)
    alone = summary.filter(pl.col("runs") == 1).select("object", "configuration").unique(maintain_order=True)
    if len(alone):
        groups = "; ".join(f"{o}, {c}" for o, c in alone.iter_rows())
        printed.err.append(
            f"kamlog: note: r_hat is null for {len(alone)} configuration(s) of one run (R-hat compares at least "
            f"two runs of a configuration): {groups}"
        )


def grasps_command(
    paths: Sequence[Path] | None,
    *,
    top: int | None,
    min_epsilon: float | None,
    position_tolerance: float,
    angle_tolerance: float,
    fmt: str,
    out_arg: str | None,
    seed_out: Path | None,
    force: bool,
    object_name: str | None = None,
    wide: bool = False,
    columns: str | None = None,
) -> Printed:
    """``kamlog grasps``: the distinct feasible grasps of runs as a table or file, and as a seed file."""
    from kamlog.analysis import grasps as gr
    from kamlog.analysis import stats as st
    from kamlog.analysis.inputs import recording_paths
    from kamlog.outputs import check_output, output_path

    inputs = list(paths or [DEFAULT_INPUT])
    printed = Printed()
    tolerance = gr.Tolerance(position_tolerance, angle_tolerance)
    out = output_path(out_arg, f"grasps.{EXTENSIONS[fmt]}")
    read = list(paths or []) + recording_paths(inputs)
    for target in (out, seed_out):
        check_output(target, force=force, inputs=read)
    picked = _table_options(fmt, out, wide, columns)
    table = gr.grasps(inputs, tolerance=tolerance, top=top, min_epsilon=min_epsilon, object_name=object_name)
    seed = gr.seed_of(table, ", ".join(map(str, inputs))) if seed_out is not None else None  # refused before output
    if fmt == "table":
        printed.out.append(f"{len(table)} distinct feasible grasp(s), clustered at {tolerance.describe()}\n")
    if fmt != "table" or len(table) or out is not None:  # an empty listing on a terminal is its headline alone
        shown = gr.terminal_table(table, wide=wide) if fmt == "table" else table
        printed.written(st.format_table(shown, fmt, out, force=force, wide=wide, columns=picked), out)
    if seed is not None and seed_out is not None:
        from kamlog.seeds import write_seed

        printed.err.append(f"wrote {write_seed(seed, seed_out, force=force)}: {len(table)} grasp(s) as a chain seed")
    return printed

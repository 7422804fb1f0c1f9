"""One self-contained HTML page of a folder of runs or a ``kamlog reproduce`` output (``kamlog report``).

:func:`report` reads the folder's recordings (and, for a reproduction, its ``reproduce.json`` and
``runs.csv``) and writes one HTML file that needs no network: images are inline PNGs drawn with matplotlib,
script and style are inline. In order: the sortable runs table; Tables II and III beside the paper's with
their figures and the claims (a reproduction only); the reason and rim-distance breakdowns; the feasible
proposals over the iterations per configuration; the best distinct grasps of each object. An existing
``out`` without ``force``, or a folder without runs, is a ``KamlogError``. See docs/exports.md.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import struct
import tempfile
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path

import polars as pl

from kamlog.analysis.inputs import recording_paths
from kamlog.errors import KamlogError
from kamlog.outputs import check_output, write_whole

BEST_GRASPS = 5
"""Grasps shown per object."""
RUN_COLUMNS = (
    "run",
    "object",
    "configuration",
    "rng_seed",
    "status",
    "iterations_completed",
    "feasible",
    "feasible_sampling",
    "distinct_feasible",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
    "wall_seconds",
)
CLAIM_COLUMNS = ("claim", "statement", "object", "a", "b", "n_a", "n_b", "mean_a", "mean_b", "ratio", "p", "verdict")
GRASP_COLUMNS = ("run", "configuration", "cluster", "first_iteration", "size", "epsilon", "lift_outcome", "lift_slip",
                 "x", "y", "z", "qw", "qx", "qy", "qz", "fingers")  # fmt: skip

# Layout: prose keeps a readable measure, tables and figures may use the whole window (a wide table
# scrolls inside its own box), and the page keeps a margin from the window's edge at any width.
# A figure never shrinks below 3/4 of its drawn size (its <img> says how wide: min-width), so its
# labels stay readable on a narrow window; it scrolls sideways instead.
_STYLE = """
body { font-family: system-ui, sans-serif; color: #222; margin: 1.5em auto; max-width: 2000px;
       padding: 0 clamp(1em, 3vw, 2.5em); box-sizing: border-box; }
p, ul, details > summary { max-width: 80em; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
nav a { margin-right: 1em; display: inline-block; }
table { border-collapse: collapse; font-size: .82em; margin: .8em 0; }
th, td { border: 1px solid #ddd; padding: .25em .5em; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; white-space: normal; vertical-align: bottom; } td.text, th.text { text-align: left; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th[data-dir="asc"]::after { content: " ▲"; } table.sortable th[data-dir="desc"]::after { content: " ▼"; }
.problem { background: #fff3f0; border-left: 4px solid #c0392b; padding: .5em .8em; }
#unfinished td.text { white-space: normal; min-width: 12em; }
.scroll { overflow-x: auto; max-width: 100%; }
figure { margin: .8em 0; overflow-x: auto; max-width: 100%; }
figure img { display: block; max-width: 100%; height: auto; }
.note { color: #555; font-size: .9em; }
"""

# Sort a table by the clicked header: numbers as numbers, the rest as text; a second click reverses.
_SCRIPT = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, col) {
    th.addEventListener("click", function () {
      var body = table.tBodies[0], rows = Array.from(body.rows);
      var dir = th.dataset.dir === "asc" ? "desc" : "asc";
      table.querySelectorAll("th").forEach(function (h) { delete h.dataset.dir; });
      th.dataset.dir = dir;
      function key(row) {
        var text = row.cells[col].textContent.trim(), n = parseFloat(text);
        return text !== "" && !isNaN(n) && isFinite(text) ? n : text;
      }
      rows.sort(function (a, b) {
        var x = key(a), y = key(b), order;
        if (typeof x === "number" && typeof y === "number") order = x - y;
        else order = String(x).localeCompare(String(y));
        return dir === "asc" ? order : -order;
      });
      rows.forEach(function (row) { body.appendChild(row); });
    });
  });
});
"""


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return f"{value:.4g}"
    return str(value)


def html_table(frame: pl.DataFrame, *, sortable: bool = False) -> str:
    """A polars frame as an HTML table (escaped; numbers right-aligned, text left-aligned)."""
    numeric = {c for c, t in frame.schema.items() if t.is_numeric()}
    css = lambda c: "" if c in numeric else ' class="text"'  # noqa: E731
    # A long header may break after an underscore, so that it is no wider than its column's values.
    head = "".join(f"<th{css(c)}>{html.escape(c).replace('_', '_<wbr>')}</th>" for c in frame.columns)
    body = "".join(
        "<tr>" + "".join(f"<td{css(c)}>{html.escape(_cell(v))}</td>" for c, v in zip(frame.columns, row, strict=True))
        + "</tr>"
        for row in frame.iter_rows()
    )  # fmt: skip
    kind = ' class="sortable"' if sortable else ""
    return f'<div class="scroll"><table{kind}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


SMALLEST = 0.75
"""The smallest scale a figure is shown at (``min-width``): its labels stay readable on a narrow window."""


def _png(fig, alt: str) -> str:
    """A matplotlib figure as an inline figure (PNG, base64; :func:`figure_html`)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, metadata={"Software": None})
    return figure_html(buffer.getvalue(), alt)


def figure_html(data: bytes, alt: str) -> str:
    """A PNG as ``<figure><img></figure>``: with its alt text, its drawn size, and a ``min-width`` of
    :data:`SMALLEST` of its width (below that its figure box scrolls sideways)."""
    width, height = struct.unpack(">II", data[16:24])  # the IHDR chunk, right after the 8-byte signature
    return (
        f'<figure><img alt="{html.escape(alt)}" width="{width}" height="{height}" '
        f'style="min-width: {math.ceil(SMALLEST * width)}px" '
        f'src="data:image/png;base64,{base64.b64encode(data).decode()}"></figure>'
    )


def _file_png(draw, alt: str) -> str:
    """An image drawn by a function that writes a PNG file (the breakdown and paper figures), inline."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "figure.png"
        draw(path)
        return figure_html(path.read_bytes(), alt)


def feasible_figure(evaluations: pl.DataFrame, runs: pl.DataFrame):
    """Per object, the feasible proposals found up to each iteration: one line per run, one colour per
    configuration (the same colour on every object), the legend below the panels, off the curves.

    Args:
        evaluations: ``path``, ``iteration`` and ``reason`` of every evaluation of grasp runs
            (:func:`kamlog.analysis.breakdown.evaluation_frame`); a feasible proposal's reason is ``feasible``.
        runs: ``path``, ``object`` and ``configuration`` of those runs (the labels the page shows).
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    from kamlog.analysis.stats import configuration_key, table_objects

    curves = (
        evaluations.sort("path", "iteration")
        .group_by("path", maintain_order=True)
        .agg("iteration", (pl.col("reason") == "feasible").cum_sum().alias("found"))
        .join(runs.select("path", "object", "configuration"), on="path", how="inner", maintain_order="left")
    )
    rank = {name: i for i, name in enumerate(table_objects("table2") + table_objects("table3"))}
    objects = sorted(dict.fromkeys(curves["object"].to_list()), key=lambda o: rank.get(o, len(rank)))  # paper's first
    configurations = sorted(set(curves["configuration"].to_list()), key=configuration_key)
    colours = {c: f"C{i % 10}" for i, c in enumerate(configurations)}
    styles = {c: ("-", "--", ":")[i // 10 % 3] for i, c in enumerate(configurations)}
    cols = min(3, len(objects))
    rows = math.ceil(len(objects) / cols)
    # A fixed layout, in inches: matplotlib's constrained layout would triple the time to draw it.
    panel_w, panel_h, gap_w, gap_h, left, right, top, bottom = 3.8, 2.1, 0.8, 0.8, 0.75, 0.15, 0.35, 0.55
    legend = 0.15 + 0.22 * math.ceil(len(configurations) / 3)
    width = left + cols * panel_w + (cols - 1) * gap_w + right
    height = top + rows * panel_h + (rows - 1) * gap_h + bottom + legend
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(
        left=left / width,
        right=1 - right / width,
        top=1 - top / height,
        bottom=(bottom + legend) / height,
        wspace=gap_w / panel_w,
        hspace=gap_h / panel_h,
    )
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, object_name in zip(axes.flat, objects, strict=False):
        for _, iterations, found, _, configuration in curves.filter(pl.col("object") == object_name).iter_rows():
            ax.plot(iterations, found, lw=1.3, color=colours[configuration], ls=styles[configuration], alpha=0.85)
        ax.set_title(str(object_name), fontsize=11)
        ax.set_ylim(bottom=0, top=max(1.0, ax.get_ylim()[1]))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("iteration", fontsize=10)
        ax.set_ylabel("feasible so far", fontsize=10)
        ax.tick_params(labelsize=9)
    for ax in list(axes.flat)[len(objects) :]:
        ax.set_visible(False)
    handles = [Line2D([], [], color=colours[c], ls=styles[c], lw=2) for c in configurations]
    fig.legend(
        handles, configurations, loc="lower center", ncol=3, fontsize=9, frameon=False, bbox_to_anchor=(0.5, 0.01)
    )
    return fig


def _written_with(folder: Path, name: str) -> Path | None:
    """``folder/name`` if ``kamlog reproduce`` wrote it with the folder's ``runs.csv`` (not before it), else None.

    reproduce writes runs.csv, then from it the figures and claims.csv: those are the same numbers the
    report would compute again from runs.csv, and drawing them is most of a report's time.
    """
    path = folder / name
    try:
        return path if path.stat().st_mtime_ns >= (folder / "runs.csv").stat().st_mtime_ns else None
    except OSError:
        return None


def _reproduction(folder: Path) -> str:
    """Tables II and III beside the paper's, their figures (reproduce's own, when it wrote them with
    runs.csv), and the claims (likewise claims.csv); a reproduce output only."""
    from kamlog.analysis import claims, paper, spread
    from kamlog.analysis.experiments import summarise_runs

    runs = pl.read_csv(folder / "runs.csv", infer_schema_length=None)
    parts = []
    for table in paper.TABLES:
        part = runs.filter(pl.col("table") == table)
        if len(part) == 0:
            continue
        comparison = paper.compare(summarise_runs(part), table)
        parts.append(f"<h3>{html.escape(paper.TITLES[table])}</h3>")
        parts.append(f'<p class="note">{html.escape(paper.OURS)}; {html.escape(spread.NOTE)}.</p>')
        parts.append(html_table(paper.wide(comparison, table)))
        alt = f"{paper.TITLES[table]}: per object and row, our runs, their mean and range, and the paper's count"
        drawn = _written_with(folder, f"{table}.png")
        if drawn is not None:
            parts.append(figure_html(drawn.read_bytes(), alt))
        else:
            parts.append(_file_png(lambda out, c=comparison, t=table: paper.figure(c, t, out), alt))
    written = _written_with(folder, "claims.csv")
    tested = pl.read_csv(written, infer_schema_length=None) if written else claims.claims(runs, "feasible")
    shown = [c for c in CLAIM_COLUMNS if c in tested.columns]
    pooled = tested.filter(pl.col("object") == "pooled")
    parts.append("<h3>The paper's claims, tested over the seeds</h3>")
    parts.append(f'<p class="note">Pooled over the objects: {pooled["verdict"].to_list().count("supported")} of '
                 f"{len(pooled)} comparisons supported at p &lt; 0.05 (feasible proposals per run).</p>")  # fmt: skip
    parts.append(html_table(pooled.select(shown), sortable=True))
    per_object = html_table(tested.filter(pl.col("object") != "pooled").select(shown), sortable=True)
    parts.append(f"<details><summary>Per object</summary>{per_object}</details>")
    return "\n".join(parts)


def unfinished_tasks(folder: Path) -> tuple[str, pl.DataFrame] | None:
    """A reproduction's summary line and its failed and skipped tasks (task, status, error, path), from
    ``reproduce.json``; None when the folder has none.

    Raises:
        KamlogError: ``reproduce.json`` is not valid JSON, or not a JSON object.
    """
    manifest = folder / "reproduce.json"
    if not manifest.is_file():
        return None
    try:
        plan = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise KamlogError(f"{manifest}: not readable as reproduce.json ({exc})") from None
    if not isinstance(plan, dict):
        raise KamlogError(f"{manifest}: not a reproduce.json (not a JSON object)")
    found = plan.get("tasks")
    listed: list = found if isinstance(found, list) else []  # none listed: nothing failed
    rank = {"failed": 0, "skipped": 1}
    tasks = [t for t in listed if isinstance(t, dict) and t.get("status") in rank]
    tasks.sort(key=lambda t: rank[t["status"]])  # the failures first: the skipped tasks name them
    frame = pl.DataFrame(
        [{"task": t.get("name"), "status": t["status"], "error": t.get("error"), "path": t.get("path")} for t in tasks],
        schema={"task": pl.String, "status": pl.String, "error": pl.String, "path": pl.String},
    )
    return str(plan.get("report") or f"{len(listed)} tasks"), frame


def _unfinished_section(summary: str, tasks: pl.DataFrame) -> str:
    """The failed and skipped tasks with their errors, and what their absence does to the tables below."""
    return (
        f'<p class="problem">{html.escape(summary)}. A failed or skipped task has no recording: its cells in '
        "the tables below show – (or count fewer seeds), and a claim that needs it reads untested. Fix the cause "
        "and run the same <code>kamlog reproduce</code> again: it runs only what is missing.</p>" + html_table(tasks)
    )


def _grid_labels(runs: pl.DataFrame, folder: Path) -> pl.DataFrame:
    """A reproduction's runs under the grid's labels (the paper's rows: ``[1000,np]`` also in a grid
    whose iterations are scaled), from its ``runs.csv``, and the method options its ``--config`` changed."""
    from kamlog.method_options import protocol_text

    grid = pl.read_csv(folder / "runs.csv", infer_schema_length=None, columns=["path", "object", "configuration"])
    labels = {str(Path(p).resolve()): (o, c) for p, o, c in grid.iter_rows()}
    found = []
    for row in runs.iter_rows(named=True):
        object_name, label = labels.get(str(Path(row["path"]).resolve()), (row["object"], None))
        options = protocol_text(row) if label is not None else ""
        found.append((object_name, row["configuration"] if label is None else f"{label} {options}".strip()))
    return runs.with_columns(
        pl.Series("object", [f[0] for f in found], dtype=pl.String),
        pl.Series("configuration", [f[1] for f in found], dtype=pl.String),
    )


def report(
    folder: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Write the report page of the runs under ``folder`` to ``out`` (see docs/exports.md).

    Args:
        progress: called with what the report does next (reading the runs, drawing a figure, ...).

    Raises:
        KamlogError: ``folder`` is missing or holds no run recordings, or ``out`` breaks
            :func:`kamlog.outputs.check_output` (it may be none of the runs).
    """

    folder = Path(folder)
    if not folder.is_dir():
        raise KamlogError(f"{folder}: not a folder (kamlog report takes a folder of runs)")
    target = check_output(out, force=force, inputs=recording_paths([folder]), what="run")
    assert target is not None
    step = progress or (lambda _what: None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        runs, evaluations, listed = _read_runs(folder, step)
        reproduction = (folder / "reproduce.json").is_file() and (folder / "runs.csv").is_file()
        unfinished = unfinished_tasks(folder)
        if reproduction:
            runs = _grid_labels(runs, folder)
        sections = []
        if unfinished is not None and len(unfinished[1]):
            sections.append(("unfinished", "Failed and skipped tasks", _unfinished_section(*unfinished)))
        sections.append(("runs", "Runs", _runs_section(runs)))
        if reproduction:
            step("Tables II and III")
            sections.append(("tables", "Tables II and III beside the paper", _reproduction(folder)))
        grasping = runs.filter(pl.col("target") == "grasp")
        if len(grasping):
            labels = grasping.select("run", "path", "object", "configuration")  # the page's labels
            evaluations = labels.join(evaluations, on="path", how="inner", maintain_order="left")
            listed = listed.drop("object", "configuration").join(
                labels.drop("run"), on="path", how="left", maintain_order="left"
            )
            step("drawing the figures")
            sections.append(("failures", "Why proposals ended as they did", _breakdowns(evaluations)))
            alt = ("Feasible proposals found up to each iteration, one panel per object, one line per run, "
                   "coloured by configuration")  # fmt: skip
            figure = _png(feasible_figure(evaluations, grasping), alt)
            sections.append(("feasible", "Feasible proposals over the iterations", figure))
            sections.append(("grasps", "Best grasps", _best_grasps(listed)))
    notes = sorted({str(w.message) for w in caught})
    if not len(grasping):
        notes.append("The runs sample analytic targets: they have no grasps, so no grasp figures or grasps.")
    step("writing the page")
    page = _page(folder, runs, sections, notes)
    write_whole(target, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    return target


ESS_NOTE = (
    "ess_log_density: the effective sample size of log π over the sampling phase; blank where the chain is "
    "too short for it or log π is −∞ at some state (an infeasible grasp without a rim score)."
)


def _runs_section(runs: pl.DataFrame) -> str:
    """The runs table: the :data:`RUN_COLUMNS` the runs have, less those blank in every run (named below it)."""
    present = [c for c in RUN_COLUMNS if c in runs.columns]
    blank = [c for c in present if runs[c].null_count() == len(runs)]
    shown = [c for c in present if c not in blank]
    notes = ["Click a column header to sort."]
    if "ess_log_density" in shown:
        notes.append(ESS_NOTE)
    if blank:
        notes.append(f"Left out, blank in every run: {', '.join(blank)}.")
    return f'<p class="note">{html.escape(" ".join(notes))}</p>' + html_table(runs.select(shown), sortable=True)


def _breakdowns(evaluations: pl.DataFrame) -> str:
    """The reasons and rim-distance figures per object (the views of ``kamlog stats --view``)."""
    from kamlog.analysis import breakdown

    reasons = breakdown.reasons_table(evaluations, by="object")
    rims = breakdown.rim_table(evaluations, by="object")
    return _file_png(
        lambda o: breakdown.reasons_figure(reasons, o, title="Reasons per phase"),
        "Why proposals ended as they did: per object and phase, a bar of the shares of each reason",
    ) + _file_png(
        lambda o: breakdown.rim_figure(rims, o, title="Rim distance d per phase"),
        "Rim distance of proposals, accepted proposals and chain states per object and phase (log scale)",
    )


def _read_runs(folder: Path, step: Callable[[str], None]) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """The stats table of the runs under ``folder``, every evaluation of its grasp runs
    (:func:`kamlog.analysis.evaluations.messages_evaluations`) and their distinct feasible grasps
    (:func:`kamlog.analysis.grasps.messages_grasps`), from one pass over each recording."""
    from kamlog.analysis import grasps
    from kamlog.analysis.evaluations import EVALUATION_FRAME, EVALUATION_TOPICS, messages_evaluations
    from kamlog.analysis.run_rows import stats_table
    from kamlog.recording import read

    total = len(recording_paths([folder]))
    frames: list[pl.DataFrame] = []
    rows: list[dict] = []

    def keep(row: dict, messages: dict) -> None:
        done[0] += 1
        step(f"reading the runs ({done[0]} of {total} files)")
        if row["target"] != "grasp":
            return
        frames.append(messages_evaluations(row["path"], row["burn_in"] or 0, messages))
        if row["feasible"] and row["status"] != "damaged":  # a damaged file is read again, with its warning
            rows.extend(grasps.messages_grasps(row["path"], messages))
        elif row["feasible"]:
            rows.extend(grasps.recording_grasps(row["path"], read(row["path"], topics=grasps.TOPICS)))

    done = [0]
    step(f"reading the runs (0 of {total} files)")
    runs = stats_table([folder], each=keep, extra=(*EVALUATION_TOPICS, *grasps.TOPICS))
    evaluations = pl.concat(frames) if frames else pl.DataFrame(schema=EVALUATION_FRAME)
    return runs, evaluations, grasps.listing(rows)


def _best_grasps(listed: pl.DataFrame) -> str:
    from kamlog.analysis.grasps import DEFAULT_TOLERANCE

    parts = [f'<p class="note">Distinct feasible grasps, clustered at {DEFAULT_TOLERANCE.describe()}; '
             f"the {BEST_GRASPS} best of each object by ε (poses in the object frame).</p>"]  # fmt: skip
    for (object_name,), part in listed.group_by("object", maintain_order=True):
        parts.append(f"<h3>{html.escape(str(object_name))}</h3>")
        parts.append(html_table(part.head(BEST_GRASPS).select(GRASP_COLUMNS)))
    if len(listed) == 0:
        parts.append("<p>No run found a feasible grasp.</p>")
    return "\n".join(parts)


def _page(folder: Path, runs: pl.DataFrame, sections: Iterable[tuple[str, str, str]], notes: list[str]) -> str:
    from kamlog import __version__

    sections = list(sections)
    nav = " ".join(f'<a href="#{key}">{html.escape(title)}</a>' for key, title, _ in sections)
    body = "\n".join(
        f'<section id="{key}"><h2>{html.escape(title)}</h2>\n{content}</section>' for key, title, content in sections
    )
    warned = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>kamlog report: {html.escape(folder.name)}</title>
<style>{_STYLE}</style></head>
<body>
<h1>kamlog report: {html.escape(folder.name)}</h1>
<p class="note">{len(runs)} run(s) under {html.escape(str(folder))}; kamlog {html.escape(__version__)}.</p>
{f'<ul class="note">{warned}</ul>' if notes else ""}
<nav>{nav}</nav>
{body}
<script>{_SCRIPT}</script>
</body></html>
"""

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
import math
import os
import tempfile
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import polars as pl

from kamlog import channels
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

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1150px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
nav a { margin-right: 1em; }
table { border-collapse: collapse; font-size: .82em; margin: .8em 0; }
th, td { border: 1px solid #ddd; padding: .25em .5em; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th[data-dir="asc"]::after { content: " ▲"; } table.sortable th[data-dir="desc"]::after { content: " ▼"; }
.scroll { overflow-x: auto; } img { max-width: 100%; } .note { color: #555; font-size: .9em; }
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
    head = "".join(f"<th{css(c)}>{html.escape(c)}</th>" for c in frame.columns)
    body = "".join(
        "<tr>" + "".join(f"<td{css(c)}>{html.escape(_cell(v))}</td>" for c, v in zip(frame.columns, row, strict=True))
        + "</tr>"
        for row in frame.iter_rows()
    )  # fmt: skip
    kind = ' class="sortable"' if sortable else ""
    return f'<div class="scroll"><table{kind}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


def _png(fig) -> str:
    """A matplotlib figure as an inline ``<img>`` (PNG, base64), closed afterwards."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    return _img(buffer.getvalue())


def _img(data: bytes, alt: str = "") -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def _file_png(draw, name: str) -> str:
    """An image drawn by a function that writes a PNG file (the breakdown and paper figures), inline."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        draw(path)
        return _img(path.read_bytes(), name)


def feasible_figure(runs: pl.DataFrame):
    """Per configuration, the feasible proposals found up to each iteration, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from kamlog.recording import read

    groups = runs.group_by("object", "configuration", maintain_order=True).agg("path", "run")
    n = len(groups)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.8 * rows), squeeze=False)
    for ax, (object_name, configuration, paths, names) in zip(axes.flat, groups.iter_rows(), strict=False):
        for path, name in zip(paths, names, strict=True):
            ev = read(path, topics=[channels.EVALUATION.topic]).get(channels.EVALUATION.topic)
            if ev is None or len(ev) == 0:
                continue
            ev = ev.sort("iteration")
            found = np.cumsum(ev["feasible"].fill_null(False).to_numpy() & (ev["reason"] != "analytic").to_numpy())
            ax.plot(ev["iteration"].to_numpy(), found, lw=1.2, label=name)
        ax.set_title(f"{object_name}: {configuration}", fontsize=9)
        ax.set_ylim(bottom=0, top=max(1.0, ax.get_ylim()[1]))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("iteration", fontsize=8)
        ax.set_ylabel("feasible so far", fontsize=8)
        ax.tick_params(labelsize=7)
        if len(paths) <= 6:
            ax.legend(fontsize=6, loc="upper left")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


def _reproduction(folder: Path) -> str:
    """Tables II and III beside the paper's, their figures, and the claims (a reproduce output only)."""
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
        parts.append(_file_png(lambda out, c=comparison, t=table: paper.figure(c, t, out), f"{table}.png"))
    tested = claims.claims(runs, "feasible")
    shown = [c for c in CLAIM_COLUMNS if c in tested.columns]
    pooled = tested.filter(pl.col("object") == "pooled")
    parts.append("<h3>The paper's claims, tested over the seeds</h3>")
    parts.append(f'<p class="note">Pooled over the objects: {pooled["verdict"].to_list().count("supported")} of '
                 f"{len(pooled)} comparisons supported at p &lt; 0.05 (feasible proposals per run).</p>")  # fmt: skip
    parts.append(html_table(pooled.select(shown), sortable=True))
    per_object = html_table(tested.filter(pl.col("object") != "pooled").select(shown), sortable=True)
    parts.append(f"<details><summary>Per object</summary>{per_object}</details>")
    return "\n".join(parts)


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


def report(folder: str | os.PathLike, out: str | os.PathLike, *, force: bool = False) -> Path:
    """Write the report page of the runs under ``folder`` to ``out`` (see docs/exports.md).

    Raises:
        KamlogError: ``folder`` is missing or holds no run recordings, or ``out`` breaks
            :func:`kamlog.outputs.check_output` (it may be none of the runs).
    """
    from kamlog.analysis import breakdown
    from kamlog.analysis.grasps import DEFAULT_TOLERANCE, grasps
    from kamlog.analysis.run_rows import stats_table

    folder = Path(folder)
    if not folder.is_dir():
        raise KamlogError(f"{folder}: not a folder (kamlog report takes a folder of runs)")
    target = check_output(out, force=force, inputs=recording_paths([folder]), what="run")
    assert target is not None
    import matplotlib

    matplotlib.use("Agg")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        runs = stats_table([folder])
        reproduction = (folder / "reproduce.json").is_file() and (folder / "runs.csv").is_file()
        if reproduction:
            runs = _grid_labels(runs, folder)
        sections = [
            ("runs", "Runs", html_table(runs.select([c for c in RUN_COLUMNS if c in runs.columns]), sortable=True))
        ]
        if reproduction:
            sections.append(("tables", "Tables II and III beside the paper", _reproduction(folder)))
        grasping = runs.filter(pl.col("target") == "grasp")
        if len(grasping):
            paths = grasping["path"].to_list()
            reasons = breakdown.reasons_table(paths, by="object")
            rims = breakdown.rim_table(paths, by="object")
            sections.append(
                (
                    "failures",
                    "Why proposals ended as they did",
                    _file_png(lambda o: breakdown.reasons_figure(reasons, o, title="Reasons per phase"), "reasons.png")
                    + _file_png(lambda o: breakdown.rim_figure(rims, o, title="Rim distance d per phase"), "rim.png"),
                )
            )
        sections.append(("feasible", "Feasible proposals over the iterations", _png(feasible_figure(runs))))
        if len(grasping):
            listed = grasps(grasping["path"].to_list())
            parts = [f'<p class="note">Distinct feasible grasps, clustered at {DEFAULT_TOLERANCE.describe()}; '
                     f"the {BEST_GRASPS} best of each object by ε (poses in the object frame).</p>"]  # fmt: skip
            for (object_name,), part in listed.group_by("object", maintain_order=True):
                parts.append(f"<h3>{html.escape(str(object_name))}</h3>")
                parts.append(html_table(part.head(BEST_GRASPS).select(GRASP_COLUMNS)))
            if len(listed) == 0:
                parts.append("<p>No run found a feasible grasp.</p>")
            sections.append(("grasps", "Best grasps", "\n".join(parts)))
    notes = sorted({str(w.message) for w in caught})
    page = _page(folder, runs, sections, notes)
    write_whole(target, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    return target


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
<p class="note">{len(runs)} run(s) under {html.escape(str(folder))}; kamlog {html.escape(__version__)}.
Click a column header of the runs table to sort it.</p>
{f'<ul class="note">{warned}</ul>' if notes else ""}
<nav>{nav}</nav>
{body}
<script>{_SCRIPT}</script>
</body></html>
"""

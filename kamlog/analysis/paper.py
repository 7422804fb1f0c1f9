"""The paper's published Tables II and III as data, and our numbers beside them (table and figure).

Zech, Xiong, Piater, "Active and Transfer Learning of Grasps by Kernel Adaptive MCMC": Table II
(``tab:res_learning``) and Table III (``tab:res_tlearning``) give one number per cell, the "number of
sampled gripper poses yielding feasible grasps" of a single run. We compare a mean ± sd over seeds.

Table III has two halves, one per transfer object of each kind (its caption: "the arrangement of
results corresponds to" the figure of the transfer objects, two rows of three). The paper does not
name its objects; we map the upper half to the first transfer object of each kind in kamlog's
catalogue (``pitcher_tall``, ``pan_small``, ``soup_plate``) and the lower half to the second
(``pitcher_tall_wide``, ``pan_large``, ``plate_large``). Within a half the rows are [1000, c], [0, z],
[2000, c], [0, z]; following the paper's text (DESIGN.md), the first [0, z] row is the z of the
burn-in-1000 source run (4000 iterations) and the second that of the burn-in-2000 source (3000
iterations) — the caption instead assigns 4000 iterations to the upper half and 3000 to the lower.
"""

from __future__ import annotations

import math
from pathlib import Path

import polars as pl

from kamlog.analysis.stats import TABLE2_ROWS, TABLE3_ROWS  # one source for the row labels

TABLES = ("table2", "table3")

RW = TABLE2_ROWS[0]
ROWS = {"table2": TABLE2_ROWS, "table3": TABLE3_ROWS}
COLUMNS = {
    "table2": ("pitcher", "pan", "plate"),
    "table3": ("pitcher_tall", "pan_small", "soup_plate", "pitcher_tall_wide", "pan_large", "plate_large"),
}
TITLES = {
    "table2": "Table II: feasible grasps during grasp learning",
    "table3": "Table III: feasible grasps during transfer learning",
}

_T2 = {  # Pitcher, Pan, Plate
    RW: (12, 3, 20),
    "MCMC Kameleon [1000,np]": (12, 10, 35),
    "MCMC Kameleon [1000,p]": (2, 34, 20),
    "MCMC Kameleon [2000,np]": (16, 54, 95),
    "MCMC Kameleon [2000,p]": (14, 115, 81),
}
_T3 = {  # upper half (Pitcher, Pan, Plate), then lower half
    "MCMC Kameleon [1000,c]": (3, 53, 117, 3, 29, 45),
    "MCMC Kameleon [0,z from 1000]": (0, 0, 0, 0, 0, 0),
    "MCMC Kameleon [2000,c]": (2, 19, 7, 1, 6, 62),
    "MCMC Kameleon [0,z from 2000]": (4, 68, 0, 0, 41, 0),
}
PUBLISHED: dict[str, dict[str, dict[str, int]]] = {
    "table2": {row: dict(zip(COLUMNS["table2"], values)) for row, values in _T2.items()},
    "table3": {row: dict(zip(COLUMNS["table3"], values)) for row, values in _T3.items()},
}
"""``PUBLISHED[table][configuration][object]``: the paper's feasible-grasp count of that cell."""


def published(table: str) -> pl.DataFrame:
    """The paper's table in long form: configuration, object, paper."""
    rows = [
        {"configuration": c, "object": o, "paper": v} for c, cells in PUBLISHED[table].items() for o, v in cells.items()
    ]
    return pl.DataFrame(rows, schema={"configuration": pl.String, "object": pl.String, "paper": pl.Int64})


def compare(ours: pl.DataFrame, table: str) -> pl.DataFrame:
    """Join our summary to the paper's numbers, in the paper's row and column order.

    Args:
        ours: one row per (object, configuration) with ``mean``, ``sd``, ``n`` and ``values`` (the
            per-seed counts), as :func:`kamlog.analysis.experiments.summarise_runs` returns.
        table: ``table2`` or ``table3``.

    Returns:
        configuration, object, mean, sd, n, values, paper (cells we did not run have n = 0).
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
        .select("configuration", "object", "mean", "sd", "n", "values", "paper")
    )


def cell(mean: float | None, sd: float | None, n: int) -> str:
    """``mean ± sd`` (``mean`` alone for one seed, ``–`` when nothing ran)."""
    if not n or mean is None:
        return "–"
    if n == 1 or sd is None or math.isnan(sd):
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {sd:.1f}"


def wide(comparison: pl.DataFrame, table: str) -> pl.DataFrame:
    """Rows configurations; per object two columns: ours (``mean ± sd``) and ``<object> paper``."""
    rows = []
    for configuration in ROWS[table]:
        part = comparison.filter(pl.col("configuration") == configuration)
        row: dict[str, str] = {"configuration": configuration}
        for item in part.iter_rows(named=True):
            row[item["object"]] = cell(item["mean"], item["sd"], item["n"])
            row[f"{item['object']} paper"] = str(item["paper"])
        rows.append(row)
    return pl.DataFrame(rows)


def markdown(frame: pl.DataFrame) -> str:
    """A GitHub markdown table of a small string frame."""
    header = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.iter_rows()]
    return "\n".join([header, rule, *body])


def figure(comparison: pl.DataFrame, table: str, out: str | Path, *, subtitle: str = "") -> Path:
    """Grouped bars per object: the paper's count beside our mean with ±sd bars and per-seed dots.

    Uses matplotlib's object API (``Figure`` + Agg canvas): no pyplot, no global backend state.
    """
    from matplotlib.figure import Figure

    objects = COLUMNS[table]
    rows = ROWS[table]
    ncols = 3
    nrows = math.ceil(len(objects) / ncols)
    fig = Figure(figsize=(4.2 * ncols, 3.6 * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, sharey=False)
    width = 0.38
    short = [r.replace("MCMC Kameleon ", "") for r in rows]
    for ax, obj in zip(axes.flat, objects):
        part = comparison.filter(pl.col("object") == obj)
        by_row = {r["configuration"]: r for r in part.iter_rows(named=True)}
        xs = range(len(rows))
        paper = [by_row[r]["paper"] for r in rows]
        mean = [by_row[r]["mean"] if by_row[r]["n"] else 0.0 for r in rows]
        sd = [
            by_row[r]["sd"] if by_row[r]["n"] > 1 and by_row[r]["sd"] is not None else 0.0 for r in rows
        ]
        ax.bar([x - width / 2 for x in xs], paper, width, label="paper (1 run)", color="#bbbbbb", edgecolor="#555555")
        ax.bar([x + width / 2 for x in xs], mean, width, yerr=sd, capsize=3, label="kamlog (mean ± sd)", color="#3a76af")
        for x, r in zip(xs, rows):
            values = by_row[r]["values"] or []
            ax.scatter([x + width / 2] * len(values), values, s=10, color="black", zorder=3)
        ax.set_title(obj)
        ax.set_xticks(list(xs), short, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("feasible grasps")
    for ax in list(axes.flat)[len(objects):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(TITLES[table] + (f" — {subtitle}" if subtitle else ""))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out

"""Two readings compared on the whole protocol: the runs.csv of two ``kamlog reproduce`` folders.

    kamlog reproduce all --rng-seeds 5 --first-seed 100 -o A                       # reading a (defaults)
    kamlog reproduce all --rng-seeds 5 --first-seed 100 -o B --config b.toml       # reading b
    python bench/readings_protocol.py A B

Prints, per table cell whose runs differ between the folders (a reading of the Kameleon prior leaves
RW and [b,np] runs alone), the runs of each folder, their mean and median feasible proposals, and on
how many seed indices b found more or fewer; then each folder's failed and skipped tasks
(``reproduce.json``). Meant for development seed indices (≥ 100) only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import polars as pl

KEY = ["table", "object", "configuration", "seed_index"]


def _runs(folder: Path) -> pl.DataFrame:
    runs = pl.read_csv(folder / "runs.csv", infer_schema_length=None)
    return runs.select(*KEY, "feasible")


def _failures(folder: Path) -> list[str]:
    plan = json.loads((folder / "reproduce.json").read_text())
    return [f"{t['status']} {t['name']}: {t['error']}" for t in plan["tasks"] if t["status"] in ("failed", "skipped")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    args = parser.parse_args()
    both = _runs(args.a).join(_runs(args.b), on=KEY, how="full", coalesce=True, suffix="_b")
    differing = both.filter(pl.col("feasible").ne_missing(pl.col("feasible_b")))
    cells = differing.select("table", "object", "configuration").unique()
    table = (
        both.join(cells, on=["table", "object", "configuration"])
        .group_by("table", "configuration", "object")
        .agg(
            pl.col("feasible").sort_by("seed_index").alias("a runs"),
            pl.col("feasible_b").sort_by("seed_index").alias("b runs"),
            pl.col("feasible").mean().round(1).alias("a mean"),
            pl.col("feasible_b").mean().round(1).alias("b mean"),
            pl.col("feasible").median().alias("a median"),
            pl.col("feasible_b").median().alias("b median"),
            (pl.col("feasible_b") > pl.col("feasible")).sum().alias("b more"),
            (pl.col("feasible_b") < pl.col("feasible")).sum().alias("b fewer"),
        )
        .sort("table", "configuration", "object")
    )
    with pl.Config(tbl_rows=100, tbl_cols=20, tbl_width_chars=250, fmt_table_cell_list_len=10):
        print(table)
        pooled = both.join(cells, on=["table", "object", "configuration"])
        print(
            pooled.group_by("table", "configuration")
            .agg(
                pl.col("feasible").mean().round(1).alias("a mean"),
                pl.col("feasible_b").mean().round(1).alias("b mean"),
                pl.col("feasible").median().alias("a median"),
                pl.col("feasible_b").median().alias("b median"),
                pl.len().alias("runs"),
            )
            .sort("table", "configuration")
        )
    for name, folder in (("a", args.a), ("b", args.b)):
        lines = _failures(folder)
        print(f"{name} ({folder}): {len(lines)} failed or skipped task(s)")
        for line in lines:
            print("  " + line)


if __name__ == "__main__":
    main()

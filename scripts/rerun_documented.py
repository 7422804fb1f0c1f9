"""Rerun a few rows of a documented ``runs.csv`` and compare every figure exactly.

    python scripts/rerun_documented.py docs/reproduce [--rows 4] [--pick RUN ...] [-j 2]

Each row of ``runs.csv`` is one task of ``kamlog reproduce``'s grid: its name (``table2/plate/kameleon_b1000_p/
seed0``) and seed index rebuild the task's configuration and rng_seed (derived from the name and the index),
and the row's own ``rng_seed`` must agree. The picked rows run with everything they depend on (the RW chain of
a [b,p] row, the source run and seed file of a Table III row) into a temporary folder, and every figure of the
row — counts, best ε, acceptance, ESS; not the wall time — must equal the documented one. Prints one line per
row and exits 1 if any differs. ``--rows N`` picks the first N rows of seed index 0 in the order RW, [b,np],
[b,p], [b,c], [0,z] (one of each kind first), ``--pick`` names rows.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import polars as pl

from kamlog.analysis.executors import execute
from kamlog.analysis.experiments import needed_by, protocol, run_table

IGNORED = ("path", "wall_seconds", "status", "run", "table", "object", "configuration", "seed_index", "source")
"""Columns that say where and how long, or that name the row: not compared."""
KINDS = ("/rw/", "_np/", "0_p/", "_c_from", "_z_from")
"""Substrings of task names, one per row kind, in the order ``--rows`` picks them."""


def _picked(runs: pl.DataFrame, rows: int, names: list[str]) -> list[str]:
    if names:
        return names
    first = runs.filter(pl.col("seed_index") == runs["seed_index"].min())["run"].to_list()
    ordered = [next(n for n in first if kind in n) for kind in KINDS if any(kind in n for n in first)]
    ordered += [n for n in first if n not in ordered]
    return ordered[:rows]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a folder with runs.csv (e.g. docs/reproduce)")
    parser.add_argument("--rows", type=int, default=4)
    parser.add_argument("--pick", nargs="*", default=[])
    parser.add_argument("-j", "--jobs", type=int, default=None)
    args = parser.parse_args(argv)
    documented = pl.read_csv(args.folder / "runs.csv", infer_schema_length=None)
    names = _picked(documented, args.rows, args.pick)
    unknown = sorted(set(names) - set(documented["run"].to_list()))
    if unknown:
        print(f"{args.folder / 'runs.csv'}: no row named {', '.join(unknown)}", file=sys.stderr)
        return 2
    indices = documented.filter(pl.col("run").is_in(names))["seed_index"]
    with tempfile.TemporaryDirectory(prefix="kamlog-rerun-") as scratch:
        first, count = int(indices.min()), int(indices.max() - indices.min() + 1)
        tasks = protocol("all", out=scratch, rng_seeds=count, first_seed=first)
        wanted = needed_by(tasks, [t for t in tasks if t.name in names])
        report = execute(wanted, jobs=args.jobs)
        rerun = run_table(wanted, report)
    differing = 0
    for name in names:
        old = documented.filter(pl.col("run") == name).row(0, named=True)
        new = rerun.filter(pl.col("run") == name).to_dicts()
        if not new:
            print(f"{name}: did not run ({report[name].error})")
            differing += 1
            continue
        changed = [
            f"{key} {old[key]!r} → {new[0].get(key)!r}"
            for key in old
            if key not in IGNORED and key in new[0] and old[key] != new[0][key]
        ]
        differing += bool(changed)
        print(f"{name}: " + ("identical" if not changed else "differs: " + "; ".join(changed)))
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main())

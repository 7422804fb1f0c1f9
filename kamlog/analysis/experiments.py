"""The paper's protocol (Tables II and III) as a grid of tasks; ``kamlog reproduce`` runs and tabulates it.

:func:`protocol` returns the tasks of seed indices ``first_seed`` … ``first_seed + rng_seeds − 1``: per index
the Table II runs, the ``chain`` and ``subsample`` seed extractions from the [b, s] runs (s =
``transfer_source``) and the Table III runs, each writing one file with a fixed name under ``OUT/table2/``,
``OUT/seeds/`` or ``OUT/table3/`` and depending only on tasks of its own index. Every run's ``rng_seed`` comes
from the index and the run's name (:func:`derived_rng_seed`); ``iterations_scale`` scales iteration counts
and burn-ins (:func:`scaled_iterations`, :func:`scaled_burn_in`). :func:`reproduce` runs the grid and writes
the tables (mean ± sd over the indices), figures and claims. Bad arguments raise ``KamlogError``. The
protocol, the file names and the reasons behind them: docs/reproduce.md.
"""

from __future__ import annotations

import json
import math
import textwrap
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from kamlog.analysis import paper, spread
from kamlog.analysis.executors import Report, execute
from kamlog.analysis.run_labels import Z_ITERATIONS
from kamlog.analysis.run_rows import CONFIG_COLUMNS, RULE_COUNTS
from kamlog.analysis.tasks import Task, TaskOutcome
from kamlog.analysis.terminal import TerminalTable, terminal_width
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.method_options import protocol_text

WHICH = ("table2", "table3", "all")
SOURCES = ("p", "np")
DEFAULT_OUT = Path("recordings") / "reproduce"
"""The output folder of the paper's full protocol; see :func:`default_out` for shortened ones."""
ITERATIONS = 5000
BURN_INS = (1000, 2000)


def default_out(iterations_scale: float = 1.0, target: str = "grasp", first_seed: int = 0) -> Path:
    """``recordings/reproduce``, or e.g. ``recordings/reproduce-x0.02`` for a shortened protocol and
    ``recordings/reproduce-from100`` for seed indices from 100 (so that a quick look or development
    seeds never overwrite the reported tables)."""
    name = DEFAULT_OUT.name
    if target != "grasp":
        name += f"-{target}"
    if iterations_scale != 1:
        name += f"-x{iterations_scale:g}"
    if first_seed:
        name += f"-from{first_seed}"
    return DEFAULT_OUT.with_name(name)


def scaled_iterations(n: int, scale: float) -> int:
    return max(2, round(n * scale))


def scaled_burn_in(b: int, iterations: int, scale: float) -> int:
    if b == 0:
        return 0
    return min(max(1, round(b * scale)), iterations - 1)


def derived_rng_seed(key: str, index: int) -> int:
    """The ``rng_seed`` of run ``key`` (its name without the seed) for seed index ``index``."""
    state = np.random.SeedSequence([index, zlib.crc32(key.encode())]).generate_state(1)[0]
    return int(state >> 1)  # < 2**31, like a drawn seed


def _check(which: str, rng_seeds: int, iterations_scale: float, transfer_source: str, first_seed: int = 0) -> None:
    if not isinstance(first_seed, int) or isinstance(first_seed, bool) or first_seed < 0:
        raise KamlogError(f"--first-seed: must be a non-negative integer (got {first_seed!r})")
    if which not in WHICH:
        raise KamlogError(f"reproduce: the table must be table2, table3 or all (got {which!r})")
    if not isinstance(rng_seeds, int) or rng_seeds < 1:
        raise KamlogError(f"--rng-seeds: must be a positive integer (got {rng_seeds!r})")
    if not (isinstance(iterations_scale, (int, float)) and math.isfinite(iterations_scale) and iterations_scale > 0):
        raise KamlogError(f"--iterations-scale: must be a positive number (got {iterations_scale!r})")
    if transfer_source not in SOURCES:
        raise KamlogError(f"--transfer-source: must be p or np (got {transfer_source!r})")


def tables_of(which: str) -> tuple[str, ...]:
    return paper.TABLES if which == "all" else (which,)


def protocol(
    which: str = "all",
    *,
    out: str | Path | None = None,
    rng_seeds: int = 1,
    iterations_scale: float = 1.0,
    transfer_source: str = "p",
    base: RunConfig | None = None,
    first_seed: int = 0,
) -> list[Task]:
    """The protocol as tasks, dependencies first (see docs/reproduce.md).

    Args:
        which: ``table2``, ``table3`` (with the Table II runs it is derived from) or ``all``.
        out: the output folder (default :func:`default_out`).
        rng_seeds: K, the number of seed indices.
        iterations_scale: s, multiplies every iteration count and burn-in.
        transfer_source: the Kameleon row of the learning object that seeds Table III: ``p`` or ``np``.
        base: every other setting of every run (default: Table I, the grasp target).
        first_seed: the first seed index (indices ``first_seed … first_seed + rng_seeds − 1``; e.g. 100
            for development seeds that the reported indices 0–9 never meet).

    Raises:
        KamlogError: bad arguments.
    """
    _check(which, rng_seeds, iterations_scale, transfer_source, first_seed)
    from kamlog.sim.catalogue import SIMILAR

    base = base or RunConfig()
    out = Path(
        out if out is not None else default_out(iterations_scale, base.target, first_seed)
    ).absolute()  # workers (a process pool, Ray) may run in another folder
    s = iterations_scale
    tasks: list[Task] = []

    def add_run(table, obj, stem, configuration, k, *, sampler, iterations, burn_in, prior="random", deps=(), **labels):
        key = f"{table}/{obj}/{stem}"
        n = scaled_iterations(iterations, s)
        config = base.replace(
            object=obj,
            sampler=sampler,
            iterations=n,
            burn_in=scaled_burn_in(burn_in, n, s),
            prior=str(prior),
            rng_seed=derived_rng_seed(key, k),
        )
        task = Task(
            name=f"{key}/seed{k}",
            path=out / table / obj / f"{stem}_seed{k}.mcap",
            config=config,
            deps=tuple(deps),
            labels={"table": table, "object": obj, "configuration": configuration, "seed_index": k, **labels},
        )
        tasks.append(task)
        return task

    for k in range(first_seed, first_seed + rng_seeds):
        learning: dict[tuple[str, int, str], Task] = {}
        for obj in paper.COLUMNS["table2"]:
            rw = add_run("table2", obj, "rw", paper.RW, k, sampler="rw", iterations=ITERATIONS, burn_in=0)
            for b in BURN_INS:
                learning[obj, b, "np"] = add_run(
                    "table2",
                    obj,
                    f"kameleon_b{b}_np",
                    f"MCMC Kameleon [{b},np]",
                    k,
                    sampler="kameleon",
                    iterations=ITERATIONS,
                    burn_in=b,
                )
            for b in BURN_INS:
                learning[obj, b, "p"] = add_run(
                    "table2",
                    obj,
                    f"kameleon_b{b}_p",
                    f"MCMC Kameleon [{b},p]",
                    k,
                    sampler="kameleon",
                    iterations=ITERATIONS,
                    burn_in=b,
                    prior=rw.path,
                    deps=[rw.name],
                )
        if "table3" not in tables_of(which):
            continue
        seeds: dict[tuple[str, int, str], Task] = {}
        for obj in paper.COLUMNS["table2"]:
            for b in BURN_INS:
                source = learning[obj, b, transfer_source]
                stem = f"kameleon_b{b}_{transfer_source}"
                for kind in ("chain", "subsample"):
                    seed = Task(
                        name=f"seeds/{obj}/{stem}/seed{k}/{kind}",
                        path=out / "seeds" / obj / f"{stem}_seed{k}.{kind}.mcap",
                        seed_source=source.path,
                        seed_kind=kind,
                        deps=(source.name,),
                        labels={"object": obj, "seed_index": k, "source": source.name},
                    )
                    tasks.append(seed)
                    seeds[obj, b, kind] = seed
        for obj in paper.COLUMNS["table3"]:
            similar = SIMILAR[obj]
            for b in BURN_INS:
                chain_seed, z_seed = seeds[similar, b, "chain"], seeds[similar, b, "subsample"]
                add_run(
                    "table3",
                    obj,
                    f"kameleon_b{b}_c_from_{transfer_source}",
                    f"MCMC Kameleon [{b},c]",
                    k,
                    sampler="kameleon",
                    iterations=ITERATIONS,
                    burn_in=b,
                    prior=chain_seed.path,
                    deps=[chain_seed.name],
                    source=chain_seed.labels["source"],
                )
                add_run(
                    "table3",
                    obj,
                    f"kameleon_b0_z_from_b{b}_{transfer_source}",
                    f"MCMC Kameleon [0,z from {b}]",
                    k,
                    sampler="kameleon",
                    iterations=Z_ITERATIONS[b],
                    burn_in=0,
                    prior=z_seed.path,
                    deps=[z_seed.name],
                    source=z_seed.labels["source"],
                )
    if "table2" not in tables_of(which):
        tasks = needed_by(tasks, [t for t in tasks if t.labels.get("table") == "table3"])
    return tasks


def needed_by(tasks: list[Task], wanted: list[Task]) -> list[Task]:
    """``wanted`` and everything they depend on, in grid order."""
    by_name = {t.name: t for t in tasks}
    keep: set[str] = set()
    stack = [t.name for t in wanted]
    while stack:
        name = stack.pop()
        if name not in keep:
            keep.add(name)
            stack.extend(by_name[name].deps)
    return [t for t in tasks if t.name in keep]


# --------------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------------

_LABELS = {
    "table": pl.String,
    "object": pl.String,
    "configuration": pl.String,
    "seed_index": pl.Int64,
    "run": pl.String,
    "path": pl.String,
    "source": pl.String,
}
_FIGURES = {
    "sampler": pl.String,
    "burn_in": pl.Int64,
    "iterations": pl.Int64,
    "rng_seed": pl.Int64,
    **CONFIG_COLUMNS,
    "status": pl.String,
    "feasible": pl.Int64,
    "feasible_sampling": pl.Int64,
    "distinct_feasible_accepted": pl.Int64,
    "distinct_feasible": pl.Int64,
    **dict.fromkeys(RULE_COUNTS, pl.Int64),
    "best_epsilon": pl.Float64,
    "acceptance_burn_in": pl.Float64,
    "acceptance_sampling": pl.Float64,
    "ess_log_density": pl.Float64,
    "wall_seconds": pl.Float64,
}
"""The columns of :func:`kamlog.analysis.stats.stats_table` that :func:`run_table` keeps."""


def run_table(tasks: Sequence[Task], report: Report) -> pl.DataFrame:
    """One row per result run that succeeded: the grid's labels beside the run's statistics.

    The counts come from :func:`kamlog.analysis.stats.stats_table` (counted from ``/sim/evaluation``);
    object and configuration are the grid's labels, which stay the paper's cells also on an analytic
    target, where every run's "object" is the target and a transfer prior counts as ``p``.
    """
    from kamlog.analysis.run_rows import stats_table

    done = [t for t in tasks if t.config is not None and "table" in t.labels and report[t.name].ok]
    labels = pl.DataFrame(
        [
            {
                "table": t.labels["table"],
                "object": t.labels["object"],
                "configuration": t.labels["configuration"],
                "seed_index": t.labels["seed_index"],
                "run": t.name,
                "path": str(t.path),
                "source": t.labels.get("source"),
            }
            for t in done
        ],
        schema=_LABELS,
    )
    if not done:
        return labels.with_columns(pl.lit(None, dtype=dtype).alias(c) for c, dtype in _FIGURES.items())
    figures = stats_table([t.path for t in done]).select("path", *(pl.col(c).cast(d) for c, d in _FIGURES.items()))
    return labels.join(figures, on="path", how="left", maintain_order="left")


def summarise_runs(runs: pl.DataFrame, column: str = "feasible") -> pl.DataFrame:
    """Mean, sd (n − 1), n and the per-seed values of ``column`` per (object, configuration), and the
    mean distinct feasible grasps (``distinct``, when the runs have ``distinct_feasible``)."""
    distinct = [pl.col("distinct_feasible").cast(pl.Float64).mean().alias("distinct")]
    return (
        runs.sort("seed_index")
        .group_by("object", "configuration", maintain_order=True)
        .agg(
            pl.col(column).cast(pl.Float64).mean().alias("mean"),
            pl.col(column).cast(pl.Float64).std(ddof=1).alias("sd"),
            pl.len().cast(pl.Int64).alias("n"),
            pl.col(column).alias("values"),
            *(distinct if "distinct_feasible" in runs.columns and column != "distinct_feasible" else []),
        )
    )


@dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` did and wrote.

    Attributes:
        tasks: the grid.
        report: the executor's report.
        runs: one row per succeeded result run (labels, config, counts); also ``OUT/runs.csv``.
        comparisons: per table, ours beside the paper in long form (:func:`paper.compare`).
        tables: per table, the printed wide table (``OUT/<table>.md``).
        figures: per table, the comparison figure (``OUT/<table>.png``).
        out: the output folder.
        claims: the paper's claims tested over the seeds (:func:`kamlog.analysis.claims.claims`;
            ``OUT/claims.md`` and ``OUT/claims.csv``).
    """

    tasks: tuple[Task, ...]
    report: Report
    runs: pl.DataFrame
    comparisons: dict[str, pl.DataFrame]
    tables: dict[str, pl.DataFrame]
    figures: dict[str, Path]
    out: Path
    claims: pl.DataFrame | None = None
    options: str = ""
    """The method options the protocol's base changed from Table I (``local_moves=0.5``; empty for none)."""

    def text(self, *, width: int | None = None, wide: bool = False) -> str:
        """The tables (fitted to ``width``, default the terminal's; every column with ``wide``) and where
        everything is, for a terminal."""
        width = width or terminal_width()
        parts = []
        for table, frame in self.tables.items():
            shown = f"{self.options}; " if self.options else ""  # a --config file's method options
            parts.append(paper.TITLES[table] + f" ({paper.OURS}; {shown}paper: one run)")
            fold = spread.object_groups(frame.columns)
            parts.append(TerminalTable(frame, keep=1, columns_option=False, groups=fold).text(width=width, wide=wide))
            parts.append(spread.NOTE)
        parts += [f"figures: {', '.join(str(p) for p in self.figures.values())}", f"runs: {self.out / 'runs.csv'}"]
        if self.claims is not None:
            verdicts = self.claims.filter(pl.col("object") == "pooled")["verdict"].to_list()
            parts.append(
                f"claims: {self.out / 'claims.md'} (pooled over objects: {verdicts.count('supported')} of "
                f"{len(verdicts)} comparisons supported at p < 0.05)"
            )
        parts.append(self.report.summary())
        if wide:
            return "\n".join(parts)
        # Lines that are not tables wrap at the width too (paths stay whole).
        fold = lambda part: textwrap.fill(part, width, break_long_words=False, break_on_hyphens=False)  # noqa: E731
        return "\n".join(part if part.startswith("┌") else "\n".join(map(fold, part.split("\n"))) for part in parts)


def reproduce(
    which: str = "all",
    *,
    out: str | Path | None = None,
    rng_seeds: int = 1,
    iterations_scale: float = 1.0,
    transfer_source: str = "p",
    base: RunConfig | None = None,
    executor: str = "local",
    jobs: int | None = None,
    ray_address: str | None = None,
    force: bool = False,
    on_outcome: Callable[[TaskOutcome, int, int], None] | None = None,
    first_seed: int = 0,
    **execute_options: Any,
) -> Reproduction:
    """Run the protocol (resuming), then tabulate and plot ours beside the paper's numbers.

    Writes, in ``out`` (default :func:`default_out`): the recordings, ``reproduce.json`` (the parameters
    and every task with its rng_seed), ``runs.csv``, and per table ``<table>.md`` and ``<table>.png`` (per
    cell the mean, the seeds' median and 10–90 % range, the paper's count and its marks: :mod:`.spread`).

    Args: as :func:`protocol` and :func:`kamlog.analysis.executors.execute` (``execute_options``: its
        other keywords, e.g. ``ray_shared_fs``, ``ray_resources``, ``progress``).

    Raises:
        KamlogError: bad arguments, a conflicting recording in the way, ray missing.
    """
    _check(which, rng_seeds, iterations_scale, transfer_source, first_seed)
    if out is None:
        out = default_out(iterations_scale, (base or RunConfig()).target, first_seed)
    tasks = protocol(
        which,
        out=out,
        rng_seeds=rng_seeds,
        iterations_scale=iterations_scale,
        transfer_source=transfer_source,
        base=base,
        first_seed=first_seed,
    )
    out = Path(out).absolute()
    report = execute(
        tasks,
        executor=executor,
        jobs=jobs,
        ray_address=ray_address,
        force=force,
        on_outcome=on_outcome,
        **execute_options,
    )
    _write_plan(out, which, rng_seeds, iterations_scale, transfer_source, tasks, report, first_seed)
    runs = run_table(tasks, report)
    runs.write_csv(out / "runs.csv")
    subtitle = f"{rng_seeds} seed{'s' if rng_seeds > 1 else ''}, iterations × {iterations_scale:g}"
    if first_seed:
        subtitle += f", seed indices {first_seed}–{first_seed + rng_seeds - 1}"
    options = protocol_text((base or RunConfig()).to_dict())
    if options:
        subtitle += f", {options}"
    comparisons, tables, figures = write_tables(runs, tables_of(which), out, subtitle=subtitle, options=options)
    tested = _write_claims(runs, out)
    return Reproduction(tuple(tasks), report, runs, comparisons, tables, figures, out, tested, options)


def write_tables(
    runs: pl.DataFrame, which: Iterable[str], out: Path, *, subtitle: str = "", options: str = ""
) -> tuple[dict[str, pl.DataFrame], dict[str, pl.DataFrame], dict[str, Path]]:
    """Per table of ``which``: ours beside the paper (:func:`paper.compare`), its wide table written to
    ``out/<table>.md`` and its figure to ``out/<table>.png``.

    Args:
        runs: one row per run (:func:`run_table`: ``table``, ``object``, ``configuration``, ``feasible``, ...).
        which: ``table2`` and/or ``table3``.
        out: an existing folder.
        subtitle: the figures' subtitle.
        options: the method options every run changed from Table I, for the ``.md`` titles (:func:`paper.document`).

    Returns:
        The comparisons, the wide tables and the figures' paths, per table.
    """
    comparisons, tables, figures = {}, {}, {}
    for table in which:
        ours = summarise_runs(runs.filter(pl.col("table") == table))
        comparisons[table] = paper.compare(ours, table)
        tables[table] = paper.wide(comparisons[table], table)
        (out / f"{table}.md").write_text(paper.document(table, tables[table], options=options))
        figures[table] = paper.figure(comparisons[table], table, out / f"{table}.png", subtitle=subtitle)
    return comparisons, tables, figures


def _write_claims(runs: pl.DataFrame, out: Path) -> pl.DataFrame:
    """claims.md and claims.csv: the paper's claims tested over the seed indices (feasible proposals per run)."""
    from kamlog.analysis import claims

    tested = claims.claims(runs, "feasible")
    tested.write_csv(out / "claims.csv")
    (out / "claims.md").write_text(claims.markdown(tested))
    return tested


def _write_plan(out, which, rng_seeds, iterations_scale, transfer_source, tasks, report, first_seed=0) -> None:
    plan = {
        "which": which,
        "rng_seeds": rng_seeds,
        "first_seed": first_seed,
        "iterations_scale": iterations_scale,
        "transfer_source": transfer_source,
        "report": report.summary(),
        "tasks": [
            {
                "name": t.name,
                "path": str(t.path),
                "deps": list(t.deps),
                "status": report[t.name].status,
                "error": report[t.name].error,
                **(
                    {
                        "rng_seed": t.config.rng_seed,
                        "iterations": t.config.iterations,
                        "burn_in": t.config.burn_in,
                        "prior": t.config.prior,
                    }
                    if t.config is not None
                    else {"seed_kind": t.seed_kind}
                ),
            }
            for t in tasks
        ],
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "reproduce.json").write_text(json.dumps(plan, indent=1) + "\n")

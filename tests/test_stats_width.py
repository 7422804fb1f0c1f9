"""Terminal tables that fit the terminal (issue 24), on a folder of several runs with long names.

Every table ``kamlog stats`` prints (runs, ``--by``, ``--view reasons|rim``, ``--layout table2|table3``)
is at most ``COLUMNS`` wide (100 and 80), and 100 when piped; the footer names every column left out;
``--wide`` shows every column and full names; ``--format csv`` keeps every column and full names.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from kamlog.analysis import stats as st
from kamlog.analysis.terminal import fit_table
from kamlog.cli import app

REPO = Path(__file__).resolve().parents[1]
SUFFIX = "lift_from_rim_point_any_uniform_mu1"
"""Makes each run name 46+ characters long, as names with a configuration's words in them are."""
INVOCATIONS = [[], ["--by", "object"], ["--view", "reasons"], ["--view", "rim"], ["--layout", "table2"]]
INVOCATIONS += [["--layout", "table3"]]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("runs")
    runner = CliRunner()
    quick = ["--iterations", "300", "--burn-in", "50", "-q"]
    made = [
        ["--target", "banana", *quick, "--rng-seed", "1", "-o", f"{folder}/banana_kameleon_b50_np_n300_seed1_{SUFFIX}"],
        ["--target", "banana", *quick, "--rng-seed", "2", "-o", f"{folder}/banana_kameleon_b50_np_n300_seed2_{SUFFIX}"],
        ["--target", "banana", "--sampler", "rw", "--iterations", "300", "-q", "--rng-seed", "3"],
        ["--target", "gaussian", *quick, "--rng-seed", "4", "-o", f"{folder}/gaussian_kameleon_b50_np_seed4_{SUFFIX}"],
    ]
    made[2] += ["-o", f"{folder}/banana_rw_n300_seed3_{SUFFIX}"]
    for args in made:
        result = runner.invoke(app, ["run", *[a + ".mcap" if a.endswith(SUFFIX) else a for a in args]])
        assert result.exit_code == 0, result.output
    seed = folder.parent / "z.seed.mcap"
    source = f"{folder}/banana_kameleon_b50_np_n300_seed1_{SUFFIX}.mcap"
    assert runner.invoke(app, ["seed-from", source, "--kind", "subsample", "-o", str(seed)]).exit_code == 0
    transfer = ["--target", "banana", "--seed-file", str(seed), "--burn-in", "0", "--iterations", "200", "-q"]
    result = runner.invoke(
        app, ["run", *transfer, "--rng-seed", "5", "-o", f"{folder}/banana_z_from_seed1_{SUFFIX}.mcap"]
    )
    assert result.exit_code == 0, result.output
    return folder


def _stats(folder: Path, *args: str, width: int | None) -> str:
    env = {"COLUMNS": str(width)} if width else {}
    result = CliRunner(env=env).invoke(app, ["stats", str(folder), *args])
    assert result.exit_code == 0, result.output
    return result.stdout


@pytest.mark.parametrize("width", [100, 80])
@pytest.mark.parametrize("args", INVOCATIONS, ids=lambda a: " ".join(a) or "runs")
def test_every_stats_table_fits_the_terminal(runs, args, width):
    text = _stats(runs, *args, width=width)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= width, text
    assert lines[0].startswith("┌") and any(line.startswith("└") for line in lines)


@pytest.mark.parametrize("args", [[], ["--by", "object"], ["--view", "reasons"]], ids=["runs", "by", "reasons"])
def test_the_footer_names_every_column_left_out(runs, args):
    wide = _stats(runs, *args, "--wide", width=80)
    fitted = _stats(runs, *args, width=80)
    header = lambda text: {c.strip() for c in text.splitlines()[1].strip("│").split("┆")}  # noqa: E731
    shown = header(fitted)
    if not args:  # the runs view: its default columns, not the whole run table
        every = set(st.RUN_DISPLAY)
    elif args[0] == "--by":  # mean ± sd of the default columns, not of every averaged one
        every = set(st.display_frame(st.summarise(st.stats_table([runs]), ["object"])).columns)
    else:
        every = header(wide)
    left_out = sorted(every - shown)
    assert left_out, "at 80 characters some columns must go"
    footer = " ".join(fitted.split("┘", 1)[1].split())
    assert f"{len(left_out)} column(s) left out to fit 80 characters" in footer
    assert all(f" {c}," in footer or f" {c};" in footer for c in left_out), footer
    assert "--wide" in footer and "--columns" in footer


def test_run_labels_are_short_and_the_full_names_are_in_wide_and_csv(runs):
    names = sorted(p.stem for p in runs.glob("*.mcap"))
    fitted = _stats(runs, width=100)
    assert not any(name in fitted for name in names)
    assert "run: names shortened" in fitted
    table = st.stats_table([runs])
    labels = st.short_run_labels(table)
    assert all(len(label) <= st.SHORT_LABEL for label in labels)
    assert len(set(labels)) == len(labels)  # two runs never share a label (issue 32)
    seeded = [f"seed{seed}" in label for label, seed in zip(labels, table["rng_seed"], strict=True)]
    # the seed has a column: a label keeps it only where the runs' names, objects and configurations differ in
    # nothing else (the two Kameleon banana runs; the RW one's configuration tells it apart)
    assert seeded == [name.startswith("banana_kameleon_b50_np_n300_seed") for name in table["run"]], labels
    wide = _stats(runs, "--wide", width=100)
    assert all(name in wide for name in names)
    header = {c.strip() for c in wide.splitlines()[1].strip("│").split("┆")}
    assert header == set(table.columns)  # every column


def test_csv_keeps_every_column_and_full_names(runs):
    text = _stats(runs, "--format", "csv", width=80)
    assert text == st.stats_table([runs]).write_csv()
    frame = pl.read_csv(text.encode())
    assert sorted(frame["run"]) == sorted(p.stem for p in runs.glob("*.mcap"))
    by = _stats(runs, "--by", "object", "--format", "csv", width=80)
    assert by == st.summarise(st.stats_table([runs]), ["object"]).write_csv()


def test_columns_picks_columns_and_names_an_unknown_one(runs):
    text = _stats(runs, "--columns", "run,wall_seconds", width=80)
    assert {c.strip() for c in text.splitlines()[1].strip("│").split("┆")} == {"run", "wall_seconds"}
    result = CliRunner().invoke(app, ["stats", str(runs), "--columns", "run,nope"])
    assert result.exit_code == 2
    assert result.stderr.startswith("kamlog: error: --columns: no column nope in this table; known: run, path,")
    result = CliRunner().invoke(app, ["stats", str(runs), "--wide", "--format", "csv"])
    assert result.exit_code == 2 and "holds every column" in result.stderr


def test_a_piped_table_fits_100_columns(runs):
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)}  # no COLUMNS; stdout is a pipe
    done = subprocess.run(
        [sys.executable, "-m", "kamlog", "stats", str(runs)], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert max(len(line) for line in done.stdout.splitlines()) <= 100


def test_a_wide_layout_and_a_long_cell_are_fitted():
    layout = pl.DataFrame(
        {"configuration": ["MCMC Kameleon [1000,c]", "MCMC Kameleon [0,z from 2000]"]}
        | {f"transfer_object_{k}": ["12.5 ± 3.1", "–"] for k in range(12)}
    )
    text = fit_table(layout, width=60)
    assert max(len(line) for line in text.splitlines()) <= 60
    assert "transfer_object_11" in text.split("┘", 1)[1]  # named as left out
    long = pl.DataFrame({"run": ["x" * 300, "y"], "feasible": [1, 2]})
    text = fit_table(long, width=60)
    assert max(len(line) for line in text.splitlines()) <= 60 and "feasible" in text.splitlines()[1]

"""What a new user trips on (issue 32): the README's tour commands on a folder like the tour's, and the lines
they print.

The folder holds grasp-like runs of two objects with default-style names (``grasp_like``), a real banana run
beside them, and whatever a test adds to its own copy. Every command runs through typer's CliRunner at a
100-column width, as a piped terminal has.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from grasp_like import write_grasp_like
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.runner import run

PLATE = ("plate_kameleon_b1000_np_n5000_seed123456789", "plate_kameleon_b1000_np_n5000_seed987654321")


@pytest.fixture(scope="module")
def tour(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("tour") / "recordings"
    folder.mkdir()
    for name in PLATE:
        write_grasp_like(folder / f"{name}.mcap", iterations=200, burn_in=50, seed=int(name.rsplit("seed", 1)[1]))
    write_grasp_like(folder / "pan_rw_n5000_seed1.mcap", iterations=200, burn_in=0, object_name="pan", sampler="rw")
    run(RunConfig(target="banana", iterations=40, burn_in=10, rng_seed=5), folder / "banana_kameleon_b10_np_n40.mcap")
    return folder


def invoke(*args: str | Path):
    return CliRunner(env={"COLUMNS": "100"}).invoke(app, [str(a) for a in args])


def header(text: str) -> list[str]:
    """The column names of the first table in ``text``."""
    line = next(line for line in text.splitlines() if line.startswith("│"))
    return [cell.strip() for cell in line.strip("│ ").split("┆")]


# --------------------------------------------------------------------------------------------------
# kamlog grasps (item 4)
# --------------------------------------------------------------------------------------------------


def test_grasps_shows_epsilon_and_its_footer_offers_only_options_it_has(tour):
    result = invoke("grasps", tour)
    assert result.exit_code == 0, result.output
    assert "epsilon" in header(result.stdout)
    footer = result.stdout.strip().splitlines()[-2:]
    assert "--columns" in " ".join(footer) and "--wide" in " ".join(footer)
    helped = invoke("grasps", "--help").stdout
    assert "--columns" in helped and "--wide" in helped
    picked = invoke("grasps", tour, "--columns", "run,epsilon,fingers")
    assert picked.exit_code == 0 and header(picked.stdout) == ["run", "epsilon", "fingers"], picked.output
    wide = invoke("grasps", tour, "--wide")
    assert wide.exit_code == 0 and {"path", "palm_x", "joint_knuckle"} <= set(header(wide.stdout)), wide.output


def test_an_empty_listing_is_its_headline_alone(tour):
    result = invoke("grasps", tour, "--min-epsilon", "1")
    assert result.exit_code == 0, result.output
    assert result.stdout == "0 distinct feasible grasp(s), clustered at 1 cm, 10°\n"


def test_an_analytic_target_has_no_grasps(tour):
    banana = next(tour.glob("banana*.mcap"))
    result = invoke("grasps", banana)
    assert result.exit_code == 2 and "an analytic target has no grasps" in result.stderr, result.output
    assert len(result.stderr.strip().splitlines()) == 1
    layout = invoke("stats", tour, "--layout", "table2")
    assert layout.exit_code == 0, layout.output
    assert "banana" not in layout.stdout and "pan" in layout.stdout and "plate" in layout.stdout
    assert "1 run(s) of analytic targets left out of the layout" in layout.stderr


def test_a_seed_of_grasps_of_several_objects_is_refused_naming_the_way_out(tour, tmp_path):
    seed = tmp_path / "grasps.seed.mcap"
    result = invoke("grasps", tour, "--top", "10", "--seed-out", seed)
    assert result.exit_code == 2 and not seed.exists(), result.output
    errors = result.stderr.strip().splitlines()
    assert len(errors) == 1 and "--object" in errors[0] and "plate" in errors[0] and "pan" in errors[0]
    one = invoke("grasps", tour, "--top", "10", "--seed-out", seed, "--object", "plate")
    assert one.exit_code == 0 and seed.is_file(), one.output
    assert set(header(one.stdout)) >= {"object"} and " pan " not in one.stdout


# --------------------------------------------------------------------------------------------------
# Arguments checked before any work (item 5)
# --------------------------------------------------------------------------------------------------

LATE = [
    (["stats", "{tour}", "--format", "xlsx"], ["--format", "xlsx"]),
    (["stats", "{tour}", "--view", "mcmcs"], ["--view", "mcmcs"]),
    (["stats", "{tour}", "--format", "parquet"], ["give -o FILE"]),
    (["grasps", "{tour}", "--format", "xml"], ["--format", "xml"]),
    (["grasps", "{tour}", "--format", "parquet"], ["give -o FILE"]),
    (["stats", "{tour}", "--format", "csv", "-o", "/proc/x/stats.csv"], ["/proc", "not writable"]),
    (["grasps", "{tour}", "--format", "csv", "-o", "/proc/grasps.csv"], ["/proc", "not writable"]),
    (["report", "{tour}", "-o", "/proc/report.html"], ["/proc", "not writable"]),
]


@pytest.mark.parametrize("args, words", LATE, ids=[" ".join(a[:1] + a[2:4]) for a, _ in LATE])
def test_bad_arguments_are_refused_before_any_recording_is_read(tour, monkeypatch, args, words):
    import kamlog.analysis.grasps
    import kamlog.analysis.run_rows
    import kamlog.analysis.stats

    def read(*_, **__):
        raise AssertionError("a recording was read before the arguments were checked")

    monkeypatch.setattr(kamlog.analysis.run_rows, "stats_table", read)
    monkeypatch.setattr(kamlog.analysis.stats, "stats_table", read)
    monkeypatch.setattr(kamlog.analysis.grasps, "grasps", read)
    result = invoke(*[a.format(tour=tour) for a in args])
    assert (result.exit_code == 2 and result.exception is None) or isinstance(result.exception, SystemExit), result
    errors = result.stderr.strip().splitlines()
    assert len(errors) == 1 and errors[0].startswith("kamlog: error:"), result.output
    assert all(word in errors[0] for word in words), errors[0]


@pytest.mark.parametrize(
    "command, option, bad",
    [("stats", "--format", "xls"), ("stats", "--view", "x"), ("stats", "--phase", "x"), ("grasps", "--format", "x")],
)
def test_the_choices_an_error_lists_are_those_of_the_help(tour, command, option, bad):
    import re

    error = invoke(command, tour, option, bad).stderr
    listed = re.findall(r"'([^']+)'", error.split("is not one of", 1)[1])
    helped = re.search(rf"{option} <([^>]+)>", invoke(command, "--help").stdout)
    assert helped is not None and listed == helped.group(1).split("|"), (error, helped)


def test_an_output_folder_takes_the_commands_default_name_and_every_write_is_said(tour, tmp_path):
    cases = [
        (["stats", tour, "--format", "csv", "-o", f"{tmp_path}/a/"], tmp_path / "a" / "stats.csv"),
        (["stats", tour, "--view", "reasons", "-o", f"{tmp_path}/b/"], tmp_path / "b" / "reasons.txt"),
        (["grasps", tour, "--format", "json", "-o", f"{tmp_path}/c/"], tmp_path / "c" / "grasps.json"),
        (["grasps", tour, "-o", tmp_path / "d.txt"], tmp_path / "d.txt"),
        (["stats", tour, "-o", tmp_path / "e.txt"], tmp_path / "e.txt"),
        (["report", tour, "-o", f"{tmp_path}/f/"], tmp_path / "f" / "report.html"),
    ]
    for args, made in cases:
        result = invoke(*args)
        assert result.exit_code == 0, (args, result.output)
        assert made.is_file() and f"wrote {made}" in result.stdout, (args, result.stdout)


# --------------------------------------------------------------------------------------------------
# The tour trips itself (item 6)
# --------------------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]


def test_a_foxglove_export_beside_the_runs_is_passed_over_silently(tour, tmp_path):
    pytest.importorskip("foxglove")
    folder = tmp_path / "recordings"
    shutil.copytree(tour, folder)
    export = invoke("replay", folder / "pan_rw_n5000_seed1.mcap", "--to", "foxglove")
    assert export.exit_code == 0 and (folder / "pan_rw_n5000_seed1.foxglove.mcap").is_file(), export.output
    for command in (["stats", folder], ["grasps", folder], ["stats", folder, "--view", "reasons"]):
        result = invoke(*command)
        assert result.exit_code == 0 and "foxglove" not in result.stderr, (command, result.output)
        assert "warning" not in result.stderr, (command, result.stderr)


def test_netcdf_of_a_folder_with_a_banana_beside_grasp_runs_leaves_the_banana_out(tour, tmp_path):
    xarray = pytest.importorskip("xarray")
    pytest.importorskip("arviz_base")
    out = tmp_path / "runs.nc"
    result = invoke("stats", tour, "--format", "netcdf", "-o", out)
    assert result.exit_code == 0, result.output
    warned = [line for line in result.stderr.splitlines() if "analytic" in line]
    assert len(warned) == 1 and "banana_kameleon_b10_np_n40" in warned[0], result.stderr
    chains = list(xarray.open_datatree(out, engine="h5netcdf")["posterior"]["chain"].values)
    assert sorted(chains) == sorted([*PLATE, "pan_rw_n5000_seed1"])


def test_the_notebook_reads_a_recording_the_tour_makes():
    import re

    from kamlog.runner import default_name
    from kamlog.seeds import InitialHistory

    readme = (REPO / "README.md").read_text()
    tour_block = readme.split("## A tour", 1)[1].split("```", 2)[1]
    notebook = readme.split("## In a notebook", 1)[1].split("```", 2)[1]
    read = re.search(r'read\("([^"]+)"\)', notebook)
    assert read is not None
    line = next(line for line in tour_block.splitlines() if "--sampler rw" in line)
    assert line.split("#")[0].split() == [
        "kamlog", "run", "--object", "pan", "--sampler", "rw", "--burn-in", "0", "--rng-seed", "1"
    ]  # fmt: skip
    config = RunConfig(object="pan", sampler="rw", burn_in=0, rng_seed=1)
    made = "recordings/" + default_name(config, InitialHistory("random", "rw", "random", states=np.zeros((1, 7))))
    assert read.group(1) == made


def test_the_transfer_example_warns_of_nothing_and_its_errors_name_the_seed_file(tmp_path):
    source = run(RunConfig(target="banana", iterations=60, burn_in=20, rng_seed=7), tmp_path / "b.mcap").path
    seed = tmp_path / "z.seed.mcap"
    assert invoke("seed-from", source, "--kind", "subsample", "-o", seed).exit_code == 0
    quick = ["--target", "gaussian", "--iterations", "20", "-q"]
    transfer = invoke("run", *quick, "--seed-file", seed, "--burn-in", "0", "-o", tmp_path / "t.mcap")
    assert transfer.exit_code == 0 and "warning" not in transfer.stderr, transfer.output
    burned = invoke("run", *quick, "--seed-file", seed, "--burn-in", "5", "-o", tmp_path / "u.mcap")
    assert burned.exit_code == 2 and not (tmp_path / "u.mcap").exists(), burned.output
    assert (
        burned.stderr.startswith(f"kamlog: error: --seed-file {seed}: a subsample seed")
        and "--prior" not in burned.stderr
    )
    rw = invoke("run", *quick, "--seed-file", seed, "--burn-in", "0", "--sampler", "rw", "-o", tmp_path / "v.mcap")
    assert rw.exit_code == 2 and f"--seed-file {seed}: a subsample seed needs --sampler kameleon" in rw.stderr


# --------------------------------------------------------------------------------------------------
# Messages (item 7)
# --------------------------------------------------------------------------------------------------


def test_a_run_without_a_feasible_grasp_says_none_and_quotes_no_old_figure(monkeypatch, capsys):
    import kamlog.progress
    from kamlog.runner import RunResult

    config = RunConfig(object="pan", sampler="rw", iterations=50, burn_in=0, rng_seed=3)
    found = RunResult(None, config, "completed", 50, 0, 0, 7, 0.0, 0.4)
    monkeypatch.setattr(kamlog.progress, "run", lambda *args, **kwargs: found)
    kamlog.progress.run_with_progress(config, quiet=True)
    printed = capsys.readouterr().out
    assert "best epsilon none" in printed and "0.0000" not in printed, printed
    assert "of 20" not in printed and "no feasible grasp this time: try another --rng-seed" in printed
    best = RunResult(None, config, "completed", 50, 2, 2, 7, 0.0421, 0.4)
    monkeypatch.setattr(kamlog.progress, "run", lambda *args, **kwargs: best)
    kamlog.progress.run_with_progress(config, quiet=True)
    assert "best epsilon 0.0421" in capsys.readouterr().out


def test_shortened_run_names_tell_the_runs_apart(tour):
    result = invoke("stats", tour)
    assert result.exit_code == 0, result.output
    rows = [line for line in result.stdout.splitlines() if line.startswith("│") and "plate" in line]
    names = [row.strip("│ ").split("┆")[0].strip() for row in rows]
    assert len(names) == 2 and len(set(names)) == 2, names
    assert all(len(name) <= 16 for name in names) and any("456789" in name for name in names), names

"""Bad arguments, table-driven: one line on stderr, a non-zero exit, no file left, nothing existing changed.

Each row is a command line a hostile (or hurried) user typed (issue 12, "Arguments"). The table
runs through typer's CliRunner in-process; a traceback would show up as an exception other than
SystemExit. Around every row the test folder is fingerprinted (names, sizes, bytes): a row that
leaves a file, or changes one, fails. Some rows are accepted with a warning or mean a folder: those
are checked on their own below. Two runs writing one path at once: the second is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import kamlog
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import Writer
from kamlog.runner import run

REPO = Path(__file__).resolve().parents[1]
QUICK = ["--target", "gaussian", "--iterations", "50", "--burn-in", "10", "-q"]

# (label, arguments, words the one error line must hold). {run} is an existing run recording, {seed} a
# seed file, {csv} an existing text file, {bin} a binary file, {out} a fresh path in the test folder.
BAD = [
    ("negative seed", ["run", *QUICK, "--rng-seed", "-1", "-o", "{out}"], ["rng_seed", "2**63"]),
    ("seed 2**63", ["run", *QUICK, "--rng-seed", str(2**63), "-o", "{out}"], ["rng_seed"]),
    (
        "seed 2**64 over an existing file",
        ["run", *QUICK, "--rng-seed", str(2**64), "-o", "{run}", "--force"],
        ["rng_seed"],
    ),
    ("seed 10**30", ["run", *QUICK, "--rng-seed", str(10**30), "-o", "{out}"], ["rng_seed"]),
    (
        "a trillion iterations",
        ["run", "--target", "gaussian", "--iterations", "1000000000000", "-o", "{out}"],
        ["iterations"],
    ),
    ("10**30 iterations", ["run", "--target", "gaussian", "--iterations", str(10**30), "-o", "{out}"], ["iterations"]),
    ("zero iterations", ["run", "--target", "gaussian", "--iterations", "0", "-o", "{out}"], ["iterations"]),
    (
        "negative burn-in",
        ["run", "--target", "gaussian", "--iterations", "50", "--burn-in", "-1", "-o", "{out}"],
        ["burn_in"],
    ),
    ("nu 1e308", ["run", *QUICK, "--nu", "1e308", "-o", "{out}"], ["nu"]),
    ("gamma nan", ["run", *QUICK, "--gamma", "nan", "-o", "{out}"], ["gamma"]),
    ("gamma inf", ["run", *QUICK, "--gamma", "inf", "-o", "{out}"], ["gamma"]),
    ("gamma 0", ["run", *QUICK, "--gamma", "0", "-o", "{out}"], ["gamma"]),
    ("negative t0", ["run", *QUICK, "--t0", "-1", "-o", "{out}"], ["t0"]),
    ("kernel width 1e200", ["run", *QUICK, "--kernel-width", "1e200", "-o", "{out}"], ["kernel_width"]),
    ("huge subsample", ["run", *QUICK, "--n-subsample", "100000000", "-o", "{out}"], ["n_subsample"]),
    ("binary --config", ["run", "--config", "{bin}", "-o", "{out}"], ["--config", "TOML"]),
    ("missing --config", ["run", "--config", "{out}.toml", "-o", "{out}"], ["--config"]),
    (
        "object with an analytic target",
        ["run", "--target", "banana", "--object", "pan", "--iterations", "50", "--burn-in", "10", "-o", "{out}"],
        ["--object", "grasp"],
    ),
    (
        "run recording as --seed-file",
        ["run", *QUICK, "--seed-file", "{run}", "-o", "{out}"],
        ["--seed-file", "run recording"],
    ),
    ("output is the --prior", ["run", *QUICK, "--prior", "{run}", "-o", "{run}", "--force"], ["initial history"]),
    ("unknown option", ["run", "--frobnicate"], ["--frobnicate"]),
    ("not an integer", ["run", "--iterations", "many"], ["--iterations"]),
    ("missing argument", ["replay"], ["RUN.mcap"]),
    ("stats output is its input", ["stats", "{run}", "-o", "{run}", "--force", "--format", "csv"], ["input"]),
    ("stats output in the input folder", ["stats", "{folder}", "-o", "{run}", "--force", "--format", "csv"], ["input"]),
    ("stats output in /proc", ["stats", "{run}", "-o", "/proc/kamlog/t.csv", "--format", "csv"], ["not writable"]),
    ("stats unknown format", ["stats", "{run}", "--format", "xls"], ["--format"]),
    ("stats of a text file", ["stats", "{csv}"], ["{csv}"]),
    ("stats of a missing path", ["stats", "{out}"], ["no such"]),
    ("replay onto the recording", ["replay", "{run}", "-o", "{run}", "--force"], ["choose another output"]),
    ("replay of a seed file", ["replay", "{seed}", "-o", "{out}.rrd"], ["seed file"]),
    ("seed-from onto the recording", ["seed-from", "{run}", "-o", "{run}", "--force"], ["source recording"]),
    ("seed-from unknown kind", ["seed-from", "{run}", "--kind", "everything", "-o", "{out}"], ["--kind"]),
    ("seed-from of a text file", ["seed-from", "{csv}", "-o", "{out}"], ["{csv}"]),
    ("reproduce into a file", ["reproduce", "table2", "-o", "{csv}", "--target", "gaussian"], ["not a folder"]),
    (
        "reproduce with a bad scale",
        ["reproduce", "table2", "-o", "{out}", "--iterations-scale", "-1", "--target", "gaussian"],
        [],
    ),
]


def _fingerprint(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        for p in sorted(folder.rglob("*"))
    }


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, str]:
    folder = tmp_path_factory.mktemp("cli-args")
    recording = folder / "run.mcap"
    run(RunConfig(target="gaussian", iterations=60, burn_in=10, rng_seed=1), recording)
    seed = folder / "run_chain.seed.mcap"
    assert CliRunner().invoke(app, ["seed-from", str(recording), "-o", str(seed)]).exit_code == 0
    (folder / "table.csv").write_text("run,feasible\nx,1\n")
    (folder / "blob.bin").write_bytes(bytes(range(256)) * 8)
    return {
        "run": str(recording),
        "seed": str(seed),
        "csv": str(folder / "table.csv"),
        "bin": str(folder / "blob.bin"),
        "out": str(folder / "out.mcap"),
        "folder": str(folder),
    }


@pytest.mark.parametrize("label, args, words", BAD, ids=[row[0] for row in BAD])
def test_bad_arguments_one_line_nonzero_no_file_nothing_changed(inputs, label, args, words):
    folder = Path(inputs["folder"])
    before = _fingerprint(folder)
    argv = [a.format(**inputs) for a in args]
    result = CliRunner().invoke(app, argv)
    assert result.exception is None or isinstance(result.exception, SystemExit), (label, result.exception)
    assert result.exit_code != 0, (label, result.output)
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("kamlog: error:")]
    assert len(errors) == 1, (label, result.output)
    assert len([line for line in result.output.splitlines() if line.strip()]) == 1, (label, result.output)
    for word in words:
        assert word.format(**inputs) in errors[0], (label, errors[0])
    assert _fingerprint(folder) == before, f"{label}: files changed or left behind"


def test_trailing_slash_means_a_folder_for_every_command(inputs, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["run", *QUICK, "--rng-seed", "3", "-o", f"{tmp_path}/runs/"])
    assert result.exit_code == 0, result.output
    made = list((tmp_path / "runs").glob("*.mcap"))
    assert len(made) == 1 and not kamlog.read(made[0]).damaged
    result = runner.invoke(app, ["seed-from", str(made[0]), "-o", f"{tmp_path}/seeds/"])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "seeds").glob("*.seed.mcap"))) == 1
    result = runner.invoke(app, ["replay", str(made[0]), "-o", f"{tmp_path}/rrd/"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "rrd" / made[0].with_suffix(".rrd").name).is_file()


def test_missing_output_folders_are_created_by_every_command(inputs, tmp_path):
    runner = CliRunner()
    cases = [
        (
            ["run", *QUICK, "--rng-seed", "4", "-o", str(tmp_path / "a" / "b" / "run.mcap")],
            tmp_path / "a" / "b" / "run.mcap",
        ),
        (
            ["seed-from", inputs["run"], "-o", str(tmp_path / "c" / "d" / "s.seed.mcap")],
            tmp_path / "c" / "d" / "s.seed.mcap",
        ),
        (["replay", inputs["run"], "-o", str(tmp_path / "e" / "f" / "r.rrd")], tmp_path / "e" / "f" / "r.rrd"),
        (
            ["stats", inputs["run"], "--format", "csv", "-o", str(tmp_path / "g" / "h" / "t.csv")],
            tmp_path / "g" / "h" / "t.csv",
        ),
    ]
    for args, made in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.output)
        assert made.is_file(), args


def test_options_that_do_not_apply_are_warned_about_in_one_line(tmp_path):
    result = CliRunner().invoke(
        app,
        [
            "run",
            "--target",
            "gaussian",
            "--sampler",
            "rw",
            "--iterations",
            "50",
            "--burn-in",
            "5",
            "--gamma",
            "0.1",
            "-q",
            "-o",
            str(tmp_path / "rw.mcap"),
        ],
    )
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.output.splitlines() if line.startswith("kamlog: warning:")]
    assert any("--gamma" in w and "--sampler rw" in w for w in warnings), result.output
    assert any("--burn-in 5" in w for w in warnings), result.output


def test_a_second_writer_on_one_file_is_refused(tmp_path):
    path = tmp_path / "one.mcap"
    with Writer(path, overwrite=True) as first:
        first.write("/sampler/temperature", {"iteration": 0, "temperature": 1.0}, sequence=0)
        with pytest.raises(KamlogError, match="another kamlog process is writing it"):
            Writer(path, overwrite=True)
        with pytest.raises(KamlogError, match="already exists"):
            Writer(path)
        first.write("/sampler/temperature", {"iteration": 1, "temperature": 0.9}, sequence=1)
    back = kamlog.read(path)
    assert back.integrity == "intact" and back["/sampler/temperature"]["iteration"].to_list() == [0, 1]


def test_two_runs_on_one_path_at_once_the_second_is_refused(tmp_path):
    """A long run is writing; a second ``kamlog run -o same --force`` must not touch its file."""
    path = tmp_path / "busy.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    first = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "kamlog",
            "run",
            "--target",
            "gaussian",
            "--iterations",
            "3000000",
            "--burn-in",
            "10",
            "--rng-seed",
            "1",
            "-q",
            "-o",
            str(path),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (path.exists() and path.stat().st_size > 1000) and time.monotonic() < deadline:
            assert first.poll() is None, first.communicate()
            time.sleep(0.1)
        second = subprocess.run(
            [
                sys.executable,
                "-m",
                "kamlog",
                "run",
                "--target",
                "gaussian",
                "--iterations",
                "50",
                "--burn-in",
                "10",
                "--rng-seed",
                "2",
                "-q",
                "-o",
                str(path),
                "--force",
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert first.poll() is None, "the first run ended before the second started: the test proves nothing"
    finally:
        first.send_signal(signal.SIGINT)
        _, _err = first.communicate(timeout=120)
    assert second.returncode == 2, second.stderr
    assert second.stderr.strip().splitlines() == [
        f"kamlog: error: {path}: another kamlog process is writing it; not writing it twice"
    ]
    back = kamlog.read(path)
    assert back.integrity == "intact", back.damage
    assert back["/run/summary"]["status"].to_list() == ["interrupted"]
    assert json.loads(back["/run/config"]["config"][0])["rng_seed"] == 1

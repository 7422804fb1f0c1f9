"""``kamlog reproduce``: the paper's protocol as a task grid, its executors, resume and failures.

The grids here run on the analytic Gaussian target at ``iterations_scale = 0.01`` (50-iteration
runs of milliseconds), so they test the grid machinery — files, dependencies, seeds, resume,
failures, the tables and figures — not grasp counts. The kernel width is fixed because a
50-iteration chain used as a prior can be mostly one repeated state, whose median pairwise
distance (the default kernel-width heuristic) is 0.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from kamlog.analysis import paper
from kamlog.analysis.executors import execute, output_state
from kamlog.analysis.experiments import (
    DEFAULT_OUT,
    Z_ITERATIONS,
    default_out,
    derived_rng_seed,
    protocol,
    reproduce,
    summarise_runs,
)
from kamlog.analysis.tasks import PARTIAL_SUFFIX, Task, run_task
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.method_options import METHOD_OPTIONS
from kamlog.recording import read
from kamlog.seeds import read_seed
from kamlog.sim.catalogue import LEARNING_OBJECTS, SIMILAR, TRANSFER_OBJECTS

BASE = RunConfig(target="gaussian", kernel_width=1.0)
QUICK = 0.01
RUNS_PER_SEED = 3 * 5 + 6 * 4  # Table II cells + Table III cells
SEEDS_PER_SEED = 3 * 2 * 2  # learning objects × burn-ins × (chain, subsample)


def files_under(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def recorded(path: Path) -> tuple[dict, dict, dict]:
    """(config, prior provenance, last summary) of a run recording."""
    rec = read(path, topics=["/run/config", "/run/summary"])
    row = rec["/run/config"].row(0, named=True)
    return json.loads(row["config"]), json.loads(row["prior"]), rec["/run/summary"].row(-1, named=True)


# --------------------------------------------------------------------------------------------------
# The protocol (no runs)
# --------------------------------------------------------------------------------------------------


def test_protocol_rows_priors_iterations_and_seeds(tmp_path):
    tasks = protocol("all", out=tmp_path, rng_seeds=2, base=BASE)
    by_name = {t.name: t for t in tasks}
    runs = [t for t in tasks if t.config is not None]
    assert len(runs) == 2 * RUNS_PER_SEED and len(tasks) - len(runs) == 2 * SEEDS_PER_SEED
    assert {t.labels["object"] for t in runs if t.labels["table"] == "table2"} == set(LEARNING_OBJECTS)
    assert {t.labels["object"] for t in runs if t.labels["table"] == "table3"} == set(TRANSFER_OBJECTS)
    # Deterministic names and paths; no two runs share an rng_seed.
    assert by_name["table2/plate/kameleon_b1000_p/seed0"].path == tmp_path / "table2/plate/kameleon_b1000_p_seed0.mcap"
    assert len({t.config.rng_seed for t in runs}) == len(runs)
    assert [t.name for t in protocol("all", out=tmp_path, rng_seeds=2, base=BASE)] == [t.name for t in tasks]
    for t in tasks:
        k = t.labels["seed_index"]
        assert all(by_name[d].labels["seed_index"] == k for d in t.deps), t.name  # a seed index stays within itself
    for t in runs:
        c, row = t.config, t.labels["configuration"]
        if row == paper.RW:
            assert (c.sampler, c.iterations, c.burn_in, c.prior) == ("rw", 5000, 0, "random")
        elif row.endswith("np]"):
            assert (c.sampler, c.iterations, c.prior) == ("kameleon", 5000, "random")
            assert c.burn_in == int(row[len("MCMC Kameleon [") :].split(",")[0])
        elif row.endswith(",p]"):
            (rw,) = t.deps
            assert by_name[rw].labels["configuration"] == paper.RW and c.prior == str(by_name[rw].path)
            assert by_name[rw].labels["object"] == t.labels["object"]
        elif row.endswith(",c]"):
            (seed,) = t.deps
            seed = by_name[seed]
            source = by_name[seed.deps[0]]
            assert seed.seed_kind == "chain" and c.prior == str(seed.path) and c.iterations == 5000
            assert source.labels["object"] == SIMILAR[t.labels["object"]]
            assert source.labels["configuration"] == row.replace(",c]", ",p]")  # the default source
            assert c.burn_in == source.config.burn_in
        else:  # [0, z from b]
            (seed,) = t.deps
            seed = by_name[seed]
            source = by_name[seed.deps[0]]
            b = source.config.burn_in
            assert seed.seed_kind == "subsample" and c.burn_in == 0 and c.iterations == Z_ITERATIONS[b]
            assert row == f"MCMC Kameleon [0,z from {b}]" and source.labels["configuration"] == f"MCMC Kameleon [{b},p]"
        assert c.target == "gaussian" and c.kernel_width == 1.0  # the base settings reach every run


def test_protocol_table3_alone_source_np_and_scale(tmp_path):
    table3 = protocol("table3", out=tmp_path, base=BASE)
    rows = {t.labels.get("configuration") for t in table3 if t.config is not None and t.labels["table"] == "table2"}
    assert rows == {paper.RW, "MCMC Kameleon [1000,p]", "MCMC Kameleon [2000,p]"}  # only what Table III needs
    from_np = protocol("table3", out=tmp_path, base=BASE, transfer_source="np")
    sources = {t.labels["source"] for t in from_np if t.labels.get("table") == "table3"}
    assert sources and all("_np/" in s for s in sources)
    assert not any(t.labels.get("configuration") == paper.RW for t in from_np)

    tiny = protocol("all", out=tmp_path, base=BASE, iterations_scale=1e-4)
    for t in (t for t in tiny if t.config is not None):
        assert t.config.iterations >= 2 and t.config.burn_in < t.config.iterations
        assert (t.config.burn_in >= 1) == (
            t.labels["configuration"] not in (paper.RW,) and "[0,z" not in t.labels["configuration"]
        )
    half = {t.name: t.config for t in protocol("all", out=tmp_path, base=BASE, iterations_scale=0.5) if t.config}
    assert half["table2/pan/kameleon_b2000_np/seed0"].iterations == 2500
    assert half["table2/pan/kameleon_b2000_np/seed0"].burn_in == 1000
    assert half["table3/pan_large/kameleon_b0_z_from_b1000_p/seed0"].iterations == 2000
    assert default_out() == DEFAULT_OUT and default_out(0.02) == Path("recordings/reproduce-x0.02")


def test_first_seed_shifts_the_seed_indices_and_keeps_each_index_s_runs(tmp_path):
    reported = {t.name: t for t in protocol("all", out=tmp_path, rng_seeds=3, base=BASE)}
    shifted = protocol("all", out=tmp_path, rng_seeds=2, first_seed=1, base=BASE)
    assert {t.labels["seed_index"] for t in shifted} == {1, 2}
    for t in shifted:  # index k's run is the same task (name, path, rng_seed) whatever the first index
        assert reported[t.name].path == t.path and reported[t.name].config == t.config
    development = protocol("all", out=tmp_path, rng_seeds=2, first_seed=100, base=BASE)
    assert {t.labels["seed_index"] for t in development} == {100, 101}
    assert not {t.path for t in development} & {t.path for t in reported.values()}  # never collide with 0..K-1
    for t in development:
        assert all(
            d.endswith(f"seed{t.labels['seed_index']}") or f"/seed{t.labels['seed_index']}/" in d for d in t.deps
        )
        if t.config is not None:
            key = t.name.rsplit("/", 1)[0]
            assert t.config.rng_seed == derived_rng_seed(key, t.labels["seed_index"])
    assert default_out(first_seed=100) == Path("recordings/reproduce-from100")


def test_first_seed_grid_runs_beside_index_0_and_writes_claims(tmp_path):
    out = tmp_path / "grid"
    cli = __import__("kamlog.cli", fromlist=["app"]).app
    args = [
        "reproduce",
        "table2",
        "--target",
        "gaussian",
        "--iterations-scale",
        str(QUICK),
        "-o",
        str(out),
        "--executor",
        "inline",
        "-q",
    ]
    first = CliRunner().invoke(cli, [*args, "--first-seed", "100"])
    assert first.exit_code == 0, first.output
    config, _, _ = recorded(out / "table2/plate/rw_seed100.mcap")
    assert config["rng_seed"] == derived_rng_seed("table2/plate/rw", 100)
    assert json.loads((out / "reproduce.json").read_text())["first_seed"] == 100
    claims_md = (out / "claims.md").read_text()
    assert "### (a) Kameleon beats RW" in claims_md and "claims.md" in first.stdout
    assert pl.read_csv(out / "claims.csv")["verdict"].is_in(["supported", "unsupported", "untested"]).all()
    before = files_under(out / "table2")
    second = CliRunner().invoke(cli, args)  # seed index 0 into the same folder: new files, none replaced
    assert second.exit_code == 0, second.output
    after = files_under(out / "table2")
    assert all(after[p] == m for p, m in before.items()) and len(after) == 2 * len(before)
    bad = CliRunner().invoke(cli, [*args, "--first-seed", "-1"])
    assert bad.exit_code == 2 and "--first-seed" in bad.stderr


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"which": "table4"}, "table2, table3 or all"),
        ({"rng_seeds": 0}, "--rng-seeds"),
        ({"iterations_scale": 0.0}, "--iterations-scale"),
        ({"iterations_scale": float("nan")}, "--iterations-scale"),
        ({"transfer_source": "c"}, "--transfer-source"),
    ],
)
def test_bad_arguments_are_one_line_errors(tmp_path, kwargs, message):
    with pytest.raises(KamlogError, match=message):
        reproduce(out=tmp_path, base=BASE, **kwargs)
    assert not any(tmp_path.iterdir())


def test_paper_numbers():
    t2 = paper.PUBLISHED["table2"]
    assert [[t2[r][o] for o in ("pitcher", "pan", "plate")] for r in paper.TABLE2_ROWS] == [
        [12, 3, 20],
        [12, 10, 35],
        [2, 34, 20],
        [16, 54, 95],
        [14, 115, 81],
    ]
    t3 = paper.PUBLISHED["table3"]
    assert t3["MCMC Kameleon [1000,c]"]["soup_plate"] == 117 and t3["MCMC Kameleon [0,z from 2000]"]["pan_large"] == 41
    assert set(paper.COLUMNS["table3"]) == set(TRANSFER_OBJECTS)
    assert set(paper.COLUMNS["table2"]) == set(LEARNING_OBJECTS)


def test_summary_and_comparison_cells():
    runs = pl.DataFrame(
        {
            "object": ["pan", "pan", "pan", "plate"],
            "configuration": [paper.RW, paper.RW, paper.RW, "MCMC Kameleon [2000,p]"],
            "seed_index": [2, 0, 1, 0],
            "feasible": [7, 1, 4, 9],
        }
    )
    ours = summarise_runs(runs)
    pan = ours.filter(pl.col("object") == "pan").row(0, named=True)
    assert (pan["mean"], pan["sd"], pan["n"], pan["values"]) == (4.0, 3.0, 3, [1, 4, 7])
    comparison = paper.compare(ours, "table2")
    assert comparison.height == 15 and comparison["configuration"][0] == paper.RW
    assert comparison["object"].to_list()[:3] == ["pitcher", "pan", "plate"]
    wide = paper.wide(comparison, "table2")
    first = wide.row(0, named=True)
    assert (first["pitcher"], first["pitcher paper"]) == ("–", "12")  # not run: the paper's count alone
    assert (first["pan"], first["pan median [10–90 %]"], first["pan paper"]) == (
        "4.0 ± 3.0",
        "4 [1.6–6.4]",
        "3 inside, ✓3×",
    )
    assert wide.filter(pl.col("configuration") == "MCMC Kameleon [2000,p]")["plate"][0] == "9.0"


# --------------------------------------------------------------------------------------------------
# Grids through the executors
# --------------------------------------------------------------------------------------------------


def check_grid_outputs(result, out: Path, seeds: int) -> None:
    """Every expected recording, completed with its task's config; no partial files; tables, figures."""
    tasks = result.tasks
    assert result.report.ok, [o.line() for o in result.report.outcomes if not o.ok]
    expected = {t.path for t in tasks} | {
        out / n
        for n in (
            "reproduce.json",
            "runs.csv",
            "table2.md",
            "table3.md",
            "table2.png",
            "table3.png",
            "claims.md",
            "claims.csv",
        )
    }
    assert set(files_under(out)) == expected  # nothing else: no .partial leftovers
    assert not any(p.name.endswith(PARTIAL_SUFFIX) for p in out.rglob("*"))
    by_name = {t.name: t for t in tasks}
    for t in tasks:
        assert output_state(t) == "complete", t.name
        if t.config is None:
            seed = read_seed(t.path)
            assert Path(seed.source_path) == by_name[t.deps[0]].path and seed.kind == t.seed_kind
            continue
        config, prior, summary = recorded(t.path)
        assert config == t.config.to_dict() and summary["status"] == "completed"
        assert summary["iterations_completed"] == t.config.iterations
        if t.deps:  # the run used its dependency's output as its initial history, and recorded that
            assert Path(prior["path"]) == by_name[t.deps[0]].path
        if "[0,z" in t.labels["configuration"]:
            initial = read(t.path, topics=["/chain/initial"])["/chain/initial"].row(0, named=True)
            assert initial["kind"] == "subsample" and initial["start_index"] == len(initial["states"]) - 1
    assert result.runs.height == seeds * RUNS_PER_SEED
    csv_columns = set(pl.read_csv(out / "runs.csv", n_rows=1).columns)
    assert {o.name for o in METHOD_OPTIONS} <= csv_columns  # every method option is a runs.csv column
    assert result.runs["iterations"].to_list() == [t.config.iterations for t in tasks if t.config is not None]
    for table in paper.TABLES:
        comparison = result.comparisons[table]
        assert comparison["n"].to_list() == [seeds] * comparison.height
        assert result.figures[table].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert paper.markdown(result.tables[table]) in (out / f"{table}.md").read_text()
        assert all(f"│ {row} " in result.text(wide=True) for row in result.tables[table]["configuration"])


def test_quick_grid_local_then_resume_runs_nothing_twice(tmp_path):
    out = tmp_path / "grid"
    seen = []
    result = reproduce(
        "all",
        out=out,
        base=BASE,
        iterations_scale=QUICK,
        rng_seeds=2,
        jobs=2,
        on_outcome=lambda o, i, n: seen.append((o.name, i, n)),
    )
    check_grid_outputs(result, out, seeds=2)
    assert result.report.ran == len(result.tasks) and result.report.executor == "local"
    assert sorted(n for n, _, _ in seen) == sorted(t.name for t in result.tasks)
    assert [i for _, i, _ in seen] == list(range(1, len(result.tasks) + 1))

    recordings = {p: m for p, m in files_under(out).items() if p.suffix == ".mcap"}
    again = reproduce("all", out=out, base=BASE, iterations_scale=QUICK, rng_seeds=2, jobs=2)
    assert again.report.ran == 0 and again.report.kept == len(result.tasks)
    assert {p: m for p, m in files_under(out).items() if p.suffix == ".mcap"} == recordings
    assert again.runs.drop("wall_seconds").equals(result.runs.drop("wall_seconds"))

    # A missing source re-runs with everything derived from it; a cut or failed file re-runs alone.
    by_name = {t.name: t for t in result.tasks}
    rw = by_name["table2/pan/rw/seed1"]
    rw.path.unlink()
    cut = by_name["table3/plate_large/kameleon_b0_z_from_b2000_p/seed0"].path
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    assert output_state(by_name["table3/plate_large/kameleon_b0_z_from_b2000_p/seed0"]) in ("truncated", "unreadable")
    third = reproduce("all", out=out, base=BASE, iterations_scale=QUICK, rng_seeds=2, jobs=2)
    downstream = {rw.name}
    for t in result.tasks:
        if any(d in downstream for d in t.deps):
            downstream.add(t.name)
    ran = {o.name for o in third.report.outcomes if o.status == "ran"}
    assert ran == downstream | {"table3/plate_large/kameleon_b0_z_from_b2000_p/seed0"}
    assert len(downstream) == 1 + 2 + 4 + 8  # rw → 2 [b,p] → 4 seeds → 2 transfer objects × 4 rows
    after = files_under(out)
    assert all(after[p] == m for p, m in recordings.items() if p not in {by_name[n].path for n in ran})
    check_grid_outputs(third, out, seeds=2)

    # Another configuration in the same folder is refused before anything runs.
    before = files_under(out)
    with pytest.raises(KamlogError, match="another configuration"):
        reproduce("all", out=out, base=BASE, iterations_scale=2 * QUICK, rng_seeds=2)
    assert files_under(out) == before


def test_failing_task_is_reported_and_others_continue(tmp_path):
    out = tmp_path / "grid"
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n" + os.urandom(200))  # MCAP magic, then garbage
    tasks = protocol("all", out=out, base=BASE, iterations_scale=QUICK)
    bad = "table2/plate/rw/seed0"
    tasks = [
        Task(t.name, t.path, t.config.replace(prior=str(corrupt)), deps=t.deps, labels=t.labels) if t.name == bad else t
        for t in tasks
    ]
    lines = []
    report = execute(tasks, jobs=2, on_outcome=lambda o, i, n: lines.append(o.line()))
    failed, skipped = report.failed, report.skipped
    assert [o.name for o in failed] == [bad]
    assert str(corrupt) in failed[0].error and "\n" not in failed[0].error
    by_name = {t.name: t for t in tasks}
    downstream = {bad}
    for t in tasks:
        if any(d in downstream for d in t.deps):
            downstream.add(t.name)
    assert {o.name for o in skipped} == downstream - {bad}
    assert all(o.error.startswith("needs ") for o in skipped)
    assert any(o.error == f"needs {bad}, which failed" for o in skipped)
    assert report.ran == len(tasks) - len(downstream)
    for o in report.outcomes:
        assert by_name[o.name].path.exists() == (o.status == "ran")
    assert sum(line.startswith("failed  ") for line in lines) == 1 and len(lines) == len(tasks)


def test_cli_reports_a_failure_in_one_line_and_prints_the_tables(tmp_path):
    out = tmp_path / "grid"
    (out / "table2" / "pan" / "kameleon_b2000_np_seed0.mcap").mkdir(parents=True)  # the task cannot rename onto it
    result = CliRunner(env={"COLUMNS": "80"}).invoke(
        __import__("kamlog.cli", fromlist=["app"]).app,
        [
            "reproduce",
            "table2",
            "--target",
            "gaussian",
            "--iterations-scale",
            str(QUICK),
            "-o",
            str(out),
            "-j",
            "2",
            "-q",
        ],
    )
    assert result.exit_code == 1, result.output
    failures = [line for line in result.stderr.splitlines() if "failed" in line]
    assert len(failures) == 1 and "table2/pan/kameleon_b2000_np/seed0" in failures[0]
    assert "│ MCMC Kameleon [2000,np] " in result.stdout and "14 ran" in result.stdout
    assert max(len(line) for line in result.stdout.splitlines()) <= 80, result.stdout  # fits the terminal
    assert (out / "table2.png").is_file()


def test_a_crashed_run_leaves_no_completed_looking_file(tmp_path, monkeypatch):
    from kamlog.sampler import chain

    task = Task("t", tmp_path / "run.mcap", BASE.replace(iterations=30, burn_in=5, rng_seed=1))
    real_step, calls = chain.step, []

    def dying_step(*args, **kwargs):
        calls.append(1)
        if len(calls) == 20:
            raise RuntimeError("simulated crash")
        return real_step(*args, **kwargs)

    monkeypatch.setattr(chain, "step", dying_step)
    outcome = run_task(task)
    assert outcome.status == "failed" and "simulated crash" in outcome.error
    assert not task.path.exists() and output_state(task) == "missing"
    partial = task.path.with_name(task.path.name + PARTIAL_SUFFIX)
    assert read(partial, topics=["/run/summary"])["/run/summary"]["status"][-1] == "failed"
    monkeypatch.setattr(chain, "step", real_step)
    report = execute([task], executor="inline")
    assert report.ran == 1 and output_state(task) == "complete" and not partial.exists()


def test_ray_missing_is_a_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    task = Task("t", tmp_path / "run.mcap", BASE.replace(iterations=5, burn_in=1, rng_seed=1))
    with pytest.raises(KamlogError, match=r"the ray executor needs `pip install 'kamlog\[ray\]'`"):
        execute([task], executor="ray")
    assert not task.path.exists()


@pytest.mark.ray
def test_quick_grid_through_a_local_ray_cluster(tmp_path):
    """Both Ray modes: recordings home as bytes (default) and tasks writing a shared folder themselves;
    a task's own failure comes back in one line naming the driver's file, not the node's copy of it.
    (tests/test_ray_cluster.py runs a grid on two nodes that share no files.)"""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / "grid"
        result = reproduce("all", out=out, base=BASE, iterations_scale=QUICK, executor="ray")
        check_grid_outputs(result, out, seeds=1)
        assert result.report.executor == "ray" and result.report.ran == len(result.tasks)
        assert all(o.node == ray.get_runtime_context().get_node_id() for o in result.report.outcomes)
        assert ray.is_initialized()  # the executor leaves a Ray it did not start running

        shared = tmp_path / "shared"
        again = reproduce("table2", out=shared, base=BASE, iterations_scale=QUICK, executor="ray", ray_shared_fs=True)
        assert again.report.ran == len(again.tasks) and not list(shared.rglob("*" + PARTIAL_SUFFIX))
        assert all(output_state(task) == "complete" for task in again.tasks)

        corrupt = tmp_path / "corrupt.mcap"
        corrupt.write_bytes(b"\x89MCAP0\r\n" + os.urandom(200))
        bad = Task("bad", tmp_path / "bad.mcap", BASE.replace(iterations=5, burn_in=1, rng_seed=1, prior=str(corrupt)))
        lines = []
        report = execute([bad], executor="ray", on_outcome=lambda o, i, n: lines.append(o.line()))
        (failed,) = report.failed
        assert (
            str(corrupt) in failed.error
            and "kamlog" not in failed.error.split(str(corrupt))[0]
            and "\n" not in failed.error
        )
        assert lines == [f"failed  bad: {failed.error}"] and not bad.path.exists()
        with pytest.raises(KamlogError, match="no node of the cluster offers 1 'gpu_cluster'"):
            execute([bad], executor="ray", ray_resources={"gpu_cluster": 1})
    finally:
        ray.shutdown()


def test_grid_progress_lines_bar_and_quiet(tmp_path):
    from io import StringIO

    from kamlog.progress import GridProgress

    good = Task("good", tmp_path / "good.mcap", BASE.replace(iterations=20, burn_in=2, rng_seed=1))
    bad = Task(
        "bad",
        tmp_path / "bad.mcap",
        BASE.replace(iterations=20, burn_in=2, rng_seed=2, prior=str(tmp_path / "none.mcap")),
    )
    after = Task(
        "after",
        tmp_path / "after.mcap",
        BASE.replace(iterations=20, burn_in=2, rng_seed=3, prior=str(bad.path)),
        deps=("bad",),
    )
    streams = {mode: StringIO() for mode in ("plain", "quiet", "bar")}
    for mode, stream in streams.items():
        progress = GridProgress(quiet=mode == "quiet", terminal=mode == "bar", stream=stream)
        execute([good, bad, after], executor="inline", force=True, progress=progress)
        assert (progress.done, progress.running, progress.failed) == (3, 0, 1)
    plain = streams["plain"].getvalue().splitlines()
    assert [line[:5] for line in plain] == ["[1/3]", "[2/3]", "[3/3]"]
    assert all(" failed, ETA " in line for line in plain) and plain[-1].endswith("(0 running, 1 failed, ETA 0:00)")
    by_task = {line.split()[2].rstrip(":"): line for line in plain}
    assert by_task["bad"].split("] ")[1].startswith("failed  bad: --prior") and " ran     good in " in by_task["good"]
    assert "skipped after: needs bad, which failed" in by_task["after"]
    quiet = streams["quiet"].getvalue().splitlines()
    assert quiet == [line.split("  (")[0] for line in plain if "good" not in line]  # only failed and skipped
    bar = streams["bar"].getvalue()
    assert (
        "failed  bad: --prior" in bar and "3/3 done  0 running  1 failed  ETA 0:00" in bar and "ran     good" not in bar
    )


@pytest.mark.ray
def test_unreachable_ray_address_fails_fast(tmp_path):
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    task = Task("t", tmp_path / "run.mcap", BASE.replace(iterations=5, burn_in=1, rng_seed=1))
    with pytest.raises(KamlogError, match=r"--ray-address 127\.0\.0\.1:1: nothing answers"):
        execute([task], executor="ray", ray_address="127.0.0.1:1")
    assert not ray.is_initialized() and not task.path.exists()

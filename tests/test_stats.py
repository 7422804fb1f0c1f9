"""`kamlog stats`: feasible counts against the raw messages, truncated files, seeds, layouts, outputs, bad input."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from grasp_like import cut, write_grasp_like
from typer.testing import CliRunner

from kamlog.analysis.run_rows import run_row, stats_table
from kamlog.analysis.stats import TABLE2_ROWS, format_table, layout, summarise
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import iter_messages, validate
from kamlog.runner import run


def raw_counts(path, burn_in):
    """The stats of a recording computed from the decoded messages with plain Python (no polars)."""
    evaluations, decisions = {}, {}
    for topic, payload, _ in iter_messages(path, ["/sim/evaluation", "/sampler/acceptance"]):
        if topic == "/sim/evaluation":
            evaluations[payload["iteration"]] = payload
        else:
            decisions[payload["iteration"]] = payload
    feasible = [j for j, e in evaluations.items() if e["feasible"] and e["reason"] != "analytic"]
    accepted_feasible = {tuple(d["current"]) for j, d in decisions.items() if d["accepted"] and j in set(feasible)}
    burn = [d["accepted"] for j, d in decisions.items() if j < burn_in]
    sampling = [d["accepted"] for j, d in decisions.items() if j >= burn_in]
    return {
        "feasible": len(feasible),
        "feasible_sampling": sum(j >= burn_in for j in feasible),
        "distinct_feasible_accepted": len(accepted_feasible),
        "best_epsilon": max((evaluations[j]["epsilon"] for j in feasible), default=None),
        "acceptance_burn_in": sum(burn) / len(burn) if burn else None,
        "acceptance_sampling": sum(sampling) / len(sampling) if sampling else None,
        "iterations_completed": len(decisions),
    }


@pytest.mark.parametrize("seed, burn_in, rate", [(0, 100, 0.2), (1, 0, 0.05), (2, 250, 0.5)])
def test_feasible_counts_equal_counts_from_the_raw_messages(tmp_path, seed, burn_in, rate):
    path = write_grasp_like(tmp_path / "run.mcap", iterations=400, burn_in=burn_in, seed=seed, feasible_rate=rate)
    assert validate(path) > 1600  # the hand-made payloads fit the channel schemas
    row = run_row(path)
    expected = raw_counts(path, burn_in)
    assert expected["feasible"] > 0
    for key, value in expected.items():
        assert row[key] == pytest.approx(value), key
    assert row["status"] == "completed" and row["truncated"] is False
    assert (row["object"], row["sampler"], row["burn_in"], row["iterations"], row["rng_seed"]) == (
        "plate",
        "kameleon",
        burn_in,
        400,
        seed,
    )
    # The run loop's own tally in /run/summary agrees.
    summary = next(p for t, p, _ in iter_messages(path, ["/run/summary"]))
    assert (row["feasible"], row["feasible_sampling"]) == (summary["feasible_proposals"], summary["feasible_sampling"])


def test_a_real_analytic_run_counts_no_grasps_and_its_acceptance_matches(tmp_path):
    result = run(
        RunConfig(target="gaussian", iterations=300, burn_in=100, rng_seed=3, initial_history_size=300),
        tmp_path / "g.mcap",
    )
    row = run_row(result.path)
    expected = raw_counts(result.path, 100)
    assert row["feasible"] == expected["feasible"] == 0  # analytic evaluations are not grasps
    assert row["acceptance_burn_in"] == pytest.approx(expected["acceptance_burn_in"])
    assert row["acceptance_sampling"] == pytest.approx(expected["acceptance_sampling"])
    total = row["acceptance_burn_in"] * 100 + row["acceptance_sampling"] * 200
    assert total == pytest.approx(result.accepted)
    label = "MCMC Kameleon [100,np] iterations=300 initial_history_size=300"  # the two settings not Table I's
    assert (row["object"], row["prior_kind"], row["configuration"]) == ("gaussian", "np", label)
    assert row["wall_seconds"] == pytest.approx(result.wall_seconds)
    rw = run(RunConfig(target="gaussian", sampler="rw", iterations=200, burn_in=0, rng_seed=3), tmp_path / "rw.mcap")
    rw_row = run_row(rw.path)
    expected_rw = ("rw", "RW MCMC iterations=200", None)
    assert (rw_row["prior_kind"], rw_row["configuration"], rw_row["acceptance_burn_in"]) == expected_rw


def test_ess_is_reported_for_a_long_enough_chain_and_null_for_a_short_one(tmp_path):
    long = run(
        RunConfig(target="gaussian", sampler="rw", iterations=3000, burn_in=0, rng_seed=5, t0=1.0, tn=1.0),
        tmp_path / "long.mcap",
    )
    short = run(
        RunConfig(target="gaussian", sampler="rw", iterations=30, burn_in=0, rng_seed=5), tmp_path / "short.mcap"
    )
    ess = run_row(long.path)["ess_log_density"]
    assert ess is not None and 0 < ess <= 3000
    assert run_row(short.path)["ess_log_density"] is None


def test_a_truncated_recording_is_counted_up_to_its_last_chunk_and_flagged(tmp_path):
    full = write_grasp_like(tmp_path / "full.mcap", iterations=4000, burn_in=500, seed=4)
    cut_path = cut(full, tmp_path / "cut.mcap", 0.6)
    row = run_row(cut_path)
    expected = raw_counts(cut_path, 500)
    assert row["truncated"] is True and row["status"] == "truncated"
    assert 0 < expected["feasible"] < run_row(full)["feasible"]
    for key, value in expected.items():
        assert row[key] == pytest.approx(value), key
    assert row["wall_seconds"] is not None  # from the span of the messages' log times
    table = stats_table([tmp_path])
    assert table["status"].to_list() == ["truncated", "completed"]  # cut.mcap, full.mcap: both counted
    cells = layout(table, "table2")
    assert cells["plate"].to_list() == [
        f"{(row['feasible'] + run_row(full)['feasible']) / 2:.1f} ± "
        f"{np.std([row['feasible'], run_row(full)['feasible']], ddof=1):.1f}†"
    ]


def test_the_indexed_and_the_linear_reader_give_the_same_row(tmp_path):
    path = write_grasp_like(tmp_path / "run.mcap", iterations=600, burn_in=100, seed=6)
    data = path.read_bytes()
    footerless = tmp_path / "footerless.mcap"
    footerless.write_bytes(data[:-20])  # the footer is gone, every chunk is intact
    a, b = run_row(path), run_row(footerless)
    for key in (
        "feasible",
        "feasible_sampling",
        "distinct_feasible_accepted",
        "best_epsilon",
        "acceptance_burn_in",
        "acceptance_sampling",
        "ess_log_density",
        "iterations_completed",
        "configuration",
    ):
        assert a[key] == b[key], key
    assert (a["truncated"], b["truncated"]) == (False, True)


def _grid(folder):
    """Three seeds of two Table II rows on three objects, plus a Table III row."""
    rows = {}
    for obj in ("plate", "pan", "pitcher"):
        for seed in range(3):
            rows[(obj, "np", seed)] = write_grasp_like(
                folder / f"{obj}_np_{seed}.mcap",
                iterations=200,
                burn_in=50,
                object_name=obj,
                seed=10 * seed + len(obj),
                feasible_rate=0.1 + 0.1 * seed,
            )
        prior = {"kind": "chain", "path": "rw.mcap", "source_run": "rw", "source_object": obj, "source_burn_in": 0}
        rows[(obj, "p", 0)] = write_grasp_like(
            folder / f"{obj}_p.mcap", iterations=200, burn_in=50, object_name=obj, seed=99, prior=prior
        )
    prior = {
        "kind": "seed-subsample",
        "path": "z.seed.mcap",
        "source_run": "pan_b50",
        "source_object": "pan",
        "source_burn_in": 1000,
    }
    rows[("pan_small", "z", 0)] = write_grasp_like(
        folder / "pan_small_z.mcap", iterations=200, burn_in=0, object_name="pan_small", seed=7, prior=prior
    )
    return rows


GRID = " iterations=200 n_subsample=20 adapt_nu=false"
"""What the labels of :func:`_grid`'s runs add to the paper's rows: write_grasp_like's settings that are not
Table I's (a 200-iteration run, z of 20, a fixed nu); the np rows' random history of 50 too (:data:`NP`)."""
NP = GRID + " initial_history_size=50"


def test_summarise_gives_mean_sd_and_n_over_seeds(tmp_path):
    _grid(tmp_path)
    table = stats_table([tmp_path])
    assert len(table) == 13
    summary = summarise(table)
    is_np = pl.col("configuration") == "MCMC Kameleon [50,np]" + NP
    plate = summary.filter((pl.col("object") == "plate") & is_np).row(0, named=True)
    values = table.filter((pl.col("object") == "plate") & (pl.col("prior_kind") == "np"))
    for column in ("feasible", "feasible_sampling", "best_epsilon", "acceptance_sampling"):
        v = values[column].to_numpy().astype(float)
        assert plate[f"{column}_mean"] == pytest.approx(v.mean()) and plate[f"{column}_sd"] == pytest.approx(
            v.std(ddof=1)
        ), column
    assert plate["n"] == 3
    # The paper's object order, then the others.
    assert summary["object"].unique(maintain_order=True).to_list() == ["pitcher", "pan", "plate", "pan_small"]
    by_sampler = summarise(table, by=["sampler"])
    assert by_sampler["n"].to_list() == [13]


def test_layouts_put_configurations_and_objects_in_the_paper_order(tmp_path):
    rows = _grid(tmp_path)
    table = stats_table([tmp_path])
    t2 = layout(table, "table2")
    ranges = [f"{o} median [10–90 %]" for o in ("pitcher", "pan", "plate")]
    assert t2.columns == ["configuration", "pitcher", ranges[0], "pan", ranges[1], "plate", ranges[2]]
    assert t2["configuration"].to_list() == ["MCMC Kameleon [50,np]" + NP, "MCMC Kameleon [50,p]" + GRID]
    single = run_row(rows[("pan", "p", 0)])["feasible"]
    assert t2.filter(pl.col("configuration") == "MCMC Kameleon [50,p]" + GRID)["pan"].item() == str(single)
    seeds = [run_row(rows[("pitcher", "np", s)])["feasible"] for s in range(3)]
    assert t2["pitcher"][0] == f"{np.mean(seeds):.1f} ± {np.std(seeds, ddof=1):.1f}"
    assert (
        t2.filter(pl.col("configuration") == "MCMC Kameleon [50,p]" + GRID)[ranges[1]].item()
        == f"{single} [{single}–{single}] (one seed)"
    )
    t3 = layout(table, "table3")
    assert t3.columns == ["configuration", "pan_small", "pan_small median [10–90 %]", "pan_small paper"]
    z = run_row(rows[("pan_small", "z", 0)])["feasible"]  # a paper cell: its count, 0, against this one run
    assert z > 0 and t3["pan_small paper"].item() == "0 outside"  # the paper's 0 takes no factor-of-3 mark
    assert t3["configuration"].to_list() == ["MCMC Kameleon [0,z from 1000]" + GRID]  # a variant of the paper's row
    with pytest.raises(KamlogError, match="table4"):
        layout(table, "table4")


def test_the_paper_row_labels():
    from kamlog.analysis.run_labels import configuration_label

    assert [configuration_label("rw", 0, "rw")] + [
        configuration_label("kameleon", b, k) for b in (1000, 2000) for k in ("np", "p")
    ] == list(TABLE2_ROWS)
    assert configuration_label("kameleon", 0, "z", 2000) == "MCMC Kameleon [0,z from 2000]"


@pytest.mark.parametrize("fmt", ["csv", "json", "parquet"])
def test_outputs_round_trip_and_never_overwrite(tmp_path, fmt):
    write_grasp_like(tmp_path / "a.mcap", iterations=100, burn_in=20)
    table = stats_table([tmp_path / "a.mcap"])
    out = tmp_path / f"t.{fmt}"
    assert format_table(table, fmt, out) is None
    back = {"csv": pl.read_csv, "json": pl.read_json, "parquet": pl.read_parquet}[fmt](out)
    assert back["feasible"].to_list() == table["feasible"].to_list()
    assert back["run"].to_list() == ["a"]
    before = out.read_bytes()
    with pytest.raises(KamlogError, match="already exists"):
        format_table(table.head(0), fmt, out)
    assert out.read_bytes() == before
    format_table(table.head(0), fmt, out, force=True)
    assert out.read_bytes() != before


def test_bad_input_is_one_clear_error(tmp_path):
    (tmp_path / "notes.mcap").write_text("not a recording")
    with pytest.raises(KamlogError, match=r"notes.mcap: not an MCAP file"):
        stats_table([tmp_path / "notes.mcap"])  # named: refused
    with (
        pytest.warns(UserWarning, match=r"notes.mcap: not an MCAP file.*; skipped"),
        pytest.raises(KamlogError, match="no run recordings"),
    ):
        stats_table([tmp_path])  # found in a folder: skipped, and then there is nothing to count
    with pytest.raises(KamlogError, match="no such file or folder"):
        stats_table([tmp_path / "missing"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(KamlogError, match="no run recordings"):
        stats_table([empty])
    # A seed file is skipped in a folder, refused when named.
    from kamlog.seeds import extract_seed, write_seed

    good = tmp_path / "good"
    good.mkdir()
    src = write_grasp_like(good / "run.mcap", iterations=100, burn_in=20)
    write_seed(extract_seed(src, "chain"), good / "run_chain.seed.mcap")
    assert stats_table([good])["run"].to_list() == ["run"]
    with pytest.raises(KamlogError, match="seed file"):
        stats_table([good / "run_chain.seed.mcap"])
    bare = good / "bare.mcap"
    cut(src, bare, 0.02)
    with pytest.raises(KamlogError, match="truncated before its first complete chunk"):
        run_row(bare)
    # A run killed in its first second, beside a good one: the good one is still counted.
    with pytest.warns(UserWarning, match="bare.mcap: a recording truncated before its first complete chunk.*; skipped"):
        assert stats_table([good])["run"].to_list() == ["run"]


def test_cli_stats(tmp_path):
    _grid(tmp_path)
    runner = CliRunner()
    result = runner.invoke(app, ["stats", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "pitcher_np_0" in result.stdout
    result = runner.invoke(app, ["stats", str(tmp_path), "--wide"])
    assert result.exit_code == 0 and "MCMC Kameleon [50,p]" + GRID in result.stdout
    result = runner.invoke(app, ["stats", str(tmp_path), "--layout", "table2", "--format", "csv"])
    assert result.exit_code == 0
    objects = ("pitcher", "pan", "plate")
    expected = ["configuration", *(c for o in objects for c in (o, f"{o} median [10–90 %]"))]
    assert pl.read_csv(result.stdout.encode()).columns == expected
    result = runner.invoke(app, ["stats", str(tmp_path), "--by", "object", "--by", "configuration", "--format", "json"])
    assert result.exit_code == 0 and '"feasible_mean"' in result.stdout
    out = tmp_path / "s.csv"
    assert runner.invoke(app, ["stats", str(tmp_path), "-o", str(out), "--format", "csv"]).exit_code == 0
    before = out.read_bytes()
    result = runner.invoke(app, ["stats", str(tmp_path), "-o", str(out), "--format", "csv"])
    assert result.exit_code == 2 and result.stderr.count("\n") == 1 and "already exists" in result.stderr
    assert out.read_bytes() == before
    result = runner.invoke(app, ["stats", str(tmp_path / "nowhere")])
    assert result.exit_code == 2 and "no such file or folder" in result.stderr
    # A crashed run (many small chunks, cut in the middle) is counted and flagged.
    crashed = write_grasp_like(
        tmp_path / "x.bin", iterations=300, burn_in=50, object_name="pan", seed=3, flush_interval=0.0
    )
    cut(crashed, tmp_path / "pan_crashed.mcap", 0.5)
    result = runner.invoke(app, ["stats", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "pan_crashed" in result.stdout and "truncated" in result.stdout and "1 truncated recording" in result.stderr


def test_a_real_grasp_run_counts_like_its_raw_messages(tmp_path):
    pytest.importorskip("kamlog.sim.grasp")
    result = run(
        RunConfig(object="pan", iterations=150, burn_in=30, rng_seed=2, initial_history_size=300), tmp_path / "pan.mcap"
    )
    row = run_row(result.path)
    expected = raw_counts(result.path, 30)
    for key, value in expected.items():
        assert row[key] == pytest.approx(value), key
    assert (row["feasible"], row["feasible_sampling"]) == (result.feasible_proposals, result.feasible_sampling)
    label = "MCMC Kameleon [30,np] iterations=150 initial_history_size=300"
    assert (row["object"], row["target"], row["configuration"]) == ("pan", "grasp", label)


def test_a_layout_cell_with_one_value_among_several_seeds_shows_that_value(tmp_path):
    """best ε is null for seeds that found nothing; a cell where one seed found grasps shows its ε."""
    found = write_grasp_like(tmp_path / "a.mcap", iterations=200, burn_in=50, seed=1, feasible_rate=0.2)
    for seed in (2, 3):
        write_grasp_like(tmp_path / f"none{seed}.mcap", iterations=200, burn_in=50, seed=seed, feasible_rate=0.0)
    table = stats_table([tmp_path])
    assert table["best_epsilon"].null_count() == 2
    cell = layout(table, "table2", value="best_epsilon")["plate"].item()
    assert cell == f"{run_row(found)['best_epsilon']:.4g}"

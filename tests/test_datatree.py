"""Runs as ArviZ data: the DataTree round-trips the recorded chains, arviz-stats' summary runs on it, a
long banana run gives R-hat < 1.01, and the export refuses what it cannot represent."""

from __future__ import annotations

import math
import sys

import numpy as np
import orjson
import pytest
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.multichain import run_chains
from kamlog.recording import read
from kamlog.runner import run

pytest.importorskip("arviz_base")
xarray = pytest.importorskip("xarray")

from kamlog.analysis import to_datatree  # noqa: E402
from kamlog.analysis.datatree import POSE, mcmc_summary, pose_variables  # noqa: E402


@pytest.fixture(scope="module")
def grasp_runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trees")
    configs = [
        RunConfig(object="plate", iterations=30, burn_in=10, rng_seed=k, initial_history_size=200) for k in (1, 2)
    ]
    return [run(config, folder / f"r{config.rng_seed}.mcap").path for config in configs]


def test_the_posterior_draws_are_the_recorded_chain_states(grasp_runs):
    tree = to_datatree(grasp_runs)
    posterior, stats = tree["posterior"], tree["sample_stats"]
    assert list(posterior["chain"].values) == ["r1", "r2"]
    assert list(posterior["draw"].values) == list(range(10, 30))  # the sampling phase: j ≥ burn-in
    for c, path in enumerate(grasp_runs):
        rec = read(path)
        acc = rec["/sampler/acceptance"].sort("iteration").filter(rec["/sampler/acceptance"]["iteration"] >= 10)
        states = np.asarray(acc["current"].to_list())
        q = states[:, 3:] / np.linalg.norm(states[:, 3:], axis=1, keepdims=True)
        q[q[:, 0] < 0] *= -1
        expected = np.concatenate([states[:, :3], q], axis=1)
        drawn = np.stack([posterior[name].values[c] for name in POSE], axis=1)
        np.testing.assert_allclose(drawn, expected, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(posterior["log_pi"].values[c], acc["log_density"].fill_null(-math.inf).to_numpy())
        ev = rec["/sim/evaluation"].sort("iteration").filter(rec["/sim/evaluation"]["iteration"] >= 10)
        assert list(stats["reason"].values[c]) == ev["reason"].to_list()
        np.testing.assert_array_equal(stats["feasible"].values[c], ev["feasible"].to_numpy())
        np.testing.assert_array_equal(stats["accepted"].values[c], acc["accepted"].to_numpy())
        temps = rec["/sampler/temperature"].sort("iteration")["temperature"].to_numpy()[10:]
        np.testing.assert_array_equal(stats["temperature"].values[c], temps)
    configs = orjson.loads(tree.attrs["configs"])
    assert [c["rng_seed"] for c in configs] == [1, 2] and "config" in tree.attrs
    # a state's quaternion is the unit one with w ≥ 0 (q and −q are one rotation)
    pose = pose_variables(np.array([[0.1, 0.2, 0.3, -2.0, 0.0, 2.0, 0.0]]))
    assert [pose[k][0] for k in POSE] == pytest.approx([0.1, 0.2, 0.3, 2**-0.5, 0.0, -(2**-0.5), 0.0])
    # the burn-in phase holds the other iterations
    assert list(to_datatree(grasp_runs, phase="burn_in")["posterior"]["draw"].values) == list(range(10))


def test_netcdf_round_trips_and_the_summary_runs(grasp_runs, tmp_path):
    import arviz_stats

    out = tmp_path / "runs.nc"
    result = CliRunner().invoke(app, ["stats", *map(str, grasp_runs), "--format", "netcdf", "-o", str(out)])
    assert result.exit_code == 0, result.output
    back = xarray.open_datatree(out, engine="h5netcdf")
    tree = to_datatree(grasp_runs)
    for group in ("posterior", "sample_stats"):
        for name, variable in tree[group].data_vars.items():
            np.testing.assert_array_equal(back[group][name].values, variable.values)
    assert back.attrs["configs"] == tree.attrs["configs"]
    summary = arviz_stats.summary(back, kind="all", round_to="none")
    assert {"r_hat", "ess_bulk", "ess_tail", "mcse_mean"} <= set(summary.columns)
    assert set(POSE) | {"log_pi"} <= set(summary.index)
    result = CliRunner().invoke(app, ["stats", *map(str, grasp_runs), "--view", "mcmc", "--format", "csv"])
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[0].startswith("object,configuration,variable,r_hat,ess_bulk,ess_tail")
    assert "log_pi" in result.stdout


def test_a_configuration_of_one_run_is_shown_with_a_note_never_refused(grasp_runs, tmp_path):
    """A folder with a one-seed configuration beside others (issue 32): its rows have no R-hat, and a note says why."""
    lone = run(RunConfig(target="banana", iterations=40, burn_in=10, rng_seed=5), tmp_path / "banana.mcap").path
    result = CliRunner().invoke(app, ["stats", *map(str, grasp_runs), str(lone), "--view", "mcmc", "--format", "csv"])
    assert result.exit_code == 0, result.output
    import polars as pl

    table = pl.read_csv(result.stdout.encode())
    banana, plate = table.filter(pl.col("object") == "banana"), table.filter(pl.col("object") == "plate")
    assert set(banana["runs"]) == {1} and banana["r_hat"].null_count() == len(banana) > 0
    assert banana["ess_bulk"].null_count() == 0  # one chain's ESS stands
    assert set(plate["runs"]) == {2} and plate["r_hat"].null_count() == 0
    notes = [line for line in result.stderr.splitlines() if line.startswith("kamlog: note:")]
    assert len(notes) == 1 and "r_hat is null for 1 configuration(s) of one run" in notes[0] and "banana" in notes[0]
    alone = CliRunner().invoke(app, ["stats", str(grasp_runs[0]), "--view", "mcmc"])
    assert alone.exit_code == 0 and "r_hat is null" in alone.stderr, alone.output


def test_the_mcmc_view_shows_r_hat_first_and_takes_columns_and_wide(grasp_runs):
    """At 100 columns R-hat and the ESS are shown (issue 32); --columns and --wide shape the table as elsewhere."""

    def header(*options: str) -> list[str]:
        result = CliRunner(env={"COLUMNS": "100"}).invoke(
            app, ["stats", *map(str, grasp_runs), "--view", "mcmc", *options]
        )
        assert result.exit_code == 0, result.output
        line = next(line for line in result.stdout.splitlines() if "variable" in line)
        return [cell.strip() for cell in line.strip("│ ").split("┆")]

    shown = header()
    order = ["r_hat", "ess_bulk", "ess_tail", "mcse_mean", "mcse_sd", "mean", "sd", "runs", "draws"]
    assert shown[:4] == ["object", "configuration", "variable", "r_hat"] and shown[3:] == order[: len(shown) - 3]
    assert header("--columns", "variable,r_hat") == ["variable", "r_hat"]
    assert set(header("--wide")) >= {"r_hat", "ess_tail", "mcse_mean", "mcse_sd", "mean", "sd", "runs", "draws"}


def test_what_the_export_refuses(grasp_runs, tmp_path, monkeypatch):
    with pytest.raises(KamlogError, match="--phase"):
        to_datatree(grasp_runs, phase="warmup")
    nofile = CliRunner().invoke(app, ["stats", str(grasp_runs[0]), "--format", "netcdf"])
    assert nofile.exit_code == 2 and "give -o FILE" in nofile.stderr
    short = run(
        RunConfig(object="plate", iterations=20, burn_in=10, rng_seed=3, initial_history_size=200), tmp_path / "s.mcap"
    )
    with pytest.warns(UserWarning, match="cut to the shortest, 10 draws"):
        assert to_datatree([*grasp_runs, short.path])["posterior"].sizes["draw"] == 10
    data = bytearray(grasp_runs[0].read_bytes())
    data[len(data) // 3 : len(data) // 3 + 64] = bytes(64)
    (tmp_path / "zeroed.mcap").write_bytes(bytes(data))
    with pytest.raises(KamlogError, match="damaged"):
        to_datatree(tmp_path / "zeroed.mcap")
    monkeypatch.setitem(sys.modules, "arviz_base", None)  # as if the extra were not installed
    with pytest.raises(KamlogError, match=r"pip install 'kamlog\[arviz\]'"):
        to_datatree(grasp_runs)
    hint = CliRunner().invoke(app, ["stats", *map(str, grasp_runs), "--view", "mcmc"])
    assert hint.exit_code == 2 and len(hint.stderr.strip().splitlines()) == 1 and "kamlog[arviz]" in hint.stderr


@pytest.mark.slow
def test_four_banana_runs_without_annealing_agree(tmp_path):
    """Four Kameleon chains on the analytic banana at T = 1 throughout (t0 = tn = 1, so the target
    never changes): R-hat of log π and of every coordinate below 1.01.

    The recipe is Sejdinovic et al.'s for this target (their kameleon-mcmc script
    ``banana_8_big_local_KameleonWindowLearnScale.py``): γ = 0.2, σ = 10 fixed, z adapted during the
    first half of the chain. The length follows from R-hat's resolution, not from this test. A first
    attempt, 400 000 iterations chosen on development seeds (100–103), gave R-hat 1.012 on fresh
    seeds (``--chains 4`` of 2026) with a bulk ESS of 587 on x₀ over 800 000 draws. Over every run
    measured (docs/exports.md) R-hat − 1 stayed below 9 / ESS, so R-hat − 1 ≤ 0.005 needs ESS ≥ 1800,
    which at that rate is 615 000 draws per chain: 1 230 000 iterations, half of them adapting, on
    new seeds (``--chains 4`` of 2027). Run once so: R-hat 1.0009 (x₀), bulk ESS 2351; 16 minutes
    on 2 cores."""
    config = RunConfig(
        target="banana",
        iterations=1_230_000,
        burn_in=615_000,
        t0=1.0,
        tn=1.0,
        gamma=0.2,
        kernel_width=10.0,
        rng_seed=2027,
    )
    outcomes = run_chains(config, 4, out=tmp_path / "banana.mcap", workers=2)
    assert [o.status for o in outcomes] == ["completed"] * 4, [o.error for o in outcomes]
    summary = mcmc_summary([o.path for o in outcomes])
    assert summary["runs"].to_list() == [4] * len(summary)
    assert summary["r_hat"].max() < 1.01, summary.select("variable", "r_hat", "ess_bulk")

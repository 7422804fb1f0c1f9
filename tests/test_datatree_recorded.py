"""The ArviZ export against the recording, run by run and draw by draw, on hand-made grasp recordings and
short analytic runs; ``--view mcmc``'s groups."""

from __future__ import annotations

import math

import numpy as np
import pytest
from grasp_like import write_grasp_like

from kamlog.config import RunConfig
from kamlog.recording import read
from kamlog.runner import run

pytest.importorskip("arviz_base")
pytest.importorskip("xarray")

from kamlog.analysis import to_datatree
from kamlog.analysis.datatree import POSE, mcmc_summary


def recorded(path, first: int, draws: int) -> dict[str, np.ndarray]:
    """A run's acceptance, evaluation and temperature columns for iterations first .. first + draws - 1."""
    rec = read(path)

    def rows(topic):
        table = rec[topic].sort("iteration")
        return table.filter((table["iteration"] >= first) & (table["iteration"] < first + draws))

    acc, ev, temps = rows("/sampler/acceptance"), rows("/sim/evaluation"), rows("/sampler/temperature")
    assert acc["iteration"].to_list() == list(range(first, first + draws))
    return {
        "states": np.asarray(acc["current"].to_list(), float),
        "log_pi": acc["log_density"].fill_null(-math.inf).to_numpy(),
        "log_alpha": acc["log_alpha"].to_numpy(),
        "accepted": acc["accepted"].to_numpy(),
        "epsilon": ev["epsilon"].to_numpy(),
        "feasible": ev["feasible"].to_numpy(),
        "reason": np.asarray(ev["reason"].to_list()),
        "temperature": temps["temperature"].to_numpy(),
    }


def test_a_grasp_export_is_the_recording_draw_by_draw(tmp_path):
    """Every draw of each chain holds its own run's log α, ε, feasibility, reason, temperature, log π and
    pose at that iteration, the runs cut to the shortest from the start of the sampling phase.

    Guards against a wrong column (log α from ``u``, ε from mu'), a join that loses the iteration order,
    the chains' order swapped, and a cut that keeps the last draws instead of the first."""
    paths = [
        write_grasp_like(tmp_path / "a.mcap", iterations=70, burn_in=10, seed=1, feasible_rate=0.5),
        write_grasp_like(tmp_path / "b.mcap", iterations=60, burn_in=10, seed=2, feasible_rate=0.5),
    ]
    with pytest.warns(UserWarning, match="cut to the shortest, 50 draws"):
        tree = to_datatree(paths)
    posterior, stats = tree["posterior"], tree["sample_stats"]
    assert list(posterior["chain"].values) == ["a", "b"]
    assert list(posterior["draw"].values) == list(range(10, 60))
    for c, path in enumerate(paths):
        want = recorded(path, 10, 50)
        assert np.any(want["epsilon"] > 0) and np.any(want["accepted"]) and not np.all(want["accepted"])
        for name in ("log_alpha", "epsilon", "accepted", "feasible", "reason", "temperature"):
            np.testing.assert_array_equal(stats[name].values[c], want[name], err_msg=name)
        np.testing.assert_array_equal(posterior["log_pi"].values[c], want["log_pi"])
        position = np.stack([posterior[name].values[c] for name in POSE[:3]], axis=1)
        np.testing.assert_array_equal(position, want["states"][:, :3])
        q = want["states"][:, 3:] / np.linalg.norm(want["states"][:, 3:], axis=1, keepdims=True)
        q[q[:, 0] < 0] *= -1
        drawn = np.stack([posterior[name].values[c] for name in POSE[3:]], axis=1)
        np.testing.assert_allclose(drawn, q, rtol=0, atol=1e-15)


@pytest.fixture(scope="module")
def gaussian_runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("analytic")
    configs = [
        RunConfig(target="gaussian", iterations=60, burn_in=20, rng_seed=k, n_subsample=10, initial_history_size=50)
        for k in (1, 2)
    ]
    return [run(config, folder / f"g{config.rng_seed}.mcap").path for config in configs]


def test_an_analytic_export_holds_every_coordinate(gaussian_runs):
    """An analytic target's state is ``x`` with all its coordinates (7 here), each the recorded one.

    Guards against an analytic state cut to fewer coordinates (as the pose's first three), or reshaped so
    that coordinates and draws mix."""
    tree = to_datatree(gaussian_runs)
    x = tree["posterior"]["x"]
    assert x.dims == ("chain", "draw", "x_dim") and x.shape == (2, 40, 7)
    assert set(tree["posterior"].data_vars) == {"x", "log_pi"}
    for c, path in enumerate(gaussian_runs):
        want = recorded(path, 20, 40)
        assert want["states"].shape == (40, 7)
        np.testing.assert_array_equal(x.values[c], want["states"])
        np.testing.assert_array_equal(tree["sample_stats"]["log_alpha"].values[c], want["log_alpha"])
        np.testing.assert_array_equal(tree["posterior"]["log_pi"].values[c], want["log_pi"])
    all_phases = to_datatree(gaussian_runs, phase="all")["posterior"]["x"]
    np.testing.assert_array_equal(all_phases.values[0], recorded(gaussian_runs[0], 0, 60)["states"])


def test_the_mcmc_view_never_groups_runs_of_different_configurations(tmp_path):
    """``--view mcmc``'s R-hat compares only runs whose configs are equal up to the seed: runs from two
    different prior recordings share their label but are two groups, and a
    changed γ is a third; each group's figures are those of its own two runs.

    Guards against grouping by the label alone (or by a config key that leaves out the prior), which
    merges runs of different targets into one R-hat."""
    paths = {}
    for group, options in (("a", {"prior": "a.mcap"}), ("b", {"prior": "b.mcap"}), ("g", {"gamma": 0.2})):
        for k in (1, 2):
            seed = 10 * len(paths) + k
            paths[f"{group}{k}"] = write_grasp_like(
                tmp_path / f"{group}{k}.mcap", iterations=40, burn_in=10, seed=seed, options=options
            )
    summary = mcmc_summary(list(paths.values()))
    log_pi = summary.filter(summary["variable"] == "log_pi")
    assert log_pi["runs"].to_list() == [2, 2, 2]
    labels = log_pi["configuration"].to_list()
    assert labels[0] == labels[1] and "gamma=0.2" in labels[2] and "gamma" not in labels[0], labels
    for row, group in zip(log_pi.iter_rows(named=True), "abg", strict=True):
        alone = mcmc_summary([paths[f"{group}1"], paths[f"{group}2"]])
        assert row == alone.filter(alone["variable"] == "log_pi").row(0, named=True)

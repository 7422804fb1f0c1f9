"""What `kamlog grasps` picks, on hand-made recordings whose poses and ε are chosen: the order over runs,
each cluster's representative, ``--top``, ``--min-epsilon`` and a seed file of several objects."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from grasp_like import _topics, write_grasp_like
from typer.testing import CliRunner

from kamlog.analysis.grasps import grasps
from kamlog.cli import app
from kamlog.recording import Writer, iter_messages

IDENTITY = [1.0, 0.0, 0.0, 0.0]


def write_evaluations(path, evaluations, object_name="plate"):
    """A run recording whose iteration j proposed ``evaluations[j]``'s position (identity orientation)
    and evaluated it to its ε, feasible or not (an infeasible evaluation keeps its ε, as a dropped hold
    does): the other channels are those of a grasp-like run."""
    source = write_grasp_like(
        path.with_suffix(".source.mcap"),
        iterations=len(evaluations),
        burn_in=1,
        object_name=object_name,
        feasible_rate=1.0,
        seed=len(evaluations),
    )
    with Writer(path, topics=_topics()) as writer:
        for topic, payload, log_time in iter_messages(source):
            if "iteration" in payload and topic in ("/sampler/proposal", "/sim/evaluation"):
                position, epsilon, feasible = evaluations[payload["iteration"]]
                if topic == "/sampler/proposal":
                    payload = {**payload, "proposed_pose": [*position, *IDENTITY]}
                else:
                    payload = {
                        **payload,
                        "feasible": feasible,
                        "reason": "feasible" if feasible else "dropped",
                        "epsilon": epsilon,
                        "log_density": math.log(epsilon),
                    }
            writer.write(topic, payload, log_time_ns=log_time)
    path.with_suffix(".source.mcap").unlink()
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Run ``a``: a cluster whose first member (ε 0.05) is not its best (ε 0.30, 4 mm away), a grasp of
    ε 0.10 and an infeasible evaluation of ε 0.50; run ``b``: grasps of ε 0.20 and 0.05."""
    folder = tmp_path_factory.mktemp("picks")
    a = write_evaluations(
        folder / "a.mcap",
        [
            ((0.10, 0.0, 0.05), 0.05, True),
            ((0.00, 0.1, 0.05), 0.50, False),
            ((0.104, 0.0, 0.05), 0.30, True),
            ((-0.10, 0.0, 0.05), 0.10, True),
        ],
    )
    b = write_evaluations(
        folder / "b.mcap", [((0.0, -0.1, 0.05), 0.05, True), ((0.0, 0.1, 0.02), 0.20, True)], object_name="pan"
    )
    return a, b


def picks(table: pl.DataFrame) -> list[tuple]:
    return list(table.select("run", "cluster", "iteration", "size", "epsilon", "x").iter_rows())


def test_the_best_member_represents_its_cluster_and_the_best_grasps_come_first(runs):
    """The listing over both runs is ordered by ε alone, each cluster shown at its best member.

    Guards against a cluster represented by its first member (a's iteration 0, ε 0.05), a listing
    sorted by run before ε or not at all, ascending ε, and an infeasible evaluation listed."""
    assert picks(grasps(runs)) == [
        ("a", 0, 2, 2, 0.30, 0.104),
        ("b", 0, 1, 1, 0.20, 0.0),
        ("a", 1, 3, 1, 0.10, -0.10),
        ("b", 1, 0, 1, 0.05, 0.0),
    ]
    assert grasps(runs)["first_iteration"].to_list() == [0, 1, 3, 0]


def test_top_and_min_epsilon_pick_over_all_runs(runs):
    """``--top 2`` keeps the two best over both runs; ``--min-epsilon 0.1`` keeps ε ≥ 0.1, 0.1 itself
    included.

    Guards against ``--top`` taking the first rows of the first run, ``--min-epsilon`` as ε > bound,
    and either option ignored."""
    assert picks(grasps(runs, top=2)) == picks(grasps(runs))[:2]
    assert [row[4] for row in picks(grasps(runs, min_epsilon=0.1))] == [0.30, 0.20, 0.10]
    assert [row[4] for row in picks(grasps(runs, top=3, min_epsilon=0.15))] == [0.30, 0.20]
    options = ["--top", "3", "--min-epsilon", "0.1", "--format", "csv"]
    result = CliRunner().invoke(app, ["grasps", *map(str, runs), *options])
    assert result.exit_code == 0, result.output
    listed = pl.read_csv(result.stdout.encode())
    assert listed.select("run", "iteration", "epsilon").rows() == [("a", 2, 0.30), ("b", 1, 0.20), ("a", 3, 0.10)]


def test_a_seed_file_of_several_objects_is_refused(runs, tmp_path):
    """A seed holds the grasps of one object: runs of plate and pan are refused in one line, and no file
    is written; ``--top 1`` or ``--object pan`` keeps one object's grasps, which are written.

    Guards against a seed of the first object's name holding another object's poses."""
    seed = tmp_path / "grasps.seed.mcap"
    result = CliRunner().invoke(app, ["grasps", *map(str, runs), "--seed-out", str(seed)])
    assert result.exit_code == 2
    assert result.stderr.strip() == (
        "kamlog: error: --seed-out: the 4 grasps listed are of 2 objects (plate, pan) and a seed holds one "
        "object's; pick one with --object (e.g. --object plate)"
    )
    assert not seed.exists()
    from kamlog.seeds import read_seed

    for options, states in (
        (["--top", "1"], [[0.104, 0.0, 0.05, *IDENTITY]]),
        (["--object", "pan"], [[0.0, 0.1, 0.02, *IDENTITY], [0.0, -0.1, 0.05, *IDENTITY]]),
    ):
        result = CliRunner().invoke(app, ["grasps", *map(str, runs), *options, "--seed-out", str(seed), "--force"])
        assert result.exit_code == 0, result.output
        written = read_seed(seed)
        assert written.object == ("plate" if options[0] == "--top" else "pan")
        np.testing.assert_allclose(written.states, states)

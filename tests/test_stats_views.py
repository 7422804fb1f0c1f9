"""`kamlog stats`: feasible counts under each hold rule, and the reasons / rim views on real grasp runs.

The views are checked on short real runs (MuJoCo SDH on plate, 150 iterations each: a Kameleon run
with a burn-in, whose proposals mostly leave the reach box, and an RW run, which accepts about half
of its proposals) against figures computed here from the raw messages with plain Python and numpy.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import polars as pl
import pytest
from grasp_like import write_grasp_like
from typer.testing import CliRunner

from kamlog.analysis import breakdown
from kamlog.analysis.run_rows import RULE_COUNTS, run_row, stats_table
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import Writer, iter_messages, load_schemas
from kamlog.runner import run

BURN_IN = 50


@pytest.fixture(scope="module")
def grasp_runs(tmp_path_factory):
    """Two real 150-iteration plate runs: Kameleon (burn-in 50) and RW."""
    folder = tmp_path_factory.mktemp("views")
    kameleon = run(
        RunConfig(object="plate", sampler="kameleon", iterations=150, burn_in=BURN_IN, rng_seed=1),
        folder / "kameleon.mcap",
    ).path
    rw = run(RunConfig(object="plate", sampler="rw", iterations=150, burn_in=0, rng_seed=2), folder / "rw.mcap").path
    return folder, {"kameleon": kameleon, "rw": rw}


def raw(path):
    """(burn_in, evaluations by iteration, decisions by iteration, proposals by iteration, rim points)."""
    evaluations, decisions, proposals, rims, burn_in = {}, {}, {}, None, None
    for topic, payload, _ in iter_messages(path):
        if topic == "/sim/evaluation":
            evaluations[payload["iteration"]] = payload
        elif topic == "/sampler/acceptance":
            decisions[payload["iteration"]] = payload
        elif topic == "/sampler/proposal":
            proposals[payload["iteration"]] = payload
        elif topic == "/object/model":
            rims = np.asarray(payload["rim_points"], float)
        elif topic == "/run/config":
            burn_in = payload["config"]["burn_in"]
    return burn_in, evaluations, decisions, proposals, rims


def nearest(rims, position):
    return float(np.sqrt(((rims - np.asarray(position[:3])) ** 2).sum(axis=1)).min())


# --------------------------------------------------------------------------------------------------
# Feasible counts under each rule
# --------------------------------------------------------------------------------------------------


def write_outcomes(path, outcomes, burn_in):
    """A minimal run recording whose evaluations carry the given (lift_outcome, strict_outcome) pairs."""
    topics = [t for t in load_schemas() if t != "/seed/history"]
    config = {
        "target": "grasp",
        "object": "plate",
        "sampler": "kameleon",
        "iterations": len(outcomes),
        "burn_in": burn_in,
        "prior": "random",
        "rng_seed": 0,
        "hold_profile": "lift",
        "feasible_outcomes": "success",
        "mu": 0.7,
        "mass_scale": 1.0,
        "rim_angle": "to_rim",
        "contact_model": "soft",
        "np_history": "walk",
    }
    with Writer(path, topics=topics) as w:
        w.write(
            "/run/config",
            {
                "kamlog_version": "0",
                "config": config,
                "seed_entropy": "0",
                "object": {"name": "plate"},
                "prior": {"kind": "random"},
                "started_at": "2026-01-01T00:00:00+00:00",
            },
        )
        for j, (lift, strict) in enumerate(outcomes):
            feasible = lift == "success"
            w.write(
                "/sim/evaluation",
                {
                    "iteration": j,
                    "feasible": feasible,
                    "reason": "feasible" if feasible else (lift or "collision"),
                    "epsilon": 0.05 if lift else 0.0,
                    "mu_prime": None,
                    "rim_distance": 0.01,
                    "rim_angle": 1.0,
                    "log_density": math.log(0.05),
                    "joint_angles": [],
                    "sim_steps": 0,
                    "hold_displacement": None,
                    "hold_rotation": None,
                    "eval_seconds": 0.0,
                    "lift_outcome": lift,
                    "lift_slip": None,
                    "lift_rotation": None,
                    "strict_outcome": strict,
                },
                sequence=j,
            )
            w.write(
                "/sampler/acceptance",
                {
                    "iteration": j,
                    "log_alpha": 0.0,
                    "u": 0.5,
                    "accepted": False,
                    "current": [0.0] * 7,
                    "log_density": math.log(0.01),
                },
                sequence=j,
            )
        w.write(
            "/run/summary",
            {
                "status": "completed",
                "iterations_completed": len(outcomes),
                "feasible_proposals": 0,
                "feasible_sampling": 0,
                "accepted": 0,
                "best_epsilon": 0.0,
                "wall_seconds": 1.0,
                "error": None,
            },
        )
    return path


def test_rule_counts_on_designed_outcomes(tmp_path):
    outcomes = [
        ("success", "held"),
        ("slipped", "held"),
        ("slipped", "dropped"),
        ("dropped", "dropped"),
        (None, None),
        ("success", "dropped"),
        ("success", "held"),
        ("slipped", None),
        (None, None),
        ("dropped", "held"),
    ]
    row = run_row(write_outcomes(tmp_path / "designed.mcap", outcomes, burn_in=4))
    # by hand: held at 0, 1, 6, 9; success at 0, 5, 6; success or slipped at 0, 1, 2, 5, 6, 7; sampling is j ≥ 4
    assert (row["feasible_strict"], row["feasible_strict_sampling"]) == (4, 2)
    assert (row["feasible_lift_success"], row["feasible_lift_success_sampling"]) == (3, 2)
    assert (row["feasible_lift_any"], row["feasible_lift_any_sampling"]) == (6, 3)
    assert row["feasible"] == 3  # the run's own rule (here: success only) is what it recorded
    assert (
        row["hold_profile"],
        row["feasible_outcomes"],
        row["rim_angle"],
        row["contact_model"],
        row["np_history"],
        row["mu"],
        row["mass_scale"],
    ) == ("lift", "success", "to_rim", "soft", "walk", 0.7, 1.0)


def test_rule_counts_are_null_for_recordings_without_the_fields(tmp_path):
    old = write_grasp_like(tmp_path / "old.mcap", iterations=200, burn_in=50, seed=3)
    table = stats_table([old])
    assert all(table[c][0] is None for c in RULE_COUNTS)
    assert table["feasible"][0] > 0 and table["hold_profile"][0] is None and table["mu"][0] is None


def test_rule_counts_on_real_runs_equal_the_raw_outcomes(grasp_runs):
    _, paths = grasp_runs
    for path in paths.values():
        _, evaluations, *_ = raw(path)
        row = run_row(path)
        lift = Counter(e["lift_outcome"] for e in evaluations.values())
        strict = Counter(e["strict_outcome"] for e in evaluations.values())
        assert row["feasible_strict"] == strict["held"]  # fields present: a number (0 is fine), not null
        assert row["feasible_lift_success"] == lift["success"]
        assert row["feasible_lift_any"] == lift["success"] + lift["slipped"]
        assert row["hold_profile"] == RunConfig().hold_profile


# --------------------------------------------------------------------------------------------------
# The reasons and rim views
# --------------------------------------------------------------------------------------------------


def test_reasons_table_counts_every_proposal_per_phase(grasp_runs):
    folder, paths = grasp_runs
    table = breakdown.reasons_table([folder])
    assert set(table["run"]) == set(paths)
    for name, path in paths.items():
        burn_in, evaluations, *_ = raw(path)
        expected = Counter(("burn_in" if j < burn_in else "sampling", e["reason"]) for j, e in evaluations.items())
        part = table.filter(pl.col("run") == name)
        assert {(p, r): c for p, r, c in part.select("phase", "reason", "count").iter_rows()} == dict(expected)
        for phase in set(part["phase"]):
            shares = part.filter(pl.col("phase") == phase)
            assert shares["share"].sum() == pytest.approx(1.0)
            assert shares["count"].to_list() == sorted(shares["count"].to_list(), reverse=True)
    assert table.filter(pl.col("run") == "rw")["phase"].unique().to_list() == ["sampling"]  # RW: no burn-in
    # Grouped by object: the two runs' counts add up.
    grouped = breakdown.reasons_table([folder], by="object")
    assert grouped["runs"].unique().to_list() == [2] and grouped["count"].sum() == table["count"].sum()
    phase_order = grouped["phase"].to_list()
    assert phase_order == sorted(phase_order, key=breakdown.PHASES.index)


def test_rim_table_quantiles_equal_numpy_on_the_raw_poses(grasp_runs):
    folder, paths = grasp_runs
    table = breakdown.rim_table([folder])
    for name, path in paths.items():
        burn_in, evaluations, decisions, proposals, rims = raw(path)
        # The recomputed d agrees with the simulator's own rim_distance wherever it recorded one.
        recorded = [
            (e["rim_distance"], nearest(rims, proposals[j]["proposed"]))
            for j, e in evaluations.items()
            if e["rim_distance"] is not None
        ]
        assert recorded and all(abs(a - b) < 1e-9 for a, b in recorded)
        for phase in ("burn_in", "sampling"):
            iterations = [j for j in evaluations if (j < burn_in) == (phase == "burn_in")]
            if not iterations:
                assert table.filter((pl.col("run") == name) & (pl.col("phase") == phase)).is_empty()
                continue
            sets = {
                "proposal": [nearest(rims, proposals[j]["proposed"]) for j in iterations],
                "accepted": [nearest(rims, proposals[j]["proposed"]) for j in iterations if decisions[j]["accepted"]],
                "state": [nearest(rims, decisions[j]["current"]) for j in iterations],
            }
            for kind, values in sets.items():
                row = table.filter((pl.col("run") == name) & (pl.col("phase") == phase) & (pl.col("kind") == kind)).row(
                    0, named=True
                )
                assert row["n"] == len(values), (name, phase, kind)
                for q in breakdown.QUANTILES:
                    if values:
                        assert row[f"q{q}_cm"] == pytest.approx(100 * np.percentile(values, q)), (name, phase, kind, q)
                    else:
                        assert row[f"q{q}_cm"] is None
    rw_accepted = table.filter((pl.col("run") == "rw") & (pl.col("kind") == "accepted"))["n"][0]
    assert rw_accepted > 0  # the RW run moves, so the accepted and state sets differ from the start pose


def test_views_on_the_command_line_with_figures(grasp_runs, tmp_path):
    folder, _ = grasp_runs
    cli = CliRunner()
    for view, api in (("reasons", breakdown.reasons_table), ("rim", breakdown.rim_table)):
        png = tmp_path / f"{view}.png"
        result = cli.invoke(
            app, ["stats", str(folder), "--view", view, "--by", "object", "--format", "csv", "--figure", str(png)]
        )
        assert result.exit_code == 0, result.output
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        shown = pl.read_csv(result.stdout.encode())
        assert shown.height == api([folder], by="object").height
        text = cli.invoke(app, ["stats", str(folder), "--view", view])
        assert text.exit_code == 0 and "sampling" in text.stdout and "path" not in text.stdout.splitlines()[1]
        again = cli.invoke(app, ["stats", str(folder), "--view", view, "--figure", str(png)])
        assert again.exit_code == 2 and "already exists" in again.stderr and again.stderr.count("\n") == 1
    bad = cli.invoke(app, ["stats", str(folder), "--figure", str(tmp_path / "x.png")])
    assert bad.exit_code == 2 and "--view" in bad.stderr and not (tmp_path / "x.png").exists()
    with pytest.raises(KamlogError, match="--by"):
        breakdown.reasons_table([folder], by="no_such_column")


def test_the_views_say_when_a_recording_is_truncated_or_damaged(tmp_path):
    from mcap.reader import make_reader

    source = run(RunConfig(object="plate", sampler="rw", iterations=2000, burn_in=0, rng_seed=5), tmp_path / "rw.mcap")
    data = source.path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) * 3 // 4])  # no footer: truncated
    with open(source.path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3, "a run of several chunks"
    middle = chunks[len(chunks) // 2]
    start = middle.chunk_start_offset + middle.chunk_length // 2  # inside a middle chunk: the file is damaged
    damaged = bytearray(data)
    damaged[start : start + 40] = bytes(40)
    (tmp_path / "zeroed.mcap").write_bytes(bytes(damaged))
    cli = CliRunner()
    for name, note in (
        ("cut.mcap", "kamlog: note: 1 truncated recording(s) counted up to their last complete chunk"),
        ("zeroed.mcap", "kamlog: note: 1 damaged recording(s) counted from their intact chunks only"),
    ):
        for view in ("runs", "reasons", "rim"):
            result = cli.invoke(app, ["stats", str(tmp_path / name), "--view", view])
            assert result.exit_code == 0, result.output
            assert note in result.stderr, (name, view, result.stderr)

"""`kamlog grasps`: distinct feasible grasps that re-evaluate to what is listed, the seed file they make,
the clustering on constructed poses, and the same damaged-input rules as `kamlog stats`."""

from __future__ import annotations

import math

import numpy as np
import orjson
import polars as pl
import pytest
from grasp_like import cut, write_grasp_like
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from kamlog.analysis.grasps import Tolerance, cluster, distinct_count, grasps
from kamlog.analysis.run_rows import run_row, stats_table
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import read
from kamlog.runner import make_target, run
from kamlog.seeds import Seed, read_seed, write_seed

# The designed plate-lip pinch of tests/test_grasp.py (feasible, and robust to 1 mm / 1° perturbations).
PLATE_LIP_CENTRIC = np.array((-0.1644, -0.0016, 0.0276, 0.576, -0.0051, 0.8174, -0.0072))


@pytest.fixture(scope="module")
def fixture_run(tmp_path_factory):
    """A short real run around a designed grasp: an RW chain with millimetre steps, started from a
    seed of perturbed copies of the plate-lip pinch, so that most proposals are feasible."""
    folder = tmp_path_factory.mktemp("grasps")
    rng = np.random.default_rng(0)
    states = PLATE_LIP_CENTRIC + np.concatenate([rng.normal(0, 0.002, (30, 3)), rng.normal(0, 0.01, (30, 4))], axis=1)
    seed = Seed(
        kind="chain",
        states=states,
        source_path="designed",
        source_run="designed",
        source_config={},
        object="plate",
        sampler="designed",
        burn_in=0,
        iterations=len(states),
        kernel_width=None,
        nu2=None,
        status="completed",
    )
    write_seed(seed, folder / "designed.seed.mcap")
    config = RunConfig(
        object="plate",
        prior=str(folder / "designed.seed.mcap"),
        sampler="rw",
        iterations=40,
        burn_in=0,
        rng_seed=3,
        rw_position_variance=4e-6,
        rw_kappa=20000,
    )
    return run(config, folder / "run.mcap").path


def test_listed_grasps_re_evaluate_to_the_listed_epsilon_and_outcome(fixture_run):
    # a fine tolerance lists many grasps, each of which must be exactly what the run evaluated
    listed = grasps(fixture_run, tolerance=Tolerance(0.002, 2.0))
    assert len(listed) >= 3, "the fixture run should give several grasps"
    config = RunConfig.from_dict(orjson.loads(read(fixture_run)["/run/config"]["config"][0]))
    # Each grasp lists the proposal g it was executed from: the run's configuration (its approach
    # included) evaluates g to exactly the listed grasp.
    evaluator, _ = make_target(config, overlap_quality=False)
    assert set(listed["pose_source"]) == {"executed"}  # the run's default approach moved every grasp
    for row in listed.iter_rows(named=True):
        pose = np.array([row[k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz")])
        ev = evaluator.evaluate(np.array(orjson.loads(row["proposed_pose"])))
        np.testing.assert_allclose(ev.executed_pose, pose, rtol=0, atol=1e-12)
        assert ev.feasible, row["iteration"]
        rel = 1e-9
        assert ev.epsilon == pytest.approx(row["epsilon"], rel=rel), row["iteration"]
        assert ev.lift_outcome == row["lift_outcome"]
        assert ev.lift_slip == pytest.approx(row["lift_slip"], rel=max(rel, 1e-6), abs=1e-6)
        # the matrices are the same poses; the palm is 15 cm behind the grasp frame
        grasp, palm = np.array(orjson.loads(row["grasp_matrix"])), np.array(orjson.loads(row["palm_matrix"]))
        np.testing.assert_allclose(grasp[:3, 3], pose[:3])
        np.testing.assert_allclose(grasp[:3, :3], Rotation.from_quat(pose[3:], scalar_first=True).as_matrix())
        np.testing.assert_allclose(palm[:3, 3], pose[:3] - 0.15 * grasp[:3, 2])
        np.testing.assert_allclose([row["palm_x"], row["palm_y"], row["palm_z"]], palm[:3, 3])
        assert set(row["fingers"].split(",")) <= {"thumb", "finger_1", "finger_2"} and len(row["fingers"]) > 0
        np.testing.assert_allclose(row["joint_knuckle"], ev.joint_angles[0], rtol=rel)
        np.testing.assert_allclose(row["joint_thumb_3"], ev.joint_angles[7], rtol=rel)
    # the members of each cluster are found in the run, and ε is listed best first
    assert listed["epsilon"].to_list() == sorted(listed["epsilon"].to_list(), reverse=True)
    evaluations = read(fixture_run)["/sim/evaluation"]
    assert int(listed["size"].sum()) == int(evaluations["feasible"].sum())
    assert (listed["first_iteration"] <= listed["iteration"]).all()


def test_the_distinct_count_of_stats_is_the_listing_length(fixture_run):
    row = run_row(fixture_run)
    assert row["distinct_feasible"] == len(grasps(fixture_run)) >= 1
    assert row["distinct_tolerance"] == "1 cm, 10°"
    assert row["distinct_feasible"] < row["feasible"]  # the chain's millimetre steps repeat grasps


def test_the_seed_file_starts_a_transfer_run(fixture_run, tmp_path):
    cli = CliRunner()
    seed_path = tmp_path / "grasps.seed.mcap"
    result = cli.invoke(app, ["grasps", str(fixture_run), "--top", "5", "--seed-out", str(seed_path)])
    assert result.exit_code == 0, result.output
    assert "clustered at 1 cm, 10°" in result.stdout
    listed = grasps(fixture_run, top=5)
    seed = read_seed(seed_path)
    assert seed.kind == "chain" and seed.object == "plate"
    np.testing.assert_allclose(seed.states, listed.select("x", "y", "z", "qw", "qx", "qy", "qz").to_numpy())
    out = tmp_path / "transfer.mcap"
    result = cli.invoke(
        app,
        ["run", "--object", "plate_large", "--seed-file", str(seed_path), "--iterations", "4", "--burn-in", "2",
         "--rng-seed", "1", "-q", "-o", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    row = run_row(out)
    assert row["status"] == "completed" and row["prior_kind"] == "c"
    initial = read(out)["/chain/initial"].row(0, named=True)
    np.testing.assert_allclose(initial["states"], seed.states)


def _turned(pose: np.ndarray, degrees: float, axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    q = Rotation.from_quat(pose[3:], scalar_first=True)
    turned = (Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis)) * q).as_quat(scalar_first=True)
    return np.concatenate([pose[:3], turned])


def _moved(pose: np.ndarray, dx: float) -> np.ndarray:
    return pose + np.array([dx, 0, 0, 0, 0, 0, 0])


def test_the_distinct_count_on_constructed_poses():
    base = np.array([0.1, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0])
    shifted = _moved(base, 0.005)  # 5 mm: the same grasp
    flipped = np.concatenate([base[:3], -_turned(base, 5.0)[3:]])  # −q of a 5° turn: the same grasp
    far = _moved(base, 0.03)  # 3 cm: another grasp
    turned = _turned(base, 30.0, axis=(1.0, 0.0, 0.0))  # 30°: another grasp
    poses = np.stack([base, shifted, flipped, far, turned])
    epsilon = np.array([0.05, 0.04, 0.03, 0.02, 0.01])
    assert cluster(poses, epsilon).tolist() == [0, 0, 0, 1, 2]
    assert distinct_count(poses, epsilon) == 3
    # an unnormalised quaternion is the same rotation
    assert distinct_count(np.stack([base, base * [1, 1, 1, 3, 3, 3, 3]]), np.array([0.1, 0.2])) == 1
    # the tolerance decides: 4 mm apart is one grasp at 1 cm, two at 2 mm; 20° is one at 25°
    assert distinct_count(np.stack([base, _moved(base, 0.004)]), np.array([1, 2])) == 1
    assert distinct_count(np.stack([base, _moved(base, 0.004)]), np.array([1, 2]), Tolerance(0.002)) == 2
    assert distinct_count(np.stack([base, _turned(base, 20.0)]), np.array([1, 2]), Tolerance(angle=25.0)) == 1
    assert distinct_count(np.stack([base, _turned(base, 20.0)]), np.array([1, 2])) == 2
    # a row of poses 8 mm apart does not chain into one grasp: each cluster stays within 1 cm of its leader
    row = np.stack([_moved(base, 0.008 * i) for i in range(4)])
    assert cluster(row, np.array([0.4, 0.3, 0.2, 0.1])).tolist() == [0, 0, 1, 1]
    # the best pose leads: the same poses ranked the other way round cluster around the last one
    assert cluster(row, np.array([0.1, 0.2, 0.3, 0.4])).tolist() == [1, 1, 0, 0]
    assert distinct_count(np.zeros((0, 7)), np.zeros(0)) == 0


def test_bad_tolerances_and_options_are_user_errors(fixture_run):
    with pytest.raises(KamlogError, match="position-tolerance"):
        Tolerance(-0.01)
    with pytest.raises(KamlogError, match="angle-tolerance"):
        Tolerance(angle=math.nan)
    with pytest.raises(KamlogError, match="--top"):
        grasps(fixture_run, top=0)
    assert len(grasps(fixture_run, min_epsilon=1.0)) == 0
    result = CliRunner().invoke(app, ["grasps", str(fixture_run), "--min-epsilon", "1", "--seed-out", "x.mcap"])
    assert result.exit_code == 2 and "no feasible grasp to write" in result.stderr


@pytest.mark.parametrize("fmt", ["csv", "json", "parquet"])
def test_formats_hold_every_column(fixture_run, tmp_path, fmt):
    out = tmp_path / f"g.{fmt}"
    result = CliRunner().invoke(app, ["grasps", str(fixture_run), "--format", fmt, "-o", str(out)])
    assert result.exit_code == 0, result.output
    listed = grasps(fixture_run)
    back = {"csv": pl.read_csv, "json": pl.read_json, "parquet": pl.read_parquet}[fmt](out)
    assert sorted(back.columns) == sorted(listed.columns) and len(back) == len(listed)
    assert back["epsilon"].to_list() == pytest.approx(listed["epsilon"].to_list())


def test_truncated_damaged_and_foreign_inputs_behave_as_in_stats(tmp_path):
    full = write_grasp_like(tmp_path / "full.mcap", iterations=4000, burn_in=500, seed=4)
    truncated = cut(full, tmp_path / "cut.mcap", 0.6)
    listed = grasps(truncated)
    assert 0 < len(listed) < len(grasps(full))
    assert len(listed) == run_row(truncated)["distinct_feasible"]
    assert stats_table([tmp_path])["distinct_feasible"].to_list() == [
        len(grasps(truncated)),
        len(grasps(full)),
    ]
    from mcap.reader import make_reader

    data = full.read_bytes()
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]
    start = middle.chunk_start_offset + middle.chunk_length // 2
    damaged = bytearray(data)
    damaged[start : start + 40] = bytes(40)
    (tmp_path / "zeroed.mcap").write_bytes(bytes(damaged))
    with pytest.warns(UserWarning, match="zeroed.mcap: damaged.*listed from its intact chunks only"):
        assert 0 < len(grasps(tmp_path / "zeroed.mcap")) <= len(grasps(full))
    (tmp_path / "notes.mcap").write_text("not a recording")
    with pytest.raises(KamlogError, match=r"notes.mcap: not an MCAP file"):
        grasps(tmp_path / "notes.mcap")
    with pytest.raises(KamlogError, match="no such file or folder"):
        grasps(tmp_path / "missing")
    result = CliRunner().invoke(app, ["grasps", str(tmp_path / "notes.mcap")])
    assert result.exit_code == 2 and "Traceback" not in result.output


def test_the_reproduce_tables_show_the_distinct_count_as_a_second_value():
    from kamlog.analysis import paper
    from kamlog.analysis.experiments import summarise_runs

    runs = pl.DataFrame(
        {
            "object": ["pan", "pan", "pan"],
            "configuration": [paper.RW] * 3,
            "seed_index": [0, 1, 2],
            "feasible": [7, 1, 4],
            "distinct_feasible": [3, 1, 2],
        }
    )
    wide = paper.wide(paper.compare(summarise_runs(runs), "table2"), "table2")
    assert wide.row(0, named=True)["pan"] == "4.0 ± 3.0 [2.0]"
    assert "distinct feasible grasps at 1 cm, 10°" in paper.OURS


def test_the_executed_pose_is_clustered_where_the_evaluation_records_one(tmp_path, monkeypatch):
    """A run with an approach stage records ``executed_pose`` in each evaluation (null where none
    was executed): that pose is the grasp, in the listing and in the distinct count alike."""
    import copy

    from grasp_like import _topics

    import kamlog.recording.writer as writer_module
    from kamlog.recording import Writer, iter_messages

    cached = writer_module.cached_schemas

    def with_executed_pose(folder):  # the evaluation schema as a recording with an approach embeds it
        schemas = copy.deepcopy(cached(folder))
        pose = {"type": ["array", "null"], "items": {"type": "number"}}
        schemas["/sim/evaluation"]["properties"]["executed_pose"] = pose
        return schemas

    source = write_grasp_like(tmp_path / "source.mcap", iterations=300, burn_in=50, seed=6)
    proposed = {p["iteration"]: p["proposed_pose"] for t, p, _ in iter_messages(source) if t == "/sampler/proposal"}
    shift = np.array([0.0, 0.0, 0.05, 0, 0, 0, 0])
    monkeypatch.setattr(writer_module, "cached_schemas", with_executed_pose)
    with Writer(tmp_path / "approach.mcap", topics=_topics()) as writer:
        for topic, payload, log_time in iter_messages(source):
            if topic == "/sim/evaluation":
                j = payload["iteration"]
                # every other feasible evaluation moved 5 cm along z; the rest executed nowhere else (null)
                moved = payload["feasible"] and j % 2 == 0
                payload = {**payload, "executed_pose": list(np.add(proposed[j], shift)) if moved else None}
            writer.write(topic, payload, log_time_ns=log_time)
    monkeypatch.undo()
    listed = grasps(tmp_path / "approach.mcap", tolerance=Tolerance(0.0, 0.0))  # every feasible pose its own grasp
    assert set(listed["pose_source"]) == {"executed", "proposed"}
    for row in listed.iter_rows(named=True):
        expected = np.asarray(proposed[row["iteration"]]) + (shift if row["pose_source"] == "executed" else 0)
        np.testing.assert_allclose([row[k] for k in ("x", "y", "z")], expected[:3])
        assert (row["pose_source"] == "executed") == (row["iteration"] % 2 == 0)
    assert run_row(tmp_path / "approach.mcap")["distinct_feasible"] == len(grasps(tmp_path / "approach.mcap"))

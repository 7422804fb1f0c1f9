"""`kamlog replay`: the .rrd read back with rerun.chunk.RrdReader holds the expected entities, timeline and rows."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from grasp_like import cut, write_grasp_like
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from kamlog.analysis.replay import replay
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import iter_messages
from kamlog.runner import run
from kamlog.views.hand import HandModel, palm_transforms

PER_ITERATION = {
    "/sampler/proposal",
    "/sampler/acceptance/chain",
    "/sampler/acceptance/current",
    "/sampler/temperature",
    "/sampler/acceptance/log_density",
    "/sim/evaluation/log_density",
    "/sampler/acceptance/rate",
}
GRASP_PER_ITERATION = {
    "/sim/evaluation/feasible_count",
    "/sampler/proposal/feasible",
    "/sim/evaluation/hand",
    "/sim/evaluation/hand/palm",
    "/sim/evaluation/hand/fingers",
    "/sim/evaluation/proposed_hand",
    "/sim/evaluation/proposed_hand/palm",
    "/sim/evaluation/approach",
    "/sim/contacts/points",
    "/sim/contacts/forces",
}
STATIC = {"/", "/run/config"}
GRASP_STATIC = {
    "/object/model/mesh",
    "/object/model/rim_points",
}


class Rrd:
    """An .rrd file read back: its chunks per entity, as arrow tables of the temporal and static rows."""

    def __init__(self, path: Path) -> None:
        from rerun.chunk import RrdReader

        reader = RrdReader(str(path))
        self.recordings = reader.recordings()
        self.store = reader.stream().collect()
        self.chunks: dict[str, list] = {}
        for chunk in self.store.stream():
            self.chunks.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())

    def entities(self) -> set[str]:
        return {e for e in self.chunks if not e.startswith("/__")}

    def temporal(self, entity: str) -> pa.Table:
        batches = [b for b in self.chunks[entity] if "iteration" in b.schema.names]
        return pa.Table.from_batches(batches).sort_by("iteration")

    def static(self, entity: str) -> list[pa.RecordBatch]:
        return [b for b in self.chunks[entity] if "iteration" not in b.schema.names]


def _raw(path, topic):
    return [payload for _, payload, _ in iter_messages(path, [topic])]


@pytest.fixture(scope="module")
def grasp_rrd(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    path = write_grasp_like(folder / "run.mcap", iterations=300, burn_in=60, seed=8)
    return path, replay(path)


def test_grasp_replay_holds_every_entity_on_the_iteration_timeline(grasp_rrd):
    path, rrd_path = grasp_rrd
    assert rrd_path == path.with_suffix(".rrd")
    rrd = Rrd(rrd_path)
    assert [(r.application_id, r.recording_id) for r in rrd.recordings] == [("kamlog", "run")]
    assert (
        PER_ITERATION | GRASP_PER_ITERATION | STATIC | GRASP_STATIC | {"/sampler/subsample", "/sampler/subsample/z"}
        == rrd.entities()
    )
    for entity in PER_ITERATION | GRASP_PER_ITERATION:
        table = rrd.temporal(entity)
        assert table.column("iteration").to_pylist() == list(range(300)), entity
    for entity in GRASP_STATIC | STATIC:
        assert rrd.static(entity), entity


def test_grasp_replay_values_match_the_recording(grasp_rrd):
    path, rrd_path = grasp_rrd
    rrd = Rrd(rrd_path)
    temperature = [p["temperature"] for p in _raw(path, "/sampler/temperature")]
    scalars = rrd.temporal("/sampler/temperature").column("Scalars:scalars").to_pylist()
    np.testing.assert_allclose([s[0] for s in scalars], temperature)

    proposals = _raw(path, "/sampler/proposal")
    positions = rrd.temporal("/sampler/proposal").column("Points3D:positions").to_pylist()
    np.testing.assert_allclose(
        np.array([p[0] for p in positions]), np.array([p["proposed_pose"][:3] for p in proposals]), rtol=1e-6
    )

    evaluations = _raw(path, "/sim/evaluation")
    feasible = np.cumsum([e["feasible"] for e in evaluations])
    counts = rrd.temporal("/sim/evaluation/feasible_count").column("Scalars:scalars").to_pylist()
    np.testing.assert_array_equal([c[0] for c in counts], feasible)
    # −inf log densities become gaps (NaN), everything else is the recorded value.
    logged = np.array([s[0] for s in rrd.temporal("/sim/evaluation/log_density").column("Scalars:scalars").to_pylist()])
    recorded = np.array([e["log_density"] for e in evaluations])
    assert np.isneginf(recorded).any()
    np.testing.assert_array_equal(np.isnan(logged), np.isneginf(recorded))
    np.testing.assert_allclose(logged[np.isfinite(recorded)], recorded[np.isfinite(recorded)])

    accepted = [p["accepted"] for p in _raw(path, "/sampler/acceptance")]
    strips = rrd.temporal("/sampler/acceptance/chain").column("LineStrips3D:strips").to_pylist()
    assert [len(s or []) for s in strips] == [int(a) for a in accepted]  # one segment per accepted move

    contacts = {p["iteration"]: p["contacts"] for p in _raw(path, "/sim/contacts")}
    points = rrd.temporal("/sim/contacts/points").column("Points3D:positions").to_pylist()
    assert [len(p or []) for p in points] == [len(contacts.get(j, [])) for j in range(300)]
    assert sum(len(c) for c in contacts.values()) > 100
    j = next(j for j, c in contacts.items() if len(c) >= 2)
    np.testing.assert_allclose(np.array(points[j]), np.array([c["position"] for c in contacts[j]]), rtol=1e-6)
    arrows = rrd.temporal("/sim/contacts/forces").column("Arrows3D:vectors").to_pylist()
    directions = np.array(arrows[j]) / np.linalg.norm(arrows[j], axis=1, keepdims=True)
    np.testing.assert_allclose(directions, np.array([c["normal"] for c in contacts[j]]), atol=1e-6)

    fingers = rrd.temporal("/sim/evaluation/hand/fingers").column("LineStrips3D:strips").to_pylist()
    assert {len(f) for f in fingers} == {3}
    model = _raw(path, "/object/model")[0]
    mesh = rrd.static("/object/model/mesh")[0]
    assert len(mesh.column("Mesh3D:vertex_positions").to_pylist()[0]) == len(model["vertices"])


def test_hand_transform_puts_the_grasp_frame_at_the_pose(grasp_rrd):
    path, rrd_path = grasp_rrd
    rrd = Rrd(rrd_path)
    table = rrd.temporal("/sim/evaluation/hand")
    translation = np.array([t[0] for t in table.column("Transform3D:translation").to_pylist()])
    quaternion = np.array([q[0] for q in table.column("Transform3D:quaternion").to_pylist()])
    poses = np.array([p["proposed_pose"] for p in _raw(path, "/sampler/proposal")])
    # Independently: the grasp frame is the palm frame's point (0, 0, 0.15).
    rotation = Rotation.from_quat(quaternion)  # scipy and rerun both use xyzw
    np.testing.assert_allclose(translation + rotation.apply([0, 0, 0.15]), poses[:, :3], atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(rotation.as_quat() * poses[:, [4, 5, 6, 3]], axis=1)), 1.0, atol=1e-6)


def test_hand_kinematics_matches_the_sdh_numbers():
    hand = HandModel()
    straight = hand.finger_points(np.zeros((1, 8)))[0]
    # The SDH URDF (ipa320 schunk_description): finger bases on a 38.1 mm circle, proximal joints at
    # z = 0.091, open tips at z = 0.246.
    np.testing.assert_allclose(straight[:, 1, 2], 0.091, atol=1e-6)
    np.testing.assert_allclose(straight[:, 3, 2], 0.246, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(straight[:, 0, :2], axis=1), 0.0381, atol=5e-4)
    # Closing the proximal joints of all fingers by 0.5 rad brings the tips towards the palm axis.
    bent = hand.finger_points(np.array([[np.pi / 3, np.pi / 3, 0.5, 0, 0.5, 0, 0.5, 0]]))[0]
    assert np.all(np.linalg.norm(bent[:, 3, :2], axis=1) < np.linalg.norm(straight[:, 3, :2], axis=1))
    translation, _ = palm_transforms(np.array([[0.1, 0.2, 0.3, 1, 0, 0, 0.0]]), hand.grasp_offset)
    np.testing.assert_allclose(translation[0], [0.1, 0.2, 0.15])


def test_analytic_replay_has_no_object_and_uses_the_first_three_coordinates(tmp_path):
    result = run(
        RunConfig(target="banana", iterations=120, burn_in=30, rng_seed=2, initial_history_size=200),
        tmp_path / "b.mcap",
    )
    rrd = Rrd(replay(result.path, tmp_path / "out.rrd"))
    assert rrd.entities() == PER_ITERATION | STATIC | {"/sampler/subsample", "/sampler/subsample/z"}
    positions = rrd.temporal("/sampler/proposal").column("Points3D:positions").to_pylist()
    proposed = np.array([p["proposed"] for p in _raw(result.path, "/sampler/proposal")])
    np.testing.assert_allclose(np.array([p[0] for p in positions]), proposed[:, :3], rtol=1e-6)
    rate = [s[0] for s in rrd.temporal("/sampler/acceptance/rate").column("Scalars:scalars").to_pylist()]
    assert rate[-1] == pytest.approx(result.accepted / 120)


def test_truncated_recording_replays_its_complete_iterations(tmp_path):
    full = write_grasp_like(tmp_path / "full.mcap", iterations=300, burn_in=50, seed=1, flush_interval=0.0)
    part = cut(full, tmp_path / "part.mcap", 0.5)
    done = len(_raw(part, "/sampler/proposal"))
    assert 0 < done < 300
    rrd = Rrd(replay(part))
    assert rrd.temporal("/sampler/temperature").num_rows == done
    assert rrd.temporal("/sim/evaluation/hand").num_rows == done


def test_replay_never_overwrites_and_refuses_non_runs(tmp_path, grasp_rrd):
    path = write_grasp_like(tmp_path / "r.mcap", iterations=50, burn_in=10)
    out = replay(path)
    before = out.read_bytes()
    with pytest.raises(KamlogError, match="already exists"):
        replay(path)
    assert out.read_bytes() == before
    assert replay(path, force=True) == out
    (tmp_path / "x.mcap").write_text("text")
    with pytest.raises(KamlogError, match="not an MCAP file"):
        replay(tmp_path / "x.mcap")
    from kamlog.seeds import seed_from

    _, seed = seed_from(path, "chain", tmp_path / "s.seed.mcap")
    with pytest.raises(KamlogError, match="seed file"):
        replay(seed)
    with pytest.raises(KamlogError, match="choose one"):
        replay(path, spawn=True, serve=True)
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "s.seed.rrd").exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_rerun_verifies_the_file(grasp_rrd):
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.exists():
        pytest.skip("the rerun CLI is not installed next to this Python")
    proc = subprocess.run([str(rerun), "rrd", "verify", str(grasp_rrd[1])], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_cli_replay(tmp_path):
    path = write_grasp_like(tmp_path / "c.mcap", iterations=40, burn_in=10)
    runner = CliRunner()
    result = runner.invoke(app, ["replay", str(path), "-o", str(tmp_path / "c2.rrd")])
    assert result.exit_code == 0 and result.stdout.strip() == f"wrote {tmp_path / 'c2.rrd'}"
    result = runner.invoke(app, ["replay", str(path), "-o", str(tmp_path / "c2.rrd")])
    assert result.exit_code == 2 and "already exists" in result.stderr
    result = runner.invoke(app, ["replay", str(tmp_path / "nothing.mcap")])
    assert result.exit_code == 2 and "cannot open" in result.stderr


def test_a_real_grasp_run_replays_with_hand_and_contacts(tmp_path):
    pytest.importorskip("kamlog.sim.grasp")
    result = run(
        RunConfig(object="plate", iterations=150, burn_in=30, rng_seed=4, initial_history_size=300),
        tmp_path / "plate.mcap",
    )
    rrd = Rrd(replay(result.path))
    per_iteration = PER_ITERATION | {
        "/sim/evaluation/hand",
        "/sim/evaluation/hand/fingers",
        "/sim/evaluation/feasible_count",
    }
    assert per_iteration | STATIC | GRASP_STATIC <= rrd.entities()
    for entity in per_iteration:
        assert rrd.temporal(entity).num_rows == 150, entity
    simulated = _raw(result.path, "/sim/contacts")
    if simulated:  # contacts are logged for every iteration (empty where nothing was simulated)
        assert rrd.temporal("/sim/contacts/points").num_rows == 150
        points = rrd.temporal("/sim/contacts/points").column("Points3D:positions").to_pylist()
        assert sum(len(p or []) for p in points) == sum(len(c["contacts"]) for c in simulated)


def test_the_rrd_carries_the_blueprint(grasp_rrd):
    from rerun.chunk import RrdReader

    reader = RrdReader(str(grasp_rrd[1]))
    (entry,) = reader.blueprints()
    store = reader.stream(store=entry).collect()
    classes, paths = [], set()
    for chunk in store.stream():
        paths.add(chunk.entity_path)
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            classes += [v[0] for v in batch.column("ViewBlueprint:class_identifier").to_pylist()]
    assert sorted(classes) == ["3D", "3D", "TextDocument", "TextLog"] + ["TimeSeries"] * 4
    # Proposals and the chain: a recent window in one 3D view, the whole history in the other; feasible
    # proposals accumulate up to the time cursor in both.
    assert {p.split("/overrides")[1] for p in paths if "/overrides/" in p} == {
        "/sampler/proposal/visualizers",
        "/sampler/acceptance/chain/visualizers",
        "/sampler/proposal/feasible/visualizers",
    }


def test_a_full_disk_is_one_error_and_leaves_no_file(tmp_path, monkeypatch):
    import errno

    from kamlog.errors import RecordingWriteError

    path = write_grasp_like(tmp_path / "r.mcap", iterations=30, burn_in=10)

    def full(self, data):
        with open(self, "wb") as f:
            f.write(data[:100])  # a partial write, then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(RecordingWriteError, match=r"r\.rrd: cannot write \(No space left on device\)"):
        replay(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.mcap"]


@pytest.mark.skipif(not Path("/dev/null").exists(), reason="needs /dev/null")
def test_outputs_that_are_not_regular_files_are_refused_even_with_force(tmp_path):
    # The write-then-rename would replace the device itself (and kamlog may run as root).
    import stat

    from kamlog.analysis.run_rows import stats_table
    from kamlog.analysis.stats import format_table

    path = write_grasp_like(tmp_path / "r.mcap", iterations=30, burn_in=10)
    with pytest.raises(KamlogError, match="/dev/null: is not a regular file"):
        replay(path, "/dev/null", force=True)
    with pytest.raises(KamlogError, match="/dev/null: is not a regular file"):
        format_table(stats_table([path]), "csv", "/dev/null", force=True)
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def _blueprint_values(rrd_path) -> dict[str, list]:
    """{component column: [(entity path, value), ...]} of the .rrd's blueprint store."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd_path))
    (entry,) = reader.blueprints()
    values: dict[str, list] = {}
    for chunk in reader.stream(store=entry).collect().stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name and not name.startswith("rerun."):
                values.setdefault(name, []).extend((chunk.entity_path, v) for v in batch.column(name).to_pylist())
    return values


def test_the_layout_reads_at_a_glance(grasp_rrd):
    """A recent window of proposals in the main view, every feasible one kept, the whole history in the other
    tab; plots over the whole run with log π clipped; the camera on the object; the cursor at the end."""
    path, rrd_path = grasp_rrd
    values = _blueprint_values(rrd_path)
    overrides = {}
    for entity, ranges in values["VisibleTimeRanges:ranges"]:
        if "/overrides/" in entity:
            view, target = entity.split("/ViewContents/overrides")
            overrides.setdefault(view, {})[target.removesuffix("/visualizers")] = ranges[0]["range"]
    windows = sorted(overrides.values(), key=lambda o: o["/sampler/proposal"]["start"] is None)
    recent, everything = windows
    assert recent["/sampler/proposal"] == recent["/sampler/acceptance/chain"] == {"start": -199, "end": 0}
    assert everything["/sampler/proposal"] == everything["/sampler/acceptance/chain"] == {"start": None, "end": 0}
    assert recent["/sampler/proposal/feasible"] == everything["/sampler/proposal/feasible"] == {"start": None, "end": 0}
    plots = [ranges[0]["range"] for entity, ranges in values["VisibleTimeRanges:ranges"] if "/overrides/" not in entity]
    assert plots == [{"start": None, "end": None}] * 4
    assert [v for _, v in values["TimeAxis:view_range"]] == [[{"start": None, "end": None}]] * 4
    # log π from its 2 % quantile (not the run's minimum) to its maximum, with a margin.
    ((low, high),) = [v[0] for _, v in values["ScalarAxis:range"]]
    logged = np.array(
        [e["log_density"] for e in _raw(path, "/sim/evaluation")]
        + [a["log_density"] for a in _raw(path, "/sampler/acceptance")]
    )
    logged = logged[np.isfinite(logged)]
    q = np.quantile(logged, 0.02)
    margin = max(0.05 * (logged.max() - q), 0.1)
    assert (low, high) == pytest.approx((q - margin, logged.max() + margin))
    # An early chain far from the object (log π −100) does not flatten the rest of the run.
    from kamlog.views.scene import log_density_range

    series = np.concatenate([[-100.0] * 10, np.linspace(-6, -2, 990)])
    assert log_density_range({"chain_log_density": series, "proposal_log_density": series})[0] > -7
    # The camera looks at the object's centre from a distance that frames object and hand.
    model = _raw(path, "/object/model")[0]
    vertices = np.asarray(model["vertices"])
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    for (_, target), (_, eye) in zip(
        values["EyeControls3D:look_target"], values["EyeControls3D:position"], strict=False
    ):
        np.testing.assert_allclose(target[0], centre, atol=1e-6)
        assert 0.3 < np.linalg.norm(np.array(eye[0]) - centre) < 1.5
    assert [v for _, v in values["TimePanelBlueprint:play_state"]] == [[3]]  # "following": opens at the last iteration


def test_feasible_proposals_stand_out_and_the_rest_are_small_and_light(grasp_rrd):
    from kamlog.views.style import EPSILON_SCALE, FEASIBLE_RADIUS, INFEASIBLE_COLOUR, PROPOSAL_RADIUS, epsilon_colours

    path, rrd_path = grasp_rrd
    rrd = Rrd(rrd_path)
    evaluations = _raw(path, "/sim/evaluation")
    feasible = np.array([e["feasible"] for e in evaluations])
    kept = rrd.temporal("/sampler/proposal/feasible").column("Points3D:positions").to_pylist()
    assert [len(k or []) for k in kept] == feasible.astype(int).tolist()
    table = rrd.temporal("/sampler/proposal")
    radii = np.array([r[0] for r in table.column("Points3D:radii").to_pylist()])
    colours = [c[0] for c in table.column("Points3D:colors").to_pylist()]
    assert set(radii[feasible]) == {np.float32(FEASIBLE_RADIUS)} and set(radii[~feasible]) == {
        np.float32(PROPOSAL_RADIUS)
    }
    light = sum(INFEASIBLE_COLOUR[:3]) / 3
    diverged = np.array([e["log_density"] == -np.inf for e in evaluations])
    rgba = np.array([[(c >> s) & 0xFF for s in (24, 16, 8, 0)] for c in colours])
    assert (rgba[~feasible & ~diverged, :3].mean(axis=1) >= light - 1).all() and (rgba[~feasible, 3] < 160).all()
    epsilon = np.array([e["epsilon"] for e in evaluations])
    np.testing.assert_array_equal(rgba[feasible, :3], epsilon_colours(epsilon[feasible]))
    assert (rgba[feasible, 3] == 255).all()
    # The scale is fixed: min_GWS is orange, ε ≥ 0.1 is blue, whatever the run's best ε.
    np.testing.assert_array_equal(
        epsilon_colours(np.array(EPSILON_SCALE)), [[235, 120, 20], [30, 170, 60], [30, 110, 220]]
    )


def test_a_hidden_palm_is_an_empty_row_not_a_zero_scale(grasp_rrd, tmp_path):
    # Rerun rejects a zero-scale transform and then draws the box at the object's origin: a palm that
    # does not apply is a row without a box (and without fingers).
    from kamlog.recording import read
    from kamlog.views.rerun_view import RerunAdapter, new_stream
    from kamlog.views.scene import scene_from_recording

    scene, batch = scene_from_recording(read(grasp_rrd[0]))
    assert batch.hand_visible is not None and batch.moved is not None
    batch.hand_visible[5] = False  # a proposal that was no pose
    batch.moved[:] = False
    batch.moved[[3, 7]] = True  # the approach moved the hand at these two only
    batch.approach_strips = np.zeros((2, 2, 3))
    stream = new_stream("hidden")
    sink = stream.binary_stream()
    adapter = RerunAdapter(stream)
    adapter.static(scene)
    adapter.batch(scene, batch)
    (tmp_path / "hidden.rrd").write_bytes(sink.read(flush=True))
    rrd = Rrd(tmp_path / "hidden.rrd")
    for hand in ("/sim/evaluation/hand", "/sim/evaluation/proposed_hand"):
        assert "Transform3D:scale" not in rrd.temporal(hand).schema.names, hand
        assert not rrd.static(hand + "/palm"), hand

    def counts(entity: str, column: str) -> list[int]:
        return [len(v or []) for v in rrd.temporal(entity).column(column).to_pylist()]

    assert counts("/sim/evaluation/hand/palm", "Boxes3D:half_sizes") == [0 if i == 5 else 1 for i in range(300)]
    assert counts("/sim/evaluation/hand/fingers", "LineStrips3D:strips") == [0 if i == 5 else 3 for i in range(300)]
    proposed = counts("/sim/evaluation/proposed_hand/palm", "Boxes3D:half_sizes")
    assert proposed == [1 if i in (3, 7) else 0 for i in range(300)]

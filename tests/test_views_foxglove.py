"""`kamlog replay --to foxglove`: the export read back with mcap's reader and decoded with the schemas it carries.

Protobuf messages are decoded with message classes built from the FileDescriptorSet in each MCAP
schema record (Foxglove's own schema definitions, as foxglove-sdk wrote them), JSON messages are
validated against their JSON Schema; counts and contents are compared with the recording.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from grasp_like import write_grasp_like
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.errors import KamlogError
from kamlog.recording import iter_messages

pytest.importorskip("foxglove")

ITERATIONS = 240


def decode_all(path):
    """Every message of an MCAP file decoded: {topic: [(schema name, log_time, message)]}."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    classes = {}
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.encoding == "protobuf":
                if schema.id not in classes:
                    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                    pool = descriptor_pool.DescriptorPool()
                    for proto in files.file:
                        pool.Add(proto)
                    classes[schema.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
                decoded = classes[schema.id].FromString(message.data)
            else:
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                import jsonschema

                decoded = json.loads(message.data)
                jsonschema.validate(decoded, json.loads(schema.data))
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return out, summary, metadata


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from kamlog.views.foxglove_view import export

    folder = tmp_path_factory.mktemp("foxglove")
    path = write_grasp_like(folder / "run.mcap", iterations=ITERATIONS, burn_in=40, seed=3)
    out, counts = export(path)
    return path, out, counts


def _raw(path, topic):
    return [payload for _, payload, _ in iter_messages(path, [topic])]


def test_every_message_decodes_with_foxglove_schemas_and_counts_match_the_run(exported):
    path, out, counts = exported
    assert out == path.with_name("run.foxglove.mcap")
    messages, summary, metadata = decode_all(out)
    assert {t: len(v) for t, v in messages.items()} == counts
    assert sum(counts.values()) == summary.statistics.message_count
    names = {t: {s for s, _, _ in v} for t, v in messages.items()}
    for topic in ("/scene/object", "/scene/hand", "/scene/proposals", "/scene/chain", "/scene/contacts"):
        assert names[topic] == {"foxglove.SceneUpdate"}, topic
    assert names["/tf"] == {"foxglove.FrameTransforms"}
    assert names["/poses/proposal"] == names["/poses/chain"] == names["/poses/subsample"] == {"foxglove.PosesInFrame"}
    accepted = [a["accepted"] for a in _raw(path, "/sampler/acceptance")]
    for topic in ("/scene/hand", "/scene/proposals", "/scene/contacts", "/poses/proposal", "/poses/chain", "/series"):
        assert counts[topic] == ITERATIONS, topic
    assert counts["/scene/chain"] == sum(accepted)
    assert counts["/tf"] == ITERATIONS + 1  # world → object once, object → hand per iteration
    assert counts["/poses/subsample"] == 1 and counts["/scene/object"] == 1
    # The run's own config and summary ride along, payload for payload, and its metadata.
    assert messages["/run/config"][0][2] == json.loads(json.dumps(_raw(path, "/run/config")[0]))
    assert messages["/run/summary"][0][2]["feasible_proposals"] == _raw(path, "/run/summary")[0]["feasible_proposals"]
    assert metadata["kamlog.config"]["sampler"] == "kameleon"
    # Time order: one instant per iteration, 10 ms apart.
    times = [t for _, t, _ in messages["/series"]]
    assert np.all(np.diff(times) == 10_000_000)


def test_the_entities_hold_the_run(exported):
    path, out, _ = exported
    messages, _, _ = decode_all(out)
    model = _raw(path, "/object/model")[0]
    (obj,) = [m for _, _, m in messages["/scene/object"]]
    entities = {e.id: e for e in obj.entities}
    assert set(entities) == {"object", "rim_points"}
    assert len(entities["object"].triangles[0].points) == len(model["vertices"])
    assert list(entities["object"].triangles[0].indices) == np.asarray(model["faces"]).ravel().tolist()
    assert len(entities["rim_points"].spheres) == len(model["rim_points"])

    proposals = _raw(path, "/sampler/proposal")
    evaluations = _raw(path, "/sim/evaluation")
    spheres = [m.entities[0] for _, _, m in messages["/scene/proposals"]]
    assert [e.id for e in spheres] == [f"proposal/{j}" for j in range(ITERATIONS)]
    positions = np.array(
        [[e.spheres[0].pose.position.x, e.spheres[0].pose.position.y, e.spheres[0].pose.position.z] for e in spheres]
    )
    np.testing.assert_allclose(positions, np.array([p["proposed_pose"][:3] for p in proposals]), atol=1e-9)
    # Feasible grasps stay; the others expire after the recent window of 200 iterations (2 s).
    lifetimes = [e.lifetime.seconds + e.lifetime.nanos * 1e-9 for e in spheres]
    assert lifetimes == [0.0 if e["feasible"] else 2.0 for e in evaluations]
    assert any(e["feasible"] for e in evaluations) and not all(e["feasible"] for e in evaluations)

    hands = [m.entities[0] for _, _, m in messages["/scene/hand"]]
    assert {h.frame_id for h in hands} == {"hand"}
    assert {(len(h.cubes), len(h.lines), tuple(len(line.points) for line in h.lines)) for h in hands} == {
        (1, 3, (4, 4, 4))
    }
    # object → hand is the palm: the grasp frame (palm frame's (0, 0, 0.15)) lands on the proposed pose.
    from scipy.spatial.transform import Rotation

    transforms = [m.transforms[0] for _, _, m in messages["/tf"][1:]]
    assert {(t.parent_frame_id, t.child_frame_id) for t in transforms} == {("object", "hand")}
    q = np.array([[t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w] for t in transforms])
    p = np.array([[t.translation.x, t.translation.y, t.translation.z] for t in transforms])
    np.testing.assert_allclose(p + Rotation.from_quat(q).apply([0, 0, 0.15]), positions, atol=1e-6)

    contacts = {c["iteration"]: c["contacts"] for c in _raw(path, "/sim/contacts")}
    drawn = [m.entities[0] for _, _, m in messages["/scene/contacts"]]
    assert [len(e.arrows) for e in drawn] == [len(contacts.get(j, [])) for j in range(ITERATIONS)]
    assert sum(len(e.arrows) for e in drawn) > 50
    j = next(j for j, c in contacts.items() if c)
    for arrow, sphere, contact in zip(drawn[j].arrows, drawn[j].spheres, contacts[j], strict=False):
        # The arrow points along the contact normal (its +x axis) and ends at the contact.
        rot = Rotation.from_quat(
            [arrow.pose.orientation.x, arrow.pose.orientation.y, arrow.pose.orientation.z, arrow.pose.orientation.w]
        )
        np.testing.assert_allclose(rot.apply([1, 0, 0]), contact["normal"], atol=1e-6)
        tip = np.array([arrow.pose.position.x, arrow.pose.position.y, arrow.pose.position.z]) + rot.apply(
            [arrow.shaft_length + arrow.head_length, 0, 0]
        )
        np.testing.assert_allclose(tip, contact["position"], atol=1e-6)
        np.testing.assert_allclose(
            [sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z], contact["position"]
        )

    series = [m for _, _, m in messages["/series"]]
    temperatures = [t["temperature"] for t in _raw(path, "/sampler/temperature")]
    np.testing.assert_allclose([s["temperature"] for s in series], temperatures)
    assert [s["feasible_count"] for s in series] == np.cumsum([e["feasible"] for e in evaluations]).tolist()
    # −inf log densities are null (JSON has no −inf), the rest as recorded.
    recorded = [e["log_density"] for e in evaluations]
    assert [s["proposal_log_density"] for s in series] == [None if v == -np.inf else pytest.approx(v) for v in recorded]
    chain = [m.poses[0] for _, _, m in messages["/poses/chain"]]
    states = np.array([a["current"] for a in _raw(path, "/sampler/acceptance")])
    np.testing.assert_allclose([[c.position.x, c.position.y, c.position.z] for c in chain], states[:, :3], atol=1e-9)
    norms = [np.linalg.norm([c.orientation.x, c.orientation.y, c.orientation.z, c.orientation.w]) for c in chain]
    np.testing.assert_allclose(norms, 1.0, atol=1e-9)


def test_the_shipped_layout_parses_and_names_exported_topics(exported):
    from kamlog.views.foxglove_view import LAYOUT_PATH, layout

    shipped = json.loads(LAYOUT_PATH.read_text())
    assert shipped == json.loads(layout().to_json())  # the file is what the code builds
    assert shipped["version"] == 1 and shipped["content"]["type"] == "split"
    text = json.dumps(shipped)
    _, counts = exported[1], exported[2]
    referenced = {t for t in counts if f'"{t}' in text}
    assert {
        "/scene/object",
        "/scene/hand",
        "/scene/proposals",
        "/scene/contacts",
        "/poses/chain",
        "/run/config",
        "/series",
    } <= referenced
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node["panelType"])
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(shipped)
    assert sorted(set(panels)) == ["Plot", "RawMessages", "ThreeDee"]


def test_cli_export_refuses_to_overwrite_and_names_a_missing_sdk(tmp_path, monkeypatch):
    path = write_grasp_like(tmp_path / "c.mcap", iterations=30, burn_in=10)
    runner = CliRunner()
    result = runner.invoke(app, ["replay", str(path), "--to", "foxglove", "-o", str(tmp_path / "f.mcap")])
    assert result.exit_code == 0 and result.stdout.strip() == f"wrote {tmp_path / 'f.mcap'}"
    before = (tmp_path / "f.mcap").read_bytes()
    result = runner.invoke(app, ["replay", str(path), "--to", "foxglove", "-o", str(tmp_path / "f.mcap")])
    assert result.exit_code == 2 and "already exists" in result.stderr
    assert (tmp_path / "f.mcap").read_bytes() == before
    result = runner.invoke(app, ["replay", str(path), "--to", "vlc"])
    assert result.exit_code == 2 and "--to vlc: choose rerun or foxglove" in result.stderr
    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if foxglove-sdk were not installed
    result = runner.invoke(app, ["replay", str(path), "--to", "foxglove", "-o", str(tmp_path / "g.mcap")])
    assert result.exit_code == 2
    assert (
        result.stderr.strip()
        == "kamlog: error: foxglove-sdk is not installed; install it with: pip install 'kamlog[foxglove]'"
    )
    assert not (tmp_path / "g.mcap").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.mcap", "f.mcap"]


def test_export_refuses_a_seed_file(tmp_path):
    from kamlog.seeds import seed_from
    from kamlog.views.foxglove_view import export

    path = write_grasp_like(tmp_path / "r.mcap", iterations=30, burn_in=10)
    _, seed = seed_from(path, "chain", tmp_path / "s.seed.mcap")
    with pytest.raises(KamlogError, match="seed file"):
        export(seed)
    assert not list(tmp_path.glob("*.foxglove.mcap")) and not list(tmp_path.glob(".*partial"))

"""Recorder tests: round trip, schemas, the memory/MCAP twins, refusing bad input, another reader.

Crash and truncation tests are in test_recording_crash.py, the installed-wheel test in
test_recording_wheel.py.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer as PlainMcapWriter

import kamlog
from kamlog.config import RunConfig
from kamlog.errors import KamlogError, RecordingError
from kamlog.recording import MemorySink, NullSink, Writer, iter_messages, load_schemas, read, validate

NEG_INF = float("-inf")


def message_stream(rng: np.random.Generator, iterations: int = 60, burn_in: int = 20, d: int = 7):
    """A run-shaped stream touching every channel, every column type, −inf and numpy inputs."""
    states = rng.normal(size=(40, d))
    yield (
        "/run/config",
        {
            "kamlog_version": kamlog.__version__,
            "config": RunConfig(iterations=iterations, burn_in=burn_in).to_dict(),
            "seed_entropy": str(2**100 + 7),
            "object": {"name": "plate", "source": "catalogue", "mesh_sha256": "ab" * 32},
            "prior": {"kind": "random", "warnings": []},
            "started_at": "2026-01-01T00:00:00+00:00",
        },
    )
    yield (
        "/object/model",
        {
            "name": "plate",
            "vertices": rng.normal(size=(30, 3)),
            "faces": rng.integers(0, 30, size=(20, 3)),
            "pieces": [
                {"index": i, "volume": float(rng.random()), "vertices": int(rng.integers(4, 40))} for i in range(3)
            ],
            "rim_points": rng.normal(size=(12, 3))[:, ::-1],  # a non-contiguous view
            "rim_zeta": 0.002,
            "rim_radius": 0.01,
            "com": np.zeros(3),
            "max_radius": 0.13,
            "mass": np.float64(0.4),
            "reach_box": {"low": [-0.4, -0.4, -0.3], "high": [0.4, 0.4, 0.5]},
        },
    )
    yield (
        "/chain/initial",
        {"kind": "random", "source": "uniform reach box", "states": states, "start_index": None, "start": states[0]},
    )
    current = states[0]
    log_density = NEG_INF  # the chain starts somewhere impossible
    for j in range(iterations):
        proposed = current + 0.1 * rng.normal(size=d)
        yield (
            "/sampler/proposal",
            {
                "iteration": j,
                "phase": "burn_in" if j < burn_in else "sampling",
                "current": current,
                "proposed": proposed,
                "proposed_pose": None
                if j % 3
                else np.concatenate([proposed[:3], proposed[3:] / np.linalg.norm(proposed[3:])]),
                "log_q_forward": float(rng.normal()),
                "log_q_backward": np.float64(rng.normal()),
                "kernel_width": 0.5,
                "nu2": None if j % 2 else 0.9,
            },
        )
        feasible = bool(rng.random() < 0.3)
        proposed_log_density = NEG_INF if j % 7 == 3 else float(rng.normal())
        yield (
            "/sim/evaluation",
            {
                "iteration": np.int64(j),
                "feasible": np.bool_(feasible),
                "reason": "ok" if feasible else "no_contact",
                "epsilon": float(rng.random()) if feasible else 0.0,
                "mu_prime": None if feasible else 0.004,
                "rim_distance": None if feasible else 0.02,
                "rim_angle": None if feasible else 1.1,
                "log_density": proposed_log_density,
                "joint_angles": rng.normal(size=7),
                "sim_steps": int(rng.integers(100, 900)),
                "hold_displacement": 0.001 if feasible else None,
                "hold_rotation": None,
                "eval_seconds": 0.01,
            },
        )
        if j % 4 == 0:
            yield (
                "/sim/contacts",
                {
                    "iteration": j,
                    "contacts": [
                        {
                            "finger": f,
                            "link": "distal",
                            "position": rng.normal(size=3),
                            "normal": [0.0, 0.0, 1.0],
                            "normal_force": 1.5,
                            "friction_force": 0.2,
                            "depth": 1e-4,
                        }
                        for f in ("thumb", "finger_1")[: j % 3]
                    ],
                },
            )
        log_alpha = min(0.0, proposed_log_density - log_density) if math.isfinite(proposed_log_density) else NEG_INF
        u = float(rng.random())
        accepted = math.log(u) < log_alpha
        if accepted:
            current, log_density = proposed, proposed_log_density
        yield (
            "/sampler/acceptance",
            {
                "iteration": j,
                "log_alpha": log_alpha,
                "u": u,
                "accepted": accepted,
                "current": current,
                "log_density": log_density,
            },
        )
        yield "/sampler/temperature", {"iteration": j, "temperature": max(0.05, 0.05 ** (j / iterations))}
        if j < burn_in:
            yield (
                "/sampler/subsample",
                {
                    "iteration": j,
                    "kind": "indices",
                    "indices": rng.integers(0, 40, size=10),
                    "states": None,
                    "kernel_width": 0.5,
                    "nu2": 0.9,
                },
            )
    yield (
        "/sampler/subsample",
        {
            "iteration": burn_in,
            "kind": "final",
            "indices": None,
            "states": states[:10],
            "kernel_width": 0.5,
            "nu2": 0.9,
        },
    )
    yield (
        "/run/summary",
        {
            "status": "completed",
            "iterations_completed": iterations,
            "feasible_proposals": 5,
            "feasible_sampling": 3,
            "accepted": 10,
            "best_epsilon": None,
            "wall_seconds": 1.5,
            "error": None,
        },
    )


def plain(value):
    """A payload as JSON can hold it: numpy → lists and Python scalars (−inf kept)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


METADATA = {"run_config": {"seed": "7", "sampler": "kameleon"}, "kamlog": {"version": kamlog.__version__}}


def record(path: Path, stream, **kwargs) -> list[tuple[str, dict]]:
    written = []
    with Writer(path, metadata=METADATA, **kwargs) as writer:
        for j, (topic, payload) in enumerate(stream):
            writer.write(topic, payload, log_time_ns=1_000 + j, sequence=j)
            written.append((topic, payload))
    return written


@pytest.fixture
def recorded(tmp_path):
    path = tmp_path / "run.mcap"
    written = record(path, message_stream(np.random.default_rng(1)))
    return path, written


def test_schemas_one_per_channel_and_valid():
    schemas = load_schemas()
    files = sorted((Path(__file__).resolve().parents[1] / "schemas").glob("*.json"))  # the repository's
    # The ten run channels (kamlog/channels.py) plus the seed file's channel.
    assert len(schemas) == len(files) == 11
    assert set(schemas) == {
        "/run/config",
        "/object/model",
        "/chain/initial",
        "/sampler/proposal",
        "/sim/evaluation",
        "/sim/contacts",
        "/sampler/acceptance",
        "/sampler/temperature",
        "/sampler/subsample",
        "/run/summary",
        "/seed/history",
    }
    for topic, schema in schemas.items():
        jsonschema.Draft202012Validator.check_schema(schema)
        assert topic.startswith("/") and schema["title"].startswith("kamlog.")
        assert isinstance(schema["x-kamlog-version"], int) and schema["x-kamlog-version"] >= 1
        for name, prop in schema["properties"].items():
            if prop.get("x-kamlog-null") == "-inf":  # null must be allowed where it encodes −inf
                assert prop["type"] == ["number", "null"], (topic, name)


def test_round_trip_messages(recorded):
    path, written = recorded
    back = list(iter_messages(path))
    assert [(t, p) for t, p, _ in back] == [(t, plain(p)) for t, p in written]
    assert [ns for _, _, ns in back] == [1_000 + j for j in range(len(written))]
    # −inf went through JSON null and came back
    evaluations = [p for t, p, _ in back if t == "/sim/evaluation"]
    assert any(p["log_density"] == NEG_INF for p in evaluations)


def test_round_trip_frames(recorded):
    path, written = recorded
    rec = kamlog.read(path)
    assert rec.path == path and rec.truncated is False
    assert rec.metadata == METADATA
    schemas = load_schemas()
    assert set(rec) == set(schemas)
    assert rec.schema_versions == {t: s["x-kamlog-version"] for t, s in schemas.items()}
    for topic, schema in schemas.items():
        frame = rec[topic]
        expected = [plain(p) for t, p in written if t == topic]
        assert frame.columns == list(schema["properties"]), topic
        assert len(frame) == len(expected), topic
    # typed columns
    acceptance = rec["/sampler/acceptance"]
    assert acceptance.schema["current"] == pl.List(pl.Float64)
    assert acceptance["log_alpha"].to_list() == [p["log_alpha"] for t, p in written if t == "/sampler/acceptance"]
    assert acceptance["log_density"].to_list() == [p["log_density"] for t, p in written if t == "/sampler/acceptance"]
    evaluation_log_density = rec["/sim/evaluation"]["log_density"]
    assert evaluation_log_density.null_count() == 0 and NEG_INF in evaluation_log_density.to_list()
    assert evaluation_log_density.to_list() == [p["log_density"] for t, p in written if t == "/sim/evaluation"]
    proposal = rec["/sampler/proposal"]
    assert proposal["proposed_pose"].null_count() == sum(
        1 for t, p in written if t == "/sampler/proposal" and p["proposed_pose"] is None
    )
    assert np.array_equal(
        np.array(proposal["current"].to_list()),
        np.array([p["current"] for t, p in written if t == "/sampler/proposal"]),
    )
    contacts = rec["/sim/contacts"]
    assert contacts.schema["contacts"] == pl.List(
        pl.Struct(
            {
                "finger": pl.String,
                "link": pl.String,
                "position": pl.List(pl.Float64),
                "normal": pl.List(pl.Float64),
                "normal_force": pl.Float64,
                "friction_force": pl.Float64,
                "depth": pl.Float64,
            }
        )
    )
    assert contacts["contacts"].to_list() == [plain(p)["contacts"] for t, p in written if t == "/sim/contacts"]
    model = rec["/object/model"]
    assert model.schema["faces"] == pl.List(pl.List(pl.Int64))
    assert model.schema["reach_box"] == pl.Struct({"low": pl.List(pl.Float64), "high": pl.List(pl.Float64)})
    assert model["rim_points"].to_list()[0] == plain(written[1][1])["rim_points"]
    # ragged objects are JSON text
    (config_payload,) = [p for t, p in written if t == "/run/config"]
    config = rec["/run/config"]
    assert config.schema["config"] == pl.String
    assert json.loads(config["config"][0]) == config_payload["config"]
    assert json.loads(model["pieces"][0]) == written[1][1]["pieces"]
    subsample = rec["/sampler/subsample"]
    assert subsample["kind"].to_list()[-1] == "final" and subsample["indices"][-1] is None
    assert rec["/run/summary"]["best_epsilon"].to_list() == [None]  # null there means "none", not −inf


def test_read_selected_topics(recorded):
    path, written = recorded
    rec = read(path, topics=["/sampler/temperature", "/run/summary"])
    assert list(rec) == ["/run/summary", "/sampler/temperature"]
    assert len(rec["/sampler/temperature"]) == sum(1 for t, _ in written if t == "/sampler/temperature")
    assert [t for t, _, _ in iter_messages(path, topics="/run/summary")] == ["/run/summary"]
    with pytest.raises(KeyError, match="no channel '/sim/evaluation'"):
        rec["/sim/evaluation"]


def test_every_message_validates(recorded):
    path, written = recorded
    assert validate(path) == len(written)
    assert validate(written) == len(written)


def test_validate_names_the_bad_message(tmp_path):
    bad = [
        ("/sampler/temperature", {"iteration": 0, "temperature": 1.0}),
        ("/sampler/temperature", {"iteration": 1}),
        ("/sampler/temperature", {"iteration": 2, "temperature": float("nan")}),
    ]  # NaN → null → invalid
    with pytest.raises(
        RecordingError, match=r"2 of 3 .*message 1 on /sampler/temperature.*'temperature' is a required.*message 2"
    ):
        validate(bad)
    path = tmp_path / "bad.mcap"
    record(path, bad)
    with pytest.raises(RecordingError, match=str(path)):
        validate(path)


def test_memory_twin_equals_mcap(tmp_path):
    """One stream through both sinks reads back equal, as messages and as frames."""
    path = tmp_path / "twin.mcap"
    memory = MemorySink(metadata=METADATA)
    with Writer(path, metadata=METADATA) as writer:
        for topic, payload in message_stream(np.random.default_rng(5)):
            for sink in (memory, writer):
                sink.write(topic, payload)
    memory.finish()
    assert memory.messages == [(t, p) for t, p, _ in iter_messages(path)]
    from_file, from_memory = read(path), memory.to_recording()
    assert from_memory.metadata == from_file.metadata == METADATA
    assert list(from_memory) == list(from_file)
    for topic in from_file:
        assert from_memory[topic].equals(from_file[topic]), topic
    assert memory.messages_written == writer.messages_written == sum(len(f) for f in from_file.values())


def test_null_sink_counts_and_discards():
    sink = NullSink()
    with sink:
        for topic, payload in message_stream(np.random.default_rng(2), iterations=5, burn_in=1):
            sink.write(topic, payload)
    assert sink.messages_written == sink.flushed_messages > 0


def test_flush_interval_zero_flushes_every_write_and_flush_is_explicit(tmp_path):
    with Writer(tmp_path / "a.mcap", flush_interval=0) as writer:
        for j in range(3):
            writer.write("/sampler/temperature", {"iteration": j, "temperature": 1.0})
            assert writer.flushed_messages == j + 1
    with Writer(tmp_path / "b.mcap", flush_interval=3600) as writer:
        writer.write("/sampler/temperature", {"iteration": 0, "temperature": 1.0})
        assert writer.flushed_messages == 0
        writer.flush()
        assert writer.flushed_messages == 1


def test_finish_is_idempotent_and_runs_on_error(tmp_path):
    path = tmp_path / "a.mcap"
    with pytest.raises(ZeroDivisionError), Writer(path) as writer:
        writer.write("/sampler/temperature", {"iteration": 0, "temperature": 1.0})
        raise ZeroDivisionError("a failure inside the with block")
    writer.finish()
    writer.close()
    rec = read(path)
    assert rec.truncated is False and len(rec["/sampler/temperature"]) == 1
    with pytest.raises(RecordingError, match="already finished"):
        writer.write("/sampler/temperature", {"iteration": 1, "temperature": 1.0})


@pytest.mark.parametrize("sink_factory", [lambda p: Writer(p), lambda p: MemorySink()])
def test_unknown_topic_and_unencodable_payload(tmp_path, sink_factory):
    with sink_factory(tmp_path / "a.mcap") as sink:
        with pytest.raises(RecordingError, match="unknown topic '/nope'"):
            sink.write("/nope", {})
        with pytest.raises(RecordingError, match="cannot encode a /sampler/temperature message"):
            sink.write("/sampler/temperature", {"iteration": 0, "temperature": object()})


def test_existing_output_is_never_overwritten(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(KamlogError, match=f"{path}: already exists"):
        Writer(path)
    assert path.read_bytes() == b"precious"
    with Writer(path, overwrite=True) as writer:
        writer.write("/sampler/temperature", {"iteration": 0, "temperature": 1.0})
    assert len(read(path)["/sampler/temperature"]) == 1


def test_missing_folder_only_created_when_asked(tmp_path):
    path = tmp_path / "a" / "b" / "run.mcap"
    with pytest.raises(KamlogError, match=r"folder .* does not exist"):
        Writer(path)
    assert not (tmp_path / "a").exists()
    Writer(path, parents=True).finish()
    assert read(path).truncated is False
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(KamlogError, match=str(blocker)):
        Writer(blocker / "run.mcap", parents=True)


@pytest.mark.parametrize("content", [b"", b"hello, world\n", b"\x89MCAP", b"PK\x03\x04" + bytes(100)])
def test_non_mcap_input_one_clear_line(tmp_path, content):
    path = tmp_path / "not.mcap"
    path.write_bytes(content)
    for reader in (read, kamlog.read, lambda p: list(iter_messages(p)), validate):
        with pytest.raises(RecordingError) as info:
            reader(path)
        message = str(info.value)
        assert message == f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)"
        assert "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match=r"missing.mcap: cannot open \(No such file"):
        read(tmp_path / "missing.mcap")


def test_foreign_mcap_is_refused(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        writer = PlainMcapWriter(f)
        writer.start(profile="", library="someone else")
        sid = writer.register_schema("Point", "jsonschema", json.dumps({"type": "object"}).encode())
        cid = writer.register_channel("/sampler/temperature", "json", sid)
        writer.add_message(cid, log_time=1, data=b'{"temperature": 1}', publish_time=1)
        writer.finish()
    with pytest.raises(RecordingError) as info:
        read(path)
    assert str(info.value) == f"{path}: an MCAP file not written by kamlog (profile '', library 'someone else')"
    # cut, so that only the linear reader sees it: still refused, not reported as a truncated run
    cut = tmp_path / "foreign-cut.mcap"
    cut.write_bytes(path.read_bytes()[:-40])
    with pytest.raises(RecordingError, match="not written by kamlog"):
        read(cut)


def test_rerun_accepts_the_file(recorded):
    """An independent reader (Rerun's Rust MCAP reader) opens the file and sees our channels."""
    path, written = recorded
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun, "the rerun CLI ships with rerun-sdk, a kamlog dependency"
    done = subprocess.run([rerun, "mcap", "info", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "Profile                  kamlog" in done.stdout
    assert f"Messages                 {len(written)}" in done.stdout
    for topic, schema in load_schemas().items():
        count = sum(1 for t, _ in written if t == topic)
        line = next(line for line in done.stdout.splitlines() if f" {topic} " in line)
        assert line.split()[2] == str(count) and schema["title"] in line and "jsonschema / json" in line


@pytest.mark.parametrize("sink_factory", [lambda p: Writer(p), lambda p: MemorySink()])
def test_write_many_is_all_or_nothing(tmp_path, sink_factory):
    path = tmp_path / "a.mcap"
    with sink_factory(path) as sink:
        sink.write_many([("/sampler/temperature", {"iteration": 0, "temperature": 1.0})], sequence=0)
        with pytest.raises(RecordingError, match="cannot encode a /sampler/acceptance message"):
            sink.write_many(
                [
                    ("/sampler/temperature", {"iteration": 1, "temperature": 0.5}),
                    ("/sampler/acceptance", {"iteration": 1, "u": object()}),
                ],
                sequence=1,
            )
        with pytest.raises(RecordingError, match="unknown topic '/nope'"):
            sink.write_many([("/sampler/temperature", {"iteration": 1, "temperature": 0.5}), ("/nope", {})], sequence=1)
        sink.write_many([("/sampler/temperature", {"iteration": 2, "temperature": 0.25})], sequence=2)
        assert sink.messages_written == 2
    rec = read(path) if isinstance(sink, Writer) else sink.to_recording()
    assert rec["/sampler/temperature"]["iteration"].to_list() == [0, 2]
    assert rec["/sampler/acceptance"].is_empty()


def test_write_many_shares_one_log_time_and_sequence(tmp_path):
    path = tmp_path / "a.mcap"
    with Writer(path) as writer:
        writer.write_many(
            [
                ("/sampler/temperature", {"iteration": 7, "temperature": 1.0}),
                (
                    "/sampler/acceptance",
                    {
                        "iteration": 7,
                        "log_alpha": 0.0,
                        "u": 0.5,
                        "accepted": True,
                        "current": [0.0],
                        "log_density": 0.0,
                    },
                ),
            ],
            sequence=7,
        )
    with open(path, "rb") as f:
        messages = [m for _, _, m in make_reader(f).iter_messages()]
    assert len(messages) == 2
    assert len({m.log_time for m in messages}) == 1 and {m.sequence for m in messages} == {7}

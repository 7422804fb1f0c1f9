"""The MCAP format layer on its own: ``StreamWriter`` writes any binary stream, mcap's reader reads it back."""

from __future__ import annotations

from io import BytesIO

import orjson
import pytest
from mcap.reader import make_reader

from kamlog.errors import RecordingError
from kamlog.recording.format.scanner import scan
from kamlog.recording.format.stream_writer import StreamWriter


def _written(chunk_size: int) -> bytes:
    stream = BytesIO()
    writer = StreamWriter(stream, encode=orjson.dumps, chunk_size=chunk_size, zstd_level=1)
    writer.start("someone", "a test")
    writer.add_metadata("m", {"k": "v"})
    for topic in ("/a", "/b"):
        writer.register(
            topic,
            schema_name=topic,
            schema_encoding="jsonschema",
            schema_data=b"{}",
            message_encoding="json",
            metadata={},
        )
    for i in range(300):
        if writer.write_many([("/a", {"i": i}), ("/b", {"j": -i})], log_time_ns=i, sequence=i):
            writer.write_chunk(writer.close_chunk())
    writer.finish()
    return stream.getvalue()


@pytest.mark.parametrize("chunk_size", [256, 1 << 20])
def test_a_stream_written_by_the_format_layer_reads_back_with_mcaps_reader(chunk_size):
    reader = make_reader(BytesIO(_written(chunk_size)), validate_crcs=True)
    summary = reader.get_summary()
    assert summary.statistics.message_count == 600
    assert (summary.statistics.chunk_count > 1) == (chunk_size == 256)
    got = [(c.topic, orjson.loads(m.data), m.sequence) for _, c, m in reader.iter_messages(log_time_order=False)]
    assert got == [x for i in range(300) for x in (("/a", {"i": i}, i), ("/b", {"j": -i}, i))]
    assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [("m", {"k": "v"})]


def test_a_failed_message_leaves_the_open_chunk_as_it_was():
    stream = BytesIO()
    writer = StreamWriter(stream, encode=orjson.dumps, chunk_size=1 << 20, zstd_level=1)
    writer.start("someone", "a test")
    writer.register("/a", schema_name="a", schema_encoding="", schema_data=b"", message_encoding="json", metadata={})
    writer.write_many([("/a", {"i": 0})], log_time_ns=0, sequence=0)
    with pytest.raises(KeyError):
        writer.write_many([("/a", {"i": 1}), ("/nope", {})], log_time_ns=1, sequence=1)
    writer.finish()
    reader = make_reader(BytesIO(stream.getvalue()), validate_crcs=True)
    assert [orjson.loads(m.data) for _, _, m in reader.iter_messages()] == [{"i": 0}]


def test_the_scanner_checks_the_profile_only_when_asked(tmp_path):
    path = tmp_path / "f.mcap"
    path.write_bytes(_written(256))
    found = scan(path, profile=None, stream=True)
    assert not found.damaged and found.finished and len(found.stream or ()) == 600
    with pytest.raises(RecordingError, match=r"not written by kamlog \(profile 'someone'"):
        scan(path, profile="kamlog")

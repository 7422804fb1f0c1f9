"""kamlog's own MCAP write path, checked by independent readers and against mcap's own writer.

``recording.Writer`` builds message records itself (one ``struct`` pack per message) and closes
chunks, message indexes, statistics and the summary with mcap's record classes. These tests read its
files with mcap's indexed reader (messages and ``get_summary``), mcap's stream reader with CRC
validation, Rerun's Rust reader (``rerun mcap info`` / ``check``), and compare its bytes with the file
mcap's ``Writer`` writes for the same stream.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
import zlib
from collections import Counter
from io import BytesIO
from pathlib import Path

import mcap
import numpy as np
import orjson
import pytest
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from test_recording import METADATA, message_stream

import kamlog
from kamlog import recording
from kamlog.errors import RecordingError
from kamlog.recording import PROFILE, Writer, encode, load_schemas, read
from kamlog.recording.format import scanner

LATE_METADATA = {"note": {"written": "after messages"}}


def scripted(seed: int = 3, iterations: int = 80):
    """``(topic, payload, log_time, sequence, action)``: a run stream with explicit flushes and late metadata.

    Log times are not monotonic on purpose (a message index keeps write order; chunk and file times
    are minima and maxima), and one message is larger than the small chunk size used below.
    """
    rng = np.random.default_rng(seed)
    out = []
    for k, (topic, payload) in enumerate(message_stream(rng, iterations=iterations, burn_in=iterations // 3)):
        action = "flush" if k % 97 == 96 else "metadata" if k == 150 else None
        out.append((topic, payload, 10_000 + 7 * k - (k % 5) * 3, k // 5, action))
    return out


def write_kamlog(path: Path, stream, **kwargs) -> None:
    with Writer(path, metadata=METADATA, flush_interval=3600, **kwargs) as writer:
        for topic, payload, log_time, sequence, action in stream:
            writer.write(topic, payload, log_time_ns=log_time, sequence=sequence)
            if action == "flush":
                writer.flush()
            elif action == "metadata":
                for name, data in LATE_METADATA.items():
                    writer.add_metadata(name, data)


def write_with_mcap_library(path: Path, stream, *, chunk_size: int) -> None:
    """The same stream through mcap's own Writer, driven the way kamlog's Writer behaves."""
    with open(path, "wb") as f:
        writer = McapWriter(f, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile=PROFILE, library=f"kamlog {kamlog.__version__}; mcap {mcap.__version__}")
        for name, data in METADATA.items():
            writer.add_metadata(name, data)
        channels = {}
        for topic, schema in load_schemas().items():
            schema_id = writer.register_schema(name=schema["title"], encoding="jsonschema", data=orjson.dumps(schema))
            channels[topic] = writer.register_channel(
                topic=topic,
                message_encoding="json",
                schema_id=schema_id,
                metadata={"schema_version": str(schema["x-kamlog-version"])},
            )
        for topic, payload, log_time, sequence, action in stream:
            writer.add_message(
                channels[topic], log_time=log_time, data=encode(payload), publish_time=log_time, sequence=sequence
            )
            if action == "flush":
                writer.flush()
            elif action == "metadata":
                for name, data in LATE_METADATA.items():
                    writer.add_metadata(name, data)
        writer.finish()


@pytest.fixture(scope="module")
def stream():
    return scripted()


@pytest.fixture(scope="module")
def written(tmp_path_factory, stream):
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    write_kamlog(path, stream, chunk_size=4096)
    return path


def test_bytes_equal_mcaps_own_writer(tmp_path, stream, monkeypatch):
    """With mcap's compression level (zstd 3), the file is mcap's writer's file, byte for byte.

    Same records in the same order: schemas and channels opening the first chunk, chunks closed at
    the same sizes and flushes, message indexes in first-message order, metadata where it was added,
    the same summary groups; kamlog also fills the data-section CRC (mcap's enable_data_crcs).
    """
    monkeypatch.setattr(recording.writer, "ZSTD_LEVEL", 3)
    ours, theirs = tmp_path / "ours.mcap", tmp_path / "theirs.mcap"
    for chunk_size in (4096, 1 << 20):
        write_kamlog(ours, stream, chunk_size=chunk_size, overwrite=True)
        write_with_mcap_library(theirs, stream, chunk_size=chunk_size)
        a, b = ours.read_bytes(), theirs.read_bytes()
        assert len(a) == len(b) and a == b, chunk_size


def test_mcap_indexed_reader_reads_every_message(written, stream):
    with open(written, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header() == Header(PROFILE, f"kamlog {kamlog.__version__}; mcap {mcap.__version__}")
        back = [
            (c.topic, m.data, m.log_time, m.publish_time, m.sequence)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]
        assert back == [(t, encode(p), lt, lt, s) for t, p, lt, s, _ in stream]
        by_time = [m.log_time for _, _, m in reader.iter_messages()]
        assert by_time == sorted(lt for _, _, lt, _, _ in stream)
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == list({**METADATA, **LATE_METADATA}.items())


def test_mcap_summary_matches_what_was_written(written, stream):
    flushes = sum(1 for *_, action in stream if action == "flush")
    with open(written, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = load_schemas()
    stats = summary.statistics
    counts = Counter(topic for topic, *_ in stream)
    topic_of = {cid: ch.topic for cid, ch in summary.channels.items()}
    assert [ch.topic for ch in summary.channels.values()] == list(schemas)
    assert [s.name for s in summary.schemas.values()] == [s["title"] for s in schemas.values()]
    assert all(
        orjson.loads(summary.schemas[ch.schema_id].data) == schemas[ch.topic] for ch in summary.channels.values()
    )
    assert stats.message_count == len(stream)
    assert (stats.schema_count, stats.channel_count, stats.metadata_count, stats.attachment_count) == (
        len(schemas),
        len(schemas),
        3,
        0,
    )
    assert stats.message_start_time == min(lt for _, _, lt, _, _ in stream)
    assert stats.message_end_time == max(lt for _, _, lt, _, _ in stream)
    assert {topic_of[cid]: n for cid, n in stats.channel_message_counts.items()} == dict(counts)
    assert stats.chunk_count == len(summary.chunk_indexes)
    assert stats.chunk_count > flushes + 1  # the 4 kB chunk size closes chunks between the flushes
    assert [m.name for m in summary.metadata_indexes] == ["run_config", "kamlog", "note"]

    data = written.read_bytes()
    seen: list[tuple[int, int, str, bytes]] = []  # (offset in chunk, chunk offset, topic, data)
    for index in summary.chunk_indexes:
        # The chunk record where the index says, with the sizes it says.
        opcode, length = struct.unpack_from("<BQ", data, index.chunk_start_offset)
        assert opcode == 0x06 and 9 + length == index.chunk_length
        chunk = Chunk.read(_stream(data[index.chunk_start_offset + 9 : index.chunk_start_offset + index.chunk_length]))
        assert (chunk.compression, len(chunk.data), chunk.uncompressed_size) == (
            index.compression,
            index.compressed_size,
            index.uncompressed_size,
        )
        records = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        assert zlib.crc32(records) == chunk.uncompressed_crc
        times = []
        for channel_id, offset in index.message_index_offsets.items():
            assert data[offset] == 0x07
            (length,) = struct.unpack_from("<Q", data, offset + 1)
            message_index = MessageIndex.read(_stream(data[offset + 9 : offset + 9 + length]))
            assert message_index.channel_id == channel_id and message_index.records
            for log_time, position in message_index.records:
                (record_length,) = struct.unpack_from("<Q", records, position + 1)
                message = Message.read(_stream(records[position + 9 :]), record_length)
                assert records[position] == 0x05 and (message.channel_id, message.log_time) == (channel_id, log_time)
                seen.append((position, index.chunk_start_offset, topic_of[channel_id], message.data))
                times.append(log_time)
        assert (index.message_start_time, index.message_end_time) == (min(times), max(times))
        last = max(index.message_index_offsets.values())
        assert index.message_index_length == last + 9 + struct.unpack_from("<Q", data, last + 1)[0] - (
            index.chunk_start_offset + index.chunk_length
        )
    # Every message is indexed exactly once; in file order the indexes give back the stream.
    seen.sort(key=lambda s: (s[1], s[0]))
    assert [(t, d) for _, _, t, d in seen] == [(t, encode(p)) for t, p, *_ in stream]


def _stream(data: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(data))


def test_stream_reader_with_crc_validation(written, stream):
    """mcap's linear reader checks each chunk's CRC and the data-section CRC (kamlog fills both)."""
    with open(written, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 for c in chunks)
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    assert data_end.data_section_crc != 0
    with open(written, "rb") as f:
        expanded = list(StreamReader(f, validate_crcs=True).records)
    messages = [r for r in expanded if isinstance(r, Message)]
    topic_of = {r.id: r.topic for r in expanded if isinstance(r, Channel)}
    assert [(topic_of[m.channel_id], m.data, m.sequence) for m in messages] == [
        (t, encode(p), s) for t, p, _, s, _ in stream
    ]
    # Schemas and channels (each schema, then its channel) open the first chunk; the summary repeats them.
    first = breakup_chunk(chunks[0], validate_crc=True)
    n = len(load_schemas())
    assert all(isinstance(r, Schema) for r in first[: 2 * n : 2]) and all(
        isinstance(r, Channel) for r in first[1 : 2 * n : 2]
    )
    assert isinstance(first[2 * n], Message)
    # The late metadata record sits between chunks, where it was added; the config before them all.
    kinds = [r.name if isinstance(r, Metadata) else type(r).__name__ for r in records]
    assert kinds[:3] == ["Header", "run_config", "kamlog"] and "note" in kinds
    assert "Chunk" in kinds[: kinds.index("note")] and "Chunk" in kinds[kinds.index("note") :]
    # The footer's CRC covers the summary section and the footer fields before the CRC.
    data = written.read_bytes()
    footer = next(r for r in records if isinstance(r, Footer))
    footer_at = len(data) - 8 - (1 + 8 + 8 + 8 + 4)
    assert footer.summary_crc == zlib.crc32(data[footer.summary_start : footer_at + 1 + 8 + 8 + 8]) != 0
    # The readers do check: a wrong chunk CRC and a wrong data-section CRC are both caught.
    with open(written, "rb") as f:
        chunk_start = make_reader(f).get_summary().chunk_indexes[1].chunk_start_offset
    data_end_at = footer.summary_start - (1 + 8 + 4)
    assert data[data_end_at] == 0x0F
    for at in (chunk_start + 9 + 8 + 8 + 8, data_end_at + 9):  # the u32 CRC fields
        broken = bytearray(data)
        broken[at] ^= 0xFF
        with pytest.raises(CRCValidationError):
            list(StreamReader(BytesIO(bytes(broken)), validate_crcs=True).records)


def _rerun() -> str:
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun, "the rerun CLI ships with rerun-sdk, a kamlog dependency"
    return rerun


def test_rerun_info_and_check(written, stream):
    counts = Counter(topic for topic, *_ in stream)
    with open(written, "rb") as f:
        summary = make_reader(f).get_summary()
    info = subprocess.run([_rerun(), "mcap", "info", str(written)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    assert f"Messages                 {len(stream)}" in info.stdout
    assert f"Chunks\n  Count                    {len(summary.chunk_indexes)}\n" in info.stdout
    for topic in load_schemas():
        line = next(line for line in info.stdout.splitlines() if f" {topic} " in line)
        assert line.split()[2] == str(counts[topic]), line
    check = subprocess.run([_rerun(), "mcap", "check", str(written)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr
    chunks_with = Counter(cid for index in summary.chunk_indexes for cid in index.message_index_offsets)
    for cid, channel in summary.channels.items():
        if counts[channel.topic]:
            line = next(line for line in check.stdout.splitlines() if f" {channel.topic}" in line)
            status, channel_id, chunks = line.split()[:3]
            assert (status, int(channel_id), int(chunks)) == ("ok", cid, chunks_with[cid]), line


def test_recording_without_messages(tmp_path):
    path = tmp_path / "empty.mcap"
    Writer(path, metadata=METADATA, topics=["/run/config", "/run/summary"]).finish()
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert list(reader.iter_messages()) == []
    assert [c.topic for c in summary.channels.values()] == ["/run/config", "/run/summary"]
    assert summary.statistics.message_count == summary.statistics.chunk_count == 0 and not summary.chunk_indexes
    with open(path, "rb") as f:
        assert any(isinstance(r, DataEnd) for r in StreamReader(f, validate_crcs=True).records)
    rec = read(path)
    assert rec.truncated is False and list(rec) == ["/run/config", "/run/summary"] and rec.metadata == METADATA


def test_flush_without_open_messages_writes_no_chunk(tmp_path):
    path = tmp_path / "a.mcap"
    with Writer(path, flush_interval=3600) as writer:
        writer.flush()
        writer.write("/sampler/temperature", {"iteration": 0, "temperature": 1.0}, log_time_ns=5)
        writer.flush()
        writer.flush()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) == 1 and summary.statistics.message_count == 1


def test_out_of_range_fields_are_refused_without_damage(tmp_path):
    path = tmp_path / "a.mcap"
    with Writer(path) as writer:
        writer.write(
            "/sampler/temperature", {"iteration": 0, "temperature": 1.0}, log_time_ns=np.int64(3), sequence=np.int64(0)
        )
        message = r"cannot write a /sampler/temperature message: {} must be an integer in \[0, 2\*\*{}\) \(got {}\)"
        for log_time_ns, sequence, expected in [
            (-1, 0, ("log_time_ns", 64, "-1")),
            (1.5, 0, ("log_time_ns", 64, "1.5")),
            (None, 2**32, ("sequence", 32, "4294967296")),
            (7, -1, ("sequence", 32, "-1")),
        ]:
            with pytest.raises(RecordingError, match=message.format(*expected)):
                writer.write(
                    "/sampler/temperature",
                    {"iteration": 1, "temperature": 1.0},
                    log_time_ns=log_time_ns,
                    sequence=sequence,
                )
        writer.write("/sampler/temperature", {"iteration": 2, "temperature": 0.5}, log_time_ns=4, sequence=2)
    with open(path, "rb") as f:
        back = [(m.log_time, m.sequence, m.data) for _, _, m in make_reader(f, validate_crcs=True).iter_messages()]
    assert back == [(3, 0, b'{"iteration":0,"temperature":1.0}'), (4, 2, b'{"iteration":2,"temperature":0.5}')]


def test_chunk_size_closes_chunks_and_oversized_messages_get_their_own(tmp_path):
    path = tmp_path / "a.mcap"
    big = {
        "iteration": 0,
        "kind": "final",
        "indices": None,
        "states": np.ones((300, 7)),
        "kernel_width": 0.5,
        "nu2": 0.9,
    }
    with Writer(path, chunk_size=2000, flush_interval=3600) as writer:
        writer.write("/sampler/subsample", big, log_time_ns=1)  # opens the first chunk with the schemas
        for j in range(100):
            writer.write("/sampler/temperature", {"iteration": j, "temperature": 1.0}, log_time_ns=2 + j)
        writer.write("/sampler/subsample", big, log_time_ns=200)
        writer.write("/sampler/temperature", {"iteration": 100, "temperature": 1.0}, log_time_ns=201)
        flushed_before_finish = writer.flushed_messages
    assert 0 < flushed_before_finish < 103
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert len(list(reader.iter_messages())) == 103
    sizes = [c.uncompressed_size for c in summary.chunk_indexes]
    assert sizes[0] > 2000 and all(s <= 2000 + 100 for s in sizes[1:-2])
    assert sum(summary.statistics.channel_message_counts.values()) == 103
    big_chunk = [c for c in summary.chunk_indexes if c.message_start_time <= 200 <= c.message_end_time]
    assert len(big_chunk) == 1 and big_chunk[0].uncompressed_size > 300 * 7 * 3


@pytest.mark.parametrize("writer", ["kamlog", "mcap"])
def test_read_through_the_index_equals_the_record_by_record_read(tmp_path, stream, monkeypatch, writer):
    """``read`` slices messages out of the chunks by the summary's index; it must give what the
    record-by-record path gives, on kamlog's file and on mcap's writer's file of the same stream."""
    path = tmp_path / "run.mcap"
    if writer == "kamlog":
        write_kamlog(path, stream, chunk_size=4096)
    else:
        write_with_mcap_library(path, stream, chunk_size=4096)
    assert recording.read_indexed(path) is not None
    fast = read(path)
    only = read(path, topics=["/sampler/temperature", "/sim/contacts"])
    monkeypatch.setattr(recording.reader, "read_indexed", lambda *args, **kwargs: None)
    slow = read(path)
    assert set(fast) == set(slow) and fast.metadata == slow.metadata and fast.library == slow.library
    assert fast.truncated is slow.truncated is False
    for topic in slow:
        assert fast[topic].equals(slow[topic]), topic
        assert len(fast[topic]) == sum(t == topic for t, *_ in stream), topic
    assert set(only) == {"/sampler/temperature", "/sim/contacts"} and only["/sim/contacts"].equals(
        slow["/sim/contacts"]
    )


# Hand-made files for the scanner's rarer paths, written by mcap's own Writer and read back by mcap's
# own StreamReader as the reference.


def _mcap_file(
    path: Path,
    messages,
    *,
    chunked: bool,
    repeat_channels: bool = True,
    miscount: str | None = None,
    data_crcs: bool = True,
    unindexed_chunk: int | None = None,
):
    """``messages`` ``[(topic, data, log_time, sequence)]`` through mcap's Writer; ``miscount``: the summary's
    statistics count one message too many on that topic; ``unindexed_chunk``: the summary leaves out that
    chunk's index (the summary CRC still matches either way)."""
    with open(path, "wb") as f:
        writer = McapWriter(
            f,
            chunk_size=256,
            use_chunking=chunked,
            repeat_channels=repeat_channels,
            repeat_schemas=repeat_channels,
            enable_data_crcs=data_crcs,
        )
        writer.start(profile=PROFILE, library="mcap's Writer")
        ids = {}
        for topic in dict.fromkeys(t for t, *_ in messages):
            schema_id = writer.register_schema(name=topic, encoding="jsonschema", data=b"{}")
            ids[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
        for topic, data, log_time, sequence in messages:
            writer.add_message(ids[topic], log_time=log_time, data=data, publish_time=log_time, sequence=sequence)
        if miscount is not None:
            statistics = writer._Writer__statistics  # type: ignore[attr-defined]  # mcap keeps it private
            statistics.channel_message_counts[ids[miscount]] += 1
            statistics.message_count += 1
        if unindexed_chunk is not None:
            del writer._Writer__chunk_indices[unindexed_chunk]  # type: ignore[attr-defined]  # private too
        writer.finish()


def _reference(data: bytes) -> dict[int, list[bytes]]:
    """``{channel id: [message data]}`` in file order, by mcap's StreamReader (CRCs checked)."""
    out: dict[int, list[bytes]] = {}
    for record in StreamReader(BytesIO(data), validate_crcs=True).records:
        if isinstance(record, Message):
            out.setdefault(record.channel_id, []).append(record.data)
    return out


def _top_level(data: bytes) -> list[tuple[int, int, int]]:
    """``(offset, opcode, end)`` of the data section's records, framed by hand."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode, pos + 9 + length))
        if opcode == 0x02:  # the footer
            break
        pos += 9 + length
    return out


UNCHUNKED = [
    ("/a", b'{"k": 1}', 10, 1),
    ("/b", b"", 11, 1),  # a message with no data at all: valid MCAP, never written by kamlog
    ("/a", b'{"k": 2}', 12, 2),
    ("/b", b'{"k": 3}', 13, 2),
]


@pytest.mark.parametrize("variant", ["summary without channels", "cut before its DataEnd"])
def test_top_level_channels_and_messages_outside_chunks_are_read_as_mcaps_reader_reads_them(tmp_path, variant):
    """mcap's Writer without chunking puts Schema, Channel and Message records straight into the data
    section. When the summary does not repeat the channels (or the file is cut before it), only those
    top-level Channel records say which channel a message is on; a message with empty data is kept."""
    path = tmp_path / "unchunked.mcap"
    _mcap_file(path, UNCHUNKED, chunked=False, repeat_channels=False)
    data = path.read_bytes()
    expected = _reference(data)
    assert sorted(map(len, expected.values())) == [2, 2] and expected[2][0] == b""
    if variant == "cut before its DataEnd":
        (data_end,) = [pos for pos, opcode, _ in _top_level(data) if opcode == 0x0F]
        path.write_bytes(data[:data_end])
    contents = scanner.scan(path)
    assert contents.problems == [] and contents.truncated is (variant != "summary without channels")
    assert {cid: channel.topic for cid, channel in contents.channels.items()} == {1: "/a", 2: "/b"}
    assert contents.data == expected
    assert {cid: s.tolist() for cid, s in contents.sequences.items()} == {1: [1, 2], 2: [1, 2]}


def test_a_chunk_that_ends_exactly_where_a_cut_file_ends_is_found_again_after_damage(tmp_path, written):
    """A file cut right after its last chunk (its message indexes gone), with the chunk before it
    damaged (an unknown opcode): the pass resynchronises by searching for a chunk, and the last chunk,
    ending exactly at the end of the file, is read; only the damaged chunk's messages are lost."""
    data = written.read_bytes()
    records = _top_level(data)
    chunk_records = [(pos, end) for pos, opcode, end in records if opcode == 0x06]
    assert len(chunk_records) >= 3
    (damaged, _), (last, last_end) = chunk_records[-2], chunk_records[-1]
    cut = bytearray(data[:last_end])
    cut[damaged] = 0x7F
    path = tmp_path / "cut.mcap"
    path.write_bytes(bytes(cut))
    # mcap's reader on the intact file, chunk by chunk: what every chunk but the damaged one holds.
    chunks = [r for r in StreamReader(BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk)]
    expected: dict[int, list[bytes]] = {}
    for k, chunk in enumerate(chunks):
        if k != len(chunk_records) - 2:
            for record in breakup_chunk(chunk, validate_crc=True):
                if isinstance(record, Message):
                    expected.setdefault(record.channel_id, []).append(record.data)
    contents = scanner.scan(path)
    assert contents.truncated
    assert contents.problems == [
        f"byte {damaged}: an unknown record (opcode 0x7f); resumed at the chunk at byte {last}"
    ]
    assert contents.data == expected


def test_a_summary_that_miscounts_the_messages_of_intact_chunks_is_a_problem(tmp_path):
    """Every chunk intact, but the summary's statistics (under a matching CRC) count one message more on
    one channel than the chunks hold: the messages are all read, and the mismatch is reported."""
    messages = [("/a" if k % 3 else "/b", orjson.dumps({"k": k}), 100 + k, k) for k in range(60)]
    path = tmp_path / "miscounted.mcap"
    _mcap_file(path, messages, chunked=True, miscount="/a")
    with open(path, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics is not None and len(summary.chunk_indexes) > 1
    assert summary.statistics.message_count == len(messages) + 1  # the file is what this test says it is
    contents = scanner.scan(path)
    assert contents.data == _reference(path.read_bytes()) and contents.lost_chunks == 0
    assert contents.problems == [
        f"the summary counts {len(messages) + 1} messages where the chunks hold {len(messages)}"
    ]


def test_a_top_level_message_too_short_for_its_fields_is_one_problem_not_an_exception(tmp_path):
    """A Message record outside chunks whose length cannot hold channel id, sequence and times (a damaged
    or foreign file) is reported and skipped; the messages around it are read."""
    path = tmp_path / "unchunked.mcap"
    _mcap_file(path, UNCHUNKED, chunked=False, repeat_channels=False)
    data = path.read_bytes()
    (data_end,) = [pos for pos, opcode, _ in _top_level(data) if opcode == 0x0F]
    short = struct.pack("<BQ", 0x05, 4) + b"\x01\x00\x00\x00"  # 4 bytes where 22 are the least
    path.write_bytes(data[:data_end] + short)
    contents = scanner.scan(path)
    assert contents.problems == [f"byte {data_end}: a malformed message record (ignored)"]
    assert contents.data == _reference(data)


def _chunk_record(name: bytes, records: bytes, *, name_length: int | None = None) -> bytes:
    """A Chunk record by hand: start and end time, uncompressed size and CRC (0: none), the compression's
    name (its length field may lie), the records."""
    body = struct.pack("<QQQI", 0, 0, len(records), 0)
    body += struct.pack("<I", len(name) if name_length is None else name_length) + name
    body += struct.pack("<Q", len(records)) + records
    return struct.pack("<BQ", 0x06, len(body)) + body


def _cut_unchunked(path: Path) -> tuple[bytes, int]:
    """The unchunked file of mcap's Writer, cut before its DataEnd: (its bytes, that cut)."""
    _mcap_file(path, UNCHUNKED, chunked=False, repeat_channels=False)
    data = path.read_bytes()
    (data_end,) = [pos for pos, opcode, _ in _top_level(data) if opcode == 0x0F]
    return data, data_end


def test_an_uncompressed_chunk_without_records_is_no_problem(tmp_path):
    """A Chunk with no records at all (valid MCAP: mcap's StreamReader reads it) after the messages of
    a cut file holds nothing and is not damage."""
    path = tmp_path / "empty_chunk.mcap"
    data, cut = _cut_unchunked(path)
    path.write_bytes(data[:cut] + _chunk_record(b"", b""))
    records = []
    with pytest.raises(EndOfFile):  # the cut: no footer
        for record in StreamReader(BytesIO(path.read_bytes()), emit_chunks=True).records:
            records.append(record)
    assert isinstance(records[-1], Chunk) and records[-1].data == b"" and records[-1].compression == ""
    contents = scanner.scan(path)
    assert contents.problems == [] and contents.lost_chunks == 0 and contents.truncated
    assert contents.data == _reference(data)


@pytest.mark.parametrize("name", ["past the end", "17 bytes"])
def test_a_chunk_whose_compression_name_runs_past_the_end_of_the_file_is_lost_not_an_exception(tmp_path, name):
    """The last record of a cut file, a Chunk whose compression name's length field (8, a plausible
    one) points past its record and the file, or whose name is longer than any compression's (17
    bytes): one problem, the chunk lost, the messages before it read."""
    path = tmp_path / "bad_chunk.mcap"
    data, cut = _cut_unchunked(path)
    bad = _chunk_record(b"zstd", b"", name_length=8) if name == "past the end" else _chunk_record(b"z" * 17, b"")
    path.write_bytes(data[:cut] + bad)
    contents = scanner.scan(path)
    assert contents.problems == [
        f"chunk 1 (byte {cut}): a chunk record with a malformed compression field; its messages are lost"
    ]
    assert contents.lost_chunks == 1 and contents.data == _reference(data)


def _header_record(profile: str = PROFILE, library: str = "by hand") -> bytes:
    body = struct.pack("<I", len(profile)) + profile.encode() + struct.pack("<I", len(library)) + library.encode()
    return struct.pack("<BQ", 0x01, len(body)) + body


@pytest.mark.parametrize(
    ("start", "message"),
    [
        (b"\x89MCAP0\r\n\x01\x10", "cut before the end of its header"),  # not even a record head
        (b"\x89MCAP0\r\n" + _header_record()[:-3], "cut before the end of its header"),  # the head's length runs past
        (b"\x89MCAP0\r\n" + struct.pack("<BQI", 0x01, 4, 200), "without a readable header"),  # a 200-byte string in 4
        (b"\x89MCAP0\r\n" + struct.pack("<BQ", 0x01, 0), "without a readable header"),  # whole, but empty
        (b"\x89MCAP0\r\n" + b"\x0c" + _header_record()[1:], "without a readable header"),  # Metadata first
    ],
)
def test_a_file_without_a_whole_readable_header_is_one_recording_error(tmp_path, start, message):
    """Before the header there is nothing to report damage in: each of these is one RecordingError
    saying which (mcap's own reader refuses them all too)."""
    path = tmp_path / "header.mcap"
    path.write_bytes(start)
    with pytest.raises(Exception):  # noqa: B017 - any of mcap's errors
        list(StreamReader(BytesIO(start)).records)
    with pytest.raises(RecordingError) as info:
        scanner.scan(path)
    assert str(info.value) == f"{path}: an MCAP file {message}"


def _chunk_groups(records: list[tuple[int, int, int]]) -> list[list[int]]:
    """[start, end] of each chunk together with the message indexes right after it."""
    groups: list[list[int]] = []
    for pos, opcode, end in records:
        if opcode == 0x06:
            groups.append([pos, end])
        elif opcode == 0x07 and groups and groups[-1][1] == pos:
            groups[-1][1] = end
    return groups


def test_two_chunks_found_swapped_are_put_back_in_iteration_order(tmp_path, written):
    """Two middle chunks, each with its message indexes, trade places (a cut file: no summary to find
    them by): the problem is reported and the messages come back in write order, as mcap's reader reads
    the file as written."""
    data = written.read_bytes()
    records = _top_level(data)
    groups = _chunk_groups(records)
    (a, a_end), (b, b_end) = groups[2], groups[3]
    assert a_end == b  # adjacent
    (data_end,) = [pos for pos, opcode, _ in records if opcode == 0x0F]
    swapped = data[:a] + data[b:b_end] + data[a:a_end] + data[b_end:data_end]
    path = tmp_path / "swapped.mcap"
    path.write_bytes(swapped)
    contents = scanner.scan(path)
    assert contents.problems == ["chunks out of order (put back in iteration order)"] and contents.truncated
    assert contents.data == _reference(data)


def test_a_chunk_right_after_one_stray_byte_is_found_again(tmp_path, written):
    """One byte (an opcode kamlog never writes) inserted before a middle chunk of a cut file: the pass
    reports it and resumes at the very next byte, where the chunk starts; no message is lost."""
    data = written.read_bytes()
    records = _top_level(data)
    chunk_starts = [pos for pos, opcode, _ in records if opcode == 0x06]
    (data_end,) = [pos for pos, opcode, _ in records if opcode == 0x0F]
    at = chunk_starts[2]
    path = tmp_path / "stray.mcap"
    path.write_bytes(data[:at] + b"\x7f" + data[at:data_end])
    contents = scanner.scan(path)
    (problem,) = contents.problems
    assert problem.startswith(f"byte {at}: ") and problem.endswith(f"; resumed at the chunk at byte {at + 1}")
    assert contents.data == _reference(data) and contents.lost_chunks == 0


@pytest.mark.parametrize("data_crcs", [True, False])
def test_a_chunk_ending_in_a_message_with_empty_data_is_read_through_its_index(tmp_path, data_crcs):
    """The chunk's last message has no data, so it ends exactly where its fields do. With the
    data-section CRC (the index trusted) and without it (the index checked against the records) the
    index is used, and agrees: no problem."""
    path = tmp_path / "empty_last.mcap"
    _mcap_file(path, [("/a", b'{"k": 1}', 10, 1), ("/b", b"", 11, 1)], chunked=True, data_crcs=data_crcs)
    contents = scanner.scan(path)
    assert contents.problems == [] and contents.data == _reference(path.read_bytes())
    assert contents.data[2] == [b""]


def test_a_footer_pointing_outside_the_file_is_one_problem_and_the_data_is_read(tmp_path, written):
    """The footer's summary start edited to lie past the footer: the summary is ignored (one problem)
    and the data section is read up to its DataEnd."""
    data = bytearray(written.read_bytes())
    footer = len(data) - 8 - (1 + 8 + 8 + 8 + 4)
    assert data[footer] == 0x02
    struct.pack_into("<Q", data, footer + 9, len(data) * 2)
    path = tmp_path / "footer.mcap"
    path.write_bytes(bytes(data))
    contents = scanner.scan(path)
    assert contents.problems == ["the footer points outside the file (summary ignored)"]
    assert contents.data == _reference(written.read_bytes()) and not contents.finished


def test_a_file_cut_inside_a_record_head_is_a_cut_not_damage(tmp_path, written):
    """Cut 5 bytes into the head of the DataEnd record (less than an opcode and a length): truncated,
    every chunk before it read, no problem."""
    data = written.read_bytes()
    (data_end,) = [pos for pos, opcode, _ in _top_level(data) if opcode == 0x0F]
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: data_end + 5])
    contents = scanner.scan(path)
    assert contents.truncated and contents.problems == []
    assert contents.data == _reference(data)


def test_a_chunk_copied_right_after_itself_is_dropped_as_a_copy(tmp_path, written):
    """A middle chunk and its message indexes duplicated in place (a cut file): the copy is named and
    dropped, and every message is read once."""
    data = written.read_bytes()
    records = _top_level(data)
    groups = _chunk_groups(records)
    (a, a_end) = groups[2]
    (data_end,) = [pos for pos, opcode, _ in records if opcode == 0x0F]
    path = tmp_path / "copied.mcap"
    path.write_bytes(data[:a_end] + data[a:a_end] + data[a_end:data_end])
    contents = scanner.scan(path)
    assert contents.problems == [f"chunk 4 (byte {a_end}) is a copy of chunk 3 (dropped)"] and contents.truncated
    assert contents.data == _reference(data)


def test_a_chunk_record_too_short_for_its_fields_at_the_end_of_a_cut_file_is_lost_not_an_exception(tmp_path):
    """A 30-byte Chunk body (its fixed fields alone take 28, the name's length 4 more) as the last
    record of a cut file: one problem, not a read past the end of the file."""
    path = tmp_path / "short_chunk.mcap"
    data, cut = _cut_unchunked(path)
    path.write_bytes(data[:cut] + struct.pack("<BQ", 0x06, 30) + bytes(30))
    contents = scanner.scan(path)
    assert contents.problems == [
        f"chunk 1 (byte {cut}): a chunk record too short for its fields; its messages are lost"
    ]
    assert contents.lost_chunks == 1 and contents.data == _reference(data)


def _records(*records) -> bytes:
    """mcap's own serialisation of ``records`` (Schema, Channel, Message, ...), back to back."""
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


@pytest.mark.parametrize(
    ("name", "records", "problem"),
    [
        (b"lz4", b"", "compression 'lz4' (kamlog reads zstd or uncompressed chunks)"),
        # a message record whose length runs 90 bytes past the end of the chunk's records
        (b"", struct.pack("<BQ", 0x05, 100) + bytes(10), "its records end mid-record"),
        # three bytes where a record's 9-byte head would start
        (b"", b"\x05\x00\x00", "its records end mid-record"),
    ],
)
def test_a_chunk_kamlog_cannot_read_is_one_problem_and_lost(tmp_path, name, records, problem):
    """The last record of a cut file, a Chunk compressed with something other than zstd, or whose
    records stop inside a record: one problem naming why, the chunk lost, the messages before it read."""
    path = tmp_path / "unreadable_chunk.mcap"
    data, cut = _cut_unchunked(path)
    path.write_bytes(data[:cut] + _chunk_record(name, records))
    contents = scanner.scan(path)
    assert contents.problems == [f"chunk 1 (byte {cut}): {problem}; its messages are lost"]
    assert contents.lost_chunks == 1 and contents.data == _reference(data)


def test_a_schema_and_a_channel_inside_a_chunk_are_read_as_such(tmp_path):
    """A Chunk (uncompressed) holding a Schema, a Channel of it and a Message on it, after the messages
    of a cut file, as mcap's writer chunks a new topic: read without a problem, the message kept."""
    path = tmp_path / "chunk_with_channel.mcap"
    data, cut = _cut_unchunked(path)
    records = _records(
        Schema(id=20, name="extra", encoding="jsonschema", data=b"{}"),
        Channel(id=20, topic="/extra", message_encoding="json", schema_id=20, metadata={}),
        Message(channel_id=20, sequence=0, log_time=1, publish_time=1, data=b'{"x": 1}'),
    )
    path.write_bytes(data[:cut] + _chunk_record(b"", records))
    contents = scanner.scan(path)
    assert contents.problems == [] and contents.lost_chunks == 0
    assert contents.data == {**_reference(data), 20: [b'{"x": 1}']}
    assert isinstance(contents.schemas[20], Schema) and contents.schemas[20].name == "extra"
    assert isinstance(contents.channels[20], Channel) and contents.channels[20].topic == "/extra"


def test_a_summary_that_leaves_out_an_intact_chunk_is_a_problem(tmp_path):
    """Every chunk intact, but the summary (under a matching CRC) indexes one chunk fewer than the file
    holds: every message is read, from the chunks themselves, and the summary's mismatch is reported."""
    messages = [("/a", orjson.dumps({"k": k}), 100 + k, k) for k in range(60)]
    path = tmp_path / "unindexed.mcap"
    _mcap_file(path, messages, chunked=True, unindexed_chunk=1)
    with open(path, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    chunks = sum(opcode == 0x06 for _, opcode, _ in _top_level(path.read_bytes()))
    assert summary is not None and len(summary.chunk_indexes) == chunks - 1  # the file is what this test says
    contents = scanner.scan(path)
    assert contents.data == _reference(path.read_bytes()) and contents.lost_chunks == 0
    assert contents.problems == [
        f"the summary indexes {chunks - 1} chunk(s) where the file holds {chunks} at other places"
    ]


def test_a_footer_without_a_summary_ends_the_data_section(tmp_path):
    """A file whose Footer says "no summary" (summary start 0, as a writer without summary writes it),
    after DataEnd: a finished file, every message read, no problem, as mcap's reader reads it."""
    path = tmp_path / "no_summary.mcap"
    data, cut = _cut_unchunked(path)
    data_end = struct.pack("<BQI", 0x0F, 4, 0)  # DataEnd without a data CRC
    footer = struct.pack("<BQQQI", 0x02, 20, 0, 0, 0)
    whole = data[:cut] + data_end + footer + b"\x89MCAP0\r\n"
    path.write_bytes(whole)
    contents = scanner.scan(path)
    assert contents.problems == [] and not contents.truncated and contents.lost_chunks == 0
    assert contents.data == _reference(whole)


# --------------------------------------------------------------------------------------------------
# Every way the scanner and the chunk reader report damage, one hand-built file each.
#
# The files are assembled here byte by byte from the MCAP specification (records through mcap's own
# record classes where they are well formed, packed by hand where they are not; the CRCs computed
# here), and the messages expected from them are taken with mcap's own StreamReader. Each case reaches
# one ``raise`` or one reported problem of ``kamlog/recording/format/scanner.py`` or ``chunks.py`` and
# checks the exact sentence, what was lost and what was still read, so that a deleted ``raise``, a
# deleted ``problems.append``, a boundary moved by one or an opcode test negated shows up
# (docs/mutation.md; scripts/mutate.py runs this file for both modules).
# --------------------------------------------------------------------------------------------------

MAGIC = b"\x89MCAP0\r\n"
SCHEMA = Schema(id=1, name="a", encoding="jsonschema", data=b"{}")
CHANNEL = Channel(id=1, topic="/a", message_encoding="json", schema_id=1, metadata={})
SCHEMA_B = Schema(id=2, name="b", encoding="jsonschema", data=b"{}")
CHANNEL_B = Channel(id=2, topic="/b", message_encoding="json", schema_id=2, metadata={})


def rec(*records) -> bytes:
    """mcap's own serialisation of well-formed records, back to back."""
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


def raw(opcode: int, body: bytes) -> bytes:
    """A record by hand: opcode, the body's length (u64), the body."""
    return struct.pack("<BQ", opcode, len(body)) + body


def msg(sequence: int, channel: int = 1, data: bytes | None = None) -> Message:
    return Message(
        channel_id=channel,
        sequence=sequence,
        log_time=1000 + sequence,
        publish_time=1000 + sequence,
        data=b'{"k": %d}' % sequence if data is None else data,
    )


def chunk(
    inner: bytes,
    *,
    compression: str = "",
    crc: int | None = None,
    size: int | None = None,
    payload: bytes | None = None,
) -> bytes:
    """A Chunk record holding the records ``inner``: uncompressed or zstd, its CRC computed unless given,
    its uncompressed size ``len(inner)`` unless given; ``payload`` replaces the (compressed) records."""
    if payload is None:
        payload = zstandard.ZstdCompressor().compress(inner) if compression == "zstd" else inner
    record = Chunk(
        compression=compression,
        data=payload,
        message_start_time=0,
        message_end_time=0,
        uncompressed_crc=zlib.crc32(inner) if crc is None else crc,
        uncompressed_size=len(inner) if size is None else size,
    )
    return rec(record)


def message_offsets(inner: bytes) -> list[tuple[int, int, int]]:
    """``(channel id, log time, offset)`` of the Message records in ``inner``, framed per the spec."""
    out, pos = [], 0
    while pos < len(inner):
        opcode, length = struct.unpack_from("<BQ", inner, pos)
        if opcode == 0x05:
            channel, _sequence, log_time = struct.unpack_from("<HIQ", inner, pos + 9)
            out.append((channel, log_time, pos))
        pos += 9 + length
    return out


def indexes(
    inner: bytes, *, shift: int = 0, drop: int | None = None, channel_of=None, extra: int | None = None
) -> bytes:
    """The MessageIndex records of a chunk holding ``inner`` (one per channel, in first-message order).

    ``shift`` moves every offset, ``drop`` leaves out the message with that number (in record order),
    ``channel_of`` maps a channel id to the one the index names, ``extra`` adds an entry at that offset
    to the first channel's: damage for the tests below."""
    by_channel: dict[int, list[tuple[int, int]]] = {}
    for k, (channel, log_time, offset) in enumerate(message_offsets(inner)):
        if k != drop:
            by_channel.setdefault(channel, []).append((log_time, offset + shift))
    if extra is not None:
        next(iter(by_channel.values())).append((0, extra))
    return rec(
        *(MessageIndex(channel_id=(channel_of or {}).get(c, c), records=pairs) for c, pairs in by_channel.items())
    )


def mcap_file(
    data_records: list[bytes],
    *,
    summary: bool = True,
    summary_records=None,
    data_end: bool = True,
    data_crc: int | None = None,
    summary_crc: int | None = None,
    footer: bool = True,
) -> bytes:
    """MAGIC, Header, ``data_records``, DataEnd (its CRC computed unless ``data_crc`` is given), the
    summary (Schema and Channel records, Statistics and a ChunkIndex per chunk, or
    ``summary_records(offsets)`` given the offsets of the data records), Footer (its CRC computed
    unless given) and MAGIC. ``summary=False``: a footer without a summary; ``footer=False``: a cut file."""
    out = bytearray(MAGIC + rec(Header(profile="kamlog", library="by hand")))
    offsets = []
    for record in data_records:
        offsets.append(len(out))
        out += record
    if not footer:
        return bytes(out)
    if data_end:
        out += rec(DataEnd(data_section_crc=zlib.crc32(out) if data_crc is None else data_crc))
    summary_start = len(out)
    if summary:
        out += summary_records(offsets) if summary_records else default_summary(data_records, offsets)
    footer_at = len(out)
    body = struct.pack("<QQ", summary_start if summary else 0, footer_at if summary else 0)
    head = struct.pack("<BQ", 0x02, 20)
    crc = zlib.crc32(bytes(out[summary_start:]) + head + body) if summary else 0
    out += head + body + struct.pack("<I", crc if summary_crc is None else summary_crc) + MAGIC
    return bytes(out)


def default_summary(data_records: list[bytes], offsets: list[int]) -> bytes:
    """The summary a writer would write: schemas and channels, statistics, a ChunkIndex per chunk."""
    counts: dict[int, int] = {}
    chunk_indexes = []
    for record, offset in zip(data_records, offsets, strict=True):
        if record[0] != 0x06:
            continue
        inner = inner_records(record)
        for channel, _, _ in message_offsets(inner):
            counts[channel] = counts.get(channel, 0) + 1
        chunk_indexes.append(
            ChunkIndex(
                message_start_time=0,
                message_end_time=0,
                chunk_start_offset=offset,
                chunk_length=len(record),
                message_index_offsets={},
                message_index_length=0,
                compression="",
                compressed_size=len(inner),
                uncompressed_size=len(inner),
            )
        )
    statistics = Statistics(
        message_count=sum(counts.values()),
        schema_count=2,
        channel_count=2,
        attachment_count=0,
        metadata_count=0,
        chunk_count=len(chunk_indexes),
        message_start_time=0,
        message_end_time=0,
        channel_message_counts=counts,
    )
    return rec(SCHEMA, CHANNEL, SCHEMA_B, CHANNEL_B, statistics, *chunk_indexes)


def inner_records(chunk_record: bytes) -> bytes:
    """The (uncompressed) records of a well-formed uncompressed Chunk record."""
    (name_length,) = struct.unpack_from("<I", chunk_record, 9 + 28)
    start = 9 + 28 + 4 + name_length + 8
    return chunk_record[start:]


def reference(data: bytes, *, skip_chunks: tuple[int, ...] = ()) -> dict[int, list[bytes]]:
    """``{channel id: [message data]}`` of the file by mcap's StreamReader, chunk by chunk, leaving out the
    chunks numbered ``skip_chunks`` (from 0); the file's records must frame (a cut file is read to its cut)."""
    out: dict[int, list[bytes]] = {}
    k = 0
    try:
        for record in StreamReader(BytesIO(data), emit_chunks=True, validate_crcs=False).records:
            if isinstance(record, Chunk):
                if k not in skip_chunks:
                    for inner in breakup_chunk(record, validate_crc=False):
                        if isinstance(inner, Message):
                            out.setdefault(inner.channel_id, []).append(inner.data)
                k += 1
            elif isinstance(record, Message):
                out.setdefault(record.channel_id, []).append(record.data)
    except Exception:  # a cut file: mcap's reader stops where the bytes do
        pass
    return out


FIRST = rec(SCHEMA, CHANNEL, SCHEMA_B, CHANNEL_B)  # the records that open a first chunk
GOOD_INNER = FIRST + rec(msg(1), msg(2, channel=2), msg(3))
GOOD = chunk(GOOD_INNER) + indexes(GOOD_INNER)
SECOND_INNER = rec(msg(4), msg(5, channel=2))


def write(tmp_path, data: bytes):
    path = tmp_path / "hand.mcap"
    path.write_bytes(data)
    return path


def test_the_hand_built_files_are_valid_mcap(tmp_path):
    """The builder's finished file is read by mcap's indexed reader with every CRC checked: the cases
    below are damage to a valid file, not to the builder's own idea of one."""
    data = mcap_file([GOOD, chunk(SECOND_INNER) + indexes(SECOND_INNER)])
    reader = make_reader(BytesIO(data), validate_crcs=True)
    assert [m.sequence for _, _, m in reader.iter_messages(log_time_order=False)] == [1, 2, 3, 4, 5]
    assert len(reader.get_summary().chunk_indexes) == 2
    list(StreamReader(BytesIO(data), validate_crcs=True).records)
    path = write(tmp_path, data)
    contents = scanner.scan(str(path))  # a str path is a path too
    assert contents.path == path and contents.damaged is False and contents.stream is None
    assert contents.problems == [] and contents.finished and not contents.truncated
    assert contents.schemas == {1: SCHEMA, 2: SCHEMA_B} and contents.channels == {1: CHANNEL, 2: CHANNEL_B}
    assert (
        contents.data == reference(data) == {1: [b'{"k": 1}', b'{"k": 3}', b'{"k": 4}'], 2: [b'{"k": 2}', b'{"k": 5}']}
    )


@pytest.mark.parametrize("finished", [True, False], ids=["trusted index", "checked index"])
def test_a_valid_file_gives_every_messages_data_sequence_and_log_time_in_write_order(tmp_path, finished):
    """The finished file (its data-section CRC matches: the message index is trusted) and the same file
    cut before DataEnd (the index checked against the records) give the same: every message's data,
    sequence and log time in write order, as mcap's reader reads them."""
    data = mcap_file(TWO_CHUNKS, footer=finished)
    written = [msg(1), msg(2, channel=2), msg(3), msg(4), msg(5, channel=2)]  # as GOOD and SECOND_INNER hold them
    messages = [(m.channel_id, m.data, m.log_time, m.sequence) for m in written]
    whole = mcap_file(TWO_CHUNKS)
    by_mcap = make_reader(BytesIO(whole), validate_crcs=True).iter_messages(log_time_order=False)
    assert [(m.channel_id, m.data, m.log_time, m.sequence) for _, _, m in by_mcap] == messages
    contents = scanner.scan(write(tmp_path, data), stream=True)
    assert contents.problems == [] and contents.finished is finished and contents.truncated is not finished
    assert contents.stream == [(c, d, t) for c, d, t, _ in messages]
    assert {c: s.tolist() for c, s in contents.sequences.items()} == {1: [1, 3, 4], 2: [2, 5]}
    assert (contents.first_ns, contents.last_ns) == (1001, 1005)
    assert contents.expected_counts == ({1: 3, 2: 2} if finished else None)


@pytest.mark.parametrize("finished", [True, False], ids=["trusted index", "checked index"])
@pytest.mark.parametrize("topic", ["/a", "/b"])
def test_a_scan_of_one_topic_gives_that_topics_messages_only(tmp_path, finished, topic):
    """``topics``: the data and the stream of that topic's channel only, in write order, also from a chunk
    that holds none of its messages (the second holds only /a's)."""
    only_a = rec(msg(4), msg(5))
    data = mcap_file([GOOD, chunk(only_a) + indexes(only_a)], footer=finished)
    contents = scanner.scan(write(tmp_path, data), {topic}, stream=True)
    wanted = 1 if topic == "/a" else 2
    expected = [msg(1), msg(3), msg(4), msg(5)] if topic == "/a" else [msg(2, channel=2)]
    assert contents.problems == []
    assert contents.data == {wanted: [m.data for m in expected]}
    assert contents.stream == [(wanted, m.data, m.log_time) for m in expected]


# --------------------------------------------------------------------------------------------------
# A chunk that cannot be used: one problem naming why, the chunk lost, every other chunk read.
# --------------------------------------------------------------------------------------------------

SMALL = rec(msg(7))  # the records of the damaged chunk (one message on channel 1)


def _hand_chunk(*, name: bytes = b"", records: bytes = SMALL, records_length: int | None = None) -> bytes:
    body = struct.pack("<QQQI", 0, 0, len(records), 0) + struct.pack("<I", len(name)) + name
    body += struct.pack("<Q", len(records) if records_length is None else records_length) + records
    return raw(0x06, body)


_NO_SIZE = zstandard.ZstdCompressor(write_content_size=False).compress(SMALL)

LOST_CHUNKS = {
    "records length one short": (
        _hand_chunk(records_length=len(SMALL) - 1),
        "a chunk record whose records length disagrees with the record length",
    ),
    "a 16-byte compression name": (
        _hand_chunk(name=b"q" * 16),
        "compression 'qqqqqqqqqqqqqqqq' (kamlog reads zstd or uncompressed chunks)",
    ),
    "claims 2**31 + 1 bytes": (
        chunk(SMALL, compression="zstd", size=(1 << 31) + 1),
        "a chunk claiming 2147483649 bytes uncompressed",
    ),
    "claims 2**31 bytes, its frame says fewer": (
        chunk(SMALL, compression="zstd", size=1 << 31),
        "a zstd frame whose size disagrees with the chunk's uncompressed size",
    ),
    "frame size disagrees": (
        chunk(SMALL, compression="zstd", size=len(SMALL) + 1),
        "a zstd frame whose size disagrees with the chunk's uncompressed size",
    ),
    "frame without a size gives fewer bytes": (
        chunk(SMALL, compression="zstd", size=len(SMALL) + 5, payload=_NO_SIZE),
        f"{len(SMALL)} bytes uncompressed, the chunk says {len(SMALL) + 5}",
    ),
    "uncompressed, size one too many": (
        chunk(SMALL, size=len(SMALL) + 1),
        f"{len(SMALL)} bytes uncompressed, the chunk says {len(SMALL) + 1}",
    ),
    "wrong CRC": (chunk(SMALL, crc=zlib.crc32(SMALL) ^ 1), "CRC mismatch"),
    "wrong CRC, zstd": (chunk(SMALL, compression="zstd", crc=zlib.crc32(SMALL) ^ 1), "CRC mismatch"),
    "message too short": (
        chunk(raw(0x05, b"\x01\x00" + bytes(19))),
        "a message record too short for its fields",
    ),
    "malformed schema": (chunk(raw(0x03, b"\x05\x00" + struct.pack("<I", 200))), "a malformed schema record ("),
    "malformed channel": (chunk(raw(0x04, b"\x05\x00" + struct.pack("<I", 200))), "a malformed channel record ("),
    "metadata inside": (chunk(rec(Metadata(name="m", metadata={}))), "an unexpected record (opcode 0x0c) inside it"),
}


@pytest.mark.parametrize("case", list(LOST_CHUNKS))
def test_a_chunk_that_cannot_be_used_is_lost_with_one_problem_saying_why(tmp_path, case):
    """The second chunk of a cut file is damaged in one way: exactly one problem, naming the chunk, its
    byte and why; it is counted lost; the first chunk's messages are read as mcap's reader reads them."""
    bad, why = LOST_CHUNKS[case]
    data = mcap_file([GOOD, bad], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    (problem,) = contents.problems
    prefix = f"chunk 2 (byte {8 + len(rec(Header(profile='kamlog', library='by hand'))) + len(GOOD)}): "
    assert problem.startswith(prefix + why) and problem.endswith("; its messages are lost"), problem
    assert contents.damaged is True
    assert contents.lost_chunks == 1 and contents.truncated and not contents.finished
    assert contents.data == reference(data, skip_chunks=(1,)) == {1: [b'{"k": 1}', b'{"k": 3}'], 2: [b'{"k": 2}']}


def test_a_zstd_chunk_that_is_not_a_zstd_frame_is_lost(tmp_path):
    data = mcap_file([GOOD, chunk(SMALL, compression="zstd", payload=b"this is not a zstd frame")], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    (problem,) = contents.problems
    assert "zstd cannot decompress it (" in problem and problem.endswith("; its messages are lost")
    assert contents.lost_chunks == 1 and contents.data == reference(data, skip_chunks=(1,))


@pytest.mark.parametrize("compression", ["", "zstd"])
def test_a_chunk_without_a_crc_is_read_and_one_with_the_right_crc_too(tmp_path, compression):
    """CRC 0 means "not computed" (the spec): such a chunk is read; so is one whose CRC matches."""
    data = mcap_file(
        [chunk(GOOD_INNER, compression=compression, crc=0), chunk(SECOND_INNER, compression=compression)],
        footer=False,
    )
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.lost_chunks == 0
    assert contents.data == reference(data) and len(contents.data[1]) == 3


# --------------------------------------------------------------------------------------------------
# A message index that disagrees with its chunk: reported, the messages read from the chunk itself.
# --------------------------------------------------------------------------------------------------

INDEX_DAMAGE = {
    "offsets one byte late": dict(shift=1),
    "one message left out": dict(drop=1),
    "the last message left out": dict(drop=2),
    "another channel named": dict(channel_of={2: 9}),
    "an offset at the end of the records": dict(extra=len(GOOD_INNER)),
    "an offset past the end of the records": dict(extra=len(GOOD_INNER) + 1000),
    "an offset that overflows int64 with a message head added": dict(extra=(1 << 63) - 1),
}


@pytest.mark.parametrize("case", list(INDEX_DAMAGE))
@pytest.mark.parametrize("finished", [False, True])
def test_a_message_index_that_disagrees_with_its_chunk_is_a_problem_and_every_message_is_read(tmp_path, case, finished):
    """The first chunk's MessageIndex records point one byte off, leave out a message or name another
    channel; in a cut file, or a finished one whose data-section CRC then fails. The chunk's messages
    are read record by record (all of them, as mcap's reader reads them) and the index is reported."""
    damaged_index = indexes(GOOD_INNER, **INDEX_DAMAGE[case])
    first = chunk(GOOD_INNER) + damaged_index
    data = mcap_file([first, chunk(SECOND_INNER) + indexes(SECOND_INNER)], footer=finished, data_crc=1)
    contents = scanner.scan(write(tmp_path, data))
    at = 8 + len(rec(Header(profile="kamlog", library="by hand")))
    expected = [
        f"chunk 1 (byte {at}): its message index disagrees with its records (its messages were read from the chunk "
        "itself)"
    ]
    if finished:
        expected.append("the data section fails its CRC (DataEnd)")
    assert contents.problems == expected
    assert contents.lost_chunks == 0 and contents.data == reference(data)
    assert contents.data == {1: [b'{"k": 1}', b'{"k": 3}', b'{"k": 4}'], 2: [b'{"k": 2}', b'{"k": 5}']}


def test_two_message_indexes_for_one_channel_are_a_problem_and_every_message_is_read(tmp_path):
    inner = GOOD_INNER
    twice = indexes(inner) + rec(MessageIndex(channel_id=1, records=[(1001, message_offsets(inner)[0][2])]))
    data = mcap_file([chunk(inner) + twice], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    at = 8 + len(rec(Header(profile="kamlog", library="by hand")))
    assert contents.problems == [
        f"chunk 1 (byte {at}): its message index disagrees with its records (its messages were read from the chunk "
        "itself)"
    ]
    assert contents.data == reference(data)


def test_a_chunk_without_message_indexes_is_read_without_a_problem(tmp_path):
    """Message indexes are optional (the spec): a chunk without them is read record by record, silently."""
    data = mcap_file([chunk(GOOD_INNER), chunk(SECOND_INNER)], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.data == reference(data) and len(contents.data[2]) == 2


# --------------------------------------------------------------------------------------------------
# The footer, the summary and DataEnd.
# --------------------------------------------------------------------------------------------------

TWO_CHUNKS = [GOOD, chunk(SECOND_INNER) + indexes(SECOND_INNER)]
ALL = {1: [b'{"k": 1}', b'{"k": 3}', b'{"k": 4}'], 2: [b'{"k": 2}', b'{"k": 5}']}


def test_a_summary_that_fails_its_crc_is_ignored_and_the_data_section_read(tmp_path):
    data = mcap_file(TWO_CHUNKS, summary_crc=12345)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == ["the summary fails its CRC (summary ignored)"]
    assert not contents.finished and not contents.truncated and contents.expected_counts is None
    assert contents.data == reference(data) == ALL


def _summary_with(extra: bytes):
    return lambda offsets: default_summary(TWO_CHUNKS, offsets) + extra


@pytest.mark.parametrize(
    ("extra", "why"),
    [
        (b"\x0b\x00\x00\x00", "a summary record cut short"),  # 4 bytes where a record head takes 9
        (struct.pack("<BQ", 0x0B, 100) + bytes(10), "a summary record longer than the summary"),
        (raw(0x08, bytes(23)), "a chunk index record too short"),
        (raw(0x0B, bytes(5)), "error"),  # a Statistics record too short for its fields: struct.error
    ],
)
def test_a_summary_that_does_not_parse_is_ignored_and_the_data_section_read(tmp_path, extra, why):
    """A summary (under a matching CRC) that ends inside a record, holds a record running past its end,
    a ChunkIndex too short for the chunk's offset, or an unreadable Statistics record: one problem; the
    file is read as one without a summary, up to DataEnd."""
    data = mcap_file(TWO_CHUNKS, summary_records=_summary_with(extra))
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [f"the summary does not parse ({why}; summary ignored)"]
    assert not contents.finished and contents.expected_counts is None and contents.data == ALL


def test_a_chunk_index_of_24_bytes_gives_the_chunks_offset(tmp_path):
    """kamlog reads only the first 24 bytes of a ChunkIndex (start time, end time, the chunk's offset):
    a summary whose ChunkIndex records stop there is read, and every chunk is found where it says."""

    def summary(offsets):
        short = b"".join(raw(0x08, struct.pack("<QQQ", 0, 0, offset)) for offset in offsets)
        return rec(SCHEMA, CHANNEL, SCHEMA_B, CHANNEL_B) + short

    data = mcap_file(TWO_CHUNKS, summary_records=summary)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.finished and contents.data == ALL


def test_a_summary_that_places_a_chunk_elsewhere_is_a_problem(tmp_path):
    def summary(offsets):
        moved = [offsets[0], offsets[1] + 1]
        return b"".join(raw(0x08, struct.pack("<QQQ", 0, 0, offset)) for offset in moved)

    data = mcap_file(TWO_CHUNKS, summary_records=summary)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == ["the summary indexes 2 chunk(s) where the file holds 2 at other places"]
    assert contents.data == ALL


def test_the_summarys_schemas_and_channels_describe_chunks_that_do_not(tmp_path):
    """A file whose chunks hold only messages (their Schema and Channel records in the summary alone, as
    after a lost first chunk): the summary's describe them, each kind as what it is."""
    inner = rec(msg(1), msg(2, channel=2))
    data = mcap_file([chunk(inner) + indexes(inner)])
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == []
    assert contents.schemas == {1: SCHEMA, 2: SCHEMA_B} and contents.channels == {1: CHANNEL, 2: CHANNEL_B}
    assert contents.data == reference(data) == {1: [b'{"k": 1}'], 2: [b'{"k": 2}']}


def test_a_malformed_channel_in_the_summary_is_a_problem_and_its_messages_are_dropped(tmp_path):
    inner = rec(msg(1), msg(2, channel=2))
    bad_channel = raw(0x04, b"\x02\x00\x02\x00" + struct.pack("<I", 500))  # a topic of 500 bytes in 4

    def summary(offsets):
        return rec(SCHEMA, CHANNEL, SCHEMA_B) + bad_channel + raw(0x08, struct.pack("<QQQ", 0, 0, offsets[0]))

    data = mcap_file([chunk(inner) + indexes(inner)], summary_records=summary)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [
        "a malformed schema or channel record in the summary (ignored)",
        "1 message(s) on channel ids the file does not describe (dropped)",
    ]
    assert contents.channels == {1: CHANNEL} and contents.data == {1: [b'{"k": 1}']}
    assert list(contents.sequences) == [1]


@pytest.mark.parametrize("summary", [False, True])
def test_a_data_section_that_fails_its_crc_is_a_problem(tmp_path, summary):
    """DataEnd's CRC does not match the data section (a footer with or without a summary): one problem,
    every chunk still read (each checked against its own CRC)."""
    data = mcap_file(TWO_CHUNKS, summary=summary, data_crc=7)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == ["the data section fails its CRC (DataEnd)"]
    assert contents.data == ALL and contents.finished is summary and not contents.truncated


@pytest.mark.parametrize("summary", [False, True])
def test_a_data_section_without_a_crc_or_with_the_right_one_is_no_problem(tmp_path, summary):
    for crc in (0, None):
        data = mcap_file(TWO_CHUNKS, summary=summary, data_crc=crc)
        contents = scanner.scan(write(tmp_path, data))
        assert contents.problems == [] and contents.data == ALL and contents.finished is summary


def test_a_finished_file_without_dataend_is_a_problem(tmp_path):
    data = mcap_file(TWO_CHUNKS, data_end=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == ["the data section has no DataEnd record"]
    assert contents.finished and contents.data == ALL


def test_a_trusted_file_does_not_check_each_chunks_crc(tmp_path):
    """With the data-section CRC matching, a chunk's own CRC is not checked again (the CRC over the whole
    data section already covers its bytes): a chunk whose CRC field alone is wrong, the DataEnd CRC
    computed over it, is read. The same chunk in a cut file (no data-section CRC) is lost."""
    first = chunk(GOOD_INNER, crc=zlib.crc32(GOOD_INNER) ^ 1) + indexes(GOOD_INNER)
    data = mcap_file([first, TWO_CHUNKS[1]])
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.data == ALL
    cut = scanner.scan(write(tmp_path, mcap_file([first, TWO_CHUNKS[1]], footer=False)))
    assert cut.lost_chunks == 1 and cut.problems[0].endswith("CRC mismatch; its messages are lost")


def _ending_in(tail: bytes) -> bytes:
    """A cut file whose last record is a Message (outside chunks) whose data ends with ``tail``."""
    return mcap_file([*TWO_CHUNKS, rec(msg(6, data=b"x" * 4 + tail))], footer=False)


@pytest.mark.parametrize(
    ("head", "end"),
    [
        (struct.pack("<BQ", 0x02, 21), MAGIC),
        (struct.pack("<BQ", 0x0C, 20), MAGIC),
        (struct.pack("<BQ", 0x02, 20), b"\x89MCAP0\r\x00"),
    ],
    ids=["Footer opcode, length 21", "length 20, Metadata opcode", "a whole footer head, no magic after it"],
)
def test_a_cut_file_ending_like_a_footer_is_a_cut(tmp_path, head, end):
    """A cut file whose last bytes happen to look like the end of a finished file (the end of a message's
    data): the MCAP magic after the Footer's opcode but not its length, or its length but not its
    opcode, where a footer would start; or a whole footer head not followed by the magic: a cut, not a
    finished file, every message read."""
    whole = _ending_in(head + bytes(20) + end)
    footer_at = len(whole) - 8 - 29
    assert whole[footer_at : footer_at + 9] == head and whole.endswith(end)
    contents = scanner.scan(write(tmp_path, whole))
    assert contents.truncated and not contents.finished and contents.problems == []
    assert contents.data == reference(whole) == {**ALL, 1: [*ALL[1], b"x" * 4 + head + bytes(20) + end]}


# --------------------------------------------------------------------------------------------------
# Records of the data section.
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("opcode", "kind"), [(0x03, "schema"), (0x04, "channel"), (0x0C, "metadata")])
def test_a_malformed_top_level_record_is_one_problem_and_skipped(tmp_path, opcode, kind):
    """A Schema, Channel or Metadata record outside chunks whose strings run past its end: one problem
    naming its kind and byte; the chunks around it are read."""
    bad = raw(opcode, b"\x03\x00" + struct.pack("<I", 300) + b"abc")
    at = 8 + len(rec(Header(profile="kamlog", library="by hand"))) + len(GOOD)
    data = mcap_file([GOOD, bad, TWO_CHUNKS[1]], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [f"byte {at}: a malformed {kind} record (ignored)"]
    assert contents.data == ALL and contents.metadata == {}


def test_top_level_schema_channel_and_metadata_are_read(tmp_path):
    inner = rec(msg(1, channel=3))
    data = mcap_file(
        [
            rec(Schema(id=3, name="c", encoding="jsonschema", data=b"{}")),
            rec(Channel(id=3, topic="/c", message_encoding="json", schema_id=3, metadata={})),
            rec(Metadata(name="m", metadata={"key": "value"})),
            chunk(inner) + indexes(inner),
        ],
        footer=False,
    )
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.metadata == {"m": {"key": "value"}}
    assert contents.schemas[3].name == "c" and contents.channels[3].topic == "/c"
    assert contents.data == {3: [b'{"k": 1}']}


def test_messages_on_an_undescribed_channel_are_dropped_and_counted(tmp_path):
    inner = FIRST + rec(msg(1), msg(2, channel=9), msg(3, channel=9))
    data = mcap_file([chunk(inner) + indexes(inner)], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == ["2 message(s) on channel ids the file does not describe (dropped)"]
    assert contents.data == {1: [b'{"k": 1}']} and list(contents.sequences) == [1]


def test_messages_out_of_sequence_within_a_channel_are_kept_as_found_and_reported(tmp_path):
    inner = FIRST + rec(msg(2), msg(1))
    data = mcap_file([chunk(inner) + indexes(inner)], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [
        "chunks out of order (put back in iteration order)",
        "messages out of sequence within a channel (kept as found)",
    ]
    assert contents.data == reference(data) == {1: [b'{"k": 2}', b'{"k": 1}']}
    assert contents.sequences[1].tolist() == [2, 1]


def test_two_chunks_without_crcs_that_look_alike_are_both_read(tmp_path):
    """A copy is recognised by equal times, sizes and CRC; two CRC-less chunks of equal times and sizes
    may hold other messages (here they do), so both are read."""
    a, b = rec(msg(6)), rec(msg(7))
    assert len(a) == len(b)
    data = mcap_file([GOOD, chunk(a, crc=0) + indexes(a), chunk(b, crc=0) + indexes(b)], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.data == reference(data)
    assert contents.data[1] == [b'{"k": 1}', b'{"k": 3}', b'{"k": 6}', b'{"k": 7}']


def test_a_stray_byte_right_before_a_chunk_of_a_finished_file_resumes_at_that_chunk(tmp_path):
    """A stray byte right before the second chunk (its "length" then the chunk's first 8 bytes), the summary
    indexing the chunks where they are: the pass resumes at the very next byte, a chunk the summary
    knows, and reads every message."""
    records = [GOOD, b"\x7f", TWO_CHUNKS[1]]
    data = mcap_file(records)
    at = 8 + len(rec(Header(profile="kamlog", library="by hand"))) + len(GOOD)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [
        f"byte {at}: a record whose length runs past the end of the data; resumed at the chunk at byte {at + 1}"
    ]
    assert contents.data == ALL and contents.lost_chunks == 0


def test_a_chunk_with_messages_that_do_not_decode_is_dropped_only_in_a_damaged_file(tmp_path):
    """``message_ok`` refuses a message: in a file found damaged (another chunk lost) its chunk is
    dropped with one problem; in an intact file nothing is dropped."""
    odd = rec(msg(4, data=b"not json"))
    ok = lambda data: data.startswith(b"{")  # noqa: E731
    at = 8 + len(rec(Header(profile="kamlog", library="by hand"))) + len(GOOD)
    data = mcap_file([GOOD, chunk(odd) + indexes(odd), chunk(SMALL, crc=1)], footer=False)
    contents = scanner.scan(write(tmp_path, data), message_ok=ok)
    assert contents.problems[-1] == f"the chunk at byte {at} holds messages that do not decode; its messages are lost"
    assert len(contents.problems) == 2 and contents.lost_chunks == 2
    assert contents.data == {1: [b'{"k": 1}', b'{"k": 3}'], 2: [b'{"k": 2}']}
    intact = scanner.scan(write(tmp_path, mcap_file([GOOD, chunk(odd) + indexes(odd)], footer=False)), message_ok=ok)
    assert intact.problems == [] and intact.data[1][-1] == b"not json"


@pytest.mark.parametrize("short", [1, 10, 17])
def test_a_file_cut_inside_the_message_index_after_its_last_chunk_is_a_cut(tmp_path, short):
    """Cut ``short`` bytes before the end of the last chunk's (only) MessageIndex record: a cut, no
    problem, the chunk itself (whole) read with every message."""
    only_a = rec(msg(4), msg(5))
    data = mcap_file([GOOD, chunk(only_a) + indexes(only_a)], footer=False)
    contents = scanner.scan(write(tmp_path, data[:-short]))
    assert contents.truncated and contents.problems == [] and contents.lost_chunks == 0
    assert (
        contents.data == reference(data) == {1: [b'{"k": 1}', b'{"k": 3}', b'{"k": 4}', b'{"k": 5}'], 2: [b'{"k": 2}']}
    )


def test_a_message_index_that_lists_none_of_its_chunks_messages_is_a_problem(tmp_path):
    """A chunk followed by one MessageIndex record with no entries (6 bytes: a channel id and an empty
    list): the index disagrees with the chunk, which is read record by record."""
    empty_index = rec(MessageIndex(channel_id=1, records=[]))
    assert len(empty_index) == 9 + 6
    data = mcap_file([chunk(GOOD_INNER) + empty_index, TWO_CHUNKS[1]], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    at = 8 + len(rec(Header(profile="kamlog", library="by hand")))
    assert contents.problems == [
        f"chunk 1 (byte {at}): its message index disagrees with its records (its messages were read from the chunk "
        "itself)"
    ]
    assert contents.data == ALL


@pytest.mark.parametrize("pairs_length", [24, 8])
def test_a_message_index_whose_entries_are_not_whole_is_not_used_and_the_chunk_is_read(tmp_path, pairs_length):
    """A MessageIndex record whose list of (time, offset) pairs is 24 or 8 bytes long (not a multiple of
    16), its record length agreeing: not an exception; the chunk is read record by record, every message."""
    body = struct.pack("<HI", 1, pairs_length) + bytes(pairs_length)
    data = mcap_file([chunk(GOOD_INNER) + indexes(GOOD_INNER) + raw(0x07, body), TWO_CHUNKS[1]], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.data == ALL and contents.lost_chunks == 0


def test_messages_of_one_channel_with_equal_sequences_are_in_order(tmp_path):
    """Sequences per channel must never decrease; equal ones (two messages of one iteration) are in order."""
    inner = FIRST + rec(msg(3), msg(3), msg(4, channel=2), msg(4, channel=2))
    data = mcap_file([chunk(inner) + indexes(inner)], footer=False)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.sequences[1].tolist() == [3, 3]
    assert contents.data == reference(data)


def test_the_summarys_schemas_and_channels_are_parsed_only_for_channels_the_chunks_do_not_describe(tmp_path):
    """Schema and Channel records in the summary repeat those of the chunks; they are parsed only when the
    chunks do not describe the channels (a lost first chunk): with every channel described, an extra
    malformed Channel record there is never read, and the file reads without a problem."""
    bad_channel = raw(0x04, b"\x05\x00\x05\x00" + struct.pack("<I", 500))

    def summary(offsets):
        return default_summary(TWO_CHUNKS, offsets) + bad_channel

    data = mcap_file(TWO_CHUNKS, summary_records=summary)
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.finished and contents.data == ALL
    assert contents.channels == {1: CHANNEL, 2: CHANNEL_B}


# --------------------------------------------------------------------------------------------------
# The trusted index: a file whose data-section CRC matches is split through its message index alone.
# --------------------------------------------------------------------------------------------------


def _kamlog_file(path) -> None:
    with Writer(path, metadata=METADATA, chunk_size=4096, flush_interval=3600) as writer:
        for topic, payload in message_stream(np.random.default_rng(5), iterations=40, burn_in=10):
            writer.write(topic, payload)


@pytest.mark.parametrize("source", ["kamlog's Writer", "by hand", "empty data last"])
@pytest.mark.parametrize("topics", [None, "one", "absent from some chunks"])
def test_a_file_whose_data_crc_matches_is_split_through_its_trusted_index_only(tmp_path, monkeypatch, source, topics):
    """The point of the data-section CRC (docs/recordings.md): when it matches, each chunk is split through
    its message index alone (``split_trusted``), never by the checked split that compares the index with
    every record; the messages are those mcap's reader reads. Also for a chunk whose last message has no
    data (ending exactly at the chunk's end) and for topics that some chunks do not hold."""
    path = tmp_path / "trusted.mcap"
    if source == "kamlog's Writer":
        _kamlog_file(path)
    elif source == "by hand":  # the second chunk holds no /b message
        only_a = rec(msg(4), msg(5))
        path.write_bytes(mcap_file([GOOD, chunk(only_a) + indexes(only_a)]))
    else:
        inner = FIRST + rec(msg(1), msg(2, channel=2, data=b""))
        path.write_bytes(mcap_file([chunk(inner) + indexes(inner), TWO_CHUNKS[1]]))
    data = path.read_bytes()
    reader = make_reader(BytesIO(data), validate_crcs=True)
    by_mcap = [(c.topic, m.channel_id, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
    names = sorted({t for t, _, _ in by_mcap})
    wanted = None if topics is None else {names[0]} if topics == "one" else {names[-1]}
    checked = []
    real_split = scanner.chunks.split
    monkeypatch.setattr(scanner.chunks, "split", lambda *a, **k: checked.append(1) or real_split(*a, **k))
    contents = scanner.scan(path, wanted)
    assert contents.problems == [] and contents.finished and checked == []
    expected: dict[int, list[bytes]] = {}
    for topic, channel, payload in by_mcap:
        if wanted is None or topic in wanted:
            expected.setdefault(channel, []).append(payload)
    assert contents.data == expected


def test_a_file_too_large_for_memory_is_one_recording_error(tmp_path, monkeypatch):
    path = write(tmp_path, mcap_file(TWO_CHUNKS))

    def no_memory(self):
        raise MemoryError

    monkeypatch.setattr(type(path), "read_bytes", no_memory)
    with pytest.raises(RecordingError, match="too large to read into memory"):
        scanner.scan(path)


def test_a_footer_whose_summary_start_points_into_the_magic_is_outside_the_file(tmp_path):
    """The footer's summary start edited to byte 3 (inside the opening magic), its summary offset start
    left valid: the footer points outside the file (summary ignored), the data section read to DataEnd."""
    data = bytearray(mcap_file(TWO_CHUNKS))
    footer_at = len(data) - 8 - 29
    assert data[footer_at] == 0x02
    struct.pack_into("<Q", data, footer_at + 9, 3)
    contents = scanner.scan(write(tmp_path, bytes(data)))
    assert contents.problems == ["the footer points outside the file (summary ignored)"]
    assert not contents.finished and contents.data == ALL


def test_a_summary_ending_in_an_empty_record_of_an_extension_opcode_is_read(tmp_path):
    """Opcodes 0x80 and up are left to applications (the MCAP spec): a summary whose last record is one with
    an empty body (a bare 9-byte head) parses, and the file is finished without a problem."""
    data = mcap_file(TWO_CHUNKS, summary_records=_summary_with(raw(0x80, b"")))
    contents = scanner.scan(write(tmp_path, data))
    assert contents.problems == [] and contents.finished and contents.data == ALL


def test_without_dataend_to_vouch_for_the_data_each_chunks_crc_is_checked(tmp_path):
    """A finished file without DataEnd (so no data-section CRC) whose first chunk fails its own CRC: that
    chunk is lost, as in a cut file; without a data-section CRC nothing vouches for the chunks."""
    first = chunk(GOOD_INNER, crc=zlib.crc32(GOOD_INNER) ^ 1) + indexes(GOOD_INNER)
    data = mcap_file([first, TWO_CHUNKS[1]], data_end=False)
    contents = scanner.scan(write(tmp_path, data))
    at = 8 + len(rec(Header(profile="kamlog", library="by hand")))
    assert contents.problems == [
        f"chunk 1 (byte {at}): CRC mismatch; its messages are lost",
        "the data section has no DataEnd record",
    ]
    assert contents.lost_chunks == 1 and contents.data == {1: [b'{"k": 4}'], 2: [b'{"k": 5}']}


def test_a_trusted_index_pointing_into_the_last_bytes_of_its_chunk_is_declined_not_read_past(tmp_path):
    """A finished file whose data-section CRC matches, but whose MessageIndex (written wrong before the CRC
    was computed) has an entry two bytes before the chunk's end, at a byte that reads as a Message opcode:
    the trusted split declines it (a message head needs 31 bytes), the checked split reports the index,
    and every message is read."""
    inner = FIRST + rec(msg(1), msg(2, channel=2), msg(3, data=b'{"k": 3}\x05\x00'))
    assert inner[len(inner) - 2] == 0x05
    data = mcap_file([chunk(inner) + indexes(inner, extra=len(inner) - 2), TWO_CHUNKS[1]])
    contents = scanner.scan(write(tmp_path, data))
    at = 8 + len(rec(Header(profile="kamlog", library="by hand")))
    assert contents.problems == [
        f"chunk 1 (byte {at}): its message index disagrees with its records (its messages were read from the chunk "
        "itself)"
    ]
    assert contents.data == {1: [b'{"k": 1}', b'{"k": 3}\x05\x00', b'{"k": 4}'], 2: [b'{"k": 2}', b'{"k": 5}']}


def test_a_summary_without_a_summary_offset_section_is_read_as_intact(tmp_path):
    """The spec lets a writer leave out the Summary Offset section (its footer's offset is then 0), as
    mcap's own ``Writer(use_summary_offsets=False)`` does: the summary runs to the footer, and the file
    reads as intact, with mcap's reader's messages."""
    from mcap.writer import Writer as McapWriter

    path = tmp_path / "no_offsets.mcap"
    with open(path, "wb") as f:
        writer = McapWriter(f, use_summary_offsets=False)
        writer.start(profile="", library="test")
        schema = writer.register_schema("s", "jsonschema", b"{}")
        channel = writer.register_channel("/a", "json", schema)
        for k in range(3):
            writer.add_message(channel, log_time=k, data=f'{{"k": {k}}}'.encode(), publish_time=k, sequence=k)
        writer.finish()
    data = path.read_bytes()
    assert struct.unpack_from("<Q", data, len(data) - 8 - 4 - 8)[0] == 0  # the footer's offset section: none
    contents = scanner.scan(path)
    assert contents.problems == [] and not contents.truncated
    assert contents.data == _reference(data)


def test_a_malformed_message_index_is_reported_and_its_chunk_read_record_by_record(tmp_path, written):
    """A MessageIndex whose pairs do not fill its record (pairs length 8 short of it, no longer a
    multiple of 16) cannot be used: the chunk's messages are read from the chunk itself, all of them,
    and the index is named as a problem, not passed over in silence."""
    data = bytearray(written.read_bytes())
    records = _top_level(bytes(data))
    index = next(pos for pos, opcode, _ in records if opcode == 0x07)  # the first chunk's first MessageIndex
    (pairs_length,) = struct.unpack_from("<I", data, index + 9 + 2)
    struct.pack_into("<I", data, index + 9 + 2, pairs_length - 8)
    path = tmp_path / "bad_index.mcap"
    path.write_bytes(bytes(data))
    contents = scanner.scan(path)
    assert any(
        "a malformed message index" in problem and problem.startswith("chunk 1 ") for problem in contents.problems
    )
    assert contents.data == _reference(written.read_bytes())  # every message still read

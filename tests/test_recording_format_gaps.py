"""Every way the scanner and the chunk reader report damage, one hand-built file each.

The files are assembled here byte by byte from the MCAP specification (records through mcap's own
record classes where they are well formed, packed by hand where they are not; the CRCs computed
here), and the messages expected from them are taken with mcap's own StreamReader. Each case reaches
one ``raise`` or one reported problem of ``kamlog/recording/format/scanner.py`` or ``chunks.py``
and checks the exact sentence, what was lost and what was still read, so that a deleted ``raise``, a
deleted ``problems.append``, a boundary moved by one or an opcode test negated shows up
(docs/mutation.md).
"""

from __future__ import annotations

import struct
import zlib
from io import BytesIO

import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from kamlog.errors import RecordingError
from kamlog.recording.format import scanner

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
    import numpy as np
    from test_recording import METADATA, message_stream

    from kamlog.recording import Writer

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

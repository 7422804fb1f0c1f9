"""One chunk of a recording: decompressed, checked against its CRC, split into its message records.

:func:`chunk_head` parses a Chunk record's fixed fields, :func:`decompress` decompresses its records and
checks their size and CRC-32, :func:`split` splits them into messages through the chunk's MessageIndex
records (numpy, no Python loop) when those agree with the data, else record by record
(:func:`split_linear`) with the disagreement in ``Split.index_problem``; :func:`split_trusted` serves a file
whose data-section CRC matched. Anything wrong with the chunk itself (framing, compression, CRC) raises
:class:`ChunkError`: the chunk is lost and the reader goes on. The layout and the checks: docs/recordings.md.
"""

from __future__ import annotations

import dataclasses
import io
import struct
import zlib

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Schema

from kamlog.recording.format.records import RECORD_HEAD

# Plain ints for the loops and numpy comparisons below (an enum member is slower to look up).
_SCHEMA, _CHANNEL, _MESSAGE = int(Opcode.SCHEMA), int(Opcode.CHANNEL), int(Opcode.MESSAGE)
_RECORD_HEAD = RECORD_HEAD
_CHUNK_FIXED = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed CRC
_MESSAGE_FIXED = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
MESSAGE_HEAD = _RECORD_HEAD.size + _MESSAGE_FIXED.size  # 31 bytes before a message's data
# A chunk that claims more than this after decompression is damaged (kamlog closes chunks past 1 MiB;
# only a huge user mesh in /object/model makes one larger).
MAX_UNCOMPRESSED = 1 << 31


class ChunkError(Exception):
    """A chunk that cannot be used (the message says why); internal to the reader."""


@dataclasses.dataclass
class ChunkHead:
    """The fixed fields of a Chunk record and where its compressed records sit in the file."""

    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    records_start: int
    records_end: int


def chunk_head(data: bytes, body: int, body_end: int) -> ChunkHead:
    """Parse a Chunk record's fields (``data[body:body_end]`` is its body); ChunkError if they do not fit."""
    if body_end - body < _CHUNK_FIXED.size + 4 + 8:
        raise ChunkError("a chunk record too short for its fields")
    start_ns, end_ns, size, crc = _CHUNK_FIXED.unpack_from(data, body)
    pos = body + _CHUNK_FIXED.size
    (name_length,) = struct.unpack_from("<I", data, pos)
    if name_length > 16 or pos + 4 + name_length + 8 > body_end:
        raise ChunkError("a chunk record with a malformed compression field")
    name = bytes(data[pos + 4 : pos + 4 + name_length])
    pos += 4 + name_length
    (records_length,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    if pos + records_length != body_end:
        raise ChunkError("a chunk record whose records length disagrees with the record length")
    if name not in (b"zstd", b""):
        raise ChunkError(f"compression {name.decode('latin-1')!r} (kamlog reads zstd or uncompressed chunks)")
    return ChunkHead(start_ns, end_ns, size, crc, name.decode(), pos, body_end)


def decompress(
    data: bytes, head: ChunkHead, *, check_crc: bool, decompressor: zstandard.ZstdDecompressor | None = None
) -> bytes:
    """The chunk's records, decompressed and (with ``check_crc``) checked against the chunk's CRC-32.

    Pass one ``decompressor`` for all the chunks of a file: making a zstd context per chunk costs
    about as much again as the decompression (docs/benchmarks.md).
    """
    raw = memoryview(data)[head.records_start : head.records_end]
    if head.compression == "zstd":
        if head.uncompressed_size > MAX_UNCOMPRESSED:
            raise ChunkError(f"a chunk claiming {head.uncompressed_size} bytes uncompressed")
        try:
            declared = zstandard.frame_content_size(raw)
            if declared not in (-1, head.uncompressed_size):
                raise ChunkError("a zstd frame whose size disagrees with the chunk's uncompressed size")
            records = (decompressor or zstandard.ZstdDecompressor()).decompress(
                raw, max_output_size=head.uncompressed_size
            )
        except zstandard.ZstdError as exc:
            raise ChunkError(f"zstd cannot decompress it ({exc})") from None
    else:
        records = bytes(raw)
    if len(records) != head.uncompressed_size:
        raise ChunkError(f"{len(records)} bytes uncompressed, the chunk says {head.uncompressed_size}")
    if check_crc and head.crc and zlib.crc32(records) != head.crc:
        raise ChunkError("CRC mismatch")
    return records


@dataclasses.dataclass
class Split:
    """The records of one decompressed chunk.

    Attributes:
        records: the decompressed bytes.
        channel_ids, sequences, log_times: one entry per message, in record order (int64 arrays).
        starts, ends: where each message's data starts and ends in ``records``.
        schemas, channels: the Schema and Channel records in the chunk (the first chunk has them).
        index_problem: why the message index could not be used (None when it agreed with the data).
    """

    records: bytes
    channel_ids: np.ndarray
    sequences: np.ndarray
    log_times: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    schemas: list[Schema]
    channels: list[Channel]
    index_problem: str | None = None
    counts: dict[int, int] | None = None  # messages per channel, when only some channels were split out

    def data(self, rows: np.ndarray) -> list[bytes]:
        """The message data of ``rows`` (indices into the message arrays)."""
        records = self.records
        return [records[a:b] for a, b in zip(self.starts[rows].tolist(), self.ends[rows].tolist(), strict=False)]


def _gather(as_bytes: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """The little-endian unsigned ``width``-byte integers at ``offsets`` (int64)."""
    dtype = {2: "<u2", 4: "<u4", 8: "<u8"}[width]
    return as_bytes[offsets[:, None] + np.arange(width)].copy().view(dtype).ravel().astype(np.int64)


def split(records: bytes, indexes: list[tuple[int, np.ndarray]] | None) -> Split:
    """Split a chunk's records into messages, through its message indexes when they agree with the data.

    Args:
        records: the decompressed records.
        indexes: ``[(channel id, pairs)]`` from the MessageIndex records after the chunk, pairs an
            ``(n, 2)`` array of (log time, offset); None when the chunk has none.
    """
    problem = "no message index" if indexes is None else None
    if indexes is not None:
        try:
            found = _split_indexed(records, indexes)
        except ChunkError as exc:
            problem = str(exc)
        else:
            if found is not None:
                return found
            problem = "its message index disagrees with its records"
    found = split_linear(records)
    found.index_problem = None if indexes is None else problem
    return found


def index_of_some_channels(found: Split, indexes: list[tuple[int, np.ndarray]]) -> bool:
    """Whether the message indexes hold exactly the messages of some of the chunk's channels and none of the
    others (``found`` split record by record): an index that a cut ended before its last records."""
    ids = [channel_id for channel_id, _ in indexes]
    if len(set(ids)) != len(ids) or not set(ids) < set(found.channel_ids.tolist()):
        return False
    offsets = found.starts - MESSAGE_HEAD  # an index points at the message record, not its data
    return all(
        np.array_equal(np.sort(pairs[:, 1].astype(np.int64)), offsets[found.channel_ids == channel_id])
        for channel_id, pairs in indexes
    )


def split_trusted(records: bytes, indexes: list[tuple[int, np.ndarray]], wanted) -> Split | None:
    """The messages of the wanted channels only, through an index known to be as written.

    For a file whose data-section CRC matches, the message index is the writer's: what the full
    check of :func:`split` verifies (the records tile the chunk) holds by construction, so only the
    wanted channels' records are gathered (as fast as reading without checks), with their bounds,
    opcodes and channel ids still checked. ``wanted(channels)`` gives the wanted channel ids once the
    chunk's Channel records are known. None when the index does not fit the records after all.
    """
    ids = [channel_id for channel_id, _ in indexes]
    if not indexes or len(set(ids)) != len(ids):
        return None
    size = len(records)
    first = min(int(p[:, 1].min()) for _, p in indexes if len(p)) if any(len(p) for _, p in indexes) else size
    if first > size:
        return None
    try:
        head = split_linear(records[:first])
    except ChunkError:
        return None
    if len(head.channel_ids):
        return None
    keep = wanted(head.channels)
    chosen = [(cid, p) for cid, p in indexes if keep is None or cid in keep]
    counts = {cid: len(p) for cid, p in indexes}
    if not chosen or not sum(len(p) for _, p in chosen):
        empty = np.zeros(0, np.int64)
        return Split(records, empty, empty, empty, empty, empty, head.schemas, head.channels, counts=counts)
    pairs = np.concatenate([p for _, p in chosen])
    if pairs[:, 1].max() >= size:
        return None
    index_channels = np.concatenate([np.full(len(p), cid, np.int64) for cid, p in chosen])
    order = np.argsort(pairs[:, 1], kind="stable")
    starts = pairs[order, 1].astype(np.int64)
    if starts[-1] + MESSAGE_HEAD > size:
        return None
    as_bytes = np.frombuffer(records, np.uint8)
    lengths = _gather(as_bytes, starts + 1, 8)
    ends = starts + 9 + lengths
    if (
        not np.all(as_bytes[starts] == _MESSAGE)
        or lengths.min() < _MESSAGE_FIXED.size
        or ends.max() > size
        or not np.all(ends[:-1] <= starts[1:])
    ):
        return None
    channel_ids = _gather(as_bytes, starts + 9, 2)
    if not np.array_equal(channel_ids, index_channels[order]):
        return None
    return Split(
        records,
        channel_ids,
        _gather(as_bytes, starts + 11, 4),
        pairs[order, 0].astype(np.int64),
        starts + MESSAGE_HEAD,
        ends,
        head.schemas,
        head.channels,
        counts=counts,
    )


def _split_indexed(records: bytes, indexes: list[tuple[int, np.ndarray]]) -> Split | None:
    ids = [channel_id for channel_id, _ in indexes]
    if len(set(ids)) != len(ids):
        return None  # two index records for one channel (e.g. a duplicated record)
    pairs = np.concatenate([p for _, p in indexes]) if indexes else np.zeros((0, 2), np.int64)
    if not len(pairs):
        return None
    index_channels = np.concatenate([np.full(len(p), cid, np.int64) for cid, p in indexes])
    if pairs[:, 1].max() >= 1 << 62:
        return None
    offsets = pairs[:, 1].astype(np.int64)
    order = np.argsort(offsets, kind="stable")
    starts = offsets[order]
    size = len(records)
    if starts[0] < 0 or starts[-1] + MESSAGE_HEAD > size:
        return None
    as_bytes = np.frombuffer(records, np.uint8)
    if not np.all(as_bytes[starts] == _MESSAGE):
        return None
    lengths = _gather(as_bytes, starts + 1, 8)
    if lengths.max() > size or lengths.min() < _MESSAGE_FIXED.size:
        return None
    ends = starts + 9 + lengths
    # The messages tile the chunk from the first message to its end: nothing unindexed between them.
    if ends[-1] != size or not np.array_equal(ends[:-1], starts[1:]):
        return None
    channel_ids = _gather(as_bytes, starts + 9, 2)
    if not np.array_equal(channel_ids, index_channels[order]):
        return None
    log_times = pairs[order, 0].astype(np.int64)  # the index's times (used for wall time only)
    # Before the first message only Schema and Channel records (the first chunk opens with them).
    head = split_linear(records[: int(starts[0])])
    if len(head.channel_ids):
        return None
    return Split(
        records,
        channel_ids,
        _gather(as_bytes, starts + 11, 4),
        log_times,
        starts + MESSAGE_HEAD,
        ends,
        head.schemas,
        head.channels,
    )


def split_linear(records: bytes) -> Split:
    """Record by record; ChunkError when the records do not parse (a CRC-less damaged chunk)."""
    pos, size = 0, len(records)
    channel_ids: list[int] = []
    sequences: list[int] = []
    log_times: list[int] = []
    starts: list[int] = []
    ends: list[int] = []
    schemas: list[Schema] = []
    channels: list[Channel] = []
    head, fixed = _RECORD_HEAD.unpack_from, _MESSAGE_FIXED.unpack_from
    while pos < size:
        if size - pos < _RECORD_HEAD.size:
            raise ChunkError("its records end mid-record")
        opcode, length = head(records, pos)
        end = pos + _RECORD_HEAD.size + length
        if end > size:
            raise ChunkError("its records end mid-record")
        if opcode == _MESSAGE:
            if length < _MESSAGE_FIXED.size:
                raise ChunkError("a message record too short for its fields")
            channel_id, sequence, log_time, _ = fixed(records, pos + 9)
            channel_ids.append(channel_id)
            sequences.append(sequence)
            log_times.append(log_time)
            starts.append(pos + MESSAGE_HEAD)
            ends.append(end)
        elif opcode in (_SCHEMA, _CHANNEL):
            try:
                stream = ReadDataStream(io.BytesIO(records[pos + 9 : end]))
                (schemas if opcode == _SCHEMA else channels).append(
                    (Schema if opcode == _SCHEMA else Channel).read(stream)
                )
            except Exception as exc:  # mcap's parsers raise struct, Unicode and EOF errors alike
                raise ChunkError(
                    f"a malformed {'schema' if opcode == _SCHEMA else 'channel'} record ({type(exc).__name__})"
                ) from None
        else:
            raise ChunkError(f"an unexpected record (opcode {opcode:#04x}) inside it")
        pos = end
    as_array = lambda values: np.asarray(values, np.int64)  # noqa: E731
    # Log times are u64: a damaged one may not fit int64; it wraps, as the indexed path's do.
    times = np.asarray(log_times, np.uint64).astype(np.int64)
    return Split(
        records, as_array(channel_ids), as_array(sequences), times, as_array(starts), as_array(ends), schemas, channels
    )

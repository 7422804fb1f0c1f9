r"""A fast MCAP writer on a binary stream: messages into zstd chunks, indexes, summary and footer.

:class:`StreamWriter` writes one MCAP file: :meth:`~StreamWriter.start`, metadata and channels,
then :meth:`~StreamWriter.write_many` (one encoding and one packed record head per message, into the open
chunk and its message index), :meth:`~StreamWriter.close_chunk` / :meth:`~StreamWriter.write_chunk` (times,
CRC-32, zstd, the Chunk and MessageIndex records) and :meth:`~StreamWriter.finish` (summary and footer).
Invariant: with the same zstd level the bytes equal mcap's own ``Writer``'s (``tests/test_recording_mcap.py``).
The stream's ``OSError``\ s pass through; the caller decides what a failed write means. Why it is hand-built:
docs/recordings.md.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, BinaryIO

import zstandard
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from kamlog.recording.format.records import MAGIC, record_bytes

# Message record up to its data: opcode, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9  # the record length counts everything after opcode and length
_OP_MESSAGE = int(Opcode.MESSAGE)
# MessageIndex record up to its (log time, offset) pairs: opcode, record length, channel id, pairs length.
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)


@dataclass
class ClosedChunk:
    """A chunk taken out of the writer, not yet written: its records and per-channel message indexes."""

    records: bytearray
    indexes: list[tuple[int, array]]  # (channel id, flat (log time, offset) pairs), first message first


class StreamWriter:
    """Write one MCAP file to ``stream``, chunked and indexed.

    The stream's write errors (``OSError``) pass through; the caller decides what a failed write means.
    Call in this order: :meth:`start`, any :meth:`add_metadata` and :meth:`register`, then
    :meth:`write_many`, :meth:`close_chunk` and :meth:`write_chunk` as often as needed (one thread at
    a time), and :meth:`finish`.

    Args:
        stream: a binary stream positioned at the start of an empty file.
        encode: turns a payload into a message's bytes.
        chunk_size: uncompressed bytes past which :meth:`write_many` says the chunk is full.
        zstd_level: the chunks' zstd compression level.

    Attributes:
        offset: bytes written to the stream so far.
    """

    def __init__(self, stream: BinaryIO, *, encode: Callable[[Any], bytes], chunk_size: int, zstd_level: int) -> None:
        self._stream = stream
        self._encode = encode
        self._chunk_size = chunk_size
        self._compressor = zstandard.ZstdCompressor(level=zstd_level)
        self.offset = 0
        self._data_crc = 0  # CRC-32 of the data section so far (magic included, as the spec says)
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._chunk_count = 0
        self._message_count = 0  # messages in closed chunks
        self._message_start_time = self._message_end_time = 0
        self._channel_message_counts: dict[int, int] = {}  # in order of each channel's first message
        self._schemas: list[Schema] = []
        self._channel_records: list[Channel] = []
        # Per topic, the channel id and the open chunk's message index as flat (log time, offset) u64 pairs.
        self._channels: dict[str, tuple[int, array]] = {}
        self._chunk = bytearray()

    @property
    def topics(self) -> list[str]:
        """The registered topics, in registration order."""
        return list(self._channels)

    def _emit(self, data: bytes) -> None:
        self._stream.write(data)
        self.offset += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the header."""
        self._emit(MAGIC + record_bytes(Header(profile, library)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write one metadata record now (between chunks) and index it."""
        record = record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self.offset, length=len(record), name=name))
        self._emit(record)

    def register(
        self,
        topic: str,
        *,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        metadata: dict[str, str],
    ) -> None:
        """Add one schema and its channel; both go into the open chunk, as mcap's writer puts them."""
        schema = Schema(id=len(self._schemas) + 1, data=schema_data, encoding=schema_encoding, name=schema_name)
        channel = Channel(
            id=len(self._channel_records) + 1,
            topic=topic,
            message_encoding=message_encoding,
            metadata=metadata,
            schema_id=schema.id,
        )
        self._schemas.append(schema)
        self._channel_records.append(channel)
        self._channels[topic] = (channel.id, array("Q"))
        self._chunk += record_bytes(schema) + record_bytes(channel)

    def write_many(self, messages: Sequence[tuple[str, Mapping[str, Any]]], log_time_ns: int, sequence: int) -> bool:
        """Append messages with one log time and sequence to the open chunk; True when it is full.

        All or nothing: when a message fails (``KeyError``: unknown topic; the encoder's error;
        ``struct.error``: a time or sequence out of its field's range), the call's messages are
        dropped and the error passes through.
        """
        # The hot path: per message one encoding and one struct pack appended to the open chunk, and
        # the message's (log time, offset) appended to its channel's index; times, counts,
        # compression and CRC are computed per chunk.
        chunk, channels, encode, pack = self._chunk, self._channels, self._encode, _MESSAGE_HEAD.pack
        start = len(chunk)
        try:
            for topic, payload in messages:
                channel_id, index = channels[topic]
                data = encode(payload)
                head = pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time_ns, log_time_ns)
                index.append(log_time_ns)  # two appends: cheaper than extending by a tuple
                index.append(len(chunk))
                chunk += head
                chunk += data
        except BaseException:
            del chunk[start:]  # all or nothing: drop the call's messages and their index entries
            for _, index in channels.values():
                while index and index[-1] >= start:
                    del index[-2:]
            raise
        return len(chunk) > self._chunk_size

    def close_chunk(self) -> ClosedChunk | None:
        """Take the open chunk and its message indexes out of the writer (None when it has no message)."""
        # Channels in the order of their first message in the chunk, as mcap's writer orders them.
        present = sorted((index[1], channel_id, index) for channel_id, index in self._channels.values() if index)
        if not present:
            return None  # no empty chunks (mcap's writer does not write them either)
        chunk, self._chunk = self._chunk, bytearray()
        indexes = []
        for _, channel_id, index in present:
            indexes.append((channel_id, array("Q", index)))
            del index[:]
        return ClosedChunk(chunk, indexes)

    def write_chunk(self, closed: ClosedChunk) -> None:
        """Write one chunk (Chunk record, then one MessageIndex per channel in it) and index it."""
        chunk, indexes = closed.records, closed.indexes
        messages = sum(len(index) for _, index in indexes) // 2
        start = min(min(index[0::2]) for _, index in indexes)
        end = max(max(index[0::2]) for _, index in indexes)
        compressed = self._compressor.compress(chunk)
        record = record_bytes(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(chunk),
                uncompressed_size=len(chunk),
            )
        )
        chunk_start = self.offset
        offsets: dict[int, int] = {}
        parts = [record]
        position = chunk_start + len(record)
        for channel_id, index in indexes:
            pairs = index if sys.byteorder == "little" else _byteswapped(index)
            offsets[channel_id] = position
            parts.append(_MESSAGE_INDEX_HEAD.pack(_OP_MESSAGE_INDEX, 6 + 8 * len(index), channel_id, 8 * len(index)))
            parts.append(pairs.tobytes())
            position += _MESSAGE_INDEX_HEAD.size + 8 * len(index)
            self._channel_message_counts[channel_id] = self._channel_message_counts.get(channel_id, 0) + len(index) // 2
        self._emit(b"".join(parts))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=len(record),
                message_index_offsets=offsets,
                message_index_length=position - chunk_start - len(record),
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(chunk),
            )
        )
        self._message_start_time = start if not self._message_count else min(start, self._message_start_time)
        self._message_end_time = max(end, self._message_end_time)
        self._message_count += messages
        self._chunk_count += 1

    def finish(self) -> None:
        """Write the open chunk, DataEnd (with the data-section CRC), the summary, the footer and the magic."""
        closed = self.close_chunk()
        if closed is not None:
            self.write_chunk(closed)
        self._emit(record_bytes(DataEnd(self._data_crc)))
        self._stream.write(self._summary_and_footer())

    def _summary_and_footer(self) -> bytes:
        """Summary section (the groups of mcap's writer, in its order), footer and closing magic."""
        summary_start = self.offset
        statistics = Statistics(
            attachment_count=0,
            channel_count=len(self._channel_records),
            channel_message_counts=self._channel_message_counts,
            chunk_count=self._chunk_count,
            message_count=self._message_count,
            message_end_time=self._message_end_time,
            message_start_time=self._message_start_time,
            metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas),
        )
        groups: list[tuple[int, Sequence[Any]]] = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channel_records),
            (Opcode.STATISTICS, [statistics]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        parts: list[bytes] = []
        group_offsets: list[bytes] = []
        position = summary_start
        for opcode, records in groups:
            data = b"".join(record_bytes(r) for r in records)
            group_offsets.append(
                record_bytes(SummaryOffset(group_opcode=opcode, group_start=position, group_length=len(data)))
            )
            parts.append(data)
            position += len(data)
        summary_offset_start = position
        summary = b"".join(parts + group_offsets)
        # The footer's CRC covers the summary and the footer's own fields up to the CRC.
        footer_fields = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = zlib.crc32(footer_fields, zlib.crc32(summary))
        footer = Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=summary_crc)
        return summary + record_bytes(footer) + MAGIC


def _byteswapped(index: array) -> array:  # pragma: no cover - big-endian hosts only
    swapped = array(index.typecode, index)
    swapped.byteswap()
    return swapped

"""The MCAP writer: every step of a run as JSON messages in zstd chunks, flushed on a worker thread.

The writer registers every channel schema once at start-up (``jsonschema`` schema encoding, ``json``
message encoding, the version in the channel metadata ``schema_version``), writes the run
configuration as MCAP metadata before any message, and puts messages into zstd-compressed chunks.

Crash safety. The file is written in place, so a killed process leaves a readable prefix. A chunk is
closed whenever ``flush_interval`` seconds (default 1 s) have passed since the last flush; the clock
is checked on every ``write`` (``time.monotonic``, no timer thread). Such a timed flush compresses and
writes the chunk on one worker thread (zstd, crc32 and the write release the GIL, so this overlaps
the run's physics), one chunk in flight at a time; ``flush()`` and ``finish()`` are synchronous. So
after a kill every message written more than ``flush_interval`` (plus the milliseconds a chunk takes
to compress) before the last ``write`` is on disk, and ``flushed_messages`` says how many are.
There is no ``fsync``: the data survive a killed process, not a power cut. ``finish()`` writes the
summary and footer; call it in ``finally``.

Write path. The run loop writes ~4.5 messages per iteration, so the per-message cost is the
recorder's cost. ``Writer`` therefore builds MCAP message records itself instead of going through
mcap's pure-Python writer (a dataclass, a ``BytesIO`` and five ``struct`` calls per message): one
orjson encoding, one precompiled ``struct`` pack of the 31-byte record head appended with the data to
a ``bytearray`` holding the open chunk, and the (log time, offset) pair appended to the channel's
``array('Q')`` message index. Once per chunk (on flush, after ``flush_interval``, or past
``chunk_size``) it computes the chunk's times, its CRC-32, compresses it (zstd level 1) and writes the
Chunk and MessageIndex records; ``finish`` writes DataEnd (with the data-section CRC), the summary
(schemas, channels, statistics, chunk and metadata indexes, summary offsets), the footer (with the
summary CRC) and the closing magic. Every record but the message is serialised by mcap's own record
classes, in the layout and order of mcap's ``Writer``: with the same zstd level the file is that
writer's file byte for byte (``tests/test_recording_mcap.py``).
"""

from __future__ import annotations

import contextlib
import operator
import os
import stat
import struct
import sys
import time
import zlib
from array import array
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import mcap
import orjson
import zstandard
from mcap.data_stream import RecordBuilder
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
from mcap.well_known import MessageEncoding, SchemaEncoding

from kamlog.errors import KamlogError, RecordingError, RecordingWriteError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock
    fcntl = None  # type: ignore[assignment]
from kamlog.recording.encoding import _ORJSON_OPTIONS, _default, _metadata_strings
from kamlog.recording.schemas import MAGIC, PROFILE, _kamlog_version, _load_schemas_cached, schema_dir
from kamlog.recording.sinks import _SinkBase

# Message record up to its data: opcode, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9  # the record length counts everything after opcode and length
_OP_MESSAGE = int(Opcode.MESSAGE)
# MessageIndex record up to its (log time, offset) pairs: opcode, record length, channel id, pairs length.
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
# zstd level 1: on kamlog's JSON chunks it is 2–3× faster than the library default (3) and no larger.
_ZSTD_LEVEL = 1


class Writer(_SinkBase):
    """Write a kamlog recording to an MCAP file.

    Args:
        path: output file. It is written in place (a killed run leaves a readable prefix).
        metadata: MCAP metadata records written right after the header, before any message, as
            ``{name: {key: value}}``; values that are not ``str`` are stored as JSON text. Put the run
            configuration here.
        flush_interval: close the open chunk when this many seconds have passed since the last flush
            (checked on every ``write``); 0 flushes after every message.
        overwrite: replace an existing file (otherwise an existing ``path`` is an error).
        parents: create missing parent folders (otherwise a missing folder is an error).
        chunk_size: uncompressed bytes after which a chunk is closed regardless of time.
        topics: register only these channels (default: every schema in ``schemas/``); a run
            recording and a seed file carry different channels.

    Attributes:
        path: the output path.
        messages_written: messages passed to ``write`` so far.
        flushed_messages: messages on disk as of the last flush (all of them after ``finish``).

    Raises:
        KamlogError: ``path`` exists (without ``overwrite``), its folder is missing (without
            ``parents``) or not writable.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        flush_interval: float = 1.0,
        overwrite: bool = False,
        parents: bool = False,
        chunk_size: int = 1 << 20,
        topics: Iterable[str] | None = None,
    ) -> None:
        if not flush_interval >= 0:
            raise KamlogError(f"flush_interval must be ≥ 0 seconds (got {flush_interval})")
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self.messages_written = 0
        self.flushed_messages = 0
        self._finished = False
        self._broken: RecordingWriteError | None = None  # set by the first failed file write
        self._started = False  # the constructor succeeded (until then a failure leaves no file)
        schemas = _load_schemas_cached(str(schema_dir()))  # read only here: no defensive copy
        if topics is not None:
            unknown = sorted(set(topics) - set(schemas))
            if unknown:
                raise RecordingError(f"{self.path}: unknown topic(s) {', '.join(unknown)}")
            schemas = {topic: schemas[topic] for topic in topics}
        metadata_strings = {name: _metadata_strings(name, data) for name, data in (metadata or {}).items()}
        self._chunk_size = chunk_size
        self._worker: ThreadPoolExecutor | None = None  # compresses and writes timed flushes
        self._pending: Future | None = None  # the chunk in flight, if any
        self._compressor = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)
        self._offset = 0  # bytes written to the file so far
        self._data_crc = 0  # CRC-32 of the data section so far (magic included, as the spec says)
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._chunk_count = 0
        self._message_count = 0  # messages in closed chunks
        self._message_start_time = self._message_end_time = 0
        self._channel_message_counts: dict[int, int] = {}  # in order of each channel's first message
        self._file = self._open(overwrite=overwrite, parents=parents)
        try:
            self._emit(MAGIC + _record_bytes(Header(PROFILE, f"kamlog {_kamlog_version()}; mcap {mcap.__version__}")))
            for name, data in metadata_strings.items():
                self._add_metadata(name, data)
            # Schemas and channels open the first chunk, as mcap's own writer puts them: a file cut
            # before its first chunk has no channels, one cut after it has them all.
            self._schemas: list[Schema] = []
            self._channel_records: list[Channel] = []
            self._channels: dict[str, tuple[int, array]] = {}
            for topic, schema in schemas.items():
                record = Schema(
                    id=len(self._schemas) + 1,
                    data=orjson.dumps(schema),
                    encoding=SchemaEncoding.JSONSchema,
                    name=schema["title"],
                )
                self._schemas.append(record)
                channel = Channel(
                    id=len(self._channel_records) + 1,
                    topic=topic,
                    message_encoding=MessageEncoding.JSON,
                    metadata={"schema_version": str(schema["x-kamlog-version"])},
                    schema_id=record.id,
                )
                self._channel_records.append(channel)
                # Per channel, the open chunk's message index as flat (log time, offset) u64 pairs.
                self._channels[topic] = (channel.id, array("Q"))
            # Each schema followed by its channel, the order of mcap's register_schema/register_channel.
            self._chunk = bytearray(
                b"".join(
                    _record_bytes(r) for pair in zip(self._schemas, self._channel_records, strict=True) for r in pair
                )
            )
            # Header and metadata reach the disk now, so even a run killed before its first chunk
            # leaves a file that says it is kamlog's and carries the config.
            self._flush_file()
        except BaseException:
            with contextlib.suppress(OSError):  # the error that brought us here says more
                self._file.close()
            if self.path.is_file():  # never unlink what is not a file of ours (e.g. -o /dev/full --force)
                self.path.unlink(missing_ok=True)  # no partial output from a writer that never started
            raise
        self._started = True
        self._flush_due = time.monotonic() + self.flush_interval

    def _open(self, *, overwrite: bool, parents: bool):
        folder = self.path.parent
        if not folder.is_dir():
            if not parents:
                raise KamlogError(f"{self.path}: folder {folder} does not exist")
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise KamlogError(f"{self.path}: cannot create folder {folder} ({exc.strerror})") from None
        try:
            if overwrite:
                try:  # opened without truncating: a file another run is writing must stay untouched
                    file = open(self.path, "r+b")  # noqa: SIM115 (the Writer owns the file until finish())
                except FileNotFoundError:
                    file = open(self.path, "xb")  # noqa: SIM115 (the Writer owns the file until finish())
            else:
                file = open(self.path, "xb")  # noqa: SIM115 (the Writer owns the file until finish())
        except FileExistsError:
            raise KamlogError(
                f"{self.path}: already exists; not overwriting it without --force (overwrite=True)"
            ) from None
        except OSError as exc:
            raise KamlogError(f"{self.path}: cannot write ({exc.strerror})") from None
        # One writer per file: an exclusive lock, held until the file is closed. A second run on the
        # same path (with --force, or one that created the file a moment ago) is refused.
        if fcntl is not None:
            try:
                fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                file.close()
                raise KamlogError(f"{self.path}: another kamlog process is writing it; not writing it twice") from None
        try:
            if stat.S_ISREG(os.fstat(file.fileno()).st_mode):
                file.truncate(0)
        except OSError as exc:
            file.close()
            raise KamlogError(f"{self.path}: cannot write ({exc.strerror})") from None
        return file

    def _emit(self, data: bytes) -> None:
        """Append bytes of the data section to the file (no flush)."""
        try:
            self._file.write(data)
        except OSError as exc:
            raise self._write_failed(exc) from None
        self._offset += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)

    def _flush_file(self) -> None:
        try:
            self._file.flush()
        except OSError as exc:
            raise self._write_failed(exc) from None

    def _write_failed(self, exc: OSError) -> RecordingWriteError:
        """Remember the first failed write (disk full, I/O error): the writer is broken from then on.

        What was flushed before stays readable (a cut file reads as truncated); nothing more is
        written, also not the summary, whose offsets would point past the cut.
        """
        if self._broken is None:
            kept = (
                (
                    f"; the file keeps the {self.flushed_messages} messages flushed before it, readable as a "
                    "truncated recording"
                )
                if self._started
                else ""
            )
            self._broken = RecordingWriteError(f"{self.path}: cannot write ({exc.strerror or exc}){kept}")
        return self._broken

    def _add_metadata(self, name: str, data: dict[str, str]) -> None:
        record = _record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._offset, length=len(record), name=name))
        self._emit(record)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write one MCAP metadata record now (the run config belongs in the constructor's ``metadata``)."""
        self._check_open()
        self._drain()
        self._add_metadata(name, _metadata_strings(name, data))

    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        """Append one message; flush the chunk if ``flush_interval`` has passed since the last flush.

        Args:
            topic: a channel of ``load_schemas()``.
            payload: the message; it is not validated here (tests do that with ``validate``).
            log_time_ns: MCAP log (and publish) time; default: now, ``time.time_ns()``.
            sequence: MCAP sequence number (the run loop passes the iteration).

        Raises:
            RecordingError: unknown topic, a payload that cannot be encoded, a time or sequence that
                does not fit its MCAP field (u64, u32), or the writer is finished.
        """
        self.write_many(((topic, payload),), log_time_ns=log_time_ns, sequence=sequence)

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        """Append several messages with one log time and sequence (a run writes one call per iteration).

        All or nothing: when one message fails, none of the call's messages is kept. Arguments and
        errors as in :meth:`write`, ``messages`` being ``(topic, payload)`` pairs in write order.
        """
        # The hot path: per message one JSON encoding and one struct pack appended to the open
        # chunk, and the message's (log time, offset) appended to its channel's index; one call per
        # iteration rather than per message saves a fifth of the recorder's time in a run
        # (bench/bench_run.py). Times, counts, compression and CRC are computed per chunk.
        if self._finished or self._broken is not None:
            self._check_open()
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        chunk, channels, dumps, pack = self._chunk, self._channels, orjson.dumps, _MESSAGE_HEAD.pack
        start = len(chunk)
        topic = None
        try:
            for topic, payload in messages:
                channel_id, index = channels[topic]
                data = dumps(payload, _default, _ORJSON_OPTIONS)
                head = pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time_ns, log_time_ns)
                index.append(log_time_ns)  # two appends: cheaper than extending by a tuple
                index.append(len(chunk))
                chunk += head
                chunk += data
        except BaseException as exc:
            del chunk[start:]  # all or nothing: drop the call's messages and their index entries
            for _, index in channels.values():
                while index and index[-1] >= start:
                    del index[-2:]
            if not isinstance(exc, (KeyError, TypeError, struct.error)):
                raise  # e.g. KeyboardInterrupt: the chunk holds whole calls only
            if topic not in channels:
                raise RecordingError(f"{self.path}: unknown topic {topic!r}; known: {', '.join(channels)}") from None
            if isinstance(exc, struct.error):
                field, value, bits = (
                    ("log_time_ns", log_time_ns, 64) if not _fits(log_time_ns, 64) else ("sequence", sequence, 32)
                )
                raise RecordingError(
                    f"{self.path}: cannot write a {topic} message: "
                    f"{field} must be an integer in [0, 2**{bits}) (got {value!r})"
                ) from None
            raise RecordingError(f"{self.path}: cannot encode a {topic} message ({exc})") from None
        self.messages_written += len(messages)
        if len(chunk) > self._chunk_size or time.monotonic() >= self._flush_due:
            if self.flush_interval > 0:
                self._flush_in_background()
            else:
                self.flush()  # flush_interval=0 asks for every message on disk before write returns

    def flush(self) -> None:
        """Close the open chunk and hand everything to the operating system (no fsync); on return
        every message written so far is in the file."""
        self._check_open()
        self._drain()
        job = self._detach_chunk()
        if job is not None:
            self._write_chunk(job)
        self._flush_file()
        self.flushed_messages = self.messages_written
        self._flush_due = time.monotonic() + self.flush_interval

    def _flush_in_background(self) -> None:
        """The timed flush: close the open chunk now, compress and write it on a worker thread.

        zstd, crc32 and the file write release the GIL, so on a multi-core machine they overlap
        the run's physics (``mj_step`` releases it too). One chunk is in flight at a time, so
        memory stays bounded and chunks reach the file in order; ``flushed_messages`` counts a
        chunk only once it is in the file.
        """
        self._drain()
        job = self._detach_chunk()
        if job is not None:
            if self._worker is None:
                self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kamlog-writer")
            count = self.messages_written
            self._pending = self._worker.submit(self._write_chunk_and_flush, job, count)
        self._flush_due = time.monotonic() + self.flush_interval

    def _write_chunk_and_flush(self, job: tuple, count: int) -> None:
        self._write_chunk(job)
        self._flush_file()
        self.flushed_messages = count

    def _drain(self) -> None:
        """Wait for the chunk in flight (re-raising its error): the file is then the writer's alone."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def _detach_chunk(self) -> tuple | None:
        """Take the open chunk and its message indexes out of the writer (None when empty)."""
        # Channels in the order of their first message in the chunk, as mcap's writer orders them.
        present = sorted((index[1], channel_id, index) for channel_id, index in self._channels.values() if index)
        if not present:
            return None  # no empty chunks (mcap's writer does not write them either)
        chunk, self._chunk = self._chunk, bytearray()
        indexes = []
        for _, channel_id, index in present:
            indexes.append((channel_id, array("Q", index)))
            del index[:]
        return chunk, indexes

    def _write_chunk(self, job: tuple) -> None:
        """Write one chunk (Chunk record, then one MessageIndex per channel in it) and index it."""
        chunk, indexes = job
        messages = sum(len(index) for _, index in indexes) // 2
        start = min(min(index[0::2]) for _, index in indexes)
        end = max(max(index[0::2]) for _, index in indexes)
        compressed = self._compressor.compress(chunk)
        record = _record_bytes(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(chunk),
                uncompressed_size=len(chunk),
            )
        )
        chunk_start = self._offset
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
        """Write the summary and footer and close the file. Idempotent; safe in ``finally``."""
        if self._finished:
            return
        self._finished = True
        try:
            try:
                self._drain()
            finally:
                if self._worker is not None:
                    self._worker.shutdown(wait=True)
            if self._broken is not None:
                return  # already reported; the file ends where the failed write cut it
            job = self._detach_chunk()
            if job is not None:
                self._write_chunk(job)
            self._emit(_record_bytes(DataEnd(self._data_crc)))
            try:
                self._file.write(self._summary_and_footer())
            except OSError as exc:
                raise self._write_failed(exc) from None
        finally:
            try:
                self._file.close()  # flushes: the last write can fail here
            except OSError as exc:
                if self._broken is None:
                    raise self._write_failed(exc) from None
        self.flushed_messages = self.messages_written

    def _summary_and_footer(self) -> bytes:
        """Summary section (the groups of mcap's writer, in its order), footer and closing magic."""
        summary_start = self._offset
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
            data = b"".join(_record_bytes(r) for r in records)
            group_offsets.append(
                _record_bytes(SummaryOffset(group_opcode=opcode, group_start=position, group_length=len(data)))
            )
            parts.append(data)
            position += len(data)
        summary_offset_start = position
        summary = b"".join(parts + group_offsets)
        # The footer's CRC covers the summary and the footer's own fields up to the CRC.
        footer_fields = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = zlib.crc32(footer_fields, zlib.crc32(summary))
        footer = Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=summary_crc)
        return summary + _record_bytes(footer) + MAGIC

    def _check_open(self) -> None:
        if self._broken is not None:
            raise RecordingWriteError(str(self._broken))
        if self._finished:
            raise RecordingError(f"{self.path}: the recording is already finished")


def _fits(value: Any, bits: int) -> bool:
    """Whether ``value`` is an integer that an unsigned ``bits``-bit MCAP field holds."""
    try:
        return 0 <= operator.index(value) < 1 << bits
    except TypeError:
        return False


def _record_bytes(record) -> bytes:
    """One MCAP record as bytes, through mcap's own record serialisation."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _byteswapped(index: array) -> array:  # pragma: no cover - big-endian hosts only
    swapped = array(index.typecode, index)
    swapped.byteswap()
    return swapped

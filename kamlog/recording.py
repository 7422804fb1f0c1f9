"""MCAP recording: write every step of a run as JSON messages, read a recording back as polars frames.

A recording is one MCAP file per run (DESIGN.md, "Recording (MCAP)"). Every channel has one JSON
Schema in ``schemas/`` (``x-kamlog-topic`` names the channel, ``x-kamlog-version`` its version). The
writer registers all of them once at start-up (``jsonschema`` schema encoding, ``json`` message
encoding, the version in the channel metadata ``schema_version``), writes the run configuration as MCAP
metadata before any message, and puts messages into zstd-compressed chunks.

Crash safety. The file is written in place, so a killed process leaves a readable prefix. A chunk is
closed whenever ``flush_interval`` seconds (default 1 s) have passed since the last flush; the clock
is checked on every ``write`` (``time.monotonic``, no timer thread). Such a timed flush compresses and
writes the chunk on one worker thread (zstd, crc32 and the write release the GIL, so this overlaps
the run's physics), one chunk in flight at a time; ``flush()`` and ``finish()`` are synchronous. So
after a kill every message written more than ``flush_interval`` (plus the milliseconds a chunk takes
to compress) before the last ``write`` is on disk, and ``flushed_messages`` says how many are.
There is no ``fsync``: the data survive a killed process, not a power cut. ``finish()`` writes the
summary and footer; call it in ``finally``. The reader uses the indexed (seeking) MCAP reader on a
finished file and falls back to a linear record-by-record read on a footerless or cut file, returning
every complete chunk and reporting ``truncated=True``.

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

Payload encoding. Payloads are dicts of JSON values, numpy arrays and numpy scalars, encoded with
orjson (``OPT_SERIALIZE_NUMPY``; non-contiguous arrays go through ``tolist``). JSON has no infinities
or NaN and orjson writes every non-finite float as ``null``. kamlog uses that on purpose for fields
whose schema carries ``"x-kamlog-null": "-inf"`` (log densities and log acceptance probabilities,
which are −inf for impossible states): ``null`` there *means* −inf and both readers here (``read``
and ``iter_messages``) and ``MemorySink`` turn it back into ``-inf``. Only top-level fields carry the
marker. NaN and +inf have no encoding: written to such a field they would read back as −inf, and
in any other number field they become ``null`` and fail ``validate``.

Frames. ``read`` returns one polars DataFrame per channel with one column per schema property, in
schema order: ``integer`` → Int64, ``number`` → Float64, ``boolean`` → Boolean, ``string``/``enum`` →
String, arrays → List (nested arrays → nested Lists), objects with declared ``properties`` → Struct.
Values whose schema does not fix one shape (an ``object`` without ``properties`` such as the run
config, or an array of such objects) are kept as JSON text in a String column (``json.loads`` it).
Reading never executes code: it parses MCAP records and JSON only.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import io
import operator
import os
import struct
import sys
import time
import zlib
from array import array
from concurrent.futures import Future, ThreadPoolExecutor
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import mcap
import numpy as np
import orjson
import polars as pl
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding

from kamlog.errors import KamlogError, RecordingError, RecordingWriteError

PROFILE = "kamlog"
"""MCAP header profile of every kamlog recording; the reader refuses files without it."""

MAGIC = b"\x89MCAP0\r\n"
NEG_INF = float("-inf")
_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY
# Message record up to its data: opcode, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9  # the record length counts everything after opcode and length
_OP_MESSAGE = int(Opcode.MESSAGE)
# MessageIndex record up to its (log time, offset) pairs: opcode, record length, channel id, pairs length.
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
# zstd level 1: on kamlog's JSON chunks it is 2–3× faster than the library default (3) and no larger.
_ZSTD_LEVEL = 1
# What breaks the MCAP reader on a footerless or cut file (reference/mcap-rerun.md, "Truncated files").
_READ_ERRORS = (McapError, struct.error, zstandard.ZstdError, EOFError)


# --------------------------------------------------------------------------------------------------
# Schemas
# --------------------------------------------------------------------------------------------------


def schema_dir() -> Path:
    """The folder holding the channel schemas.

    An installed wheel carries them inside the package (``kamlog/schemas``, force-included by the
    hatch build); an editable install or a source checkout uses the repository's ``schemas/``.
    """
    package = Path(__file__).resolve().parent
    for candidate in (package / "schemas", package.parent / "schemas"):
        if candidate.is_dir():
            return candidate
    raise KamlogError(f"kamlog schemas not found in {package / 'schemas'} or {package.parent / 'schemas'}")


@functools.cache
def _load_schemas_cached(folder: str) -> dict[str, dict[str, Any]]:
    schemas: dict[str, dict[str, Any]] = {}
    files = sorted(Path(folder).glob("*.json"))
    if not files:
        raise KamlogError(f"{folder}: no channel schemas (*.json) found")
    for file in files:
        try:
            schema = orjson.loads(file.read_bytes())
        except orjson.JSONDecodeError as exc:
            raise KamlogError(f"{file}: not valid JSON ({exc})") from None
        topic, version = schema.get("x-kamlog-topic"), schema.get("x-kamlog-version")
        if not isinstance(topic, str) or not isinstance(version, int) or not isinstance(schema.get("title"), str):
            raise KamlogError(f"{file}: a channel schema needs string 'title', 'x-kamlog-topic' and integer 'x-kamlog-version'")
        if topic in schemas:
            raise KamlogError(f"{file}: topic {topic} is already defined by another schema file")
        schemas[topic] = schema
    return schemas


def load_schemas() -> dict[str, dict[str, Any]]:
    """Every channel schema, keyed by topic (``x-kamlog-topic``), in file-name order.

    Returns:
        ``{topic: schema}``; the dicts are copies, safe to modify.

    Raises:
        KamlogError: the schema folder is missing or a schema file is malformed.
    """
    return copy.deepcopy(_load_schemas_cached(str(schema_dir())))


def _neg_inf_fields(schema: Mapping[str, Any]) -> tuple[str, ...]:
    """Top-level properties where ``null`` encodes −inf."""
    return tuple(k for k, v in schema.get("properties", {}).items() if v.get("x-kamlog-null") == "-inf")


# --------------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------------


def _default(value: Any) -> Any:
    # orjson calls this only for what it cannot encode natively: non-C-contiguous arrays and
    # numpy types outside OPT_SERIALIZE_NUMPY.
    tolist = getattr(value, "tolist", None)
    if tolist is not None:
        return tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")


def encode(payload: Mapping[str, Any]) -> bytes:
    """The JSON bytes of one payload as the recorder writes them (non-finite floats → ``null``)."""
    return orjson.dumps(payload, default=_default, option=_ORJSON_OPTIONS)


def _decoder(neg_inf: tuple[str, ...]):
    if not neg_inf:
        return orjson.loads

    def decode(data: bytes) -> dict[str, Any]:
        payload = orjson.loads(data)
        for key in neg_inf:
            if key in payload and payload[key] is None:
                payload[key] = NEG_INF
        return payload

    return decode


# --------------------------------------------------------------------------------------------------
# Sinks: MCAP writer and its twins
# --------------------------------------------------------------------------------------------------


class Sink(Protocol):
    """What the run loop writes to: ``Writer`` (MCAP), ``MemorySink`` or ``NullSink``.

    All three are context managers whose exit calls ``finish``; ``close`` is an alias of ``finish``.
    """

    messages_written: int
    flushed_messages: int

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None: ...
    def write(self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0) -> None: ...
    def write_many(self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0) -> None: ...
    def flush(self) -> None: ...
    def finish(self) -> None: ...
    def close(self) -> None: ...


def _metadata_strings(name: str, data: Mapping[str, Any]) -> dict[str, str]:
    # MCAP metadata values are strings; anything else is stored as its JSON text.
    if not isinstance(name, str):
        raise TypeError(f"metadata name must be a str, got {type(name).__name__}")
    return {str(k): v if isinstance(v, str) else encode(v).decode() for k, v in data.items()} if data else {}


class _SinkBase:
    """Context-manager plumbing shared by the sinks; ``finish`` runs on exit, also after an error."""

    messages_written: int
    flushed_messages: int

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        self.finish()

    def close(self) -> None:
        """Alias of ``finish``."""
        self.finish()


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
        metadata = {name: _metadata_strings(name, data) for name, data in (metadata or {}).items()}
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
            for name, data in metadata.items():
                self._add_metadata(name, data)
            # Schemas and channels open the first chunk, as mcap's own writer puts them: a file cut
            # before its first chunk has no channels, one cut after it has them all.
            self._schemas: list[Schema] = []
            self._channel_records: list[Channel] = []
            self._channels: dict[str, tuple[int, array]] = {}
            for topic, schema in schemas.items():
                record = Schema(id=len(self._schemas) + 1, data=orjson.dumps(schema), encoding=SchemaEncoding.JSONSchema, name=schema["title"])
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
            self._chunk = bytearray(b"".join(_record_bytes(r) for pair in zip(self._schemas, self._channel_records) for r in pair))
            # Header and metadata reach the disk now, so even a run killed before its first chunk
            # leaves a file that says it is kamlog's and carries the config.
            self._flush_file()
        except BaseException:
            try:
                self._file.close()
            except OSError:
                pass  # the error that brought us here says more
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
            return open(self.path, "wb" if overwrite else "xb")
        except FileExistsError:
            raise KamlogError(f"{self.path}: already exists; not overwriting it without --force (overwrite=True)") from None
        except OSError as exc:
            raise KamlogError(f"{self.path}: cannot write ({exc.strerror})") from None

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
            kept = (f"; the file keeps the {self.flushed_messages} messages flushed before it, readable as a "
                    "truncated recording") if self._started else ""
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

    def write(self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0) -> None:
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

    def write_many(self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0) -> None:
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
                field, value, bits = ("log_time_ns", log_time_ns, 64) if not _fits(log_time_ns, 64) else ("sequence", sequence, 32)
                raise RecordingError(f"{self.path}: cannot write a {topic} message: {field} must be an integer in [0, 2**{bits}) (got {value!r})") from None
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
        groups = [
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
            group_offsets.append(_record_bytes(SummaryOffset(group_opcode=opcode, group_start=position, group_length=len(data))))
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


class MemorySink(_SinkBase):
    """In-memory twin of ``Writer`` (STYLE.md item 7): same interface, no file.

    Payloads go through the same JSON encoding and decoding as a recording, so ``messages`` equals
    what ``iter_messages`` reads back from the MCAP file of the same stream.

    Attributes:
        messages: ``[(topic, payload)]`` in write order, payloads decoded from their JSON bytes.
        metadata: ``{name: {key: value}}`` as the MCAP file would hold it.
    """

    def __init__(self, *, metadata: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        self._schemas = load_schemas()
        self._decoders = {topic: _decoder(_neg_inf_fields(s)) for topic, s in self._schemas.items()}
        self.metadata: dict[str, dict[str, str]] = {}
        self.messages: list[tuple[str, dict[str, Any]]] = []
        self._raw: list[tuple[str, bytes]] = []
        self.messages_written = 0
        self.flushed_messages = 0
        for name, data in (metadata or {}).items():
            self.add_metadata(name, data)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        self.metadata[name] = _metadata_strings(name, data)

    def write(self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0) -> None:
        decode = self._decoders.get(topic)
        if decode is None:
            raise RecordingError(f"memory sink: unknown topic {topic!r}; known: {', '.join(self._schemas)}")
        try:
            data = orjson.dumps(payload, default=_default, option=_ORJSON_OPTIONS)
        except TypeError as exc:
            raise RecordingError(f"memory sink: cannot encode a {topic} message ({exc})") from None
        self._raw.append((topic, data))
        self.messages.append((topic, decode(data)))
        self.messages_written += 1

    def write_many(self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0) -> None:
        start = len(self.messages)
        try:
            for topic, payload in messages:
                self.write(topic, payload)
        except RecordingError:
            del self.messages[start:], self._raw[start:]  # all or nothing, as the Writer
            self.messages_written = len(self.messages)
            raise

    def flush(self) -> None:
        self.flushed_messages = self.messages_written

    def finish(self) -> None:
        self.flush()

    def to_recording(self) -> Recording:
        """The messages as a ``Recording`` (the frames ``read`` would return for the same stream)."""
        raw: dict[str, list[bytes]] = {topic: [] for topic in self._schemas}
        for topic, data in self._raw:
            raw[topic].append(data)
        return _build_recording(
            raw,
            {topic: [s] for topic, s in self._schemas.items()},
            path=None,
            metadata=copy.deepcopy(self.metadata),
            truncated=False,
            library=f"kamlog {_kamlog_version()} (memory)",
        )


class NullSink(_SinkBase):
    """Discards everything (for measuring the run loop without recording)."""

    def __init__(self) -> None:
        self.messages_written = 0
        self.flushed_messages = 0

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        pass

    def write(self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0) -> None:
        self.messages_written += 1

    def write_many(self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0) -> None:
        self.messages_written += len(messages)

    def flush(self) -> None:
        self.flushed_messages = self.messages_written

    def finish(self) -> None:
        self.flush()


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------


class _Scan:
    """One pass over an MCAP file: checks it is kamlog's, then yields ``(channel, message)`` in file order.

    ``channels``, ``schemas``, ``metadata`` fill up as the pass proceeds (a linear read meets them on
    the way); ``truncated`` is final once ``messages`` is exhausted.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open ({exc.strerror})") from None
        try:
            self._size = os.fstat(self._file.fileno()).st_size
            if self._file.read(len(MAGIC)) != MAGIC:
                raise RecordingError(f"{self.path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        except BaseException:
            self._file.close()
            raise
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = False
        self.header: Header | None = None

    def _check_header(self, header: Any) -> None:
        if not isinstance(header, Header):
            raise RecordingError(f"{self.path}: an MCAP file without a readable header")
        if header.profile != PROFILE:
            raise RecordingError(
                f"{self.path}: an MCAP file not written by kamlog (profile {header.profile!r}, library {header.library!r})"
            )
        self.header = header

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """Every message of ``topics`` (all when None), in file order."""
        wanted = None if topics is None else {topics} if isinstance(topics, str) else set(topics)
        try:
            yielded = 0
            seeking = self._open_seeking()
            if seeking is not None:
                try:
                    for _, channel, message in seeking.iter_messages(topics=wanted, log_time_order=False):
                        yield channel, message
                        yielded += 1
                    return
                except _READ_ERRORS:
                    pass  # a damaged chunk: read the rest linearly below, skipping what was yielded
            yield from self._linear(wanted, skip=yielded)
        finally:
            self._file.close()

    def _open_seeking(self) -> SeekingReader | None:
        """The indexed reader if the file is finished (footer, summary), else None."""
        self._file.seek(max(0, self._size - len(MAGIC)))
        if self._size < 2 * len(MAGIC) or self._file.read(len(MAGIC)) != MAGIC:
            return None
        try:
            self._file.seek(0)
            reader = SeekingReader(self._file, record_size_limit=self._size)
            self._check_header(reader.get_header())
            summary = reader.get_summary()
            if summary is None:
                return None
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except _READ_ERRORS:
            return None
        self.schemas = dict(summary.schemas)
        self.channels = dict(summary.channels)
        return reader

    def _linear(self, wanted: set[str] | None, *, skip: int) -> Iterator[tuple[Channel, Message]]:
        self._file.seek(0)
        # A record cannot be longer than the file; the limit stops a damaged length field from
        # making the reader allocate gigabytes.
        records = StreamReader(self._file, record_size_limit=self._size).records
        footer = False
        first = True
        try:
            for record in records:
                if first:
                    self._check_header(record)
                    first = False
                elif isinstance(record, Message):
                    channel = self.channels.get(record.channel_id)
                    if channel is None or (wanted is not None and channel.topic not in wanted):
                        continue
                    if skip:
                        skip -= 1
                        continue
                    yield channel, record
                elif isinstance(record, Channel):
                    self.channels[record.id] = record
                elif isinstance(record, Schema):
                    self.schemas[record.id] = record
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = True
        except _READ_ERRORS:
            if first:
                raise RecordingError(f"{self.path}: an MCAP file cut before the end of its header") from None
        self.truncated = not footer

    def topic_schemas(self) -> dict[str, list[dict[str, Any]]]:
        """``{topic: [schema dict, ...]}`` of the kamlog channels seen, oldest version first."""
        return _topic_schemas(self.channels, self.schemas, self.path)


def _topic_schemas(channels: Mapping[int, Channel], schemas: Mapping[int, Schema], path: Path) -> dict[str, list[dict[str, Any]]]:
    """``{topic: [schema dict, ...]}`` of the JSON channels with a JSON Schema, oldest version first."""
    out: dict[str, list[dict[str, Any]]] = {}
    for channel in sorted(channels.values(), key=lambda c: c.id):
        schema = schemas.get(channel.schema_id)
        if schema is None or schema.encoding != SchemaEncoding.JSONSchema or channel.message_encoding != MessageEncoding.JSON:
            continue
        try:
            out.setdefault(channel.topic, []).append(orjson.loads(schema.data))
        except orjson.JSONDecodeError:
            raise RecordingError(f"{path}: the schema of channel {channel.topic} is not valid JSON") from None
    for versions in out.values():
        versions.sort(key=lambda s: s.get("x-kamlog-version", 0))
    return out


_CHUNK_HEADER = struct.Struct("<BQQQQI")  # opcode, length, start time, end time, uncompressed size, crc


@dataclasses.dataclass
class Indexed:
    """What :func:`read_indexed` takes from a finished recording.

    Attributes:
        header: the MCAP header (profile ``kamlog``).
        channels: ``{channel id: Channel}`` and schemas ``{schema id: Schema}`` from the summary.
        metadata: ``{name: {key: value}}`` of the metadata records.
        messages: ``{channel id: [message data, ...]}`` of the wanted channels, in write order.
        first_ns: earliest and ``last_ns`` latest message log time of the file (None without messages).
    """

    header: Header
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    metadata: dict[str, dict[str, str]]
    messages: dict[int, list[bytes]]
    first_ns: int | None
    last_ns: int | None


def read_indexed(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Indexed | None:
    """The messages of a finished recording through its index, without decoding a record in Python.

    The summary's chunk and message indexes give each wanted message's offset inside its
    decompressed chunk; the message data are sliced out directly (numpy gathers the record lengths).
    On a 5000-iteration run recording it gathers the messages 7.8× faster than mcap's
    ``SeekingReader.iter_messages`` (20 vs 153 ms), which makes :func:`read` 2.5× faster.

    Args:
        path: an MCAP file.
        topics: only these channels (default: all).

    Returns:
        The messages, or None when the file needs the record-by-record reader (no footer or summary,
        a cut or damaged chunk, a compression other than zstd).

    Raises:
        RecordingError: the file cannot be opened, is not an MCAP file, or not written by kamlog.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open ({exc.strerror})") from None
    if not data.startswith(MAGIC):
        raise RecordingError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    if not data.endswith(MAGIC) or len(data) < 2 * len(MAGIC):
        return None
    try:
        reader = SeekingReader(io.BytesIO(data), record_size_limit=len(data))
        header = reader.get_header()
        if header.profile != PROFILE:
            raise RecordingError(f"{path}: an MCAP file not written by kamlog (profile {header.profile!r}, library {header.library!r})")
        summary = reader.get_summary()
        if summary is None:
            return None
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except _READ_ERRORS + (ValueError,):
        return None
    wanted = None if topics is None else {topics} if isinstance(topics, str) else set(topics)
    channels = dict(summary.channels)
    messages: dict[int, list[bytes]] = {cid: [] for cid, ch in channels.items() if wanted is None or ch.topic in wanted}
    decompressor = zstandard.ZstdDecompressor()
    first = last = None
    try:
        for index in summary.chunk_indexes:
            if index.compression not in ("zstd", "") or (index.message_end_time and not index.message_index_offsets):
                return None
            first = index.message_start_time if first is None else min(first, index.message_start_time)
            last = index.message_end_time if last is None else max(last, index.message_end_time)
            # Chunk record: header, then compression (u32 length + text), then records (u64 length + bytes).
            pos = index.chunk_start_offset + _CHUNK_HEADER.size
            (name_length,) = struct.unpack_from("<I", data, pos)
            pos += 4 + name_length
            (records_length,) = struct.unpack_from("<Q", data, pos)
            pos += 8
            records = data[pos : pos + records_length]
            if index.compression == "zstd":
                records = decompressor.decompress(records, max_output_size=index.uncompressed_size)
            as_bytes = np.frombuffer(records, np.uint8)
            for channel_id, offset in index.message_index_offsets.items():
                out = messages.get(channel_id)
                if out is None:
                    continue
                # MessageIndex record: opcode, length, channel id, then (log time, offset) u64 pairs.
                (pairs_length,) = struct.unpack_from("<I", data, offset + 11)
                pairs = np.frombuffer(data, "<u8", count=pairs_length // 8, offset=offset + 15).reshape(-1, 2)
                starts = pairs[:, 1].astype(np.int64)
                # Each message record's u64 length sits right after its opcode: gather the 8 bytes.
                lengths = as_bytes[(starts + 1)[:, None] + np.arange(8)].copy().view("<u8").ravel().astype(np.int64)
                ends = starts + 9 + lengths
                if len(ends) and ends[-1] > len(records):
                    return None
                out.extend(records[a:b] for a, b in zip((starts + _MESSAGE_HEAD.size).tolist(), ends.tolist()))
    except (zstandard.ZstdError, struct.error, IndexError, ValueError):
        return None
    return Indexed(header, channels, dict(summary.schemas), metadata, messages, first, last)


def iter_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[tuple[str, dict[str, Any], int]]:
    """The raw messages of a recording in file order (which is write order).

    Args:
        path: a kamlog MCAP file, finished or truncated.
        topics: only these channels (default: all).

    Yields:
        ``(topic, payload, log_time_ns)``; ``null`` in −inf-encoded fields is returned as ``-inf``.

    Raises:
        RecordingError: not an MCAP file, or not written by kamlog.
    """
    scan = _Scan(path)
    decoders: dict[int, Any] = {}
    for channel, message in scan.messages(topics):
        decode = decoders.get(channel.id)
        if decode is None:
            schema = scan.schemas.get(channel.schema_id)
            decode = decoders[channel.id] = _decoder(_neg_inf_fields(orjson.loads(schema.data)) if schema else ())
        yield channel.topic, decode(message.data), message.log_time


class Recording(Mapping[str, pl.DataFrame]):
    """A recording read back: ``{topic: polars.DataFrame}`` plus what the file says about itself.

    Attributes:
        path: the file read (None for ``MemorySink.to_recording()``).
        metadata: MCAP metadata records, ``{name: {key: value}}`` (values are strings).
        truncated: True when the file had no footer or ended mid-record (a crashed run); the frames
            then hold every message of every complete chunk.
        schema_versions: ``{topic: x-kamlog-version}`` of the schema each channel was written with.
        schemas: ``{topic: schema dict}`` as embedded in the file.
        library: the writer's MCAP ``library`` string.
    """

    def __init__(self, frames, *, path, metadata, truncated, schema_versions, schemas, library) -> None:
        self._frames: dict[str, pl.DataFrame] = frames
        self.path: Path | None = path
        self.metadata: dict[str, dict[str, str]] = metadata
        self.truncated: bool = truncated
        self.schema_versions: dict[str, int] = schema_versions
        self.schemas: dict[str, dict[str, Any]] = schemas
        self.library: str = library

    def __getitem__(self, topic: str) -> pl.DataFrame:
        try:
            return self._frames[topic]
        except KeyError:
            raise KeyError(f"{self.path or 'recording'} has no channel {topic!r}; it has {', '.join(self._frames)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._frames)

    def __len__(self) -> int:
        return len(self._frames)

    def __repr__(self) -> str:
        counts = ", ".join(f"{t}: {len(f)}" for t, f in self._frames.items())
        return f"Recording({str(self.path)!r}, truncated={self.truncated}, {{{counts}}})"


def read(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Recording:
    """Read a kamlog recording into one polars DataFrame per channel.

    Args:
        path: a kamlog MCAP file; a footerless or cut file is read up to its last complete chunk.
        topics: only these channels (default: every channel in the file).

    Returns:
        The ``Recording`` (see the module docstring for the column types).

    Raises:
        RecordingError: not an MCAP file, an MCAP file not written by kamlog, or a message that does
            not fit its schema.
    """
    topics = None if topics is None else [topics] if isinstance(topics, str) else list(topics)
    indexed = read_indexed(path, topics)
    if indexed is not None:
        by_topic = _topic_schemas(indexed.channels, indexed.schemas, Path(path))
        if not by_topic:
            raise RecordingError(f"{path}: an MCAP file not written by kamlog (it has no kamlog schemas)")
        if topics is not None:
            by_topic = {t: s for t, s in by_topic.items() if t in topics}
        data = {topic: [] for topic in by_topic}
        for channel in sorted(indexed.channels.values(), key=lambda c: c.id):
            if channel.topic in data:
                data[channel.topic].extend(indexed.messages.get(channel.id, ()))
        return _build_recording(data, by_topic, path=Path(path), metadata=indexed.metadata, truncated=False,
                                library=indexed.header.library)
    scan = _Scan(path)
    raw: dict[int, list[bytes]] = {}
    for channel, message in scan.messages(topics):
        raw.setdefault(channel.id, []).append(message.data)
    if scan.header is None:  # pragma: no cover - _Scan raises before this
        raise RecordingError(f"{scan.path}: an MCAP file without a readable header")
    by_topic = scan.topic_schemas()
    if not by_topic and not scan.truncated:
        raise RecordingError(f"{scan.path}: an MCAP file not written by kamlog (it has no kamlog schemas)")
    if topics is not None:
        by_topic = {t: s for t, s in by_topic.items() if t in topics}
    data: dict[str, list[bytes]] = {topic: [] for topic in by_topic}
    for channel in sorted(scan.channels.values(), key=lambda c: c.id):
        if channel.topic in data:
            data[channel.topic].extend(raw.get(channel.id, ()))
    return _build_recording(data, by_topic, path=scan.path, metadata=scan.metadata, truncated=scan.truncated, library=scan.header.library)


def _build_recording(raw: dict[str, list[bytes]], schemas: dict[str, list[dict[str, Any]]], *, path, metadata, truncated, library) -> Recording:
    frames = {}
    for topic, versions in schemas.items():
        newest = versions[-1]
        frames[topic] = _frame(topic, newest, raw.get(topic, []), path)
    return Recording(
        frames,
        path=path,
        metadata=metadata,
        truncated=truncated,
        schema_versions={t: v[-1].get("x-kamlog-version") for t, v in schemas.items()},
        schemas={t: v[-1] for t, v in schemas.items()},
        library=library,
    )


def _frame(topic: str, schema: Mapping[str, Any], messages: list[bytes], path: Path | None) -> pl.DataFrame:
    columns = {name: _dtype(prop) for name, prop in schema.get("properties", {}).items()}
    if not messages:
        return pl.DataFrame(schema=columns)
    try:
        # polars' NDJSON reader parses in Rust against the schema: no per-message Python decoding.
        frame = pl.read_ndjson(io.BytesIO(b"\n".join(messages)), schema=columns)
    except pl.exceptions.PolarsError as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"{path or 'recording'}: {topic} messages do not fit their schema ({first_line})") from None
    neg_inf = _neg_inf_fields(schema)
    if neg_inf:
        frame = frame.with_columns(pl.col(name).fill_null(NEG_INF) for name in neg_inf)
    return frame


def _dtype(node: Mapping[str, Any]) -> pl.DataType:
    """The polars dtype of one JSON Schema node; String (JSON text) when the schema fixes no single shape."""
    found = _fixed_dtype(node)
    return pl.String() if found is None else found


def _fixed_dtype(node: Mapping[str, Any]) -> pl.DataType | None:
    if "enum" in node:
        return pl.String() if all(isinstance(v, str) for v in node["enum"]) else None
    kinds = node.get("type")
    kinds = [kinds] if isinstance(kinds, str) else [k for k in (kinds or []) if k != "null"]
    if len(kinds) != 1:
        return None
    kind = kinds[0]
    if kind == "integer":
        return pl.Int64()
    if kind == "number":
        return pl.Float64()
    if kind == "boolean":
        return pl.Boolean()
    if kind == "string":
        return pl.String()
    if kind == "array":
        items = node.get("items")
        inner = _fixed_dtype(items) if isinstance(items, Mapping) else None
        return None if inner is None else pl.List(inner)
    if kind == "object":
        props = node.get("properties")
        if not props:
            return None
        return pl.Struct({name: _dtype(prop) for name, prop in props.items()})
    return None


# --------------------------------------------------------------------------------------------------
# Validation (tests and tools, never the hot loop)
# --------------------------------------------------------------------------------------------------


def validate(source: str | os.PathLike[str] | Iterable[tuple], *, max_errors: int = 5) -> int:
    """Validate every message against its channel's JSON Schema.

    Args:
        source: a recording path (messages are checked against the schemas embedded in the file), or
            an iterable of ``(topic, payload, ...)`` tuples such as ``MemorySink.messages`` (checked
            against ``load_schemas()`` after the recorder's JSON encoding, so −inf is checked as null).
        max_errors: how many problems to list in the error.

    Returns:
        The number of messages validated.

    Raises:
        RecordingError: some message does not fit its schema (the first ``max_errors`` are named).
        KamlogError: jsonschema is not installed (it comes with the ``test`` extra).
    """
    try:
        import jsonschema
    except ImportError:  # pragma: no cover - jsonschema is in the test extra
        raise KamlogError("validate needs jsonschema: pip install 'kamlog[test]'") from None

    label = "messages"
    if isinstance(source, (str, os.PathLike)):
        label = str(source)
        scan = _Scan(source)

        def wire() -> Iterator[tuple[str, Any]]:
            for channel, message in scan.messages():
                yield channel.id, message.data

        stream = wire()
        validators: dict[Any, Any] = {}

        def validator_for(key):
            if key not in validators:
                channel = scan.channels[key]
                validators[key] = (channel.topic, _validator(jsonschema, orjson.loads(scan.schemas[channel.schema_id].data)))
            return validators[key]
    else:
        schemas = load_schemas()
        stream = ((item[0], encode(item[1])) for item in source)
        validators = {}

        def validator_for(key):
            if key not in validators:
                if key not in schemas:
                    raise RecordingError(f"{label}: unknown topic {key!r}")
                validators[key] = (key, _validator(jsonschema, schemas[key]))
            return validators[key]

    problems: list[str] = []
    failed = count = 0
    for index, (key, data) in enumerate(stream):
        topic, check = validator_for(key)
        error = jsonschema.exceptions.best_match(check.iter_errors(orjson.loads(data)))
        count += 1
        if error is None:
            continue
        failed += 1
        if len(problems) < max_errors:
            where = "/".join(str(p) for p in error.absolute_path) or "(message)"
            problems.append(f"message {index} on {topic} at {where}: {error.message}")
    if failed:
        more = f"; and {failed - len(problems)} more" if failed > len(problems) else ""
        raise RecordingError(f"{label}: {failed} of {count} message(s) do not fit their schema: " + "; ".join(problems) + more)
    return count


def _validator(jsonschema, schema: Mapping[str, Any]):
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


@functools.cache
def _kamlog_version() -> str:
    from kamlog import __version__

    return __version__


__all__ = [
    "PROFILE",
    "MemorySink",
    "NullSink",
    "Recording",
    "Sink",
    "Writer",
    "encode",
    "iter_messages",
    "load_schemas",
    "read",
    "schema_dir",
    "validate",
]

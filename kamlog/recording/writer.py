"""The MCAP writer of kamlog recordings: every step of a run as JSON messages in zstd chunks.

``Writer`` joins the package's layers: kamlog's channel schemas and JSON encoding, the file policy
(``files``: opening, the lock, overwrite, the timed flush) and the MCAP format
(``format.stream_writer``). It registers every channel schema at start-up (``jsonschema`` schema
encoding, ``json`` messages, the version in the channel metadata ``schema_version``) and writes the
run configuration as metadata before any message. After a kill, every message written more than
``flush_interval`` before the last ``write`` is on disk (``flushed_messages`` says how many);
``finish()`` writes the summary and footer: call it in ``finally``.
"""

from __future__ import annotations

import operator
import os
import struct
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import mcap
import orjson
from mcap.well_known import MessageEncoding, SchemaEncoding

from kamlog.errors import KamlogError, RecordingError, RecordingWriteError
from kamlog.recording.encoding import encode, metadata_strings
from kamlog.recording.files import TimedFlush, discard, open_for_writing
from kamlog.recording.format.stream_writer import ClosedChunk, StreamWriter
from kamlog.recording.schemas import PROFILE, cached_schemas, kamlog_version, schema_dir
from kamlog.recording.sinks import SinkBase

ZSTD_LEVEL = 1
"""zstd level of the chunks: on kamlog's JSON chunks faster than the default, 3, and no larger (docs/benchmarks.md)."""


class Writer(SinkBase):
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
        schemas = cached_schemas(str(schema_dir()))  # read only here: no defensive copy
        if topics is not None:
            unknown = sorted(set(topics) - set(schemas))
            if unknown:
                raise RecordingError(f"{self.path}: unknown topic(s) {', '.join(unknown)}")
            schemas = {topic: schemas[topic] for topic in topics}
        metadata_records = {name: metadata_strings(name, data) for name, data in (metadata or {}).items()}
        self._file = open_for_writing(self.path, overwrite=overwrite, parents=parents)
        self._encode = encode  # a function: a functools.partial of orjson.dumps with keywords is slower per call
        self._mcap = StreamWriter(self._file, encode=self._encode, chunk_size=chunk_size, zstd_level=ZSTD_LEVEL)
        try:
            try:
                self._mcap.start(PROFILE, f"kamlog {kamlog_version()}; mcap {mcap.__version__}")
                for name, data in metadata_records.items():
                    self._mcap.add_metadata(name, data)
            except OSError as exc:
                raise self._write_failed(exc) from None
            # Schemas and channels open the first chunk, as mcap's own writer puts them: a file cut
            # before its first chunk has no channels, one cut after it has them all.
            for topic, schema in schemas.items():
                self._mcap.register(
                    topic,
                    schema_name=schema["title"],
                    schema_encoding=SchemaEncoding.JSONSchema,
                    schema_data=orjson.dumps(schema),
                    message_encoding=MessageEncoding.JSON,
                    metadata={"schema_version": str(schema["x-kamlog-version"])},
                )
            # Header and metadata reach the disk now, so even a run killed before its first chunk
            # leaves a file that says it is kamlog's and carries the config.
            self._flush_file()
        except BaseException:
            discard(self.path, self._file)
            raise
        self._started = True
        self._timer = TimedFlush(self.flush_interval)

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

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write one MCAP metadata record now (the run config belongs in the constructor's ``metadata``)."""
        self._check_open()
        self._timer.drain()
        try:
            self._mcap.add_metadata(name, metadata_strings(name, data))
        except OSError as exc:
            raise self._write_failed(exc) from None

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
        # One call per iteration rather than per message saves recorder time in a run (bench/bench_run.py;
        # the figure is in docs/benchmarks.md).
        if self._finished or self._broken is not None:
            self._check_open()
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        try:
            full = self._mcap.write_many(messages, log_time_ns, sequence)
        except (KeyError, TypeError, struct.error) as exc:
            raise self._message_error(exc, messages, log_time_ns, sequence) from None
        self.messages_written += len(messages)
        if full or self._timer.due():
            if self.flush_interval > 0:
                self._flush_in_background()
            else:
                self.flush()  # flush_interval=0 asks for every message on disk before write returns

    def _message_error(
        self, exc: Exception, messages: Sequence[tuple[str, Mapping[str, Any]]], log_time_ns: Any, sequence: Any
    ) -> RecordingError:
        """The one-line error of a failed ``write_many`` (its messages were dropped): the first message
        that fails, in the order the write checks them (topic, encoding, then the MCAP fields)."""
        known = self._mcap.topics
        for topic, payload in messages:
            if topic not in known:
                return RecordingError(f"{self.path}: unknown topic {topic!r}; known: {', '.join(known)}")
            try:
                self._encode(payload)
            except TypeError as error:
                return RecordingError(f"{self.path}: cannot encode a {topic} message ({error})")
            if isinstance(exc, struct.error):
                field, value, bits = (
                    ("log_time_ns", log_time_ns, 64) if not _fits(log_time_ns, 64) else ("sequence", sequence, 32)
                )
                return RecordingError(
                    f"{self.path}: cannot write a {topic} message: "
                    f"{field} must be an integer in [0, 2**{bits}) (got {value!r})"
                )
        return RecordingError(f"{self.path}: cannot write a message ({exc})")

    def flush(self) -> None:
        """Close the open chunk and hand everything to the operating system (no fsync); on return
        every message written so far is in the file."""
        self._check_open()
        self._timer.drain()
        closed = self._mcap.close_chunk()
        if closed is not None:
            self._write_chunk(closed)
        self._flush_file()
        self.flushed_messages = self.messages_written
        self._timer.restart()

    def _flush_in_background(self) -> None:
        """The timed flush: close the open chunk now, compress and write it on the worker thread.

        One chunk is in flight at a time, so memory stays bounded and chunks reach the file in
        order; ``flushed_messages`` counts a chunk only once it is in the file.
        """
        self._timer.drain()
        closed = self._mcap.close_chunk()
        if closed is not None:
            self._timer.submit(self._write_chunk_and_flush, closed, self.messages_written)
        self._timer.restart()

    def _write_chunk_and_flush(self, closed: ClosedChunk, count: int) -> None:
        self._write_chunk(closed)
        self._flush_file()
        self.flushed_messages = count

    def _write_chunk(self, closed: ClosedChunk) -> None:
        try:
            self._mcap.write_chunk(closed)
        except OSError as exc:
            raise self._write_failed(exc) from None

    def finish(self) -> None:
        """Write the summary and footer and close the file. Idempotent; safe in ``finally``."""
        if self._finished:
            return
        self._finished = True
        try:
            self._timer.shutdown()
            if self._broken is not None:
                return  # already reported; the file ends where the failed write cut it
            try:
                self._mcap.finish()
            except OSError as exc:
                raise self._write_failed(exc) from None
        finally:
            try:
                self._file.close()  # flushes: the last write can fail here
            except OSError as exc:
                if self._broken is None:
                    raise self._write_failed(exc) from None
        self.flushed_messages = self.messages_written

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

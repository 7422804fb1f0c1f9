"""Reading a recording: the index reader for finished files, the record-by-record scanner for the rest.

A finished file (footer, summary) is read through its summary's chunk and message indexes
(:func:`read_indexed`); a footerless or cut file, or one the index reader cannot use, is read
linearly record by record (``_Scan``), returning every complete chunk and reporting
``truncated=True``. Reading never executes code: it parses MCAP records and JSON only.
"""

from __future__ import annotations

import dataclasses
import io
import os
import struct
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding

from kamlog.errors import RecordingError
from kamlog.recording.encoding import _decoder
from kamlog.recording.frames import Recording, _build_recording
from kamlog.recording.schemas import MAGIC, PROFILE, _neg_inf_fields

# What breaks the MCAP reader on a footerless or cut file (reference/mcap-rerun.md, "Truncated files").
_READ_ERRORS = (McapError, struct.error, zstandard.ZstdError, EOFError)

# The message record's fixed head (opcode, length, channel id, sequence, log and publish time).
_MESSAGE_HEAD_SIZE = 31


class _Scan:
    """One pass over an MCAP file: checks it is kamlog's, then yields ``(channel, message)`` in file order.

    ``channels``, ``schemas``, ``metadata`` fill up as the pass proceeds (a linear read meets them on
    the way); ``truncated`` is final once ``messages`` is exhausted.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - the scan holds it; messages() closes it when done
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
                f"{self.path}: an MCAP file not written by kamlog " f"(profile {header.profile!r}, library {header.library!r})"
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
    except (*_READ_ERRORS, ValueError):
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
                out.extend(records[a:b] for a, b in zip((starts + _MESSAGE_HEAD_SIZE).tolist(), ends.tolist(), strict=True))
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
        data: dict[str, list[bytes]] = {topic: [] for topic in by_topic}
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
    data = {topic: [] for topic in by_topic}
    for channel in sorted(scan.channels.values(), key=lambda c: c.id):
        if channel.topic in data:
            data[channel.topic].extend(raw.get(channel.id, ()))
    return _build_recording(data, by_topic, path=scan.path, metadata=scan.metadata, truncated=scan.truncated, library=scan.header.library)


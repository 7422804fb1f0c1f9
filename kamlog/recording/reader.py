"""Reading a recording: ``read`` (polars frames), ``iter_messages`` (decoded payloads), with their status.

Both go through one verified pass over the file (:mod:`kamlog.recording.format.scanner`): a finished, a
footerless or cut, and a damaged file are read the same way, chunk by chunk, keeping every intact
chunk. The recording says what it is: ``truncated`` (cut off: every complete chunk is there) or
``damaged`` (a chunk failed its CRC, the index disagreed with the data, ...; ``damage`` says what,
``lost_iterations`` which iterations went with it). Reading never executes code: it parses MCAP
records and JSON only, and every failure is a ``RecordingError`` naming the file.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.records import Channel, Header, Schema
from mcap.well_known import MessageEncoding, SchemaEncoding

from kamlog.errors import RecordingError
from kamlog.recording.encoding import decoder, is_json_object_line
from kamlog.recording.format import scanner
from kamlog.recording.format.scanner import Contents
from kamlog.recording.frames import Recording, build_recording
from kamlog.recording.schemas import PROFILE, neg_inf_fields


def scan(path: str | os.PathLike, topics: set[str] | None = None, *, stream: bool = False) -> Contents:
    """One verified pass over a kamlog recording (:func:`kamlog.recording.format.scanner.scan`).

    The file must carry kamlog's profile; in a file found damaged, a chunk holding a message that is
    not one JSON object on one line is dropped (its bytes were edited with its CRC fixed).

    Raises:
        RecordingError: the file cannot be opened, is not an MCAP file or not written by kamlog.
    """
    return scanner.scan(path, topics, stream=stream, profile=PROFILE, message_ok=is_json_object_line)


def _wanted(topics: Iterable[str] | str | None) -> set[str] | None:
    if topics is None:
        return None
    return {topics} if isinstance(topics, str) else set(topics)


def _topic_schemas(
    channels: Mapping[int, Channel], schemas: Mapping[int, Schema], path: Path
) -> dict[str, list[dict[str, Any]]]:
    """``{topic: [schema dict, ...]}`` of the JSON channels with a JSON Schema, oldest version first."""
    out: dict[str, list[dict[str, Any]]] = {}
    for channel in sorted(channels.values(), key=lambda c: c.id):
        schema = schemas.get(channel.schema_id)
        if (
            schema is None
            or schema.encoding != SchemaEncoding.JSONSchema
            or channel.message_encoding != MessageEncoding.JSON
        ):
            continue
        try:
            parsed = orjson.loads(schema.data)
        except orjson.JSONDecodeError:
            raise RecordingError(f"{path}: the schema of channel {channel.topic} is not valid JSON") from None
        if not isinstance(parsed, dict):
            raise RecordingError(f"{path}: the schema of channel {channel.topic} is not a JSON object")
        out.setdefault(channel.topic, []).append(parsed)
    for versions in out.values():
        versions.sort(key=lambda s: s.get("x-kamlog-version", 0) if isinstance(s.get("x-kamlog-version"), int) else 0)
    return out


def lost_iterations(contents: Contents) -> list[tuple[int, int]]:
    """``[(first, last)]`` ranges of iterations missing from a damaged recording.

    The iterations are the message sequence numbers of the busiest channel (the run loop writes one
    message per iteration on it); missing are the gaps from 0 to the last iteration read, or to the
    last one the intact summary counts.
    """
    if not contents.damaged or not contents.sequences:
        return []
    channel_id = max(contents.sequences, key=lambda cid: (len(contents.sequences[cid]), -cid))
    present = np.unique(contents.sequences[channel_id])
    upper = int(present.max()) if len(present) else -1
    if contents.expected_counts:
        upper = max(upper, int(contents.expected_counts.get(channel_id, 0)) - 1)
    if upper < 0:
        return []
    # The gaps between consecutive present iterations, without materialising 0..upper: a damaged
    # sequence number can be ~2**32 (an arange of it was a 24 GiB allocation in the slow fuzz corpus).
    edges = np.concatenate([[-1], present[(present >= 0) & (present <= upper)].astype(np.int64), [upper + 1]])
    gaps = np.flatnonzero(np.diff(edges) > 1)
    return [(int(edges[i]) + 1, int(edges[i + 1]) - 1) for i in gaps]


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, dict[str, Any], int]]:
    """The raw messages of a recording in file order (which is write order), from its intact chunks.

    Args:
        path: a kamlog MCAP file, finished, truncated or damaged.
        topics: only these channels (default: all).

    Yields:
        ``(topic, payload, log_time_ns)``; ``null`` in −inf-encoded fields is returned as ``-inf``.

    Raises:
        RecordingError: not an MCAP file, not written by kamlog, or a message that is not a JSON object.
    """
    contents = scan(path, _wanted(topics), stream=True)
    decoders: dict[int, Any] = {}
    for channel_id, data, log_time in contents.stream or ():
        channel = contents.channels[channel_id]
        decode = decoders.get(channel_id)
        if decode is None:
            schema = contents.schemas.get(channel.schema_id)
            try:
                neg_inf = neg_inf_fields(orjson.loads(schema.data)) if schema else ()
            except orjson.JSONDecodeError:
                neg_inf = ()
            decode = decoders[channel_id] = decoder(neg_inf)
        try:
            payload = decode(data)
        except (orjson.JSONDecodeError, TypeError) as exc:
            raise RecordingError(f"{contents.path}: a {channel.topic} message is not valid JSON ({exc})") from None
        if not isinstance(payload, dict):
            raise RecordingError(f"{contents.path}: a {channel.topic} message is not a JSON object")
        yield channel.topic, payload, log_time


def read(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Recording:
    """Read a kamlog recording into one polars DataFrame per channel.

    Args:
        path: a kamlog MCAP file; a footerless or cut file is read up to its last complete chunk, a
            damaged one keeps every intact chunk (``Recording.damaged``, ``damage``, ``lost_iterations``).
        topics: only these channels (default: every channel in the file).

    Returns:
        The ``Recording`` (see :mod:`kamlog.recording.frames` for the column types).

    Raises:
        RecordingError: not an MCAP file, an MCAP file not written by kamlog, or a message that does
            not fit its schema.
    """
    wanted = _wanted(topics)
    contents = scan(path, wanted)
    by_topic = _topic_schemas(contents.channels, contents.schemas, contents.path)
    if not by_topic and not (contents.truncated or contents.damaged):
        raise RecordingError(f"{contents.path}: an MCAP file not written by kamlog (it has no kamlog schemas)")
    if wanted is not None:
        by_topic = {t: s for t, s in by_topic.items() if t in wanted}
    data: dict[str, list[bytes]] = {topic: [] for topic in by_topic}
    for channel in sorted(contents.channels.values(), key=lambda c: c.id):
        if channel.topic in data:
            data[channel.topic].extend(contents.data.get(channel.id, ()))
    return build_recording(
        data,
        by_topic,
        path=contents.path,
        metadata=contents.metadata,
        truncated=contents.truncated,
        library=contents.header.library,
        damage=contents.problems,
        lost_iterations=lost_iterations(contents),
    )


@dataclasses.dataclass
class Indexed:
    """The messages of a finished, undamaged recording (what :func:`read_indexed` returns).

    Attributes:
        header: the MCAP header (profile ``kamlog``).
        channels: ``{channel id: Channel}`` and schemas ``{schema id: Schema}``.
        metadata: ``{name: {key: value}}`` of the metadata records.
        messages: ``{channel id: [message data, ...]}`` of the wanted channels, in write order.
        first_ns: earliest and ``last_ns`` latest message log time (None without messages).
    """

    header: Header
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    metadata: dict[str, dict[str, str]]
    messages: dict[int, list[bytes]]
    first_ns: int | None
    last_ns: int | None


def read_indexed(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Indexed | None:
    """The raw message data of a finished recording with nothing wrong in it; None for any other file.

    Raises:
        RecordingError: the file cannot be opened, is not an MCAP file, or not written by kamlog.
    """
    contents = scan(path, _wanted(topics))
    if not contents.finished or contents.damaged:
        return None
    return Indexed(
        contents.header,
        contents.channels,
        contents.schemas,
        contents.metadata,
        contents.data,
        contents.first_ns,
        contents.last_ns,
    )

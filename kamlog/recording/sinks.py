"""What the run loop writes to: the ``Sink`` protocol, and the MCAP writer's twins ``MemorySink`` and ``NullSink``.

``MemorySink`` is the in-memory twin of :class:`kamlog.recording.writer.Writer`:
the same interface and the same JSON encoding, so its messages equal what a recording of the same
stream reads back. ``NullSink`` discards everything (for measuring the run loop without recording).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import orjson

from kamlog.errors import RecordingError
from kamlog.recording.encoding import ORJSON_OPTIONS, decoder, json_default, metadata_strings
from kamlog.recording.frames import Recording, build_recording
from kamlog.recording.schemas import kamlog_version, load_schemas, neg_inf_fields


class Sink(Protocol):
    """What the run loop writes to: ``Writer`` (MCAP), ``MemorySink`` or ``NullSink``.

    All three are context managers whose exit calls ``finish``; ``close`` is an alias of ``finish``.
    """

    messages_written: int
    flushed_messages: int

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None: ...
    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None: ...
    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None: ...
    def flush(self) -> None: ...
    def finish(self) -> None: ...
    def close(self) -> None: ...


class SinkBase:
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

    def finish(self) -> None:  # every sink defines its own
        raise NotImplementedError


class MemorySink(SinkBase):
    """In-memory twin of ``Writer``: same interface, no file.

    Payloads go through the same JSON encoding and decoding as a recording, so ``messages`` equals
    what ``iter_messages`` reads back from the MCAP file of the same stream.

    Attributes:
        messages: ``[(topic, payload)]`` in write order, payloads decoded from their JSON bytes.
        metadata: ``{name: {key: value}}`` as the MCAP file would hold it.
    """

    def __init__(self, *, metadata: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        self._schemas = load_schemas()
        self._decoders = {topic: decoder(neg_inf_fields(s)) for topic, s in self._schemas.items()}
        self.metadata: dict[str, dict[str, str]] = {}
        self.messages: list[tuple[str, dict[str, Any]]] = []
        self._raw: list[tuple[str, bytes]] = []
        self.messages_written = 0
        self.flushed_messages = 0
        for name, data in (metadata or {}).items():
            self.add_metadata(name, data)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        self.metadata[name] = metadata_strings(name, data)

    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        decode = self._decoders.get(topic)
        if decode is None:
            raise RecordingError(f"memory sink: unknown topic {topic!r}; known: {', '.join(self._schemas)}")
        try:
            data = orjson.dumps(payload, default=json_default, option=ORJSON_OPTIONS)
        except TypeError as exc:
            raise RecordingError(f"memory sink: cannot encode a {topic} message ({exc})") from None
        self._raw.append((topic, data))
        self.messages.append((topic, decode(data)))
        self.messages_written += 1

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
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
        return build_recording(
            raw,
            {topic: [s] for topic, s in self._schemas.items()},
            path=None,
            metadata=copy.deepcopy(self.metadata),
            truncated=False,
            library=f"kamlog {kamlog_version()} (memory)",
        )


class NullSink(SinkBase):
    """Discards everything (for measuring the run loop without recording)."""

    def __init__(self) -> None:
        self.messages_written = 0
        self.flushed_messages = 0

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        pass

    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        self.messages_written += 1

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        self.messages_written += len(messages)

    def flush(self) -> None:
        self.flushed_messages = self.messages_written

    def finish(self) -> None:
        self.flush()

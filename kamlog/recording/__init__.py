"""MCAP recording: write every step of a run as JSON messages, read a recording back as polars frames.

A recording is one MCAP file per run: one JSON Schema per channel, JSON messages in zstd chunks, the run
configuration as MCAP metadata. Three layers, each importing only those below it: ``format/`` (MCAP on
streams, knowing nothing of kamlog), ``files`` (opening, the lock, overwrite, the timed crash-safe flush)
and kamlog's own modules (``schemas``, ``encoding``, ``frames``, ``writer``, ``sinks``, ``reader``,
``validation``, ``guard``). Everything public is importable from ``kamlog.recording`` (``Writer``, the
sinks, ``read``, ``iter_messages``, ``read_indexed``, ``validate``, ``Recording``, ...). Every failure is a
``KamlogError`` naming the file (``kamlog.errors.RecordingError``, ``RecordingWriteError``). The map of
the layers: docs/architecture.md; what reading checks: docs/recordings.md.
"""

import importlib
from typing import TYPE_CHECKING, Any

from kamlog.recording.encoding import NEG_INF, encode
from kamlog.recording.format.records import MAGIC
from kamlog.recording.frames import Recording
from kamlog.recording.schemas import PROFILE, load_schemas, schema_dir
from kamlog.recording.sinks import MemorySink, NullSink, Sink
from kamlog.recording.writer import Writer

if TYPE_CHECKING:
    from kamlog.recording.reader import Indexed, iter_messages, read, read_indexed
    from kamlog.recording.validation import validate

# The reading half (the scanner and mcap's record types) is imported on first use, not with the package:
# a run only writes, and every run imports the package.
_READING = {
    "Indexed": "reader",
    "iter_messages": "reader",
    "read": "reader",
    "read_indexed": "reader",
    "validate": "validation",
}


def __getattr__(name: str) -> Any:
    if name in _READING:
        value = getattr(importlib.import_module(f"kamlog.recording.{_READING[name]}"), name)
        globals()[name] = value  # once: later lookups are plain module attributes
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "MAGIC",
    "NEG_INF",
    "PROFILE",
    "Indexed",
    "MemorySink",
    "NullSink",
    "Recording",
    "Sink",
    "Writer",
    "encode",
    "iter_messages",
    "load_schemas",
    "read",
    "read_indexed",
    "schema_dir",
    "validate",
]

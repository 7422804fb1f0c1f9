"""MCAP recording: write every step of a run as JSON messages, read a recording back as polars frames.

A recording is one MCAP file per run (DESIGN.md, "Recording (MCAP)"): one JSON Schema per channel,
JSON messages in zstd chunks, the run configuration as MCAP metadata. What lives where:

- ``schemas``: the channel schemas in ``schemas/`` (``load_schemas``, ``schema_dir``), the MCAP
  profile ``PROFILE``.
- ``encoding``: the JSON bytes of a payload (``encode``) and the ``null`` ↔ −inf convention.
- ``writer``: ``Writer``, the MCAP writer with its timed flush on a worker thread (crash safety).
- ``sinks``: the ``Sink`` protocol and the writer's twins ``MemorySink`` and ``NullSink``.
- ``reader``: ``read`` and ``iter_messages`` (with the recording's status: intact, ``truncated`` or
  ``damaged`` and what was lost), ``read_indexed`` for finished undamaged files.
- ``scanner``: the one verified pass over a file's records (CRCs, summary against data, resync
  after damage), for finished, footerless, cut and damaged files alike.
- ``chunks``: one chunk decompressed, CRC-checked and split into messages through its index.
- ``guard``: the boundary where any other failure while using a recording becomes a
  ``RecordingError`` naming the file.
- ``frames``: polars frame building from message bytes and the ``Recording`` mapping it returns.
- ``validation``: ``validate``, messages against their JSON Schema (tests and tools).

Everything public is importable from ``kamlog.recording`` itself.
"""

from kamlog.recording.encoding import NEG_INF, encode
from kamlog.recording.format.records import MAGIC
from kamlog.recording.frames import Recording
from kamlog.recording.reader import Indexed, iter_messages, read, read_indexed
from kamlog.recording.schemas import PROFILE, load_schemas, schema_dir
from kamlog.recording.sinks import MemorySink, NullSink, Sink
from kamlog.recording.validation import validate
from kamlog.recording.writer import Writer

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

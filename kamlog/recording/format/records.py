"""MCAP record framing shared by the writer and the readers: the magic, the record head, one record to bytes.

Every MCAP record is an opcode (u8), the length of its body (u64) and the body. The records' fields
are serialised and parsed by mcap's own classes (``mcap.records``); only the message record, written
~4.5 times per iteration, and the bulk message indexes are packed by hand (see ``stream_writer``).
"""

from __future__ import annotations

import io
import struct
from typing import Any

from mcap.data_stream import ReadDataStream, RecordBuilder

MAGIC = b"\x89MCAP0\r\n"
"""The bytes that open and close every MCAP file."""

RECORD_HEAD = struct.Struct("<BQ")
"""Opcode and body length, before every record's body."""


def record_bytes(record: Any) -> bytes:
    """One MCAP record (an ``mcap.records`` instance) as bytes, through mcap's own serialisation."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def parse_record(record_type: Any, data: bytes, body: int, end: int) -> Any:
    """The record of ``record_type`` whose body is ``data[body:end]``; ValueError when it does not parse."""
    try:
        return record_type.read(ReadDataStream(io.BytesIO(data[body:end])))
    except Exception as exc:  # struct.error, EndOfFile, UnicodeDecodeError: all mean "malformed"
        raise ValueError(type(exc).__name__) from None

"""Fuzz ``kamlog.recording.validate`` with damaged recordings: it passes or raises ``KamlogError``, nothing else.

A seeded generator damages a small Gaussian random-walk recording (re-chunked into small chunks so that damage hits
one chunk of several): payload bytes edited inside a chunk with the chunk's CRC fixed (in a finished
file, and in a footerless one, where nothing can detect the edit), the embedded schema edited the
same way, cuts, zeroed chunks and spans, and bit flips. ``validate`` reads each variant; any
exception that is not a ``KamlogError`` fails the test with the variant that raised it.
"""

from __future__ import annotations

import random
import struct
import zlib
from dataclasses import dataclass

import orjson
import pytest
import zstandard
from mcap.reader import make_reader

from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import Writer, validate
from kamlog.runner import run

pytest.importorskip("jsonschema")

MAGIC = b"\x89MCAP0\r\n"
VARIANTS = 105  # 15 of each kind; about 0.1 s each (jsonschema checks every message)


@dataclass
class Chunk:
    offset: int  # of the Chunk record
    end: int  # of the Chunk record (its MessageIndex records follow)
    records: bytes  # decompressed
    messages: list[tuple[int, int]]  # (start, end) of each message's data in ``records``
    schemas: list[tuple[int, int]]  # (start, end) of each schema's JSON in ``records``


@dataclass
class Source:
    data: bytes
    chunks: list[Chunk]
    messages: int


def _chunk(data: bytes, offset: int, length: int) -> Chunk:
    body = offset + 9
    (name_length,) = struct.unpack_from("<I", data, body + 28)
    start = body + 28 + 4 + name_length + 8
    records = zstandard.ZstdDecompressor().decompress(data[start : body + length])
    messages, schemas, at = [], [], 0
    while at < len(records):  # opcode, u64 length, body
        opcode, n = struct.unpack_from("<BQ", records, at)
        if opcode == 0x05:
            messages.append((at + 31, at + 9 + n))
        elif opcode == 0x03:  # id u16, name (u32 + text), encoding (u32 + text), data (u32 + bytes)
            pos = at + 9 + 2
            for _ in range(2):
                pos += 4 + struct.unpack_from("<I", records, pos)[0]
            schemas.append((pos + 4, at + 9 + n))
        at += 9 + n
    return Chunk(offset, body + length, records, messages, schemas)


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Source:
    folder = tmp_path_factory.mktemp("validation-fuzz")
    raw, path = folder / "raw.mcap", folder / "small_chunks.mcap"
    run(RunConfig(target="gaussian", sampler="rw", iterations=120, burn_in=0, rng_seed=5), raw)
    with open(raw, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        topics = [c.topic for c in sorted(reader.get_summary().channels.values(), key=lambda c: c.id)]
        messages = [(c.topic, m) for _, c, m in reader.iter_messages(log_time_order=False)]
    with Writer(path, metadata=metadata, topics=topics, chunk_size=4 * 1024, flush_interval=3600) as writer:
        for topic, m in messages:  # the bytes as they are, no re-encoding
            writer.write(topic, orjson.Fragment(m.data), log_time_ns=m.log_time, sequence=m.sequence)
    data = path.read_bytes()
    chunks, pos = [], len(MAGIC)
    while pos < len(data) - len(MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            chunks.append(_chunk(data, pos, length))
        pos += 9 + length
    assert len(chunks) >= 4 and chunks[0].schemas  # damage must be able to hit one chunk of several
    return Source(data, chunks, len(messages))


def _replace_chunk(s: Source, k: int, records: bytes) -> bytes:
    """Chunk ``k`` with other records: recompressed, its CRC and lengths fixed; nothing else changed."""
    chunk, d = s.chunks[k], s.data
    start_ns, end_ns = struct.unpack_from("<QQ", d, chunk.offset + 9)
    compressed = zstandard.ZstdCompressor(level=1).compress(records)
    body = struct.pack("<QQQI", start_ns, end_ns, len(records), zlib.crc32(records)) + struct.pack("<I", 4) + b"zstd"
    body += struct.pack("<Q", len(compressed)) + compressed
    return d[: chunk.offset] + struct.pack("<BQ", 0x06, len(body)) + body + d[chunk.end :]


def _edit(rng: random.Random, records: bytes, spans: list[tuple[int, int]]) -> bytes:
    """One to three bytes inside one of ``spans`` set to random values."""
    start, end = rng.choice(spans)
    edited = bytearray(records)
    for _ in range(rng.randrange(1, 4)):
        edited[rng.randrange(start, end)] = rng.choice(b'{}[],:"\\\n0e-.tn ' + bytes([rng.randrange(256)]))
    return bytes(edited)


def _payload_edit(rng, s):
    k = rng.randrange(len(s.chunks))
    data = _replace_chunk(s, k, _edit(rng, s.chunks[k].records, s.chunks[k].messages))
    return f"payload bytes in chunk {k}, CRC fixed", data


def _payload_edit_footerless(rng, s):
    """The edit nothing can detect: the file ends after the edited chunk, so no data-section CRC covers it."""
    k = rng.randrange(len(s.chunks))
    data = _replace_chunk(s, k, _edit(rng, s.chunks[k].records, s.chunks[k].messages))
    end = s.chunks[k].end + len(data) - len(s.data)
    return f"footerless, payload bytes in chunk {k}, CRC fixed", data[: end + rng.randrange(64)]


def _schema_edit_footerless(rng, s):
    data = _replace_chunk(s, 0, _edit(rng, s.chunks[0].records, s.chunks[0].schemas))
    end = s.chunks[0].end + len(data) - len(s.data)
    return "footerless, schema bytes in the first chunk, CRC fixed", data[: end + rng.randrange(64)]


def _cut(rng, s):
    i = rng.randrange(len(MAGIC), len(s.data) - 1)
    return f"cut at {i}", s.data[:i]


def _zero_chunk(rng, s):
    chunk = rng.choice(s.chunks)
    b = bytearray(s.data)
    b[chunk.offset : chunk.end] = bytes(chunk.end - chunk.offset)
    return f"chunk at {chunk.offset} zeroed", bytes(b)


def _zero_span(rng, s):
    i = rng.randrange(len(s.data) - 1)
    n = rng.randrange(1, min(2048, len(s.data) - i))
    b = bytearray(s.data)
    b[i : i + n] = bytes(n)
    return f"{n} bytes at {i} zeroed", bytes(b)


def _flip(rng, s):
    b = bytearray(s.data)
    i = rng.randrange(len(b))
    b[i] ^= 1 << rng.randrange(8)
    return f"bit flipped in byte {i}", bytes(b)


KINDS = [_payload_edit, _payload_edit_footerless, _schema_edit_footerless, _cut, _zero_chunk, _zero_span, _flip]


def test_the_source_validates(source, tmp_path):
    path = tmp_path / "intact.mcap"
    path.write_bytes(source.data)
    assert validate(path) == source.messages


def test_validate_on_damaged_recordings_passes_or_raises_kamlog_errors_only(source, tmp_path):
    rng = random.Random(19)
    outcomes = {"passed": 0, "KamlogError": 0}
    escaped = []
    for n in range(VARIANTS):
        label, data = KINDS[n % len(KINDS)](rng, source)
        path = tmp_path / f"variant_{n}.mcap"
        path.write_bytes(data)
        try:
            validate(path)
            outcomes["passed"] += 1
        except KamlogError as exc:
            assert str(exc) and "\n" not in str(exc), (label, str(exc))  # one line
            outcomes["KamlogError"] += 1
        except Exception as exc:
            escaped.append(f"{label}: {type(exc).__module__}.{type(exc).__name__}: {exc}")
        path.unlink()
    assert not escaped, f"{len(escaped)} of {VARIANTS} variants escaped as other errors: " + "; ".join(escaped[:5])
    assert outcomes["passed"] and outcomes["KamlogError"], outcomes  # the corpus has both kinds

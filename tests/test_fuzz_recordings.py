"""Fuzz the readers with damaged recordings: only KamlogError or a flagged result, intact chunks kept.

A seeded generator makes damaged variants of three real recordings (a MuJoCo grasp run, a banana run
and a Gaussian RW run, each re-chunked through ``recording.Writer`` into small chunks so that damage
hits one chunk of many): bit flips, flips inside one chunk's compressed data, cuts, zeroed spans,
duplicated and swapped records, huge length fields, edits inside a chunk with its CRC fixed, and
foreign files; wrong-typed payloads are written through the Writer with every CRC valid. On every
variant, through ``kamlog.read``, ``iter_messages``, the stats row and seed extraction:

- nothing raises but ``KamlogError``;
- a result that is neither ``damaged`` nor ``truncated`` equals the original (for damage a CRC or
  the index can detect); the same messages rewritten by mcap's own writer with other chunk sizes
  (an equivalent file) must be read unflagged, so this check runs on every corpus;
- damage inside one chunk's data is flagged ``damaged``, every message of every other chunk is
  returned exactly, by ``iter_messages`` and in ``kamlog.read``'s tables, and ``lost_iterations``
  covers the iterations that were only in that chunk and no other; a cut file returns every chunk
  that ends before the cut, flagged or not;
- the stats row says ``damaged`` or ``truncated`` when the read does.

The fast suite runs a few hundred variants; ``-m slow`` runs thousands. The expectations are taken
from the original files with mcap's own reader (the messages, the metadata) and a chunk parser of
the test's own (which chunk holds which message), never with the code under test. The sources'
timing fields (log times, ``eval_seconds``, ``wall_seconds``, ``started_at``) are set to fixed
values when they are re-chunked, so one seed gives one corpus, byte for byte.
"""

from __future__ import annotations

import hashlib
import io
import math
import random
import struct
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path

import orjson
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from typer.testing import CliRunner

import kamlog
from kamlog.analysis.run_rows import run_row
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import Writer, encode, iter_messages
from kamlog.runner import run
from kamlog.seeds import extract_seed

MAGIC = b"\x89MCAP0\r\n"
TIMING_FIELDS = {"eval_seconds": 0.001, "wall_seconds": 1.0, "started_at": "2026-01-01T00:00:00+00:00"}
"""The payload fields that vary between two runs of one seed, and the fixed value each gets in a source."""
FIRST_LOG_TIME = 1_767_225_600_000_000_000  # 2026-01-01, one ms per iteration from there
FAST_VARIANTS = 300
SLOW_VARIANTS = 3000


# --------------------------------------------------------------------------------------------------
# Source recordings and their structure (read with mcap's library)
# --------------------------------------------------------------------------------------------------


def _fixed_timing(data: bytes) -> bytes:
    """A payload with its timing fields set to fixed values (the others' bytes as they are)."""
    if not any(f'"{name}"'.encode() in data for name in TIMING_FIELDS):
        return data
    payload = orjson.loads(data)
    payload.update({k: v for k, v in TIMING_FIELDS.items() if k in payload})
    return orjson.dumps(payload)


def _rechunk(source: Path, out: Path, chunk_size: int, replace: dict[int, bytes] | None = None) -> None:
    """Write ``source``'s messages again through kamlog's Writer with small chunks (one write_many per iteration).

    Timing fields and log times get fixed values (:data:`TIMING_FIELDS`, one ms per write from
    :data:`FIRST_LOG_TIME`), so that two runs of one seed give the same bytes. ``replace`` maps a
    message's index (in file order) to other JSON bytes (a wrong-typed payload).
    """
    with open(source, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = [(c.topic, m) for _, c, m in reader.iter_messages(log_time_order=False)]
        topics = [c.topic for c in sorted(reader.get_summary().channels.values(), key=lambda c: c.id)]
    with Writer(out, metadata=metadata, topics=topics, chunk_size=chunk_size, flush_interval=3600, overwrite=True) as w:
        group: list = []
        writes = 0

        def flush() -> None:
            nonlocal writes
            sequence = group[0][1].sequence
            w.write_many([(t, p) for t, _, p in group], sequence=sequence, log_time_ns=FIRST_LOG_TIME + writes * 10**6)
            writes += 1

        for k, (topic, m) in enumerate(messages):
            data = (replace or {}).get(k, _fixed_timing(m.data))
            payload = orjson.Fragment(data)  # the bytes as they are (no re-encoding)
            if group and (group[0][1].sequence, group[0][1].log_time) != (m.sequence, m.log_time):
                flush()
                group = []
            group.append((topic, m, payload))
        if group:
            flush()


@dataclass
class Source:
    name: str
    path: Path
    data: bytes
    records: list[tuple[int, int, int]]  # (offset, opcode, total length) of the top-level records
    # (offset, data start, data end, messages as (topic, data, sequence)) of each chunk
    chunks: list[tuple[int, int, int, list[tuple[str, bytes, int]]]]
    metadata: dict[str, dict[str, str]]  # by mcap's reader
    messages: list[tuple[str, bytes, int, int]]  # (topic, data, sequence, log time) in file order, by mcap's reader
    channels: list[tuple[str, str, str, bytes]]  # (topic, schema name, schema encoding, schema data) by channel id


def _structure(path: Path) -> Source:
    data = path.read_bytes()
    records = []
    pos = len(MAGIC)
    while pos < len(data) - len(MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        records.append((pos, opcode, 9 + length))
        pos += 9 + length
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.id: c.topic for c in summary.channels.values()}
        described = [
            (
                c.topic,
                summary.schemas[c.schema_id].name,
                summary.schemas[c.schema_id].encoding,
                summary.schemas[c.schema_id].data,
            )
            for c in sorted(summary.channels.values(), key=lambda c: c.id)
        ]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = [(c.topic, m.data, m.sequence, m.log_time) for _, c, m in reader.iter_messages(log_time_order=False)]
    chunks = []
    for pos, opcode, length in records:
        if opcode != 0x06:
            continue
        body = pos + 9
        (name_length,) = struct.unpack_from("<I", data, body + 28)
        start = body + 28 + 4 + name_length + 8
        records_ = zstandard.ZstdDecompressor().decompress(data[start : pos + length])
        inner, at = [], 0
        while at < len(records_):  # the MCAP record layout: opcode, u64 length, body
            op, n = struct.unpack_from("<BQ", records_, at)
            if op == 0x05:  # message: channel id u16, sequence u32, log time u64, publish time u64, data
                channel_id, sequence = struct.unpack_from("<HI", records_, at + 9)
                inner.append((channels[channel_id], records_[at + 31 : at + 9 + n], sequence))
            at += 9 + n
        chunks.append((pos, start, pos + length, inner))
    # The test's chunk parser agrees with mcap's reader on every message.
    assert [(t, d) for *_, inner in chunks for t, d, _ in inner] == [(t, d) for t, d, _, _ in messages]
    return Source(path.stem, path, data, records, chunks, metadata, messages, described)


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> list[Source]:
    folder = tmp_path_factory.mktemp("fuzz-sources")
    configs = {
        "grasp": RunConfig(iterations=300, burn_in=100, rng_seed=7),
        "banana": RunConfig(target="banana", iterations=300, burn_in=100, rng_seed=3),
        "gaussian_rw": RunConfig(target="gaussian", sampler="rw", iterations=300, burn_in=0, rng_seed=5),
    }
    out = []
    for name, config in configs.items():
        out.append(_source(folder, name, config))
    return out


def _source(folder: Path, name: str, config: RunConfig) -> Source:
    raw = folder / f"{name}_raw.mcap"
    run(config, raw)
    path = folder / f"{name}.mcap"
    _rechunk(raw, path, chunk_size=24 * 1024)
    source = _structure(path)
    assert len(source.chunks) >= 4, (name, len(source.chunks))  # damage must be able to hit one of several
    return source


# --------------------------------------------------------------------------------------------------
# The generator
# --------------------------------------------------------------------------------------------------


@dataclass
class Variant:
    label: str
    data: bytes
    # "detect", "chunk" (damage inside chunk `chunk`), "cut" (cut at `cut`), "same" (an equivalent file), "any"
    expect: str
    chunk: int = -1
    cut: int = -1


def _flip_any(rng, s):
    b = bytearray(s.data)
    i = rng.randrange(len(b))
    b[i] ^= 1 << rng.randrange(8)
    return Variant(f"flip byte {i}", bytes(b), "detect")


def _flip_in_chunk(rng, s):
    k = rng.randrange(len(s.chunks))
    _, start, end, _ = s.chunks[k]
    b = bytearray(s.data)
    i = rng.randrange(start, end)
    b[i] ^= rng.randrange(1, 256)
    return Variant(f"flip byte {i} in chunk {k}", bytes(b), "chunk", chunk=k)


def _zero_in_chunk(rng, s):
    k = rng.randrange(len(s.chunks))
    _, start, end, _ = s.chunks[k]
    i = rng.randrange(start, end - 1)
    n = rng.randrange(1, min(256, end - i))
    b = bytearray(s.data)
    b[i : i + n] = bytes(n)
    return Variant(f"zero {n} bytes at {i} in chunk {k}", bytes(b), "chunk", chunk=k)


def _cut(rng, s):
    i = rng.randrange(len(MAGIC), len(s.data) - 1)
    return Variant(f"cut at {i}", s.data[:i], "cut", cut=i)


def _zero_span(rng, s):
    i = rng.randrange(len(s.data) - 1)
    n = rng.randrange(1, min(4096, len(s.data) - i))
    b = bytearray(s.data)
    b[i : i + n] = bytes(n)
    return Variant(f"zero {n} bytes at {i}", bytes(b), "detect")


def _duplicate_record(rng, s):
    pos, opcode, length = rng.choice(s.records[1:])
    d = s.data
    return Variant(
        f"duplicate record {opcode:#x} at {pos}",
        d[: pos + length] + d[pos : pos + length] + d[pos + length :],
        "detect",
    )


def _swap_records(rng, s):
    k = rng.randrange(1, len(s.records) - 1)
    (a, _, la), (b_, _, lb) = s.records[k], s.records[k + 1]
    d = s.data
    return Variant(f"swap records at {a} and {b_}", d[:a] + d[b_ : b_ + lb] + d[a : a + la] + d[b_ + lb :], "detect")


def _huge_length(rng, s):
    pos, opcode, _ = rng.choice(s.records)
    value = rng.choice([2**64 - 1, 2**63, 2**40, len(s.data) * 2, rng.randrange(2**64)])
    b = bytearray(s.data)
    struct.pack_into("<Q", b, pos + 1, value)
    return Variant(f"length {value} in record {opcode:#x} at {pos}", bytes(b), "detect")


def _huge_inner_length(rng, s):
    """A huge field inside a chunk's records, the chunk recompressed and its CRC fixed (the data CRC is not)."""
    k = rng.randrange(len(s.chunks))
    _pos, start, end, _ = s.chunks[k]
    records = bytearray(zstandard.ZstdDecompressor().decompress(s.data[start:end]))
    i = rng.randrange(0, max(1, len(records) - 8))
    struct.pack_into("<Q", records, i, rng.choice([2**64 - 1, 2**62, rng.randrange(2**64)]))
    return Variant(f"u64 edit at {i} inside chunk {k}, CRC fixed", _replace_chunk(s, k, bytes(records)), "detect")


def _edit_in_chunk_fixed_crc(rng, s):
    k = rng.randrange(len(s.chunks))
    _, start, end, _ = s.chunks[k]
    records = bytearray(zstandard.ZstdDecompressor().decompress(s.data[start:end]))
    i = rng.randrange(len(records))
    records[i] ^= rng.randrange(1, 256)
    return Variant(f"byte {i} inside chunk {k}, CRC fixed", _replace_chunk(s, k, bytes(records)), "detect")


def _replace_chunk(s: Source, k: int, records: bytes) -> bytes:
    """Chunk ``k`` with other records: recompressed, its CRC and lengths fixed; nothing else changed."""
    pos, _start, end, _ = s.chunks[k]
    d = s.data
    start_ns, end_ns, _, _ = struct.unpack_from("<QQQI", d, pos + 9)
    compressed = zstandard.ZstdCompressor(level=1).compress(records)
    body = struct.pack("<QQQI", start_ns, end_ns, len(records), zlib.crc32(records)) + struct.pack("<I", 4) + b"zstd"
    body += struct.pack("<Q", len(compressed)) + compressed
    return d[:pos] + struct.pack("<BQ", 0x06, len(body)) + body + d[end:]


def _cut_then_edit(rng, s):
    """A footerless file whose last chunk has a valid CRC but other bytes: undetectable, must not crash."""
    k = rng.randrange(len(s.chunks))
    _, start, end, _ = s.chunks[k]
    records = bytearray(zstandard.ZstdDecompressor().decompress(s.data[start:end]))
    i = rng.randrange(len(records))
    records[i] = rng.randrange(256)
    data = _replace_chunk(s, k, bytes(records))
    new_end = end + len(data) - len(s.data)
    return Variant(f"footerless, byte {i} of chunk {k} set, CRC fixed", data[: new_end + rng.randrange(200)], "any")


def _rewrite(rng, s):
    """The same messages, metadata and channels written by mcap's own writer with other chunk sizes: the
    same recording in other bytes, which must be read unflagged and equal to the original."""
    out = io.BytesIO()
    w = McapWriter(out, chunk_size=rng.choice([2048, 8192, 50_000, 10**6]), compression=CompressionType.ZSTD)
    w.start(profile="kamlog", library="mcap-python (test rewrite)")
    ids = []
    for topic, schema_name, encoding, schema_data in s.channels:
        ids.append(w.register_channel(topic, "json", w.register_schema(schema_name, encoding, schema_data)))
    by_topic = {topic: ids[k] for k, (topic, *_) in enumerate(s.channels)}
    for topic, data, sequence, log_time in s.messages:
        w.add_message(by_topic[topic], log_time, data, log_time, sequence)
    for name, values in s.metadata.items():
        w.add_metadata(name, values)
    w.finish()
    return Variant("rewritten by mcap's writer", out.getvalue(), "same")


KINDS = [
    _rewrite,
    _flip_any,
    _flip_in_chunk,
    _zero_in_chunk,
    _cut,
    _zero_span,
    _duplicate_record,
    _swap_records,
    _huge_length,
    _huge_inner_length,
    _edit_in_chunk_fixed_crc,
    _cut_then_edit,
]


def variants(sources: list[Source], count: int, seed: int):
    rng = random.Random(seed)
    for n in range(count):
        source = sources[n % len(sources)]
        kind = KINDS[(n // len(sources)) % len(KINDS)]
        variant = kind(rng, source)
        if variant.data != source.data:
            yield source, variant


# --------------------------------------------------------------------------------------------------
# What every variant must satisfy
# --------------------------------------------------------------------------------------------------


@dataclass
class Tally:
    variants: int = 0
    kamlog_errors: int = 0
    damaged: int = 0
    truncated: int = 0
    intact: int = 0
    equivalent: int = 0
    cuts: int = 0
    cuts_truncated: int = 0  # read as truncated and not damaged


def _messages(path: Path) -> list[tuple[str, bytes]]:
    return [(topic, encode(payload)) for topic, payload, _ in iter_messages(path)]


def _expected_without(source: Source, lost: set[int]) -> list[tuple[str, bytes]]:
    return [(t, d) for k, (_, _, _, inner) in enumerate(source.chunks) if k not in lost for t, d, _ in inner]


def _same_value(read, written) -> bool:
    """A table cell against the JSON value mcap's reader gave: equal, or ``null`` read as −inf (the
    −inf-encoded fields), or an object field kept as its JSON text (``/run/config``'s nested objects)."""
    if isinstance(written, list) and isinstance(read, list):
        return len(read) == len(written) and all(_same_value(a, b) for a, b in zip(read, written, strict=True))
    if written is None and isinstance(read, float):
        return read == -math.inf
    if isinstance(written, dict | list) and isinstance(read, str):
        return orjson.loads(read) == written
    return (read == written and type(read) is type(written)) or (isinstance(read, float) and read == written)


def _assert_tables(recording, expected: list[tuple[str, bytes]], topics: set[str] | None, where: str) -> None:
    """``kamlog.read``'s tables hold exactly ``expected`` (messages as mcap's reader gives them), row by row.

    ``topics``: the tables there must be (None for a partial file: those whose channel it still describes,
    at least every one with an expected message).
    """
    assert set(recording) == topics if topics is not None else {t for t, _ in expected} <= set(recording), where
    for topic in recording:
        rows = recording[topic].to_dicts()
        written = [orjson.loads(d) for t, d in expected if t == topic]
        assert len(rows) == len(written), f"{where}: {topic} has {len(rows)} rows for {len(written)} messages"
        for n, (row, payload) in enumerate(zip(rows, written, strict=True)):
            bad = [k for k in payload if not _same_value(row.get(k), payload[k])]
            assert not bad, f"{where}: {topic} row {n} differs in {bad}"
            assert all(row[k] is None for k in row.keys() - payload.keys()), f"{where}: {topic} row {n}"


def _assert_lost_iterations(recording, source: Source, chunk: int, where: str) -> None:
    """The iterations only chunk ``chunk`` had are reported lost; none that it did not hold is."""
    inside = {seq for _, _, seq in source.chunks[chunk][3]}
    elsewhere = {seq for k, (*_, inner) in enumerate(source.chunks) if k != chunk for _, _, seq in inner}
    lost = {j for a, b in recording.lost_iterations for j in range(a, b + 1)}
    assert inside - elsewhere <= lost, f"{where}: iterations {sorted(inside - elsewhere - lost)[:5]} not reported lost"
    assert lost <= inside, f"{where}: iterations {sorted(lost - inside)[:5]} reported lost, not in the lost chunk"


def check_variant(source: Source, variant: Variant, path: Path, tally: Tally) -> None:
    path.write_bytes(variant.data)
    tally.variants += 1
    where = f"{source.name}: {variant.label}"
    topics = {topic for topic, *_ in source.channels}
    try:
        recording = kamlog.read(path)
    except KamlogError:
        assert variant.expect != "same", f"{where}: an equivalent file refused"
        tally.kamlog_errors += 1
        recording = None
    if recording is not None:
        flagged = recording.damaged or recording.truncated
        tally.damaged += recording.damaged
        tally.truncated += recording.truncated and not recording.damaged
        tally.intact += not flagged
        if variant.expect == "same":
            assert not flagged, f"{where}: an equivalent file flagged: {recording.damage}"
            tally.equivalent += 1
        if not flagged and variant.expect != "any":
            _assert_tables(recording, [(t, d) for t, d, _, _ in source.messages], topics, where)
            assert recording.metadata == source.metadata, where
            log_times = [(t, time) for t, _, time in iter_messages(path)]
            assert log_times == [(t, time) for t, _, _, time in source.messages], f"{where}: log times differ"
            assert recording.lost_iterations == (), where
        if variant.expect == "chunk":
            assert recording.damaged, f"{where}: not flagged damaged"
            expected = _expected_without(source, {variant.chunk})
            assert _messages(path) == expected, f"{where}: intact chunks not kept exactly"
            _assert_tables(recording, expected, None, where)
            _assert_lost_iterations(recording, source, variant.chunk, where)
        if variant.expect == "cut":
            tally.cuts += 1
            tally.cuts_truncated += recording.truncated and not recording.damaged
            cut_off = {k for k, (_, _, end, _) in enumerate(source.chunks) if end > variant.cut}
            expected = _expected_without(source, cut_off)
            assert _messages(path) == expected, f"{where}: complete chunks not kept"
            _assert_tables(recording, expected, None, where)
    try:
        row = run_row(path)
    except KamlogError:
        row = None
    if row is not None and recording is not None:
        if recording.damaged:
            assert row["status"] == "damaged", where
        elif recording.truncated:
            assert row["status"] == "truncated", where
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # --allow-damaged warns about what it uses
            extract_seed(path, "chain", allow_damaged=True)
    except KamlogError:
        pass
    if recording is not None and recording.damaged:
        with pytest.raises(KamlogError, match="damaged"):
            extract_seed(path, "chain")


def _run_corpus(sources, count: int, seed: int, tmp_path: Path) -> Tally:
    tally = Tally()
    path = tmp_path / "variant.mcap"
    for source, variant in variants(sources, count, seed):
        check_variant(source, variant, path, tally)
    return tally


def test_fuzz_corpus_fast(sources, tmp_path):
    tally = _run_corpus(sources, FAST_VARIANTS, seed=12, tmp_path=tmp_path)
    print(f"\nfuzz corpus: {tally}")
    assert tally.variants >= 250
    assert tally.damaged > 50 and tally.truncated > 5  # the generator reaches both flags
    assert tally.equivalent >= 20  # the unflagged-equals-original check ran
    assert tally.cuts == tally.cuts_truncated > 5  # a cut is a truncation, never damage (also inside an index)


def _corpus_digest(sources, count: int, seed: int) -> str:
    digest = hashlib.sha256()
    for source, variant in variants(sources, count, seed):
        digest.update(f"{source.name}|{variant.label}|{variant.expect}|".encode() + variant.data)
    return digest.hexdigest()


def test_one_seed_gives_one_corpus(sources, tmp_path):
    """A source made again from its run configuration (a new run: other wall-clock times) has the same
    bytes, so the corpus of one seed is the same corpus, and a failure seen once is seen again."""
    again = _source(
        tmp_path, "gaussian_rw", RunConfig(target="gaussian", sampler="rw", iterations=300, burn_in=0, rng_seed=5)
    )
    first = next(s for s in sources if s.name == "gaussian_rw")
    assert again.data == first.data
    assert _corpus_digest([*sources[:2], again], 60, seed=12) == _corpus_digest(sources, 60, seed=12)


@pytest.mark.slow
def test_fuzz_corpus_slow(sources, tmp_path):
    tally = _run_corpus(sources, SLOW_VARIANTS, seed=1012, tmp_path=tmp_path)
    print(f"\nfuzz corpus: {tally}")
    assert tally.variants >= 2500
    assert tally.equivalent >= 200


# --------------------------------------------------------------------------------------------------
# Foreign and wrong-typed files
# --------------------------------------------------------------------------------------------------


def _foreign_files(folder: Path, source: Source) -> dict[str, Path]:
    files: dict[str, bytes] = {
        "empty": b"",
        "magic only": MAGIC,
        "text": b"iteration,feasible\n1,true\n",
        "random": random.Random(3).randbytes(5000),
        "magic + random": MAGIC + random.Random(4).randbytes(5000),
        "header only": source.data[: source.records[0][0] + source.records[0][2]],
    }
    out = {name: folder / f"foreign_{k}.mcap" for k, name in enumerate(files)}
    for name, data in files.items():
        out[name].write_bytes(data)
    for profile, name in (("", "mcap, no profile"), ("kamlog", "kamlog profile, foreign channels")):
        path = folder / f"{name.replace(' ', '_').replace(',', '')}.mcap"
        with open(path, "wb") as f:
            w = McapWriter(f)
            w.start(profile=profile, library="test")
            sid = w.register_schema("Pose", "protobuf", b"\x00\x01")
            cid = w.register_channel("/run/config", "protobuf", sid)
            w.add_message(cid, 1, b"\x08\x01", 1)
            sid2 = w.register_schema("X", "jsonschema", b"[1, 2]")
            cid2 = w.register_channel("/sim/evaluation", "json", sid2)
            w.add_message(cid2, 1, b'{"iteration": 1}', 1)
            w.finish()
        out[name] = path
    return out


def _wrong_typed(folder: Path, source: Source) -> dict[str, Path]:
    """Valid files (every CRC right) whose messages have the wrong types for their schema."""
    with open(source.path, "rb") as f:
        messages = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    index = {topic: k for k, (topic, _) in reversed(list(enumerate(messages)))}
    cases = {
        "config not an object": (index["/run/config"], b'{"config": 5, "object": [1], "prior": "x{"}'),
        "config a list": (index["/run/config"], b"[1, 2, 3]"),
        "evaluation iteration a string": (index["/sim/evaluation"], b'{"iteration": "x", "feasible": 3, "reason": 1}'),
        "acceptance current a string": (
            index["/sampler/acceptance"],
            b'{"iteration": 0, "accepted": true, "current": "abc", "log_density": "y"}',
        ),
        "proposal nested wrong": (
            index["/sampler/proposal"],
            b'{"iteration": 0, "current": [[1]], "proposed": {"a": 1}}',
        ),
        "summary wrong": (index["/run/summary"], b'{"status": 7, "iterations_completed": "many"}'),
        "number too large": (index["/sim/evaluation"], b'{"iteration": 1e400, "feasible": true}'),
        "integer too large": (
            index["/sampler/acceptance"],
            b'{"iteration": 123456789012345678901234567890, "accepted": true}',
        ),
        "not JSON": (index["/sampler/temperature"], b'{"iteration": 0, "temperature": 1.0'),
        "scalar payload": (index["/sampler/temperature"], b"3"),
    }
    out = {}
    for k, (name, (at, data)) in enumerate(cases.items()):
        path = folder / f"wrong_{k}.mcap"
        _rechunk(source.path, path, chunk_size=24 * 1024, replace={at: data})
        out[name] = path
    return out


def test_foreign_and_wrong_typed_files_give_kamlog_errors_only(sources, tmp_path):
    files = {**_foreign_files(tmp_path, sources[0]), **_wrong_typed(tmp_path, sources[0])}
    outcomes = {}
    for name, path in files.items():
        results = []
        for fn in (kamlog.read, run_row, lambda p: extract_seed(p, "chain"), lambda p: list(iter_messages(p))):
            try:
                fn(path)
                results.append("ok")
            except KamlogError as exc:
                assert str(path) in str(exc), (name, str(exc))
                results.append("KamlogError")
        outcomes[name] = results
    # The foreign files are refused by every reader; a wrong-typed /run/config by those that use it.
    for name in ("empty", "magic only", "text", "random", "magic + random", "mcap, no profile"):
        assert outcomes[name] == ["KamlogError"] * 4, (name, outcomes[name])
    assert outcomes["config not an object"][1:3] == ["KamlogError"] * 2
    assert outcomes["evaluation iteration a string"][:3] == ["KamlogError"] * 3


# --------------------------------------------------------------------------------------------------
# The CLI on damaged files: one line, never a traceback
# --------------------------------------------------------------------------------------------------


def test_cli_never_prints_a_traceback(sources, tmp_path):
    runner = CliRunner()
    rng = random.Random(5)
    folder = tmp_path / "runs"
    folder.mkdir()
    picked = [v for _, v in variants(sources, 60, seed=77)][::3]
    codes = []
    for k, variant in enumerate(picked):
        path = folder / f"v{k}.mcap"
        path.write_bytes(variant.data)
        for args in (
            ["stats", str(path)],
            ["seed-from", str(path), "-o", str(tmp_path / f"s{k}.seed.mcap")],
            ["replay", str(path), "-o", str(tmp_path / f"r{k}.rrd")] if rng.random() < 0.3 else None,
        ):
            if args is None:
                continue
            result = runner.invoke(app, args)
            assert result.exception is None or isinstance(result.exception, SystemExit), (
                variant.label,
                args,
                result.output,
            )
            assert "Traceback" not in result.output, (variant.label, args)
            if result.exit_code:
                lines = [line for line in result.output.splitlines() if line.startswith("kamlog: error")]
                assert len(lines) == 1, (variant.label, args, result.output)
            codes.append(result.exit_code)
    assert 0 in codes and 2 in codes
    # One bad file in a folder is skipped with a warning; the others are counted.
    for s in sources:
        (folder / f"good_{s.name}.mcap").write_bytes(s.data)
    result = runner.invoke(app, ["stats", str(folder), "--format", "csv"])
    assert result.exit_code == 0, result.output
    assert all(f"good_{s.name}" in result.output for s in sources)


def test_replay_and_seed_from_refuse_damaged_input_unless_allowed(sources, tmp_path):
    source = sources[1]
    _, start, end, _ = source.chunks[2]
    b = bytearray(source.data)
    b[(start + end) // 2] ^= 0xFF
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(b))
    recording = kamlog.read(path)
    assert recording.damaged and recording.lost_iterations
    runner = CliRunner()
    for args in (
        ["replay", str(path), "-o", str(tmp_path / "r.rrd")],
        ["seed-from", str(path), "-o", str(tmp_path / "s.seed.mcap")],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        assert "damaged" in result.output and "lost" in result.output and "--allow-damaged" in result.output
        assert not Path(args[-1]).exists()
        result = runner.invoke(app, [*args, "--allow-damaged"])
        assert result.exit_code == 0, result.output
        assert Path(args[-1]).exists()
    result = runner.invoke(app, ["stats", str(path), "--format", "csv"])
    assert result.exit_code == 0 and ",damaged," in result.output, result.output
    assert "damaged" in result.output and "lost" in result.output
    intact = kamlog.read(source.path)["/sampler/acceptance"]
    kept = recording["/sampler/acceptance"]
    lost = {j for a, b_ in recording.lost_iterations for j in range(a, b_ + 1)}
    assert kept.equals(intact.filter(~intact["iteration"].is_in(sorted(lost))))
    assert len(kept) + len(lost) == len(intact)


def test_a_log_time_beyond_int64_in_a_footerless_file(sources, tmp_path):
    """Found by the slow corpus: a u64 log time ≥ 2**63 (CRC fixed, no footer) must not escape as OverflowError."""
    source = sources[2]
    _, start, end, _ = source.chunks[1]
    records = bytearray(zstandard.ZstdDecompressor().decompress(source.data[start:end]))
    at = 0
    while records[at] != 0x05:  # the first message record
        at += 9 + struct.unpack_from("<Q", records, at + 1)[0]
    struct.pack_into("<Q", records, at + 15, 2**64 - 1)
    data = _replace_chunk(source, 1, bytes(records))
    path = tmp_path / "late.mcap"
    path.write_bytes(data[: end + len(data) - len(source.data)])  # cut after chunk 1, before its message index
    recording = kamlog.read(path)
    assert recording.truncated
    run_row(path)


def test_lost_iterations_of_a_huge_damaged_sequence_number_are_ranges_not_an_allocation():
    # found by the slow corpus: a sequence number of ~3.3e9 made lost_iterations build an arange of it
    from types import SimpleNamespace

    import numpy as np

    from kamlog.recording.reader import lost_iterations

    huge = 3_288_334_423
    contents = SimpleNamespace(damaged=True, sequences={1: np.array([0, 1, 2, 5, huge])}, expected_counts=None)
    assert lost_iterations(contents) == [(3, 4), (6, huge - 1)]
    contents = SimpleNamespace(damaged=True, sequences={1: np.array([1, 2])}, expected_counts={1: 5})
    assert lost_iterations(contents) == [(0, 0), (3, 4)]
    contents = SimpleNamespace(damaged=True, sequences={1: np.array([0, 1, 2])}, expected_counts={1: 3})
    assert lost_iterations(contents) == []

"""One verified pass over an MCAP file's bytes: every intact chunk's messages, and what was found wrong.

:func:`scan` reads a finished, footerless or cut file the same way (the data section in file order) and
returns :class:`Contents`: the wanted channels' message data from intact chunks in write order, every
channel's sequence numbers, metadata, and whether the file is ``finished`` or ``truncated``. It checks the
summary and data-section CRCs, each chunk (:mod:`kamlog.recording.format.chunks`), the summary against the
data and the order of sequences; damage after the header never raises: the pass resynchronises on the next
chunk and each problem is one sentence in ``Contents.problems`` (``damaged`` when any). ``RecordingError``:
the file cannot be opened, is not MCAP, or has no readable header or another profile. The checks in
detail: docs/recordings.md.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Metadata, Schema, Statistics

from kamlog.errors import RecordingError
from kamlog.recording.format import chunks
from kamlog.recording.format.chunks import ChunkError
from kamlog.recording.format.records import MAGIC, RECORD_HEAD, parse_record

_HEAD = RECORD_HEAD
_FOOTER_SIZE = _HEAD.size + 20  # summary start, summary offset start (u64), summary CRC (u32)
_DATA_END_SIZE = _HEAD.size + 4
# Opcodes that may stand in a data section (mcap allows attachments and summary-type records there).
_SKIPPED = frozenset(
    {
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT,
        Opcode.ATTACHMENT_INDEX,
        Opcode.STATISTICS,
        Opcode.METADATA_INDEX,
        Opcode.SUMMARY_OFFSET,
    }
)
_CHUNK_OPCODE = bytes([Opcode.CHUNK])  # what a search for the next chunk looks for


@dataclasses.dataclass
class Contents:
    """What a pass over a recording found.

    Attributes:
        path: the file.
        header: its MCAP header (profile ``kamlog``).
        schemas, channels: ``{id: Schema}`` and ``{id: Channel}`` met in the chunks or the summary.
        metadata: ``{name: {key: value}}`` of the metadata records.
        data: ``{channel id: [message data]}`` of the wanted channels, from intact chunks, in write order.
        sequences: ``{channel id: int64 array}`` of every channel's message sequence numbers (the iteration).
        first_ns, last_ns: earliest and latest message log time (None without messages).
        finished: the file has its footer and an intact summary.
        truncated: the file ends before its footer (a run killed or a file cut).
        problems: what was found wrong, one sentence each; the file is damaged when there are any.
        lost_chunks: how many chunks could not be used.
        expected_counts: ``{channel id: message count}`` the intact summary promises (None without one).
        stream: ``[(channel id, data, log time)]`` of the wanted channels in write order, when asked for.
    """

    path: Path
    header: Header
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    data: dict[int, list[bytes]] = dataclasses.field(default_factory=dict)
    sequences: dict[int, np.ndarray] = dataclasses.field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int | None = None
    finished: bool = False
    truncated: bool = False
    problems: list[str] = dataclasses.field(default_factory=list)
    lost_chunks: int = 0
    expected_counts: dict[int, int] | None = None
    stream: list[tuple[int, bytes, int]] | None = None

    @property
    def damaged(self) -> bool:
        return bool(self.problems)


@dataclasses.dataclass
class _Summary:
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    statistics: Statistics | None
    chunk_offsets: list[int]
    records: list[tuple[int, int, int]] = dataclasses.field(
        default_factory=list
    )  # (opcode, body, end) of schemas, channels


def scan(
    path: str | os.PathLike,
    topics: set[str] | None = None,
    *,
    stream: bool = False,
    profile: str | None = None,
    message_ok: Callable[[bytes], bool] | None = None,
) -> Contents:
    """Read and verify an MCAP file (what is checked: docs/recordings.md).

    Args:
        path: the file.
        topics: keep the message data of these channels only (default: all).
        stream: also fill ``Contents.stream`` (every wanted message in write order, with its log time).
        profile: the header profile the file must have (None: any).
        message_ok: in a file found damaged, a chunk with a message for which this is False is
            dropped (a chunk whose bytes were edited with its CRC fixed); None keeps every chunk.

    Raises:
        RecordingError: the file cannot be opened, is not an MCAP file, has no readable header or
            another profile. Damage after the header is reported in ``Contents.problems``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open ({exc.strerror or exc})") from None
    except MemoryError:
        raise RecordingError(f"{path}: too large to read into memory") from None
    return _Pass(path, data, topics, stream, profile, message_ok).run()


class _Pass:
    def __init__(
        self,
        path: Path,
        data: bytes,
        topics: set[str] | None,
        stream: bool,
        profile: str | None,
        message_ok: Callable[[bytes], bool] | None,
    ) -> None:
        self.path, self.data, self.topics, self.keep_stream = path, data, topics, stream
        self.profile, self.message_ok = profile, message_ok
        self.size = len(data)
        self.chunks: list[tuple[int, chunks.Split]] = []  # (file offset, split) of the intact chunks
        self.chunk_offsets_seen: list[int] = []
        self.digests: dict[tuple, int] = {}
        self.decompressor = zstandard.ZstdDecompressor()

    # ---------------------------------------------------------------------------------------------
    def run(self) -> Contents:
        data, path = self.data, self.path
        if not data.startswith(MAGIC):
            raise RecordingError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        header, pos = self._header()
        found = self.found = Contents(path, header)
        summary, limit = self._footer()
        data_ok = self._data_crc_ok(summary, limit)
        self._walk(pos, limit, summary, check_crcs=not data_ok)
        if summary is not None:
            self._check_summary(summary)
        self._assemble(summary)
        return found

    def _header(self) -> tuple[Header, int]:
        data, pos = self.data, len(MAGIC)
        if self.size < pos + _HEAD.size:
            raise RecordingError(f"{self.path}: an MCAP file cut before the end of its header")
        opcode, length = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + length
        if opcode != Opcode.HEADER:
            raise RecordingError(f"{self.path}: an MCAP file without a readable header")
        if end > self.size:
            raise RecordingError(f"{self.path}: an MCAP file cut before the end of its header")
        try:
            header = parse_record(Header, data, pos + _HEAD.size, end)
        except ValueError:
            raise RecordingError(f"{self.path}: an MCAP file without a readable header") from None
        if self.profile is not None and header.profile != self.profile:
            raise RecordingError(
                f"{self.path}: an MCAP file not written by {self.profile} (profile {header.profile!r}, library "
                f"{header.library!r})"
            )
        return header, end

    def _footer(self) -> tuple[_Summary | None, int]:
        """The intact summary (or None) and where the data section's records end."""
        data, size, found = self.data, self.size, self.found
        footer = size - len(MAGIC) - _FOOTER_SIZE
        if footer < len(MAGIC) or not data.endswith(MAGIC):
            found.truncated = True
            return None, size
        opcode, length = _HEAD.unpack_from(data, footer)
        if opcode != Opcode.FOOTER or length != 20:
            found.truncated = True  # ends in magic bytes by chance (e.g. cut right after a chunk full of them)
            return None, size
        summary_start, offsets_start, crc = struct.unpack_from("<QQI", data, footer + _HEAD.size)
        if summary_start == 0:
            return None, footer  # a footer without a summary: the data section runs to the footer
        if offsets_start == 0:
            offsets_start = footer  # no Summary Offset section (the spec allows it): the summary runs to the footer
        if not (len(MAGIC) < summary_start <= footer) or not (summary_start <= offsets_start <= footer):
            found.problems.append("the footer points outside the file (summary ignored)")
            return None, footer
        if crc and zlib.crc32(data[summary_start : footer + _HEAD.size + 16]) != crc:
            found.problems.append("the summary fails its CRC (summary ignored)")
            return None, footer  # the footer's fields are under that CRC too: walk up to DataEnd
        try:
            summary = self._summary(summary_start, offsets_start)
        except ValueError as exc:
            found.problems.append(f"the summary does not parse ({exc}; summary ignored)")
            return None, summary_start
        found.finished = True
        return summary, summary_start

    def _summary(self, start: int, end: int) -> _Summary:
        data = self.data
        out = _Summary({}, {}, None, [])
        pos = start
        while pos < end:
            if end - pos < _HEAD.size:
                raise ValueError("a summary record cut short")
            opcode, length = _HEAD.unpack_from(data, pos)
            body, record_end = pos + _HEAD.size, pos + _HEAD.size + length
            if record_end > end:
                raise ValueError("a summary record longer than the summary")
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                out.records.append((opcode, body, record_end))  # parsed only if the chunks lack them
            elif opcode == Opcode.STATISTICS:
                out.statistics = parse_record(Statistics, data, body, record_end)
            elif opcode == Opcode.CHUNK_INDEX:
                if length < 24:
                    raise ValueError("a chunk index record too short")
                out.chunk_offsets.append(struct.unpack_from("<Q", data, body + 16)[0])  # after start and end time
            pos = record_end
        return out

    def _summary_channels(self, summary: _Summary) -> None:
        """Schemas and channels from the summary, for those the chunks did not hold (a lost first chunk)."""
        found = self.found
        for opcode, body, end in summary.records:
            try:
                record = parse_record(Schema if opcode == Opcode.SCHEMA else Channel, self.data, body, end)
            except ValueError:
                found.problems.append("a malformed schema or channel record in the summary (ignored)")
                continue
            (found.schemas if opcode == Opcode.SCHEMA else found.channels).setdefault(record.id, record)

    def _data_crc_ok(self, summary: _Summary | None, limit: int) -> bool:
        """Whether DataEnd (right before the summary) holds a data-section CRC that matches."""
        if summary is None:
            return False
        at = limit - _DATA_END_SIZE
        if at < len(MAGIC):
            return False
        opcode, length = _HEAD.unpack_from(self.data, at)
        if opcode != Opcode.DATA_END or length != 4:
            return False
        (crc,) = struct.unpack_from("<I", self.data, at + _HEAD.size)
        return bool(crc) and zlib.crc32(memoryview(self.data)[:at]) == crc

    # ---------------------------------------------------------------------------------------------
    def _walk(self, pos: int, limit: int, summary: _Summary | None, *, check_crcs: bool) -> None:
        data, found = self.data, self.found
        known = sorted(summary.chunk_offsets) if summary is not None else None
        data_end_seen = False
        while pos < limit:
            if limit - pos < _HEAD.size:
                pos = self._bad_record(pos, limit, known, "a record cut short")
                continue
            opcode, length = _HEAD.unpack_from(data, pos)
            body, end = pos + _HEAD.size, pos + _HEAD.size + length
            if end > limit:
                pos = self._bad_record(pos, limit, known, "a record whose length runs past the end of the data")
                continue
            if opcode == Opcode.CHUNK:
                pos = self._chunk(pos, body, end, limit, check_crcs)
                continue
            if opcode == Opcode.DATA_END:
                data_end_seen = True
                if length == 4 and not found.truncated:
                    (crc,) = struct.unpack_from("<I", data, body)
                    if crc and check_crcs and zlib.crc32(memoryview(data)[:pos]) != crc:
                        found.problems.append("the data section fails its CRC (DataEnd)")
                break
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA, Opcode.MESSAGE):
                self._small_record(opcode, pos, body, end)
            elif opcode in (Opcode.MESSAGE_INDEX, Opcode.HEADER) or opcode in _SKIPPED:
                pass  # a message index without its chunk: the chunk was damaged (already reported)
            elif opcode == Opcode.FOOTER:
                break
            else:
                pos = self._bad_record(pos, limit, known, f"an unknown record (opcode {opcode:#04x})")
                continue
            pos = end
        if found.finished and not data_end_seen:
            found.problems.append("the data section has no DataEnd record")

    def _bad_record(self, pos: int, limit: int, known: list[int] | None, what: str) -> int:
        """Report a record that cannot be framed and return where the next chunk starts (or ``limit``)."""
        found = self.found
        following = self._next_chunk(pos + 1, limit, known)
        if following is None and not found.finished and limit == self.size:
            found.truncated = True  # the file ends inside this record: a cut, not damage
            return limit
        lost = (
            f"; resumed at the chunk at byte {following}" if following is not None else "; nothing after it is readable"
        )
        found.problems.append(f"byte {pos}: {what}{lost}")
        return limit if following is None else following

    def _next_chunk(self, start: int, limit: int, known: list[int] | None) -> int | None:
        """The next position ≥ ``start`` holding a well-framed chunk record."""
        candidates = (o for o in known if o >= start) if known is not None else self._chunk_candidates(start, limit)
        for pos in candidates:
            if self._frames_a_chunk(pos, limit):
                return pos
        return None

    def _chunk_candidates(self, start: int, limit: int):
        data = self.data
        pos = data.find(_CHUNK_OPCODE, start, limit)
        while pos != -1:
            yield pos
            pos = data.find(_CHUNK_OPCODE, pos + 1, limit)

    def _frames_a_chunk(self, pos: int, limit: int) -> bool:
        if pos + _HEAD.size > limit:
            return False
        opcode, length = _HEAD.unpack_from(self.data, pos)
        if opcode != Opcode.CHUNK or pos + _HEAD.size + length > limit:
            return False
        try:
            chunks.chunk_head(self.data, pos + _HEAD.size, pos + _HEAD.size + length)
        except ChunkError:
            return False
        return True

    def _small_record(self, opcode: int, pos: int, body: int, end: int) -> None:
        found = self.found
        if opcode == Opcode.MESSAGE:
            # kamlog writes messages in chunks only; a foreign file may not: read it as a one-message chunk.
            try:
                split = chunks.split_linear(self.data[pos:end])
            except ChunkError:  # too short for a message's fields
                found.problems.append(f"byte {pos}: a malformed message record (ignored)")
                return
            self._use_split(pos, split)
            return
        kinds: dict[int, type] = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata}
        kind = kinds[opcode]
        try:
            record = parse_record(kind, self.data, body, end)
        except ValueError:
            found.problems.append(f"byte {pos}: a malformed {kind.__name__.lower()} record (ignored)")
            return
        if opcode == Opcode.METADATA:
            found.metadata[record.name] = dict(record.metadata)
        elif opcode == Opcode.SCHEMA:
            found.schemas.setdefault(record.id, record)
        else:
            found.channels.setdefault(record.id, record)

    def _chunk(self, pos: int, body: int, end: int, limit: int, check_crc: bool) -> int:
        """Use one chunk and the MessageIndex records after it; return where the next record starts."""
        data, found = self.data, self.found
        number = len(self.chunk_offsets_seen) + 1
        self.chunk_offsets_seen.append(pos)
        indexes: list[tuple[int, np.ndarray]] | None = []
        after = end
        while after + _HEAD.size <= limit:
            opcode, length = _HEAD.unpack_from(data, after)
            if opcode != Opcode.MESSAGE_INDEX or after + _HEAD.size + length > limit or length < 6:
                break
            channel_id, pairs_length = struct.unpack_from("<HI", data, after + _HEAD.size)
            if 6 + pairs_length != length or pairs_length % 16:
                if indexes is not None:  # a malformed index: split the chunk record by record, and say so
                    found.problems.append(
                        f"chunk {number} (byte {pos}): a malformed message index (its messages were read from "
                        "the chunk itself)"
                    )
                indexes = None
            elif indexes is not None:
                pairs = np.frombuffer(data, "<u8", count=pairs_length // 8, offset=after + _HEAD.size + 6).reshape(
                    -1, 2
                )
                indexes.append((channel_id, pairs))
            after += _HEAD.size + length
        try:
            head = chunks.chunk_head(data, body, end)
            # A copy of an earlier chunk (a duplicated record) has the same times, sizes and CRC.
            digest = (
                head.start_ns,
                head.end_ns,
                head.uncompressed_size,
                head.crc,
                head.records_end - head.records_start,
            )
            if head.crc and digest in self.digests:
                found.problems.append(
                    f"chunk {number} (byte {pos}) is a copy of chunk {self.digests[digest]} (dropped)"
                )
                return after
            self.digests[digest] = number
            records = chunks.decompress(data, head, check_crc=check_crc, decompressor=self.decompressor)
            split = None
            if not check_crc and indexes:  # the data-section CRC matched: the index is the writer's
                split = chunks.split_trusted(records, indexes, self._wanted_ids)
            if split is None:
                split = chunks.split(records, indexes if indexes else None)
        except ChunkError as exc:
            found.problems.append(f"chunk {number} (byte {pos}): {exc}; its messages are lost")
            found.lost_chunks += 1
            return after
        if split.index_problem is not None and not (
            indexes and self._cut_at(after, limit) and chunks.index_of_some_channels(split, indexes)
        ):  # the cut took the rest of its index: a truncation, not damage
            found.problems.append(
                f"chunk {number} (byte {pos}): {split.index_problem} (its messages were read from the chunk itself)"
            )
        self._use_split(pos, split)
        return after

    def _cut_at(self, pos: int, limit: int) -> bool:
        """Whether the file was cut at ``pos`` or inside the record there: a run killed while the writer
        appended a chunk's MessageIndex records leaves only some of them, with the chunk whole."""
        if not self.found.truncated or limit != self.size:
            return False
        if limit - pos < _HEAD.size:
            return True
        opcode, length = _HEAD.unpack_from(self.data, pos)
        return opcode == Opcode.MESSAGE_INDEX and pos + _HEAD.size + length > limit

    def _wanted_ids(self, channels: list[Channel]) -> set[int] | None:
        if self.topics is None:
            return None
        known = {**self.found.channels, **{c.id: c for c in channels}}
        return {cid for cid, channel in known.items() if channel.topic in self.topics}

    def _use_split(self, pos: int, split: chunks.Split) -> None:
        for schema in split.schemas:
            self.found.schemas.setdefault(schema.id, schema)
        for channel in split.channels:
            self.found.channels.setdefault(channel.id, channel)
        self.chunks.append((pos, split))

    # ---------------------------------------------------------------------------------------------
    def _check_summary(self, summary: _Summary) -> None:
        found = self.found
        counts = summary.statistics.channel_message_counts if summary.statistics is not None else {}
        if (
            not found.channels
            or len(found.channels) < len(summary.records) // 2
            or any(c not in found.channels for c in counts)
        ):
            self._summary_channels(summary)
        if sorted(summary.chunk_offsets) != sorted(self.chunk_offsets_seen):
            found.problems.append(
                f"the summary indexes {len(summary.chunk_offsets)} chunk(s) where the file holds "
                f"{len(self.chunk_offsets_seen)} at other places"
            )
        if summary.statistics is not None:
            found.expected_counts = dict(summary.statistics.channel_message_counts)

    def _drop_unparsable_chunks(self, message_ok: Callable[[bytes], bool]) -> None:
        """In a damaged file, a chunk whose CRC matches may still hold edited bytes: drop any chunk
        with a message that ``message_ok`` refuses, so that the intact chunks can be read."""
        found = self.found
        kept = []
        for pos, split in self.chunks:
            records = split.records
            ok = all(message_ok(records[a:b]) for a, b in zip(split.starts.tolist(), split.ends.tolist(), strict=False))
            if ok:
                kept.append((pos, split))
            else:
                found.problems.append(
                    f"the chunk at byte {pos} holds messages that do not decode; its messages are lost"
                )
                found.lost_chunks += 1
        self.chunks = kept

    def _assemble(self, summary: _Summary | None) -> None:
        found = self.found
        if found.problems and self.message_ok is not None:
            self._drop_unparsable_chunks(self.message_ok)
        splits = [split for _, split in self.chunks]
        if not splits:
            return
        ids = np.concatenate([s.channel_ids for s in splits])
        sequences = np.concatenate([s.sequences for s in splits])
        chunk_of = np.concatenate([np.full(len(s.channel_ids), k, np.int64) for k, s in enumerate(splits)])
        # Messages in write order: per channel, sequences never decrease. Chunks found out of order
        # (swapped records) are put back in order by their first iteration, then checked again.
        order = np.arange(len(ids))
        if not _ordered(ids, sequences):
            keys = [_chunk_key(s, k) for k, s in enumerate(splits)]
            by_key = sorted(range(len(splits)), key=lambda k: keys[k])
            rank = np.empty(len(splits), np.int64)
            rank[by_key] = np.arange(len(splits))
            order = np.lexsort((np.arange(len(ids)), rank[chunk_of]))
            found.problems.append("chunks out of order (put back in iteration order)")
            if not _ordered(ids[order], sequences[order]):
                found.problems.append("messages out of sequence within a channel (kept as found)")
        ids, sequences, chunk_of = ids[order], sequences[order], chunk_of[order]
        log_times = np.concatenate([s.log_times for s in splits])[order]
        if len(log_times):
            found.first_ns, found.last_ns = int(log_times.min()), int(log_times.max())
        row_of = np.concatenate([np.arange(len(s.channel_ids)) for s in splits])[order]
        unknown = ~np.isin(ids, np.fromiter(found.channels, np.int64, len(found.channels)))
        if unknown.any():
            found.problems.append(
                f"{int(unknown.sum())} message(s) on channel ids the file does not describe (dropped)"
            )
        for channel_id in np.unique(ids[~unknown]).tolist():
            mask = ids == channel_id
            found.sequences[channel_id] = sequences[mask]
            channel = found.channels[channel_id]
            if self.topics is not None and channel.topic not in self.topics:
                continue
            out = found.data.setdefault(channel_id, [])
            rows, owners = row_of[mask], chunk_of[mask]
            # Consecutive runs of one chunk: slice each chunk's messages in one go.
            cuts = np.flatnonzero(np.diff(owners)) + 1
            for piece_rows, piece_owner in zip(np.split(rows, cuts), np.split(owners, cuts), strict=False):
                out.extend(splits[int(piece_owner[0])].data(piece_rows))
        if self.keep_stream:
            wanted = np.isin(ids, np.fromiter(found.data, np.int64, len(found.data)))
            starts = [s.starts.tolist() for s in splits]
            ends = [s.ends.tolist() for s in splits]
            found.stream = [
                (cid, splits[k].records[starts[k][r] : ends[k][r]], lt)
                for cid, k, r, lt in zip(
                    ids[wanted].tolist(),
                    chunk_of[wanted].tolist(),
                    row_of[wanted].tolist(),
                    log_times[wanted].tolist(),
                    strict=False,
                )
            ]
        if found.expected_counts is not None and not found.lost_chunks:
            read = {cid: len(seqs) for cid, seqs in found.sequences.items()}
            if all(s.counts is not None for s in splits):  # only wanted channels were split out
                read = {}
                for s in splits:
                    assert s.counts is not None  # checked just above
                    for cid, n in s.counts.items():
                        read[cid] = read.get(cid, 0) + n
            expected = {cid: n for cid, n in found.expected_counts.items() if n}
            if read != expected:
                found.problems.append(
                    f"the summary counts {sum(expected.values())} messages where the chunks hold {sum(read.values())}"
                )


def _ordered(ids: np.ndarray, sequences: np.ndarray) -> bool:
    """Whether, on every channel, sequence numbers never decrease in this order."""
    order = np.argsort(ids, kind="stable")
    same = ids[order][1:] == ids[order][:-1]
    return bool(np.all(np.diff(sequences[order])[same] >= 0)) if len(ids) > 1 else True


def _chunk_key(split: chunks.Split, k: int) -> tuple[Any, ...]:
    # The first chunk opens with the schemas; a chunk with only sequence-0 messages after it holds the
    # run summary (written last with sequence 0).
    if split.schemas:
        return (0, k)
    positive = split.sequences[split.sequences > 0]
    return (int(positive.min()), k) if len(positive) else (float("inf"), k)

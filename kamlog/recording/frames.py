"""Frames: the polars DataFrames of a recording, one per channel, and the ``Recording`` that holds them.

``read`` returns one polars DataFrame per channel with one column per schema property, in schema
order: ``integer`` → Int64, ``number`` → Float64, ``boolean`` → Boolean, ``string``/``enum`` → String,
arrays → List (nested arrays → nested Lists), objects with declared ``properties`` → Struct. Values
whose schema does not fix one shape (an ``object`` without ``properties`` such as the run config, or an
array of such objects) are kept as JSON text in a String column (``json.loads`` it). polars' NDJSON
reader parses the message bytes against that schema in Rust: no per-message Python decoding.
"""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import polars as pl

from kamlog.errors import RecordingError
from kamlog.recording.encoding import NEG_INF
from kamlog.recording.schemas import _neg_inf_fields


class Recording(Mapping[str, pl.DataFrame]):
    """A recording read back: ``{topic: polars.DataFrame}`` plus what the file says about itself.

    Attributes:
        path: the file read (None for ``MemorySink.to_recording()``).
        metadata: MCAP metadata records, ``{name: {key: value}}`` (values are strings).
        truncated: True when the file had no footer or ended mid-record (a crashed run); the frames
            then hold every message of every complete chunk.
        schema_versions: ``{topic: x-kamlog-version}`` of the schema each channel was written with.
        schemas: ``{topic: schema dict}`` as embedded in the file.
        library: the writer's MCAP ``library`` string.
    """

    def __init__(self, frames, *, path, metadata, truncated, schema_versions, schemas, library) -> None:
        self._frames: dict[str, pl.DataFrame] = frames
        self.path: Path | None = path
        self.metadata: dict[str, dict[str, str]] = metadata
        self.truncated: bool = truncated
        self.schema_versions: dict[str, int] = schema_versions
        self.schemas: dict[str, dict[str, Any]] = schemas
        self.library: str = library

    def __getitem__(self, topic: str) -> pl.DataFrame:
        try:
            return self._frames[topic]
        except KeyError:
            raise KeyError(f"{self.path or 'recording'} has no channel {topic!r}; it has {', '.join(self._frames)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._frames)

    def __len__(self) -> int:
        return len(self._frames)

    def __repr__(self) -> str:
        counts = ", ".join(f"{t}: {len(f)}" for t, f in self._frames.items())
        return f"Recording({str(self.path)!r}, truncated={self.truncated}, {{{counts}}})"



def _build_recording(raw: dict[str, list[bytes]], schemas: dict[str, list[dict[str, Any]]], *, path, metadata, truncated, library) -> Recording:
    frames = {}
    for topic, versions in schemas.items():
        newest = versions[-1]
        frames[topic] = _frame(topic, newest, raw.get(topic, []), path)
    return Recording(
        frames,
        path=path,
        metadata=metadata,
        truncated=truncated,
        schema_versions={t: v[-1].get("x-kamlog-version") for t, v in schemas.items()},
        schemas={t: v[-1] for t, v in schemas.items()},
        library=library,
    )


def _frame(topic: str, schema: Mapping[str, Any], messages: list[bytes], path: Path | None) -> pl.DataFrame:
    columns = {name: _dtype(prop) for name, prop in schema.get("properties", {}).items()}
    if not messages:
        return pl.DataFrame(schema=columns)
    try:
        # polars' NDJSON reader parses in Rust against the schema: no per-message Python decoding.
        frame = pl.read_ndjson(io.BytesIO(b"\n".join(messages)), schema=columns)
    except pl.exceptions.PolarsError as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"{path or 'recording'}: {topic} messages do not fit their schema ({first_line})") from None
    neg_inf = _neg_inf_fields(schema)
    if neg_inf:
        frame = frame.with_columns(pl.col(name).fill_null(NEG_INF) for name in neg_inf)
    return frame


def _dtype(node: Mapping[str, Any]) -> pl.DataType:
    """The polars dtype of one JSON Schema node; String (JSON text) when the schema fixes no single shape."""
    found = _fixed_dtype(node)
    return pl.String() if found is None else found


def _fixed_dtype(node: Mapping[str, Any]) -> pl.DataType | None:
    if "enum" in node:
        return pl.String() if all(isinstance(v, str) for v in node["enum"]) else None
    kinds = node.get("type")
    kinds = [kinds] if isinstance(kinds, str) else [k for k in (kinds or []) if k != "null"]
    if len(kinds) != 1:
        return None
    kind = kinds[0]
    if kind == "integer":
        return pl.Int64()
    if kind == "number":
        return pl.Float64()
    if kind == "boolean":
        return pl.Boolean()
    if kind == "string":
        return pl.String()
    if kind == "array":
        items = node.get("items")
        inner = _fixed_dtype(items) if isinstance(items, Mapping) else None
        return None if inner is None else pl.List(inner)
    if kind == "object":
        props = node.get("properties")
        if not props:
            return None
        return pl.Struct({name: _dtype(prop) for name, prop in props.items()})
    return None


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
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from kamlog.errors import RecordingError
from kamlog.recording.encoding import NEG_INF
from kamlog.recording.schemas import neg_inf_fields

if TYPE_CHECKING:  # polars loads where frames are built (a read), not on import: a run only writes
    import polars as pl


class Recording(Mapping[str, "pl.DataFrame"]):
    """A recording read back: ``{topic: polars.DataFrame}`` plus what the file says about itself.

    Attributes:
        path: the file read (None for ``MemorySink.to_recording()``).
        metadata: MCAP metadata records, ``{name: {key: value}}`` (values are strings).
        truncated: True when the file had no footer or ended mid-record (a crashed run); the frames
            then hold every message of every complete chunk.
        schema_versions: ``{topic: x-kamlog-version}`` of the schema each channel was written with.
        schemas: ``{topic: schema dict}`` as embedded in the file.
        library: the writer's MCAP ``library`` string.
        damage: what the reader found wrong, one sentence each (empty for an intact file). A damaged
            recording keeps the messages of every intact chunk, also those after a bad one.
        lost_iterations: ``[(first, last)]`` ranges of iterations (message sequence numbers) whose
            messages were in chunks that could not be used.
    """

    def __init__(
        self, frames, *, path, metadata, truncated, schema_versions, schemas, library, damage=(), lost_iterations=()
    ) -> None:
        self._frames: dict[str, pl.DataFrame] = frames
        self.path: Path | None = path
        self.metadata: dict[str, dict[str, str]] = metadata
        self.truncated: bool = truncated
        self.schema_versions: dict[str, int] = schema_versions
        self.schemas: dict[str, dict[str, Any]] = schemas
        self.library: str = library
        self.damage: tuple[str, ...] = tuple(damage)
        self.lost_iterations: tuple[tuple[int, int], ...] = tuple(lost_iterations)

    @property
    def damaged(self) -> bool:
        """True when a chunk failed its CRC or the index disagreed with the data (see ``damage``)."""
        return bool(self.damage)

    @property
    def integrity(self) -> str:
        """``damaged``, ``truncated`` (cut off, nothing wrong in what is there) or ``intact``."""
        return "damaged" if self.damage else "truncated" if self.truncated else "intact"

    def check_usable(self, use: str, *, allow_damaged: bool = False) -> None:
        """Refuse a damaged recording for ``use`` (e.g. ``"replay"``) unless ``allow_damaged``; then warn.

        Raises:
            RecordingError: the recording is damaged and ``allow_damaged`` is False; the message says
                what was lost.
        """
        if not self.damage:
            return
        if not allow_damaged:
            raise RecordingError(
                f"{self.describe_damage()}; {use} refuses a damaged recording (--allow-damaged uses its intact chunks)"
            )
        warnings.warn(f"{self.describe_damage()}; using its intact chunks (--allow-damaged)", stacklevel=2)

    def describe_damage(self) -> str:
        """One line: what was lost and why (empty for an undamaged recording)."""
        if not self.damage:
            return ""
        return f"{self.path or 'recording'}: damaged: {describe_lost(self.lost_iterations)}; " + "; ".join(self.damage)

    def __getitem__(self, topic: str) -> pl.DataFrame:
        try:
            return self._frames[topic]
        except KeyError:
            raise KeyError(
                f"{self.path or 'recording'} has no channel {topic!r}; it has {', '.join(self._frames)}"
            ) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._frames)

    def __len__(self) -> int:
        return len(self._frames)

    def __repr__(self) -> str:
        counts = ", ".join(f"{t}: {len(f)}" for t, f in self._frames.items())
        return f"Recording({str(self.path)!r}, {self.integrity}, {{{counts}}})"


def describe_lost(ranges) -> str:
    """``iterations 812–1203 and 4000–4100 lost``, or ``no iterations lost``."""
    if not ranges:
        return "no iterations lost"
    shown = [f"{a}" if a == b else f"{a}–{b}" for a, b in ranges[:5]]
    more = f" and {len(ranges) - 5} more range(s)" if len(ranges) > 5 else ""
    count = sum(b - a + 1 for a, b in ranges)
    return f"{count} iteration(s) lost ({', '.join(shown)}{more})"


def build_recording(
    raw: dict[str, list[bytes]],
    schemas: dict[str, list[dict[str, Any]]],
    *,
    path,
    metadata,
    truncated,
    library,
    damage=(),
    lost_iterations=(),
) -> Recording:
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
        damage=damage,
        lost_iterations=lost_iterations,
    )


def _frame(topic: str, schema: Mapping[str, Any], messages: list[bytes], path: Path | None) -> pl.DataFrame:
    import polars as pl  # here, not at the top: importing polars costs a run (which only writes) ~0.2 s

    where = path or "recording"
    properties = schema.get("properties") if isinstance(schema, Mapping) else None
    if not isinstance(properties, Mapping) or not all(isinstance(p, Mapping) for p in properties.values()):
        raise RecordingError(f"{where}: the schema of channel {topic} is not a kamlog schema (no object properties)")
    columns = {name: _dtype(prop) for name, prop in properties.items()}
    if not messages:
        return pl.DataFrame(schema=columns)
    try:
        # polars' NDJSON reader parses in Rust against the schema: no per-message Python decoding.
        frame = pl.read_ndjson(io.BytesIO(b"\n".join(messages)), schema=columns)
    except (pl.exceptions.PolarsError, pl.exceptions.PanicException, ValueError, TypeError, OverflowError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"{where}: {topic} messages do not fit their schema ({first_line})") from None
    if len(frame) != len(messages):
        raise RecordingError(
            f"{where}: {topic}: {len(messages)} messages gave {len(frame)} rows (not one JSON object each)"
        )
    frame = _restore_json_text(frame, properties, messages)
    neg_inf = neg_inf_fields(schema)
    # A required field that cannot be null but reads as null was absent or of the wrong type (polars
    # reads a mismatched value as null): the payload does not fit its schema. null_count is O(1).
    for name in schema.get("required", ()):
        node = properties.get(name) if isinstance(name, str) else None
        if node is None or name in neg_inf or _nullable(node):
            continue
        nulls = frame[name].null_count()
        if nulls:
            raise RecordingError(
                f"{where}: {topic}: field {name} is missing, null or not of its schema's type in {nulls} message(s)"
            )
    if neg_inf:
        frame = frame.with_columns(pl.col(name).fill_null(NEG_INF) for name in neg_inf)
    return frame


def _restore_json_text(frame: pl.DataFrame, properties: Mapping[str, Any], messages: list[bytes]) -> pl.DataFrame:
    """The JSON-text columns (objects or arrays the schema gives no fixed shape) as the writer wrote them.

    polars (2.2) re-serialises such a value with the keys of a larger object in an order of its own, which
    differs between processes, so a run config read twice could print, export or copy differently. Only
    the channels that have such columns are decoded again here (the run config, the object model and the
    seed history: one message each), with orjson, which keeps the order of the keys.
    """
    import orjson
    import polars as pl  # loaded on a read only (see _frame)

    loose = [name for name, node in properties.items() if _fixed_dtype(node) is None and _may_hold_json(node)]
    if not loose:
        return frame
    decoded = []
    for message in messages:
        try:
            decoded.append(orjson.loads(message))
        except orjson.JSONDecodeError:  # JSON that polars reads but orjson does not (an integer ≥ 2⁶⁴): its text stays
            decoded.append(None)
    columns = []
    for name in loose:
        values = [row.get(name) if isinstance(row, dict) else None for row in decoded]
        if not any(isinstance(v, (dict, list)) for v in values):
            continue
        texts = [
            orjson.dumps(v).decode() if isinstance(v, (dict, list)) else t
            for v, t in zip(values, frame[name], strict=True)
        ]
        columns.append(pl.Series(name, texts, dtype=pl.String))
    return frame.with_columns(columns) if columns else frame


def _may_hold_json(node: Mapping[str, Any]) -> bool:
    """Whether a schema node admits an object or an array (kept as JSON text when it has no fixed shape)."""
    if not isinstance(node, Mapping) or "enum" in node:
        return False
    kinds = node.get("type")
    kinds = [kinds] if isinstance(kinds, str) else kinds if isinstance(kinds, list) else None
    return kinds is None or "object" in kinds or "array" in kinds


def _nullable(node: Mapping[str, Any]) -> bool:
    kinds = node.get("type")
    if "enum" in node:
        return None in node["enum"] or (isinstance(kinds, list) and "null" in kinds)
    return kinds is None or kinds == "null" or (isinstance(kinds, list) and "null" in kinds)


def _dtype(node: Mapping[str, Any]) -> pl.DataType:
    """The polars dtype of one JSON Schema node; String (JSON text) when the schema fixes no single shape."""
    import polars as pl  # loaded on a read only (see _frame)

    found = _fixed_dtype(node)
    return pl.String() if found is None else found


def _fixed_dtype(node: Mapping[str, Any]) -> pl.DataType | None:
    import polars as pl  # loaded on a read only (see _frame)

    if not isinstance(node, Mapping):
        return None
    if "enum" in node:
        enum = node["enum"]
        return pl.String() if isinstance(enum, list) and all(isinstance(v, str) for v in enum) else None
    kinds = node.get("type")
    kinds = [kinds] if isinstance(kinds, str) else [k for k in kinds if k != "null"] if isinstance(kinds, list) else []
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
        if not isinstance(props, Mapping):
            return None
        return pl.Struct({str(name): _dtype(prop) for name, prop in props.items()})
    return None

"""Channel schemas: one JSON Schema per MCAP channel, loaded once from ``schemas/``.

Every channel has one JSON Schema in ``schemas/`` (``x-kamlog-topic`` names the channel,
``x-kamlog-version`` its version). Fields whose schema carries ``"x-kamlog-null": "-inf"`` encode
−inf as JSON ``null`` (see :mod:`kamlog.recording.encoding`).
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import orjson

from kamlog.errors import KamlogError

PROFILE = "kamlog"
"""MCAP header profile of every kamlog recording; the reader refuses files without it."""


def schema_dir() -> Path:
    """The folder holding the channel schemas.

    An installed wheel carries them inside the package (``kamlog/schemas``, force-included by the
    hatch build); an editable install or a source checkout uses the repository's ``schemas/``.
    """
    package = Path(__file__).resolve().parent.parent
    for candidate in (package / "schemas", package.parent / "schemas"):
        if candidate.is_dir():
            return candidate
    raise KamlogError(f"kamlog schemas not found in {package / 'schemas'} or {package.parent / 'schemas'}")


@functools.cache
def cached_schemas(folder: str) -> dict[str, dict[str, Any]]:
    """The schemas of ``folder`` as :func:`load_schemas` returns them, read once; shared: do not modify."""
    schemas: dict[str, dict[str, Any]] = {}
    files = sorted(Path(folder).glob("*.json"))
    if not files:
        raise KamlogError(f"{folder}: no channel schemas (*.json) found")
    for file in files:
        try:
            schema = orjson.loads(file.read_bytes())
        except orjson.JSONDecodeError as exc:
            raise KamlogError(f"{file}: not valid JSON ({exc})") from None
        topic, version = schema.get("x-kamlog-topic"), schema.get("x-kamlog-version")
        if not isinstance(topic, str) or not isinstance(version, int) or not isinstance(schema.get("title"), str):
            raise KamlogError(
                f"{file}: a channel schema needs string 'title', 'x-kamlog-topic' and integer 'x-kamlog-version'"
            )
        if topic in schemas:
            raise KamlogError(f"{file}: topic {topic} is already defined by another schema file")
        schemas[topic] = schema
    return schemas


def load_schemas() -> dict[str, dict[str, Any]]:
    """Every channel schema, keyed by topic (``x-kamlog-topic``), in file-name order.

    Returns:
        ``{topic: schema}``; the dicts are copies, safe to modify.

    Raises:
        KamlogError: the schema folder is missing or a schema file is malformed.
    """
    return copy.deepcopy(cached_schemas(str(schema_dir())))


def neg_inf_fields(schema: Mapping[str, Any]) -> tuple[str, ...]:
    """Top-level properties where ``null`` encodes −inf."""
    properties = schema.get("properties") if isinstance(schema, Mapping) else None
    if not isinstance(properties, Mapping):
        return ()  # a file's embedded schema is input: it need not have kamlog's shape
    return tuple(k for k, v in properties.items() if isinstance(v, Mapping) and v.get("x-kamlog-null") == "-inf")


@functools.cache
def kamlog_version() -> str:
    """kamlog's version, written into every recording's header and ``MemorySink``'s library string."""
    from kamlog import __version__

    return __version__

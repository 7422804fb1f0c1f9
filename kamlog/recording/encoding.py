"""Payload encoding: the JSON bytes the recorder writes, and their decoding.

Payloads are dicts of JSON values, numpy arrays and numpy scalars, encoded with orjson
(``OPT_SERIALIZE_NUMPY``; non-contiguous arrays go through ``tolist``). JSON has no infinities or NaN
and orjson writes every non-finite float as ``null``. kamlog uses that on purpose for fields whose
schema carries ``"x-kamlog-null": "-inf"`` (log densities and log acceptance probabilities, which
are −inf for impossible states): ``null`` there *means* −inf and the readers and ``MemorySink`` turn
it back into ``-inf``. Only top-level fields carry the marker. NaN and +inf have no encoding:
written to such a field they would read back as −inf, and in any other number field they become
``null`` and fail ``validate``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import orjson

NEG_INF = float("-inf")
ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY
"""The orjson options of every payload (the writer and ``MemorySink`` call orjson with these)."""


def json_default(value: Any) -> Any:
    """orjson's ``default``: the JSON value of what orjson cannot encode natively."""
    # orjson calls this only for non-C-contiguous arrays and numpy types outside OPT_SERIALIZE_NUMPY.
    tolist = getattr(value, "tolist", None)
    if tolist is not None:
        return tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")


def encode(payload: Mapping[str, Any]) -> bytes:
    """The JSON bytes of one payload as the recorder writes them (non-finite floats → ``null``)."""
    return orjson.dumps(payload, default=json_default, option=ORJSON_OPTIONS)


def decoder(neg_inf: tuple[str, ...]):
    """The payload decoder of a channel whose fields ``neg_inf`` encode −inf as ``null``."""
    if not neg_inf:
        return orjson.loads

    def decode(data: bytes) -> dict[str, Any]:
        payload = orjson.loads(data)
        for key in neg_inf:
            if key in payload and payload[key] is None:
                payload[key] = NEG_INF
        return payload

    return decode


def is_json_object_line(data: bytes) -> bool:
    """Whether ``data`` is what the recorder writes: one JSON object on one line (orjson never writes a
    raw newline, and the frames parse messages as NDJSON)."""
    try:
        return type(orjson.loads(data)) is dict and b"\n" not in data
    except orjson.JSONDecodeError:
        return False


def metadata_strings(name: str, data: Mapping[str, Any]) -> dict[str, str]:
    """One MCAP metadata record's map: values are strings, anything else is stored as its JSON text."""
    if not isinstance(name, str):
        raise TypeError(f"metadata name must be a str, got {type(name).__name__}")
    return {str(k): v if isinstance(v, str) else encode(v).decode() for k, v in data.items()} if data else {}

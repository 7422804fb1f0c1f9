"""Validation of messages against their channel's JSON Schema (tests and tools, never the hot loop)."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import orjson

from kamlog.errors import KamlogError, RecordingError
from kamlog.recording.encoding import encode
from kamlog.recording.scanner import scan as scan_file
from kamlog.recording.schemas import load_schemas


def validate(source: str | os.PathLike[str] | Iterable[tuple], *, max_errors: int = 5) -> int:
    """Validate every message against its channel's JSON Schema.

    Args:
        source: a recording path (messages are checked against the schemas embedded in the file), or
            an iterable of ``(topic, payload, ...)`` tuples such as ``MemorySink.messages`` (checked
            against ``load_schemas()`` after the recorder's JSON encoding, so −inf is checked as null).
        max_errors: how many problems to list in the error.

    Returns:
        The number of messages validated.

    Raises:
        RecordingError: some message does not fit its schema (the first ``max_errors`` are named).
        KamlogError: jsonschema is not installed (it comes with the ``test`` extra).
    """
    try:
        import jsonschema
    except ImportError:  # pragma: no cover - jsonschema is in the test extra
        raise KamlogError("validate needs jsonschema: pip install 'kamlog[test]'") from None

    label = "messages"
    if isinstance(source, (str, os.PathLike)):
        label = str(source)
        scan = scan_file(source, stream=True)

        def wire() -> Iterator[tuple[Any, Any]]:  # (channel id, message bytes)
            for channel_id, data, _ in scan.stream or ():
                yield channel_id, data

        stream = wire()
        validators: dict[Any, Any] = {}

        def validator_for(key):
            if key not in validators:
                channel = scan.channels[key]
                validators[key] = (
                    channel.topic,
                    _validator(jsonschema, orjson.loads(scan.schemas[channel.schema_id].data)),
                )
            return validators[key]
    else:
        schemas = load_schemas()
        stream = ((item[0], encode(item[1])) for item in source)
        validators = {}

        def validator_for(key):
            if key not in validators:
                if key not in schemas:
                    raise RecordingError(f"{label}: unknown topic {key!r}")
                validators[key] = (key, _validator(jsonschema, schemas[key]))
            return validators[key]

    problems: list[str] = []
    failed = count = 0
    for index, (key, data) in enumerate(stream):
        topic, check = validator_for(key)
        error = jsonschema.exceptions.best_match(check.iter_errors(orjson.loads(data)))
        count += 1
        if error is None:
            continue
        failed += 1
        if len(problems) < max_errors:
            where = "/".join(str(p) for p in error.absolute_path) or "(message)"
            problems.append(f"message {index} on {topic} at {where}: {error.message}")
    if failed:
        more = f"; and {failed - len(problems)} more" if failed > len(problems) else ""
        raise RecordingError(
            f"{label}: {failed} of {count} message(s) do not fit their schema: " + "; ".join(problems) + more
        )
    return count


def _validator(jsonschema, schema: Mapping[str, Any]):
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)

"""Validation of messages against their channel's JSON Schema (tests and tools, never the hot loop)."""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import orjson

from kamlog.errors import KamlogError, RecordingError
from kamlog.recording.encoding import encode
from kamlog.recording.guard import guarded
from kamlog.recording.reader import scan as scan_file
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
        RecordingError: some message is not JSON or does not fit its schema (the first ``max_errors``
            are named); a channel's schema is missing, not JSON or not a JSON Schema; the file cannot
            be read (as for ``read``).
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
                schema = scan.schemas.get(channel.schema_id)
                if schema is None:
                    raise RecordingError(f"{label}: channel {channel.topic} has no schema in the file")
                try:
                    parsed = orjson.loads(schema.data)
                except orjson.JSONDecodeError:
                    raise RecordingError(f"{label}: the schema of channel {channel.topic} is not valid JSON") from None
                validators[key] = (channel.topic, _validator(jsonschema, parsed, f"{label}: channel {channel.topic}"))
            return validators[key]
    else:
        schemas = load_schemas()
        stream = ((item[0], encode(item[1])) for item in source)
        validators = {}

        def validator_for(key):
            if key not in validators:
                if key not in schemas:
                    raise RecordingError(f"{label}: unknown topic {key!r}")
                validators[key] = (key, _validator(jsonschema, schemas[key], f"{label}: channel {key}"))
            return validators[key]

    problems: list[str] = []
    failed = count = 0
    with guarded(label, "validate it"):  # the boundary for what jsonschema may raise on hostile input
        for index, (key, data) in enumerate(stream):
            topic, check = validator_for(key)
            count += 1
            try:
                # A recording whose payload bytes were edited (its chunk CRC fixed, or in a footerless file
                # that no data-section CRC covers) can hold a message that is not JSON: a misfit, not a crash.
                payload = orjson.loads(data)
            except orjson.JSONDecodeError as exc:
                problem = f"message {index} on {topic}: not valid JSON ({exc})"
            else:
                error = jsonschema.exceptions.best_match(check.iter_errors(payload))
                if error is None:
                    continue
                where = "/".join(str(p) for p in error.absolute_path) or "(message)"
                problem = f"message {index} on {topic} at {where}: {error.message}"
            failed += 1
            if len(problems) < max_errors:
                problems.append(problem)
    if failed:
        more = f"; and {failed - len(problems)} more" if failed > len(problems) else ""
        raise RecordingError(
            f"{label}: {failed} of {count} message(s) do not fit their schema: " + "; ".join(problems) + more
        )
    return count


def _validator(jsonschema, schema: Any, where: str):
    """A validator for ``schema``; RecordingError when the schema itself is not a valid JSON Schema."""
    if not isinstance(schema, Mapping):
        raise RecordingError(f"{where}: its schema is not a JSON object")
    try:
        with warnings.catch_warnings():
            # jsonschema only warns (for now) about a $schema it does not know, e.g. an edited one.
            warnings.simplefilter("error", DeprecationWarning)
            cls = jsonschema.validators.validator_for(schema)
        cls.check_schema(schema)
    except DeprecationWarning:
        raise RecordingError(f"{where}: its schema names an unknown $schema {schema.get('$schema')!r}") from None
    except jsonschema.exceptions.SchemaError as exc:
        raise RecordingError(f"{where}: its schema is not a valid JSON Schema ({exc.message})") from None
    return cls(schema)

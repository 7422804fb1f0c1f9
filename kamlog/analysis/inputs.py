"""The inputs of the analysis commands: the recordings a list of files and folders names.

A folder's ``*.foxglove.mcap`` files are kamlog's own Foxglove exports (``kamlog replay --to foxglove``), not
runs: a folder's listing passes over them (a file named on its own is read as given).
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import polars as pl

from kamlog.errors import KamlogError

EXPORT_SUFFIX = ".foxglove.mcap"
"""The file name ending of a Foxglove export, which a folder's listing leaves out."""


def recording_paths(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The ``*.mcap`` files named by ``paths`` (files, or folders searched recursively, without Foxglove exports),
    sorted per folder.

    Raises:
        KamlogError: a path does not exist.
    """
    found: list[Path] = []
    for given in paths:
        path = Path(given)
        if path.is_dir():
            found.extend(sorted(p for p in path.rglob("*.mcap") if p.is_file() and not p.name.endswith(EXPORT_SUFFIX)))
        elif path.is_file():
            found.append(path)
        else:
            raise KamlogError(f"{path}: no such file or folder")
    unique: dict[Path, Path] = {}
    for p in found:
        unique.setdefault(p.resolve(), p)  # a file named twice (directly and by its folder) counts once
    return list(unique.values())


def messages_frame(messages: list[Any], schema: dict[str, Any]) -> pl.DataFrame:
    """The ``schema`` fields (a subset of the channel's) of raw messages (JSON bytes, or dicts) as a frame."""
    if not messages:
        return pl.DataFrame(schema=schema)
    if isinstance(messages[0], (bytes, bytearray)):
        # The NDJSON reader parses in Rust and keeps only the schema's fields.
        return pl.read_ndjson(io.BytesIO(b"\n".join(messages)), schema=schema)
    return pl.DataFrame([{k: m.get(k) for k in schema} for m in messages], schema=schema, orient="row")

"""The library boundary for recordings: every failure while using one becomes a ``RecordingError``.

The reader maps what it expects (damaged chunks, malformed records, payloads that do not fit their
schema) to errors of its own. What else can go wrong on hostile input inside the code that uses a
recording (a wrong-typed value met by numpy, polars or orjson deep in stats, replay or seed
extraction) is caught here, at the boundary, and re-raised as one line naming the file, with the
original exception chained for ``--debug``.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

from kamlog.errors import KamlogError, RecordingError


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0][:200]}" if text else type(exc).__name__


def _polars_panic(exc: BaseException) -> bool:
    """Whether ``exc`` is a polars panic (a ``BaseException``, so ``except Exception`` misses it).

    Only code that has imported polars can raise one, so polars is looked up, not imported: the
    guard also wraps code that never reads a frame (seed files, a run's prior), and importing polars
    there would cost ~0.2 s.
    """
    polars = sys.modules.get("polars")
    return polars is not None and isinstance(exc, polars.exceptions.PanicException)


@contextlib.contextmanager
def guarded(path: str | os.PathLike | None, action: str) -> Iterator[None]:
    """Re-raise any non-kamlog failure inside the block as ``RecordingError("<path>: cannot <action> ...")``.

    ``KeyboardInterrupt`` and ``SystemExit`` pass through; ``KamlogError`` passes unchanged.
    """
    try:
        yield
    except KamlogError:
        raise
    except BaseException as exc:
        if not isinstance(exc, Exception) and not _polars_panic(exc):
            raise  # KeyboardInterrupt, SystemExit, GeneratorExit
        if isinstance(exc, MemoryError):
            raise RecordingError(f"{path}: cannot {action}: it asks for more memory than there is") from exc
        raise RecordingError(
            f"{path}: cannot {action}: its contents do not fit a kamlog recording ({_first_line(exc)})"
        ) from exc

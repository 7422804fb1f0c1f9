"""File policy of a recording being written: how it is opened, locked and replaced, and the crash-safe flush.

The file is written in place, so a killed process leaves a readable prefix: it is created
exclusively, or with ``overwrite`` opened without truncating and truncated only once this process
holds its exclusive lock (a file another run is writing stays untouched). :class:`TimedFlush`
decides when the open chunk goes to disk: after ``interval`` seconds, checked on every write, the
chunk is written on one worker thread (zstd, crc32 and the write release the GIL, so this overlaps
the run's physics), one chunk in flight at a time. There is no ``fsync``: the data survive a killed
process, not a power cut.
"""

from __future__ import annotations

import contextlib
import os
import stat
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO

from kamlog.errors import KamlogError
from kamlog.outputs import exists_refusal

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock
    fcntl = None  # type: ignore[assignment]


def open_for_writing(path: Path, *, overwrite: bool, parents: bool) -> BinaryIO:
    """Open ``path`` empty for writing, holding an exclusive lock on it until it is closed.

    Args:
        path: the file.
        overwrite: replace an existing file (otherwise an existing ``path`` is an error).
        parents: create missing parent folders (otherwise a missing folder is an error).

    Raises:
        KamlogError: ``path`` exists (without ``overwrite``), its folder is missing (without
            ``parents``) or not writable, or another process holds the file's lock.
    """
    folder = path.parent
    if not folder.is_dir():
        if not parents:
            raise KamlogError(f"{path}: folder {folder} does not exist")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise KamlogError(f"{path}: cannot create folder {folder} ({exc.strerror})") from None
    try:
        if overwrite:
            try:  # opened without truncating: a file another run is writing must stay untouched
                file = open(path, "r+b")  # noqa: SIM115 (the caller owns the file until it closes it)
            except FileNotFoundError:
                file = open(path, "xb")  # noqa: SIM115 (the caller owns the file until it closes it)
        else:
            file = open(path, "xb")  # noqa: SIM115 (the caller owns the file until it closes it)
    except FileExistsError:
        raise exists_refusal(path) from None
    except OSError as exc:
        raise KamlogError(f"{path}: cannot write ({exc.strerror})") from None
    # One writer per file: an exclusive lock, held until the file is closed. A second run on the
    # same path (with --force, or one that created the file a moment ago) is refused.
    if fcntl is not None:
        try:
            fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            file.close()
            raise KamlogError(f"{path}: another kamlog process is writing it; not writing it twice") from None
    try:
        if stat.S_ISREG(os.fstat(file.fileno()).st_mode):
            file.truncate(0)
    except OSError as exc:
        file.close()
        raise KamlogError(f"{path}: cannot write ({exc.strerror})") from None
    return file


def discard(path: Path, file: BinaryIO) -> None:
    """Close and remove the file of a writer that never started (no partial output)."""
    with contextlib.suppress(OSError):  # the error that brought us here says more
        file.close()
    if path.is_file():  # never unlink what is not a file of ours (e.g. -o /dev/full --force)
        path.unlink(missing_ok=True)


class TimedFlush:
    """When the open chunk goes to disk, and the one worker thread that writes it.

    Args:
        interval: seconds between flushes (0: the caller flushes after every write, synchronously).
    """

    def __init__(self, interval: float) -> None:
        self.interval = interval
        self._worker: ThreadPoolExecutor | None = None
        self._pending: Future | None = None  # the chunk in flight, if any
        self.restart()

    def restart(self) -> None:
        """Start the clock again (after a flush)."""
        self._due = time.monotonic() + self.interval

    def due(self) -> bool:
        """Whether ``interval`` has passed since the last flush."""
        return time.monotonic() >= self._due

    def submit(self, job: Callable[..., Any], *args: Any) -> None:
        """Run ``job(*args)`` on the worker thread, after the job in flight (one at a time, in order)."""
        self.drain()
        if self._worker is None:
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kamlog-writer")
        self._pending = self._worker.submit(job, *args)
        self.restart()

    def drain(self) -> None:
        """Wait for the job in flight (re-raising its error): the file is then the caller's alone."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def shutdown(self) -> None:
        """Wait for the job in flight, then stop the worker thread."""
        try:
            self.drain()
        finally:
            if self._worker is not None:
                self._worker.shutdown(wait=True)

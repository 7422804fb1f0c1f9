"""Output files of the analysis commands (stats tables, .rrd replays): checked first, written whole.

An output is refused before any work when it exists (without ``force``), or is not a regular file (a
folder, or a device such as /dev/null, which the rename below would replace). A missing folder is
created right before the file is written (as ``kamlog run`` and ``seed-from`` do). It is then written to a hidden
temporary file beside it and renamed into place, so a reader never sees a
partial file and a failed write (a full disk) leaves nothing behind.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from kamlog.errors import KamlogError, RecordingWriteError


def check_output(out: str | os.PathLike | None, *, force: bool = False) -> Path | None:
    """Refuse an output file that exists (without ``force``), is not a regular file, lies under a file, or in a
    folder where no file can be made (tried with a nameless temporary file, which leaves nothing).

    Raises:
        KamlogError: naming the file and the problem.
    """
    if out is None:
        return None
    out = Path(out)
    if out.is_dir():
        raise KamlogError(f"{out}: is a folder, not a file")
    if out.exists() and not force:
        raise KamlogError(f"{out}: already exists; refusing to overwrite it (use --force)")
    if out.exists() and not out.is_file():
        raise KamlogError(f"{out}: is not a regular file; kamlog only replaces files")
    for folder in out.parents:
        if folder.exists():
            if not folder.is_dir():
                raise KamlogError(f"{out}: {folder} is not a folder")
            if not os.access(folder, os.W_OK | os.X_OK):
                raise KamlogError(f"{out}: folder {folder} is not writable")
            try:  # access() says yes to root everywhere; /proc or a read-only mount only answers a real try
                tempfile.TemporaryFile(dir=folder).close()
            except OSError as exc:
                raise KamlogError(f"{out}: folder {folder} is not writable ({exc.strerror or exc})") from None
            break
    return out


def write_whole(out: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` to a temporary file beside ``out``, then rename it to ``out``.

    Raises:
        RecordingWriteError: the file could not be written (the temporary file is removed).
    """
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RecordingWriteError(f"{out}: cannot write ({exc.strerror or exc})") from None

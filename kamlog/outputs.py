"""The output policy of every command that writes: a path is checked before any work, in one wording.

:func:`check_output` refuses an output file that is one of the command's inputs (:func:`same_file`: one
file, also through links or another spelling, and also before it exists), a folder, a file that exists
(without ``force``), a device such as ``/dev/null`` that the command would replace, or a path under a
file or in a folder where no file can be made (``/proc``, read-only). :func:`check_output_folder`
refuses an output folder that is a file or cannot be written; :func:`output_path` reads ``-o DIR/`` as
a folder. :func:`write_whole` writes beside the name and renames into place (no partial file). Every
refusal is a ``KamlogError`` naming the path and the problem; nothing here writes what it checks.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from kamlog.errors import KamlogError, RecordingWriteError


def exists_refusal(path: str | os.PathLike) -> KamlogError:
    """The one refusal of an existing output without ``--force`` (also ``overwrite=True`` in the API)."""
    return KamlogError(f"{os.fspath(path)}: already exists; refusing to overwrite it (use --force)")


def output_path(out: str | os.PathLike | None, default_name: str | None) -> Path | None:
    """The output file that ``-o out`` names: ``out/default_name`` for a folder (existing, or a trailing slash).

    Raises:
        KamlogError: ``out`` names a folder and the command has no default file name.
    """
    if out is None:
        return None
    text = os.fspath(out)
    path = Path(text)
    if path.is_dir() or text.endswith(("/", os.sep)):
        if default_name is None:
            raise KamlogError(f"{text}: is a folder; give a file name")
        return path / default_name
    return path


def _identity(path: str | os.PathLike) -> tuple[int, int, tuple[str, ...]]:
    """What a path will name: the device and inode of its nearest existing ancestor (links followed), and the
    names below it (none when the path exists)."""
    real = Path(os.path.realpath(path))  # links resolved where they exist; the missing rest kept as written
    below: list[str] = []
    while True:
        try:
            st = os.stat(real)
        except OSError:
            if real.parent == real:
                raise
            below.append(real.name)
            real = real.parent
            continue
        return st.st_dev, st.st_ino, tuple(reversed(below))


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether two paths name one file: ``os.path.samefile`` (links, hard links, relative spellings), and for
    a path that does not exist yet, whether it would be created as the other (False if neither can be told)."""
    try:
        return _identity(a) == _identity(b)
    except (OSError, ValueError):
        return False


def check_not_input(out: str | os.PathLike | None, inputs: Iterable[str | os.PathLike], what: str = "input") -> None:
    """Refuse an output that is one of the command's inputs (with or without ``--force``).

    Raises:
        KamlogError: naming the output, the input and what that input is to the command.
    """
    if out is None:
        return
    for given in inputs:
        if same_file(out, given):
            raise KamlogError(f"{os.fspath(out)}: is the command's {what} {os.fspath(given)}; choose another output")


def check_output(
    out: str | os.PathLike | None,
    *,
    force: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    what: str = "input",
    in_place: bool = False,
) -> Path | None:
    """Refuse an output file before any work (None passes: the command writes to stdout).

    Args:
        out: the output file.
        force: an existing regular file may be replaced.
        inputs: the command's input files; ``out`` may be none of them, even with ``force``.
        what: what the inputs are to the command, for the message (``recording``, ``initial history``).
        in_place: the command writes into the file itself (a recording), so with ``force`` a device such as
            ``/dev/full`` is written to; otherwise it renames a new file into place and refuses a device.

    Raises:
        KamlogError: naming ``out`` and the first rule it breaks, in the order of the module docstring.
    """
    if out is None:
        return None
    check_not_input(out, inputs, what)
    out = Path(out)
    if out.is_dir():
        raise KamlogError(f"{out}: is a folder, not a file")
    if out.exists() and not force:
        raise exists_refusal(out)
    if out.exists() and not out.is_file() and not in_place:
        raise KamlogError(f"{out}: is not a regular file; kamlog only replaces files")
    _check_writable(out, Path(os.path.abspath(out)).parent)
    return out


def check_output_folder(out: str | os.PathLike | None) -> Path | None:
    """Refuse an output folder (``reproduce -o``) that is a file, lies under a file, or cannot be written.

    Raises:
        KamlogError: naming the path and the problem.
    """
    if out is None:
        return None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise KamlogError(f"{out}: is a file, not a folder; -o names the output folder")
    _check_writable(out, Path(os.path.abspath(out)))
    return out


def _check_writable(out: Path, folder: Path) -> None:
    """The nearest existing of ``folder`` and its parents must be a folder where a file can be made."""
    while not folder.exists() and folder.parent != folder:
        folder = folder.parent
    if not folder.is_dir():
        raise KamlogError(f"{out}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise KamlogError(f"{out}: folder {folder} is not writable")
    try:  # access() says yes to root everywhere; /proc or a read-only mount only answers a real try
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        raise KamlogError(f"{out}: folder {folder} is not writable ({exc.strerror or exc})") from None


def write_whole(out: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` to a hidden temporary file beside ``out`` (its folder created), then rename it to ``out``:
    a reader never sees a partial file, and a failed write (a full disk) leaves nothing.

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

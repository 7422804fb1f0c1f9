"""Errors that the CLI turns into one clear line on stderr and a non-zero exit code."""


class KamlogError(Exception):
    """A user-facing problem with an input: the message names the input and what is wrong."""

    exit_code = 2


class RecordingError(KamlogError):
    """A file is not a readable kamlog recording (not MCAP, not kamlog's, or unreadable)."""


class RecordingWriteError(KamlogError):
    """A recording could not be written (disk full, I/O error): not bad input, so exit code 1."""

    exit_code = 1


class TargetDivergence(Exception):
    """The simulator diverged on one evaluation; the chain maps it to log π = −inf and records it."""

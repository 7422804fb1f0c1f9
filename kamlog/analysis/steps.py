"""A progress display for a command made of steps (``kamlog report``), shown once it takes longer than a second.

:class:`Steps` is called with what the command does next (``"reading the runs (3 of 51 files)"``). Nothing
shows before ``after`` seconds have passed, so a quick command prints nothing but its result. Then, on a
terminal, a rich status line with a spinner and the time taken shows the latest step (it keeps turning
during a long step, and is gone at the end); off a terminal (a pipe, a log file, CI), one plain line per
kind of step (the text before its ``(``), so that a log gets a handful of lines, not one per file.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any


class Steps:
    """``progress=`` of :func:`kamlog.analysis.report.report`; call :meth:`close` at the end.

    Args:
        label: what the display is of (``report``).
        after: seconds before anything shows.
        terminal: draw a rich status line (default: when ``stream`` is a terminal); else plain lines.
        stream: where to write (default stderr).
        clock: the time in seconds (default ``time.monotonic``).
    """

    def __init__(
        self,
        label: str,
        *,
        after: float = 1.0,
        terminal: bool | None = None,
        stream=None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._label = label
        self._after = after
        self._stream = stream if stream is not None else sys.stderr
        self._rich = self._stream.isatty() if terminal is None else terminal
        self._clock = clock
        self._start = clock()
        self._kind: str | None = None
        self._status: Any = None

    def __call__(self, what: str) -> None:
        elapsed = self._clock() - self._start
        if elapsed < self._after:
            return
        if self._rich:
            text = f"[bold]{self._label}[/bold] {what}"
            if self._status is None:
                from rich.console import Console

                self._status = Console(file=self._stream).status(text)
                self._status.start()
            else:
                self._status.update(text)
            return
        kind = what.split(" (")[0]
        if kind != self._kind:
            self._kind = kind
            print(f"{self._label}: {what} [{elapsed:.1f} s]", file=self._stream, flush=True)

    def close(self) -> None:
        """Remove the status line (a terminal); plain lines stay."""
        if self._status is not None:
            self._status.stop()
            self._status = None

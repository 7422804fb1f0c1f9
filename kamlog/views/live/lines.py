"""The lines a live view prints on stderr: one warning when it stops, a note, the Foxglove address.

Both the run's process and a view's process print through these, so every line reads the same.
"""

from __future__ import annotations

import sys


def warn(message: str) -> None:
    print(f"kamlog: warning: {message}", file=sys.stderr, flush=True)


def note(message: str) -> None:
    print(f"kamlog: note: {message}", file=sys.stderr, flush=True)


def announce(address: str) -> None:
    """Where a Foxglove client connects."""
    print(
        f"kamlog: live view: Foxglove WebSocket server at {address} "
        "(in Foxglove: Open connection → Foxglove WebSocket)",
        file=sys.stderr,
        flush=True,
    )

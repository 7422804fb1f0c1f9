"""Wait until a WebSocket server in this process has delivered what it queued for its clients.

``WebSocketServer.stop()`` of foxglove-sdk (0.30) drops what a client's queue still holds and the SDK
has no call that waits for it, so a live view waits here first. Linux only: a client's queue counts as
empty once two looks at its socket (``/proc/self/fd``, ``TCP_INFO`` acknowledged bytes, ``SIOCOUTQ``)
find nothing in flight and the same acknowledged count while no tokio worker thread was runnable
(``/proc/self/task``). Elsewhere it does not wait. Why this is sound: docs/views.md, "Stopping a
Foxglove server without losing the end".
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import struct
import termios
import time

_BYTES_ACKED = struct.Struct("<Q")
_BYTES_ACKED_OFFSET = 120  # tcpi_bytes_acked in struct tcp_info (Linux 4.1 and later)
_TCP_INFO_SIZE = 256
_RUNTIME_THREADS = ("tokio-rt-worker", "tokio-runtime-w")  # tokio's worker names (newer, older; 15 characters)
POLL_SECONDS = 0.01


def _connections(port: int) -> dict[int, tuple[int, int]] | None:
    """``{fd: (bytes acknowledged, bytes in flight)}`` of this process's TCP connections whose local
    port is ``port`` (a server's accepted connections), or None where this cannot be seen."""
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return None
    out = {}
    for name in fds:
        fd = int(name)
        try:
            if not os.readlink(f"/proc/self/fd/{fd}").startswith("socket:"):
                continue
            duplicate = os.dup(fd)  # a socket object of our own: closing it leaves the server's fd alone
        except OSError:
            continue  # closed meanwhile (listdir's own fd among them)
        try:
            with socket.socket(fileno=duplicate) as s:
                if s.type != socket.SOCK_STREAM or s.family not in (socket.AF_INET, socket.AF_INET6):
                    continue
                if s.getsockname()[1] != port:
                    continue
                s.getpeername()  # the listening socket has no peer: OSError
                info = s.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, _TCP_INFO_SIZE)
                if len(info) < _BYTES_ACKED_OFFSET + _BYTES_ACKED.size:
                    return None
                (acked,) = _BYTES_ACKED.unpack_from(info, _BYTES_ACKED_OFFSET)
                (queued,) = struct.unpack("i", fcntl.ioctl(s.fileno(), termios.TIOCOUTQ, b"\0" * 4))
                out[fd] = (acked, queued)
        except OSError:
            continue  # not connected, or closed meanwhile
    return out


def runtime_threads() -> dict[str, str]:
    """``{thread id: state}`` of this process's tokio worker threads (``R``: running or runnable)."""
    out = {}
    with contextlib.suppress(OSError):
        for tid in os.listdir("/proc/self/task"):
            with contextlib.suppress(OSError):
                with open(f"/proc/self/task/{tid}/comm") as f:
                    if not f.read().startswith(_RUNTIME_THREADS):
                        continue
                with open(f"/proc/self/task/{tid}/stat") as f:
                    out[tid] = f.read().rsplit(")", 1)[1].split()[0]
    return out


def wait_delivered(port: int, timeout: float) -> bool:
    """Wait up to ``timeout`` seconds until every client of the server on ``port`` has acknowledged
    everything the server queued for it; whether it has (True at once without clients; False where
    the connections cannot be seen, or a client does not read)."""
    deadline = time.monotonic() + timeout
    while True:
        before = _connections(port)
        if before is None:
            return False
        busy = "R" in runtime_threads().values()
        after = _connections(port)
        if not busy and after == before and not any(queued for _, queued in before.values()):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(POLL_SECONDS)

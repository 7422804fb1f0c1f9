"""A live view in a process of its own: the run's process only pickles what it hands the view.

:class:`ProcessView` is the observer a run calls with its recorder's calls; a feeder thread pickles them
every :data:`~kamlog.views.live.base.FLUSH_SECONDS` to a child (:func:`main`, a fresh interpreter in its own
process group, at the run's priority until it has shown the run's start, then :data:`VIEW_NICENESS` nicer)
that makes the view with a picklable :data:`ViewFactory` and replays the calls into it. Invariants: the
view never changes the recording, and a child that fails, dies or cannot start costs one warning line
while the run goes on. :meth:`ProcessView.close` waits up to :attr:`ProcessView.close_seconds` for the
child to show the end, not for its exit; the child ends at the latest
:data:`~kamlog.views.live.base.CLOSE_LIMIT_SECONDS` after the run. Why, and the protocol: docs/views.md.
"""

from __future__ import annotations

import collections
import contextlib
import os
import pickle
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from kamlog.views.live.base import CLOSE_LIMIT_SECONDS, CLOSE_SECONDS, FLUSH_SECONDS, LiveView
from kamlog.views.live.lines import announce, note, warn

ViewFactory = Callable[[], tuple[LiveView, "str | None"]]
"""Makes the view in the child, and the line announcing it (Foxglove's address) or None. It must pickle:
a module-level function, or a ``functools.partial`` of one over picklable arguments."""

_HEADER = struct.Struct("<Q")
VIEW_NICENESS = 10
"""How much nicer than the run the view process is once it has shown the run's start: where it competes
with the run for a core, the run wins (a view must never slow the run it shows). Until then it starts at
the run's priority: at niceness 10 on a busy machine its start (Python, rerun, the scene: about 1.6 s of
CPU) took 15-40 s, the first picture arriving after most of the run."""


def _write_frame(stream: IO[bytes], data: bytes) -> None:
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _read_frame(stream: IO[bytes]) -> bytes | None:
    """One frame, or None at the end of the stream."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        return None
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    return data if len(data) == size else None


class ProcessView:
    """The observer a run calls with its recorder's calls (as :class:`~kamlog.views.live.base.LiveView`),
    feeding a view that lives in a child process.

    Args:
        factory: a picklable :data:`ViewFactory`; the child calls it for the in-process view.
        what: the viewer, for the warning line.
        announcement: what the child will announce, when it is known here (a Foxglove address with its
            port given): printed at once, so a user can connect while the child starts.
    """

    def __init__(self, factory: ViewFactory, what: str, announcement: str | None = None) -> None:
        self.what = what
        self.failed = False
        self.batches = 0
        self.announcement = announcement
        self.close_seconds = CLOSE_SECONDS
        """How long :meth:`close` waits for the child to show the end of the run."""
        request = pickle.dumps(factory)  # before the child starts: a factory that does not pickle is a bug here
        if announcement:
            announce(announcement)
        self._pending: collections.deque = collections.deque()  # appended by the run, popped by the feeder
        self._ready = threading.Event()  # the child has made its view, or failed
        self._ending = threading.Event()  # the child has the end of the run
        self._closed = threading.Event()  # the child has closed its view
        self._warned = threading.Lock()
        package_root = str(Path(__file__).resolve().parents[2])  # the kamlog this process runs
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH")) if p),
            "RUST_LOG": os.environ.get("RUST_LOG", "off"),  # rerun's own lines would be a second trace
        }
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"from {__name__} import main; main()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
            # A process group of its own: the terminal's Ctrl-C reaches the run, not the view (the run
            # closes the view after its recording). The same session, so the same scheduling group as the
            # run (Linux autogroups are per session), where the view's lower priority counts.
            process_group=0,
        )
        assert self._process.stdin is not None and self._process.stdout is not None
        self._to_child, self._from_child = self._process.stdin, self._process.stdout
        self._done = threading.Event()
        self._reader = threading.Thread(target=self._read, name="kamlog-live-read", daemon=True)
        self._feeder = threading.Thread(target=self._feed, name="kamlog-live-feed", daemon=True)
        self._send_bytes(request)
        self._reader.start()
        self._feeder.start()

    # The recorder's calls, as the run makes them ----------------------------------------------

    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        if not self.failed:
            self._pending.append(("write", topic, payload, log_time_ns))

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        if not self.failed:
            self._pending.append(("many", messages, log_time_ns if log_time_ns is not None else time.time_ns()))

    def close(self) -> None:
        """Hand the child what is left; wait up to :attr:`close_seconds` for it to show the end.

        A failure in showing the end within that time is reported here. A child still drawing then (one
        that has fallen behind on a busy machine: it yields the CPU to runs) finishes on its own, with
        one note line; it ends at the latest ``CLOSE_LIMIT_SECONDS`` after the run. :meth:`join` waits
        for it.
        """
        if self._done.is_set():
            return
        self._done.set()
        deadline = time.monotonic() + self.close_seconds
        self._feeder.join(self.close_seconds)
        while not self._closed.wait(0.02) and not self.failed and time.monotonic() < deadline:
            if self._process.poll() is not None:  # ended without "closed": the reader says why
                self._reader.join(1.0)
                break
        if not self._closed.is_set() and not self.failed and self._process.poll() is not None:
            self._fail(f"its process ended with exit code {self._process.returncode} before showing the end")
        if not self._closed.is_set() and not self.failed:
            doing = "is still drawing the end of the run" if self._ready.is_set() else "has not connected yet"
            note(f"live view: {self.what} {doing}; it finishes on its own (within {CLOSE_LIMIT_SECONDS:g} s)")
        threading.Thread(target=self._process.wait, name="kamlog-live-reap", daemon=True).start()

    def ready(self, timeout: float | None = None) -> bool:
        """Wait until the child has made its view (or failed); whether it is ready."""
        self._ready.wait(timeout)
        return self._ready.is_set() and not self.failed

    def join(self, timeout: float | None = None) -> bool:
        """Wait until the child has closed its view and ended; whether it has."""
        try:
            self._process.wait(timeout)
        except subprocess.TimeoutExpired:
            return False
        self._reader.join(1.0)
        return self._closed.is_set()

    # The feeder and reader threads -----------------------------------------------------------

    def _feed(self) -> None:
        while not self._done.wait(FLUSH_SECONDS):
            self._send()
        self._send()
        self._send_bytes(pickle.dumps(None))  # the end: the child closes its view and says "closed"

    def _send(self) -> None:
        if self.failed:
            self._pending.clear()
            return
        pop = self._pending.popleft
        items = [pop() for _ in range(len(self._pending))]
        if items:
            self._send_bytes(pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL))

    def _send_bytes(self, data: bytes) -> None:
        if self.failed:
            return
        try:
            _write_frame(self._to_child, data)
        except (OSError, ValueError):  # the child is gone; the reader says why if it said so
            if self._reader.is_alive():
                self._reader.join(1.0)
            self._fail(f"its process ended with exit code {self._exit_code()}")

    def _exit_code(self) -> int | None:
        """The child's exit code; a broken pipe comes a moment before the exit can be collected."""
        try:
            return self._process.wait(1.0)
        except subprocess.TimeoutExpired:
            return None

    def _read(self) -> None:
        while (data := _read_frame(self._from_child)) is not None:
            kind, value = pickle.loads(data)
            if kind == "ready":
                if value and value != self.announcement:
                    self.announcement = value
                    announce(value)
                self._ready.set()
            elif kind == "failed":
                self._fail(value, line=True)
            elif kind == "ending":
                self._ending.set()
            elif kind == "closed":
                self.batches = value
                self._closed.set()
        if not self._ending.is_set() and not self.failed:
            self._fail(f"its process ended with exit code {self._process.wait()}")

    def _fail(self, reason: str, *, line: bool = False) -> None:
        with self._warned:
            if self.failed:
                return
            self.failed = True
        self._ready.set()
        self._pending.clear()
        warn(
            reason
            if line
            else f"live view: {self.what} stopped ({reason}); the run goes on, the recording is unaffected"
        )


def lower_priority(by: int = VIEW_NICENESS) -> None:
    """Make this process ``by`` nicer, every thread of it: Linux gives each thread a niceness of its own
    (rerun's and the view's threads are running by now), elsewhere ``os.nice`` is the process's."""
    try:
        seen: set[int] = set()
        while tids := {int(t) for t in os.listdir("/proc/self/task")} - seen:  # again for threads started meanwhile
            for tid in tids:
                with contextlib.suppress(OSError):  # a thread that has ended meanwhile
                    os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + by))
            seen |= tids
    except (OSError, AttributeError):  # no /proc: one niceness per process
        with contextlib.suppress(OSError, AttributeError):  # where the OS has no nice, the view shares the CPU
            os.nice(by)


def main() -> None:
    """The child: make the view, replay the run's calls into it until the end or the view fails."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the run, which then closes the view
    to_parent = os.fdopen(os.dup(1), "wb")  # the protocol's; whatever a library prints goes nowhere
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the life of this process
    from_parent = sys.stdin.buffer
    lock = threading.Lock()  # the view's worker thread reports failures, this thread the rest

    def send(message: tuple) -> None:
        with lock, contextlib.suppress(OSError, ValueError):  # the run's process has exited: nobody to tell
            _write_frame(to_parent, pickle.dumps(message))

    first = _read_frame(from_parent)
    if first is None:
        return
    try:
        view, announcement = pickle.loads(first)()
    except Exception as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        send(("failed", f"live view: {reason}; the run goes on, the recording is unaffected"))
        return
    view.report = lambda line: send(("failed", line))
    view.close_seconds = CLOSE_LIMIT_SECONDS  # a view that has fallen behind may take its time ...
    send(("ready", announcement))
    lowered = False
    while not view.failed and (data := _read_frame(from_parent)) is not None:
        items = pickle.loads(data)
        if items is None:
            send(("ending", None))
            break
        for item in items:
            if item[0] == "write":
                view.write(item[1], item[2], log_time_ns=item[3])
            else:
                view.write_many(item[1], log_time_ns=item[2])
        view.nudge()  # the run's process already waited its FLUSH_SECONDS
        if not lowered and view.batches:  # the viewer shows the run: from now on the run comes first
            lower_priority()
            lowered = True
    # ... but not more: from the end of the run (or the run's process gone), this process ends within the limit.
    watchdog = threading.Timer(CLOSE_LIMIT_SECONDS, os._exit, args=(0,))
    watchdog.daemon = True
    watchdog.start()
    view.close()
    send(("closed", view.batches))
    os._exit(0)  # the view is closed and the parent told; the interpreter's teardown would only cost CPU

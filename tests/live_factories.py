"""Views for a live view's process (``ProcessView(functools.partial(live_factories.NAME, ...), ...)``) in the tests.

The child unpickles the factory by reference, importing this module, so the tests put this directory on
its PYTHONPATH.
"""

from __future__ import annotations

import os
import threading
import time

from kamlog.views.live import LiveView, RerunLive


def rerun_to_file(path: str):
    """The live Rerun view, saving to an ``.rrd`` file instead of a viewer."""
    from kamlog.views.rerun_view import new_stream

    stream = new_stream("live")
    stream.save(path)
    return RerunLive(stream, "Rerun file"), None


class _Dies(LiveView):
    def start(self, scene) -> None:
        pass

    def send(self, scene, batch, log_times) -> None:
        os._exit(3)  # a crash that no Python handler sees


class _Hangs(LiveView):
    def start(self, scene) -> None:
        pass

    def send(self, scene, batch, log_times) -> None:
        time.sleep(3600)  # a viewer that takes the data and never answers


def dies():
    return _Dies("dying viewer"), None


def hangs():
    return _Hangs("hanging viewer"), None


def refuses():
    from kamlog.errors import KamlogError

    raise KamlogError("--view test: cannot reach a test viewer (connection refused)")


class _Niceness(LiveView):
    """Writes the niceness of the thread drawing each batch (after a first line: the view's start)."""

    def __init__(self, path: str) -> None:
        self.path = path
        super().__init__("niceness probe")

    def _line(self, what: str) -> None:
        with open(self.path, "a") as f:
            f.write(f"{what} {os.getpriority(os.PRIO_PROCESS, threading.get_native_id())}\n")

    def start(self, scene) -> None:
        self._line("start")

    def send(self, scene, batch, log_times) -> None:
        self._line("send")


def niceness(path: str):
    return _Niceness(path), None

"""`kamlog run --view foxglove:PORT` as the CLI runs it (the view in its own process): a connected
Foxglove WebSocket client gets the run's summary, the last message, before the server closes.

foxglove-sdk's server drops whatever is still queued for a client when it is stopped, so a view that
stops its server right after logging the summary loses it whenever the server's sender has not caught
up (a view process at niceness 10 on a busy machine: seen in 3 of 8 runs).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

import pytest
from test_views_live import FoxgloveClient, _free_port, watched_to_the_end

from kamlog.recording import iter_messages

# Every topic the live view serves: the more a client is sent in the run's last batch, the longer
# its queue is when the view stops the server.
TOPICS = {
    "/scene/object",
    "/scene/proposals",
    "/scene/chain",
    "/tf",
    "/poses/proposal",
    "/poses/chain",
    "/series",
    "/run/config",
    "/run/summary",
}


def test_a_client_of_the_clis_view_process_gets_the_summary_before_the_server_closes(tmp_path):
    pytest.importorskip("foxglove")
    port = _free_port()
    iterations = 2000
    out = tmp_path / "s.mcap"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    command = [sys.executable, "-m", "kamlog", "run", "--target", "banana", "--iterations", str(iterations)]
    command += ["--burn-in", "200", "--rng-seed", "5", "-q", "-o", str(out), "--view", f"foxglove:{port}"]
    client, _ = watched_to_the_end(command, env, port, TOPICS)
    shown = [s["iteration"] for s in client.decode("/series")]
    assert shown and shown[-1] == iterations - 1, shown[-3:]  # the last batch arrived
    # The summary arrived, once, with the recording's payload (JSON both ways).
    (recorded,) = [p for _, p, _ in iter_messages(out, ["/run/summary"])]
    received = client.decode("/run/summary")
    counts = {topic: len(messages) for topic, messages in sorted(client.received.items())}
    assert len(received) == 1, f"{len(received)} summaries reached the client; it got {counts}"
    assert received[0] == json.loads(json.dumps(recorded, default=lambda v: v.tolist()))


def test_a_client_that_connects_the_moment_the_server_listens_is_offered_every_topic(monkeypatch):
    """The view makes its channels before its server listens: foxglove-sdk cannot take a subscription
    to a channel made while the client is connected until a moment after advertising it (a quick
    client then got "Unknown channel ID" for /run/summary). Here a client connects from inside
    ``start_server``, before the view's constructor goes on: every topic must be advertised at once."""
    fg = pytest.importorskip("foxglove")
    from kamlog.views.live import FoxgloveLive

    start_server = fg.start_server
    offered: list[set[str]] = []

    def start_and_connect(**kwargs):
        server = start_server(**kwargs)
        try:
            client = FoxgloveClient(server.port, TOPICS, timeout=5)
        except TimeoutError:  # nothing (more) advertised: the channels come after the server
            offered.append(set())
        else:
            offered.append({c["topic"] for c in client.channels.values()})
            client.close()
        return server

    monkeypatch.setattr(fg, "start_server", start_and_connect)
    view = FoxgloveLive(port=0)
    view.close()
    assert len(offered) == 1 and offered[0] >= TOPICS, offered


class _PausedClient(FoxgloveClient):
    """A client that reads nothing until :attr:`resume` is set: the server's queue for it backs up."""

    def __init__(self, port: int, topics: set[str]) -> None:
        self.resume = threading.Event()
        super().__init__(port, topics)

    def _receive(self) -> None:
        self.resume.wait()
        super()._receive()


def test_stopping_the_server_first_delivers_what_a_slow_client_has_queued():
    """foxglove-sdk's ``stop()`` drops what a client's queue still holds; the view's ``stop`` waits
    (within its close bound) until each client that reads has everything. Here the client reads
    nothing until the view is stopping, with megabytes queued for it: the summary, logged last,
    arrives all the same."""
    pytest.importorskip("foxglove")
    from kamlog.views.live import FoxgloveLive

    view = FoxgloveLive(port=0)
    view.close_seconds = 120  # generous: the bound a loaded machine may need, not a timing check
    client = _PausedClient(view.server.port, {"/run/config", "/run/summary"})
    time.sleep(0.3)  # the subscription reaches the server
    padding = "x" * 20_000
    for i in range(1000):  # 20 MB: more than the sockets' buffers hold, so the server's queue is full
        view.adapter.run_payload("/run/config", {"config": {"i": i, "padding": padding}}, time.time_ns())
    view.adapter.run_payload("/run/summary", {"status": "completed"}, time.time_ns())
    stopping = threading.Thread(target=view.stop)
    stopping.start()
    time.sleep(0.5)  # stop() is under way (a stop that does not wait is over by now)
    client.resume.set()
    stopping.join(180)
    client.thread.join(60)  # the server closes the connection when it has stopped
    client.close()
    assert not stopping.is_alive() and not client.thread.is_alive()
    assert client.decode("/run/summary") == [{"status": "completed"}]


def test_the_servers_runtime_threads_are_found():
    """The wait before ``stop`` counts a client's queue as written only while no tokio worker of this
    process is runnable; it must find those workers by their names (tokio renamed them once)."""
    pytest.importorskip("foxglove")
    from kamlog.views.live import FoxgloveLive
    from kamlog.views.live.drain import runtime_threads

    view = FoxgloveLive(port=0)
    try:
        assert runtime_threads(), "no tokio worker thread found"
    finally:
        view.close()

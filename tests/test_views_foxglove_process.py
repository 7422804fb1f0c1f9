"""`kamlog run --view foxglove:PORT` as the CLI runs it (the view in its own process): a connected
Foxglove WebSocket client gets the run's summary, the last message, before the server closes.

foxglove-sdk's server drops whatever is still queued for a client when it is stopped, so a view that
stops its server right after logging the summary loses it whenever the server's sender has not caught
up (a view process at niceness 10 on a busy machine: seen in 3 of 8 runs).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_views_live import FoxgloveClient, _children, _free_port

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


def _held_until_subscribed(watched: subprocess.Popen, port: int, deadline: float) -> FoxgloveClient:
    """Hold the run (SIGSTOP) from when its view process exists until a client has subscribed."""
    while not _children(watched.pid):  # the view's process
        assert watched.poll() is None, "the run ended before its view started: " + watched.stderr.read()
        assert time.monotonic() < deadline, "no view process"
        time.sleep(0.005)
    os.kill(watched.pid, signal.SIGSTOP)
    try:
        stopped = time.monotonic()
        while True:  # the view's process listens
            assert time.monotonic() < deadline, "the view process never listened"
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.05)
            if time.monotonic() - stopped > 10:  # held before it handed its view the factory: a moment more
                os.kill(watched.pid, signal.SIGCONT)
                time.sleep(0.02)
                os.kill(watched.pid, signal.SIGSTOP)
                stopped = time.monotonic()
        # generous: the view's process runs at niceness 10 and yields to every other process here
        client = FoxgloveClient(port, TOPICS, timeout=180)
        time.sleep(0.3)  # the subscription reaches the server before the run goes on
        return client
    finally:
        os.kill(watched.pid, signal.SIGCONT)


def test_a_client_of_the_clis_view_process_gets_the_summary_before_the_server_closes(tmp_path):
    pytest.importorskip("foxglove")
    port = _free_port()
    iterations = 2000
    out = tmp_path / "s.mcap"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    command = [sys.executable, "-m", "kamlog", "run", "--target", "banana", "--iterations", str(iterations)]
    command += ["--burn-in", "200", "--rng-seed", "5", "-q", "-o", str(out), "--view", f"foxglove:{port}"]
    watched = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    client = None
    try:
        client = _held_until_subscribed(watched, port, time.monotonic() + 180)
        _, err = watched.communicate(timeout=300)
        client.thread.join(120)  # the server closes the connection when the view has shown the end
    finally:
        if watched.poll() is None:
            watched.kill()
        if client is not None:
            client.close()
    assert watched.returncode == 0, err
    assert not client.thread.is_alive(), "the view's server never closed the connection"
    shown = [s["iteration"] for s in client.decode("/series")]
    assert shown and shown[-1] == iterations - 1, shown[-3:]  # the last batch arrived
    # The summary arrived, once, with the recording's payload (JSON both ways).
    (recorded,) = [p for _, p, _ in iter_messages(out, ["/run/summary"])]
    received = client.decode("/run/summary")
    counts = {topic: len(messages) for topic, messages in sorted(client.received.items())}
    assert len(received) == 1, f"{len(received)} summaries reached the client; it got {counts}"
    assert received[0] == json.loads(json.dumps(recorded, default=lambda v: v.tolist()))

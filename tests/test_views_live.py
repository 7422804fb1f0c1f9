"""`kamlog run --view`: live Rerun and Foxglove views without a GUI, and a viewer that goes away mid-run.

- live Rerun into an in-memory recording stream, read back: the same entities and row counts as
  `kamlog replay` of the same run, and the same values;
- live Foxglove with a WebSocket client (loopback only) that subscribes and receives the scene and
  series channels, decoded with the schemas the server advertises;
- a real headless Rerun gRPC server (`rerun --serve-grpc`) killed mid-run: the run completes, its
  recording has the payloads of a run without a view, and stderr has one warning line.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.recording import iter_messages
from kamlog.runner import run

TIMING_FIELDS = {"eval_seconds", "wall_seconds", "started_at"}
CONFIG = RunConfig(object="plate", iterations=400, burn_in=80, rng_seed=4, initial_history_size=300)


def _rows(rrd_bytes_or_path) -> dict[str, int]:
    """Rows per entity of an .rrd (static chunks count their rows too)."""
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for chunk in RrdReader(str(rrd_bytes_or_path)).stream().collect().stream():
        out[chunk.entity_path] = out.get(chunk.entity_path, 0) + chunk.to_record_batch().num_rows
    return {e: n for e, n in out.items() if not e.startswith("/__")}


def _column(path, entity: str, column: str) -> list:
    import pyarrow as pa
    from rerun.chunk import RrdReader

    batches = [c.to_record_batch() for c in RrdReader(str(path)).stream().collect().stream() if c.entity_path == entity]
    table = pa.Table.from_batches([b for b in batches if "iteration" in b.schema.names]).sort_by("iteration")
    return table.column(column).to_pylist()


def test_live_rerun_sends_the_replays_entities_and_rows(tmp_path):
    from kamlog.analysis.replay import replay
    from kamlog.views.live import RerunLive
    from kamlog.views.rerun_view import new_stream

    stream = new_stream("live")
    memory = stream.binary_stream()
    view = RerunLive(stream)
    result = run(CONFIG, tmp_path / "live.mcap", view=view)
    assert result.status == "completed" and not view.failed
    assert view.batches >= 1
    live = tmp_path / "live.rrd"
    live.write_bytes(memory.read(flush=True))
    replayed = replay(result.path, tmp_path / "replay.rrd")
    rows = _rows(live)
    assert rows == _rows(replayed)
    assert rows["/sampler/proposal"] == rows["/sim/evaluation/hand/fingers"] == CONFIG.iterations
    for entity, column in [
        ("/sampler/proposal", "Points3D:positions"),
        ("/sim/evaluation/feasible_count", "Scalars:scalars"),
        ("/sampler/acceptance/rate", "Scalars:scalars"),
        ("/sim/contacts/points", "Points3D:positions"),
        ("/sim/evaluation/hand", "Transform3D:translation"),
    ]:
        a, b = _column(live, entity, column), _column(replayed, entity, column)
        assert len(a) == len(b) == CONFIG.iterations
        a, b = [np.asarray(x or [], float).reshape(-1) for x in a], [np.asarray(x or [], float).reshape(-1) for x in b]
        assert [len(x) for x in a] == [len(x) for x in b], entity
        np.testing.assert_allclose(np.concatenate(a), np.concatenate(b), err_msg=entity)


def _in_child(monkeypatch, factory: str, *args, what: str = "test viewer", close_seconds: float | None = None):
    """A live view in its own process made by ``tests/live_factories.py`` (pickled by reference)."""
    import functools

    import live_factories

    from kamlog.views.live import ProcessView

    here = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p))
    view = ProcessView(functools.partial(getattr(live_factories, factory), *args), what)
    if close_seconds is not None:
        view.close_seconds = close_seconds
    return view


def test_live_rerun_in_its_own_process_sends_the_replays_rows(tmp_path, monkeypatch):
    from kamlog.analysis.replay import replay

    live = tmp_path / "live.rrd"
    view = _in_child(monkeypatch, "rerun_to_file", str(live))
    result = run(CONFIG, tmp_path / "live.mcap", view=view)
    assert view.join(30) and not view.failed and view.batches >= 1
    assert result.status == "completed"
    replayed = replay(result.path, tmp_path / "replay.rrd")
    assert _rows(live) == _rows(replayed)
    a = _column(live, "/sampler/proposal", "Points3D:positions")
    b = _column(replayed, "/sampler/proposal", "Points3D:positions")
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float))


@pytest.mark.parametrize(
    ("factory", "close_seconds", "trace"),
    [
        ("dies", 60.0, "live view: test viewer stopped (its process ended with exit code 3)"),
        ("refuses", 60.0, "live view: --view test: cannot reach a test viewer (connection refused)"),
    ],
)
def test_a_view_process_that_dies_or_cannot_start_is_one_warning(
    tmp_path, monkeypatch, capsys, factory, close_seconds, trace
):
    config = RunConfig(target="banana", iterations=4000, burn_in=200, rng_seed=3, initial_history_size=200)
    # close_seconds: long enough for a dying child to die under load.
    view = _in_child(monkeypatch, factory, close_seconds=close_seconds)
    assert view.ready(60) == (factory != "refuses")  # the child has started, so it fails as designed
    watched = run(config, tmp_path / "w.mcap", view=view)
    plain = run(config, tmp_path / "p.mcap")
    assert watched.status == plain.status == "completed" and view.failed
    assert capsys.readouterr().err.strip().splitlines() == [
        f"kamlog: warning: {trace}; the run goes on, the recording is unaffected"
    ]
    assert _payloads(tmp_path / "w.mcap") == _payloads(tmp_path / "p.mcap")
    view.join(5)
    assert view._process.poll() is not None  # the child has ended


def test_a_view_process_still_drawing_at_the_end_is_one_note_and_left_to_finish(tmp_path, monkeypatch, capsys):
    config = RunConfig(target="banana", iterations=4000, burn_in=200, rng_seed=3, initial_history_size=200)
    view = _in_child(monkeypatch, "hangs", close_seconds=0.5)
    assert view.ready(60)
    try:
        watched = run(config, tmp_path / "w.mcap", view=view)
        plain = run(config, tmp_path / "p.mcap")
        assert watched.status == plain.status == "completed" and not view.failed
        assert capsys.readouterr().err.strip().splitlines() == [
            "kamlog: note: live view: test viewer is still drawing the end of the run; it finishes on its own "
            "(within 60 s)"
        ]
        assert _payloads(tmp_path / "w.mcap") == _payloads(tmp_path / "p.mcap")
        assert view._process.poll() is None  # not killed: left to finish (this one never will; its watchdog ends it)
    finally:
        view._process.kill()


def _payloads(path):
    return [(t, {k: v for k, v in p.items() if k not in TIMING_FIELDS}) for t, p, _ in iter_messages(path)]


class FoxgloveClient:
    """A minimal Foxglove WebSocket client: subscribes to topics, collects binary message frames."""

    def __init__(self, port: int, topics: set[str], timeout: float = 10) -> None:
        from websockets.sync.client import connect

        self._connection = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=timeout)
        self.ws = self._connection.__enter__()
        self.channels: dict[int, dict] = {}
        self.received: dict[str, list[bytes]] = {}
        deadline = time.monotonic() + timeout
        while not topics <= {c["topic"] for c in self.channels.values()}:
            assert time.monotonic() < deadline, "the server did not advertise the topics"
            message = self.ws.recv(timeout=timeout)
            if isinstance(message, str):
                op = json.loads(message)
                if op["op"] == "advertise":
                    self.channels.update({c["id"]: c for c in op["channels"]})
        self.by_subscription = {}
        subscriptions = []
        for k, channel in enumerate(c for c in self.channels.values() if c["topic"] in topics):
            self.by_subscription[k + 1] = channel
            subscriptions.append({"id": k + 1, "channelId": channel["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._receive, daemon=True)
        self.thread.start()

    def _receive(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self.stop.is_set():
            try:
                message = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(message, bytes) and message[0] == 0x01:  # MessageData: op, subscription id, log time, payload
                subscription, _ = struct.unpack_from("<IQ", message, 1)
                topic = self.by_subscription[subscription]["topic"]
                self.received.setdefault(topic, []).append(message[13:])

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self._connection.__exit__(None, None, None)

    def decode(self, topic: str) -> list:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        channel = next(c for c in self.channels.values() if c["topic"] == topic)
        if channel["encoding"] == "json":
            return [json.loads(data) for data in self.received.get(topic, [])]
        assert channel["encoding"] == "protobuf"
        files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for proto in files.file:
            pool.Add(proto)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))
        return [cls.FromString(data) for data in self.received.get(topic, [])]


def test_live_foxglove_serves_the_scene_and_series_to_a_websocket_client(tmp_path):
    pytest.importorskip("foxglove")
    from kamlog.views.live import FoxgloveLive

    view = FoxgloveLive(port=0)  # loopback, a free port
    topics = {"/scene/object", "/scene/hand", "/scene/proposals", "/scene/contacts", "/tf", "/series", "/run/config"}
    client = FoxgloveClient(view.server.port, topics)
    try:
        time.sleep(0.3)  # the subscription reaches the server before the run sends
        result = run(CONFIG, tmp_path / "fox.mcap", view=view)
        deadline = time.monotonic() + 5
        while len(client.received.get("/series", [])) < CONFIG.iterations and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        client.close()
    assert result.status == "completed" and not view.failed
    assert topics <= set(client.received)
    series = client.decode("/series")
    assert [s["iteration"] for s in series] == list(range(CONFIG.iterations))
    temperatures = [p["temperature"] for p in (p for t, p, _ in iter_messages(result.path, ["/sampler/temperature"]))]
    np.testing.assert_allclose([s["temperature"] for s in series], temperatures)
    hands = client.decode("/scene/hand")
    # The hand of each batch's latest iteration (a live viewer shows no more); proposals in full.
    assert 1 <= len(hands) < CONFIG.iterations and {h.entities[0].frame_id for h in hands} == {"hand"}
    proposals = client.decode("/scene/proposals")
    assert [p.entities[0].id for p in proposals] == [f"proposal/{j}" for j in range(CONFIG.iterations)]
    (obj, *_) = client.decode("/scene/object")
    assert {e.id for e in obj.entities} == {"object", "rim_points"}
    model = next(p for _, p, _ in iter_messages(result.path, ["/object/model"]))
    assert len(obj.entities[[e.id for e in obj.entities].index("object")].triangles[0].points) == len(model["vertices"])
    assert client.decode("/run/config")[0]["config"]["rng_seed"] == CONFIG.rng_seed


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rerun_binary() -> Path:
    try:
        import rerun_cli
    except ImportError:
        pytest.skip("the rerun CLI is not installed")
    binary = Path(rerun_cli.__file__).with_name("rerun")
    if not binary.exists():
        pytest.skip("the rerun CLI is not installed")
    return binary


def _connected_to(port: int) -> bool:
    """Whether an established TCP connection to 127.0.0.1:``port`` exists (Linux: /proc/net/tcp)."""
    established = "01"
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            _, _local, remote, state, *_ = line.split()
            if state == established and int(remote.rsplit(":", 1)[1], 16) == port:
                return True
    return False


def test_a_viewer_killed_mid_run_leaves_the_recording_of_a_run_without_view(tmp_path):
    port = _free_port()
    server = subprocess.Popen(
        [str(_rerun_binary()), "--serve-grpc", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    base = [
        sys.executable,
        "-m",
        "kamlog",
        "run",
        "--object",
        "plate",
        "--iterations",
        "12000",
        "--burn-in",
        "500",
        "--rng-seed",
        "7",
        "-q",
    ]
    watched = None
    try:
        deadline = time.monotonic() + 20
        while True:  # the server is up when it accepts a connection
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "rerun --serve-grpc did not start"
                time.sleep(0.1)
        watched = subprocess.Popen(
            [*base, "-o", str(tmp_path / "watched.mcap"), "--view", f"rerun+http://127.0.0.1:{port}/proxy"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        # Kill the viewer while the run samples, once the view has connected to it (a viewer gone before
        # that only times the connection out, in 5 s: not the case under test) and data has flowed. The
        # view's process runs at niceness 10: on a loaded machine it may take many seconds to connect.
        deadline = time.monotonic() + 180
        while not _connected_to(port):
            assert watched.poll() is None, "the run ended before its view connected: " + watched.stderr.read()
            assert time.monotonic() < deadline, "the view never connected to the viewer"
            time.sleep(0.02)
        while not (tmp_path / "watched.mcap").exists() or (tmp_path / "watched.mcap").stat().st_size < 3_000_000:
            assert watched.poll() is None, watched.stderr.read()
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert _connected_to(port), "the view's connection ended before the viewer was killed"
        server.kill()
        out, err = watched.communicate(timeout=300)
    finally:
        server.kill()
        server.wait()
        if watched is not None and watched.poll() is None:
            watched.kill()
            watched.wait()
    plain = subprocess.run(
        [*base, "-o", str(tmp_path / "plain.mcap")], capture_output=True, text=True, env=env, timeout=120
    )
    assert watched.returncode == 0 and plain.returncode == 0, err
    assert "status completed: 12000/12000" in out
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("kamlog: warning: live view: Rerun viewer at rerun+http://"), err
    assert "the run goes on" in lines[0]
    assert _payloads(tmp_path / "watched.mcap") == _payloads(tmp_path / "plain.mcap")


def test_view_specs_are_checked_and_a_missing_sdk_is_one_line(tmp_path, monkeypatch):
    runner = CliRunner()
    args = ["run", "--target", "banana", "--iterations", "20", "--burn-in", "5", "-q"]
    result = runner.invoke(app, [*args, "-o", str(tmp_path / "a.mcap"), "--view", "vlc"])
    assert result.exit_code == 2
    assert (
        result.stderr.strip()
        == "kamlog: error: --view vlc: choose rerun, rerun+http://HOST:PORT/proxy, foxglove or foxglove:PORT"
    )
    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if foxglove-sdk were not installed
    result = runner.invoke(app, [*args, "-o", str(tmp_path / "b.mcap"), "--view", "foxglove"])
    assert result.exit_code == 2
    assert (
        result.stderr.strip()
        == "kamlog: error: foxglove-sdk is not installed; install it with: pip install 'kamlog[foxglove]'"
    )
    assert not list(tmp_path.iterdir())  # nothing recorded
    # ... and a run without --view does not need it.
    result = runner.invoke(app, [*args, "-o", str(tmp_path / "c.mcap")])
    assert result.exit_code == 0 and (tmp_path / "c.mcap").exists()


def test_a_failing_view_is_one_warning_and_changes_nothing(tmp_path, capsys):
    from kamlog.views.live import LiveView

    class Broken(LiveView):
        def start(self, scene):
            pass

        def send(self, scene, batch, log_times):
            raise ConnectionResetError("peer went away")

    config = RunConfig(target="banana", iterations=3000, burn_in=200, rng_seed=3, initial_history_size=200)
    view = Broken("test viewer")
    watched = run(config, tmp_path / "w.mcap", view=view)
    plain = run(config, tmp_path / "p.mcap")
    assert watched.status == plain.status == "completed" and view.failed
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "kamlog: warning: live view: test viewer stopped (peer went away); the run goes on, the recording is unaffected"
    ]
    assert _payloads(tmp_path / "w.mcap") == _payloads(tmp_path / "p.mcap")


def test_ctrl_c_with_a_live_view_finishes_the_recording(tmp_path):
    pytest.importorskip("foxglove")
    from kamlog.recording import read

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    out = tmp_path / "i.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "kamlog",
            "run",
            "--iterations",
            "20000",
            "--rng-seed",
            "2",
            "-q",
            "-o",
            str(out),
            "--view",
            f"foxglove:{_free_port()}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 60
    while not out.exists() or out.stat().st_size < 100_000:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "status interrupted" in stdout
    recording = read(out)
    assert not recording.truncated and recording["/run/summary"]["status"].to_list() == ["interrupted"]
    done = recording["/run/summary"]["iterations_completed"][0]
    assert 0 < done < 20000 and len(recording["/sampler/proposal"]) == done
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("kamlog: live view: Foxglove WebSocket server at ws://127.0.0.1:"), (
        stderr
    )


def test_a_foxglove_port_in_use_is_one_error_line_before_the_run(tmp_path):
    pytest.importorskip("foxglove")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        args = ["run", "--target", "banana", "--iterations", "3000", "--burn-in", "50", "-q"]
        result = CliRunner().invoke(app, [*args, "-o", str(tmp_path / "f.mcap"), "--view", f"foxglove:{port}"])
    assert result.exit_code == 2
    assert result.stderr.strip() == (
        f"kamlog: error: --view foxglove:{port}: cannot listen on 127.0.0.1:{port} (Address already in use)"
    )
    assert not list(tmp_path.iterdir())  # nothing recorded


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def held_until_subscribed(watched: subprocess.Popen, port: int, deadline: float, topics: set[str]) -> FoxgloveClient:
    """Hold the run (SIGSTOP) from when its view process exists until a client has subscribed to
    ``topics``, so that the run cannot end before; the client (test_views_foxglove_process.py too)."""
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
        client = FoxgloveClient(port, topics, timeout=180)
        time.sleep(0.3)  # the subscription reaches the server before the run goes on
        return client
    finally:
        os.kill(watched.pid, signal.SIGCONT)


def watched_to_the_end(command: list[str], env: dict, port: int, topics: set[str]) -> tuple[FoxgloveClient, str]:
    """Start ``command`` (a ``kamlog run --view foxglove:PORT``), subscribe a client to ``topics`` while
    the run is held, let it finish; its client (closed, its messages kept) and the run's stderr."""
    watched = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    client = None
    try:
        client = held_until_subscribed(watched, port, time.monotonic() + 180, topics)
        _, err = watched.communicate(timeout=300)
        client.thread.join(120)  # the server closes the connection when the view has shown the end
    finally:
        if watched.poll() is None:
            watched.kill()
        if client is not None:
            client.close()
    assert watched.returncode == 0, err
    assert not client.thread.is_alive(), "the view's server never closed the connection"
    return client, err


def test_the_default_view_process_of_the_cli_shows_a_client_the_run_to_its_end(tmp_path):
    """``kamlog run --view foxglove:PORT`` (the view in its own process, as the CLI starts it by default):
    a WebSocket client gets the iterations with the recording's values, up to the last one (the
    child's final flush). The run is held (SIGSTOP) from when its view process
    exists until the client has subscribed, so that it cannot end before."""
    pytest.importorskip("foxglove")
    port = _free_port()
    iterations = 3000
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    command = [sys.executable, "-m", "kamlog", "run", "--target", "banana", "--iterations", str(iterations)]
    command += ["--burn-in", "200", "--rng-seed", "3", "-q", "-o", str(tmp_path / "w.mcap")]
    command += ["--view", f"foxglove:{port}"]
    client, err = watched_to_the_end(command, env, port, {"/series", "/run/summary"})
    lines = err.strip().splitlines()
    assert lines[0] == (
        f"kamlog: live view: Foxglove WebSocket server at ws://127.0.0.1:{port} "
        "(in Foxglove: Open connection → Foxglove WebSocket)"
    )
    # A view process that has fallen behind (niced, on a busy machine) finishes on its own: one note.
    notes = [line for line in lines[1:] if line.endswith("it finishes on its own (within 60 s)")]
    assert lines[1:] == notes and len(notes) <= 1, lines
    series = client.decode("/series")
    shown = [s["iteration"] for s in series]
    assert shown and shown[-1] == iterations - 1, shown[-3:]  # the last iteration: the final flush
    assert shown == sorted(set(shown)), shown
    temperatures = [p["temperature"] for _, p, _ in iter_messages(tmp_path / "w.mcap", ["/sampler/temperature"])]
    np.testing.assert_allclose([s["temperature"] for s in series], [temperatures[j] for j in shown])
    # The run's summary is sent last, by the same final flush; it is not checked here: on a loaded
    # machine the view process's server (niceness 10) can stop before it has sent it (seen in 3 of 8
    # runs, also with a 0.5 s grace before stopping), and foxglove-sdk has no call that waits for a
    # client's queue to empty.


def test_the_ended_view_process_is_reaped_without_a_join(tmp_path, monkeypatch):
    """After ``close`` the child ends on its own; the run's process collects its exit in the background,
    so the child does not stay a zombie (``Z`` in ``/proc/<pid>/stat``) for the rest of the run. This
    test never waits for the child itself."""
    view = _in_child(monkeypatch, "rerun_to_file", str(tmp_path / "live.rrd"))
    assert view.ready(60) and not view.failed
    pid = view._process.pid
    view.close()
    stat = Path(f"/proc/{pid}/stat")
    state = None
    deadline = time.monotonic() + 60
    while stat.exists() and time.monotonic() < deadline:
        with contextlib.suppress(FileNotFoundError):
            state = stat.read_text().rsplit(")", 1)[1].split()[0]
        time.sleep(0.05)
    assert not stat.exists(), f"the view process {pid} is still there in state {state} a minute after close"
    assert not view.failed


def test_a_view_process_that_cannot_start_drew_no_batches(monkeypatch, capsys):
    """The child's view refused to start: ``ready`` says so, ``close`` waits for nothing, and the view
    drew 0 batches (the count the child reports when it closes; it never did)."""
    view = _in_child(monkeypatch, "refuses")
    assert not view.ready(60) and view.failed
    view.close()
    assert view.join(30) is False and view.batches == 0
    assert capsys.readouterr().err.count("\n") == 1

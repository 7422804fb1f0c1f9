"""`kamlog replay RUN --serve`: it serves until Ctrl-C, and a client that connects receives the recording."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from grasp_like import write_grasp_like
from test_replay import Rrd

from kamlog.analysis.replay import replay
from kamlog.errors import KamlogError

REPO = Path(__file__).resolve().parents[1]
# What rerun download writes is a stream, without an .rrd file's footer: RrdReader says so and reads it.
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")
ITERATIONS = 40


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


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
        return True
    except OSError:
        return False


def _receive(url: str, folder: Path) -> Rrd:
    """Connect to ``url`` as a client (``rerun download``) until the whole run has arrived."""
    client = subprocess.Popen(
        [str(_rerun_binary()), "download", url, "-o", str(folder)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    received = folder / "output.rrd"  # the name rerun download gives a stream
    deadline = time.monotonic() + 120  # a guard against a hang, not a timing claim
    try:
        while True:
            time.sleep(0.5)
            try:
                rrd = Rrd(received)
                if rrd.temporal("/sampler/proposal").num_rows == ITERATIONS:
                    return rrd
            except (OSError, KeyError, ValueError):
                pass  # nothing, or only part of it, has arrived yet
            assert client.poll() is None, "the client ended without the recording"
            assert time.monotonic() < deadline, "the client never received the whole recording"
    finally:
        client.kill()
        client.wait()


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    return write_grasp_like(tmp_path_factory.mktemp("serve") / "run.mcap", iterations=ITERATIONS, burn_in=10, seed=3)


def test_the_cli_serves_the_recording_until_ctrl_c(run_path, tmp_path):
    port, web_port = _free_port(), _free_port()
    command = ["replay", str(run_path), "--serve", "--no-browser", "--port", str(port), "--web-port", str(web_port)]
    server = subprocess.Popen(
        [sys.executable, "-m", "kamlog", *command],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        assert server.stderr is not None
        line = server.stderr.readline()  # printed once the server is up
        assert line.startswith(f"serving {run_path} at rerun+http://127.0.0.1:{port}/proxy, web viewer http://"), line
        time.sleep(5)  # the server must still be up after replay() returned (it once stopped here)
        rrd = _receive(f"rerun+http://127.0.0.1:{port}/proxy", tmp_path)
        assert {"/object/model/mesh", "/sim/evaluation/hand", "/sampler/acceptance/chain"} <= rrd.entities()
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as page:
            assert b"<html" in page.read().lower()
        assert server.poll() is None, "it stopped serving on its own"
        server.send_signal(signal.SIGINT)
        _, err = server.communicate(timeout=60)
        assert server.returncode == 0, err
        assert not _listening(port)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()


def test_a_kept_server_serves_and_a_closed_one_stops(run_path, tmp_path):
    port, web_port = _free_port(), _free_port()
    served = replay(run_path, serve=True, port=port, web_port=web_port, open_browser=False)
    try:
        assert served.url == f"rerun+http://127.0.0.1:{port}/proxy"
        assert served.web_url.startswith(f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp")
        assert _receive(served.url, tmp_path).temporal("/sim/evaluation/log_density").num_rows == ITERATIONS
    finally:
        served.close()
    assert not _listening(port)


def test_taken_ports_are_one_line_before_anything_is_read(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        missing = tmp_path / "missing.mcap"  # not read: the port is checked first
        with pytest.raises(KamlogError, match=rf"^replay --serve --port: cannot listen on 127.0.0.1:{port} \("):
            replay(missing, serve=True, port=port, web_port=_free_port(), open_browser=False)
        with pytest.raises(KamlogError, match=rf"^replay --serve --web-port: cannot listen on 127.0.0.1:{port} \("):
            replay(missing, serve=True, port=_free_port(), web_port=port, open_browser=False)
    with pytest.raises(KamlogError, match=r"^replay --serve: --port and --web-port are both 9000; choose two ports$"):
        replay(missing, serve=True, port=9000, web_port=9000)

"""A grid on a real two-node Ray cluster on this machine: no shared file system, a lost node, a killed driver.

The cluster is two ``ray start`` processes (a head without the tasks' resource, a worker node that
offers it) with their own temp folders, in a private network namespace that has only a loopback
interface (so nothing listens beyond this machine, and no port clashes with another Ray here). The
worker node also gets a private mount namespace in which the driver's folder is hidden under an
empty tmpfs: like a machine without a shared file system, it can neither read the driver's inputs
nor write into its output folder. The drivers are ``python -c`` processes in the same network
namespace (the test process stays outside it).

Scenario: a local-executor run of the grid is the reference. Then on the cluster: a first driver is
killed once a few recordings are home; a second one resumes; while a task runs on the worker node,
that node is lost (every process of it killed at once: its raylet and its workers, so that no
orphaned attempt can finish there) and a new worker node started; the grid completes. Judged: every
task once, no ``.partial`` file, recordings equal in payloads to the local run's (byte for byte but
for the timing fields), and each task that was running on the lost node (its scratch folder, looked
for right after the kill) finished on the new node, whose id a monitor driver records from
``ray.nodes()`` when it registers; the slow task in two attempts, one on each node. With Ray's
retries off the lost tasks fail, and so does this test.

Nothing waits a fixed time: a node counts as started when ``ray.nodes()`` lists it alive (generous
deadlines, for a loaded machine), and the first driver's attempts as ended when no Ray worker here
runs a grid task (a worker's process title is ``ray::<task name>``).

Needs Linux user and network namespaces (``unshare``/``nsenter`` from util-linux); skipped where they
are not available.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from kamlog.analysis.executors import execute, output_state
from kamlog.analysis.tasks import PARTIAL_SUFFIX

# Also slow: it starts three Ray nodes and a monitor, and takes ~2 min on 2 cores at a load of 5-10;
# the fast suite that gates a landing leaves it to `pytest -m slow`.
pytestmark = [pytest.mark.ray, pytest.mark.slow]

RESOURCE = "kamlog_test_worker"
SLOW = "slow/gaussian/seed0"

# The grid, defined once for the test and the drivers: the paper's protocol on the analytic target at
# 1/100 of its iterations, plus one independent 12000-iteration run (a few seconds, a 3 MB recording)
# that is surely still running when the test kills the node it runs on.
GRID = """
from kamlog.analysis.tasks import Task
from kamlog.analysis.experiments import protocol
from kamlog.config import RunConfig

def grid(out):
    base = RunConfig(target="gaussian", kernel_width=1.0)
    slow = Task("slow/gaussian/seed0", out / "slow.mcap", base.replace(iterations=12000, burn_in=100, rng_seed=7))
    return protocol("all", out=out, base=base, iterations_scale=0.01) + [slow]
"""
TIMING_FIELDS = {"eval_seconds", "wall_seconds", "started_at"}
REPO = Path(__file__).resolve().parent.parent

# Sets the loopback interface up (SIOCGIFFLAGS, SIOCSIFFLAGS | IFF_UP) without needing `ip`, then
# holds the namespaces open until its stdin closes (when the test ends, however it ends).
HOLDER = """
import fcntl, socket, struct, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
flags = struct.unpack("16sH14s", fcntl.ioctl(s, 0x8913, struct.pack("16sH14s", b"lo", 0, b"")))[1]
fcntl.ioctl(s, 0x8914, struct.pack("16sH14s", b"lo", flags | 1, b""))
print("ready", flush=True)
sys.stdin.read()
"""

# A driver that asks Ray for its nodes every 0.2 s (every node the cluster has known: id, alive, the
# object store socket, which lies in the node's temp folder) and keeps the answer in a file, until its
# stdin closes: the test sees a node register, and its id, without a Ray connection of its own.
MONITOR = """
import json, os, sys, threading
import ray

ray.init(address=sys.argv[1], log_to_driver=False)
out = sys.argv[2]
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
while not done.is_set():
    nodes = [[n["NodeID"], n["Alive"], n["ObjectStoreSocketName"]] for n in ray.nodes()]
    with open(out + ".new", "w") as f:
        json.dump(nodes, f)
    os.replace(out + ".new", out)
    done.wait(0.2)
"""

DRIVER = (
    GRID
    + """
import dataclasses, json, os, sys
from pathlib import Path
import ray
from kamlog.analysis.executors import execute

out, address, report, resource = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
ray.init(address=address, log_to_driver=False)

@ray.remote(num_cpus=1, resources={resource: 1})
def probe(folder):
    return os.getcwd(), os.path.isdir(folder) and sorted(os.listdir(folder)), ray.get_runtime_context().get_node_id()

seen = ray.get(probe.remote(str(out.parent)))
result = execute(grid(out), executor="ray", ray_resources={resource: 1})
with open(report, "w") as f:
    json.dump({
        "driver": [os.getcwd(), ray.get_runtime_context().get_node_id()],
        "worker": seen,
        "outcomes": [dict(dataclasses.asdict(o), path=str(o.path)) for o in result.outcomes],
        # every node the cluster has known, dead ones too; the object store socket lies in the node's temp folder
        "nodes": [[n["NodeID"], n["Alive"], n["ObjectStoreSocketName"]] for n in ray.nodes()],
    }, f)
"""
)


def payloads(path: Path) -> list[tuple[str, bytes | dict]]:
    """Each message's topic and data, read by the mcap library: the raw bytes, or the decoded payload
    without its timing fields where it has some."""
    out = []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            decoded = json.loads(message.data)
            if TIMING_FIELDS & decoded.keys():
                out.append((channel.topic, {k: v for k, v in decoded.items() if k not in TIMING_FIELDS}))
            else:
                out.append((channel.topic, message.data))
    return out


class Cluster:
    """Ray nodes and drivers in a private loopback-only network namespace; everything in it is
    killed by :meth:`close` (by process id: the processes whose network namespace it is)."""

    def __init__(self, root: Path, hidden: Path) -> None:
        self.root, self.hidden = root, hidden
        self.env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
        # A node is declared dead after 10 failed checks 1 s apart (default: 30 s of silence). A killed
        # node refuses each check at once, so it is dead within ~10 s; a node that is alive but slow to
        # answer on a loaded machine has 3 s for each answer and must miss ten in a row.
        self.env.update(
            RAY_health_check_period_ms="1000",
            RAY_health_check_timeout_ms="3000",
            RAY_health_check_failure_threshold="10",
            RAY_health_check_initial_delay_ms="1000",
        )
        self.started: dict[Path, subprocess.Popen] = {}  # temp folder -> its `ray start --block`
        self.monitor: subprocess.Popen | None = None
        self.nodes_file = root / "nodes.json"
        self.holder = subprocess.Popen(
            ["unshare", "--user", "--map-root-user", "--net", sys.executable, "-c", HOLDER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        if self.holder.stdout.readline().strip() != "ready":
            self.holder.kill()
            pytest.skip("needs Linux user and network namespaces (unshare --user --net) for a loopback-only cluster")
        self.netns = os.stat(f"/proc/{self.holder.pid}/ns/net").st_ino
        self.port = 6379  # the namespace is private: no other Ray can hold it
        hidden.mkdir(parents=True, exist_ok=True)
        probe = subprocess.run(self.inside("true", mount_hidden=True), capture_output=True, text=True)
        if probe.returncode != 0:
            self.close()
            pytest.skip(f"cannot enter the namespaces or mount a tmpfs there: {probe.stderr.strip()}")

    def inside(self, *command: str, mount_hidden: bool = False) -> list[str]:
        enter = ["nsenter", f"--target={self.holder.pid}", "--user", "--net", "--preserve-credentials"]
        if mount_hidden:  # a private mount namespace where the driver's folder is an empty tmpfs
            enter += [
                "unshare",
                "--mount",
                "sh",
                "-c",
                'mount -t tmpfs kamlog-hidden "$0" && exec "$@"',
                str(self.hidden),
            ]
        return enter + list(command)

    def start_node(self, name: str, *args: str, mount_hidden: bool = False) -> Path:
        """Start ``ray start --block`` (it stays the parent of the node's processes); returns its temp folder."""
        folder = self.root / name
        (folder / "cwd").mkdir(parents=True)
        log = open(folder / "log", "w")  # noqa: SIM115 (the node's log stays open while it runs)
        command = ["ray", "start", "--block", "--temp-dir", str(folder / "t"), "--disable-usage-stats", *args]
        self.started[folder / "t"] = subprocess.Popen(
            self.inside(*command, mount_hidden=mount_hidden),
            cwd=folder / "cwd",
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        return folder / "t"

    def _running(self, temp_dir: Path) -> None:
        """Fail at once, with its log, when a node's ``ray start --block`` has ended (it gave up)."""
        if self.started[temp_dir].poll() is not None:
            log = (temp_dir.parent / "log").read_text()
            raise AssertionError(f"ray start of {temp_dir.parent.name} ended: {log[-3000:]}")

    def wait_started(self, temp_dir: Path) -> None:
        log = temp_dir.parent / "log"

        def started() -> bool:
            self._running(temp_dir)
            return "Ray runtime started" in log.read_text()

        # generous: a node starts in seconds on an idle machine, in minutes on a loaded one
        wait_until(started, f"ray node {temp_dir.parent.name} to start", timeout=600, every=0.2)

    def nodes(self) -> dict[str, tuple[bool, str]]:
        """``{node id: (alive, object store socket)}`` as the monitor last saw them ({} before its first look)."""
        try:
            return {node: (alive, socket) for node, alive, socket in json.loads(self.nodes_file.read_text())}
        except (OSError, ValueError):
            return {}

    def wait_registered(self, temp_dir: Path) -> str:
        """Wait until the node of ``temp_dir`` is alive in ``ray.nodes()``; its node id."""

        def registered() -> str | None:
            self._running(temp_dir)
            assert self.monitor is not None and self.monitor.poll() is None, "the node monitor ended"
            alive = [n for n, (up, socket) in self.nodes().items() if up and socket.startswith(str(temp_dir))]
            return alive[0] if alive else None

        # generous: seconds on an idle machine, minutes at a load of 20 on 2 cores
        return wait_until(registered, f"ray node {temp_dir.parent.name} to register", timeout=600, every=0.2)

    def head(self, temp_dir: Path) -> tuple[Path, str]:
        """Wait for the head started in ``temp_dir``, then start the node monitor; the head's temp
        folder and node id."""
        self.wait_started(temp_dir)
        self.monitor = subprocess.Popen(
            self.inside(sys.executable, "-c", MONITOR, f"127.0.0.1:{self.port}", str(self.nodes_file)),
            cwd=self.root,
            env=self.env,
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=open(self.root / "monitor.log", "w"),  # noqa: SIM115 (open while the monitor runs)
        )
        return temp_dir, self.wait_registered(temp_dir)

    def worker(self, name: str) -> tuple[Path, str]:
        """Start a worker node and wait until it has registered; its temp folder and node id."""
        temp_dir = self.start_node(
            name,
            f"--address=127.0.0.1:{self.port}",
            "--num-cpus=2",
            f"--resources={json.dumps({RESOURCE: 2})}",
            mount_hidden=True,
        )
        return temp_dir, self.wait_registered(temp_dir)

    def tasks_running(self) -> list[str]:
        """The grid tasks some Ray worker here executes now (a worker's title is ``ray::<task name>``)."""
        running = []
        for pid in self._members():
            with contextlib.suppress(OSError):
                title = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
                if title.startswith("ray::") and not title.startswith("ray::IDLE"):
                    running.append(title.removeprefix("ray::"))
        return running

    def driver(self, out: Path, report: Path, cwd: Path) -> subprocess.Popen:
        command = [sys.executable, "-c", DRIVER, str(out), f"127.0.0.1:{self.port}", str(report), RESOURCE]
        return subprocess.Popen(
            self.inside(*command),
            cwd=cwd,
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=open(report.with_suffix(".log"), "w"),
            start_new_session=True,
        )

    def kill_node(self, temp_dir: Path) -> None:
        """Lose a node: SIGKILL every process of its mount namespace (``ray start``, the raylet, its
        workers), repeated until none is left (a raylet may be starting a worker meanwhile)."""
        namespace = os.stat(f"/proc/{self.raylet_of(temp_dir)}/ns/mnt").st_ino
        for _ in range(50):
            members = []
            for pid in self._members():
                with contextlib.suppress(OSError):
                    if os.stat(f"/proc/{pid}/ns/mnt").st_ino == namespace:
                        members.append(pid)
            if not members:
                return
            for pid in members:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.1)
        raise AssertionError(f"the processes of {temp_dir} outlived 50 rounds of SIGKILL")

    def raylet_of(self, temp_dir: Path) -> int:
        for pid in self._members():
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if cmdline[0].endswith(b"/raylet") and any(str(temp_dir).encode() in arg for arg in cmdline):
                return pid
        raise AssertionError(f"no raylet runs for {temp_dir}")

    def _members(self) -> list[int]:
        pids = []
        for entry in os.listdir("/proc"):
            if entry.isdigit() and int(entry) != self.holder.pid:
                try:
                    if os.stat(f"/proc/{entry}/ns/net").st_ino == self.netns:
                        pids.append(int(entry))
                except OSError:
                    pass  # gone, or not ours to look at
        return pids

    def close(self) -> None:
        if self.monitor is not None and self.monitor.stdin is not None:
            with contextlib.suppress(OSError):
                self.monitor.stdin.close()
        for _ in range(50):
            members = self._members()
            if not members:
                break
            for pid in members:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.1)
        self.holder.kill()
        self.holder.wait()


@pytest.fixture
def cluster(tmp_path):
    if not (shutil.which("unshare") and shutil.which("nsenter") and shutil.which("ray")):
        pytest.skip("needs unshare and nsenter (util-linux) and the ray command")
    root = Path(tempfile.mkdtemp(prefix="kr-", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    made = None
    try:
        made = Cluster(root, tmp_path / "driver")
        yield made
    finally:
        if made is not None:
            made.close()
        shutil.rmtree(root, ignore_errors=True)


def wait_until(condition, what: str, timeout: float = 120, every: float = 0.02):
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(every)
    return value


def test_grid_on_two_nodes_without_shared_files_survives_a_lost_node_and_a_killed_driver(tmp_path, cluster):
    out = tmp_path / "driver" / "grid"
    namespace: dict = {}
    exec(GRID, namespace)
    tasks = namespace["grid"](out)
    head = cluster.start_node("head", "--head", f"--port={cluster.port}", "--num-cpus=1", "--include-dashboard=false")
    local = execute(tasks, executor="local", jobs=2)  # while the head starts
    assert local.ok
    reference = tmp_path / "local"
    out.rename(reference)  # the cluster writes the same paths: the recordings name their priors by path

    head, head_id = cluster.head(head)
    w1, w1_id = cluster.worker("w1")
    driver_cwd = tmp_path / "driver"
    names = {t.name for t in tasks}

    # A driver killed mid-grid: its finished recordings stay, nothing half-written looks complete.
    first = cluster.driver(out, tmp_path / "first.json", driver_cwd)
    wait_until(
        lambda: sum(output_state(t) == "complete" for t in tasks) >= 3 or first.poll() is not None,
        "3 recordings",
        timeout=600,  # the driver's ray.init alone takes 15 s at a load of 11
    )
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    next(t for t in tasks if t.name == SLOW).path.unlink(missing_ok=True)  # the next driver must run it
    complete_before = {t.name for t in tasks if output_state(t) == "complete"}
    assert 3 <= len(complete_before) < len(tasks), (tmp_path / "first.log").read_text()[-3000:]

    # A second driver resumes; the worker node is lost while the slow task runs there (its scratch
    # folder exists until it returns); a new worker node comes.
    # The first driver's attempts are killed by the node once the cluster has seen that driver die:
    # when none runs any more, the folders they left are not the second driver's.
    wait_until(lambda: not names & set(cluster.tasks_running()), "the first driver's tasks to end", timeout=300)
    stale = set(glob.glob(str(w1 / "kamlog" / "task-*")))
    second = cluster.driver(out, tmp_path / "second.json", driver_cwd)
    slow = SLOW.replace("/", "_")
    wait_until(
        lambda: set(glob.glob(str(w1 / "kamlog" / f"task-{slow}-*"))) - stale,
        "the slow task running on the worker node",
        timeout=600,
    )
    cluster.kill_node(w1)
    # Right after the kill: the attempts that died with the node (a finished attempt removes its folder,
    # and nothing of the node is left to remove one now).
    died = set(glob.glob(str(w1 / "kamlog" / "task-*"))) - stale
    lost = {Path(p).name.removeprefix("task-").rsplit("-", 1)[0] for p in died}
    assert slow in lost and len(died) == len(lost), died
    w2, w2_id = cluster.worker("w2")  # registered: alive in ray.nodes(), with its id
    # The slow task's second attempt, on the new node (its folder lives while it runs: seconds).
    retry = wait_until(
        lambda: glob.glob(str(w2 / "kamlog" / f"task-{slow}-*")) or second.poll() is not None,
        "the slow task's second attempt on the new node",
        timeout=300,  # without retries there is none: then the driver ends, and the attempts say so below
    )
    assert second.wait(timeout=600) == 0, (tmp_path / "second.log").read_text()[-3000:]
    report = json.loads((tmp_path / "second.json").read_text())
    attempts = len({p for p in died if Path(p).name.startswith(f"task-{slow}-")}) + (retry is not True)
    assert attempts == 2, (attempts, retry)  # one on the lost node, one on the new one
    nodes = {node: (alive, socket) for node, alive, socket in report["nodes"]}
    (w2_node,) = [node for node, (_, socket) in nodes.items() if socket.startswith(str(w2))]
    assert w2_node == w2_id and nodes[w2_node][0]  # the node that registered is the one the driver saw

    # The worker saw another working directory and not the driver's folder (an empty tmpfs there).
    # The probe ran first, on the one worker node there was then: w1.
    (driver_dir, head_node), (worker_dir, worker_listing, w1_node) = report["driver"], report["worker"]
    assert worker_dir != driver_dir and worker_listing == []
    assert (head_node, w1_node) == (head_id, w1_id)
    assert w1_node != w2_node and not nodes.get(w1_node, (False,))[0]  # the lost node is gone

    outcomes = report["outcomes"]
    assert sorted(o["name"] for o in outcomes) == sorted(t.name for t in tasks)  # every task once
    assert all(o["status"] in ("ran", "kept") for o in outcomes), [
        o for o in outcomes if o["status"] not in ("ran", "kept")
    ]
    assert {o["name"] for o in outcomes if o["status"] == "kept"} == complete_before
    ran_on = {o["name"]: o["node"] for o in outcomes if o["status"] == "ran"}
    assert head_node not in ran_on.values()
    retried = [name for name in ran_on if name.replace("/", "_") in lost]
    # Every attempt lost with the node was retried and finished on the new node (nothing of the lost
    # node survived to finish it there); never on the head, which offers no worker resource.
    assert len(retried) == len(lost) and {ran_on[name] for name in retried} == {w2_node}, (ran_on, w1_node, w2_node)
    assert ran_on[SLOW] == w2_id

    assert not [p for p in out.rglob("*") if p.name.endswith(PARTIAL_SUFFIX)]
    assert sorted(p for p in out.rglob("*") if p.is_file()) == sorted(t.path for t in tasks)
    for task in tasks:
        assert output_state(task) == "complete", task.name
        assert payloads(task.path) == payloads(reference / task.path.relative_to(out)), task.name

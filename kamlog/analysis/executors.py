"""Experiment grids: tasks with dependencies, run in local processes, in-process, or on a Ray cluster.

A grid is a list of :class:`Task`\\ s. A task is one ordinary recording: a run (a ``RunConfig`` and an
output path) or a seed extraction (``kamlog.seeds.extract_seed`` of an earlier task's recording,
written with ``write_seed``), plus the names of the tasks it needs first (DESIGN.md, "Scale": one run
is a sequential chain, the grid is parallel).

:func:`execute` runs a grid:

1. *Resume.* A task is kept, not run, when its output is already complete — a run recording that
   reads back with a footer, ``status == "completed"`` in ``/run/summary`` and the task's own
   configuration in ``/run/config``; a seed file with the task's kind and source — and every task it
   depends on is kept too (a re-run source makes what was derived from it stale). A missing,
   truncated, failed or interrupted output is (re)run. An output that is complete but holds another
   configuration is an error before anything runs (never overwritten without ``force``).
2. *Schedule.* A task is submitted once all its dependencies have succeeded; among ready tasks the
   one with the longest chain of work below it (in iterations) goes first, so the RW runs that Table
   II's [b, p] rows and all of Table III wait on start at once. At most ``jobs`` tasks are in flight.
3. *Failures.* A task that fails is reported (one line: the task and the error) and the tasks that
   do not depend on it go on; its dependents are skipped and reported with the task that failed.
4. *No completed-looking partial files.* A task writes ``<path>.partial`` and renames it to
   ``<path>`` only when the run completed (``os.replace`` is atomic), so a crash, a kill or a failed
   run never leaves a file at the final name; the ``.partial`` file stays for inspection and is
   overwritten by the next attempt. On Ray without a shared file system the task records on its
   own node and this process writes the finished bytes the same way.

Executors: ``local`` (``concurrent.futures.ProcessPoolExecutor`` with the ``forkserver`` start
method — a fresh interpreter per worker, never a fork of a process holding MuJoCo state), ``ray``
(the same task function as a ``ray.remote`` task on a Ray cluster; ``ray`` is imported only here and
only then; :class:`_Ray` says what travels where and what is retried) and ``inline`` (in this
process, one at a time: for debugging and for measuring overheads).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import multiprocessing
import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kamlog.config import RunConfig
from kamlog.errors import KamlogError, RecordingError

EXECUTORS = ("local", "ray", "inline")
PARTIAL_SUFFIX = ".partial"
RAY_EXTRA_HINT = "the ray executor needs `pip install 'kamlog[ray]'`"
RAY_MAX_RETRIES = 3
"""Retries of a Ray task whose worker process or node died (application errors are not retried)."""


@dataclass(frozen=True)
class Task:
    """One recording of a grid.

    Attributes:
        name: unique key, e.g. ``table2/plate/kameleon_b1000_p/seed0``.
        path: the output file (a run recording or a seed file).
        config: the run's configuration (a run task), or None (a seed task).
        seed_source: the recording to extract a seed from (a seed task).
        seed_kind: ``"chain"`` or ``"subsample"`` (a seed task).
        deps: names of the tasks that must succeed first (their outputs are this task's inputs).
        labels: free metadata for the analysis (table, object, configuration, seed index, ...).
    """

    name: str
    path: Path
    config: RunConfig | None = None
    seed_source: Path | None = None
    seed_kind: str | None = None
    deps: tuple[str, ...] = ()
    labels: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (self.config is None) == (self.seed_source is None):
            raise ValueError(f"task {self.name}: give either a config (a run) or a seed_source (a seed)")
        if self.seed_source is not None and self.seed_kind is None:
            raise ValueError(f"task {self.name}: a seed task needs its seed_kind")

    @property
    def kind(self) -> str:
        return "run" if self.config is not None else "seed"

    @property
    def cost(self) -> int:
        """Work estimate for scheduling: a run's iterations; a seed extraction counts as 1."""
        return self.config.iterations if self.config is not None else 1


@dataclass(frozen=True)
class TaskOutcome:
    """What became of one task.

    Attributes:
        name: the task's name.
        status: ``ran`` (ran and succeeded), ``kept`` (complete from an earlier invocation),
            ``failed`` or ``skipped`` (a dependency failed or was skipped).
        path: the task's output.
        seconds: wall time of the task (0 for kept and skipped).
        cpu_seconds: CPU time of the worker process during the task (below ``seconds`` when the
            task waited for a CPU).
        error: the one-line error (failed), or which dependency failed (skipped).
        log: what the task wrote to stderr (e.g. the transfer warning of a [b, c] run).
        node: the Ray node that ran it, last (its node id; empty for the local executors).
    """

    name: str
    status: str
    path: Path
    seconds: float = 0.0
    error: str | None = None
    log: str = ""
    cpu_seconds: float = 0.0
    node: str = ""

    @property
    def ok(self) -> bool:
        return self.status in ("ran", "kept")

    def line(self) -> str:
        """One line for a terminal."""
        if self.status == "failed":
            return f"failed  {self.name}: {self.error}"
        if self.status == "skipped":
            return f"skipped {self.name}: {self.error}"
        if self.status == "kept":
            return f"kept    {self.name} ({self.path})"
        return f"ran     {self.name} in {self.seconds:.1f} s"


@dataclass(frozen=True)
class Report:
    """The outcomes of one :func:`execute` call, in the grid's task order.

    Attributes:
        outcomes: one per task.
        wall_seconds: wall time of the whole grid (scheduling included).
        executor: the executor used.
    """

    outcomes: tuple[TaskOutcome, ...]
    wall_seconds: float
    executor: str

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def ran(self) -> int:
        return self.count("ran")

    @property
    def kept(self) -> int:
        return self.count("kept")

    @property
    def failed(self) -> tuple[TaskOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status == "failed")

    @property
    def skipped(self) -> tuple[TaskOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status == "skipped")

    @property
    def ok(self) -> bool:
        return all(o.ok for o in self.outcomes)

    @functools.cached_property
    def _by_name(self) -> dict[str, TaskOutcome]:
        return {o.name: o for o in self.outcomes}

    def __getitem__(self, name: str) -> TaskOutcome:
        return self._by_name[name]

    def summary(self) -> str:
        return (
            f"{len(self.outcomes)} tasks: {self.ran} ran, {self.kept} kept, {len(self.failed)} failed, "
            f"{len(self.skipped)} skipped in {self.wall_seconds:.1f} s ({self.executor} executor)"
        )


# --------------------------------------------------------------------------------------------------
# One task (runs in a worker)
# --------------------------------------------------------------------------------------------------


def partial_path(path: Path) -> Path:
    return path.with_name(path.name + PARTIAL_SUFFIX)


def run_task(task: Task, *, scratch: Path | None = None) -> TaskOutcome:
    """Run one task and return its outcome; never raises for a task's own failure.

    The output is written to ``<path>.partial`` and renamed to ``<path>`` once it is complete. With
    ``scratch`` (a node-local folder: the Ray executor without a shared file system) it is written
    to ``scratch/<name>.partial`` and left there for the caller to send home; messages still name
    ``<path>``, where the driver puts it.
    """
    t0, cpu0 = time.perf_counter(), time.process_time()
    log = io.StringIO()
    status, error = "ran", None
    partial = partial_path(task.path if scratch is None else scratch / task.path.name)
    final = task.path if scratch is None else None
    try:
        with contextlib.redirect_stderr(log):
            if task.config is not None:
                _run(task, partial, final)
            else:
                _seed(task, partial, final)
    except (KamlogError, _TaskFailed) as exc:
        status, error = "failed", str(exc)
    except Exception as exc:  # a bug or a simulator crash: report it, let the grid go on
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    return TaskOutcome(
        task.name,
        status,
        task.path,
        time.perf_counter() - t0,
        error=None if error is None else " ".join(error.split()),  # one line, whatever the exception said
        log=log.getvalue(),
        cpu_seconds=time.process_time() - cpu0,
    )


class _TaskFailed(Exception):
    pass


def _run(task: Task, partial: Path, final: Path | None) -> None:
    from kamlog.runner import run

    assert task.config is not None  # a run task (Task.__post_init__)
    # Grid tasks run side by side on every core: no second thread for ε (it only helps latency).
    result = run(task.config, partial, force=True, overlap_quality=False)
    if result.status != "completed":
        kept = partial_path(task.path)
        raise _TaskFailed(f"the run was {result.status} after {result.iterations_completed} iterations; kept {kept}")
    if final is not None:
        os.replace(partial, final)


def _seed(task: Task, partial: Path, final: Path | None) -> None:
    from kamlog.seeds import extract_seed, write_seed

    assert task.seed_source is not None and task.seed_kind is not None  # a seed task (Task.__post_init__)
    seed = extract_seed(task.seed_source, task.seed_kind)
    write_seed(seed, partial, force=True)
    if final is not None:
        os.replace(partial, final)


def task_inputs(task: Task) -> tuple[Path, ...]:
    """The files a task reads: a run's prior (unless random), a seed task's source recording."""
    if task.config is None:
        assert task.seed_source is not None  # a seed task (Task.__post_init__)
        return (Path(task.seed_source),)
    return () if task.config.prior == "random" else (Path(task.config.prior),)


def run_task_elsewhere(task: Task, scratch: Path, inputs: Mapping[str, bytes]) -> tuple[TaskOutcome, bytes | None]:
    """Run a task on a node that does not see the driver's files.

    Its inputs arrive as bytes, keyed by the path the task names them by, and are read from copies
    in ``scratch``; the output is recorded in ``scratch`` and returned as bytes (a failed run's
    partial recording too, for inspection), and the driver writes it at the task's path. The
    recordings name the original paths, so they hold what the same task run locally records.

    Returns:
        ``(outcome, bytes)``: the finished output when ``outcome.status == "ran"``, a failed run's
        partial recording, or None (nothing was written).
    """
    from kamlog.seeds import local_copies

    copies = {}
    for i, (path, data) in enumerate(inputs.items()):
        copy = scratch / "inputs" / f"{i}-{Path(path).name}"
        copy.parent.mkdir(parents=True, exist_ok=True)
        copy.write_bytes(data)
        copies[path] = copy
    with local_copies(copies):
        outcome = run_task(task, scratch=scratch)
    if outcome.error is not None:  # name the driver's files, not this node's copies
        error = outcome.error
        for path, copy in copies.items():
            error = error.replace(str(copy), path)
        outcome = dataclasses.replace(outcome, error=error)
    written = partial_path(scratch / task.path.name)
    return outcome, written.read_bytes() if written.is_file() else None


def write_home(path: Path, data: bytes) -> None:
    """Write a task's output on the driver as the local executor does: ``<path>.partial``, then an
    atomic rename, so no file at ``path`` is ever half-written."""
    partial = partial_path(path)
    partial.parent.mkdir(parents=True, exist_ok=True)
    partial.write_bytes(data)
    os.replace(partial, path)


# --------------------------------------------------------------------------------------------------
# Resume: is an output complete?
# --------------------------------------------------------------------------------------------------


def output_state(task: Task) -> str:
    """``complete``, ``missing``, ``unreadable``, ``truncated``, ``failed``/``interrupted``, or ``different: ...``.

    A run recording is complete when it has a footer, its ``/run/summary`` says completed and its
    ``/run/config`` is the task's configuration; a seed file when it holds a seed of the task's kind
    extracted from the task's source.
    """
    path = task.path
    if not path.is_file():
        return "missing"
    try:
        if task.config is None:
            return _seed_state(task)
        from kamlog.recording import read

        recording = read(path, topics=["/run/config", "/run/summary"])
    except RecordingError:
        return "unreadable"
    if recording.truncated:
        return "truncated"
    summary = recording.get("/run/summary")
    if summary is None or len(summary) == 0:
        return "truncated"
    status = summary["status"][-1]
    if status != "completed":
        return str(status)
    import json

    recorded = json.loads(recording["/run/config"]["config"][0])
    differences = _config_differences(recorded, task.config)
    return "complete" if not differences else "different: " + ", ".join(differences)


def _seed_state(task: Task) -> str:
    from kamlog.seeds import read_seed

    assert task.seed_source is not None  # a seed task (Task.__post_init__)
    seed = read_seed(task.path)
    if seed.kind != task.seed_kind:
        return f"different: kind {seed.kind} ≠ {task.seed_kind}"
    if not _same_path(seed.source_path, task.seed_source):
        return f"different: source {seed.source_path} ≠ {task.seed_source}"
    return "complete"


def _same_path(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    return Path(a).resolve() == Path(b).resolve()


def _config_differences(recorded: Mapping[str, Any], config: RunConfig) -> list[str]:
    wanted = config.to_dict()
    out = []
    for key, value in wanted.items():
        have = recorded.get(key)
        if key == "prior" and value != "random" and have not in (None, "random"):
            same = _same_path(have, value)
        else:
            same = have == value
        if not same:
            out.append(f"{key} {have!r} ≠ {value!r}")
    return out


# --------------------------------------------------------------------------------------------------
# Scheduling
# --------------------------------------------------------------------------------------------------


def check_grid(tasks: Sequence[Task]) -> None:
    """Names unique, dependencies known and listed before their dependents, outputs distinct.

    Raises:
        KamlogError: the grid is malformed.
    """
    seen: set[str] = set()
    paths: dict[Path, str] = {}
    for task in tasks:
        if task.name in seen:
            raise KamlogError(f"grid: two tasks are named {task.name!r}")
        for dep in task.deps:
            if dep not in seen:
                raise KamlogError(f"grid: task {task.name!r} depends on {dep!r}, which is not an earlier task")
        key = Path(task.path).absolute()
        if key in paths:
            raise KamlogError(f"grid: tasks {paths[key]!r} and {task.name!r} write the same file {task.path}")
        paths[key] = task.name
        seen.add(task.name)


def _priorities(tasks: Sequence[Task]) -> dict[str, int]:
    """The longest chain of work (in cost units) from each task to the end of the grid."""
    cost = {t.name: t.cost for t in tasks}
    below = dict(cost)
    for task in reversed(tasks):  # dependents come after their dependencies: final before they are used
        for dep in task.deps:
            below[dep] = max(below[dep], cost[dep] + below[task.name])
    return below


def execute(
    tasks: Sequence[Task],
    *,
    executor: str = "local",
    jobs: int | None = None,
    ray_address: str | None = None,
    ray_shared_fs: bool = False,
    ray_resources: Mapping[str, float] | None = None,
    force: bool = False,
    on_outcome: Callable[[TaskOutcome, int, int], None] | None = None,
    progress: Any = None,
) -> Report:
    """Run a grid: keep complete outputs, run the rest in dependency order, report every task.

    Args:
        tasks: the grid, dependencies before dependents (see :func:`check_grid`).
        executor: ``local`` (processes), ``ray`` or ``inline`` (this process).
        jobs: tasks in flight at once (local: worker processes; default the CPUs this process may
            use; ray: default the cluster's CPUs, or fewer when ``ray_resources`` allow fewer tasks;
            inline: always 1).
        ray_address: the Ray cluster to connect to (``ray`` only); default: a Ray already
            initialised in this process, else ``ray.init()`` (an existing local cluster or a new one).
        ray_shared_fs: every Ray node mounts the output folder at the same path: tasks read their
            inputs and write their outputs there themselves. Default: inputs travel to the task and
            outputs back to this process as bytes, through Ray's object store.
        ray_resources: custom Ray resources each task requests besides one CPU (as ``ray start
            --resources``), e.g. to keep tasks on the nodes started with them.
        force: run every task again, overwriting complete outputs.
        on_outcome: called with (outcome, tasks finished so far, number of tasks) as each task ends.
        progress: a display such as :class:`kamlog.progress.GridProgress`: its ``begin(tasks)`` is
            called once the grid is checked, ``started(task)`` as a task is handed to a worker,
            ``finished(outcome, done, total)`` as it ends, ``end()`` when the grid is over.

    Returns:
        The report (outcomes in task order).

    Raises:
        KamlogError: a malformed grid, an unknown executor, a complete output that holds another
            configuration (without ``force``), ray missing or unreachable for ``executor="ray"``.
    """
    if executor not in EXECUTORS:
        raise KamlogError(f"--executor: must be one of {', '.join(EXECUTORS)} (got {executor!r})")
    if jobs is not None and jobs < 1:
        raise KamlogError(f"--jobs: must be at least 1 (got {jobs})")
    if executor != "ray" and (ray_shared_fs or ray_resources):
        raise KamlogError(f"--ray-shared-fs and --ray-resources need --executor ray (got {executor})")
    check_grid(tasks)
    t_start = time.perf_counter()
    outcomes: dict[str, TaskOutcome] = {}
    total = len(tasks)

    def finish(outcome: TaskOutcome) -> None:
        outcomes[outcome.name] = outcome
        if progress is not None:
            progress.finished(outcome, len(outcomes), total)
        if on_outcome is not None:
            on_outcome(outcome, len(outcomes), total)

    # Resume: decide everything before running anything, so a conflict leaves the folder untouched.
    keep: dict[str, bool] = {}
    conflicts = []
    for task in tasks:
        state = "missing" if force else output_state(task)
        if state.startswith("different"):
            conflicts.append(f"{task.path} ({state[len('different: ') :]})")
        keep[task.name] = state == "complete" and all(keep[d] for d in task.deps)
    if conflicts:
        more = f" and {len(conflicts) - 1} more" if len(conflicts) > 1 else ""
        raise KamlogError(
            f"{conflicts[0]}{more}: a completed recording with another configuration is in the way; "
            "use another --out, or --force to run everything again"
        )
    if progress is not None:
        progress.begin(tasks)
    try:
        for task in tasks:
            if keep[task.name]:
                finish(TaskOutcome(task.name, "kept", task.path))
        pending = [t for t in tasks if not keep[t.name]]
        if pending:
            priority = _priorities(tasks)
            pending.sort(key=lambda t: -priority[t.name])  # stable: grid order among equals
            with _backend(executor, jobs, ray_address, ray_shared_fs, ray_resources) as backend:
                _schedule(pending, outcomes, finish, backend, progress.started if progress is not None else None)
    finally:
        if progress is not None:
            progress.end()
    ordered = tuple(outcomes[t.name] for t in tasks)
    return Report(ordered, time.perf_counter() - t_start, executor)


def _schedule(pending: list[Task], outcomes, finish, backend, on_start) -> None:
    in_flight: dict[Any, Task] = {}
    while pending or in_flight:
        still = []
        for task in pending:
            bad = next((d for d in task.deps if d in outcomes and not outcomes[d].ok), None)
            if bad is not None:
                why = "failed" if outcomes[bad].status == "failed" else "skipped"
                finish(TaskOutcome(task.name, "skipped", task.path, error=f"needs {bad}, which {why}"))
            elif len(in_flight) < backend.capacity and all(d in outcomes for d in task.deps):
                in_flight[backend.submit(task)] = task
                if on_start is not None:
                    on_start(task)
            else:
                still.append(task)
        pending = still
        if not in_flight:
            if pending:  # pragma: no cover - check_grid makes this unreachable
                raise RuntimeError("grid: tasks wait on dependencies that never run")
            break
        for handle, outcome in backend.wait(list(in_flight)):
            del in_flight[handle]
            finish(outcome)


# --------------------------------------------------------------------------------------------------
# Backends: submit(task) -> handle; wait(handles) -> [(handle, outcome)] for at least one finished
# --------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _backend(executor: str, jobs: int | None, ray_address: str | None, ray_shared_fs: bool, ray_resources):
    if executor == "inline":
        yield _Inline()
        return
    backend = _Local(jobs or _cpus()) if executor == "local" else _Ray(jobs, ray_address, ray_shared_fs, ray_resources)
    try:
        yield backend
    finally:
        backend.close()


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class _Inline:
    capacity = 1

    def __init__(self) -> None:
        self._done: dict[int, TaskOutcome] = {}

    def submit(self, task: Task) -> int:
        handle = len(self._done)
        self._done[handle] = run_task(task)
        return handle

    def wait(self, handles: list[int]) -> list[tuple[int, TaskOutcome]]:
        return [(h, self._done.pop(h)) for h in handles]


def _warm_worker() -> None:
    """Import the run loop once per worker process, not once per task."""
    import kamlog.runner
    import kamlog.seeds  # noqa: F401


class _Local:
    """A process pool; a worker that dies (a segfault in native code) fails the tasks in flight
    with a clear message, and a fresh pool takes the remaining tasks."""

    def __init__(self, jobs: int) -> None:
        self.capacity = jobs
        methods = multiprocessing.get_all_start_methods()
        self._context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        self._pool = self._new_pool()
        self._tasks: dict[Any, Task] = {}

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.capacity, mp_context=self._context, initializer=_warm_worker)

    def submit(self, task: Task):
        future = self._pool.submit(run_task, task)
        self._tasks[future] = task
        return future

    def wait(self, handles):
        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        out, broken = [], False
        for future in done:
            task = self._tasks.pop(future)
            try:
                out.append((future, future.result()))
            except BrokenProcessPool:
                broken = True
                out.append(
                    (
                        future,
                        TaskOutcome(
                            task.name,
                            "failed",
                            task.path,
                            error="its worker process died (killed or crashed in native code)",
                        ),
                    )
                )
            except Exception as exc:  # e.g. a task or outcome that does not pickle
                error = " ".join(f"{type(exc).__name__}: {exc}".split())
                out.append((future, TaskOutcome(task.name, "failed", task.path, error=error)))
        if broken:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast on an address nothing listens on (``ray.init`` retries such an address for minutes)."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", "local" and the like: Ray resolves those itself
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise KamlogError(
            f"--ray-address {address}: nothing answers at {host}:{port} ({exc.strerror or exc})"
        ) from None


class _Ray:
    """Grid tasks as Ray tasks; the driver (this process) schedules them by ``ray.wait``.

    Without a shared file system (the default) a task gets its inputs (a prior recording, a seed
    source) as bytes through the object store, records into a folder under its node's Ray temp
    folder and returns the finished recording as bytes; this process writes it at the task's path
    (:func:`write_home`). Nothing of a task is written on the driver's file system until it
    completed, so a task that is retried after its node died leaves no second or half-written
    file. With ``shared_fs`` the task reads and writes the driver's paths itself (``.partial``,
    then a rename), which needs the output folder mounted at the same path on every node.

    System failures — the task's worker process or its node dies — are retried up to
    :data:`RAY_MAX_RETRIES` times, on whichever node has room. Application errors are not:
    :func:`run_task` turns them into a failed outcome, so Ray never sees them raise. Each task is
    named after the grid task in Ray's dashboard.
    """

    def __init__(
        self, jobs: int | None, address: str | None, shared_fs: bool, resources: Mapping[str, float] | None
    ) -> None:
        try:
            import ray
        except ImportError:
            raise KamlogError(RAY_EXTRA_HINT) from None
        self._ray = ray
        self._started = False
        self._tasks: dict[Any, Task] = {}
        self._inputs: dict[Any, list[str]] = {}  # task handle -> the input paths it holds in the object store
        self._stored: dict[str, tuple[Any, int]] = {}  # input path -> (object ref, tasks in flight using it)
        resources = dict(resources or {})
        if not ray.is_initialized():
            if address:
                _check_reachable(address)
            try:
                if address:
                    ray.init(address=address, log_to_driver=False)
                else:
                    ray.init(log_to_driver=False, include_dashboard=False)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise KamlogError(f"--ray-address {address or '(local)'}: cannot start or reach Ray ({exc})") from None
            self._started = True
        try:
            self.capacity = jobs or _ray_capacity(ray.cluster_resources(), resources)
        except KamlogError:
            self.close()
            raise
        self._shared_fs = shared_fs
        options: dict[str, Any] = dict(
            num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False, resources=resources or None
        )
        # Any: one handle for two task functions of different arity, which ray's overloads cannot express
        self._remote: Any = ray.remote(**options)(_ray_task_shared_fs if shared_fs else _ray_task)

    def submit(self, task: Task):
        remote = self._remote.options(name=task.name)  # the name Ray's dashboard shows
        if self._shared_fs:
            ref = remote.remote(task)
        else:
            held = {str(p): self._hold(str(p)) for p in task_inputs(task) if p.is_file()}
            held = {path: ref for path, ref in held.items() if ref is not None}  # a missing one: the task says so
            # Object refs as top-level arguments: Ray hands the task their bytes.
            ref = remote.remote(task, tuple(held), *held.values())
            self._inputs[ref] = list(held)
        self._tasks[ref] = task
        return ref

    def _hold(self, path: str):
        """One copy in the object store per input, shared by the tasks in flight that read it."""
        ref, users = self._stored.get(path, (None, 0))
        if ref is None:
            try:
                ref = self._ray.put(Path(path).read_bytes())
            except OSError:
                return None  # unreadable here: the task reports it in its own words
        self._stored[path] = (ref, users + 1)
        return ref

    def _release(self, handle) -> None:
        for path in self._inputs.pop(handle, ()):
            ref, users = self._stored[path]
            if users > 1:
                self._stored[path] = (ref, users - 1)
            else:
                del self._stored[path]

    def wait(self, handles):
        ray = self._ray
        done, rest = ray.wait(handles, num_returns=1)
        if rest:  # whatever else is ready too, without waiting
            done += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        return [(ref, self._collect(ref)) for ref in done]

    def _collect(self, ref) -> TaskOutcome:
        task = self._tasks.pop(ref)
        try:
            result = self._ray.get(ref)
        except self._ray.exceptions.RayTaskError as exc:  # raised outside run_task: e.g. kamlog missing on the node
            cause = exc.cause if exc.cause is not None else exc
            return TaskOutcome(task.name, "failed", task.path, error=_one_line(cause)[:300])
        except self._ray.exceptions.RayError as exc:  # the worker or node died more often than retried, or Ray lost it
            why = f"Ray gave up after {RAY_MAX_RETRIES} retries or lost it ({_one_line(exc)})"
            return TaskOutcome(task.name, "failed", task.path, error=why[:300])
        finally:
            self._release(ref)
        if self._shared_fs:
            return result
        outcome, data = result
        if data is None:
            return outcome
        try:
            if outcome.status == "ran":
                write_home(task.path, data)
            else:  # a failed run's partial recording, for inspection, where the local executor keeps it
                partial_path(task.path).parent.mkdir(parents=True, exist_ok=True)
                partial_path(task.path).write_bytes(data)
        except OSError as exc:
            return dataclasses.replace(outcome, status="failed", error=_one_line(exc))
        return outcome

    def close(self) -> None:
        self._stored.clear()
        if self._started:
            self._ray.shutdown()


def _ray_task(task: Task, input_paths: tuple[str, ...], *input_bytes: bytes) -> tuple[TaskOutcome, bytes | None]:
    """The Ray task without a shared file system: :func:`run_task_elsewhere` in a scratch folder of
    this node's Ray temp folder (removed afterwards; a killed attempt's goes with the Ray session)."""
    import tempfile

    import ray

    context = ray.get_runtime_context()
    root = Path(context.get_temp_dir()) / "kamlog"
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"task-{task.name.replace('/', '_')}-", dir=root) as scratch:
        outcome, data = run_task_elsewhere(task, Path(scratch), dict(zip(input_paths, input_bytes, strict=False)))
    return dataclasses.replace(outcome, node=context.get_node_id()), data


def _ray_task_shared_fs(task: Task) -> TaskOutcome:
    """The Ray task with a shared file system: :func:`run_task` at the task's own paths."""
    import ray

    return dataclasses.replace(run_task(task), node=ray.get_runtime_context().get_node_id())


def _ray_capacity(cluster: Mapping[str, float], resources: Mapping[str, float]) -> int:
    """How many tasks the cluster runs at once: its CPUs, or fewer when a custom resource allows fewer."""
    capacity = int(cluster.get("CPU", 1))
    for name, amount in resources.items():
        if cluster.get(name, 0) < amount:
            raise KamlogError(
                f"--ray-resources: no node of the cluster offers {amount:g} {name!r} "
                "(start nodes with `ray start --resources`, or give --jobs)"
            )
        capacity = min(capacity, int(cluster[name] // amount))
    return max(1, capacity)


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())  # Ray's messages span lines

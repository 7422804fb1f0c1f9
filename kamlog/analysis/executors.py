r"""Running an experiment grid resumably: in local processes, in this process, or on a Ray cluster.

:func:`execute` takes a list of :class:`~kamlog.analysis.tasks.Task`\ s (each one recording plus the names of
the tasks it needs first) and returns a :class:`Report`. It keeps every task whose output is already complete
(and whose dependencies are kept), runs the rest with at most ``jobs`` in flight, longest chain of work first,
and skips the dependents of a failed task. Invariant: a file at a task's final name is always complete
(``<path>.partial`` is renamed only on success). Errors before anything runs (``KamlogError``): a malformed
grid, an unknown executor, a complete output with another configuration (without ``force``), Ray missing or
unreachable. Executors: ``local``, ``ray``, ``inline`` (:data:`EXECUTORS`). Details: docs/reproduce.md.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kamlog.analysis.ray_backend import RayBackend
from kamlog.analysis.tasks import Task, TaskOutcome, run_task
from kamlog.channels import RUN_CONFIG, RUN_SUMMARY
from kamlog.config import RunConfig
from kamlog.errors import KamlogError, RecordingError

EXECUTORS = ("local", "ray", "inline")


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

        recording = read(path, topics=[RUN_CONFIG.topic, RUN_SUMMARY.topic])
    except RecordingError:
        return "unreadable"
    if recording.truncated:
        return "truncated"
    summary = recording.get(RUN_SUMMARY.topic)
    if summary is None or len(summary) == 0:
        return "truncated"
    status = summary["status"][-1]
    if status != "completed":
        return str(status)
    import json

    recorded = json.loads(recording[RUN_CONFIG.topic]["config"][0])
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
    backend: _Local | RayBackend
    if executor == "local":
        backend = _Local(jobs or _cpus())
    else:
        backend = RayBackend(jobs, ray_address, ray_shared_fs, ray_resources)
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


__all__ = ["EXECUTORS", "Report", "check_grid", "execute", "output_state"]

"""The Ray backend of :func:`kamlog.analysis.executors.execute`: grid tasks as Ray tasks on a cluster.

``ray`` is imported only when this backend is built (``executor="ray"``), never by importing this
module. :class:`RayBackend` says what travels where and what is retried; :func:`ray_capacity` how
many tasks a cluster runs at once; :func:`check_reachable` fails fast on an address nothing listens on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from kamlog.analysis.tasks import Task, TaskOutcome, partial_path, run_task, run_task_elsewhere, task_inputs, write_home
from kamlog.errors import KamlogError

RAY_EXTRA_HINT = "the ray executor needs `pip install 'kamlog[ray]'`"
RAY_MAX_RETRIES = 3
"""Retries of a Ray task whose worker process or node died (application errors are not retried)."""


def check_reachable(address: str, timeout: float = 5.0) -> None:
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


class RayBackend:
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
                check_reachable(address)
            try:
                if address:
                    ray.init(address=address, log_to_driver=False)
                else:
                    ray.init(log_to_driver=False, include_dashboard=False)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise KamlogError(f"--ray-address {address or '(local)'}: cannot start or reach Ray ({exc})") from None
            self._started = True
        try:
            self.capacity = jobs or ray_capacity(ray.cluster_resources(), resources)
        except KamlogError:
            self.close()
            raise
        self._shared_fs = shared_fs
        options: dict[str, Any] = dict(
            num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False, resources=resources or None
        )
        # Any: one handle for two task functions of different arity, which ray's overloads cannot express
        self._remote: Any = ray.remote(**options)(_ray_task_shared_fs if shared_fs else _ray_task)

    def submit(self, task: Task) -> Any:
        """Start ``task`` on the cluster; its handle is the Ray object ref of its result."""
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

    def wait(self, handles: list[Any]) -> list[tuple[Any, TaskOutcome]]:
        """Wait for at least one of ``handles``; the outcomes of every one finished by then."""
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


def ray_capacity(cluster: Mapping[str, float], resources: Mapping[str, float]) -> int:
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

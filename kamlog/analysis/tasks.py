"""One task of an experiment grid: what it is, running it in a worker, and what became of it.

A :class:`Task` is one ordinary recording: a run (a ``RunConfig`` and an output path) or a seed
extraction (``kamlog.seeds.extract_seed`` of an earlier task's recording, written with
``write_seed``), plus the names of the tasks it needs first. :func:`run_task` runs one in whatever
process a backend chose (:mod:`kamlog.analysis.executors`) and never raises for the task's own
failure: it returns a :class:`TaskOutcome`. The output is written to ``<path>.partial`` and renamed to
``<path>`` only when the run completed (``os.replace`` is atomic), so a crash, a kill or a failed run
never leaves a file at the final name. :func:`run_task_elsewhere` and :func:`write_home` do the same
for a node that does not see the driver's files (:mod:`kamlog.analysis.ray_backend`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kamlog.config import RunConfig
from kamlog.errors import KamlogError

PARTIAL_SUFFIX = ".partial"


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

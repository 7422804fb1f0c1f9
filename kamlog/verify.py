"""Reproducing a recording (``kamlog verify RUN.mcap``): run its configuration and seed again, compare.

:func:`verify` reads ``/run/config`` of a recording, runs that configuration with that seed into a
temporary file (in the system's temporary folder, never beside the input) and compares the two files
message by message with :func:`first_difference`, the timing fields (:data:`TIMING_FIELDS`) set aside.
The result names the first message that differs (channel, iteration, field, both values) and what
differs between the recorded environment and this one (:mod:`kamlog.environment`). What it
guarantees and refuses: docs/recordings.md ("Reproducing a recording").
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import zip_longest
from pathlib import Path
from typing import Any

from kamlog import environment
from kamlog.channels import RUN_CONFIG, RUN_SUMMARY
from kamlog.config import RunConfig
from kamlog.errors import KamlogError

TIMING_FIELDS = frozenset({"wall_seconds", "eval_seconds", "started_at"})
"""Payload fields that measure time, not what the run computed: left out of every comparison."""

MISSING = "(missing)"
"""The value shown for a field, an element or a message that one of the two recordings lacks."""


@dataclass(frozen=True)
class Difference:
    """The first message in which two recordings differ.

    Attributes:
        index: the message's position in the files (0 is the first message).
        channel: its topic (the first file's; ``"a -> b"`` when the two files have different channels there).
        iteration: the message's ``iteration`` field (None for the messages written once).
        field: the first field that differs, as a path (``proposed[3]``, ``config.nu``); ``(channel)``
            when the channels differ, ``(message)`` when one file has no more messages.
        a: its value in the first file, and ``b`` in the second (:data:`MISSING` for none).
    """

    index: int
    channel: str
    iteration: int | None
    field: str
    a: Any
    b: Any

    def describe(self, a: str = "recorded", b: str = "rerun") -> str:
        """One line: where the messages differ and both values (floats in full, as ``repr`` gives them)."""
        where = self.channel if self.iteration is None else f"{self.channel} iteration {self.iteration}"
        return f"{where} (message {self.index}), field {self.field}: {a} {_show(self.a)}, {b} {_show(self.b)}"


def _show(value: Any) -> str:
    return value if value is MISSING else repr(value)


def _same(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def _leaf_difference(a: Any, b: Any, field: str) -> tuple[str, Any, Any] | None:
    """The first leaf where two decoded JSON values differ: ``(field path, a's value, b's value)``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            name = f"{field}.{key}" if field else str(key)
            if key not in a or key not in b:
                return name, a.get(key, MISSING), b.get(key, MISSING)
            found = _leaf_difference(a[key], b[key], name)
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        for k, (x, y) in enumerate(zip_longest(a, b, fillvalue=MISSING)):
            if x is MISSING or y is MISSING:
                return f"{field}[{k}]", x, y
            found = _leaf_difference(x, y, f"{field}[{k}]")
            if found:
                return found
        return None
    return None if _same(a, b) else (field, a, b)


def payload_difference(a: dict[str, Any], b: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """The first field in which two payloads differ, the timing fields set aside (None: they are the same)."""
    return _leaf_difference(
        {k: v for k, v in a.items() if k not in TIMING_FIELDS},
        {k: v for k, v in b.items() if k not in TIMING_FIELDS},
        "",
    )


def first_difference(a: str | os.PathLike, b: str | os.PathLike) -> Difference | None:
    """The first message in which two recordings differ, timing fields aside; None when their payloads are the same.

    Both files are read message by message in file order (which is write order), so memory stays small.

    Raises:
        RecordingError: a file is not a readable kamlog recording (the reader's line).
    """
    from kamlog.recording import iter_messages

    end: tuple[str, dict[str, Any], int] = (MISSING, {}, 0)
    for index, (x, y) in enumerate(zip_longest(iter_messages(a), iter_messages(b), fillvalue=end)):
        (topic_a, payload_a, _), (topic_b, payload_b, _) = x, y
        iteration = payload_a.get("iteration", payload_b.get("iteration"))
        iteration = iteration if isinstance(iteration, int) else None
        if topic_a is MISSING or topic_b is MISSING:
            channel = topic_b if topic_a is MISSING else topic_a
            return Difference(index, channel, iteration, "(message)", topic_a, topic_b)
        if topic_a != topic_b:
            return Difference(index, f"{topic_a} -> {topic_b}", iteration, "(channel)", topic_a, topic_b)
        found = payload_difference(payload_a, payload_b)
        if found is not None:
            return Difference(index, topic_a, iteration, *found)
    return None


@dataclass(frozen=True)
class Verdict:
    """What :func:`verify` found.

    Attributes:
        path: the recording verified.
        difference: the first message that differs (None: the rerun's payloads are the recording's).
        recorded: the recording's environment (None for a recording made before it was recorded).
        current: the rerun's.
        iterations: iterations re-executed.
    """

    path: Path
    difference: Difference | None
    recorded: dict[str, str] | None
    current: dict[str, str]
    iterations: int

    @property
    def identical(self) -> bool:
        return self.difference is None

    def line(self) -> str:
        """``identical``, or the first difference; either with what differs between the two environments.

        An identical rerun in the same environment is the bare word ``identical``; in another one the line
        goes on with the environment's changes (``identical; environment: OPENBLAS_CORETYPE Sandybridge ->
        Haswell``), which is what the rerun showed does not change the run.
        """
        changed = environment.differences(self.recorded, self.current)
        if self.difference is None:
            return "identical" if changed == "the same" else f"identical; environment: {changed}"
        return f"differs: {self.difference.describe()}; environment: {changed}"


def recorded_run(path: str | os.PathLike) -> tuple[RunConfig, int | None]:
    """The configuration a recording ran, and the iterations to stop after (None: all of them).

    Raises:
        KamlogError: the file is not a finished, undamaged run recording, or it failed.
    """
    import orjson

    from kamlog.recording import read
    from kamlog.recording.guard import guarded

    path = Path(path)
    if not path.is_file():
        raise KamlogError(f"{path}: no such recording")
    with guarded(path, "verify it"):
        recording = read(path, topics=[RUN_CONFIG.topic, RUN_SUMMARY.topic])
    if recording.damaged:
        raise KamlogError(f"{recording.describe_damage()}; verify needs an undamaged recording")
    if recording.truncated:
        raise KamlogError(
            f"{path}: truncated (the run was killed before it finished its file): verify needs a finished "
            "recording to know where its run ended"
        )
    if RUN_CONFIG.topic not in recording or len(recording[RUN_CONFIG.topic]) == 0:
        raise KamlogError(f"{path}: no {RUN_CONFIG.topic} message: not a run recording (a seed file?)")
    if RUN_SUMMARY.topic not in recording or len(recording[RUN_SUMMARY.topic]) == 0:
        raise KamlogError(f"{path}: no {RUN_SUMMARY.topic} message: the run's end is not recorded")
    summary = recording[RUN_SUMMARY.topic].row(-1, named=True)
    if summary["status"] not in ("completed", "interrupted"):
        raise KamlogError(
            f"{path}: the run {summary['status']} ({summary.get('error') or 'no error recorded'}); "
            "verify re-executes completed and interrupted runs"
        )
    values = orjson.loads(recording[RUN_CONFIG.topic]["config"][0])
    config = RunConfig.from_dict(values, source=f"{path}: {RUN_CONFIG.topic}")
    stop_after = int(summary["iterations_completed"]) if summary["status"] == "interrupted" else None
    return config, stop_after


@contextlib.contextmanager
def _prior_at(config: RunConfig, prior: str | os.PathLike | None) -> Iterator[None]:
    """Read the recorded prior from ``prior`` if given (the rerun still records the recorded path)."""
    from kamlog.seeds import local_copies

    if config.prior == "random":
        if prior is not None:
            raise KamlogError(f"--prior {prior}: the recording's prior is random; it reads no file")
        yield
        return
    where = Path(prior) if prior is not None else Path(config.prior)
    if not where.is_file():
        given = f"--prior {prior}" if prior is not None else f"its prior {config.prior}"
        raise KamlogError(f"{given}: no such file; give the recording's prior with --prior PATH (or --seed-file PATH)")
    with local_copies({config.prior: where} if prior is not None else {}):
        yield


def verify(path: str | os.PathLike, *, prior: str | os.PathLike | None = None) -> Verdict:
    """Re-execute a recording's configuration and seed and compare the rerun with it.

    Args:
        path: a finished run recording (one chain of a ``--chains K`` run is one recording).
        prior: the file of the recording's prior (a run recording or seed file) when it is no longer at
            the recorded path; the rerun records the recorded path, so its payloads can match.

    Raises:
        KamlogError: the recording is missing, damaged, truncated, failed or not a run; its prior is
            missing; or its configuration no longer runs (the runner's line).
    """
    from kamlog.runner import run

    path = Path(path)
    config, stop_after = recorded_run(path)
    recorded = environment.read_environment(path)
    with tempfile.TemporaryDirectory(prefix="kamlog-verify-") as folder, _prior_at(config, prior):
        rerun = Path(folder) / "rerun.mcap"
        result = run(config, rerun, stop_after=stop_after)
        current = environment.read_environment(rerun) or environment.environment()
        difference = first_difference(path, rerun)
    return Verdict(path, difference, recorded, current, result.iterations_completed)

"""Run rows: the statistics of one recording, and a table of one row per run.

:func:`run_row` reads one recording (finished, truncated or damaged: counted from its intact chunks) and
returns a dict: the paper's count, the proposals whose evaluation was feasible (whole run and sampling
phase, counted from ``/sim/evaluation``), the distinct feasible grasps, acceptance rates, the ESS of log π
(null when too short), speed, status, the prior kind and configuration label, and the run's readings as
columns (:func:`config_columns`, :func:`rule_counts`). :func:`stats_table` stacks the rows of files or
folders into one polars frame. Unreadable input is a ``KamlogError``. The columns: docs/analysis.md.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import orjson
import polars as pl

from kamlog import channels
from kamlog.analysis.grasps import DEFAULT_TOLERANCE, distinct_count
from kamlog.analysis.inputs import messages_frame, recording_paths
from kamlog.analysis.run_labels import (
    as_int,
    configuration_label,
    prior_kind,
)
from kamlog.channels import ACCEPTANCE, EVALUATION, PROPOSAL, RUN_CONFIG, RUN_SUMMARY, SEED_HISTORY
from kamlog.errors import KamlogError, RecordingError
from kamlog.method_options import BEFORE_THE_OPTION, METHOD_OPTIONS, ROW_OPTIONS, method_values
from kamlog.recording.frames import describe_lost
from kamlog.recording.guard import guarded
from kamlog.recording.reader import lost_iterations, scan
from kamlog.sampler.diagnostics import ChainTooShortError, effective_sample_size

TOPICS = (RUN_CONFIG.topic, RUN_SUMMARY.topic, EVALUATION.topic, ACCEPTANCE.topic, PROPOSAL.topic)
"""The channels a stats row is computed from."""

# The fields of the per-iteration channels that the statistics use (a subset of their schemas).
_EVALUATION = {"iteration": pl.Int64, "feasible": pl.Boolean, "reason": pl.String, "epsilon": pl.Float64}
_ACCEPTANCE = {"iteration": pl.Int64, "accepted": pl.Boolean, "log_density": pl.Float64}

RULE_COUNTS = (
    "feasible_strict",
    "feasible_strict_sampling",
    "feasible_lift_success",
    "feasible_lift_success_sampling",
    "feasible_lift_any",
    "feasible_lift_any_sampling",
)
"""Feasible proposals counted under each hold rule from one recording (:func:`rule_counts`)."""
_KIND_DTYPES = {bool: pl.Boolean, int: pl.Int64, float: pl.Float64, str: pl.String}
CONFIG_COLUMNS = {o.name: _KIND_DTYPES[o.kind] for o in METHOD_OPTIONS if o.name not in ROW_OPTIONS}
"""The method options (:data:`kamlog.method_options.METHOD_OPTIONS`) beside sampler, burn-in and iterations,
as columns: the run's value, the default when its recording predates the option, null when the option does
not apply to the run (a Kameleon option of an RW run, a grasp option of an analytic target)."""

_ROW_SCHEMA = {
    "run": pl.String,
    "path": pl.String,
    "object": pl.String,
    "target": pl.String,
    "sampler": pl.String,
    "burn_in": pl.Int64,
    "prior_kind": pl.String,
    "configuration": pl.String,
    "source_run": pl.String,
    "source_object": pl.String,
    "source_burn_in": pl.Int64,
    "iterations": pl.Int64,
    "iterations_completed": pl.Int64,
    "rng_seed": pl.Int64,
    "status": pl.String,
    "truncated": pl.Boolean,
    **CONFIG_COLUMNS,
    "feasible": pl.Int64,
    "feasible_sampling": pl.Int64,
    **dict.fromkeys(RULE_COUNTS, pl.Int64),
    "distinct_feasible_accepted": pl.Int64,
    "distinct_feasible": pl.Int64,
    "distinct_tolerance": pl.String,
    "best_epsilon": pl.Float64,
    "acceptance_burn_in": pl.Float64,
    "acceptance_sampling": pl.Float64,
    "ess_log_density": pl.Float64,
    "evals_per_second": pl.Float64,
    "wall_seconds": pl.Float64,
}


# --------------------------------------------------------------------------------------------------
# Reading the four channels
# --------------------------------------------------------------------------------------------------


@dataclass
class _RunMessages:
    """The messages of one recording that the statistics need (raw JSON bytes), and its state."""

    messages: dict[str, list[Any]]
    truncated: bool
    damaged: str | None  # what was lost and why, for a damaged recording
    first_ns: int | None
    last_ns: int | None
    seed_file: bool


def _load(path: Path, extra: Sequence[str] = ()) -> _RunMessages:
    """The wanted channels' messages (and those of ``extra``) from every intact chunk (one verified pass
    over the file).

    Raises:
        RecordingError: not an MCAP file, or not written by kamlog.
    """
    topics = tuple(dict.fromkeys((*TOPICS, SEED_HISTORY.topic, *extra)))
    found = scan(path, set(topics))
    by_topic: dict[str, list[Any]] = {topic: [] for topic in topics}
    for channel_id, channel in sorted(found.channels.items()):
        if channel.topic in by_topic:
            by_topic[channel.topic].extend(found.data.get(channel_id, ()))
    all_topics = {ch.topic for ch in found.channels.values()}
    damaged = None
    if found.damaged:
        damaged = f"{describe_lost(lost_iterations(found))}; " + "; ".join(found.problems)
    return _RunMessages(
        by_topic,
        found.truncated,
        damaged,
        found.first_ns,
        found.last_ns,
        seed_file=SEED_HISTORY.topic in all_topics and RUN_CONFIG.topic not in all_topics,
    )


class _SeedFile(RecordingError):
    """A seed file where a run recording was expected."""


def _payload(message: Any) -> dict[str, Any]:
    return orjson.loads(message) if isinstance(message, (bytes, bytearray, memoryview)) else message


# --------------------------------------------------------------------------------------------------
# One row per run
# --------------------------------------------------------------------------------------------------


def _distinct(currents: Iterable[Sequence[float]]) -> int:
    return len({tuple(c) for c in currents})


def run_row(path: str | os.PathLike) -> dict[str, Any]:
    """The statistics of one run recording (docs/analysis.md describes every column).

    Args:
        path: a kamlog run recording (finished or truncated).

    Returns:
        A dict with the columns of :func:`stats_table`.

    Raises:
        RecordingError: not an MCAP file, not kamlog's, a seed file, or a recording without ``/run/config``.
    """
    path = Path(path)
    with guarded(path, "count it"):
        return _run_row(path, _load(path))


def _run_row(path: Path, loaded: _RunMessages) -> dict[str, Any]:
    if loaded.seed_file:
        raise _SeedFile(f"{path}: a kamlog seed file, not a run recording")
    configs = loaded.messages[RUN_CONFIG.topic]
    if not configs:
        if loaded.damaged:
            raise RecordingError(
                f"{path}: damaged, and its {RUN_CONFIG.topic} was in a lost chunk: nothing to count ({loaded.damaged})"
            )
        if loaded.truncated:
            raise RecordingError(
                f"{path}: a recording truncated before its first complete chunk (no {RUN_CONFIG.topic}): "
                "nothing to count"
            )
        raise RecordingError(f"{path}: a kamlog recording without {RUN_CONFIG.topic} (not a run recording)")
    head = _payload(configs[0])
    config = head.get("config")
    config = orjson.loads(config) if isinstance(config, str) else config or {}
    prior = head.get("prior")
    prior = orjson.loads(prior) if isinstance(prior, str) else prior or {}
    obj = head.get("object") or {}
    target = config.get("target", "grasp")
    object_name = str(obj.get("name") if obj else target)
    sampler = str(config.get("sampler"))
    burn_in = int(config.get("burn_in") or 0)
    kind = prior_kind(config, prior, object_name)
    source_burn_in = as_int(prior.get("source_burn_in"))

    ev = messages_frame(loaded.messages[EVALUATION.topic], _EVALUATION)
    acc_messages = loaded.messages[ACCEPTANCE.topic]
    acc = messages_frame(acc_messages, _ACCEPTANCE).with_columns(pl.col("log_density").fill_null(-math.inf))
    summaries = loaded.messages[RUN_SUMMARY.topic]
    summary = _payload(summaries[-1]) if summaries else None

    feasible = ev["feasible"].fill_null(False) & (ev["reason"] != "analytic")
    sampling = ev["iteration"] >= burn_in
    n_feasible = int(feasible.sum())
    n_feasible_sampling = int((feasible & sampling).sum())
    best = cast("float | None", ev["epsilon"].filter(feasible).max()) if n_feasible else None

    # An accepted feasible proposal becomes the state: count the distinct ones.
    feasible_iterations = set(ev["iteration"].filter(feasible).to_list())
    accepted_rows = np.flatnonzero(acc["accepted"].fill_null(False).to_numpy())
    wanted = [r for r in accepted_rows.tolist() if acc["iteration"][r] in feasible_iterations]
    distinct = _distinct(_payload(acc_messages[r])["current"] for r in wanted)
    n_grasps = distinct_grasps(loaded.messages, feasible_iterations, ev)

    acc = acc.sort("iteration")
    accepted = acc["accepted"].cast(pl.Float64)
    in_burn_in = acc["iteration"] < burn_in
    rate_burn = accepted.filter(in_burn_in).mean() if burn_in and in_burn_in.any() else None
    rate_sampling = accepted.filter(~in_burn_in).mean() if (~in_burn_in).any() else None
    ess = _ess(acc["log_density"].filter(~in_burn_in).to_numpy())

    completed = len(acc)
    if loaded.damaged:
        status = "damaged"  # counted from the intact chunks only
    elif summary is not None and not loaded.truncated:
        status = str(summary.get("status"))
        completed = int(summary.get("iterations_completed", completed))
    else:
        status = "truncated"
    wall = summary.get("wall_seconds") if summary is not None else None
    if wall is None and loaded.first_ns is not None and loaded.last_ns is not None:
        wall = (loaded.last_ns - loaded.first_ns) / 1e9
    return {
        "run": path.stem,
        "path": str(path),
        "object": object_name,
        "target": target,
        "sampler": sampler,
        "burn_in": burn_in,
        "prior_kind": kind,
        "configuration": configuration_label(sampler, burn_in, kind, source_burn_in, config),
        "source_run": prior.get("source_run"),
        "source_object": prior.get("source_object"),
        "source_burn_in": source_burn_in,
        "iterations": as_int(config.get("iterations")),
        "iterations_completed": completed,
        "rng_seed": as_int(config.get("rng_seed")),
        "status": status,  # completed, interrupted, failed (as the run wrote it), truncated or damaged
        "truncated": loaded.truncated,
        **config_columns(config),
        "feasible": n_feasible,
        "feasible_sampling": n_feasible_sampling,
        **rule_counts(loaded.messages[EVALUATION.topic], burn_in),
        "distinct_feasible_accepted": distinct,
        "distinct_feasible": n_grasps,
        "distinct_tolerance": DEFAULT_TOLERANCE.describe(),
        "best_epsilon": None if best is None else float(best),
        "acceptance_burn_in": rate_burn,
        "acceptance_sampling": rate_sampling,
        "ess_log_density": ess,
        "evals_per_second": len(ev) / wall if wall else None,
        "wall_seconds": None if wall is None else float(wall),
    }


def distinct_grasps(messages: dict[str, list[Any]], feasible_iterations: set[int], ev: pl.DataFrame) -> int:
    """The distinct feasible grasps of a run (:func:`kamlog.analysis.grasps.distinct_count`, default tolerance):
    the executed poses when the evaluations record them, else the proposed poses."""
    if not feasible_iterations:
        return 0
    evaluations = messages[channels.EVALUATION.topic]
    poses = messages_frame(
        messages[channels.PROPOSAL.topic], {"iteration": pl.Int64, "proposed_pose": pl.List(pl.Float64)}
    )
    poses = poses.rename({"proposed_pose": "pose"})
    if _has_field(evaluations, "executed_pose"):  # the executed pose where the evaluation records one
        executed = messages_frame(evaluations, {"iteration": pl.Int64, "executed_pose": pl.List(pl.Float64)})
        executed = executed.filter(pl.col("executed_pose").list.len() == 7)
        poses = poses.join(executed, on="iteration", how="left", maintain_order="left").select(
            "iteration", pl.coalesce("executed_pose", "pose").alias("pose")
        )
    wanted = poses.filter(pl.col("iteration").is_in(sorted(feasible_iterations)) & (pl.col("pose").list.len() == 7))
    wanted = wanted.join(ev.select("iteration", "epsilon"), on="iteration", how="left", maintain_order="left")
    if len(wanted) == 0:
        return 0
    return distinct_count(np.asarray(wanted["pose"].to_list(), float), wanted["epsilon"].to_numpy())


# The fields of /sim/evaluation that say how a candidate grasp fared in each hold test (newer recordings).
_OUTCOMES = {"iteration": pl.Int64, "lift_outcome": pl.String, "strict_outcome": pl.String}
_RULES = {  # column -> (the outcome field, the outcomes that count as feasible under that rule)
    "feasible_strict": ("strict_outcome", ("held",)),
    "feasible_lift_success": ("lift_outcome", ("success",)),
    "feasible_lift_any": ("lift_outcome", ("success", "slipped")),
}


def _has_field(messages: list[Any], name: str) -> bool:
    """Whether the recording's evaluations carry ``name`` at all (a null value still counts as carried)."""
    if not messages:
        return False
    first = messages[0]
    if isinstance(first, (bytes, bytearray, memoryview)):
        return b'"' + name.encode() + b'":' in bytes(first)
    return name in first


def rule_counts(evaluations: list[Any], burn_in: int) -> dict[str, int | None]:
    """Feasible proposals under each hold rule, for the whole run and for the sampling phase.

    ``feasible_strict`` counts ``strict_outcome == "held"`` (the six-push test), ``feasible_lift_success``
    ``lift_outcome == "success"`` (RobWork's lift, slip under 1 cm) and ``feasible_lift_any`` success or
    slipped (RobWork's documentation merges slipped into the successes). A proposal that failed before
    the hold stage has null outcomes and counts under no rule; ``feasible`` stays the run's own rule.

    Args:
        evaluations: the ``/sim/evaluation`` messages (raw JSON or decoded dicts).
        burn_in: iterations j < burn_in are the burn-in phase.

    Returns:
        The :data:`RULE_COUNTS` columns; a rule's two columns are null (not 0) when the recording's
        evaluations lack its field (recordings made before the field existed).
    """
    frame = messages_frame(evaluations, _OUTCOMES)
    sampling = frame["iteration"] >= burn_in
    counts: dict[str, int | None] = {}
    for column, (field, outcomes) in _RULES.items():
        if not _has_field(evaluations, field):
            counts[column] = counts[f"{column}_sampling"] = None
            continue
        hit = frame[field].is_in(outcomes).fill_null(False)
        counts[column] = int(hit.sum())
        counts[f"{column}_sampling"] = int((hit & sampling).sum())
    return counts


def config_columns(config: dict[str, Any]) -> dict[str, Any]:
    """The :data:`CONFIG_COLUMNS` of a run's config: null where the config lacks one (a recording older than
    the option, whose value then is unknown unless :data:`~kamlog.method_options.BEFORE_THE_OPTION` knows it),
    where it does not apply to the run, or where it is not of the option's kind."""
    values = method_values(config)
    kinds = {o.name: o.kind for o in METHOD_OPTIONS}
    known = config.keys() | BEFORE_THE_OPTION.keys()
    return {key: values[key] if key in known and type(values[key]) is kinds[key] else None for key in CONFIG_COLUMNS}


def _ess(log_density: np.ndarray) -> float | None:
    """ESS of log π, or None when the diagnostics refuse the chain (too short, stuck, or −inf in it)."""
    if len(log_density) == 0 or not np.all(np.isfinite(log_density)):
        return None
    try:
        return float(effective_sample_size(log_density))
    except ChainTooShortError:
        return None


def stats_table(
    paths: Iterable[str | os.PathLike],
    *,
    each: Callable[[dict[str, Any], dict[str, list[Any]]], None] | None = None,
    extra: Sequence[str] = (),
) -> pl.DataFrame:
    """One row per run recording under ``paths`` (files or folders; seed files are skipped).

    Args:
        paths: recordings and/or folders (searched recursively for ``*.mcap``).
        each: called with each run's row and its raw messages by topic (:data:`TOPICS` and ``extra``;
            JSON bytes): a caller that needs more of every run than its row gets it from the same
            pass over the file (``kamlog report``).
        extra: more channels to keep for ``each``.

    Returns:
        A polars DataFrame with the columns of :func:`run_row`, in path order.

    Raises:
        KamlogError: a path is missing, a file named in ``paths`` is not a kamlog run recording, or no
            run recording was found. An unusable file found in a folder is skipped with a warning.
    """
    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    named = {Path(p).resolve() for p in paths if Path(p).is_file()}
    rows = []
    for path in recording_paths(paths):
        try:
            with guarded(path, "count it"):
                loaded = _load(path, extra)
                rows.append(row := _run_row(path, loaded))
            if each is not None:
                each(row, loaded.messages)
            if row["status"] == "damaged":
                warnings.warn(f"{path}: damaged; counted from its intact chunks only ({loaded.damaged})", stacklevel=2)
        except _SeedFile:
            if path.resolve() in named:
                raise
            continue  # seed files live next to the recordings they came from
        except RecordingError as exc:
            if path.resolve() in named:
                raise
            # Found in a folder: one unusable file (e.g. a run killed in its first second) must not
            # hide the others' counts; say so and go on.
            warnings.warn(f"{exc}; skipped", stacklevel=2)
    if not rows:
        raise KamlogError(f"{', '.join(map(str, paths)) or '(no paths)'}: no run recordings (*.mcap) found")
    return pl.DataFrame(rows, schema=_ROW_SCHEMA, orient="row")

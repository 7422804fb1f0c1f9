"""Run statistics: one row per recording, means over seeds, and the paper's Table II/III layouts.

The quantity the paper reports (Zech, Xiong, Piater, Tables II and III) is the "number of sampled
gripper poses yielding feasible grasps". DESIGN.md makes it precise: the number of proposals g*
whose evaluation was feasible. :func:`run_row` counts it from the ``/sim/evaluation`` messages
themselves (not from ``/run/summary``), so a truncated recording is counted up to its last complete
chunk; it is reported for the whole run and for the sampling phase (iterations j ≥ burn-in), with the
distinct feasible accepted states and the best ε beside it. Analytic targets (``--target gaussian``)
evaluate no grasps: their evaluations carry reason ``"analytic"`` and count 0, as in the run loop.

Other columns: acceptance rate per phase (mean of ``/sampler/acceptance.accepted``), the effective
sample size of the chain's log π in the sampling phase (:func:`kamlog.sampler.diagnostics.
effective_sample_size`; null when the chain is too short to trust), evaluations per second of wall
time and the wall time (``/run/summary``, or the span of message log times for a truncated file).

The prior kind is the paper's row label, taken from the ``/run/config.prior`` provenance: a random
history → ``np`` (``rw`` for an RW run), the chain of a run on the same object → ``p``, the chain of
a run on another object (directly or through a chain seed file) → ``c``, a subsample seed → ``z``.

Speed. Statistics over a folder of runs read only four channels. For a finished recording the
chunks are located through the MCAP summary's chunk indexes and the wanted messages through the
per-chunk message indexes, so only their JSON bytes are cut out of the decompressed chunks and
handed to polars' NDJSON parser; a footerless or cut file is read linearly through
:func:`kamlog.recording.iter_messages`. Both paths give the same frames.

All functions are pure functions of recordings or polars frames (STYLE.md item 10).
"""

from __future__ import annotations

import io
import math
import os
import re
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import orjson
import polars as pl

from kamlog.analysis.outputs import check_output, write_whole
from kamlog.errors import KamlogError, RecordingError
from kamlog.recording.frames import describe_lost
from kamlog.recording.guard import guarded
from kamlog.recording.reader import lost_iterations
from kamlog.recording.scanner import scan
from kamlog.sampler.diagnostics import ChainTooShortError, effective_sample_size

SEED_TOPIC = "/seed/history"
TOPICS = ("/run/config", "/run/summary", "/sim/evaluation", "/sampler/acceptance")
"""The channels a stats row is computed from."""

# The fields of the per-iteration channels that the statistics use (a subset of their schemas).
_EVALUATION = {"iteration": pl.Int64, "feasible": pl.Boolean, "reason": pl.String, "epsilon": pl.Float64}
_ACCEPTANCE = {"iteration": pl.Int64, "accepted": pl.Boolean, "log_density": pl.Float64}

TABLE2_ROWS = (
    "RW MCMC",
    "MCMC Kameleon [1000,np]",
    "MCMC Kameleon [1000,p]",
    "MCMC Kameleon [2000,np]",
    "MCMC Kameleon [2000,p]",
)
"""Table II's rows, in the paper's order."""
TABLE3_ROWS = (
    "MCMC Kameleon [1000,c]",
    "MCMC Kameleon [0,z from 1000]",
    "MCMC Kameleon [2000,c]",
    "MCMC Kameleon [0,z from 2000]",
)
"""Table III's rows, in the paper's order. The paper labels both z rows "[0, z]"; the first uses the z
of a burn-in-1000 run (4000 iterations), the second that of a burn-in-2000 run (3000 iterations)."""
TABLE2_OBJECTS_FALLBACK = ("pitcher", "pan", "plate")

RULE_COUNTS = (
    "feasible_strict",
    "feasible_strict_sampling",
    "feasible_lift_success",
    "feasible_lift_success_sampling",
    "feasible_lift_any",
    "feasible_lift_any_sampling",
)
"""Feasible proposals counted under each hold rule from one recording (:func:`rule_counts`)."""
CONFIG_COLUMNS = {
    "hold_profile": pl.String,
    "feasible_outcomes": pl.String,
    "rim_angle": pl.String,
    "contact_model": pl.String,
    "grasp_contacts": pl.String,
    "np_history": pl.String,
    "local_moves": pl.Float64,
    "mu": pl.Float64,
    "mass_scale": pl.Float64,
}
"""Settings of ``/run/config`` shown as plain columns (null when a recording predates them)."""

NUMERIC = (
    "feasible",
    "feasible_sampling",
    *RULE_COUNTS,
    "distinct_feasible_accepted",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
    "evals_per_second",
    "wall_seconds",
    "iterations_completed",
)
"""The columns :func:`summarise` averages over seeds."""

FORMATS = ("table", "csv", "json", "parquet")
LAYOUTS = ("table2", "table3")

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


def _load(path: Path) -> _RunMessages:
    """The wanted channels' messages from every intact chunk (one verified pass over the file).

    Raises:
        RecordingError: not an MCAP file, or not written by kamlog.
    """
    topics = (*TOPICS, SEED_TOPIC)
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
        seed_file=SEED_TOPIC in all_topics and "/run/config" not in all_topics,
    )


class _SeedFile(RecordingError):
    """A seed file where a run recording was expected."""


def _payload(message: Any) -> dict[str, Any]:
    return orjson.loads(message) if isinstance(message, (bytes, bytearray, memoryview)) else message


def _frame(messages: list[Any], schema: dict[str, type[pl.DataType]]) -> pl.DataFrame:
    if not messages:
        return pl.DataFrame(schema=schema)
    if isinstance(messages[0], (bytes, bytearray)):
        # The NDJSON reader parses in Rust and keeps only the schema's fields.
        return pl.read_ndjson(io.BytesIO(b"\n".join(messages)), schema=schema)
    return pl.DataFrame([{k: m.get(k) for k in schema} for m in messages], schema=schema, orient="row")


# --------------------------------------------------------------------------------------------------
# One row per run
# --------------------------------------------------------------------------------------------------


def configuration_label(sampler: str, burn_in: int, prior_kind: str, source_burn_in: int | None = None) -> str:
    """The paper's row label of a run: ``RW MCMC``, ``MCMC Kameleon [1000,np]``, ``[0,z from 1000]`` ..."""
    if sampler == "rw":
        return "RW MCMC" if prior_kind in ("rw", "np") else f"RW MCMC [{prior_kind}]"
    if prior_kind == "z":
        return f"MCMC Kameleon [{burn_in},z" + (f" from {source_burn_in}]" if source_burn_in is not None else "]")
    return f"MCMC Kameleon [{burn_in},{prior_kind}]"


def prior_kind(config: dict[str, Any], prior: dict[str, Any], object_name: str) -> str:
    """The paper's prior label (np, p, c, z; rw for an RW run from a random start) of a run."""
    kind = prior.get("kind", "random")
    if kind == "random":
        return "rw" if config.get("sampler") == "rw" else "np"
    if kind == "seed-subsample":
        return "z"
    return "c" if prior.get("source_object") not in (None, object_name) else "p"


def _as_int(value: Any) -> int | None:
    try:
        return None if value is None else int(value)
    except (TypeError, ValueError):
        return None


def _distinct(currents: Iterable[Sequence[float]]) -> int:
    return len({tuple(c) for c in currents})


def run_row(path: str | os.PathLike) -> dict[str, Any]:
    """The statistics of one run recording (see the module docstring for every column).

    Args:
        path: a kamlog run recording (finished or truncated).

    Returns:
        A dict with the columns of :func:`stats_table`.

    Raises:
        RecordingError: not an MCAP file, not kamlog's, a seed file, or a recording without ``/run/config``.
    """
    path = Path(path)
    with guarded(path, "count it"):
        return _run_row(path)


def _run_row(path: Path) -> dict[str, Any]:
    loaded = _load(path)
    if loaded.seed_file:
        raise _SeedFile(f"{path}: a kamlog seed file, not a run recording")
    configs = loaded.messages["/run/config"]
    if not configs:
        if loaded.damaged:
            raise RecordingError(
                f"{path}: damaged, and its /run/config was in a lost chunk: nothing to count ({loaded.damaged})"
            )
        if loaded.truncated:
            raise RecordingError(
                f"{path}: a recording truncated before its first complete chunk (no /run/config): nothing to count"
            )
        raise RecordingError(f"{path}: a kamlog recording without /run/config (not a run recording)")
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
    source_burn_in = _as_int(prior.get("source_burn_in"))

    ev = _frame(loaded.messages["/sim/evaluation"], _EVALUATION)
    acc_messages = loaded.messages["/sampler/acceptance"]
    acc = _frame(acc_messages, _ACCEPTANCE).with_columns(pl.col("log_density").fill_null(-math.inf))
    summaries = loaded.messages["/run/summary"]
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
        "configuration": configuration_label(sampler, burn_in, kind, source_burn_in),
        "source_run": prior.get("source_run"),
        "source_object": prior.get("source_object"),
        "source_burn_in": source_burn_in,
        "iterations": _as_int(config.get("iterations")),
        "iterations_completed": completed,
        "rng_seed": _as_int(config.get("rng_seed")),
        "status": status,  # completed, interrupted, failed (as the run wrote it), truncated or damaged
        "truncated": loaded.truncated,
        **config_columns(config),
        "feasible": n_feasible,
        "feasible_sampling": n_feasible_sampling,
        **rule_counts(loaded.messages["/sim/evaluation"], burn_in),
        "distinct_feasible_accepted": distinct,
        "best_epsilon": None if best is None else float(best),
        "acceptance_burn_in": rate_burn,
        "acceptance_sampling": rate_sampling,
        "ess_log_density": ess,
        "evals_per_second": len(ev) / wall if wall else None,
        "wall_seconds": None if wall is None else float(wall),
    }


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
    frame = _frame(evaluations, _OUTCOMES)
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
    """The :data:`CONFIG_COLUMNS` settings of a run's config (null where the config lacks them)."""
    out: dict[str, Any] = {}
    for key, dtype in CONFIG_COLUMNS.items():
        value = config.get(key)
        if dtype == pl.Float64:
            try:
                value = None if value is None else float(value)
            except (TypeError, ValueError):
                value = None
        out[key] = None if value is None else value if dtype == pl.Float64 else str(value)
    return out


def _ess(log_density: np.ndarray) -> float | None:
    """ESS of log π, or None when the diagnostics refuse the chain (too short, stuck, or −inf in it)."""
    if len(log_density) == 0 or not np.all(np.isfinite(log_density)):
        return None
    try:
        return float(effective_sample_size(log_density))
    except ChainTooShortError:
        return None


def recording_paths(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The ``*.mcap`` files named by ``paths`` (files, or folders searched recursively), sorted per folder.

    Raises:
        KamlogError: a path does not exist.
    """
    found: list[Path] = []
    for given in paths:
        path = Path(given)
        if path.is_dir():
            found.extend(sorted(p for p in path.rglob("*.mcap") if p.is_file()))
        elif path.is_file():
            found.append(path)
        else:
            raise KamlogError(f"{path}: no such file or folder")
    unique: dict[Path, Path] = {}
    for p in found:
        unique.setdefault(p.resolve(), p)  # a file named twice (directly and by its folder) counts once
    return list(unique.values())


def stats_table(paths: Iterable[str | os.PathLike]) -> pl.DataFrame:
    """One row per run recording under ``paths`` (files or folders; seed files are skipped).

    Args:
        paths: recordings and/or folders (searched recursively for ``*.mcap``).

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
            rows.append(row := run_row(path))
            if row["status"] == "damaged":
                warnings.warn(
                    f"{path}: damaged; counted from its intact chunks only ({_load(path).damaged})", stacklevel=2
                )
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


# --------------------------------------------------------------------------------------------------
# Over seeds, and the paper's layouts
# --------------------------------------------------------------------------------------------------


def _object_order(kind: str) -> tuple[str, ...]:
    try:
        from kamlog.sim.objects import LEARNING_OBJECTS, SIMILAR, TRANSFER_OBJECTS
    except ImportError:  # the simulator is optional for analysis; fall back to the paper's names
        return TABLE2_OBJECTS_FALLBACK if kind == "table2" else ()
    learning = tuple(name for name in TABLE2_OBJECTS_FALLBACK if name in LEARNING_OBJECTS)
    learning += tuple(name for name in LEARNING_OBJECTS if name not in learning)
    if kind == "table2":
        return learning
    # Table III's columns are grouped by the learning object they are similar to.
    rank = {name: i for i, name in enumerate(learning)}
    return tuple(sorted(TRANSFER_OBJECTS, key=lambda n: rank.get(SIMILAR.get(n, ""), len(rank))))


def _rank(values: Iterable[str], order: Sequence[str]) -> dict[str, tuple[int, str]]:
    index = {name: i for i, name in enumerate(order)}
    return {v: (index.get(v, len(index)), v) for v in values}


def _configuration_order() -> tuple[str, ...]:
    return TABLE2_ROWS + TABLE3_ROWS


_PRIOR_ORDER = ("rw", "np", "p", "c", "z")


def _configuration_key(label: str) -> tuple:
    """Sort key: the paper's rows first, in order; then other labels by sampler, burn-in and prior."""
    order = _configuration_order()
    if label in order:
        return (0, order.index(label), 0, 0, label)
    match = re.search(r"\[(\d+),(\w+)", label)
    if match is None:
        return (1, 0, 0, 0, label)
    prior = match.group(2)
    rank = _PRIOR_ORDER.index(prior) if prior in _PRIOR_ORDER else len(_PRIOR_ORDER)
    return (1, 1 if label.startswith("MCMC Kameleon") else 0, int(match.group(1)), rank, label)


def summarise(table: pl.DataFrame, by: Sequence[str] = ("object", "configuration")) -> pl.DataFrame:
    """Mean, sd and n over the runs (seeds) of each group.

    Args:
        table: a :func:`stats_table`.
        by: the grouping columns.

    Returns:
        One row per group: the ``by`` columns, ``n`` (runs), ``n_truncated``, and ``<col>_mean`` and
        ``<col>_sd`` (sample standard deviation, null for n = 1) of every :data:`NUMERIC` column;
        sorted by the paper's object and configuration order where those are grouping columns.

    Raises:
        KamlogError: an unknown grouping column.
    """
    by = [by] if isinstance(by, str) else list(by)
    unknown = [c for c in by if c not in table.columns]
    if not by or unknown:
        raise KamlogError(
            f"--by: unknown column(s) {', '.join(unknown) or '(none given)'}; known: {', '.join(table.columns)}"
        )
    numeric = [c for c in NUMERIC if c in table.columns and c not in by]
    aggregates = (
        [pl.len().alias("n"), pl.col("truncated").sum().alias("n_truncated")]
        if "truncated" in table.columns
        else [pl.len().alias("n")]
    )
    for column in numeric:
        values = pl.col(column).cast(pl.Float64)
        aggregates += [values.mean().alias(f"{column}_mean"), values.std(ddof=1).alias(f"{column}_sd")]
    out = table.group_by(by, maintain_order=True).agg(aggregates)
    object_order = _object_order("table2") + _object_order("table3")
    object_key = {name: i for i, name in enumerate(object_order)}

    def key(row: dict) -> tuple:
        parts: list[tuple] = []
        for column in by:
            value = row[column]
            if column == "object":
                parts.append((object_key.get(value, len(object_key)), str(value)))
            elif column == "configuration":
                parts.append(_configuration_key(str(value)))
            else:
                parts.append((value is None, value if value is not None else 0))
        return tuple(parts)

    ranks = sorted(range(len(out)), key=lambda i: key(out.row(i, named=True)))
    return out[ranks]


def _cell(mean: float | None, sd: float | None, n: int, truncated: int, integer: bool) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        text = "–"
    elif n == 1 or sd is None:  # sd is None when only one run has a value (e.g. best ε of one run)
        text = f"{round(mean)}" if integer else f"{mean:.4g}"
    elif integer:
        text = f"{mean:.1f} ± {sd:.1f}"
    else:
        text = f"{mean:.4g} ± {sd:.2g}"
    return text + ("†" if truncated else "")


def layout(table: pl.DataFrame, kind: str = "table2", *, value: str = "feasible") -> pl.DataFrame:
    """The paper's layout: rows = configurations (paper order), columns = objects (paper order).

    Table II holds the learning rows (RW MCMC, Kameleon [b, np] and [b, p]); Table III the transfer
    rows (Kameleon [b, c] and [0, z]). Objects the catalogue does not know (a user mesh, an analytic
    target) follow the catalogue's, alphabetically; only objects and rows present in ``table`` appear.

    Args:
        table: a :func:`stats_table`.
        kind: ``"table2"`` or ``"table3"``.
        value: the numeric column shown (default: feasible proposals over the whole run).

    Returns:
        A frame of strings: ``configuration`` and one column per object. A cell is the plain value
        for a single run, ``mean ± sd`` over several runs (seeds), ``–`` when empty, and ends with
        ``†`` when it includes truncated runs.

    Raises:
        KamlogError: unknown layout or value column, or no run of that table in ``table``.
    """
    if kind not in LAYOUTS:
        raise KamlogError(f"--layout: must be table2 or table3 (got {kind!r})")
    if value not in table.columns or value not in NUMERIC:
        raise KamlogError(
            f"--value: {value!r} is not a numeric stats column; use one "
            f"of {', '.join(c for c in NUMERIC if c in table.columns)}"
        )
    kinds = ("rw", "np", "p") if kind == "table2" else ("c", "z")
    rows = table.filter(pl.col("prior_kind").is_in(kinds))
    if rows.is_empty():
        label = "RW MCMC / Kameleon [b,np] / [b,p]" if kind == "table2" else "Kameleon [b,c] / [0,z]"
        raise KamlogError(f"--layout {kind}: none of the {len(table)} run(s) is a {label} run")
    groups = summarise(rows, by=("object", "configuration"))
    objects = [o for o in _object_order(kind) if o in set(groups["object"])]
    objects += sorted(set(groups["object"]) - set(objects))
    configurations = sorted(set(groups["configuration"]), key=_configuration_key)
    integer = table.schema[value].is_integer()
    cells: dict[tuple[str, str], str] = {}
    for g in groups.iter_rows(named=True):
        cells[(g["configuration"], g["object"])] = _cell(
            g[f"{value}_mean"], g[f"{value}_sd"], g["n"], g.get("n_truncated", 0), integer
        )
    data = {"configuration": configurations}
    for obj in objects:
        data[obj] = [cells.get((c, obj), "–") for c in configurations]
    return pl.DataFrame(data, schema=dict.fromkeys(data, pl.String))


# --------------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------------


def report(
    paths: Iterable[str | os.PathLike],
    *,
    by: Sequence[str] | None = None,
    layout_kind: str | None = None,
    value: str = "feasible",
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """What ``kamlog stats`` shows: the run table, grouped by ``by``, or pivoted into a paper layout.

    Returns:
        ``(shown, runs)``: the frame to print and the per-run table it came from.

    Raises:
        KamlogError: bad paths or recordings, both ``by`` and ``layout_kind``, an unknown column or layout.
    """
    if by and layout_kind:
        raise KamlogError("--by and --layout: a layout groups by object and configuration itself; give one")
    if layout_kind is not None and layout_kind not in LAYOUTS:
        raise KamlogError(f"--layout: must be table2 or table3 (got {layout_kind!r})")
    runs = stats_table(paths)
    if layout_kind:
        return layout(runs, layout_kind, value=value), runs
    if by:
        return summarise(runs, by), runs
    return runs, runs


RUN_DISPLAY = (
    "run",
    "object",
    "configuration",
    "rng_seed",
    "status",
    "iterations_completed",
    "feasible",
    "feasible_sampling",
    "distinct_feasible_accepted",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
    "evals_per_second",
)
"""The columns of a run table shown on a terminal (the csv/json/parquet outputs hold all of them)."""
SUMMARY_DISPLAY = (
    "feasible",
    "feasible_sampling",
    "distinct_feasible_accepted",
    "best_epsilon",
    "acceptance_burn_in",
    "acceptance_sampling",
    "ess_log_density",
)


def display_frame(df: pl.DataFrame) -> pl.DataFrame:
    """A narrower view for a terminal: key columns of a run table, ``mean ± sd`` cells of a summary."""
    if "n" in df.columns and any(c.endswith("_mean") for c in df.columns):
        by = [c for c in df.columns if c not in ("n", "n_truncated") and not c.endswith(("_mean", "_sd"))]
        columns: dict[str, list] = {c: df[c].to_list() for c in by}
        columns["n"] = df["n"].to_list()
        truncated = df["n_truncated"].to_list() if "n_truncated" in df.columns else [0] * len(df)
        for name in SUMMARY_DISPLAY:
            if f"{name}_mean" not in df.columns:
                continue
            integer = name in ("feasible", "feasible_sampling", "distinct_feasible_accepted")
            columns[name] = [
                _cell(m, s, n, t, integer)
                for m, s, n, t in zip(df[f"{name}_mean"], df[f"{name}_sd"], df["n"], truncated, strict=True)
            ]
        return pl.DataFrame(columns)
    if "run" in df.columns and "feasible" in df.columns:
        return df.select([c for c in RUN_DISPLAY if c in df.columns])
    return df


def format_table(
    df: pl.DataFrame, fmt: str = "table", out: str | os.PathLike | None = None, *, force: bool = False
) -> str | None:
    """Render a stats frame as text, or write it to a file.

    Args:
        df: any frame from this module.
        fmt: ``table`` (aligned text), ``csv``, ``json`` (a list of row objects) or ``parquet``.
        out: the output file; None returns the text (``parquet`` needs a file).
        force: overwrite an existing ``out``.

    Returns:
        The text when ``out`` is None, else None.

    Raises:
        KamlogError: unknown format, parquet without a file, or ``out`` exists without ``force``;
            ``RecordingWriteError`` when ``out`` cannot be written.
    """
    if fmt not in FORMATS:
        raise KamlogError(f"--format: must be one of {', '.join(FORMATS)} (got {fmt!r})")
    out = check_output(out, force=force)
    if fmt == "parquet":
        if out is None:
            raise KamlogError("--format parquet: writes a binary file; give -o FILE")
        write_whole(out, df.write_parquet)
        return None
    if fmt == "csv":
        text = df.write_csv()
    elif fmt == "json":
        text = orjson.dumps(df.to_dicts(), option=orjson.OPT_INDENT_2).decode() + "\n"
    else:
        with pl.Config(
            tbl_rows=-1,
            tbl_cols=-1,
            tbl_width_chars=10_000,
            fmt_str_lengths=200,
            tbl_hide_column_data_types=True,
            tbl_hide_dataframe_shape=True,
            float_precision=4,
        ):
            text = str(df) + "\n"
    if out is None:
        return text
    write_whole(out, lambda tmp: tmp.write_text(text))
    return None


__all__ = [
    "CONFIG_COLUMNS",
    "FORMATS",
    "LAYOUTS",
    "NUMERIC",
    "RULE_COUNTS",
    "TABLE2_ROWS",
    "TABLE3_ROWS",
    "check_output",
    "config_columns",
    "configuration_label",
    "display_frame",
    "format_table",
    "layout",
    "prior_kind",
    "recording_paths",
    "report",
    "rule_counts",
    "run_row",
    "stats_table",
    "summarise",
]

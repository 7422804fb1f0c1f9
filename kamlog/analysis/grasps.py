"""The distinct feasible grasps of runs: feasible evaluations clustered by pose (``kamlog grasps``).

:func:`cluster` maps an (n, 7) array of poses and their ε to cluster labels by deterministic leader
clustering: ranked by ε (ties by order), a leader takes every unclustered pose within the
:class:`Tolerance` (``position`` metres, ``angle`` degrees; q and −q are one rotation), and no member is
farther than the tolerance from its best-ε leader. :func:`distinct_count` is the ``distinct_feasible`` count
of ``kamlog stats``, so the two always agree. :func:`grasps` lists one row per cluster of the recordings'
feasible evaluations (the executed pose when recorded, else the proposed one) as a polars frame; bad
arguments or recordings are a ``KamlogError``. The defaults (1 cm, 10°) and the columns: docs/exports.md.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import polars as pl
from scipy.spatial import cKDTree

from kamlog import channels
from kamlog.errors import KamlogError, RecordingError

TOPICS = (
    channels.RUN_CONFIG.topic,
    channels.RUN_SUMMARY.topic,
    channels.EVALUATION.topic,
    channels.PROPOSAL.topic,
    channels.CONTACTS.topic,
)
"""The channels a grasp listing is read from."""


@dataclass(frozen=True)
class Tolerance:
    """When two feasible poses are one grasp (docs/exports.md explains the defaults).

    Attributes:
        position: the largest distance (m) between the grasp-frame origins.
        angle: the largest angle (degrees) of the rotation between the two orientations.
    """

    position: float = 0.01
    angle: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position) and self.position >= 0):
            raise KamlogError(f"--position-tolerance: must be a distance ≥ 0 in m (got {self.position!r})")
        if not (math.isfinite(self.angle) and 0 <= self.angle <= 180):
            raise KamlogError(f"--angle-tolerance: must be an angle in [0, 180] degrees (got {self.angle!r})")

    def describe(self) -> str:
        """``"1 cm, 10°"``: how the tolerance is printed beside the counts."""
        return f"{self.position * 100:g} cm, {self.angle:g}°"


DEFAULT_TOLERANCE = Tolerance()


def _unit_quaternions(poses: np.ndarray) -> np.ndarray:
    q = poses[:, 3:7]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def cluster(poses: np.ndarray, epsilon: np.ndarray, tolerance: Tolerance = DEFAULT_TOLERANCE) -> np.ndarray:
    """Leader clustering of poses by position and orientation (see docs/exports.md).

    Args:
        poses: (n, 7) grasp poses (x, y, z, qw, qx, qy, qz); the quaternions need not be unit or sign-fixed.
        epsilon: (n,) their ε; the best one leads its cluster.
        tolerance: the position and angle tolerance.

    Returns:
        (n,) cluster labels 0, 1, ...: cluster 0 is led by the best pose, cluster 1 by the best pose
        outside cluster 0, and so on.
    """
    poses = np.asarray(poses, float).reshape(-1, 7)
    epsilon = np.asarray(epsilon, float).reshape(-1)
    n = len(poses)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    quats = _unit_quaternions(poses)
    # |q1·q2| ≥ cos(angle / 2) is the angle test, with q and −q the same rotation
    min_dot = math.cos(math.radians(tolerance.angle) / 2)
    tree = cKDTree(poses[:, :3])
    # best ε first; ties keep the recording's order (stable sort), so the labels are deterministic
    order = np.argsort(-np.nan_to_num(epsilon, nan=-np.inf), kind="stable")
    label = 0
    for leader in order:
        if labels[leader] >= 0:
            continue
        near = np.asarray(tree.query_ball_point(poses[leader, :3], r=tolerance.position), dtype=np.int64)
        near = near[labels[near] < 0]
        # rounding must not drop the leader itself from its own cluster
        same = (np.abs(quats[near] @ quats[leader]) >= min_dot - 1e-12) | (near == leader)
        labels[near[same]] = label
        label += 1
    return labels


def distinct_count(poses: np.ndarray, epsilon: np.ndarray, tolerance: Tolerance = DEFAULT_TOLERANCE) -> int:
    """The number of distinct grasps among feasible poses: the clusters of :func:`cluster`."""
    labels = cluster(poses, epsilon, tolerance)
    return int(labels.max() + 1) if len(labels) else 0


# --------------------------------------------------------------------------------------------------
# The feasible evaluations of one run
# --------------------------------------------------------------------------------------------------


def _json(value: Any) -> Any:
    return orjson.loads(value) if isinstance(value, str) else value


def _matrix(pose: np.ndarray) -> np.ndarray:
    """The 4×4 homogeneous transform of a pose (x, y, z, unit qw, qx, qy, qz)."""
    from kamlog.sim.poses import quat_to_matrix

    out = np.eye(4)
    out[:3, :3] = quat_to_matrix(pose[3:7])
    out[:3, 3] = pose[:3]
    return out


def _signed(quats: np.ndarray) -> np.ndarray:
    """Unit quaternions with w ≥ 0 (the simulator's convention)."""
    quats = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    return np.where(quats[:, :1] < 0, -quats, quats)


def feasible_evaluations(recording, path: Path) -> tuple[pl.DataFrame, dict[str, Any]]:
    """The feasible evaluations of a read recording with the pose each was executed at.

    Returns:
        ``(frame, config)``: one row per feasible evaluation (iteration, epsilon, lift_outcome,
        lift_slip, pose as a 7-list, pose_source, joint_angles, contacts) and the run's config.

    Raises:
        RecordingError: not a run recording (a seed file, no ``/run/config``).
    """
    if channels.SEED_HISTORY.topic in recording and channels.RUN_CONFIG.topic not in recording:
        raise _SeedFile(f"{path}: a kamlog seed file, not a run recording")
    head = recording.get(channels.RUN_CONFIG.topic) if channels.RUN_CONFIG.topic in recording else None
    if head is None or len(head) == 0:
        if recording.damaged:
            lost = channels.RUN_CONFIG.topic
            raise RecordingError(f"{path}: damaged, and its {lost} was in a lost chunk: nothing to list")
        if recording.truncated:
            raise RecordingError(
                f"{path}: a recording truncated before its first complete chunk (no {channels.RUN_CONFIG.topic}): "
                "nothing to list"
            )
        raise RecordingError(f"{path}: a kamlog recording without {channels.RUN_CONFIG.topic} (not a run recording)")
    row = head.row(0, named=True)
    from kamlog.analysis.run_labels import run_configuration

    config = _json(row["config"]) or {}
    obj = _json(row.get("object")) or {}
    object_name = str(obj.get("name") if obj else config.get("target", "grasp"))
    configuration = run_configuration(config, _json(row.get("prior")) or {}, object_name)
    config["_object_name"], config["_configuration"] = object_name, configuration
    empty = pl.DataFrame(
        schema={
            "iteration": pl.Int64,
            "epsilon": pl.Float64,
            "lift_outcome": pl.String,
            "lift_slip": pl.Float64,
            "pose": pl.List(pl.Float64),
            "pose_source": pl.String,
            "proposed": pl.List(pl.Float64),
            "joint_angles": pl.List(pl.Float64),
            "contacts": pl.List(pl.String),
        }
    )
    ev = recording.get(channels.EVALUATION.topic) if channels.EVALUATION.topic in recording else None
    if ev is None or len(ev) == 0:
        return empty, config
    ev = ev.filter(pl.col("feasible").fill_null(False) & (pl.col("reason") != "analytic"))
    if len(ev) == 0:
        return empty, config
    for column, dtype in (("lift_outcome", pl.String), ("lift_slip", pl.Float64)):
        if column not in ev.columns:  # recordings made before the lift test
            ev = ev.with_columns(pl.lit(None, dtype=dtype).alias(column))
    poses = recording[channels.PROPOSAL.topic].select(
        "iteration", pl.col("proposed_pose").alias("pose"), pl.col("proposed_pose").alias("proposed")
    )
    poses = poses.with_columns(pl.lit("proposed").alias("pose_source"))
    if "executed_pose" in ev.columns:  # the executed pose where the evaluation records one
        executed = ev.select("iteration", "executed_pose").filter(pl.col("executed_pose").list.len() == 7)
        poses = (
            poses.join(executed, on="iteration", how="left", maintain_order="left")
            .with_columns(
                pl.when(pl.col("executed_pose").is_not_null())
                .then(pl.lit("executed"))
                .otherwise(pl.col("pose_source"))
                .alias("pose_source"),
                pl.coalesce("executed_pose", "pose").alias("pose"),
            )
            .drop("executed_pose")
        )
    frame = ev.select("iteration", "epsilon", "lift_outcome", "lift_slip", "joint_angles").join(
        poses, on="iteration", how="inner", maintain_order="left"
    )
    contacts = recording.get(channels.CONTACTS.topic) if channels.CONTACTS.topic in recording else None
    if contacts is not None and len(contacts):
        touched = contacts.select(
            "iteration",
            pl.col("contacts")
            .list.eval(pl.element().struct.field("finger") + "." + pl.element().struct.field("link"))
            .alias("contacts"),
        )
        frame = frame.join(touched, on="iteration", how="left", maintain_order="left")
    else:
        frame = frame.with_columns(pl.lit(None, dtype=pl.List(pl.String)).alias("contacts"))
    frame = frame.filter(pl.col("pose").list.len() == 7)  # a pose lost in a damaged chunk cannot be listed
    return frame.select(empty.columns).cast(dict(empty.schema)), config


class _SeedFile(RecordingError):
    """A seed file where a run recording was expected."""


def _read_run(path: Path):
    from kamlog.recording import read
    from kamlog.recording.guard import guarded

    with guarded(path, "list its grasps"):
        recording = read(path, topics=[*TOPICS, channels.SEED_HISTORY.topic])
        frame, config = feasible_evaluations(recording, path)
    return recording, frame, config


# --------------------------------------------------------------------------------------------------
# The listing
# --------------------------------------------------------------------------------------------------

JOINTS = ("knuckle", "finger_12", "finger_13", "finger_22", "finger_23", "thumb_2", "thumb_3")
"""The 7 actuated joints of the SDH (``kamlog.sim.scene.ACTUATORS``), the ``joint_*`` columns; the
recorded ``finger_21`` always equals the knuckle (a joint equality) and is left out."""
_HINGE_INDEX = (0, 2, 3, 4, 5, 6, 7)  # the ACTUATORS' places in the 8 recorded HINGES

SCHEMA: dict[str, Any] = {
    "run": pl.String,
    "path": pl.String,
    "object": pl.String,
    "configuration": pl.String,
    "cluster": pl.Int64,
    "first_iteration": pl.Int64,
    "iteration": pl.Int64,
    "size": pl.Int64,
    "epsilon": pl.Float64,
    "lift_outcome": pl.String,
    "lift_slip": pl.Float64,
    "pose_source": pl.String,
    "proposed_pose": pl.String,
    **dict.fromkeys(("x", "y", "z", "qw", "qx", "qy", "qz"), pl.Float64),
    **dict.fromkeys(("palm_x", "palm_y", "palm_z", "palm_qw", "palm_qx", "palm_qy", "palm_qz"), pl.Float64),
    "grasp_matrix": pl.String,
    "palm_matrix": pl.String,
    **{f"joint_{name}": pl.Float64 for name in JOINTS},
    "fingers": pl.String,
    "links": pl.String,
    "position_tolerance": pl.Float64,
    "angle_tolerance": pl.Float64,
}
"""The columns of :func:`grasps`: see its docstring."""


def _run_grasps(path: Path, frame: pl.DataFrame, config: dict[str, Any], tolerance: Tolerance) -> list[dict]:
    from kamlog.sim.scene import GRASP_FRAME_OFFSET

    if len(frame) == 0:
        return []
    poses = np.asarray(frame["pose"].to_list(), float)
    poses[:, 3:] = _signed(poses[:, 3:])
    epsilon = frame["epsilon"].to_numpy().astype(float)
    labels = cluster(poses, epsilon, tolerance)
    iterations = frame["iteration"].to_numpy()
    rows = []
    for label in range(int(labels.max()) + 1):
        members = np.flatnonzero(labels == label)
        best = members[np.argsort(-epsilon[members], kind="stable")[0]]
        pose = poses[best]
        grasp = _matrix(pose)
        palm = grasp.copy()
        palm[:3, 3] -= GRASP_FRAME_OFFSET * grasp[:3, 2]  # the palm base, 15 cm back along the approach
        joints = frame["joint_angles"][int(best)]
        joints = list(joints) if joints is not None else []
        touched = frame["contacts"][int(best)]
        touched = sorted(set(touched)) if touched is not None else []
        row = {
            "run": path.stem,
            "path": str(path),
            "object": config["_object_name"],
            "configuration": config["_configuration"],
            "cluster": label,
            "first_iteration": int(iterations[members].min()),
            "iteration": int(iterations[best]),
            "size": len(members),
            "epsilon": float(epsilon[best]),
            "lift_outcome": frame["lift_outcome"][int(best)],
            "lift_slip": frame["lift_slip"][int(best)],
            "pose_source": frame["pose_source"][int(best)],
            # the proposal g the grasp was executed from: the run's configuration re-evaluates it exactly
            "proposed_pose": orjson.dumps(list(frame["proposed"][int(best)])).decode(),
            **dict(zip(("x", "y", "z", "qw", "qx", "qy", "qz"), pose.tolist(), strict=True)),
            **dict(
                zip(
                    ("palm_x", "palm_y", "palm_z", "palm_qw", "palm_qx", "palm_qy", "palm_qz"),
                    [*palm[:3, 3].tolist(), *pose[3:].tolist()],  # the palm turns with the grasp frame
                    strict=True,
                )
            ),
            "grasp_matrix": orjson.dumps(grasp.tolist()).decode(),
            "palm_matrix": orjson.dumps(palm.tolist()).decode(),
            **{
                f"joint_{name}": (float(joints[i]) if len(joints) > i else None)
                for name, i in zip(JOINTS, _HINGE_INDEX, strict=True)
            },
            "fingers": ",".join(sorted({t.split(".")[0] for t in touched} - {"palm"})),
            "links": ",".join(touched),
            "position_tolerance": tolerance.position,
            "angle_tolerance": tolerance.angle,
        }
        rows.append(row)
    return rows


def grasps(
    paths: str | os.PathLike | Iterable[str | os.PathLike],
    *,
    tolerance: Tolerance = DEFAULT_TOLERANCE,
    top: int | None = None,
    min_epsilon: float | None = None,
    object_name: str | None = None,
) -> pl.DataFrame:
    """The distinct feasible grasps of runs, one row per grasp (``kamlog grasps``).

    Each run's feasible evaluations are clustered on their own (:func:`cluster`); a cluster is
    represented by its best-ε member.

    Args:
        paths: run recordings and/or folders (searched recursively for ``*.mcap``; seed files skipped).
        tolerance: the clustering tolerance (recorded in the ``*_tolerance`` columns).
        top: keep the ``top`` best grasps (by ε) over all runs.
        min_epsilon: keep grasps with ε ≥ this.
        object_name: list the runs of this object only.

    Returns:
        A polars DataFrame with the :data:`SCHEMA` columns, best ε first: run, path, object;
        cluster (the run's cluster number, 0 = its best grasp); first_iteration (the first
        iteration any member was found), iteration (the representative's), size (members);
        epsilon, lift_outcome, lift_slip; pose_source (``executed`` or ``proposed``); the
        grasp-frame pose x … qz and the palm pose palm_x … palm_qz in the object frame, and both as
        4×4 matrices in JSON (``grasp_matrix``, ``palm_matrix``); the final angles of the 7
        actuated joints (``joint_*``, rad); the fingers in contact and the links in contact
        (``finger.link``, comma-separated).

    Raises:
        KamlogError: as :func:`kamlog.analysis.stats_table`: a missing path, a named file that is not
            a usable run recording, or no run recording at all; only runs of analytic targets (they
            have no grasps); no run of ``object_name``. A damaged recording is listed from its intact
            chunks with a warning; an unusable file found in a folder is skipped with one, a run of an
            analytic target silently (with a warning when named).
    """
    from kamlog.analysis.inputs import recording_paths

    if top is not None and top < 1:
        raise KamlogError(f"--top: must be at least 1 (got {top})")
    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    named = {Path(p).resolve() for p in paths if Path(p).is_file()}
    rows: list[dict] = []
    found = 0
    analytic: list[tuple[Path, str]] = []  # the analytic runs met, and their targets
    others: set[str] = set()  # the objects of runs left out by object_name
    for path in recording_paths(paths):
        try:
            recording, frame, config = _read_run(path)
        except _SeedFile:
            if path.resolve() in named:
                raise
            continue
        except RecordingError as exc:
            if path.resolve() in named:
                raise
            warnings.warn(f"{exc}; skipped", stacklevel=2)
            continue
        if config.get("target", "grasp") != "grasp":
            analytic.append((path, config["_object_name"]))
            continue
        if object_name is not None and config["_object_name"] != object_name:
            others.add(config["_object_name"])
            continue
        found += 1
        if recording.damaged:
            warnings.warn(f"{recording.describe_damage()}; listed from its intact chunks only", stacklevel=2)
        rows.extend(_run_grasps(path, frame, config, tolerance))
    where = ", ".join(map(str, paths)) or "(no paths)"
    if not found and others:
        raise KamlogError(f"--object {object_name}: no run of it in {where} (runs of {', '.join(sorted(others))})")
    if not found and analytic:
        targets = ", ".join(sorted({target for _, target in analytic}))
        raise KamlogError(f"{where}: an analytic target has no grasps (runs of {targets})")
    if not found:
        raise KamlogError(f"{where}: no run recordings (*.mcap) found")
    for path, target in analytic:
        if path.resolve() in named:
            warnings.warn(f"{path}: an analytic target ({target}) has no grasps; skipped", stacklevel=2)
    table = listing(rows)
    if min_epsilon is not None:
        table = table.filter(pl.col("epsilon") >= min_epsilon)
    if top is not None:
        table = table.head(top)
    return table


def listing(rows: list[dict]) -> pl.DataFrame:
    """Grasp rows (:func:`recording_grasps`) as the :func:`grasps` table: :data:`SCHEMA`, best ε first."""
    table = pl.DataFrame(rows, schema=SCHEMA, orient="row")
    return table.sort(["epsilon", "run", "cluster"], descending=[True, False, False], maintain_order=True)


def recording_grasps(path: str | os.PathLike, recording, tolerance: Tolerance = DEFAULT_TOLERANCE) -> list[dict]:
    """The distinct feasible grasps of one grasp run already read (with at least :data:`TOPICS`), as rows
    of :func:`listing`; for a caller that reads each recording once for several uses (``kamlog report``).

    Raises:
        RecordingError: not a run recording.
    """
    from kamlog.recording.guard import guarded

    path = Path(path)
    with guarded(path, "list its grasps"):
        frame, config = feasible_evaluations(recording, path)
    return _run_grasps(path, frame, config, tolerance)


def messages_grasps(
    path: str | os.PathLike, messages: dict[str, list], tolerance: Tolerance = DEFAULT_TOLERANCE
) -> list[dict]:
    """:func:`recording_grasps` from a run's raw messages (JSON bytes by topic, with :data:`TOPICS`), as
    :func:`kamlog.analysis.run_rows.stats_table` hands them to ``each=``: only the feasible evaluations and
    their proposals and contacts are parsed, and the file is not read again (``kamlog report``)."""
    from kamlog.analysis.inputs import messages_frame

    floats = pl.List(pl.Float64)
    evaluations = messages.get(channels.EVALUATION.topic, [])
    flags = messages_frame(evaluations, {"feasible": pl.Boolean, "reason": pl.String})
    rows = np.flatnonzero((flags["feasible"].fill_null(False) & (flags["reason"] != "analytic")).to_numpy())
    schema = {"iteration": pl.Int64, "feasible": pl.Boolean, "reason": pl.String, "epsilon": pl.Float64,
              "lift_outcome": pl.String, "lift_slip": pl.Float64, "joint_angles": floats,
              "executed_pose": floats}  # fmt: skip
    ev = messages_frame([evaluations[r] for r in rows], schema)
    wanted = set(ev["iteration"].to_list())

    def feasible_only(topic: str, fields: dict) -> pl.DataFrame:
        raw = messages.get(topic, [])
        iterations = messages_frame(raw, {"iteration": pl.Int64})["iteration"].to_list()
        return messages_frame([m for m, i in zip(raw, iterations, strict=True) if i in wanted], fields)

    head = orjson.loads(messages[channels.RUN_CONFIG.topic][0]) if messages.get(channels.RUN_CONFIG.topic) else {}
    text = {k: v if isinstance(v, str) or v is None else orjson.dumps(v).decode() for k, v in head.items()}
    found = {
        channels.RUN_CONFIG.topic: pl.DataFrame([text]) if text else pl.DataFrame(),
        channels.EVALUATION.topic: ev,
        channels.PROPOSAL.topic: feasible_only(
            channels.PROPOSAL.topic, {"iteration": pl.Int64, "proposed_pose": floats}
        ),
        channels.CONTACTS.topic: feasible_only(
            channels.CONTACTS.topic,
            {"iteration": pl.Int64, "contacts": pl.List(pl.Struct({"finger": pl.String, "link": pl.String}))},
        ),
    }
    return recording_grasps(path, _Frames(found), tolerance)


class _Frames(dict):
    """Frames by topic, read as a :class:`kamlog.recording.Recording` of an intact file."""

    damaged = False
    truncated = False


DISPLAY = (
    "run",
    "object",
    "cluster",
    "epsilon",
    "lift_outcome",
    "size",
    "first_iteration",
    "lift_slip",
    "x",
    "y",
    "z",
    "qw",
    "qx",
    "qy",
    "qz",
    "fingers",
)
"""The columns ``kamlog grasps`` shows on a terminal (the csv/json/parquet outputs hold all of them), in the
order a narrow terminal keeps them after the run: ε first."""


def display_frame(table: pl.DataFrame) -> pl.DataFrame:
    """The terminal view of a grasp listing."""
    return table.select([c for c in DISPLAY if c in table.columns])


def terminal_table(table: pl.DataFrame, *, wide: bool = False) -> Any:
    """What ``kamlog grasps`` prints for a listing: every column with ``wide``, else :data:`DISPLAY` fitted
    to the terminal in that order (a :class:`kamlog.analysis.terminal.TerminalTable`)."""
    from kamlog.analysis.terminal import TerminalTable

    return TerminalTable(table if wide else display_frame(table), keep=1)


def seed_of(table: pl.DataFrame, source: str) -> Any:
    """The listed grasps as a ``chain`` seed (:class:`kamlog.seeds.Seed`) for ``kamlog run --seed-file``.

    The states are the listed grasp-frame poses, best first; a run seeded with it starts at one of
    them (row [b, c] on another object, [b, p] on the same one).

    Raises:
        KamlogError: the listing is empty, or holds runs of more than one object.
    """
    from kamlog.seeds import Seed

    if len(table) == 0:
        raise KamlogError("--seed-out: no feasible grasp to write (the seed file needs at least one state)")
    objects = table["object"].unique(maintain_order=True).to_list()
    if len(objects) > 1:
        raise KamlogError(
            f"--seed-out: the {len(table)} grasps listed are of {len(objects)} objects ({', '.join(objects)}) and a "
            f"seed holds one object's; pick one with --object (e.g. --object {objects[0]})"
        )
    runs = table["run"].unique(maintain_order=True).to_list()
    states = table.select("x", "y", "z", "qw", "qx", "qy", "qz").to_numpy().astype(float)
    return Seed(
        kind="chain",
        states=states,
        source_path=source,
        source_run=runs[0] if len(runs) == 1 else f"{len(runs)} runs",
        source_config={
            "grasps": {
                "runs": runs,
                "position_tolerance": float(table["position_tolerance"][0]),
                "angle_tolerance": float(table["angle_tolerance"][0]),
            }
        },
        object=objects[0],
        sampler="grasps",
        burn_in=0,
        iterations=len(states),
        kernel_width=None,
        nu2=None,
        status="completed",
    )

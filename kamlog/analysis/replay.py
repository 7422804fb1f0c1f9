"""Replay a recording in Rerun: the object, the hand at every evaluated pose, proposals, chain, contacts, series.

Rerun cannot decode kamlog's JSON channels (``reference/mcap-rerun.md`` §2), so this module maps
them, following STYLE.md item 11: entity paths mirror the MCAP topics, everything per iteration sits on
one ``iteration`` sequence timeline, static scene data is logged ``static=True``, and per-iteration
data goes in whole columns through ``send_columns`` (a 5000-iteration run is a few dozen calls, not
tens of thousands of ``log`` calls).

Entities (DESIGN.md, "Replay (Rerun)"):

- ``/object/model/mesh`` (Mesh3D) and ``/object/model/rim_points`` (Points3D), static;
- ``/sampler/proposal``: the position of every proposal g* (first three coordinates), coloured by
  its evaluation: feasible grasps from yellow (small ε) to green (the run's best ε), infeasible grey,
  diverged (log π = −inf) red; for analytic targets accepted blue, rejected grey. The blueprint shows
  all proposals up to the time cursor;
- ``/sampler/acceptance/chain``: one segment per accepted move (LineStrips3D; accumulated up to the
  cursor this is the accepted chain path) and ``/sampler/acceptance/current`` (the chain's state);
- ``/sim/evaluation/hand``: the SDH at the evaluated pose (Transform3D of the palm: the grasp frame
  g sits 0.15 m out along the palm axis), with a static palm box and the fingers as capsule-like
  line strips (knuckle → proximal joint → distal joint → tip) at the evaluation's final joint angles,
  computed by MuJoCo forward kinematics (``mj_kinematics``) on ``kamlog/sim/assets/sdh.xml``, once
  per distinct set of angles. Evaluations that never simulated are drawn in the open preshape;
- ``/sim/contacts/points`` and ``/sim/contacts/forces``: the contact points of each simulated
  evaluation coloured by finger, and arrows along the contact normal (hand into object) with length
  proportional to the normal force (the largest force of the run → 3 cm);
- time series: ``/sampler/temperature`` (T_j), ``/sampler/acceptance/log_density`` (log π of the
  chain's state) and ``/sim/evaluation/log_density`` (of the proposal; −inf shown as a gap),
  ``/sampler/acceptance/rate`` (running acceptance rate) and ``/sim/evaluation/feasible_count``
  (cumulative feasible proposals; grasp runs only);
- ``/sampler/subsample``: a text event and the frozen z (first three coordinates) when z freezes;
- ``/run/config``: a text document describing the run.

Analytic recordings (``--target gaussian|banana``) have no object or hand: proposals and chain use
the first three coordinates of the state.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from kamlog.analysis.outputs import check_output, write_whole
from kamlog.errors import KamlogError
from kamlog.recording import Recording, read

if TYPE_CHECKING:  # rerun is imported where it is used: importing kamlog.analysis stays cheap
    import rerun as rr
    import rerun.blueprint as rrb

TIMELINE = "iteration"
CONTACT_ARROW_LENGTH = 0.03
"""Length (m) of the contact arrow of the run's largest normal force."""
FINGER_COLOURS = {"thumb": (230, 80, 60), "finger_1": (60, 140, 230), "finger_2": (240, 180, 40), "palm": (160, 160, 160)}
_GREY = np.array([150, 150, 150, 110], np.uint8)
_RED = np.array([220, 40, 40, 200], np.uint8)


# --------------------------------------------------------------------------------------------------
# Frames → arrays
# --------------------------------------------------------------------------------------------------


def _matrix(series: pl.Series, width: int | None = None) -> np.ndarray:
    """A list column of equal-length rows as a float (n, width) array; nulls and short rows → NaN."""
    rows = series.to_list()
    width = width or max((len(r) for r in rows if r is not None), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        if r is not None and len(r):
            k = min(width, len(r))
            out[i, :k] = r[:k]
    return out


def _xyz(states: np.ndarray) -> np.ndarray:
    """The first three coordinates of states (zero-padded for targets of dimension < 3)."""
    out = np.zeros((len(states), 3))
    k = min(3, states.shape[1]) if states.ndim == 2 else 0
    out[:, :k] = states[:, :k]
    return out


def _iterations(recording: Recording) -> pl.DataFrame:
    """One row per iteration (the proposals), joined with its evaluation, decision and temperature."""
    proposal = recording["/sampler/proposal"].select("iteration", "current", "proposed", "proposed_pose")
    evaluation = recording["/sim/evaluation"].select(
        "iteration", "feasible", "reason", "epsilon", pl.col("log_density").alias("proposal_log_density"), "joint_angles"
    )
    acceptance = recording["/sampler/acceptance"].select(
        "iteration", "accepted", pl.col("current").alias("state"), "log_density"
    )
    temperature = recording["/sampler/temperature"].select("iteration", "temperature")
    frame = proposal.join(evaluation, on="iteration", how="left")
    frame = frame.join(acceptance, on="iteration", how="left").join(temperature, on="iteration", how="left")
    return frame.sort("iteration")


def _run_config(recording: Recording) -> tuple[dict, dict, dict]:
    frame = recording.get("/run/config") if "/run/config" in recording else None
    if frame is None or frame.is_empty():
        if "/seed/history" in recording:
            raise KamlogError(f"{recording.path}: a kamlog seed file, not a run recording")
        if recording.truncated:
            raise KamlogError(f"{recording.path}: a recording truncated before its first complete chunk (no /run/config): nothing to replay")
        raise KamlogError(f"{recording.path}: a kamlog recording without /run/config (not a run recording)")
    row = frame.row(0, named=True)

    def parse(value):
        return json.loads(value) if isinstance(value, str) else value or {}

    return parse(row["config"]), parse(row["object"]), parse(row["prior"])


# --------------------------------------------------------------------------------------------------
# The hand
# --------------------------------------------------------------------------------------------------


class HandModel:
    """Forward kinematics of the SDH (``sdh.xml``) for drawing: finger polylines in the palm frame.

    Attributes:
        palm_half_sizes, palm_centre: the palm box (palm frame, m).
        grasp_offset: distance of the grasp frame from the palm base along the palm z axis (m).
        open_angles: the 8 hinge angles drawn for an evaluation without joint angles.
    """

    _CHAINS = (
        ("thumb", ("thumb_1", "thumb_2", "thumb_3"), "thumb_tip"),
        ("finger_1", ("finger_11", "finger_12", "finger_13"), "finger_1_tip"),
        ("finger_2", ("finger_21", "finger_22", "finger_23"), "finger_2_tip"),
    )

    def __init__(self, preshape: str = "centric") -> None:
        import mujoco

        from kamlog.sim.scene import GRASP_FRAME_OFFSET, HINGES, hand_spec

        self._mujoco = mujoco
        self.model = hand_spec().compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._hinge_qpos = np.array([m.jnt_qposadr[m.joint(name).id] for name in HINGES])
        self._bodies = [[m.body(b).id for b in bodies] for _, bodies, _ in self._CHAINS]
        self._sites = [m.site(site).id for _, _, site in self._CHAINS]
        palm = m.geom("palm")
        self.palm_half_sizes = np.array(palm.size[:3], float)
        self.palm_centre = np.array(palm.pos, float)
        self.grasp_offset = float(GRASP_FRAME_OFFSET)
        self.fingers = tuple(name for name, _, _ in self._CHAINS)
        self.open_angles = self._open(preshape, HINGES)

    @staticmethod
    def _open(preshape: str, hinges: tuple[str, ...]) -> np.ndarray:
        try:
            from kamlog.sim.grasp import PRESHAPES

            shape = PRESHAPES[preshape]
            knuckle, (proximal, distal) = shape.knuckle, shape.open
        except (ImportError, KeyError):  # the grasp module is optional for drawing: straight fingers
            knuckle, proximal, distal = math.pi / 3, 0.0, 0.0
        values = {"knuckle": knuckle, "finger_21": knuckle}
        return np.array([values.get(h, proximal if h.endswith(("12", "22", "_2")) else distal) for h in hinges])

    def finger_points(self, angles: np.ndarray) -> np.ndarray:
        """Finger polylines for each row of ``angles`` (n, 8): (n, 3 fingers, 4 points, 3) in the palm frame."""
        angles = np.asarray(angles, float)
        unique, inverse = np.unique(angles, axis=0, return_inverse=True)
        table = np.empty((len(unique), 3, 4, 3))
        m, d, mj = self.model, self.data, self._mujoco
        for u, row in enumerate(unique):
            d.qpos[self._hinge_qpos] = row
            mj.mj_kinematics(m, d)
            for f, bodies in enumerate(self._bodies):
                table[u, f, :3] = d.xpos[bodies]
                table[u, f, 3] = d.site_xpos[self._sites[f]]
        return table[np.asarray(inverse).ravel()]


def _palm_transforms(poses: np.ndarray, grasp_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Palm translations and xyzw quaternions of grasp-frame poses (n, 7: x, y, z, qw, qx, qy, qz)."""
    quat = poses[:, 3:7] / np.linalg.norm(poses[:, 3:7], axis=1, keepdims=True)
    w, x, y, z = quat.T
    # The palm z axis (third column of the rotation matrix); the grasp frame is offset along it.
    axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    return poses[:, :3] - grasp_offset * axis, np.stack([x, y, z, w], axis=1)


# --------------------------------------------------------------------------------------------------
# Logging
# --------------------------------------------------------------------------------------------------


def _proposal_colours(frame: pl.DataFrame, grasp: bool) -> np.ndarray:
    n = len(frame)
    colours = np.tile(_GREY, (n, 1))
    if not grasp:
        colours[frame["accepted"].fill_null(False).to_numpy()] = (60, 120, 230, 220)
        return colours
    feasible = (frame["feasible"].fill_null(False) & (frame["reason"] != "analytic")).to_numpy()
    epsilon = frame["epsilon"].fill_null(0.0).to_numpy()
    if feasible.any():
        t = epsilon[feasible] / max(epsilon[feasible].max(), 1e-12)
        low, high = np.array([250, 220, 30]), np.array([20, 200, 70])
        colours[feasible, :3] = ((1 - t)[:, None] * low + t[:, None] * high).astype(np.uint8)
        colours[feasible, 3] = 255
    diverged = np.isneginf(frame["proposal_log_density"].fill_null(-math.inf).to_numpy())
    colours[diverged & ~feasible] = _RED
    return colours


def _describe(config: dict, obj: dict, prior: dict, recording: Recording) -> str:
    summary = recording.get("/run/summary")
    status = "truncated" if recording.truncated or summary is None or summary.is_empty() else summary["status"][-1]
    lines = [
        f"# {Path(str(recording.path)).stem if recording.path else 'run'}",
        "",
        f"- object: **{obj.get('name', config.get('target'))}** (target {config.get('target')})",
        f"- sampler: {config.get('sampler')}, burn-in {config.get('burn_in')}, {config.get('iterations')} iterations",
        f"- prior: {prior.get('kind', 'random')}" + (f" from {prior.get('source_run')} ({prior.get('source_object')})" if prior.get("source_run") else ""),
        f"- annealing: {config.get('annealing')}, T0 {config.get('t0')}, TN {config.get('tn')}",
        f"- seed: {config.get('rng_seed')}; status: {status}",
        "",
        "```json",
        json.dumps(config, indent=2),
        "```",
    ]
    return "\n".join(lines)


def log_recording(stream: rr.RecordingStream, recording: Recording) -> dict[str, int]:
    """Log a recording into a Rerun stream (a file, a viewer, a notebook: whatever ``stream`` sends to).

    Args:
        stream: a ``rerun.RecordingStream``.
        recording: a recording read with :func:`kamlog.recording.read`.

    Returns:
        ``{entity path: rows sent}`` for the per-iteration entities (static entities count 1).

    Raises:
        KamlogError: not a run recording, or one without iterations.
    """
    import rerun as rr

    config, obj, prior = _run_config(recording)
    grasp = config.get("target", "grasp") == "grasp"
    frame = _iterations(recording)
    if frame.is_empty():
        raise KamlogError(f"{recording.path}: the recording holds no iterations (no /sampler/proposal messages)")
    iterations = frame["iteration"].to_numpy()
    index = [rr.TimeColumn(TIMELINE, sequence=iterations)]
    n = len(iterations)
    rows: dict[str, int] = {}

    def columns(entity: str, cols, idx=None) -> None:
        stream.send_columns(entity, indexes=idx or index, columns=cols)

    stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    stream.log("/run/config", rr.TextDocument(_describe(config, obj, prior, recording), media_type=rr.MediaType.MARKDOWN), static=True)

    # Object (static).
    model = recording.get("/object/model")
    scale = 0.004
    if grasp and model is not None and not model.is_empty():
        m = model.row(0, named=True)
        vertices = np.asarray(m["vertices"], np.float32)
        faces = np.asarray(m["faces"], np.uint32)
        stream.log("/object/model/mesh", rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces,
                                                   vertex_normals=_vertex_normals(vertices, faces),
                                                   albedo_factor=[205, 180, 150, 255]), static=True)
        rims = np.asarray(m["rim_points"], np.float32).reshape(-1, 3)
        stream.log("/object/model/rim_points", rr.Points3D(rims, radii=0.0025, colors=[230, 30, 30]), static=True)
        rows["/object/model/mesh"] = rows["/object/model/rim_points"] = 1

    # Proposals, coloured by feasibility and ε.
    proposed = _matrix(frame["proposed"])
    poses = _matrix(frame["proposed_pose"], 7) if grasp else None
    positions = _xyz(proposed)
    if poses is not None:
        valid_pose = np.isfinite(poses).all(axis=1)
        positions[valid_pose] = poses[valid_pose, :3]
    if not grasp:
        extent = np.nanmax(np.ptp(np.nan_to_num(positions), axis=0)) if n > 1 else 1.0
        scale = 0.004 * max(float(extent), 1e-9)
    columns("/sampler/proposal", rr.Points3D.columns(positions=positions, colors=_proposal_colours(frame, grasp), radii=np.full(n, scale)))
    rows["/sampler/proposal"] = n

    # The accepted chain: one segment (previous state → new state) per accepted move.
    before, after = _xyz(_matrix(frame["current"])), _xyz(_matrix(frame["state"]))
    accepted = frame["accepted"].fill_null(False).to_numpy()
    segments = np.stack([before[accepted], after[accepted]], axis=1)
    columns("/sampler/acceptance/chain", [
        *rr.LineStrips3D.columns(strips=segments).partition(accepted.astype(np.int32)),
        *rr.LineStrips3D.columns(colors=np.tile([255, 255, 255, 200], (n, 1)), radii=np.full(n, scale / 3)),
    ])
    columns("/sampler/acceptance/current", rr.Points3D.columns(positions=after, colors=np.tile([255, 255, 255], (n, 1)), radii=np.full(n, 2 * scale)))
    rows["/sampler/acceptance/chain"] = rows["/sampler/acceptance/current"] = n

    # Time series.
    def series(entity: str, values: np.ndarray, name: str, colour) -> None:
        stream.log(entity, rr.SeriesLines(names=name, colors=[colour]), static=True)
        values = np.where(np.isfinite(values), values, np.nan)  # −inf → a gap in the plot
        columns(entity, rr.Scalars.columns(scalars=values))
        rows[entity] = n

    series("/sampler/temperature", frame["temperature"].fill_null(np.nan).to_numpy(), "T", (230, 120, 30))
    series("/sampler/acceptance/log_density", frame["log_density"].fill_null(-math.inf).to_numpy(), "log π (chain)", (60, 120, 230))
    series("/sim/evaluation/log_density", frame["proposal_log_density"].fill_null(-math.inf).to_numpy(), "log π (proposal)", (150, 150, 150))
    series("/sampler/acceptance/rate", np.cumsum(accepted) / np.arange(1, n + 1), "acceptance rate", (120, 60, 200))
    if grasp:
        feasible = (frame["feasible"].fill_null(False) & (frame["reason"] != "analytic")).to_numpy()
        series("/sim/evaluation/feasible_count", np.cumsum(feasible).astype(float), "feasible proposals", (20, 180, 70))

    _log_subsample(stream, recording, scale)
    if poses is not None:  # the grasp target
        rows.update(_log_hand(stream, frame, poses, index, config.get("preshape", "centric")))
        rows.update(_log_contacts(stream, recording, iterations, index))
    return rows


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (so the mesh is shaded smoothly)."""
    normals = np.zeros_like(vertices, dtype=np.float64)
    if len(faces):
        tri = vertices[faces].astype(np.float64)
        face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        for k in range(3):
            np.add.at(normals, faces[:, k], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(length > 0, length, 1.0)).astype(np.float32)


def _log_subsample(stream, recording: Recording, scale: float) -> None:
    import rerun as rr

    sub = recording.get("/sampler/subsample")
    if sub is None or sub.is_empty():
        return
    final = sub.filter(pl.col("kind") == "final")
    for row in final.iter_rows(named=True):
        z = np.asarray(row["states"] or [], float)
        stream.set_time(TIMELINE, sequence=int(row["iteration"]))
        stream.log("/sampler/subsample", rr.TextLog(
            f"z frozen at iteration {row['iteration']}: {len(z)} states, kernel width {row['kernel_width']:.4g}, ν² {row['nu2']:.4g}",
            level=rr.TextLogLevel.INFO))
        if len(z):
            stream.log("/sampler/subsample/z", rr.Points3D(_xyz(z.reshape(len(z), -1)), radii=1.5 * scale, colors=[200, 60, 200]))
    stream.reset_time()


def _log_hand(stream, frame: pl.DataFrame, poses: np.ndarray, index, preshape: str) -> dict[str, int]:
    import rerun as rr

    try:
        hand = HandModel(preshape)
    except ImportError:  # pragma: no cover - mujoco is a dependency; the scene module may be missing
        return {}
    n = len(frame)
    valid = np.isfinite(poses).all(axis=1)
    safe = np.where(valid[:, None], poses, [0, 0, 0, 1, 0, 0, 0])
    translation, quaternion = _palm_transforms(safe, hand.grasp_offset)
    # A proposal that was no pose (a zero quaternion) hides the hand at that iteration.
    scale = np.where(valid, 1.0, 0.0)[:, None].repeat(3, axis=1)
    stream.send_columns("/sim/evaluation/hand", indexes=index, columns=rr.Transform3D.columns(
        translation=translation, quaternion=quaternion, scale=scale))
    stream.log("/sim/evaluation/hand/palm", rr.Boxes3D(half_sizes=[hand.palm_half_sizes], centers=[hand.palm_centre],
                                                       colors=[90, 90, 100], fill_mode=rr.components.FillMode.Solid), static=True)
    angles = _matrix(frame["joint_angles"], 8)
    missing = ~np.isfinite(angles).all(axis=1)
    angles[missing] = hand.open_angles
    points = hand.finger_points(angles)  # (n, 3, 4, 3)
    feasible = (frame["feasible"].fill_null(False) & (frame["reason"] != "analytic")).to_numpy()
    colours = np.where(feasible[:, None], [40, 200, 90, 255], [170, 170, 180, 255]).astype(np.uint8)
    stream.send_columns("/sim/evaluation/hand/fingers", indexes=index, columns=[
        *rr.LineStrips3D.columns(strips=points.reshape(n * 3, 4, 3), colors=np.repeat(colours, 3, axis=0),
                                 radii=np.full(n * 3, 0.012)).partition(np.full(n, 3)),
    ])
    return {"/sim/evaluation/hand": n, "/sim/evaluation/hand/fingers": n, "/sim/evaluation/hand/palm": 1}


def _log_contacts(stream, recording: Recording, iterations: np.ndarray, index) -> dict[str, int]:
    import rerun as rr

    contacts = recording.get("/sim/contacts")
    if contacts is None or contacts.is_empty():
        return {}
    by_iteration = dict(zip(contacts["iteration"].to_list(), contacts["contacts"].to_list()))
    lengths = np.zeros(len(iterations), np.int64)
    positions, normals, forces, colours = [], [], [], []
    for i, j in enumerate(iterations.tolist()):
        for c in by_iteration.get(j) or ():
            positions.append(c["position"])
            normals.append(c["normal"])
            forces.append(c["normal_force"])
            colours.append(FINGER_COLOURS.get(c["finger"], (200, 200, 200)))
            lengths[i] += 1
    positions = np.asarray(positions, float).reshape(-1, 3)
    normals = np.asarray(normals, float).reshape(-1, 3)
    forces = np.asarray(forces, float)
    colours = np.asarray(colours, np.uint8).reshape(-1, 3)
    largest = forces.max() if len(forces) else 1.0
    vectors = normals * (forces / max(largest, 1e-12) * CONTACT_ARROW_LENGTH)[:, None]
    stream.send_columns("/sim/contacts/points", indexes=index, columns=rr.Points3D.columns(
        positions=positions, colors=colours, radii=np.full(len(positions), 0.003)).partition(lengths))
    stream.send_columns("/sim/contacts/forces", indexes=index, columns=rr.Arrows3D.columns(
        origins=positions, vectors=vectors, colors=colours).partition(lengths))
    return {"/sim/contacts/points": len(iterations), "/sim/contacts/forces": len(iterations)}


# --------------------------------------------------------------------------------------------------
# Blueprint and the entry point
# --------------------------------------------------------------------------------------------------


def blueprint(grasp: bool = True) -> rrb.Blueprint:
    """The default layout: a 3D view (all proposals and the chain up to the cursor; the hand, contacts and
    state at the cursor) beside the time series."""
    import rerun.blueprint as rrb

    history = rrb.VisibleTimeRanges(timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
    contents = ["+ /sampler/proposal", "+ /sampler/acceptance/chain", "+ /sampler/acceptance/current", "+ /sampler/subsample/z"]
    if grasp:
        contents += ["+ /object/**", "+ /sim/evaluation/hand/**", "+ /sim/contacts/**"]
    plots = [
        rrb.TimeSeriesView(name="Temperature T", origin="/sampler/temperature"),
        rrb.TimeSeriesView(name="log π", contents=["+ /sampler/acceptance/log_density", "+ /sim/evaluation/log_density"]),
        rrb.TimeSeriesView(name="Acceptance rate", origin="/sampler/acceptance/rate"),
    ]
    if grasp:
        plots.append(rrb.TimeSeriesView(name="Feasible proposals", origin="/sim/evaluation/feasible_count"))
    side = rrb.Vertical(*plots, rrb.Tabs(rrb.TextDocumentView(name="Run", origin="/run/config"), rrb.TextLogView(name="Events", origin="/sampler/subsample")))
    view = rrb.Spatial3DView(name="Grasps" if grasp else "Chain (first 3 coordinates)", origin="/", contents=contents,
                             overrides={"/sampler/proposal": history, "/sampler/acceptance/chain": history})
    return rrb.Blueprint(rrb.Horizontal(view, side, column_shares=[3, 2]), collapse_panels=True)


def default_output(path: str | os.PathLike) -> Path:
    """``run.rrd`` next to ``run.mcap``."""
    return Path(path).with_suffix(".rrd")


def replay(
    path: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    spawn: bool = False,
    serve: bool = False,
    force: bool = False,
) -> Path | str | None:
    """Replay a recording in Rerun.

    Args:
        path: a kamlog run recording (a truncated one is replayed up to its last complete chunk).
        out: the ``.rrd`` file (default: next to the recording, ``run.rrd``); not with ``spawn`` or ``serve``.
        spawn: send to a newly spawned native viewer instead of a file.
        serve: serve a web viewer (gRPC server + web viewer, opened in a browser); the caller keeps
            the process alive while it is watched.
        force: overwrite an existing ``out``.

    Returns:
        The ``.rrd`` path written, the gRPC URL with ``serve``, or None with ``spawn``.

    Raises:
        KamlogError: not a kamlog run recording, no iterations, ``out`` exists without ``force``, or
            both ``spawn`` and ``serve``; ``RecordingWriteError`` when ``out`` cannot be written.
    """
    import rerun as rr

    if spawn and serve:
        raise KamlogError("--spawn and --serve: choose one viewer")
    if (spawn or serve) and out is not None:
        raise KamlogError("-o and --spawn/--serve: write a file or open a viewer, not both")
    path = Path(path)
    to_file = not (spawn or serve)
    target = Path(out) if out is not None else default_output(path)
    if to_file:
        if target.resolve() == path.resolve():
            raise KamlogError(f"{target}: is the recording itself; choose another output")
        check_output(target, force=force)
    recording = read(path)
    config, _, _ = _run_config(recording)
    grasp = config.get("target", "grasp") == "grasp"
    bp = blueprint(grasp)
    stream = rr.RecordingStream("kamlog", recording_id=path.stem)
    # Only the iteration timeline: no wall-clock stamps, so one recording always replays the same.
    stream.set_log_time_enabled(False)
    stream.set_log_tick_enabled(False)
    url = None
    if spawn:
        stream.spawn(default_blueprint=bp)
    elif serve:
        url = stream.serve_grpc(default_blueprint=bp)
        rr.serve_web_viewer(connect_to=url)
    else:
        # The .rrd is built in memory and written by us, not by rr.save: on a full disk rerun's file
        # sink logs the error and its flush hangs; a Python write raises an error we can word.
        rrd = rr.binary_stream(stream)  # = stream.binary_stream(), which rerun aliases in a way mypy rejects
        stream.send_blueprint(bp, make_active=False, make_default=True)  # what save(default_blueprint=) does
    log_recording(stream, recording)
    stream.flush()
    if spawn or serve:
        return url
    data = rrd.read(flush=True)
    stream.disconnect()
    if data is None:
        raise KamlogError(f"{target}: the Rerun stream gave no data to write")
    write_whole(target, lambda tmp: tmp.write_bytes(data))  # no partial .rrd, also on a full disk
    return target


__all__ = ["HandModel", "blueprint", "default_output", "log_recording", "replay"]

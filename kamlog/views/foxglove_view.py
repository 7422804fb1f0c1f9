"""The scene (``kamlog.views.scene``) in Foxglove's schemas, through foxglove-sdk: the export and the live server.

:class:`FoxgloveAdapter` logs a :class:`~kamlog.views.scene.RunScene` and its iteration batches as SceneUpdate,
FrameTransforms and PosesInFrame messages (frames ``world`` ⊃ ``object`` ⊃ ``hand``) plus JSON ``/series``,
``/run/config`` and ``/run/summary`` to the sinks of one ``foxglove.Context`` (an MCAP file, a WebSocket
server). :func:`export` is ``kamlog replay --to foxglove``: ``RUN.foxglove.mcap`` (:func:`default_output`),
iteration j stamped ``start + (j + 1) · ITERATION_NS``, the recording's metadata copied. :data:`LAYOUT_PATH`
is a layout for these topics. foxglove-sdk missing is a ``KamlogError`` with :data:`INSTALL_HINT`; so are a
non-run recording and an ``out`` in the way. The topic table: docs/views.md.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from kamlog import channels
from kamlog.errors import KamlogError
from kamlog.views import scene as sc
from kamlog.views import style as st
from kamlog.views.scene import IterationBatch, RunScene

INSTALL_HINT = "foxglove-sdk is not installed; install it with: pip install 'kamlog[foxglove]'"
ITERATION_NS = 10_000_000
"""Spacing of iterations in an export's timeline (ns)."""
LAYOUT_PATH = Path(__file__).with_name("foxglove_layout.json")

SERIES_SCHEMA = {
    "title": "kamlog.Series",
    "type": "object",
    "properties": {
        "iteration": {"type": "integer"},
        "temperature": {"type": ["number", "null"]},
        "chain_log_density": {"type": ["number", "null"], "description": "log π of the chain's state (null: −inf)"},
        "proposal_log_density": {"type": ["number", "null"], "description": "log π of the proposal (null: −inf)"},
        "acceptance_rate": {"type": "number"},
        "feasible_count": {"type": ["number", "null"], "description": "cumulative feasible proposals (grasp runs)"},
    },
}


def require_foxglove():
    """The foxglove-sdk module, or a KamlogError saying in one line how to install it."""
    try:
        import foxglove
        import foxglove.messages
    except ImportError:
        raise KamlogError(INSTALL_HINT) from None
    return foxglove


def _colour(m, rgba: Sequence[float]):
    r, g, b = (float(c) / 255 for c in rgba[:3])
    return m.Color(r=r, g=g, b=b, a=float(rgba[3]) / 255 if len(rgba) > 3 else 1.0)


def _vector(m, v):
    x, y, z = (float(c) for c in v)
    return m.Vector3(x=x, y=y, z=z)


def _quaternion(m, q_xyzw):
    x, y, z, w = (float(c) for c in q_xyzw)
    return m.Quaternion(x=x, y=y, z=z, w=w)


def _pose(m, position, quaternion_xyzw=(0.0, 0.0, 0.0, 1.0)):
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
    return m.Pose(position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(x=qx, y=qy, z=qz, w=qw))


def _timestamp(m, ns: int):
    return m.Timestamp(sec=int(ns // 1_000_000_000), nsec=int(ns % 1_000_000_000))


def _x_to(direction: np.ndarray) -> np.ndarray:
    """xyzw quaternions rotating +x onto each unit direction (n, 3) (Foxglove arrows point along +x)."""
    d = direction / np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    w = 1.0 + d[:, 0]
    q = np.stack([np.zeros(len(d)), -d[:, 2], d[:, 1], w], axis=1)
    opposite = w < 1e-9
    q[opposite] = (0.0, 0.0, 1.0, 0.0)  # −x: half a turn about z
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _pose_quaternions(poses: np.ndarray) -> np.ndarray:
    """xyzw of the (w, x, y, z) quaternions in poses (n, 7), normalised; identity where missing."""
    q = poses[:, [4, 5, 6, 3]].copy()
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    bad = ~np.isfinite(norm[:, 0]) | (norm[:, 0] < 1e-12)
    q[bad] = (0, 0, 0, 1)
    norm[bad] = 1.0
    return q / norm


def _finite_or_none(value: float):
    return float(value) if math.isfinite(value) else None


class FoxgloveAdapter:
    """Logs a :class:`RunScene` and its :class:`IterationBatch` es to foxglove-sdk channels of one context.

    Args:
        context: the ``foxglove.Context`` whose sinks (an MCAP file, a WebSocket server) receive them.

    Attributes:
        counts: ``{topic: messages logged}``.
    """

    def __init__(self, context) -> None:
        fg = require_foxglove()
        from foxglove import channels as ch

        self.m = fg.messages
        self.counts: dict[str, int] = {}
        scene = (
            channels.SCENE_OBJECT,
            channels.SCENE_HAND,
            channels.SCENE_PROPOSALS,
            channels.SCENE_CHAIN,
            channels.SCENE_CONTACTS,
        )
        self._scene = {t: ch.SceneUpdateChannel(t, context=context) for t in scene}
        self._tf = ch.FrameTransformsChannel(channels.TRANSFORMS, context=context)
        self._poses = {
            t: ch.PosesInFrameChannel(t, context=context)
            for t in (channels.POSES_PROPOSAL, channels.POSES_CHAIN, channels.POSES_SUBSAMPLE)
        }
        self._series = fg.Channel(channels.SERIES, schema=SERIES_SCHEMA, context=context)
        from kamlog.recording import load_schemas

        schemas = load_schemas()
        self._run = {
            t: fg.Channel(t, schema=schemas[t], context=context)
            for t in (channels.RUN_CONFIG.topic, channels.RUN_SUMMARY.topic)
        }
        self._recent = None

    def _log(self, channel, topic: str, message, log_time: int) -> None:
        channel.log(message, log_time=int(log_time))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _scene_update(self, topic: str, entities: list, log_time: int) -> None:
        self._log(self._scene[topic], topic, self.m.SceneUpdate(entities=entities), log_time)

    def static(self, scene: RunScene, log_time: int) -> None:
        """The run's config, the frames, the object and its rims."""
        m = self.m
        self.run_payload(channels.RUN_CONFIG.topic, scene.config, log_time)
        stamp = _timestamp(m, log_time)
        self._log(
            self._tf,
            channels.TRANSFORMS,
            m.FrameTransforms(
                transforms=[
                    m.FrameTransform(
                        timestamp=stamp,
                        parent_frame_id="world",
                        child_frame_id="object",
                        translation=m.Vector3(x=0, y=0, z=0),
                        rotation=m.Quaternion(x=0, y=0, z=0, w=1),
                    )
                ]
            ),
            log_time,
        )
        if scene.vertices is None:
            return
        assert scene.faces is not None and scene.rim_points is not None  # the scene sets them with the vertices
        points = [m.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in scene.vertices.tolist()]
        mesh = m.TriangleListPrimitive(
            pose=_pose(m, (0, 0, 0)),
            points=points,
            color=_colour(m, st.OBJECT_COLOUR),
            indices=[int(i) for i in scene.faces.ravel().tolist()],
        )
        size = m.Vector3(x=2 * st.RIM_RADIUS, y=2 * st.RIM_RADIUS, z=2 * st.RIM_RADIUS)
        rim = _colour(m, st.RIM_COLOUR)
        rims = [m.SpherePrimitive(pose=_pose(m, p), size=size, color=rim) for p in scene.rim_points.tolist()]
        self._scene_update(
            channels.SCENE_OBJECT,
            [
                m.SceneEntity(timestamp=stamp, frame_id="object", id="object", triangles=[mesh]),
                m.SceneEntity(timestamp=stamp, frame_id="object", id="rim_points", spheres=rims),
            ],
            log_time,
        )

    def run_payload(self, topic: str, payload: Mapping[str, Any], log_time: int) -> None:
        """``/run/config`` or ``/run/summary`` as recorded (JSON, kamlog's schema)."""
        self._log(self._run[topic], topic, _jsonable(payload), log_time)

    def batch(
        self, scene: RunScene, b: IterationBatch, log_times: Sequence[int], *, window_ns: int, latest_only: bool = False
    ) -> None:
        """Every per-iteration message of the batch.

        Args:
            scene: the static scene.
            b: the batch.
            log_times: one log time (ns) per iteration of the batch.
            window_ns: how long an infeasible proposal or a chain segment stays drawn (the recent window).
            latest_only: the hand, its transform, contacts and poses only for the batch's last iteration
                (a live view: each replaces the previous, and a viewer updated 5 times a second shows only
                the last; building them all would cost the run time). Proposals, chain and series in full.
        """
        m = self.m
        lifetime = m.Duration(sec=int(window_ns // 1_000_000_000), nsec=int(window_ns % 1_000_000_000))
        forever = m.Duration(sec=0, nsec=0)
        scale = scene.scale
        proposal_q = _pose_quaternions(b.poses) if scene.grasp else np.tile([0, 0, 0, 1.0], (len(b), 1))
        state_q = _pose_quaternions(b.state_poses) if scene.grasp else proposal_q
        colours = [_colour(m, c) for c in b.colours.tolist()]
        chain_colour = _colour(m, st.CHAIN_COLOUR)
        hand = scene.hand
        if hand is not None and b.fingers is not None:
            palm = m.CubePrimitive(
                pose=_pose(m, hand.palm_centre),
                size=_vector(m, 2 * hand.palm_half_sizes),
                color=_colour(m, st.PALM_COLOUR),
            )
        starts = np.concatenate([[0], np.cumsum(b.contact_counts)]) if b.contact_counts is not None else None
        if starts is not None:
            # _contacts sets every contact column with the counts.
            assert b.contact_positions is not None and b.contact_normals is not None and b.contact_vectors is not None
            if len(b.contact_positions):
                arrow_q = _x_to(b.contact_normals)
                arrow_length = np.linalg.norm(b.contact_vectors, axis=1)
        last = len(b) - 1
        for i, (j, t) in enumerate(zip(b.iterations.tolist(), log_times, strict=False)):
            t = int(t)
            stamp = _timestamp(m, t)
            current = not latest_only or i == last
            radius = float(b.radii[i])
            size = m.Vector3(x=2 * radius, y=2 * radius, z=2 * radius)
            self._scene_update(
                channels.SCENE_PROPOSALS,
                [
                    m.SceneEntity(
                        timestamp=stamp,
                        frame_id="object",
                        id=f"proposal/{j}",
                        lifetime=forever if b.feasible[i] else lifetime,
                        spheres=[m.SpherePrimitive(pose=_pose(m, b.positions[i]), size=size, color=colours[i])],
                    )
                ],
                t,
            )
            if b.accepted[i]:
                a, c = b.before[i], b.states[i]
                self._scene_update(
                    channels.SCENE_CHAIN,
                    [
                        m.SceneEntity(
                            timestamp=stamp,
                            frame_id="object",
                            id=f"chain/{j}",
                            lifetime=lifetime,
                            lines=[
                                m.LinePrimitive(
                                    type=m.LinePrimitiveLineType.LineStrip,
                                    pose=_pose(m, (0, 0, 0)),
                                    thickness=2 * st.CHAIN_RADIUS * scale,
                                    color=chain_colour,
                                    points=[
                                        m.Point3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                                        m.Point3(x=float(c[0]), y=float(c[1]), z=float(c[2])),
                                    ],
                                )
                            ],
                        )
                    ],
                    t,
                )
            series = {"iteration": int(j), **{k: _finite_or_none(v[i]) for k, v in b.series.items()}}
            self._log(self._series, channels.SERIES, series, t)
            if not current:
                continue
            self._log(
                self._poses[channels.POSES_PROPOSAL],
                channels.POSES_PROPOSAL,
                m.PosesInFrame(timestamp=stamp, frame_id="object", poses=[_pose(m, b.positions[i], proposal_q[i])]),
                t,
            )
            self._log(
                self._poses[channels.POSES_CHAIN],
                channels.POSES_CHAIN,
                m.PosesInFrame(timestamp=stamp, frame_id="object", poses=[_pose(m, b.states[i], state_q[i])]),
                t,
            )
            if hand is not None and b.fingers is not None:
                # _hand sets the palm transforms, visibility and finger colours with the fingers.
                assert b.palm_translation is not None and b.palm_quaternion is not None
                assert b.hand_visible is not None and b.finger_colours is not None
                self._log(
                    self._tf,
                    channels.TRANSFORMS,
                    m.FrameTransforms(
                        transforms=[
                            m.FrameTransform(
                                timestamp=stamp,
                                parent_frame_id="object",
                                child_frame_id="hand",
                                translation=_vector(m, b.palm_translation[i]),
                                rotation=_quaternion(m, b.palm_quaternion[i]),
                            )
                        ]
                    ),
                    t,
                )
                fingers = []
                if b.hand_visible[i]:
                    finger_colour = _colour(m, b.finger_colours[i])
                    fingers = [
                        m.LinePrimitive(
                            type=m.LinePrimitiveLineType.LineStrip,
                            pose=_pose(m, (0, 0, 0)),
                            thickness=2 * st.FINGER_RADIUS,
                            color=finger_colour,
                            points=[m.Point3(x=p[0], y=p[1], z=p[2]) for p in finger.tolist()],
                        )
                        for finger in b.fingers[i]
                    ]
                self._scene_update(
                    channels.SCENE_HAND,
                    [
                        m.SceneEntity(
                            timestamp=stamp,
                            frame_id="hand",
                            id="hand",
                            cubes=[palm] if b.hand_visible[i] else [],
                            lines=fingers,
                        )
                    ],
                    t,
                )
            if starts is not None:
                # _contacts sets every contact column with the counts.
                assert b.contact_colours is not None
                assert b.contact_positions is not None and b.contact_vectors is not None
                arrows, spheres = [], []
                contact_size = m.Vector3(x=2 * st.CONTACT_RADIUS, y=2 * st.CONTACT_RADIUS, z=2 * st.CONTACT_RADIUS)
                for k in range(starts[i], starts[i + 1]):
                    colour = _colour(m, b.contact_colours[k])
                    length = float(arrow_length[k])
                    tail = b.contact_positions[k] - b.contact_vectors[k]
                    arrows.append(
                        m.ArrowPrimitive(
                            pose=_pose(m, tail, arrow_q[k]),
                            shaft_length=0.75 * length,
                            shaft_diameter=2 * st.ARROW_RADIUS,
                            head_length=0.25 * length,
                            head_diameter=4 * st.ARROW_RADIUS,
                            color=colour,
                        )
                    )
                    spheres.append(
                        m.SpherePrimitive(pose=_pose(m, b.contact_positions[k]), size=contact_size, color=colour)
                    )
                self._scene_update(
                    channels.SCENE_CONTACTS,
                    [m.SceneEntity(timestamp=stamp, frame_id="object", id="contacts", arrows=arrows, spheres=spheres)],
                    t,
                )
        for event in b.frozen:
            t = int(log_times[int(np.searchsorted(b.iterations, event.iteration))]) if len(b) else 0
            self._log(
                self._poses[channels.POSES_SUBSAMPLE],
                channels.POSES_SUBSAMPLE,
                m.PosesInFrame(
                    timestamp=_timestamp(m, t), frame_id="object", poses=[_pose(m, p) for p in event.positions.tolist()]
                ),
                t,
            )


def _jsonable(value):
    """A payload as JSON values: numpy arrays → lists, non-finite floats → None (JSON has no −inf)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if hasattr(value, "to_list"):  # a polars Series inside a row
        return _jsonable(value.to_list())
    return value


def _start_ns(config_payload: Mapping[str, Any]) -> int:
    try:
        return int(datetime.fromisoformat(str(config_payload.get("started_at"))).timestamp() * 1e9)
    except (TypeError, ValueError):
        return 0


def export(
    path: str | os.PathLike, out: str | os.PathLike | None = None, *, force: bool = False
) -> tuple[Path, dict[str, int]]:
    """``kamlog replay RUN.mcap --to foxglove``: the run's scene as an MCAP file in Foxglove's schemas.

    Args:
        path: a kamlog run recording.
        out: the output (default ``RUN.foxglove.mcap`` next to the recording).
        force: overwrite an existing ``out``.

    Returns:
        ``(out, {topic: messages})``.

    Raises:
        KamlogError: foxglove-sdk missing, not a run recording, ``out`` exists without ``force`` or is the
            recording itself.
    """
    fg = require_foxglove()
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from kamlog.outputs import check_output
    from kamlog.recording import iter_messages, read
    from kamlog.views.scene import scene_from_recording

    path = Path(path)
    target = Path(out) if out is not None else default_output(path)
    check_output(target, force=force, inputs=[path], what="recording")
    recording = read(path)
    scene, batch = scene_from_recording(recording)
    raw = {
        topic: payload
        for topic, payload, _ in iter_messages(path, [channels.RUN_CONFIG.topic, channels.RUN_SUMMARY.topic])
    }
    scene.config = raw.get(channels.RUN_CONFIG.topic, scene.config)
    start = _start_ns(scene.config)
    times = start + (batch.iterations + 1) * ITERATION_NS

    context = fg.Context()
    partial = target.with_name(f".{target.name}.partial")
    options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=1 << 20)
    try:
        with fg.open_mcap(partial, allow_overwrite=True, context=context, writer_options=options) as writer:
            adapter = FoxgloveAdapter(context)
            for name, values in recording.metadata.items():
                writer.write_metadata(name, {str(k): str(v) for k, v in dict(values).items()})
            adapter.static(scene, start)
            adapter.batch(scene, batch, times.tolist(), window_ns=sc.RECENT_ITERATIONS * ITERATION_NS)
            if channels.RUN_SUMMARY.topic in raw:
                adapter.run_payload(
                    channels.RUN_SUMMARY.topic, raw[channels.RUN_SUMMARY.topic], int(times[-1]) + ITERATION_NS
                )
        os.replace(partial, target)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        from kamlog.errors import RecordingWriteError

        raise RecordingWriteError(f"{target}: cannot write ({exc.strerror or exc})") from exc
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return target, adapter.counts


def default_output(path: str | os.PathLike) -> Path:
    """``run.foxglove.mcap`` next to ``run.mcap``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.foxglove.mcap")


def layout():
    """The Foxglove layout for these topics (what ``foxglove_layout.json`` holds), built with ``foxglove.layouts``."""
    require_foxglove()
    import foxglove.layouts as fl

    shown = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    three_d = fl.ThreeDeePanel(
        title="Grasps",
        config=fl.ThreeDeeConfig(
            follow_tf="object",
            topics={
                channels.SCENE_OBJECT: shown,
                channels.SCENE_HAND: shown,
                channels.SCENE_PROPOSALS: shown,
                channels.SCENE_CHAIN: shown,
                channels.SCENE_CONTACTS: shown,
                channels.POSES_PROPOSAL: fl.BaseRendererPosesTopicSettings(visible=False),
                channels.POSES_CHAIN: fl.BaseRendererPosesTopicSettings(visible=True, type="axis", axis_scale=0.05),
                channels.POSES_SUBSAMPLE: fl.BaseRendererPosesTopicSettings(visible=False),
            },
            camera_state=fl.ThreeDeeCameraState(
                distance=0.9, perspective=True, phi=55.0, theta_offset=35.0, target_offset=(0.0, 0.0, 0.0)
            ),
        ),
    )

    def plot(title: str, *fields: tuple[str, str]):
        return fl.PlotPanel(
            title=title,
            config=fl.PlotConfig(
                paths=[
                    fl.PlotSeries(value=f"{channels.SERIES}.{field}", label=label, timestamp_method="receiveTime")
                    for field, label in fields
                ],
                show_legend=len(fields) > 1,
            ),
        )

    plots = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=1, content=plot("Temperature T", ("temperature", "T"))),
            fl.SplitItem(
                proportion=1,
                content=plot("log π", ("chain_log_density", "chain"), ("proposal_log_density", "proposal")),
            ),
            fl.SplitItem(proportion=1, content=plot("Acceptance rate", ("acceptance_rate", "acceptance rate"))),
            fl.SplitItem(proportion=1, content=plot("Feasible proposals", ("feasible_count", "feasible"))),
        ],
    )
    raw = fl.TabContainer(
        tabs=[
            fl.TabItem(
                title="Run",
                content=fl.RawMessagesPanel(config=fl.RawMessagesConfig(topic_path=channels.RUN_CONFIG.topic)),
            ),
            fl.TabItem(
                title="Summary",
                content=fl.RawMessagesPanel(config=fl.RawMessagesConfig(topic_path=channels.RUN_SUMMARY.topic)),
            ),
            fl.TabItem(
                title="Series", content=fl.RawMessagesPanel(config=fl.RawMessagesConfig(topic_path=channels.SERIES))
            ),
        ]
    )
    side = fl.SplitContainer(
        direction="column", items=[fl.SplitItem(proportion=3, content=plots), fl.SplitItem(proportion=1, content=raw)]
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=side)],
        )
    )

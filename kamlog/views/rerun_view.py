"""The scene (``kamlog.views.scene``) in Rerun: the adapter that replay and the live view share.

:class:`RerunAdapter` logs a :class:`~kamlog.views.scene.RunScene` once (:meth:`~RerunAdapter.static`,
``static=True``) and each :class:`~kamlog.views.scene.IterationBatch` (:meth:`~RerunAdapter.batch`) into one
``rerun.RecordingStream``, as whole columns through ``send_columns`` on the ``iteration`` sequence timeline;
entity paths mirror the MCAP topics. :func:`blueprint` is kamlog's layout (a "Grasps" view of the last
:data:`~kamlog.views.scene.RECENT_ITERATIONS` iterations, an "All proposals" tab, plots over the whole run),
:func:`new_stream` a stream for it. It never reads the simulator. The entity list: docs/views.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from kamlog import channels
from kamlog.views import scene as sc
from kamlog.views import style as st
from kamlog.views.hand import HandModel
from kamlog.views.scene import TIMELINE, IterationBatch, RunScene

SERIES = {
    "temperature": (channels.TEMPERATURE.topic, "T"),
    "chain_log_density": (channels.ACCEPTANCE.path("log_density"), "log π (chain)"),
    "proposal_log_density": (channels.EVALUATION.path("log_density"), "log π (proposal)"),
    "acceptance_rate": (channels.ACCEPTANCE.path("rate"), "acceptance rate"),
    "feasible_count": (channels.EVALUATION.path("feasible_count"), "feasible proposals"),
}
"""Scene series → (entity, legend name)."""


class RerunAdapter:
    """Logs a :class:`RunScene` and its :class:`IterationBatch` es into a ``rerun.RecordingStream``.

    Args:
        stream: the recording stream (a file, a viewer, memory: whatever it sends to).

    Attributes:
        rows: ``{entity: rows sent}`` (static entities count 1).
    """

    def __init__(self, stream) -> None:
        self.stream = stream
        self.rows: dict[str, int] = {}

    def _count(self, entity: str, rows: int) -> None:
        self.rows[entity] = self.rows.get(entity, 0) + rows

    def static(self, scene: RunScene) -> None:
        """The object, rims, run text and series styles (the palm boxes are per iteration: :meth:`batch`)."""
        import rerun as rr

        log = self.stream.log
        log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        log(channels.RUN_CONFIG.topic, rr.TextDocument(scene.text, media_type=rr.MediaType.MARKDOWN), static=True)
        self._count("/", 1)
        self._count(channels.RUN_CONFIG.topic, 1)
        if scene.vertices is not None:
            assert scene.rim_points is not None  # the scene sets the rim points with the vertices
            log(
                channels.OBJECT_MODEL.path("mesh"),
                rr.Mesh3D(
                    vertex_positions=scene.vertices,
                    triangle_indices=scene.faces,
                    vertex_normals=scene.normals,
                    albedo_factor=list(st.OBJECT_COLOUR),
                ),
                static=True,
            )
            log(
                channels.OBJECT_MODEL.path("rim_points"),
                rr.Points3D(scene.rim_points, radii=st.RIM_RADIUS, colors=[st.RIM_COLOUR]),
                static=True,
            )
            self._count(channels.OBJECT_MODEL.path("mesh"), 1)
            self._count(channels.OBJECT_MODEL.path("rim_points"), 1)
        for name, (entity, label) in SERIES.items():
            if name != "feasible_count" or scene.grasp:
                log(entity, rr.SeriesLines(names=label, colors=[st.SERIES_COLOURS[name]]), static=True)

    def batch(self, scene: RunScene, b: IterationBatch) -> None:
        """Every per-iteration entity for the batch's iterations, in whole columns."""
        import rerun as rr

        n = len(b)
        if n == 0:
            return
        index = [rr.TimeColumn(TIMELINE, sequence=b.iterations)]
        send = self.stream.send_columns
        scale = scene.scale

        def columns(entity: str, cols) -> None:
            send(entity, indexes=index, columns=cols)
            self._count(entity, n)

        columns(channels.PROPOSAL.topic, rr.Points3D.columns(positions=b.positions, colors=b.colours, radii=b.radii))
        if scene.grasp:
            columns(
                channels.PROPOSAL.path("feasible"),
                rr.Points3D.columns(
                    positions=b.positions[b.feasible],
                    colors=b.colours[b.feasible],
                    radii=b.radii[b.feasible],
                ).partition(b.feasible.astype(np.int32)),
            )
        columns(
            channels.ACCEPTANCE.path("chain"),
            [
                *rr.LineStrips3D.columns(strips=b.segments).partition(b.accepted.astype(np.int32)),
                *rr.LineStrips3D.columns(
                    colors=np.tile(st.CHAIN_COLOUR, (n, 1)), radii=np.full(n, st.CHAIN_RADIUS * scale)
                ),
            ],
        )
        columns(
            channels.ACCEPTANCE.path("current"),
            rr.Points3D.columns(
                positions=b.states, colors=np.tile(st.STATE_COLOUR, (n, 1)), radii=np.full(n, st.STATE_RADIUS * scale)
            ),
        )
        for name, values in b.series.items():
            columns(SERIES[name][0], rr.Scalars.columns(scalars=values))
        if b.fingers is not None and scene.hand is not None:
            self._hand(columns, scene.hand, b)
        if b.contact_counts is not None:
            # _contacts sets every contact column with the counts.
            assert b.contact_positions is not None and b.contact_vectors is not None
            m = len(b.contact_positions)
            columns(
                channels.CONTACTS.path("points"),
                rr.Points3D.columns(
                    positions=b.contact_positions, colors=b.contact_colours, radii=np.full(m, st.CONTACT_RADIUS)
                ).partition(b.contact_counts),
            )
            # The arrow ends at the contact: the finger's push, drawn on the hand's side of the surface.
            columns(
                channels.CONTACTS.path("forces"),
                rr.Arrows3D.columns(
                    origins=b.contact_positions - b.contact_vectors,
                    vectors=b.contact_vectors,
                    colors=b.contact_colours,
                    radii=np.full(m, st.ARROW_RADIUS),
                ).partition(b.contact_counts),
            )
        for event in b.frozen:
            self.stream.set_time(TIMELINE, sequence=event.iteration)
            self.stream.log(channels.SUBSAMPLE.topic, rr.TextLog(event.text, level=rr.TextLogLevel.INFO))
            self._count(channels.SUBSAMPLE.topic, 1)
            if len(event.positions):
                self.stream.log(
                    channels.SUBSAMPLE.path("z"),
                    rr.Points3D(event.positions, radii=st.Z_RADIUS * scale, colors=[st.Z_COLOUR]),
                )
                self._count(channels.SUBSAMPLE.path("z"), 1)
            self.stream.reset_time()

    @staticmethod
    def _hand(columns: Callable[[str, Any], None], hand: HandModel, b: IterationBatch) -> None:
        """The executed hand (solid palm, fingers) and, where the approach moved it, the palm at the proposal
        (a wire box) and the approach line.

        Each part is logged on every row, empty where it does not apply: a proposal that was no pose has no
        hand, an iteration the approach did not move no proposed palm. (Hiding them with a zero scale drew
        them at the object's origin instead: Rerun rejects such a transform as invalid.)
        """
        import rerun as rr

        # _hand sets the visibility and finger colours with the fingers.
        assert b.fingers is not None and b.hand_visible is not None and b.finger_colours is not None
        visible = b.hand_visible
        columns(
            channels.EVALUATION.path("hand"),
            rr.Transform3D.columns(translation=b.palm_translation, quaternion=b.palm_quaternion),
        )
        columns(channels.EVALUATION.path("hand", "palm"), _palms(hand, visible, st.PALM_COLOUR, solid=True))
        k = 3 * int(visible.sum())
        columns(
            channels.EVALUATION.path("hand", "fingers"),
            rr.LineStrips3D.columns(
                strips=b.fingers[visible].reshape(k, 4, 3),
                colors=np.repeat(b.finger_colours[visible], 3, axis=0),
                radii=np.full(k, st.FINGER_RADIUS),
            ).partition(3 * visible.astype(np.int32)),
        )
        if b.moved is None or b.approach_strips is None:
            return
        columns(
            channels.EVALUATION.path("proposed_hand"),
            rr.Transform3D.columns(translation=b.proposed_palm_translation, quaternion=b.proposed_palm_quaternion),
        )
        palms = _palms(hand, b.moved, st.PROPOSED_PALM_COLOUR, solid=False)
        columns(channels.EVALUATION.path("proposed_hand", "palm"), palms)
        k = len(b.approach_strips)
        columns(
            channels.EVALUATION.path("approach"),
            rr.LineStrips3D.columns(
                strips=b.approach_strips,
                colors=np.tile(st.APPROACH_COLOUR, (k, 1)),
                radii=np.full(k, st.APPROACH_RADIUS),
            ).partition(b.moved.astype(np.int32)),
        )


def _palms(hand: HandModel, shown: np.ndarray, colour: tuple[int, ...], *, solid: bool):
    """Palm box columns: one box on each row where ``shown``, none on the others."""
    import rerun as rr

    m = int(shown.sum())
    fill = rr.components.FillMode.Solid if solid else rr.components.FillMode.MajorWireframe
    return rr.Boxes3D.columns(
        half_sizes=np.tile(hand.palm_half_sizes, (m, 1)),
        centers=np.tile(hand.palm_centre, (m, 1)),
        colors=np.tile(colour, (m, 1)),
        fill_mode=[fill] * m,
    ).partition(shown.astype(np.int32))


def blueprint(scene: RunScene, log_density_range: tuple[float, float] | None = None):
    """kamlog's layout: the 3D views (recent window; whole history) beside plots over the whole run.

    Args:
        scene: the run's static scene (camera, grasp or analytic).
        log_density_range: the log π axis (a replay clips it at a low quantile; a live view leaves it free).
    """
    import rerun.blueprint as rrb

    recent = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seq=-(sc.RECENT_ITERATIONS - 1)),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    history = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    whole = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    sampler, sim, obj = (f"+ {c.namespace}/**" for c in (channels.PROPOSAL, channels.EVALUATION, channels.OBJECT_MODEL))
    contents = [sampler, sim, obj] if scene.grasp else [sampler]
    eye = None
    if scene.eye_position is not None:
        assert scene.look_target is not None  # the scene sets the look target with the eye position
        eye = rrb.EyeControls3D(
            position=scene.eye_position.tolist(), look_target=scene.look_target.tolist(), eye_up=[0, 0, 1]
        )

    def view(name: str, window, contents) -> rrb.Spatial3DView:
        overrides: Mapping = {channels.PROPOSAL.topic: window, channels.ACCEPTANCE.path("chain"): window}
        if scene.grasp:
            overrides = {**overrides, channels.PROPOSAL.path("feasible"): history}
        return rrb.Spatial3DView(name=name, origin="/", contents=contents, overrides=overrides, eye_controls=eye)

    # The frozen z (200 states) would crowd the grasps; it is shown with the whole history.
    main = view(
        f"Grasps (last {sc.RECENT_ITERATIONS} iterations)" if scene.grasp else "Chain (first 3 coordinates)",
        recent,
        [*contents, f"- {channels.SUBSAMPLE.topic}/**"] if scene.grasp else contents,
    )
    everything = view("All proposals", history, contents)
    legend = rrb.PlotLegend(visible=False)
    # The x axis spans the whole run (else the plots scroll with the cursor, showing ~1000 iterations).
    x_axis = rrb.TimeAxis(
        view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    )
    log_axis = rrb.ScalarAxis(range=log_density_range) if log_density_range is not None else None
    plots = [
        rrb.TimeSeriesView(
            name="Temperature T",
            origin=channels.TEMPERATURE.topic,
            time_ranges=whole,
            axis_x=x_axis,
            plot_legend=legend,
        ),
        rrb.TimeSeriesView(
            name="log π (blue: chain, grey: proposal)",
            contents=[f"+ {SERIES['chain_log_density'][0]}", f"+ {SERIES['proposal_log_density'][0]}"],
            time_ranges=whole,
            axis_x=x_axis,
            axis_y=log_axis,
            plot_legend=legend,
        ),
        rrb.TimeSeriesView(
            name="Acceptance rate",
            origin=channels.ACCEPTANCE.path("rate"),
            time_ranges=whole,
            axis_x=x_axis,
            plot_legend=legend,
        ),
    ]
    if scene.grasp:
        plots.append(
            rrb.TimeSeriesView(
                name="Feasible proposals",
                origin=channels.EVALUATION.path("feasible_count"),
                time_ranges=whole,
                axis_x=x_axis,
                plot_legend=legend,
            )
        )
    side = rrb.Vertical(
        *plots,
        rrb.Tabs(
            rrb.TextDocumentView(name="Run", origin=channels.RUN_CONFIG.topic),
            rrb.TextLogView(name="Events", origin=channels.SUBSAMPLE.topic),
        ),
    )
    # "Following": the time cursor opens at the last iteration (a file) and follows new ones (a live run).
    time_panel = rrb.TimePanel(timeline=TIMELINE, play_state="following", state="collapsed")
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Tabs(main, everything, active_tab=0), side, column_shares=[3, 2]),
        time_panel,
        collapse_panels=True,
    )


def new_stream(name: str):
    """A recording stream on the ``iteration`` timeline only (no wall-clock stamps: a recording always replays the "
    "same)."""
    import rerun as rr

    stream = rr.RecordingStream("kamlog", recording_id=name)
    stream.set_log_time_enabled(False)
    stream.set_log_tick_enabled(False)
    return stream

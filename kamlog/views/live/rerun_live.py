"""The live view in Rerun: the replay's entities and blueprint, sent batch by batch to a viewer.

:func:`connect_native` is how every path reaches a native viewer (``run --view rerun``, ``replay
--spawn``): spawn the executable :func:`kamlog.views.live.spec.native_viewer` found, or connect to the
one already listening.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from kamlog import channels
from kamlog.views import scene as sc
from kamlog.views.live.base import LiveView
from kamlog.views.live.spec import NativeViewer


def connect_native(stream, viewer: NativeViewer, *, default_blueprint=None) -> None:
    """Send ``stream`` to a native viewer: the one listening, or one spawned from ``viewer.executable``.

    Raises:
        RuntimeError: Rerun could not start the viewer or connect.
    """
    if viewer.executable is None:
        stream.connect_grpc(viewer.url, default_blueprint=default_blueprint)
        return
    import rerun as rr

    rr.spawn(
        port=viewer.port,
        connect=True,
        executable_path=viewer.executable,
        default_blueprint=default_blueprint,
        recording=stream,
    )


class RerunLive(LiveView):
    """A live view in Rerun: the replay's entities and blueprint, batch by batch.

    Args:
        stream: a ``rerun.RecordingStream`` already connected (a viewer, a gRPC server, a file, memory).
        what: the viewer, for the warning line.
    """

    def __init__(self, stream, what: str = "Rerun viewer") -> None:
        from kamlog.views.rerun_view import RerunAdapter

        self.stream = stream
        self.adapter = RerunAdapter(stream)
        super().__init__(what)

    def start(self, scene: sc.RunScene) -> None:
        from kamlog.views.rerun_view import blueprint

        # The replay clips log π at the run's 2 % quantile; a live view knows only the paper's bounds.
        self.stream.send_blueprint(blueprint(scene, scene.log_density_bounds), make_active=True, make_default=True)
        self.adapter.static(scene)

    def finish(self, scene: sc.RunScene, summary: Mapping[str, Any]) -> None:
        """The description with the run's final status (completed, interrupted, failed) instead of "running"."""
        import rerun as rr

        text = sc.describe(scene.name, scene.config, str(summary.get("status", "ended")))
        self.stream.log(channels.RUN_CONFIG.topic, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    CHECK_SECONDS = 1.0
    """How often the connection is checked (a flush: it also cuts rerun's batches short, so not every batch)."""

    def send(self, scene: sc.RunScene, batch: sc.IterationBatch, log_times: list[int]) -> None:
        self.adapter.batch(scene, batch)
        now = time.monotonic()
        if now < getattr(self, "_checked", 0.0) + self.CHECK_SECONDS:
            return
        self._checked = now
        # A severed connection shows here (rerun's sends never block or raise); a slow one only times out.
        try:
            self.stream.flush(timeout_sec=1.0)
        except RuntimeError as exc:
            if "severed" in str(exc) or "connect" in str(exc).lower():
                raise
        except TimeoutError:
            pass

    def stop(self) -> None:
        try:
            self.stream.flush(timeout_sec=1.0)
        finally:
            self.stream.disconnect()

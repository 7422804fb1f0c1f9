"""The live view in Foxglove: a WebSocket server serving the Foxglove export's topics as the run samples."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from kamlog import channels
from kamlog.errors import KamlogError
from kamlog.views import scene as sc
from kamlog.views.live.base import LiveView
from kamlog.views.live.drain import wait_delivered


class FoxgloveLive(LiveView):
    """A live view in Foxglove: a WebSocket server on ``host:port`` serving the export's topics.

    A client that connects late gets the static scene again (it is re-sent when a client subscribes).

    Args:
        host, port: where the server listens (port 0: any free port).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765) -> None:
        from kamlog.views.foxglove_view import FoxgloveAdapter, require_foxglove

        fg = require_foxglove()
        self._fg = fg
        self.context = fg.Context()
        view = self

        class Listener:
            def on_subscribe(self, client, channel) -> None:  # a late client needs the object again
                if channel.topic in (channels.SCENE_OBJECT, channels.RUN_CONFIG.topic, channels.TRANSFORMS):
                    view._resend = True

            def on_unsubscribe(self, client, channel) -> None:  # the SDK calls it too (a line per miss otherwise)
                pass

        self._resend = False
        # Every channel before the server listens: foxglove-sdk (0.30) advertises a channel made while a
        # client is connected before it can take a subscription to it, so a client quick to subscribe
        # got "Unknown channel ID" for the last one made (/run/summary) and never received the summary.
        self.adapter = FoxgloveAdapter(self.context)
        try:
            self.server = fg.start_server(
                name="kamlog", host=host, port=port, context=self.context, server_listener=Listener()
            )
        except Exception as exc:  # e.g. the port is taken: bad input, before the run starts
            raise KamlogError(f"--view foxglove:{port}: cannot listen on {host}:{port} ({exc})") from None
        self.address = f"ws://{host}:{self.server.port}"
        super().__init__(f"Foxglove server at {self.address}")

    def start(self, scene: sc.RunScene) -> None:
        self._static_scene = scene
        self.adapter.static(scene, time.time_ns())

    def send(self, scene: sc.RunScene, batch: sc.IterationBatch, log_times: list[int]) -> None:
        if self._resend:
            self._resend = False
            self.adapter.static(scene, int(log_times[0]) if log_times else time.time_ns())
        # The recent window in wall-clock time: 200 iterations at this batch's pace.
        spacing = (log_times[-1] - log_times[0]) / (len(log_times) - 1) if len(log_times) > 1 else 1e6
        self.adapter.batch(
            scene, batch, log_times, window_ns=int(sc.RECENT_ITERATIONS * max(spacing, 1e5)), latest_only=True
        )

    def finish(self, scene: sc.RunScene, summary: Mapping[str, Any]) -> None:
        self.adapter.run_payload(channels.RUN_SUMMARY.topic, summary, time.time_ns())

    def stop(self) -> None:
        # stop() drops what the server has not yet written to a client (the run's last batch and its
        # summary, just logged): first let every client that reads have it, within the close's bound.
        wait_delivered(self.server.port, self.close_seconds)
        self.server.stop()

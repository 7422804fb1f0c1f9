"""A live view of a run while it samples (``kamlog run --view rerun|rerun+http://HOST:PORT/proxy|foxglove``).

The run hands the view exactly what it hands its recorder (:class:`ObservedSink` tees the calls): the
static messages once and one ``write_many`` per iteration. The run's thread only appends them to a
list; a worker thread takes the list every :data:`FLUSH_SECONDS`, builds a scene batch with the
replay's code (``kamlog.views.scene``) and sends it through the viewer's adapter, series as columns.
So the live scene is the replay's scene, sent in batches.

The MCAP recording stays the source of truth: the view never changes a payload, and a viewer that
fails or goes away (refused connection, killed viewer, a bug in a view) costs one warning line, after
which the view drops everything it is handed and the run goes on. Ctrl-C finishes the recording as
without a view (the view is closed after the recorder, with a bounded wait).
"""

from __future__ import annotations

import collections
import os
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from kamlog.errors import KamlogError
from kamlog.views import scene as sc

FLUSH_SECONDS = 0.2
"""At most this long between batches sent to a viewer."""
CLOSE_SECONDS = 3.0
"""The longest the end of a run waits for a view to send its last batch."""
CLOSE_LIMIT_SECONDS = 60.0
"""A view process still drawing when the run has ended ends at the latest this long after it."""
STATIC_TOPICS = ("/run/config", "/object/model", "/chain/initial")


def _warn(message: str) -> None:
    print(f"kamlog: warning: {message}", file=sys.stderr, flush=True)


def _note(message: str) -> None:
    print(f"kamlog: note: {message}", file=sys.stderr, flush=True)


class LiveView:
    """The observer a run calls with its recorder's calls; subclasses send batches to one viewer.

    Subclasses implement :meth:`start` (the static scene), :meth:`send` (one batch) and :meth:`stop`.

    Args:
        what: the viewer, for the warning line (e.g. ``"Rerun viewer at rerun+http://..."``).
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self.failed = False
        self.batches = 0
        self.report = _warn
        """Where the one warning line goes (a view process hands it to the run's process)."""
        self._static: dict[str, Mapping[str, Any]] = {}
        self._pending: collections.deque = collections.deque()  # appended by the run, popped by the worker
        self._scene: sc.RunScene | None = None
        self._builder: sc.SceneBuilder | None = None
        self._wake = threading.Event()
        self._done = threading.Event()
        self._lock = threading.Lock()  # one batch at a time (the worker, or close())
        self._worker = threading.Thread(target=self._loop, name="kamlog-live-view", daemon=True)
        self._worker.start()

    # The recorder's calls, as the run makes them (kamlog.recording.Sink) -------------------------

    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        if self.failed:
            return
        if topic in STATIC_TOPICS or topic == "/run/summary":
            self._static[topic] = payload
        else:
            self.write_many([(topic, payload)], log_time_ns=log_time_ns)

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        if not self.failed:
            self._pending.append((messages, log_time_ns if log_time_ns is not None else time.time_ns()))

    def close(self) -> None:
        """Send what is left (bounded by :data:`CLOSE_SECONDS`) and stop the viewer connection."""
        if self._done.is_set():
            return
        self._done.set()
        self._wake.set()
        self._worker.join(CLOSE_SECONDS)
        if not self.failed and not self._worker.is_alive():
            self._guard(self._flush, final=True)
        if not self._worker.is_alive():
            self._guard(self.stop)

    def nudge(self) -> None:
        """Send what is pending now rather than at the next tick (a view process, on each batch it gets)."""
        self._wake.set()

    # The worker --------------------------------------------------------------------------------

    def _loop(self) -> None:
        while not self._done.is_set() and not self.failed:
            self._wake.wait(FLUSH_SECONDS)
            self._wake.clear()
            if self._done.is_set():
                return
            self._guard(self._flush)

    def _guard(self, func, **kwargs) -> None:
        try:
            func(**kwargs)
        except Exception as exc:  # a view never stops a run: one line, then it is switched off
            if not self.failed:
                self.failed = True
                self._pending.clear()
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                self.report(f"live view: {self.what} stopped ({reason}); the run goes on, the recording is unaffected")

    def _flush(self, final: bool = False) -> None:
        with self._lock:
            if self._scene is None:
                if "/run/config" not in self._static:
                    return
                config = self._static["/run/config"]
                initial = self._static.get("/chain/initial", {})
                run = dict(config.get("config") or {})
                name = str(run.get("object") if run.get("target", "grasp") == "grasp" else run.get("target"))
                self._scene = sc.run_scene(
                    name,
                    config,
                    self._static.get("/object/model"),
                    status="running",
                    initial_states=initial.get("states"),
                )
                self._builder = sc.SceneBuilder(self._scene)
                self.start(self._scene)
            assert self._builder is not None  # made with the scene, above
            pop = self._pending.popleft
            pending = [pop() for _ in range(len(self._pending))]
            pending = [(m, t) for m, t in pending if any(topic == "/sampler/proposal" for topic, _ in m)]
            iterations, times = [m for m, _ in pending], [t for _, t in pending]
            if iterations:
                columns, contacts, finals = sc.columns_from_messages(iterations)
                self.send(self._scene, self._builder.batch(columns, contacts, finals), times)
                self.batches += 1
            if final and "/run/summary" in self._static:
                self.finish(self._scene, self._static["/run/summary"])

    # What a viewer implements --------------------------------------------------------------------

    def start(self, scene: sc.RunScene) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def send(self, scene: sc.RunScene, batch: sc.IterationBatch, log_times: list[int]) -> None:  # pragma: no cover
        raise NotImplementedError

    def finish(self, scene: sc.RunScene, summary: Mapping[str, Any]) -> None:
        """The run's summary, when it has ended."""

    def stop(self) -> None:
        """Release the viewer connection."""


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

        self.stream.send_blueprint(blueprint(scene), make_active=True, make_default=True)
        self.adapter.static(scene)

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
                if channel.topic in ("/scene/object", "/run/config", "/tf"):
                    view._resend = True

        self._resend = False
        try:
            self.server = fg.start_server(
                name="kamlog", host=host, port=port, context=self.context, server_listener=Listener()
            )
        except Exception as exc:  # e.g. the port is taken: bad input, before the run starts
            raise KamlogError(f"--view foxglove:{port}: cannot listen on {host}:{port} ({exc})") from None
        self.adapter = FoxgloveAdapter(self.context)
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
        self.adapter.run_payload("/run/summary", summary, time.time_ns())

    def stop(self) -> None:
        self.server.stop()


DEFAULT_RERUN_PORT = 9876


def _listening(port: int) -> bool:
    import socket

    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


def _display() -> bool:
    """Whether a native viewer could open a window here (Linux needs X11 or Wayland)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("WAYLAND_SOCKET"))


def _foxglove_port(spec: str) -> int:
    if spec == "foxglove":
        return 8765
    try:
        return int(spec.split(":", 1)[1])
    except ValueError:
        raise KamlogError(f"--view {spec}: the port must be a number (foxglove:PORT)") from None


def _check_free(spec: str, port: int) -> None:
    """A port another program listens on is bad input, said before the run (the view's process would
    only find out after the run has started)."""
    import socket

    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers bind: TIME_WAIT is no obstacle
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as exc:
            raise KamlogError(f"--view {spec}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc})") from None


def describe_view(spec: str) -> str | None:
    """Check ``--view SPEC`` without opening anything: the viewer's name for messages, or None.

    Returns:
        ``"Rerun viewer at rerun+http://..."`` and the like, or None (with a warning line) for ``rerun``
        where no viewer can open (no display and none listening).

    Raises:
        KamlogError: an unknown spec, a bad port, or foxglove-sdk missing.
    """
    if spec == "foxglove" or spec.startswith("foxglove:"):
        port = _foxglove_port(spec)
        from kamlog.views.foxglove_view import require_foxglove

        require_foxglove()
        _check_free(spec, port)
        return f"Foxglove server at ws://127.0.0.1:{port}"
    if spec == "rerun":
        if not _listening(DEFAULT_RERUN_PORT) and not _display():
            _warn(
                "live view: no display to open a Rerun viewer in (DISPLAY is not set); the run goes on without it "
                "(a viewer elsewhere: --view rerun+http://HOST:PORT/proxy)"
            )
            return None
        return "Rerun viewer"
    if spec.startswith(("rerun+http://", "rerun+https://")):
        return f"Rerun viewer at {spec}"
    raise KamlogError(f"--view {spec}: choose rerun, rerun+http://HOST:PORT/proxy, foxglove or foxglove:PORT")


def make_view(spec: str) -> LiveView:
    """The live view for a checked ``--view SPEC`` (:func:`describe_view`), in this process.

    Raises:
        KamlogError: the viewer cannot be reached or the server cannot listen.
    """
    if spec == "foxglove" or spec.startswith("foxglove:"):
        return FoxgloveLive(port=_foxglove_port(spec))
    # rerun's own log lines would be a second trace of a viewer that goes away; our warning says it.
    if "rerun" not in sys.modules:
        os.environ.setdefault("RUST_LOG", "off")
    from kamlog.views.rerun_view import new_stream

    stream = new_stream(f"live-{time.strftime('%Y%m%dT%H%M%S')}")
    what = describe_view(spec) or "Rerun viewer"
    try:
        if spec == "rerun":
            stream.spawn(port=DEFAULT_RERUN_PORT, connect=True)
        else:
            stream.connect_grpc(spec)
    except Exception as exc:
        raise KamlogError(f"--view {spec}: cannot reach a Rerun viewer ({exc})") from None
    return RerunLive(stream, what)


def open_view(spec: str, *, process: bool = True):
    """The live view ``kamlog run --view SPEC`` asks for.

    Args:
        spec: ``rerun`` (spawn a native viewer, or use the one already listening on the default port),
            ``rerun+http://HOST:PORT/proxy`` (a running viewer or gRPC server), ``foxglove`` (a WebSocket
            server on 127.0.0.1:8765) or ``foxglove:PORT``.
        process: run the view in its own process (:class:`kamlog.views.live_process.ProcessView`), the
            default: the run's process then only pickles batches. False: a thread of this process
            (what ``bench/bench_views.py`` compares it with).

    Returns:
        The view, or None (with a warning line) for ``rerun`` where no viewer can open (no display).

    Raises:
        KamlogError: an unknown spec, or foxglove-sdk missing; in a thread also a viewer that cannot be
            reached (in a process that is a warning line, and the run goes on).
    """
    what = describe_view(spec)
    if what is None:
        return None
    if not process:
        view = make_view(spec)
        if isinstance(view, FoxgloveLive):
            _announce(view.address)
        return view
    from kamlog.views.live_process import ProcessView

    address = None
    if spec.startswith("foxglove") and _foxglove_port(spec):
        address = f"ws://127.0.0.1:{_foxglove_port(spec)}"
    return ProcessView("kamlog.views.live:_make_view_in_child", (spec,), what, announcement=address)


def _announce(address: str) -> None:
    print(
        f"kamlog: live view: Foxglove WebSocket server at {address} "
        "(in Foxglove: Open connection → Foxglove WebSocket)",
        file=sys.stderr,
        flush=True,
    )


def _make_view_in_child(spec: str) -> tuple[LiveView, str | None]:
    """:func:`make_view` for a view process: the view, and the line announcing it (Foxglove's address)."""
    view = make_view(spec)
    return view, (view.address if isinstance(view, FoxgloveLive) else None)


class ObservedSink:
    """A recorder whose calls are also handed to a live view; the recorder's results are untouched.

    Args:
        sink: the run's recorder (``kamlog.recording.Writer`` or another sink).
        view: the :class:`LiveView`.
    """

    def __init__(self, sink, view: LiveView) -> None:
        self.sink = sink
        self.view = view

    def write(self, topic, payload, **kwargs) -> None:
        self.sink.write(topic, payload, **kwargs)
        self.view.write(topic, payload, **kwargs)

    def write_many(self, messages, **kwargs) -> None:
        self.sink.write_many(messages, **kwargs)
        self.view.write_many(messages, **kwargs)

    def finish(self) -> None:
        try:
            self.sink.finish()
        finally:
            self.view.close()

    def __getattr__(self, name: str):
        return getattr(self.sink, name)

"""The base of a live view (``kamlog run --view``) and the tee that hands it the recorder's calls.

:class:`ObservedSink` wraps a recording sink and hands an :class:`Observer` the same calls (the static
messages once, one ``write_many`` per iteration). :class:`LiveView` is such an observer: the run's thread
only appends, and a worker thread builds the replay's scene batches every :data:`FLUSH_SECONDS` and sends
them through a subclass's :meth:`~LiveView.start`, :meth:`~LiveView.send` and :meth:`~LiveView.stop`.
Invariants: the recording is the source of truth (a view never changes a payload); a failing viewer costs
one warning line, then the view drops everything and the run goes on; :meth:`~LiveView.close` waits at
most :attr:`~LiveView.close_seconds`. See docs/views.md.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from kamlog import channels
from kamlog.views import scene as sc
from kamlog.views.live.lines import warn

FLUSH_SECONDS = 0.2
"""At most this long between batches sent to a viewer."""
CLOSE_SECONDS = 3.0
"""The longest the end of a run waits for a view to send its last batch."""
CLOSE_LIMIT_SECONDS = 60.0
"""A view process still drawing when the run has ended ends at the latest this long after it."""
STATIC_TOPICS = channels.STATIC_TOPICS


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
        self.report = warn
        """Where the one warning line goes (a view process hands it to the run's process)."""
        self.close_seconds = CLOSE_SECONDS
        """How long :meth:`close` waits for the last batch (a view's process allows it more)."""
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
        if topic in STATIC_TOPICS or topic == channels.RUN_SUMMARY.topic:
            self._static[topic] = payload
        else:
            self.write_many([(topic, payload)], log_time_ns=log_time_ns)

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        if not self.failed:
            self._pending.append((messages, log_time_ns if log_time_ns is not None else time.time_ns()))

    def close(self) -> None:
        """Send what is left (bounded by :attr:`close_seconds`) and stop the viewer connection."""
        if self._done.is_set():
            return
        self._done.set()
        self._wake.set()
        self._worker.join(self.close_seconds)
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
                if channels.RUN_CONFIG.topic not in self._static:
                    return
                config = self._static[channels.RUN_CONFIG.topic]
                initial = self._static.get(channels.CHAIN_INITIAL.topic, {})
                run = dict(config.get("config") or {})
                name = str(run.get("object") if run.get("target", "grasp") == "grasp" else run.get("target"))
                self._scene = sc.run_scene(
                    name,
                    config,
                    self._static.get(channels.OBJECT_MODEL.topic),
                    status="running",
                    initial_states=initial.get("states"),
                )
                self._builder = sc.SceneBuilder(self._scene)
                self.start(self._scene)
            assert self._builder is not None  # made with the scene, above
            pop = self._pending.popleft
            pending = [pop() for _ in range(len(self._pending))]
            pending = [(m, t) for m, t in pending if any(topic == channels.PROPOSAL.topic for topic, _ in m)]
            iterations, times = [m for m, _ in pending], [t for _, t in pending]
            if iterations:
                columns, contacts, finals = sc.columns_from_messages(iterations)
                self.send(self._scene, self._builder.batch(columns, contacts, finals), times)
                self.batches += 1
            if final and channels.RUN_SUMMARY.topic in self._static:
                self.finish(self._scene, self._static[channels.RUN_SUMMARY.topic])

    # What a viewer implements --------------------------------------------------------------------

    def start(self, scene: sc.RunScene) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def send(self, scene: sc.RunScene, batch: sc.IterationBatch, log_times: list[int]) -> None:  # pragma: no cover
        raise NotImplementedError

    def finish(self, scene: sc.RunScene, summary: Mapping[str, Any]) -> None:
        """The run's summary, when it has ended."""

    def stop(self) -> None:
        """Release the viewer connection."""


class Observer(Protocol):
    """What a run hands its recorder's calls to: a :class:`LiveView`, or a view in its own process."""

    failed: bool

    def write(
        self, topic: str, payload: Mapping[str, Any], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None: ...

    def write_many(
        self, messages: Sequence[tuple[str, Mapping[str, Any]]], *, log_time_ns: int | None = None, sequence: int = 0
    ) -> None: ...

    def close(self) -> None: ...


class ObservedSink:
    """A recorder whose calls are also handed to a live view; the recorder's results are untouched.

    Args:
        sink: the run's recorder (``kamlog.recording.Writer`` or another sink).
        view: the :class:`Observer` (a :class:`LiveView` or a view in its own process).
    """

    def __init__(self, sink, view: Observer) -> None:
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

"""Live views of a run while it samples (``kamlog run --view rerun|rerun+http://HOST:PORT/proxy|foxglove``).

- ``spec``: ``--view`` checked before anything opens (the viewer, ports, a display and a viewer executable);
- ``base``: :class:`LiveView`, which builds the replay's scene batches on a worker thread, and
  :class:`ObservedSink`, the tee that hands it the recorder's calls;
- ``rerun_live``, ``foxglove_live``: the view in each viewer;
- ``process``: the view in a process of its own (the default), made there by a picklable factory;
- ``factory``: ``open_view`` and ``make_view``; ``lines``: the warning and note lines.
"""

from kamlog.views.live.base import CLOSE_LIMIT_SECONDS, CLOSE_SECONDS, FLUSH_SECONDS, LiveView, ObservedSink, Observer
from kamlog.views.live.factory import make_view, open_view, view_in_child
from kamlog.views.live.foxglove_live import FoxgloveLive
from kamlog.views.live.process import ProcessView, ViewFactory
from kamlog.views.live.rerun_live import RerunLive, connect_native
from kamlog.views.live.spec import DEFAULT_RERUN_PORT, NativeViewer, ViewSpec, native_viewer, parse_view

__all__ = [
    "CLOSE_LIMIT_SECONDS",
    "CLOSE_SECONDS",
    "DEFAULT_RERUN_PORT",
    "FLUSH_SECONDS",
    "FoxgloveLive",
    "LiveView",
    "NativeViewer",
    "ObservedSink",
    "Observer",
    "ProcessView",
    "RerunLive",
    "ViewFactory",
    "ViewSpec",
    "connect_native",
    "make_view",
    "native_viewer",
    "open_view",
    "parse_view",
    "view_in_child",
]

"""The live view ``kamlog run --view SPEC`` asks for: checked (:mod:`~kamlog.views.live.spec`), then made in
this process (:func:`make_view`) or, by default, in a process of its own (:func:`open_view`).
"""

from __future__ import annotations

import functools
import os
import sys
import time

from kamlog.errors import KamlogError
from kamlog.views.live.base import LiveView
from kamlog.views.live.foxglove_live import FoxgloveLive
from kamlog.views.live.lines import announce
from kamlog.views.live.process import ProcessView
from kamlog.views.live.rerun_live import RerunLive, connect_native
from kamlog.views.live.spec import ViewSpec, parse_view


def make_view(spec: ViewSpec | str) -> LiveView:
    """The live view for ``--view SPEC`` in this process.

    Raises:
        KamlogError: a bad spec (:func:`~kamlog.views.live.spec.parse_view`), a viewer that cannot be
            reached, or a server that cannot listen.
    """
    if isinstance(spec, str):
        spec = parse_view(spec)
    if spec.kind == "foxglove":
        assert spec.port is not None  # parse_view gives a Foxglove spec its port
        return FoxgloveLive(port=spec.port)
    # rerun's own log lines would be a second trace of a viewer that goes away; our warning says it.
    if "rerun" not in sys.modules:
        os.environ.setdefault("RUST_LOG", "off")
    from kamlog.views.rerun_view import new_stream

    stream = new_stream(f"live-{time.strftime('%Y%m%dT%H%M%S')}")
    try:
        if spec.native is not None:
            connect_native(stream, spec.native)
        else:
            stream.connect_grpc(spec.url)
    except Exception as exc:
        raise KamlogError(f"--view {spec.text}: cannot reach a Rerun viewer ({exc})") from None
    return RerunLive(stream, spec.what)


def view_in_child(spec: ViewSpec) -> tuple[LiveView, str | None]:
    """:func:`make_view` for a view's process: the view, and the line announcing it (Foxglove's address)."""
    view = make_view(spec)
    return view, (view.address if isinstance(view, FoxgloveLive) else None)


def open_view(spec: str, *, process: bool = True) -> LiveView | ProcessView:
    """The live view ``kamlog run --view SPEC`` asks for.

    Args:
        spec: ``rerun`` (spawn a native viewer, or use the one already listening on the default port),
            ``rerun+http://HOST:PORT/proxy`` (a running viewer or gRPC server), ``foxglove`` (a WebSocket
            server on 127.0.0.1:8765) or ``foxglove:PORT``.
        process: run the view in its own process (:class:`~kamlog.views.live.process.ProcessView`), the
            default: the run's process then only pickles batches. False: a thread of this process
            (what ``bench/bench_views.py`` compares it with).

    Raises:
        KamlogError: checked before anything opens: an unknown spec, foxglove-sdk missing, a taken port,
            or for ``rerun`` no display or no viewer executable; in a thread also a viewer that cannot be
            reached (in a process that is a warning line, and the run goes on).
    """
    checked = parse_view(spec)
    if not process:
        view = make_view(checked)
        if isinstance(view, FoxgloveLive):
            announce(view.address)
        return view
    address = f"ws://127.0.0.1:{checked.port}" if checked.port else None  # port 0: the child says which
    return ProcessView(functools.partial(view_in_child, checked), checked.what, announcement=address)

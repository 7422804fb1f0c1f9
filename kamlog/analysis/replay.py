"""Replay a recording in Rerun: the object, the hand at every evaluated pose, proposals, chain, contacts, series.

:func:`replay` reads a recording (a damaged one only with ``allow_damaged``) and writes a ``.rrd`` file (by
default next to it, :func:`default_output`), spawns a native viewer or serves it over gRPC (a
:class:`ReplayServer`, which serves for as long as it is kept; :meth:`ReplayServer.wait` until Ctrl-C);
:func:`log_recording` logs it into a given ``rerun.RecordingStream``. The scene is
:func:`kamlog.views.scene.scene_from_recording`'s, logged by :class:`kamlog.views.rerun_view.RerunAdapter`
with kamlog's blueprint sent active. Analytic recordings draw the first three coordinates of the state.
Failures are a ``KamlogError`` (``RecordingWriteError`` for an unwritable ``out``). See docs/views.md.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from kamlog.errors import KamlogError
from kamlog.outputs import check_output, write_whole
from kamlog.recording import Recording, read
from kamlog.recording.guard import guarded
from kamlog.views.live.rerun_live import connect_native
from kamlog.views.live.spec import DEFAULT_RERUN_PORT, check_free, native_viewer
from kamlog.views.rerun_view import RerunAdapter, new_stream
from kamlog.views.rerun_view import blueprint as _blueprint
from kamlog.views.scene import log_density_range, scene_from_recording

if TYPE_CHECKING:  # rerun is imported where it is used: importing kamlog.analysis stays cheap
    import rerun as rr
    import rerun.blueprint as rrb


def log_recording(stream: rr.RecordingStream, recording: Recording) -> dict[str, int]:
    """Log a recording into a Rerun stream (a file, a viewer, a notebook: whatever ``stream`` sends to).

    Args:
        stream: a ``rerun.RecordingStream``.
        recording: a recording read with :func:`kamlog.recording.read`.

    Returns:
        ``{entity path: rows sent}`` (static entities count 1).

    Raises:
        KamlogError: not a run recording, or one without iterations.
    """
    scene, batch = scene_from_recording(recording)
    adapter = RerunAdapter(stream)
    adapter.static(scene)
    adapter.batch(scene, batch)
    return adapter.rows


def blueprint(recording: Recording) -> rrb.Blueprint:
    """The replay's layout for a recording (its camera, and log π clipped at the run's 2 % quantile)."""
    scene, batch = scene_from_recording(recording)
    return _blueprint(scene, log_density_range(batch.series))


def default_output(path: str | os.PathLike) -> Path:
    """``run.rrd`` next to ``run.mcap``."""
    return Path(path).with_suffix(".rrd")


DEFAULT_WEB_PORT = 9090
"""Where ``replay --serve`` serves the web viewer (Rerun's default)."""


@dataclass
class ReplayServer:
    """A replay served over gRPC, with Rerun's web viewer pointed at it.

    It serves while it is kept: Rerun shuts a gRPC server down with its ``RecordingStream``, which this
    holds.

    Attributes:
        url: the gRPC server (``rerun+http://127.0.0.1:PORT/proxy``), for ``rerun URL`` or a web viewer.
        web_url: the web viewer, already connected to ``url``.
        stream: the ``rerun.RecordingStream`` that owns the server.
    """

    url: str
    web_url: str
    stream: rr.RecordingStream

    def wait(self) -> None:
        """Serve until Ctrl-C (``KeyboardInterrupt``, a SIGINT), then stop the server."""
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()

    def close(self) -> None:
        """Stop serving."""
        self.stream.disconnect()


def replay(
    path: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    spawn: bool = False,
    serve: bool = False,
    force: bool = False,
    allow_damaged: bool = False,
    port: int = DEFAULT_RERUN_PORT,
    web_port: int = DEFAULT_WEB_PORT,
    open_browser: bool = True,
) -> Path | ReplayServer | None:
    """Replay a recording in Rerun.

    Args:
        path: a kamlog run recording (a truncated one is replayed up to its last complete chunk).
        out: the ``.rrd`` file (default: next to the recording, ``run.rrd``); not with ``spawn`` or ``serve``.
        spawn: send to a newly spawned native viewer instead of a file.
        serve: serve a web viewer (a gRPC server on ``port`` and the web viewer on ``web_port``, opened in
            a browser unless ``open_browser`` is False); it serves while the returned server is kept.
        force: overwrite an existing ``out``.
        allow_damaged: replay the intact chunks of a damaged recording (refused otherwise).
        port: with ``serve``, the gRPC server's port on 127.0.0.1.
        web_port: with ``serve``, the web viewer's port on 127.0.0.1.
        open_browser: with ``serve``, open the web viewer in the default browser.

    Returns:
        The ``.rrd`` path written, a :class:`ReplayServer` with ``serve``, or None with ``spawn``.

    Raises:
        KamlogError: not a kamlog run recording, no iterations, ``out`` exists without ``force``,
            both ``spawn`` and ``serve``, or with ``serve`` a port taken; ``RecordingWriteError`` when
            ``out`` cannot be written.
    """
    if spawn and serve:
        raise KamlogError("--spawn and --serve: choose one viewer")
    if (spawn or serve) and out is not None:
        raise KamlogError("-o and --spawn/--serve: write a file or open a viewer, not both")
    # Before anything is read: Rerun's spawn would wait for a viewer that cannot open a window.
    viewer = native_viewer("replay --spawn", elsewhere="write an .rrd: omit --spawn") if spawn else None
    if serve:  # Rerun would log a taken port and carry on serving nothing
        if port == web_port:
            raise KamlogError(f"replay --serve: --port and --web-port are both {port}; choose two ports")
        check_free("replay --serve --port", port)
        check_free("replay --serve --web-port", web_port)
    path = Path(path)
    to_file = not (spawn or serve)
    target = Path(out) if out is not None else default_output(path)
    if to_file:
        check_output(target, force=force, inputs=[path], what="recording")
    with guarded(path, "replay it"):
        recording = read(path)
        recording.check_usable("replay", allow_damaged=allow_damaged)
        scene, batch = scene_from_recording(recording)
        bp = _blueprint(scene, log_density_range(batch.series))
    stream = new_stream(path.stem)
    server = None
    if viewer is not None:
        try:
            connect_native(stream, viewer, default_blueprint=bp)
        except RuntimeError as exc:
            raise KamlogError(f"replay --spawn: cannot open a Rerun viewer ({' '.join(str(exc).split())})") from None
    elif serve:
        server = _serve(stream, bp, port, web_port, open_browser)
    else:
        # The .rrd is built in memory and written by us, not by rr.save: on a full disk rerun's file
        # sink logs the error and its flush hangs; a Python write raises an error we can word.
        rrd = stream.binary_stream()
    # Active as well as default: the web viewer otherwise opens its automatic layout (measured in
    # headless Chromium: with make_active=False it showed Rerun's grid until "Reset to default blueprint").
    stream.send_blueprint(bp, make_active=True, make_default=True)
    adapter = RerunAdapter(stream)
    with guarded(path, "replay it"):
        adapter.static(scene)
        adapter.batch(scene, batch)
    stream.flush()
    if spawn or serve:
        return server
    data = rrd.read(flush=True)
    stream.disconnect()
    write_whole(target, lambda tmp: tmp.write_bytes(data))  # no partial .rrd, also on a full disk
    return target


def _serve(stream: rr.RecordingStream, bp: rrb.Blueprint, port: int, web_port: int, open_browser: bool) -> ReplayServer:
    import urllib.parse

    import rerun as rr

    url = stream.serve_grpc(grpc_port=port, default_blueprint=bp)
    try:
        rr.serve_web_viewer(web_port=web_port, open_browser=open_browser, connect_to=url)
    except RuntimeError as exc:
        stream.disconnect()
        raise KamlogError(f"replay --serve: cannot serve the web viewer ({' '.join(str(exc).split())})") from None
    web_url = f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(url, safe='')}"
    return ReplayServer(url, web_url, stream)


__all__ = ["DEFAULT_WEB_PORT", "ReplayServer", "blueprint", "default_output", "log_recording", "replay"]

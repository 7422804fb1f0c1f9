"""Replay a recording in Rerun: the object, the hand at every evaluated pose, proposals, chain, contacts, series.

:func:`replay` reads a recording (a damaged one only with ``allow_damaged``) and writes a ``.rrd`` file (by
default next to it, :func:`default_output`), spawns a native viewer or serves it over gRPC;
:func:`log_recording` logs it into a given ``rerun.RecordingStream``. The scene is
:func:`kamlog.views.scene.scene_from_recording`'s, logged by :class:`kamlog.views.rerun_view.RerunAdapter`
with kamlog's blueprint sent active. Analytic recordings draw the first three coordinates of the state.
Failures are a ``KamlogError`` (``RecordingWriteError`` for an unwritable ``out``). See docs/views.md.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from kamlog.analysis.outputs import check_output, write_whole
from kamlog.errors import KamlogError
from kamlog.recording import Recording, read
from kamlog.recording.guard import guarded
from kamlog.views.live.rerun_live import connect_native
from kamlog.views.live.spec import native_viewer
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


def replay(
    path: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    spawn: bool = False,
    serve: bool = False,
    force: bool = False,
    allow_damaged: bool = False,
) -> Path | str | None:
    """Replay a recording in Rerun.

    Args:
        path: a kamlog run recording (a truncated one is replayed up to its last complete chunk).
        out: the ``.rrd`` file (default: next to the recording, ``run.rrd``); not with ``spawn`` or ``serve``.
        spawn: send to a newly spawned native viewer instead of a file.
        serve: serve a web viewer (gRPC server + web viewer, opened in a browser); the caller keeps
            the process alive while it is watched.
        force: overwrite an existing ``out``.
        allow_damaged: replay the intact chunks of a damaged recording (refused otherwise).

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
    # Before anything is read: Rerun's spawn would wait for a viewer that cannot open a window.
    viewer = native_viewer("replay --spawn", elsewhere="write an .rrd: omit --spawn") if spawn else None
    path = Path(path)
    to_file = not (spawn or serve)
    target = Path(out) if out is not None else default_output(path)
    if to_file:
        if target.resolve() == path.resolve():
            raise KamlogError(f"{target}: is the recording itself; choose another output")
        check_output(target, force=force)
    with guarded(path, "replay it"):
        recording = read(path)
        recording.check_usable("replay", allow_damaged=allow_damaged)
        scene, batch = scene_from_recording(recording)
        bp = _blueprint(scene, log_density_range(batch.series))
    stream = new_stream(path.stem)
    url = None
    if viewer is not None:
        try:
            connect_native(stream, viewer, default_blueprint=bp)
        except RuntimeError as exc:
            raise KamlogError(f"replay --spawn: cannot open a Rerun viewer ({' '.join(str(exc).split())})") from None
    elif serve:
        url = stream.serve_grpc(default_blueprint=bp)
        rr.serve_web_viewer(connect_to=url)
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
        return url
    data = rrd.read(flush=True)
    stream.disconnect()
    write_whole(target, lambda tmp: tmp.write_bytes(data))  # no partial .rrd, also on a full disk
    return target


__all__ = ["blueprint", "default_output", "log_recording", "replay"]

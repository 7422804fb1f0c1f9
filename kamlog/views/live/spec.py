"""What ``--view SPEC`` asks for, checked before anything opens: the viewer, its port, and for a native
Rerun viewer a display and the viewer's executable.

:func:`parse_view` turns a spec into a :class:`ViewSpec` or raises one ``KamlogError`` line (exit 2).
:func:`native_viewer` is the check every path that starts a native Rerun viewer makes first (``run --view
rerun``, ``replay --spawn``): Rerun's own spawn waits for a viewer that cannot open a window, and names a
missing executable in a paragraph.
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
from dataclasses import dataclass
from pathlib import Path

from kamlog.errors import KamlogError

DEFAULT_RERUN_PORT = 9876
"""Where Rerun's native viewer listens (Rerun's default)."""
DEFAULT_FOXGLOVE_PORT = 8765
"""Where ``--view foxglove`` serves (Foxglove's default)."""
CHOICES = "choose rerun, rerun+http://HOST:PORT/proxy, foxglove or foxglove:PORT"


@dataclass(frozen=True)
class NativeViewer:
    """A native Rerun viewer to send to.

    Attributes:
        port: where it listens.
        executable: the viewer to spawn, or None when one already listens on ``port``.
    """

    port: int
    executable: str | None

    @property
    def url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.port}/proxy"


@dataclass(frozen=True)
class ViewSpec:
    """A checked ``--view`` spec (picklable: a view's process gets it as it is).

    Attributes:
        text: the spec as given.
        kind: ``"rerun"`` or ``"foxglove"``.
        what: the viewer, for messages (``"Rerun viewer at rerun+http://..."``).
        url: a Rerun viewer or gRPC server to connect to (``rerun+http://...``).
        port: the Foxglove server's port.
        native: the native Rerun viewer to spawn or connect to (``--view rerun``).
    """

    text: str
    kind: str
    what: str
    url: str | None = None
    port: int | None = None
    native: NativeViewer | None = None


def parse_view(spec: str) -> ViewSpec:
    """Check ``--view SPEC`` without opening anything.

    Raises:
        KamlogError: an unknown spec, a bad or taken port, foxglove-sdk missing, or for ``rerun`` no viewer
            listening and no display or no viewer executable to start one.
    """
    if spec == "foxglove" or spec.startswith("foxglove:"):
        port = foxglove_port(spec)
        from kamlog.views.foxglove_view import require_foxglove

        require_foxglove()
        check_free(f"--view {spec}", port)
        return ViewSpec(spec, "foxglove", f"Foxglove server at ws://127.0.0.1:{port}", port=port)
    if spec == "rerun":
        native = native_viewer(f"--view {spec}", elsewhere="a viewer elsewhere: --view rerun+http://HOST:PORT/proxy")
        return ViewSpec(spec, "rerun", "Rerun viewer", native=native)
    if spec.startswith(("rerun+http://", "rerun+https://")):
        return ViewSpec(spec, "rerun", f"Rerun viewer at {spec}", url=spec)
    raise KamlogError(f"--view {spec}: {CHOICES}")


def foxglove_port(spec: str) -> int:
    if spec == "foxglove":
        return DEFAULT_FOXGLOVE_PORT
    try:
        return int(spec.split(":", 1)[1])
    except ValueError:
        raise KamlogError(f"--view {spec}: the port must be a number (foxglove:PORT)") from None


def check_free(what: str, port: int) -> None:
    """A port another program listens on is bad input, said before the run (the view's process would
    only find out after the run has started); ``what`` names the option for the error line."""
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers bind: TIME_WAIT is no obstacle
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as exc:
            raise KamlogError(f"{what}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc})") from None


def listening(port: int) -> bool:
    """Whether something accepts connections on 127.0.0.1:port."""
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


def native_viewer(what: str, *, elsewhere: str, port: int = DEFAULT_RERUN_PORT) -> NativeViewer:
    """The native Rerun viewer to use: one listening on ``port``, or one this machine can start.

    Args:
        what: the option asking, for the error line (``"replay --spawn"``).
        elsewhere: what to do instead, for the error line.
        port: where the viewer listens.

    Raises:
        KamlogError: none listens, and there is no display to open one in or no viewer executable.
    """
    if listening(port):
        return NativeViewer(port, None)
    problem = display_problem()
    if problem is not None:
        raise KamlogError(f"{what}: cannot open a Rerun viewer: {problem} ({elsewhere})")
    executable = rerun_executable()
    if executable is None:
        raise KamlogError(
            f"{what}: cannot open a Rerun viewer: no 'rerun' executable on PATH nor next to {sys.executable} "
            f"(it comes with rerun-sdk; {elsewhere})"
        )
    return NativeViewer(port, executable)


def rerun_executable() -> str | None:
    """The Rerun viewer's executable: on ``PATH``, else next to this Python (a venv's ``bin/``, which is not
    on ``PATH`` when kamlog is called by its full path), else the binary in the ``rerun_cli`` package."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    import importlib.util

    package = importlib.util.find_spec("rerun_cli")  # where the rerun-sdk wheel puts the viewer
    if package is not None and package.origin is not None:
        binary = Path(package.origin).with_name("rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    return None


def display_problem() -> str | None:
    """Why a native window cannot open here, or None. Linux needs a Wayland socket or an X server that
    answers; a ``DISPLAY`` left from a closed session would make a viewer fail only after seconds."""
    if not sys.platform.startswith("linux"):
        return None
    if os.environ.get("WAYLAND_SOCKET"):
        return None
    wayland = os.environ.get("WAYLAND_DISPLAY")
    # Path(dir, name) is name itself when the name is absolute, as Wayland allows.
    if wayland and Path(os.environ.get("XDG_RUNTIME_DIR", "/nonexistent"), wayland).exists():
        return None
    display = os.environ.get("DISPLAY")
    if not display:
        return "no display (DISPLAY is not set)" if not wayland else f"no Wayland socket {wayland}"
    return None if _x_server_answers(display) else f"no X server answers at DISPLAY={display}"


def _x_server_answers(display: str) -> bool:
    """Whether an X server accepts a connection at ``DISPLAY`` (``[host]:N[.screen]``)."""
    host, _, rest = display.rpartition(":")
    try:
        number = int(rest.split(".", 1)[0])
    except ValueError:
        return False
    if host in ("", "unix") or host.startswith("/"):
        paths = [host] if host.startswith("/") else [f"/tmp/.X11-unix/X{number}", f"\0/tmp/.X11-unix/X{number}"]
        for path in paths:  # the socket file, then Linux's abstract socket
            with socket.socket(socket.AF_UNIX) as probe:
                probe.settimeout(0.5)
                try:
                    probe.connect(path)
                    return True
                except OSError:
                    continue
        return False
    try:
        socket.create_connection((host, 6000 + number), timeout=0.5).close()
        return True
    except OSError:
        return False

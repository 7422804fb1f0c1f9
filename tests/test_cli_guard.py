"""The command line's last guard (issue 26): a bug is one line and exit 1, and a viewer that cannot open is
one line and exit 2, also on a machine with no display and kamlog called by its full path.

- an exception injected into the library function each command calls: ``kamlog: internal error: ...``
  and exit 1; with ``--debug`` the injected exception itself, with its own traceback;
- ``replay --spawn`` with no display, and with no viewer executable: one ``kamlog: error:`` line, exit 2;
- every command's ``--help`` and a bad argument under ``PATH=/usr/bin:/bin`` with no ``DISPLAY`` and no
  ``HOME``, kamlog run by its full path (a venv's ``bin/kamlog``) as a pipx or venv user does.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.runner import run
from kamlog.views.live import spec

REPO = Path(__file__).resolve().parents[1]
BARE = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)}
"""``env -i PATH=/usr/bin:/bin``: no DISPLAY, no HOME, the venv's bin/ not on PATH."""


class Injected(Exception):
    """The bug a test plants in a library function."""


def _boom(*args, **kwargs):
    raise Injected("planted\nover two lines")


# Each command, the library function it calls (monkeypatched to raise), and arguments that reach it.
# {tmp}: the test's folder. A command added to the CLI must be added here (the test enumerates them).
INJECT = {
    "run": (
        "kamlog.progress",
        "run_with_progress",
        ["--target", "banana", "--iterations", "9", "--burn-in", "2", "-o", "{tmp}/r.mcap"],
    ),
    "stats": ("kamlog.analysis.stats", "report", ["{tmp}"]),
    "grasps": ("kamlog.analysis.grasps", "grasps", ["{tmp}"]),
    "report": ("kamlog.analysis.report", "report", ["{tmp}", "-o", "{tmp}/report.html"]),
    "seed-from": ("kamlog.seeds", "seed_from", ["{tmp}/r.mcap"]),
    "replay": ("kamlog.analysis.replay", "replay", ["{tmp}/r.mcap"]),
    "reproduce": ("kamlog.analysis.experiments", "reproduce", ["--target", "banana", "-o", "{tmp}/grid"]),
    "verify": ("kamlog.verify", "verify", ["{tmp}/r.mcap"]),
}


def _commands() -> list[str]:
    return sorted(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


def test_every_command_is_in_the_injection_table():
    assert sorted(INJECT) == _commands()


@pytest.mark.parametrize("command", sorted(INJECT))
def test_an_unexpected_exception_is_one_line_and_exit_1(command, tmp_path, monkeypatch):
    import importlib

    module, name, args = INJECT[command]
    monkeypatch.setattr(importlib.import_module(module), name, _boom)
    argv = [command, *(a.replace("{tmp}", str(tmp_path)) for a in args)]
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 1, result.output
    assert result.stderr.splitlines() == [
        "kamlog: internal error: Injected: planted over two lines (a bug in kamlog: run again with --debug for the "
        "traceback, and please report it)"
    ]
    # --debug: the planted exception itself, raised from the planted function (not one raised by the guard).
    result = CliRunner().invoke(app, ["--debug", *argv])
    assert type(result.exception) is Injected
    frames = []
    tb = result.exception.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame.f_code.co_name)
        tb = tb.tb_next
    assert frames[-1] == "_boom"


def test_debug_prints_the_original_traceback_and_nothing_of_the_guard(tmp_path):
    code = (
        "import kamlog.analysis.stats as s\n"
        "def report(*a, **k):\n    raise ZeroDivisionError('planted')\n"
        "s.report = report\n"
        "from kamlog.cli import app\n"
        f"app(['--debug', 'stats', {str(tmp_path)!r}], prog_name='kamlog')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], env=BARE, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr.startswith("Traceback (most recent call last):"), done.stderr
    assert done.stderr.strip().splitlines()[-1] == "ZeroDivisionError: planted"
    assert "During handling" not in done.stderr and "AttributeError" not in done.stderr


def _kamlog() -> list[str]:
    """kamlog by its full path (the venv's console script), or ``python -m kamlog`` where it has none."""
    script = Path(sys.executable).parent / "kamlog"
    return [str(script)] if script.exists() else [sys.executable, "-m", "kamlog"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "b.mcap"
    run(RunConfig(target="banana", iterations=30, burn_in=5, rng_seed=1, initial_history_size=200), path)
    return path


@pytest.mark.parametrize("display", [None, ":987"], ids=["no DISPLAY", "no X server"])
def test_replay_spawn_without_a_display_is_one_line_and_exit_2(recording, display):
    env = dict(BARE, **({"DISPLAY": display} if display else {}))
    # The timeout only catches the hang this guards against (it waited for a viewer for over 60 s).
    done = subprocess.run(
        [*_kamlog(), "replay", str(recording), "--spawn"], env=env, capture_output=True, text=True, timeout=60
    )
    why = "no display (DISPLAY is not set)" if display is None else f"no X server answers at DISPLAY={display}"
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines() == [
        f"kamlog: error: replay --spawn: cannot open a Rerun viewer: {why} (write an .rrd: omit --spawn)"
    ]
    assert not recording.with_suffix(".rrd").exists()


def test_replay_spawn_without_a_viewer_executable_is_one_line_and_exit_2(recording, monkeypatch, tmp_path):
    monkeypatch.setattr(spec, "display_problem", lambda: None)  # as on a desktop
    monkeypatch.setattr(spec, "rerun_executable", lambda: None)  # ... without rerun-sdk's viewer
    result = CliRunner().invoke(app, ["replay", str(recording), "--spawn"])
    assert result.exit_code == 2
    assert result.stderr.splitlines() == [
        "kamlog: error: replay --spawn: cannot open a Rerun viewer: no 'rerun' executable on PATH nor next to "
        f"{sys.executable} (it comes with rerun-sdk; write an .rrd: omit --spawn)"
    ]


def test_the_viewer_is_found_next_to_python_when_its_bin_is_not_on_path(monkeypatch):
    beside = Path(sys.executable).parent / "rerun"
    if not beside.exists():
        pytest.skip("no rerun viewer next to this Python")
    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    assert spec.rerun_executable() == str(beside)


def test_an_x_server_that_answers_is_a_display(monkeypatch):
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_SOCKET", raising=False)
    monkeypatch.setenv("DISPLAY", ":987")
    assert spec.display_problem() == "no X server answers at DISPLAY=:987"
    with socket.socket(socket.AF_UNIX) as server:  # an X server's abstract socket (Linux), no file needed
        server.bind("\0/tmp/.X11-unix/X987")
        server.listen()
        assert spec.display_problem() is None
    monkeypatch.delenv("DISPLAY")
    assert spec.display_problem() == "no display (DISPLAY is not set)"


def test_run_view_rerun_without_a_display_is_one_line_before_the_run(tmp_path):
    out = tmp_path / "v.mcap"
    args = ["run", "--target", "banana", "--iterations", "20", "--burn-in", "5", "-q", "-o", str(out)]
    done = subprocess.run([*_kamlog(), *args, "--view", "rerun"], env=BARE, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "kamlog: error: --view rerun: cannot open a Rerun viewer: no display (DISPLAY is not set) "
        "(a viewer elsewhere: --view rerun+http://HOST:PORT/proxy)"
    ]
    assert not out.exists()


def test_help_and_a_bad_argument_of_every_command_in_a_bare_environment(tmp_path):
    calls = {("kamlog", "--help"): ["--help"], ("kamlog", "none"): []}
    for command in _commands():
        calls[(command, "--help")] = [command, "--help"]
        calls[(command, "bad")] = [command, "--no-such-option"]
    # All at once: each is a fresh interpreter, and they do not depend on each other.
    running = {
        key: subprocess.Popen(
            [*_kamlog(), *argv], env=BARE, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for key, argv in calls.items()
    }
    for (command, kind), process in running.items():
        out, err = process.communicate(timeout=120)
        if kind == "--help":
            assert process.returncode == 0 and err == "", (command, err)
            assert out.startswith("Usage: kamlog"), (command, out)
        elif kind == "none":  # kamlog alone: the whole help on stderr, exit 2
            assert process.returncode == 2 and out == ""
            assert err.startswith("Usage: kamlog") and "Commands:" in err.splitlines(), err
        else:
            assert process.returncode == 2, (command, err)
            assert err.splitlines() == [
                f"kamlog: error: kamlog {command}: No such option: --no-such-option (see kamlog {command} --help)"
            ], err
    assert not list(tmp_path.iterdir())  # nothing written (no config or cache folder without HOME either)


class PanicException(BaseException):
    """As a Rust binding's panic reaches Python (pyo3's ``PanicException``): not an ``Exception``."""


def _panic(*args, **kwargs):
    raise PanicException("called `Option::unwrap()` on a `None` value")


def test_a_base_exception_from_a_binding_is_one_line_and_exit_1(tmp_path, monkeypatch):
    """A ``BaseException`` that is not an ``Exception`` (a Rust panic) is a bug: one line and exit 1; with
    ``--debug`` the panic itself.

    Guards against an outer guard that catches ``Exception`` only, which lets a panic out as a traceback."""
    import kamlog.analysis.grasps

    monkeypatch.setattr(kamlog.analysis.grasps, "grasps", _panic)
    result = CliRunner().invoke(app, ["grasps", str(tmp_path)])
    assert result.exit_code == 1
    assert result.stderr.splitlines() == [
        "kamlog: internal error: PanicException: called `Option::unwrap()` on a `None` value (a bug in kamlog: "
        "run again with --debug for the traceback, and please report it)"
    ]
    with pytest.raises(PanicException):  # the test runner catches Exception only: the panic gets through
        CliRunner().invoke(app, ["--debug", "grasps", str(tmp_path)])


def test_debug_with_a_user_error_raises_it_with_its_traceback(tmp_path):
    """A user error is one line and exit 2; with ``--debug`` it is raised where the library raised it.

    Guards against a ``--debug`` that the command's guard or the outer guard ignores (the user then gets
    the one line again, with no way to see where it came from)."""
    from kamlog.errors import KamlogError

    missing = tmp_path / "missing"
    result = CliRunner().invoke(app, ["grasps", str(missing)])
    assert result.exit_code == 2
    assert result.stderr == f"kamlog: error: {missing}: no such file or folder\n"
    result = CliRunner().invoke(app, ["--debug", "grasps", str(missing)])
    assert type(result.exception) is KamlogError and str(result.exception) == f"{missing}: no such file or folder"
    assert "kamlog: error:" not in result.stderr
    tb = result.exception.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    assert tb is not None and tb.tb_frame.f_code.co_filename.endswith("inputs.py")
    # the next command without --debug is one line again (the flag does not stay set)
    assert CliRunner().invoke(app, ["grasps", str(missing)]).stderr.count("\n") == 1


@pytest.mark.parametrize(
    ("raised", "line", "code"),
    [
        (OSError(28, "No space left on device", "out/g.csv"), "kamlog: error: out/g.csv: No space left on device", 1),
        (KeyboardInterrupt(), "kamlog: interrupted", 130),
        (typer.Abort(), "kamlog: interrupted", 130),  # what typer makes of EOF at a prompt
    ],
    ids=["OSError", "KeyboardInterrupt", "Abort"],
)
def test_an_io_failure_and_an_interrupt_are_one_line_on_stderr(raised, line, code, tmp_path, monkeypatch):
    """An unworded I/O failure is one line naming the file, exit 1; Ctrl-C and an aborted prompt are
    ``kamlog: interrupted``, exit 130; each on stderr, stdout empty. With ``--debug`` the OSError itself.

    Guards against these lines sent to stdout (a ``--format csv`` pipe would get them), an interrupt
    handler that prints and falls through (a traceback of its own), and ``--debug`` ignored for an
    OSError."""
    import kamlog.analysis.grasps

    def fail(*args, **kwargs):
        raise raised

    monkeypatch.setattr(kamlog.analysis.grasps, "grasps", fail)
    result = CliRunner().invoke(app, ["grasps", str(tmp_path)])
    assert (result.exit_code, result.stderr, result.stdout) == (code, line + "\n", "")
    if isinstance(raised, OSError):
        assert CliRunner().invoke(app, ["--debug", "grasps", str(tmp_path)]).exception is raised

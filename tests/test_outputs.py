"""The output policy (``kamlog.outputs``): each rule on its own, then every command that writes against every
hostile output, generated as the product of the two.

A hostile output is an existing file without ``--force``, a folder where a file is expected, a path under a
file, a folder where no file can be made, and the command's own input reached another way (a symlink, a
hard link, a relative spelling, a linked folder). Each must give exit code 2 and one ``kamlog: error:`` line
naming the path and the problem, and leave the folder as it was (nothing written, nothing changed).
"""

from __future__ import annotations

import ast
import hashlib
import os
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.outputs import check_output, check_output_folder, output_path, same_file
from kamlog.runner import default_name, prepare, run

PACKAGE = Path(__file__).resolve().parents[1] / "kamlog"
ROOT = os.geteuid() == 0  # root writes into any folder: a folder's mode refuses nothing to it
QUICK = ["--target", "gaussian", "--iterations", "50", "--burn-in", "10", "--rng-seed", "3", "-q"]
PRIOR_RUN = RunConfig(target="gaussian", iterations=50, burn_in=10, rng_seed=3)


# --------------------------------------------------------------------------------------------------
# same_file: os.path.samefile, and for a path not made yet the file it would be
# --------------------------------------------------------------------------------------------------


def test_same_file_follows_links_and_spellings(tmp_path, monkeypatch):
    real = tmp_path / "run.mcap"
    real.write_bytes(b"x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.mcap").symlink_to(real)
    (tmp_path / "alias").symlink_to(tmp_path)
    os.link(real, tmp_path / "hard.mcap")
    monkeypatch.chdir(tmp_path)
    for other in ("link.mcap", "hard.mcap", "sub/../run.mcap", "./run.mcap", "alias/run.mcap", str(real)):
        assert same_file(other, real), other
    (tmp_path / "other.mcap").write_bytes(b"x")
    assert not same_file("other.mcap", real)


def test_same_file_of_paths_not_made_yet(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "sub")
    (tmp_path / "dangling.mcap").symlink_to(tmp_path / "sub" / "later.mcap")
    monkeypatch.chdir(tmp_path)
    assert same_file("alias/new/x.mcap", tmp_path / "sub" / "new" / "x.mcap")
    assert same_file("dangling.mcap", "sub/later.mcap")  # writing the link writes its target
    assert not same_file("alias/x.mcap", "sub/y.mcap")
    assert not same_file("alias/x.mcap", "x.mcap")
    assert not same_file("bad\0name", "x.mcap")


# --------------------------------------------------------------------------------------------------
# check_output and check_output_folder, rule by rule
# --------------------------------------------------------------------------------------------------


def test_each_rule_of_an_output_file(tmp_path):
    (tmp_path / "in.mcap").write_bytes(b"in")
    (tmp_path / "old.csv").write_bytes(b"old")
    (tmp_path / "blocker").write_bytes(b"b")
    (tmp_path / "link.csv").symlink_to(tmp_path / "in.mcap")
    refused = {
        "in.mcap": (dict(force=True, inputs=[tmp_path / "link.csv"]), "is the command's input"),
        "link.csv": (dict(force=True, inputs=[tmp_path / "in.mcap"], what="recording"), "is the command's recording"),
        ".": (dict(force=True), "is a folder, not a file"),
        "old.csv": ({}, "already exists; refusing to overwrite it (use --force)"),
        "blocker/x.csv": (dict(force=True), "blocker is not a folder"),
    }
    for name, (options, words) in refused.items():
        with pytest.raises(KamlogError, match=rf"^{tmp_path / name}: .*{re.escape(words)}"):
            check_output(tmp_path / name, **options)
    with pytest.raises(KamlogError, match=r"^/dev/null: is not a regular file"):
        check_output("/dev/null", force=True)
    assert check_output("/dev/null", force=True, in_place=True) == Path("/dev/null")  # a recording writes into it
    with pytest.raises(KamlogError, match=r"^/proc/kamlog/x\.csv: folder /proc is not writable"):
        check_output("/proc/kamlog/x.csv")
    assert check_output(tmp_path / "old.csv", force=True) == tmp_path / "old.csv"
    assert check_output(tmp_path / "new" / "deeper" / "x.csv") == tmp_path / "new" / "deeper" / "x.csv"
    assert check_output(None) is None
    assert (tmp_path / "old.csv").read_bytes() == b"old" and not (tmp_path / "new").exists()


def test_each_rule_of_an_output_folder(tmp_path):
    (tmp_path / "file").write_bytes(b"f")
    with pytest.raises(KamlogError, match="file: is a file, not a folder"):
        check_output_folder(tmp_path / "file")
    with pytest.raises(KamlogError, match="file is not a folder"):
        check_output_folder(tmp_path / "file" / "sub")
    with pytest.raises(KamlogError, match="folder /proc is not writable"):
        check_output_folder("/proc/kamlog")
    assert check_output_folder(tmp_path / "new" / "x") == tmp_path / "new" / "x"
    assert check_output_folder(tmp_path) == tmp_path and not (tmp_path / "new").exists()


@pytest.mark.skipif(ROOT, reason="root may write into a read-only folder")
def test_a_read_only_folder_is_refused(tmp_path):
    (tmp_path / "ro").mkdir(mode=0o555)
    with pytest.raises(KamlogError, match="ro is not writable"):
        check_output(tmp_path / "ro" / "x.csv")
    with pytest.raises(KamlogError, match="ro is not writable"):
        check_output_folder(tmp_path / "ro" / "sub")


def test_a_trailing_slash_names_a_folder(tmp_path):
    assert output_path(f"{tmp_path}/new/", "stats.csv") == tmp_path / "new" / "stats.csv"
    assert output_path(tmp_path, "stats.csv") == tmp_path / "stats.csv"
    assert output_path(tmp_path / "x.csv", "stats.csv") == tmp_path / "x.csv"
    with pytest.raises(KamlogError, match="is a folder; give a file name"):
        output_path(f"{tmp_path}/", None)


def _strings(source: str) -> list[str]:
    """The string literals of a module (f-strings' text included), its docstrings left out."""
    tree = ast.parse(source)
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
    }
    return [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
    ]


def test_the_refusals_are_worded_in_one_module():
    """No other module words an output refusal its own way, nor tests a path for being an input."""
    words = ("already exists", "refusing to overwrite", "not writable", "is a folder, not a file", "another output")
    found = [
        f"{path.relative_to(PACKAGE)}: {word}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.name != "outputs.py"
        for text in _strings(path.read_text())
        for word in words
        if word in text
    ]
    found += [str(p) for p in sorted(PACKAGE.rglob("*.py")) if p.name != "outputs.py" and "samefile" in p.read_text()]
    assert not found, found


# --------------------------------------------------------------------------------------------------
# Every command that writes, against every hostile output
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Writer:
    """A command line that writes ``{out}``; ``default`` is the file a folder ``-o DIR/`` gets (None: no folder
    form); its input is ``run.mcap`` in the test folder."""

    args: tuple[str, ...]
    default: str | None


WRITERS = {
    "run": Writer(("run", *QUICK, "--prior", "{run}", "-o", "{out}"), "<run>"),
    "seed-from": Writer(("seed-from", "{run}", "-o", "{out}"), "run_chain.seed.mcap"),
    "stats -o": Writer(("stats", "{run}", "--format", "csv", "-o", "{out}"), "stats.csv"),
    "stats --figure": Writer(("stats", "{run}", "--view", "reasons", "--figure", "{out}"), None),
    "grasps -o": Writer(("grasps", "{run}", "--format", "csv", "-o", "{out}"), "grasps.csv"),
    "grasps --seed-out": Writer(("grasps", "{run}", "--seed-out", "{out}"), None),
    "report -o": Writer(("report", "{folder}", "-o", "{out}"), "report.html"),
    "replay -o": Writer(("replay", "{run}", "-o", "{out}"), "run.rrd"),
    "replay --to foxglove -o": Writer(("replay", "{run}", "--to", "foxglove", "-o", "{out}"), "run.foxglove.mcap"),
}


@dataclass(frozen=True)
class Hostile:
    """An output in the way: ``make(folder, default file name)`` builds it and returns ``(-o value, whether
    --force is given, the words the error line must hold)``."""

    make: Callable[[Path, str | None], tuple[str, bool, list[str]]]
    root_can_write: bool = False  # the case means nothing to root


def _existing(folder: Path, default: str | None) -> tuple[str, bool, list[str]]:
    (folder / "victim.out").write_bytes(b"keep me")
    return str(folder / "victim.out"), False, [f"{folder / 'victim.out'}: already exists", "use --force"]


def _a_folder(folder: Path, default: str | None) -> tuple[str, bool, list[str]]:
    if default is None:  # an option without a folder form: the folder itself is in the way
        (folder / "adir").mkdir()
        return str(folder / "adir"), True, [f"{folder / 'adir'}: is a folder, not a file"]
    (folder / "adir" / default).mkdir(parents=True)  # -o DIR/ whose default file is a folder
    return f"{folder / 'adir'}/", True, [f"{folder / 'adir' / default}: is a folder, not a file"]


def _under_a_file(folder: Path, default: str | None) -> tuple[str, bool, list[str]]:
    (folder / "blocker").write_bytes(b"a file")
    return str(folder / "blocker" / "x.out"), False, [f"{folder / 'blocker' / 'x.out'}:", "blocker is not a folder"]


def _in_proc(folder: Path, default: str | None) -> tuple[str, bool, list[str]]:
    return "/proc/kamlog-outputs/x.out", False, ["/proc/kamlog-outputs/x.out:", "folder /proc is not writable"]


def _read_only(folder: Path, default: str | None) -> tuple[str, bool, list[str]]:
    (folder / "ro").mkdir(mode=0o555)
    return str(folder / "ro" / "x.out"), False, [f"{folder / 'ro' / 'x.out'}:", "ro is not writable"]


def _as_input(spell: Callable[[Path], str]) -> Callable[[Path, str | None], tuple[str, bool, list[str]]]:
    def make(folder: Path, default: str | None) -> tuple[str, bool, list[str]]:
        out = spell(folder)
        return out, True, [f"{out}: is the command's", "; choose another output"]

    return make


def _symlink(folder: Path) -> str:
    (folder / "link.mcap").symlink_to(folder / "run.mcap")
    return str(folder / "link.mcap")


def _hard_link(folder: Path) -> str:
    os.link(folder / "run.mcap", folder / "hard.mcap")
    return str(folder / "hard.mcap")


def _relative(folder: Path) -> str:
    (folder / "sub").mkdir()
    return "sub/../run.mcap"  # the test runs in the folder


def _linked_folder(folder: Path) -> str:
    (folder / "alias").symlink_to(folder)
    return "alias/run.mcap"


HOSTILE = {
    "existing file without --force": Hostile(_existing),
    "a folder where a file is expected": Hostile(_a_folder),
    "under a file": Hostile(_under_a_file),
    "folder /proc": Hostile(_in_proc),
    "read-only folder": Hostile(_read_only, root_can_write=True),
    "the input through a symlink": Hostile(_as_input(_symlink)),
    "the input through a hard link": Hostile(_as_input(_hard_link)),
    "the input by a relative path": Hostile(_as_input(_relative)),
    "the input through a linked folder": Hostile(_as_input(_linked_folder)),
}


def _fingerprint(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` (links not followed): a file's bytes, a link's target, a folder's mode."""
    found = {}
    for where, folders, files in os.walk(folder):
        for name in folders + files:
            path = Path(where) / name
            if path.is_symlink():
                found[str(path)] = f"-> {os.readlink(path)}"
            elif path.is_dir():
                found[str(path)] = f"dir {path.stat().st_mode:o}"
            else:
                found[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> tuple[Path, str]:
    """A run recording to give as every command's input, and the default name of ``run``'s recording."""
    recording = tmp_path_factory.mktemp("outputs") / "run.mcap"
    run(PRIOR_RUN, recording)
    config = RunConfig(target="gaussian", iterations=50, burn_in=10, rng_seed=3, prior=str(recording))
    prepared = prepare(config, sink="memory")
    return recording, default_name(prepared.config, prepared.prior)


def _refused(folder: Path, argv: list[str], words: list[str]) -> None:
    before = _fingerprint(folder)
    result = CliRunner().invoke(app, argv)
    assert isinstance(result.exception, SystemExit) and result.exit_code == 2, (argv, result.output)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("kamlog: error: "), (argv, result.output)
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert _fingerprint(folder) == before, f"{argv}: files changed or left behind"


@pytest.mark.parametrize("case", HOSTILE)
@pytest.mark.parametrize("command", WRITERS)
def test_every_writer_refuses_every_hostile_output(source, tmp_path, monkeypatch, command, case):
    recording, run_name = source
    hostile, writer = HOSTILE[case], WRITERS[command]
    if hostile.root_can_write and ROOT:
        pytest.skip("root may write into a read-only folder")
    shutil.copy(recording, tmp_path / "run.mcap")
    monkeypatch.chdir(tmp_path)
    default = run_name if writer.default == "<run>" else writer.default
    out, force, words = hostile.make(tmp_path, default)
    given = {"run": str(tmp_path / "run.mcap"), "folder": str(tmp_path), "out": out}
    argv = [a.format(**given) for a in writer.args] + (["--force"] if force else [])
    try:
        _refused(tmp_path, argv, words)
    finally:
        for where, _, _ in os.walk(tmp_path):
            os.chmod(where, 0o755)  # pytest removes the folder afterwards


def test_each_writer_writes_where_nothing_is_in_the_way(source, tmp_path, monkeypatch):
    """The refusals above come from the outputs: in a clean folder the same command lines succeed (grasps get as
    far as reading the run)."""
    recording, _ = source
    shutil.copy(recording, tmp_path / "run.mcap")
    monkeypatch.chdir(tmp_path)
    failed = {}
    for command, writer in WRITERS.items():
        out = tmp_path / "fresh" / command.replace(" ", "_")
        given = {"run": str(tmp_path / "run.mcap"), "folder": str(tmp_path), "out": str(out)}
        result = CliRunner().invoke(app, [a.format(**given) for a in writer.args])
        if command.startswith("grasps"):  # past the output checks, the run is read: a gaussian has no grasps
            if "an analytic target has no grasps" not in result.output:
                failed[command] = result.output
        elif result.exit_code != 0 or not out.is_file():
            failed[command] = result.output
    assert failed == {}, failed


REPRODUCE = ("reproduce", "table2", "--target", "gaussian", "--iterations-scale", "0.001", "-q", "-o", "{out}")

FOLDER_HOSTILE = {
    "a file where a folder is expected": lambda f: (f / "run.mcap", ["run.mcap: is a file, not a folder"]),
    "under a file": lambda f: (f / "run.mcap" / "sub", ["run.mcap is not a folder"]),
    "folder /proc": lambda f: (Path("/proc/kamlog-outputs"), ["/proc/kamlog-outputs:", "folder /proc is not writable"]),
}


@pytest.mark.parametrize("case", FOLDER_HOSTILE)
def test_reproduce_refuses_every_hostile_output_folder(source, tmp_path, case):
    shutil.copy(source[0], tmp_path / "run.mcap")
    out, words = FOLDER_HOSTILE[case](tmp_path)
    _refused(tmp_path, [a.format(out=out) for a in REPRODUCE], words)


@pytest.mark.skipif(ROOT, reason="root may write into a read-only folder")
def test_reproduce_refuses_a_read_only_output_folder(tmp_path):
    (tmp_path / "ro").mkdir(mode=0o555)
    try:
        _refused(tmp_path, [a.format(out=tmp_path / "ro" / "grid") for a in REPRODUCE], ["ro is not writable"])
    finally:
        os.chmod(tmp_path / "ro", 0o755)

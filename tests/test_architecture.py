"""Invariants of docs/architecture.md that a test can hold: the sampler knows nothing of MuJoCo, no module uses
another's private names, and the recording's MCAP format layer imports nothing of kamlog's recordings."""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path


def _modules_loaded_by(statement: str) -> set[str]:
    code = f"import sys; {statement}; print('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_the_sampler_loads_neither_mujoco_nor_the_simulator():
    loaded = _modules_loaded_by("import kamlog.sampler, kamlog.sampler.targets; from kamlog.sampler import sample")
    assert "kamlog.sampler.chain" in loaded  # the check looks at a real import
    assert not {m for m in loaded if m == "mujoco" or m.startswith(("mujoco.", "kamlog.sim"))}


def test_the_check_sees_an_import_of_the_simulator():
    assert "mujoco" in _modules_loaded_by("import kamlog.sim.scene")


# --------------------------------------------------------------------------------------------------
# No module uses another module's private names; the recording package's format layer stands alone
# --------------------------------------------------------------------------------------------------

PACKAGE = Path(__file__).resolve().parent.parent / "kamlog"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _kamlog_imports(source: str, module: str, is_package: bool) -> Iterator[tuple[int, str, str]]:
    """``(line, module imported from, name)`` of every import from kamlog in ``source``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            if target == "kamlog" or target.startswith("kamlog."):
                for alias in node.names:
                    yield node.lineno, target, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "kamlog" or alias.name.startswith("kamlog."):
                    yield node.lineno, alias.name, ""


def private_uses(source: str, module: str, is_package: bool = False) -> list[str]:
    """Where ``source`` (the text of ``module``) uses another kamlog module's private name: imported by
    name (``from kamlog.x import _y``) or reached as an attribute of an imported kamlog module
    (``from kamlog.x import y; y._z``, ``import kamlog.x; kamlog.x._y``)."""
    found, bound = [], {}
    for line, target, name in _kamlog_imports(source, module, is_package):
        if not name:  # import kamlog.x.y binds kamlog (or its alias)
            bound[target.split(".")[0]] = "kamlog"
            continue
        if _is_private(name) and target != module:
            found.append(f"{module}:{line} imports {target}.{name}")
        bound[name] = f"{target}.{name}"
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and _is_private(node.attr):
            chain, value = [], node.value
            while isinstance(value, ast.Attribute):
                chain.append(value.attr)
                value = value.value
            if isinstance(value, ast.Name) and value.id in bound:
                owner = ".".join([bound[value.id], *reversed(chain)])
                if owner != module:
                    found.append(f"{module}:{node.lineno} uses {owner}.{node.attr}")
    return found


def _sources() -> Iterator[tuple[Path, str, bool]]:
    for path in sorted(PACKAGE.rglob("*.py")):
        yield path, _module_name(path), path.name == "__init__.py"


def test_no_module_uses_another_modules_private_names():
    """The package, its benchmarks and scripts (the tests may look inside the modules they test)."""
    found = []
    for path, module, is_package in _sources():
        found += private_uses(path.read_text(), module, is_package)
    for folder in ("bench", "scripts"):
        for path in sorted((PACKAGE.parent / folder).glob("*.py")):
            found += private_uses(path.read_text(), f"{folder}.{path.stem}")
    assert not found, "give the shared helper a public name:\n" + "\n".join(found)


def test_the_private_name_check_sees_each_form():
    assert private_uses("from kamlog.recording.encoding import _decoder", "kamlog.recording.reader")
    assert private_uses("from .encoding import _decoder", "kamlog.recording.reader")
    assert private_uses("from kamlog.recording import chunks\nchunks._split(b'')", "kamlog.recording.scanner")
    assert private_uses("import kamlog.recording.writer\nkamlog.recording.writer._fits(1, 8)", "kamlog.runner")
    assert not private_uses("from kamlog.recording.encoding import decoder as _decoder", "kamlog.recording.reader")
    assert not private_uses("from kamlog.errors import KamlogError\nKamlogError.__name__", "kamlog.cli")


def test_the_mcap_format_layer_knows_nothing_of_kamlogs_recordings():
    """``kamlog.recording.format`` imports only itself and ``kamlog.errors``: no schemas, no JSON, no file policy."""
    allowed = ("kamlog.recording.format", "kamlog.errors")
    found = []
    for path, module, is_package in _sources():
        if not module.startswith("kamlog.recording.format"):
            continue
        for line, target, _name in _kamlog_imports(path.read_text(), module, is_package):
            if not target.startswith(allowed):
                found.append(f"{module}:{line} imports {target}")
    assert not found, found


def test_the_output_policy_is_on_the_ground_floor():
    """``kamlog.outputs`` imports only ``kamlog.errors``, so every command can use it; the views import nothing
    of ``kamlog.analysis`` (the reading room stands above them)."""
    found = []
    for path, module, is_package in _sources():
        for line, target, _name in _kamlog_imports(path.read_text(), module, is_package):
            if module == "kamlog.outputs" and target != "kamlog.errors":
                found.append(f"{module}:{line} imports {target}")
            if module.startswith("kamlog.views") and target.startswith("kamlog.analysis"):
                found.append(f"{module}:{line} imports {target}")
    assert not found, found

"""Docstrings state contracts: every module docstring under kamlog/ is at most 10 lines, and nothing cites notes
that are not in the repository.

A module docstring says what the module provides, its inputs and outputs, invariants and errors; the reasoning
behind it lives in docs/. One test case per module, so a failure names the file. Lines are counted as
``ast.get_docstring(..., clean=False).strip().splitlines()``. The second check looks at every docstring, bare
string statement and comment in kamlog/, and at docs/ and README.md.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "kamlog"
MAX_LINES = 10
UNSHIPPED = re.compile(r"DESIGN\.md|STYLE\.md|reference/")
"""Notes that live outside the repository: a user cannot follow a citation of them."""

MODULES = sorted(PACKAGE.rglob("*.py"))
DOCS = [*sorted((ROOT / "docs").rglob("*.md")), ROOT / "README.md"]
CODE = [
    *MODULES,
    *(p for folder in ("tests", "bench", "scripts") for p in sorted((ROOT / folder).rglob("*.py"))),
]
"""Every Python file of the repository; this file names the notes on purpose and is left out."""
CODE.remove(Path(__file__).resolve())


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


def module_docstring_lines(source: str) -> int | None:
    """Lines of the module docstring (stripped, not dedented), or None without one."""
    doc = ast.get_docstring(ast.parse(source), clean=False)
    return None if doc is None else len(doc.strip().splitlines())


def prose(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every bare string statement (docstrings included) and every comment."""
    found = [
        (node.lineno, node.value.value)
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)
    ]
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            found.append((token.start[0], token.string))
    return found


def test_the_package_is_found():
    assert len(MODULES) > 50 and PACKAGE / "__init__.py" in MODULES


@pytest.mark.parametrize("path", MODULES, ids=_name)
def test_module_docstring_is_short(path: Path) -> None:
    lines = module_docstring_lines(path.read_text(encoding="utf-8"))
    assert lines is not None, f"{_name(path)}: no module docstring (it states the module's contract)"
    assert lines <= MAX_LINES, (
        f"{_name(path)}: module docstring of {lines} lines (at most {MAX_LINES}): keep the contract, move the "
        "reasoning to its docs/ page"
    )


@pytest.mark.parametrize("path", CODE, ids=_name)
def test_no_citation_of_unshipped_notes_in_code(path: Path) -> None:
    found = prose(path.read_text(encoding="utf-8"))
    cited = [f"line {line}: {text.strip()[:80]}" for line, text in found if UNSHIPPED.search(text)]
    assert not cited, f"{_name(path)} cites notes that are not in the repository: " + "; ".join(cited)


@pytest.mark.parametrize("path", DOCS, ids=_name)
def test_no_citation_of_unshipped_notes_in_docs(path: Path) -> None:
    cited = [
        f"line {i}" for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1) if UNSHIPPED.search(line)
    ]
    assert not cited, f"{_name(path)} cites notes that are not in the repository: {', '.join(cited)}"


def test_the_checks_can_fail() -> None:
    """The counters see what they are meant to see (a check that cannot fail is no check)."""
    long = '"""' + "\n".join(f"line {i}" for i in range(11)) + '\n"""\n'
    assert module_docstring_lines(long) == 11
    assert module_docstring_lines("x = 1\n") is None
    code = '"""Module."""\n\n# see DESIGN.md\nx = 1\n"""STYLE.md item 3."""\n'
    assert [t for _, t in prose(code) if UNSHIPPED.search(t)] == ["STYLE.md item 3.", "# see DESIGN.md"]

"""Mutation check of kamlog's critical modules: which small changes to the code do the tests miss?

Each mutant is one change at one place of one module, found on its syntax tree and written into the
source text at that place (the rest of the file untouched):

- ``compare``: a comparison operator flipped at its boundary or negated (``<`` → ``<=``, ``==`` → ``!=``,
  ``in`` → ``not in`` ...);
- ``constant``: a number changed (an int n → n + 1, a float x → 2x, 0.0 → 1.0) or a bool negated;
- ``arith``: ``+`` ↔ ``-``, ``*`` ↔ ``/``;
- ``boolean``: ``and`` ↔ ``or``, ``not x`` → ``x``;
- ``delete``: an assignment, call statement, ``return``'s value or ``raise`` replaced by ``pass`` /
  ``return None``.

Every mutant runs the module's tests (``pytest -x``, fastest file first) in a temporary copy of the
tree, with a time limit; a test failure, an error or the time limit kills it. Survivors are listed
with their place, for a reader to judge: some are equivalent (they change nothing observable).

Outside CI, niced, on this tree (the working copy, not git's HEAD)::

    nice -n 5 python scripts/mutate.py                       # every mutant of every module (slow)
    nice -n 5 python scripts/mutate.py --sample 15 --seed 1  # 15 random mutants per module
    python scripts/mutate.py --module claims --list          # the mutants, without running them
    python scripts/mutate.py --module scanner --line 205     # the mutants of one line (a survivor again)

The kill rates measured are in ``docs/mutation.md``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import os
import random
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclasses.dataclass(frozen=True)
class Target:
    """A module under mutation: its path, the functions to mutate (None: all), and its tests."""

    path: str
    functions: tuple[str, ...] | None
    tests: tuple[str, ...]


TARGETS = {
    "hold": Target(
        "kamlog/sim/hold.py",
        None,
        (
            "tests/test_hold.py",
            "tests/test_grasp_lift.py::test_the_strict_profile_rejects_the_heavier_pan_that_the_lift_keeps",
            "tests/test_grasp_lift.py",
        ),
    ),
    "claims": Target("kamlog/analysis/claims.py", None, ("tests/test_claims.py",)),
    "scanner": Target(
        "kamlog/recording/format/scanner.py",
        None,
        ("tests/test_recording.py", "tests/test_recording_mcap.py", "tests/test_fuzz_recordings.py"),
    ),
    "chunks": Target(
        "kamlog/recording/format/chunks.py",
        None,
        ("tests/test_recording.py", "tests/test_recording_mcap.py", "tests/test_fuzz_recordings.py"),
    ),
    # the view-process tests only (the killed-viewer and Ctrl-C tests take minutes; the latter fails under load)
    "live_process": Target(
        "kamlog/views/live/process.py",
        None,
        (
            "tests/test_views_live.py::test_the_ended_view_process_is_reaped_without_a_join",
            "tests/test_views_live.py::test_a_view_process_that_cannot_start_drew_no_batches",
            "tests/test_views_live.py::test_live_rerun_in_its_own_process_sends_the_replays_rows",
            "tests/test_views_live.py::test_a_view_process_that_dies_or_cannot_start_is_one_warning",
            "tests/test_views_live.py::test_a_view_process_still_drawing_at_the_end_is_one_note_and_left_to_finish",
            "tests/test_views_live.py::test_the_default_view_process_of_the_cli_shows_a_client_the_run_to_its_end",
        ),
    ),
    # the MH step: init and step (the proposal, the acceptance, the adaptation and its freeze)
    "chain": Target(
        "kamlog/sampler/chain.py",
        ("init", "step", "_evaluate"),
        (
            "tests/test_sampler_chain.py",
            "tests/test_sampler_local.py",
            "tests/test_sampler_kameleon.py",
            "tests/test_sampler_statistics.py",
        ),
    ),
    "kameleon": Target(
        "kamlog/sampler/kameleon.py",
        None,
        ("tests/test_sampler_kameleon.py", "tests/test_sampler_chain.py", "tests/test_sampler_statistics.py"),
    ),
    "datatree": Target(
        "kamlog/analysis/datatree.py", None, ("tests/test_datatree_recorded.py", "tests/test_datatree.py")
    ),
    "grasps": Target(
        "kamlog/analysis/grasps.py",
        None,
        ("tests/test_grasps_picks.py", "tests/test_grasps.py", "tests/test_stats.py"),
    ),
    "terminal": Target(
        "kamlog/analysis/terminal.py",
        None,
        ("tests/test_terminal_header.py", "tests/test_stats_width.py", "tests/test_reproduce.py"),
    ),
    "multichain": Target("kamlog/multichain.py", None, ("tests/test_multichain.py",)),
    "options": Target("kamlog/options.py", None, ("tests/test_option_values.py", "tests/test_options.py")),
    "config": Target("kamlog/config.py", None, ("tests/test_option_values.py", "tests/test_options.py")),
    "model_cache": Target("kamlog/sim/model_cache.py", None, ("tests/test_model_cache.py",)),
    "report": Target("kamlog/analysis/report.py", None, ("tests/test_report.py",)),
    # the outer guard and the command guard (``main`` is also the console entry point's, which only calls app())
    "cli_guard": Target(
        "kamlog/cli.py", ("parse_args", "main", "_one_line", "user_errors", "_main"), ("tests/test_cli_guard.py",)
    ),
}

# The fuzz corpus and the live views take minutes a run: only their fast parts, with the mutants.
DESELECT = ("-m", "not slow and not ray")
TIME_LIMIT = 600.0


@dataclasses.dataclass(frozen=True)
class Mutant:
    module: str
    line: int
    col: int
    end_line: int
    end_col: int
    replacement: str
    description: str

    def apply(self, source: str) -> str:
        lines = source.splitlines(keepends=True)
        offsets = [0]
        for line in lines:
            offsets.append(offsets[-1] + len(line.encode()))
        data = source.encode()
        start = offsets[self.line - 1] + self.col
        end = offsets[self.end_line - 1] + self.end_col
        return (data[:start] + self.replacement.encode() + data[end:]).decode()


_FLIP = {
    ast.Lt: "<=",
    ast.LtE: "<",
    ast.Gt: ">=",
    ast.GtE: ">",
    ast.Eq: "!=",
    ast.NotEq: "==",
    ast.In: "not in",
    ast.NotIn: "in",
    ast.Is: "is not",
    ast.IsNot: "is",
}
_ARITH = {ast.Add: "-", ast.Sub: "+", ast.Mult: "/", ast.Div: "*"}
_SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}


def _segment_between(source_lines: list[bytes], a: ast.AST, b: ast.AST) -> tuple[int, int, int, int, str]:
    """The text between the end of node ``a`` and the start of node ``b`` (the operator there)."""
    line, col = a.end_lineno, a.end_col_offset
    end_line, end_col = b.lineno, b.col_offset
    if line == end_line:
        text = source_lines[line - 1][col:end_col].decode()
    else:
        text = (
            source_lines[line - 1][col:].decode()
            + "".join(source_lines[k].decode() for k in range(line, end_line - 1))
            + source_lines[end_line - 1][:end_col].decode()
        )
    return line, col, end_line, end_col, text


class _Finder(ast.NodeVisitor):
    def __init__(self, module: str, source: str, functions: tuple[str, ...] | None) -> None:
        self.module = module
        self.lines = [line.encode() for line in source.splitlines(keepends=True)]
        self.functions = functions
        self.inside: list[str] = []
        self.docstrings: set[int] = set()
        self.mutants: list[Mutant] = []

    def _wanted(self) -> bool:
        if self.functions is None:
            return True
        return any(name in self.functions for name in self.inside)

    def _add(self, node_or_span, replacement: str, description: str) -> None:
        if isinstance(node_or_span, ast.AST):
            n = node_or_span
            span = (n.lineno, n.col_offset, n.end_lineno, n.end_col_offset)
        else:
            span = node_or_span
        self.mutants.append(Mutant(self.module, *span, replacement, f"line {span[0]}: {description}"))

    def _text(self, node: ast.AST) -> str:
        return ast.get_source_segment(b"".join(self.lines).decode(), node) or ""

    def _function(self, node) -> None:
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            self.docstrings.add(id(body[0].value))
        self.inside.append(node.name)
        self.generic_visit(node)
        self.inside.pop()

    visit_FunctionDef = visit_AsyncFunctionDef = _function

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            self.docstrings.add(id(body[0].value))
        self.generic_visit(node)

    def visit_Compare(self, node: ast.Compare) -> None:
        if self._wanted() and len(node.ops) == 1 and type(node.ops[0]) in _FLIP:
            *span, text = _segment_between(self.lines, node.left, node.comparators[0])
            new = _FLIP[type(node.ops[0])]
            self._add(tuple(span), f" {new} ", f"`{text.strip()}` → `{new}` in `{self._text(node)[:60]}`")
        self.generic_visit(node)

    def visit_BinOp(self, node: ast.BinOp) -> None:
        if self._wanted() and type(node.op) in _ARITH:
            *span, text = _segment_between(self.lines, node.left, node.right)
            if text.strip() == _SYMBOL[type(node.op)]:  # not `**` or `//` written oddly
                new = _ARITH[type(node.op)]
                self._add(tuple(span), f" {new} ", f"`{text.strip()}` → `{new}` in `{self._text(node)[:60]}`")
        self.generic_visit(node)

    def visit_BoolOp(self, node: ast.BoolOp) -> None:
        if self._wanted() and len(node.values) == 2:
            *span, text = _segment_between(self.lines, node.values[0], node.values[1])
            new = "or" if isinstance(node.op, ast.And) else "and"
            self._add(tuple(span), f" {new} ", f"`{text.strip()}` → `{new}` in `{self._text(node)[:60]}`")
        self.generic_visit(node)

    def visit_UnaryOp(self, node: ast.UnaryOp) -> None:
        if self._wanted() and isinstance(node.op, ast.Not):
            inner = self._text(node.operand)
            self._add(node, f"({inner})", f"`not` dropped in `{self._text(node)[:60]}`")
        self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> None:
        if not self._wanted() or id(node) in self.docstrings:
            return
        value = node.value
        if isinstance(value, bool):
            self._add(node, str(not value), f"`{value}` → `{not value}`")
        elif isinstance(value, int):
            self._add(node, str(value + 1), f"`{value}` → `{value + 1}`")
        elif isinstance(value, float):
            new = 1.0 if value == 0 else value * 2
            self._add(node, repr(new), f"`{value!r}` → `{new!r}`")

    def _delete(self, node: ast.stmt, replacement: str, what: str) -> None:
        if self._wanted() and self.inside:
            self._add(node, replacement, f"{what} `{self._text(node).splitlines()[0][:60]}` deleted")

    def visit_Assign(self, node: ast.Assign) -> None:
        self._delete(node, "pass", "assignment")
        self.generic_visit(node)

    def visit_AugAssign(self, node: ast.AugAssign) -> None:
        self._delete(node, "pass", "assignment")
        self.generic_visit(node)

    def visit_Expr(self, node: ast.Expr) -> None:
        if isinstance(node.value, ast.Call):
            self._delete(node, "pass", "call")
        self.generic_visit(node)

    def visit_Return(self, node: ast.Return) -> None:
        if node.value is not None and not (isinstance(node.value, ast.Constant) and node.value.value is None):
            self._delete(node, "return None", "return value of")
        self.generic_visit(node)

    def visit_Raise(self, node: ast.Raise) -> None:
        self._delete(node, "pass", "raise")
        self.generic_visit(node)


def find_mutants(name: str, target: Target, root: Path = ROOT) -> list[Mutant]:
    source = (root / target.path).read_text()
    finder = _Finder(name, source, target.functions)
    finder.visit(ast.parse(source))
    out = []
    for mutant in finder.mutants:
        try:
            ast.parse(mutant.apply(source))
        except SyntaxError:
            continue  # e.g. a constant inside an f-string format spec
        out.append(mutant)
    return out


def _copy_tree(into: Path) -> None:
    ignore = shutil.ignore_patterns(
        ".git", "__pycache__", ".mypy_cache", ".ruff_cache", ".pytest_cache", "*.mcap", "*.rrd"
    )
    for part in ("kamlog", "tests", "schemas", "docs", "pyproject.toml", "recordings"):  # tests read docs/
        src = ROOT / part
        if src.is_dir():
            shutil.copytree(src, into / part, ignore=ignore)
        elif src.exists():
            shutil.copy2(src, into / part)


MEMORY_LIMIT = 12 << 30
"""Address space (bytes) of a mutant's test run (virtual: thread stacks and the BLAS arenas count, so it
is well above what the tests use): one mutant of the chunk reader grew a test run to
17.7 GB on this 24 GiB machine before its time limit; over the cap it fails (MemoryError), i.e. killed."""


def _cap_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_tests(tree: Path, tests: tuple[str, ...], limit: float) -> tuple[str, float]:
    """``passed``, ``failed`` or ``timeout`` of the tests in ``tree``, and the seconds taken (the
    output of the last run is in ``tree / "pytest.log"``)."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *DESELECT, *tests]
    start = time.monotonic()
    try:
        with open(tree / "pytest.log", "w") as log:
            process = subprocess.Popen(
                command,
                cwd=tree,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=_cap_memory,
            )
        code = process.wait(timeout=limit)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, 9)  # the test run and whatever it started (its own session)
        process.wait()
        return "timeout", time.monotonic() - start
    return ("passed" if code == 0 else "failed"), time.monotonic() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--module", action="append", choices=sorted(TARGETS), help="only these modules (repeat)")
    parser.add_argument("--sample", type=int, default=0, help="this many random mutants per module (0: all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample")
    parser.add_argument("--time-limit", type=float, default=TIME_LIMIT, help="seconds per mutant's test run")
    parser.add_argument("--list", action="store_true", help="list the mutants and stop")
    parser.add_argument(
        "--line", type=int, action="append", help="only the mutants on these lines (repeat): a survivor again"
    )
    args = parser.parse_args(argv)
    names = args.module or list(TARGETS)
    rng = random.Random(args.seed)
    plan = {}
    for name in names:
        mutants = find_mutants(name, TARGETS[name])
        if args.line:
            mutants = [m for m in mutants if m.line in args.line]
        chosen = (
            sorted(rng.sample(mutants, min(args.sample, len(mutants))), key=lambda m: m.line)
            if args.sample
            else mutants
        )
        plan[name] = (len(mutants), chosen)
        if args.list:
            print(f"{name}: {len(mutants)} mutants")
            for m in chosen:
                print(f"  {m.description}")
    if args.list:
        return 0
    summary = []
    with tempfile.TemporaryDirectory(prefix="kamlog-mutate-") as folder:
        tree = Path(folder)
        _copy_tree(tree)
        for name in names:
            target = TARGETS[name]
            total, chosen = plan[name]
            path = tree / target.path
            original = path.read_text()
            status, seconds = run_tests(tree, target.tests, args.time_limit)
            if status != "passed":
                tail = (tree / "pytest.log").read_text().splitlines()[-15:]
                print(f"{name}: the tests fail without a mutant ({status}); skipped", *tail, sep="\n", flush=True)
                continue
            killed, survivors = 0, []
            for k, mutant in enumerate(chosen, 1):
                path.write_text(mutant.apply(original))
                try:
                    outcome, seconds = run_tests(tree, target.tests, args.time_limit)
                finally:
                    path.write_text(original)
                killed += outcome != "passed"
                if outcome == "passed":
                    survivors.append(mutant)
                print(f"{name} {k}/{len(chosen)} {outcome:7} {seconds:6.1f} s  {mutant.description}", flush=True)
            summary.append((name, target.path, total, len(chosen), killed, survivors))
    print("\n| module | mutants | run | killed | kill rate |\n|---|---|---|---|---|")
    for _name, path, total, run, killed, _ in summary:
        print(f"| `{path}` | {total} | {run} | {killed} | {100 * killed / max(run, 1):.0f} % |")
    for name, _, _, _, _, survivors in summary:
        for m in survivors:
            print(f"survived: {name} {m.description}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Whole-process timings before/after in one invocation: the default run, a 10-iteration run, a bad argument.

    python bench/bench_startup.py [--before REV] [--pairs 5] [--skip-default]

As a user starts them: ``python -m kamlog run ...`` in a fresh process with ``PYTHONPATH`` set to the tree
under test (``git archive REV`` for before, this working tree for after), wall time of the whole process
and its CPU time (children included). The three commands:

- the default run: ``kamlog run -q --rng-seed 0`` (plate, Kameleon [1000, np], 5000 iterations);
- the default run without the approach stage: the same with ``--approach none --rim-angle from_rim``, the
  readings of the evaluation before the approach became the default (issue 20), to tell the cost of
  kamlog's code from the cost of that reading (it executes grasps that touch, closes and holds them); a
  tree from before the approach stage (no ``kamlog/sim/approach.py``, e.g. cee48fd) runs its plain default;
- a 10-iteration run: ``kamlog run -q --iterations 10 --burn-in 5 --rng-seed 0`` (start-up dominates);
- a bad argument: ``kamlog run --object missing.stl`` (one error line, exit code 2).

Both trees share one ``KAMLOG_CACHE`` folder, warmed once before timing (a user's second run, as every
run after the first is). Pairs alternate the order of the trees. Prints medians and the after/before
ratios per pair; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from compare import export  # noqa: E402  (bench/ is not a package)

_ENVIRON = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
"""The children's environment: with PYTHONDONTWRITEBYTECODE a fresh ``git archive`` tree would compile
every module at each start while a worked-in tree reads its .pyc files, which biases the comparison."""

COMMANDS = {
    "default run": ["run", "-q", "--rng-seed", "0"],
    "default, no approach": ["run", "-q", "--rng-seed", "0", "--approach", "none", "--rim-angle", "from_rim"],
    "10-iteration run": ["run", "-q", "--iterations", "10", "--burn-in", "5", "--rng-seed", "0"],
    "bad argument": ["run", "--object", "missing.stl"],
}

_APPROACH_OPTIONS = {"--approach", "none", "--rim-angle", "from_rim"}
"""What a tree from before the approach stage does not know (its default is these readings)."""


def timed(tree: Path, args: list[str], env: dict, out: Path) -> tuple[float, float, int]:
    extra = ["-o", str(out), "--force"] if args[0] == "run" and "missing.stl" not in args else []
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "kamlog", *args, *extra], env=env, cwd=out.parent, capture_output=True, text=True
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="cee48fd", help="the revision to compare against")
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--skip-default", action="store_true", help="time only the short commands (not the two runs)")
    args = parser.parse_args()
    commands = {k: v for k, v in COMMANDS.items() if not (args.skip_default and k.startswith("default"))}
    print(f"before {args.before}, after this working tree; {args.pairs} pairs; load {os.getloadavg()[0]:.1f}")
    results: dict[str, dict[str, list[tuple[float, float, int]]]] = {k: {"before": [], "after": []} for k in commands}
    with tempfile.TemporaryDirectory(prefix="kamlog-startup-") as tmp:
        trees = {"before": Path(tmp) / "before", "after": ROOT}
        trees["before"].mkdir()
        export(args.before, trees["before"])
        cache = Path(tmp) / "cache"
        for side, tree in trees.items():  # warm the caches (and any .pyc) of both trees
            env = dict(_ENVIRON, PYTHONPATH=str(tree), KAMLOG_CACHE=str(cache))
            timed(tree, COMMANDS["10-iteration run"], env, Path(tmp) / f"warm-{side}.mcap")
        for i in range(args.pairs):
            for name, command in commands.items():
                order = ("before", "after") if i % 2 == 0 else ("after", "before")
                for side in order:
                    env = dict(_ENVIRON, PYTHONPATH=str(trees[side]), KAMLOG_CACHE=str(cache))
                    known = command
                    if not (trees[side] / "kamlog/sim/approach.py").exists():
                        known = [c for c in command if c not in _APPROACH_OPTIONS]
                    results[name][side].append(timed(trees[side], known, env, Path(tmp) / f"{side}.mcap"))
            print(f"  pair {i + 1}/{args.pairs} done", file=sys.stderr, flush=True)
    header = f"{'command':<20} {'wall before':>11} {'wall after':>10} {'CPU before':>10} {'CPU after':>9}"
    print(f"\n{header}  exit  a/b wall per pair")
    for name, sides in results.items():
        b, a = sides["before"], sides["after"]
        ratios = sorted(x[0] / y[0] for x, y in zip(a, b, strict=True))
        codes = sorted({r[2] for r in a + b})
        print(
            f"{name:<20} {statistics.median(r[0] for r in b):10.2f}s {statistics.median(r[0] for r in a):9.2f}s "
            f"{statistics.median(r[1] for r in b):9.2f}s {statistics.median(r[1] for r in a):8.2f}s  {codes}  "
            f"median {statistics.median(ratios):.2f} [{ratios[0]:.2f}–{ratios[-1]:.2f}]"
        )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()

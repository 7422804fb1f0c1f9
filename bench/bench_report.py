"""``kamlog report`` against ``kamlog stats --format csv`` on the same folder, whole processes, in one invocation.

    python bench/bench_report.py [FOLDER] [--pairs 3]

Without FOLDER, a folder is made first: ``kamlog reproduce table2 --iterations-scale 0.1 --rng-seeds 1 -j 1``
(15 grasp runs of 500 iterations; about a minute) in a temporary folder. Each pair runs both commands as a
user starts them (``python -m kamlog.cli ...``, ``PYTHONPATH`` this tree), the order alternating; it prints
per command the wall and CPU time (children included) of every pair, their medians, and the report/stats
ratio per pair. The goal (issue 32): the report at most 2x the stats time. Asserts nothing.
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
ENVIRON = {**os.environ, "PYTHONPATH": str(ROOT)}


def timed(args: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one ``python -m kamlog.cli ARGS`` process (its output discarded)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "kamlog.cli", *args], env=ENVIRON, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", type=Path, help="a folder of runs (default: make one)")
    parser.add_argument("--pairs", type=int, default=3)
    options = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = options.folder
        if folder is None:
            folder = Path(scratch) / "grid"
            wall, _ = timed(["reproduce", "table2", "--iterations-scale", "0.1", "--rng-seeds", "1", "-j", "1",
                             "-q", "-o", str(folder)])  # fmt: skip
            print(f"made {folder} in {wall:.1f} s")
        files = len(list(folder.rglob("*.mcap")))
        size = sum(p.stat().st_size for p in folder.rglob("*.mcap")) / 2**20
        print(f"{folder}: {files} recordings, {size:.1f} MiB; load average {os.getloadavg()[0]:.1f}")
        commands = {
            "stats": ["stats", str(folder), "--format", "csv"],
            "report": ["report", str(folder), "-o", str(Path(scratch) / "report.html"), "--force"],
        }
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
        for pair in range(options.pairs):
            order = list(commands) if pair % 2 == 0 else list(reversed(commands))
            for name in order:
                times[name].append(timed(commands[name]))
            (sw, sc), (rw, rc) = times["stats"][-1], times["report"][-1]
            print(f"pair {pair + 1}: stats {sw:.2f} s (CPU {sc:.2f}), report {rw:.2f} s (CPU {rc:.2f}): "
                  f"{rw / sw:.2f}x wall, {rc / sc:.2f}x CPU")  # fmt: skip
        for name, pairs in times.items():
            walls, cpus = [w for w, _ in pairs], [c for _, c in pairs]
            print(f"{name}: median {statistics.median(walls):.2f} s wall, {statistics.median(cpus):.2f} s CPU")
        ratios = [r[0] / s[0] for s, r in zip(times["stats"], times["report"], strict=True)]
        print(f"report/stats: median {statistics.median(ratios):.2f}x wall per pair (goal: at most 2x); "
              f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip


if __name__ == "__main__":
    main()

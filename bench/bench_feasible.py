"""Feasible proposals per CPU-second of the default run, before/after in one invocation (prints, asserts nothing).

    python bench/bench_feasible.py [--before REV] [--seeds 1000-1009]

Each seed's default run (``kamlog run -q --rng-seed S``: plate, Kameleon [1000, np], 5000
iterations, the default readings) is started as a user starts it, in a fresh process with
``PYTHONPATH`` set to the tree under test (``git archive REV`` for before, this working tree for
after), the two trees in alternating order. Its CPU time (children included) and the
``feasible_proposals`` of its ``/run/summary`` give feasible proposals per CPU-second. Prints both
totals over the seeds, their ratio, and whether the two trees' recordings have the same payloads.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import orjson
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from compare import export  # noqa: E402  (bench/ is not a package)

from kamlog.recording import read  # noqa: E402


def one_run(tree: Path, seed: int, env: dict, out: Path) -> tuple[float, float, int]:
    """(wall s, CPU s, feasible proposals) of one default run in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "kamlog", "run", "-q", "--rng-seed", str(seed), "-o", str(out), "--force"],
        env={**env, "PYTHONPATH": str(tree)},
        check=True,
        capture_output=True,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, int(read(out)["/run/summary"]["feasible_proposals"][0])


def payloads(path: Path) -> list[tuple[str, bytes]]:
    """Every message's topic and payload, timing fields aside (the summary's wall time, the config's start)."""
    kept = []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            data = orjson.loads(message.data)
            if isinstance(data, dict):
                for key in ("wall_seconds", "eval_seconds", "started_at"):
                    data.pop(key, None)
            kept.append((channel.topic, orjson.dumps(data, option=orjson.OPT_SORT_KEYS)))
    return kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="605fafa", help="the revision to compare against")
    parser.add_argument("--seeds", default="1000-1009", help="first-last, inclusive (fresh seeds)")
    args = parser.parse_args()
    first, last = (int(s) for s in args.seeds.split("-"))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        export(args.before, folder / "before")
        trees = {"before": folder / "before", "after": ROOT}
        env = {**os.environ, "KAMLOG_CACHE": str(folder / "cache")}
        env.pop("PYTHONDONTWRITEBYTECODE", None)  # both trees keep their .pyc, as a user's install does
        one_run(ROOT, first, env, folder / "warm.mcap")  # fill the model cache once, for both trees
        totals = {name: [0.0, 0.0, 0] for name in trees}
        same = 0
        print(f"{'seed':>5} {'tree':>6} {'wall s':>7} {'CPU s':>6} {'feasible':>8}")
        for i, seed in enumerate(range(first, last + 1)):
            order = ["before", "after"] if i % 2 == 0 else ["after", "before"]
            for name in order:
                wall, cpu, feasible = one_run(trees[name], seed, env, folder / f"{name}.mcap")
                for k, value in enumerate((wall, cpu, feasible)):
                    totals[name][k] += value
                print(f"{seed:>5} {name:>6} {wall:7.2f} {cpu:6.2f} {feasible:8d}")
            same += payloads(folder / "before.mcap") == payloads(folder / "after.mcap")
        n = last - first + 1
        print(f"\nover {n} seeds ({os.getloadavg()[0]:.1f} load at the end):")
        rates = {}
        for name, (wall, cpu, feasible) in totals.items():
            rates[name] = feasible / cpu
            line = f"{feasible} feasible in {cpu:.1f} CPU s ({wall:.1f} s wall): {rates[name]:.2f} per CPU-second"
            print(f"  {name:>6}: {line}")
        print(f"  after/before feasible per CPU-second: {rates['after'] / rates['before']:.3f}")
        print(f"  recordings with the same payloads: {same} of {n}")


if __name__ == "__main__":
    main()

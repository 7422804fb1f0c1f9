"""Benchmark of ``kamlog run``: wall time of the default run, recorder overhead, peak memory.

Usage:
    python bench/bench_run.py                      # the default run (plate, Kameleon [1000, np], 5000 it.)
    python bench/bench_run.py --iterations 1000    # shorter
    python bench/bench_run.py --target gaussian    # the pipeline without the simulator

Each configuration runs in its own subprocess (so peak RSS is that run's alone), alternating the
MCAP sink and a sink that discards (``NullSink``), ``--repeats`` times each; the overhead is the
ratio of the fastest (least disturbed) and of the median loop times measured in this one
invocation. Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
from kamlog.config import RunConfig
from kamlog.runner import run
args = json.loads(sys.argv[1])
config = RunConfig(**args["config"])
t = time.perf_counter()
result = run(config, args["out"], sink=args["sink"], force=True)
wall = time.perf_counter() - t
print(json.dumps({
    "wall": wall, "loop": result.wall_seconds, "feasible": result.feasible_proposals,
    "accepted": result.accepted, "best_epsilon": result.best_epsilon,
    "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
}))
"""


def one(config: dict, sink: str, out: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps({"config": config, "sink": sink, "out": str(out)})],
        capture_output=True, text=True, check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="plate")
    parser.add_argument("--target", default="grasp")
    parser.add_argument("--sampler", default="kameleon")
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--burn-in", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--rng-seed", type=int, default=0)
    args = parser.parse_args()
    config = dict(target=args.target, object=args.object, sampler=args.sampler, iterations=args.iterations,
                  burn_in=args.burn_in, rng_seed=args.rng_seed)
    results: dict[str, list[dict]] = {"mcap": [], "null": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for sink in ("mcap", "null"):
                results[sink].append(one(config, sink, Path(tmp) / f"run{i}.mcap"))
        size = (Path(tmp) / "run0.mcap").stat().st_size
    mcap_loop = statistics.median(r["loop"] for r in results["mcap"])
    null_loop = statistics.median(r["loop"] for r in results["null"])
    print(f"config: {config}")
    print(f"runs: {args.repeats} per sink, alternating; figures are medians of the chain-loop wall time")
    for sink, rows in results.items():
        loops = ", ".join(f"{r['loop']:.2f}" for r in rows)
        procs = ", ".join(f"{r['wall']:.2f}" for r in rows)
        print(f"  {sink:5s} loop s [{loops}]  whole run() s [{procs}]  peak RSS MiB {max(r['maxrss_mib'] for r in rows):.0f}")
    r0 = results["mcap"][0]
    print(f"default run wall time (chain loop + recording): {mcap_loop:.2f} s  (goal <= 90 s, stretch 45 s)")
    print(f"iterations/s: {args.iterations / mcap_loop:.0f}")
    mcap_min = min(r["loop"] for r in results["mcap"])
    null_min = min(r["loop"] for r in results["null"])
    # The minimum is the run least disturbed by the shared machine; medians show the spread's effect.
    print(f"recorder overhead: {100 * (mcap_min / null_min - 1):+.1f} % on the fastest runs, "
          f"{100 * (mcap_loop / null_loop - 1):+.1f} % on medians  (goal <= 3 %)")
    print(f"peak memory: {max(r['maxrss_mib'] for r in results['mcap']):.0f} MiB  (goal <= 1024 MiB)")
    print(f"recording size: {size / 1e6:.1f} MB")
    print(f"feasible proposals: {r0['feasible']}, accepted {r0['accepted']}, best epsilon {r0['best_epsilon']:.4f}")


if __name__ == "__main__":
    main()

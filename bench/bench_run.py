"""Benchmark of ``kamlog run``: wall time of the default run, recorder overhead, peak memory.

Usage:
    python bench/bench_run.py                      # the default run (plate, Kameleon [1000, np], 5000 it.)
    python bench/bench_run.py --pairs 10           # more pairs: a tighter overhead estimate
    python bench/bench_run.py --iterations 1000    # shorter
    python bench/bench_run.py --target gaussian    # the pipeline without the simulator

1. Wall time and peak RSS: one default run with the MCAP sink in a fresh subprocess (its peak RSS is
   that run's alone).
2. Recorder overhead, directly: the time spent inside the ``Writer``'s calls during one run, on the
   run's thread (where it delays the chain) and on the writer's worker thread (chunks are compressed
   and written there, on the second core).
3. Recorder overhead, end to end: ``--pairs`` pairs of the same run, one writing MCAP and one with a sink that
   discards (``NullSink``), in one warmed-up subprocess, the order inside a pair alternating (ABBA)
   so that a drift of the machine's load cancels. The whole ``run()`` call is timed (writer set-up
   and ``finish`` included), as wall time and as process CPU time (all threads: the chunk
   compression on the writer's worker thread counts). The overhead is the median and the mean of
   the per-pair ratios, the mean with ± 2 standard errors; a pair's two runs are seconds apart and
   see the same load, which the spread between pairs (±10–30 % on this shared machine) does not cancel.

Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SINGLE = r"""
import json, resource, sys, time
from kamlog.config import RunConfig
from kamlog.runner import run
args = json.loads(sys.argv[1])
t = time.perf_counter()
result = run(RunConfig(**args["config"]), args["out"], force=True)
print(json.dumps({
    "wall": time.perf_counter() - t, "loop": result.wall_seconds, "feasible": result.feasible_proposals,
    "accepted": result.accepted, "best_epsilon": result.best_epsilon,
    "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
}))
"""

PAIRS = r"""
import gc, json, sys, time
from kamlog import recording, runner
from kamlog.config import RunConfig
from kamlog.runner import run
args = json.loads(sys.argv[1])
config = RunConfig(**args["config"])
run(config, args["out"], sink="null", force=True)  # warm-up: imports, object build, caches

# The direct measure: the time spent inside the Writer, on the run's thread and on its worker.
spent = {"main": 0, "worker": 0}
class TimedWriter(recording.Writer):
    pass
def timed(name, where):
    method = getattr(recording.Writer, name)
    def wrapper(self, *a, **k):
        t = time.perf_counter_ns()
        try:
            return method(self, *a, **k)
        finally:
            spent[where] += time.perf_counter_ns() - t
    setattr(TimedWriter, name, wrapper)
for name in ("__init__", "write", "write_many", "flush", "finish"):
    timed(name, "main")
timed("_write_chunk_and_flush", "worker")
runner.Writer = TimedWriter
instrumented = []
for seed in args["direct_seeds"]:
    spent.update(main=0, worker=0)
    gc.collect()
    t = time.perf_counter()
    run(config.replace(rng_seed=seed), args["out"], force=True)
    instrumented.append({"seed": seed, "run": time.perf_counter() - t, **{k: v / 1e9 for k, v in spent.items()}})
runner.Writer = recording.Writer

rows = []
for i in range(args["pairs"]):
    pair = {}
    for sink in (("mcap", "null") if i % 2 == 0 else ("null", "mcap")):
        gc.collect()
        wall, cpu = time.perf_counter(), time.process_time()
        run(config, args["out"], sink=sink, force=True)
        pair[sink] = {"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu}
    rows.append(pair)
print(json.dumps({"pairs": rows, "instrumented": instrumented}))
"""


def child(script: str, payload: dict) -> object:
    """Run ``script`` in a fresh interpreter with ``payload`` as its argument; its last stdout line as JSON."""
    proc = subprocess.run([sys.executable, "-c", script, json.dumps(payload)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def ratio_summary(ratios: list[float]) -> str:
    mean = statistics.fmean(ratios)
    se = statistics.stdev(ratios) / len(ratios) ** 0.5 if len(ratios) > 1 else float("nan")
    return (
        f"median {100 * (statistics.median(ratios) - 1):+.1f} %, mean {100 * (mean - 1):+.1f} % "
        f"± {200 * se:.1f} %  (pairs: {', '.join(f'{100 * (r - 1):+.1f}' for r in ratios)})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="plate")
    parser.add_argument("--target", default="grasp")
    parser.add_argument("--sampler", default="kameleon")
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--burn-in", type=int, default=1000)
    parser.add_argument("--pairs", type=int, default=6, help="MCAP/NullSink pairs for the overhead")
    parser.add_argument("--rng-seed", type=int, default=0)
    parser.add_argument(
        "--direct-seeds",
        type=lambda v: [int(x) for x in v.split(",")],
        default=[0, 1, 2, 3, 4],
        help="seeds of the instrumented runs, comma-separated",
    )
    args = parser.parse_args()
    config = dict(
        target=args.target,
        object=args.object,
        sampler=args.sampler,
        iterations=args.iterations,
        burn_in=args.burn_in,
        rng_seed=args.rng_seed,
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "run.mcap")
        single = child(SINGLE, {"config": config, "out": out})
        size = Path(out).stat().st_size
        measured = child(PAIRS, {"config": config, "out": out, "pairs": args.pairs, "direct_seeds": args.direct_seeds})
    pairs, inst = measured["pairs"], measured["instrumented"]
    print(f"config: {config}")
    print(
        f"default run, fresh process: chain loop {single['loop']:.2f} s, whole run() {single['wall']:.2f} s  "
        f"(goal <= 90 s, stretch 45 s); {args.iterations / single['loop']:.0f} iterations/s"
    )
    print(f"peak memory: {single['maxrss_mib']:.0f} MiB  (goal <= 1024 MiB)")
    print(f"recording size: {size / 1e6:.1f} MB")
    print(
        f"feasible proposals: {single['feasible']}, accepted "
        f"{single['accepted']}, best epsilon {single['best_epsilon']:.4f}"
    )
    print("\nrecorder overhead (goal <= 3 %)")
    print(
        "  direct: time inside the Writer's calls on the run's thread (share of the run() call), and on its "
        "worker thread (zstd, CRC, file writes, on the other core)"
    )
    for row in inst:
        print(
            f"    seed {row['seed']}: {1e3 * row['main']:.0f} ms of "
            f"{row['run']:.2f} s = {100 * row['main'] / row['run']:.1f} %; "
            f"worker {1e3 * row['worker']:.0f} ms"
        )
    shares = [row["main"] / row["run"] for row in inst]
    print(f"    mean {100 * statistics.fmean(shares):.1f} %, max {100 * max(shares):.1f} % over {len(shares)} seeds")
    print(f"  end to end, {len(pairs)} MCAP/NullSink pairs in one process:")
    for key, label in (("wall", "wall time"), ("cpu", "CPU time ")):
        mcap = [p["mcap"][key] for p in pairs]
        null = [p["null"][key] for p in pairs]
        print(
            f"    {label}: MCAP {statistics.median(mcap):.2f} s, NullSink {statistics.median(null):.2f} s (medians); "
            f"{ratio_summary([m / n for m, n in zip(mcap, null, strict=True)])}"
        )


if __name__ == "__main__":
    main()

"""Benchmark of ``--chains``: iterations per wall-second of K chains against one chain, processes against threads.

Usage:
    python bench/bench_chains.py                     # 2 chains of the default plate run against 1, 3 rounds
    python bench/bench_chains.py --iterations 2000 --rounds 5

Each round, in one invocation and in a fresh interpreter per measurement, times: one chain
(``kamlog.runner.run``), K chains in processes (``kamlog.multichain.run_chains``, what ``--chains`` uses)
and K chains in threads of one process (``runner.run`` per thread). The order inside a round rotates so
that a drift of the machine's load spreads over all three. The figure is the throughput ratio
(K·N iterations per wall-second against N per wall-second of one chain), per round and median.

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

CHILD = r"""
import json, sys, time
from concurrent.futures import ThreadPoolExecutor
from kamlog.config import RunConfig
from kamlog.multichain import chain_seeds, run_chains
from kamlog.runner import run
args = json.loads(sys.argv[1])
config = RunConfig(**args["config"])
run(config.replace(iterations=10, burn_in=5), args["out"] + "/warm.mcap", force=True)  # imports, model, caches
seeds = chain_seeds(config.rng_seed, args["chains"])
t = time.perf_counter()
if args["mode"] == "one":
    run(config.replace(rng_seed=seeds[0]), args["out"] + "/one.mcap", force=True)
    iterations = config.iterations
elif args["mode"] == "processes":
    outcomes = run_chains(config, args["chains"], out=args["out"] + "/p.mcap", force=True)
    iterations = sum(o.iterations for o in outcomes)
else:
    with ThreadPoolExecutor(args["chains"]) as pool:
        results = list(pool.map(
            lambda k: run(config.replace(rng_seed=seeds[k]), args["out"] + f"/t{k}.mcap", force=True,
                          overlap_quality=False),
            range(args["chains"])))
    iterations = sum(r.iterations_completed for r in results)
print(json.dumps({"wall": time.perf_counter() - t, "iterations": iterations}))
"""


def measure(mode: str, config: dict, chains: int, out: str) -> float:
    payload = json.dumps({"mode": mode, "config": config, "chains": chains, "out": out})
    done = subprocess.run([sys.executable, "-c", CHILD, payload], capture_output=True, text=True, check=True)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    return figures["iterations"] / figures["wall"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="plate")
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--burn-in", type=int, default=1000)
    parser.add_argument("--chains", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--rng-seed", type=int, default=0)
    args = parser.parse_args()
    config = {"object": args.object, "iterations": args.iterations, "burn_in": args.burn_in, "rng_seed": args.rng_seed}
    modes = ["one", "processes", "threads"]
    rates: dict[str, list[float]] = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as out:
        for r in range(args.rounds):
            order = modes[r % 3 :] + modes[: r % 3]
            for mode in order:
                rates[mode].append(measure(mode, config, args.chains, out))
            print(
                f"round {r + 1}: one {rates['one'][-1]:.0f} it/s, processes {rates['processes'][-1]:.0f}, "
                f"threads {rates['threads'][-1]:.0f}",
                flush=True,
            )
    for mode in ("processes", "threads"):
        ratios = [a / b for a, b in zip(rates[mode], rates["one"], strict=True)]
        print(
            f"{args.chains} chains in {mode}: {statistics.median(ratios):.2f}x the iterations per wall-second "
            f"of one chain (rounds: {', '.join(f'{x:.2f}' for x in ratios)})"
        )
    print(f"load average at the end: {Path('/proc/loadavg').read_text().split()[:3]}")


if __name__ == "__main__":
    main()

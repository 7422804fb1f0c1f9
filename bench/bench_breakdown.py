"""Where a default run's CPU time goes: grasp evaluations by outcome, and the rest (prints, asserts nothing).

    python bench/bench_breakdown.py [--rng-seed 7] [--object plate] [--no-approach]

Runs the default run once in this process (MCAP sink, the ε hull on this thread) and notes its CPU
time, then evaluates every proposal it recorded again with a fresh evaluator of the same
configuration, one thread, timing each evaluation's thread CPU without a profiler (cProfile's
per-call cost distorts a loop of many cheap MuJoCo calls). Prints, by the evaluation's outcome, the
count, the CPU, the share of the run and the physics steps, and the remainder of the run (start-up
excluded): the sampler, the recorder and the loop. ``--no-approach`` runs the readings from before the
approach stage became the default (``--approach none --rim-angle from_rim``).
"""

from __future__ import annotations

import argparse
import collections
import tempfile
import time
from pathlib import Path

import numpy as np

from kamlog.config import RunConfig
from kamlog.recording import read
from kamlog.runner import make_target, run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rng-seed", type=int, default=7)
    parser.add_argument("--object", default="plate")
    parser.add_argument("--no-approach", action="store_true", help="--approach none --rim-angle from_rim")
    args = parser.parse_args()
    readings = {"approach": "none", "rim_angle": "from_rim"} if args.no_approach else {}
    config = RunConfig(object=args.object, rng_seed=args.rng_seed, **readings)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.mcap"
        start = time.process_time()
        result = run(config, path, overlap_quality=False)
        run_cpu = time.process_time() - start
        proposals = np.array(read(path)["/sampler/proposal"]["proposed"].to_list())
    target, _ = make_target(config, overlap_quality=False)
    for x in proposals[:20]:  # warm: caches, lazy imports
        target.evaluate(x)
    cpu: dict[str, float] = collections.defaultdict(float)
    count: collections.Counter[str] = collections.Counter()
    steps: collections.Counter[str] = collections.Counter()
    clock = time.thread_time
    for x in proposals:
        t = clock()
        evaluation = target.evaluate(x)
        cpu[evaluation.reason] += clock() - t
        count[evaluation.reason] += 1
        steps[evaluation.reason] += evaluation.sim_steps or 0
    evaluations = sum(cpu.values())
    print(
        f"{args.object}, seed {args.rng_seed}: {len(proposals)} iterations, {result.feasible_proposals} feasible; "
        f"run() {run_cpu:.2f} s CPU, its evaluations again {evaluations:.2f} s thread CPU"
    )
    print(f"  {'outcome':<18} {'count':>6} {'CPU s':>6} {'of run':>7} {'ms each':>8} {'steps each':>11}")
    for reason in sorted(cpu, key=cpu.__getitem__, reverse=True):
        print(
            f"  {reason:<18} {count[reason]:6d} {cpu[reason]:6.2f} {100 * cpu[reason] / run_cpu:6.1f} % "
            f"{1e3 * cpu[reason] / count[reason]:8.2f} {steps[reason] / count[reason]:11.0f}"
        )
    rest = run_cpu - evaluations
    print(f"  {'the rest':<18} {'':>6} {rest:6.2f} {100 * rest / run_cpu:6.1f} %  (sampler, recorder, loop)")


if __name__ == "__main__":
    main()

"""Benchmark the experiment-grid executors (prints figures, asserts nothing).

1. Speed-up of ``--jobs 2`` against ``--jobs 1`` of the local executor on a grid of independent,
   CPU-bound grasp runs (RW runs on plate, pan and pitcher: the random walk reaches the object and
   simulates grasps), each grid in a fresh folder so nothing is kept. Goal ≥ 1.8× on 2 cores. Both
   timings include the worker start-up (a fresh interpreter per worker) and the first object load.
2. Optionally (``--protocol-scale s``) the same for the paper's whole protocol at iteration scale s,
   whose dependencies (RW → [b, p] → seeds → transfer) limit the parallelism.
3. Ray against the local executor on the grid of 1., 2 tasks at once each (Ray: a fresh local
   instance of 2 CPUs, without a shared file system, so every recording comes home as bytes).
4. Per-task overhead of the Ray executor and of the local executor, one task at a time: N tasks
   (2-iteration runs on the analytic Gaussian, then 2000-iteration ones with 0.5 MB recordings)
   through each, against running them inline in this process; overhead = (wall − inline wall) / N,
   the recording's way home included. Goal for Ray: < 50 ms. Ray's start-up is reported separately.

Run: ``python bench/bench_grid.py [--runs 8] [--iterations 20000] [--target grasp|gaussian]
[--protocol-scale 0.1] [--tasks 40] [--repeat 2]``. The machine is shared: the load average is printed first.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from kamlog.analysis.executors import execute
from kamlog.analysis.experiments import protocol
from kamlog.analysis.tasks import Task
from kamlog.config import RunConfig

OBJECTS = ("plate", "pan", "pitcher")


def independent_grid(out: Path, runs: int, iterations: int, target: str) -> list[Task]:
    tasks = []
    for i in range(runs):
        obj = OBJECTS[i % len(OBJECTS)]
        sampler = "rw" if target == "grasp" else "kameleon"
        config = RunConfig(
            target=target,
            object=obj,
            sampler=sampler,
            iterations=iterations,
            burn_in=0 if sampler == "rw" else iterations // 5,
            rng_seed=i,
        )
        tasks.append(Task(f"{obj}/{sampler}/{i}", out / f"{obj}_{sampler}_{i}.mcap", config))
    return tasks


def timed(make_tasks, **kwargs) -> tuple[float, object]:
    """(wall seconds, report) of one grid in a fresh folder."""
    with tempfile.TemporaryDirectory() as folder:
        tasks = make_tasks(Path(folder))
        t0 = time.perf_counter()
        report = execute(tasks, **kwargs)
        wall = time.perf_counter() - t0
    bad = [o.line() for o in report.outcomes if not o.ok]
    if bad:
        print("  (failures: " + "; ".join(bad[:3]) + ")")
    return wall, report


def speed_up(label: str, make_tasks, repeat: int) -> None:
    """Alternate jobs=1 and jobs=2 ``repeat`` times; the best wall time of each counts (least disturbed)."""
    best: dict[int, tuple[float, object]] = {}
    for _ in range(repeat):
        for jobs in (1, 2):
            result = timed(make_tasks, executor="local", jobs=jobs)
            if jobs not in best or result[0] < best[jobs][0]:
                best[jobs] = result
    (t1, r1), (t2, r2) = best[1], best[2]
    print(f"{label}: {len(r1.outcomes)} tasks, best of {repeat}")
    print(f"  jobs=1 {t1:6.2f} s   jobs=2 {t2:6.2f} s   speed-up {t1 / t2:.2f}x (goal >= 1.8x)")
    # Under jobs=2 the summed task time grows, and the tasks' CPU share of their wall time falls below
    # 100 %, when the two workers do not get two whole cores (other processes on a shared machine):
    # that part of a shortfall is the machine's, not the executor's.
    busy1, busy2 = (sum(o.seconds for o in r.outcomes) for r in (r1, r2))
    cpu1, cpu2 = (sum(o.cpu_seconds for o in r.outcomes) for r in (r1, r2))
    print(
        f"  summed task time: jobs=1 {busy1:.1f} s, jobs=2 {busy2:.1f} s ({busy2 / busy1:.2f}x); "
        f"tasks' CPU / wall: jobs=1 {cpu1 / busy1:.0%}, jobs=2 {cpu2 / busy2:.0%}"
    )


def ray_vs_local(label: str, make_tasks, repeat: int) -> None:
    """The same grid through the local executor and through Ray (a fresh local Ray of 2 CPUs, its
    workers warmed by a first grid), both with 2 tasks at once; the best of ``repeat`` counts."""
    ray = _ray()
    if ray is None:
        return
    local = min(timed(make_tasks, executor="local", jobs=2)[0] for _ in range(repeat))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        timed(make_tasks, executor="ray")  # warm the workers (each imports kamlog once)
        through_ray = min(timed(make_tasks, executor="ray")[0] for _ in range(repeat))
    finally:
        ray.shutdown()
    print(f"{label}, 2 at once: local {local:6.2f} s   ray {through_ray:6.2f} s ({through_ray / local:.2f}x local)")


def overhead(tasks_n: int, repeat: int) -> None:
    """Per-task overhead over running the same tasks inline, one at a time: trivial tasks (2-iteration
    analytic runs, 20 kB recordings) and tasks whose recording is 0.5 MB (2000 iterations), so the
    figure includes the recording's way home (Ray: the object store, then the driver's write).
    Inline and Ray alternate ``repeat`` times and the best of each counts (the machine is shared)."""
    ray = _ray()
    t0 = time.perf_counter()
    if ray is not None:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    started = time.perf_counter() - t0
    try:
        for iterations in (2, 2000):

            def grid(folder: Path, iterations=iterations) -> list[Task]:
                config = RunConfig(target="gaussian", sampler="rw", iterations=iterations, burn_in=0)
                return [Task(f"t{i}", folder / f"t{i}.mcap", config.replace(rng_seed=i)) for i in range(tasks_n)]

            with tempfile.TemporaryDirectory() as folder:
                execute(grid(Path(folder))[:1], executor="inline")
                size = (Path(folder) / "t0.mcap").stat().st_size
            local = timed(grid, executor="local", jobs=1)[0]
            if ray is not None:
                timed(grid, executor="ray", jobs=1)  # warm the Ray workers (they import kamlog once)
            inline, warm = [], []
            for _ in range(repeat):
                inline.append(timed(grid, executor="inline")[0])
                if ray is not None:
                    warm.append(timed(grid, executor="ray", jobs=1)[0])
            print(
                f"per-task overhead, {tasks_n} tasks of {iterations} iterations ({size / 1e6:.2f} MB recordings), "
                f"one at a time, best of {repeat}: inline {min(inline):.2f} s ({1000 * min(inline) / tasks_n:.1f} "
                f"ms/task)"
            )
            print(
                f"  local jobs=1 {local:.2f} s: {1000 * (local - min(inline)) / tasks_n:+.1f} ms/task over inline "
                "(worker start-up included)"
            )
            if ray is not None:
                print(
                    f"  ray jobs=1 (warm workers, recordings home as bytes) {min(warm):.2f} s: "
                    f"{1000 * (min(warm) - min(inline)) / tasks_n:+.1f} ms/task over inline (goal < 50 ms)"
                )
    finally:
        if ray is not None:
            ray.shutdown()
            print(f"  ray.init took {started:.1f} s")


def _ray():
    try:
        import ray
    except ImportError:
        print("  ray: not installed (pip install 'kamlog[ray]')")
        return None
    return ray


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=20000)
    parser.add_argument("--target", default="grasp", choices=("grasp", "gaussian"))
    parser.add_argument("--protocol-scale", type=float, default=None)
    parser.add_argument("--tasks", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=2, help="alternating repetitions; the best counts")
    args = parser.parse_args()
    print(f"cpus available {len(os.sched_getaffinity(0))}, load average {os.getloadavg()[0]:.2f}")
    speed_up(
        f"independent {args.target} runs ({'RW' if args.target == 'grasp' else 'Kameleon'}, "
        f"{args.iterations} iterations)",
        lambda folder: independent_grid(folder, args.runs, args.iterations, args.target),
        args.repeat,
    )
    if args.protocol_scale:
        speed_up(
            f"the paper's protocol (all, 1 seed, iterations x {args.protocol_scale:g}, {args.target})",
            lambda folder: protocol(
                "all", out=folder, iterations_scale=args.protocol_scale, base=RunConfig(target=args.target)
            ),
            args.repeat,
        )
    ray_vs_local(
        f"independent {args.target} runs ({args.runs} x {args.iterations} iterations)",
        lambda folder: independent_grid(folder, args.runs, args.iterations, args.target),
        args.repeat,
    )
    overhead(args.tasks, max(args.repeat, 3))
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

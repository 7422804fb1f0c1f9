"""Analysis speed: ``kamlog stats`` over 100 recordings, ``kamlog replay`` of one run (prints figures, asserts nothing).

Goals (issue 5): stats over 100 recordings of 5000 iterations ≤ 5 s; replay of one 5000-iteration run
≤ 10 s.

Recordings. ``--source grasp-like`` (default) writes grasp-like recordings through
``kamlog.recording.Writer`` (``tests/grasp_like.py``: every channel of a grasp run with realistic
payloads — contacts, joint angles, subsample indices during burn-in — but random numbers, no
physics): ``--distinct`` different ones, each copied until there are ``--runs`` files.
``--source analytic`` records real ``kamlog.runner.run`` chains on the Gaussian target instead
(slower to generate; no contacts). The replay is timed on one grasp-like and one analytic
5000-iteration recording, and on a real grasp run with ``--grasp-iterations N`` (MuJoCo, slow).

    /work/venv/bin/python bench/bench_analysis.py [--runs 100] [--iterations 5000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from grasp_like import write_grasp_like

from kamlog.analysis.replay import replay
from kamlog.analysis.run_rows import stats_table
from kamlog.analysis.stats import layout, summarise
from kamlog.config import RunConfig
from kamlog.runner import run


def _timed(fn, repeats: int) -> tuple[list[float], object]:
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return times, result


def _figures(times: list[float]) -> str:
    return f"min {min(times):.2f} s, median {statistics.median(times):.2f} s over {len(times)}"


def generate(folder: Path, source: str, runs: int, distinct: int, iterations: int, burn_in: int) -> float:
    t0 = time.perf_counter()
    made: list[Path] = []
    objects = ("plate", "pan", "pitcher")
    for k in range(min(distinct, runs)):
        path = folder / f"src_{k:03d}.mcap"
        if source == "analytic":
            run(RunConfig(target="gaussian", iterations=iterations, burn_in=burn_in, rng_seed=k), path)
        else:
            write_grasp_like(
                path,
                iterations=iterations,
                burn_in=burn_in,
                seed=k,
                object_name=objects[k % 3],
                history=5000,
                n_subsample=200,
            )
        made.append(path)
    for k in range(len(made), runs):
        shutil.copyfile(made[k % len(made)], folder / f"copy_{k:03d}.mcap")
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--distinct", type=int, default=10)
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--burn-in", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--source", choices=("grasp-like", "analytic"), default="grasp-like")
    parser.add_argument(
        "--grasp-iterations", type=int, default=0, help="also replay a real MuJoCo grasp run of N iterations"
    )
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "runs"
        folder.mkdir()
        seconds = generate(folder, args.source, args.runs, args.distinct, args.iterations, args.burn_in)
        size = sum(p.stat().st_size for p in folder.glob("*.mcap"))
        print(
            f"recordings: {args.runs} {args.source} runs of {args.iterations} iterations ({args.distinct} distinct), "
            f"{size / 1e6:.0f} MB, generated in {seconds:.1f} s"
        )

        times, table = _timed(lambda: stats_table([folder]), args.repeats)
        print(
            f"stats_table over {len(table)} recordings: {_figures(times)} "
            f"({min(times) / len(table) * 1e3:.0f} ms per recording; goal ≤ 5 s)"
        )
        t0 = time.perf_counter()
        summarise(table)
        layout(table, "table2")
        print(f"summarise + layout: {time.perf_counter() - t0:.3f} s")

        one = sorted(folder.glob("src_*.mcap"))[0]
        times, _ = _timed(lambda: replay(one, Path(tmp) / "one.rrd", force=True), args.repeats)
        rrd = (Path(tmp) / "one.rrd").stat().st_size
        print(
            f"replay of one {args.source} run of {args.iterations} iterations: {_figures(times)} "
            f"(.rrd {rrd / 1e6:.1f} MB; goal ≤ 10 s)"
        )

        if args.source == "grasp-like":
            analytic = Path(tmp) / "analytic.mcap"
            run(RunConfig(target="gaussian", iterations=args.iterations, burn_in=args.burn_in, rng_seed=1), analytic)
            times, _ = _timed(lambda: replay(analytic, Path(tmp) / "analytic.rrd", force=True), args.repeats)
            print(f"replay of one analytic (gaussian) run of {args.iterations} iterations: {_figures(times)}")
        if args.grasp_iterations:
            grasp = Path(tmp) / "grasp.mcap"
            t0 = time.perf_counter()
            result = run(
                RunConfig(
                    iterations=args.grasp_iterations, burn_in=min(args.burn_in, args.grasp_iterations // 5), rng_seed=1
                ),
                grasp,
            )
            print(
                f"real grasp run (plate) of {args.grasp_iterations} "
                f"iterations recorded in {time.perf_counter() - t0:.1f} s "
                f"({result.feasible_proposals} feasible)"
            )
            times, _ = _timed(lambda: replay(grasp, Path(tmp) / "grasp.rrd", force=True), args.repeats)
            print(f"replay of the real grasp run: {_figures(times)}")


if __name__ == "__main__":
    main()

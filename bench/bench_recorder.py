"""Recorder throughput, file size and read-back speed for a 7-D run (prints figures, asserts nothing).

Every iteration writes the four per-iteration messages of a 7-D Kameleon run: /sampler/proposal,
/sim/evaluation, /sampler/acceptance and /sampler/temperature, with numpy arrays and scalars as the
run loop produces them. Goal (issue 2): ≥ 50 k messages/s through ``recording.Writer``.

    /work/venv/bin/python bench/bench_recorder.py [--iterations 20000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from kamlog.recording import MemorySink, NullSink, Writer, iter_messages, read

D = 7


def iteration_payloads(rng: np.random.Generator, iterations: int, burn_in: int):
    """The four messages of each iteration, built the way a run loop builds them."""
    current = rng.normal(size=D)
    log_density = -3.0
    for j in range(iterations):
        proposed = current + 0.05 * rng.normal(size=D)
        pose = proposed.copy()
        pose[3:] /= np.linalg.norm(pose[3:])
        yield "/sampler/proposal", {
            "iteration": j, "phase": "burn_in" if j < burn_in else "sampling", "current": current,
            "proposed": proposed, "proposed_pose": pose, "log_q_forward": rng.normal(),
            "log_q_backward": rng.normal(), "kernel_width": 0.41, "nu2": 0.94,
        }
        feasible = rng.random() < 0.2
        proposed_log_density = float(np.log(rng.random())) if feasible else float("-inf") if j % 50 == 0 else -5.0
        yield "/sim/evaluation", {
            "iteration": j, "feasible": bool(feasible), "reason": "ok" if feasible else "no_contact",
            "epsilon": rng.random() if feasible else 0.0, "mu_prime": None if feasible else 0.004,
            "rim_distance": None if feasible else rng.random(), "rim_angle": None if feasible else rng.random(),
            "log_density": proposed_log_density, "joint_angles": rng.normal(size=7), "sim_steps": 640,
            "hold_displacement": rng.random() if feasible else None, "hold_rotation": None, "eval_seconds": 0.012,
        }
        log_alpha = min(0.0, proposed_log_density - log_density)
        u = rng.random()
        accepted = bool(np.log(u) < log_alpha)
        if accepted:
            current, log_density = proposed, proposed_log_density
        yield "/sampler/acceptance", {
            "iteration": j, "log_alpha": log_alpha, "u": u, "accepted": accepted, "current": current, "log_density": log_density,
        }
        yield "/sampler/temperature", {"iteration": j, "temperature": max(0.05, 0.05 ** (j / iterations))}


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    messages = list(iteration_payloads(np.random.default_rng(0), args.iterations, args.iterations // 5))
    n = len(messages)
    print(f"7-D run, {args.iterations} iterations, {n} messages (4 per iteration), {args.repeats} repeats; median [min–max]")

    def rate(label: str, seconds: list[float], count: int = n) -> None:
        rates = sorted(count / s for s in seconds)
        print(f"  {label:<52} {statistics.median(rates) / 1e3:8.1f} k msg/s  [{rates[0] / 1e3:.1f}–{rates[-1] / 1e3:.1f}]")

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)

        def write_all(sink) -> None:
            with sink:
                for j, (topic, payload) in enumerate(messages):
                    sink.write(topic, payload, sequence=j >> 2)

        def build_and_write(sink) -> None:
            with sink:
                for j, (topic, payload) in enumerate(iteration_payloads(np.random.default_rng(0), args.iterations, args.iterations // 5)):
                    sink.write(topic, payload, sequence=j >> 2)

        print("write (payloads prebuilt):")
        paths = [folder / f"w{r}.mcap" for r in range(args.repeats)]
        rate("Writer -> MCAP (zstd, flush_interval=1 s)", [timed(lambda p=p: write_all(Writer(p))) for p in paths])
        rate("Writer -> MCAP, flush_interval=0.05 s", [timed(lambda r=r: write_all(Writer(folder / f"f{r}.mcap", flush_interval=0.05))) for r in range(args.repeats)])
        rate("MemorySink (encode + decode)", [timed(lambda: write_all(MemorySink())) for _ in range(args.repeats)])
        rate("NullSink", [timed(lambda: write_all(NullSink())) for _ in range(args.repeats)])
        print("build payloads and write (what the run loop pays):")
        null = [timed(lambda: build_and_write(NullSink())) for _ in range(args.repeats)]
        rate("building only (NullSink)", null)
        rate("building + Writer", [timed(lambda r=r: build_and_write(Writer(folder / f"b{r}.mcap"))) for r in range(args.repeats)])

        size = paths[0].stat().st_size
        print(f"file size: {size / 1e6:.2f} MB for {args.iterations} iterations = {size / (args.iterations / 1000) / 1e3:.1f} kB per 1000 iterations "
              f"({size / n:.1f} B per message)")
        print("read back:")
        rate("kamlog.read -> polars frames (seeking reader)", [timed(lambda: read(paths[0])) for _ in range(args.repeats)])
        rate("iter_messages -> dicts", [timed(lambda: sum(1 for _ in iter_messages(paths[0]))) for _ in range(args.repeats)])
        cut = folder / "cut.mcap"
        cut.write_bytes(paths[0].read_bytes()[:-100])
        rate("kamlog.read on a footerless file (linear reader)", [timed(lambda: read(cut)) for _ in range(args.repeats)])


if __name__ == "__main__":
    main()

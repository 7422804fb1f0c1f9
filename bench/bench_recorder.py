"""Recorder throughput, file size and read-back speed for a 7-D run (prints figures, asserts nothing).

Every iteration writes the four per-iteration messages of a 7-D Kameleon run: /sampler/proposal,
/sim/evaluation, /sampler/acceptance and /sampler/temperature, with numpy arrays and scalars as the
run loop produces them. Goal (issue 2): ≥ 50 k messages/s through ``recording.Writer``.

"before" is ``LibraryWriter`` below: the write path kamlog had until it built message records itself,
every message through mcap's pure-Python ``Writer.add_message`` (same encoding, flush rule, chunks).

Recorder cost of a real run (issue 4, goal ≤ 3 %), three ways:

1. Stream alone. The default run (plate, Kameleon [1000, np], 5000 iterations) is run once with a
   sink that keeps every ``(topic, payload, sequence)`` it is given (the payload objects themselves,
   numpy arrays included); that exact stream is then written through each writer, constructor to
   ``finish``, and its CPU time is set against the run loop's CPU time. Stable under load, but the
   writes run back to back with warm caches.
2. Inside the live run. The run is repeated through each sink in turn (NullSink, before, after), each
   wrapped to sum the wall time spent inside its constructor, ``write`` and ``finish``; the wrapper's
   own cost is what it sums around NullSink. This is the recorder's cost as the run pays it, with the
   caches as the simulation leaves them between writes (in practice about twice figure 1).
3. End to end, from the same runs: CPU time from the sink's construction to its ``finish`` and the
   loop's wall time against NullSink's. Like ``bench/bench_run.py`` (separate processes, wall time),
   this is the issue's definition, but on a loaded 2-core machine run-to-run differences exceed the
   3 % to be resolved; read it only when the machine is otherwise idle.

    /work/venv/bin/python bench/bench_recorder.py [--iterations 20000] [--repeats 3] [--run-iterations 5000]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import ClassVar

import mcap
import numpy as np
import orjson
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from kamlog import __version__, runner
from kamlog.config import RunConfig
from kamlog.recording import PROFILE, MemorySink, NullSink, Writer, encode, iter_messages, load_schemas, read

D = 7


class LibraryWriter:
    """The former ``recording.Writer`` hot path: orjson, then mcap's ``Writer.add_message`` per message."""

    def __init__(
        self,
        path,
        *,
        metadata=None,
        flush_interval: float = 1.0,
        overwrite: bool = False,
        parents: bool = False,
        chunk_size: int = 1 << 20,
        topics=None,
    ) -> None:
        self.flush_interval = flush_interval
        self.messages_written = self.flushed_messages = 0
        self._file = open(path, "wb" if overwrite else "xb")  # noqa: SIM115 - open while the writer is; closed by finish()
        self._mcap = McapWriter(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library=f"kamlog {__version__}; mcap {mcap.__version__}")
        for name, data in (metadata or {}).items():
            self._mcap.add_metadata(name, dict(data))
        self._channels = {}
        for topic, schema in load_schemas().items():
            if topics is not None and topic not in topics:
                continue
            schema_id = self._mcap.register_schema(
                name=schema["title"], encoding="jsonschema", data=orjson.dumps(schema)
            )
            self._channels[topic] = self._mcap.register_channel(
                topic=topic,
                message_encoding="json",
                schema_id=schema_id,
                metadata={"schema_version": str(schema["x-kamlog-version"])},
            )
        self._file.flush()
        self._last_flush = time.monotonic()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        self.finish()

    def write(self, topic, payload, *, log_time_ns=None, sequence=0) -> None:
        channel_id = self._channels[topic]
        data = encode(payload)
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        self._mcap.add_message(channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=sequence)
        self.messages_written += 1
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def write_many(self, messages, *, log_time_ns=None, sequence=0) -> None:
        """The run loop's batched call, as the former writer took it: one ``write`` per message."""
        for topic, payload in messages:
            self.write(topic, payload, log_time_ns=log_time_ns, sequence=sequence)

    def flush(self) -> None:
        self._mcap.flush()
        self.flushed_messages = self.messages_written
        self._last_flush = time.monotonic()

    def finish(self) -> None:
        if self._file.closed:
            return
        self._mcap.finish()
        self._file.close()


class CaptureSink(NullSink):
    """Discards nothing: keeps each ``(topic, payload, sequence)`` as given (for replaying a run's stream)."""

    def __init__(self) -> None:
        super().__init__()
        self.captured: list[tuple[str, dict, int]] = []
        self.cpu: dict[str, float] = {}  # process CPU time at the first message of each topic

    def write(self, topic, payload, *, log_time_ns=None, sequence=0) -> None:
        if topic not in self.cpu:
            self.cpu[topic] = time.process_time()
        self.captured.append((topic, payload, sequence))

    def write_many(self, messages, *, log_time_ns=None, sequence=0) -> None:
        """The run loop's batched call: each message kept as if written alone."""
        for topic, payload in messages:
            self.write(topic, payload, log_time_ns=log_time_ns, sequence=sequence)
        self.messages_written += 1


def iteration_payloads(rng: np.random.Generator, iterations: int, burn_in: int):
    """The four messages of each iteration, built the way a run loop builds them."""
    current = rng.normal(size=D)
    log_density = -3.0
    for j in range(iterations):
        proposed = current + 0.05 * rng.normal(size=D)
        pose = proposed.copy()
        pose[3:] /= np.linalg.norm(pose[3:])
        yield (
            "/sampler/proposal",
            {
                "iteration": j,
                "phase": "burn_in" if j < burn_in else "sampling",
                "current": current,
                "proposed": proposed,
                "proposed_pose": pose,
                "log_q_forward": rng.normal(),
                "log_q_backward": rng.normal(),
                "kernel_width": 0.41,
                "nu2": 0.94,
            },
        )
        feasible = rng.random() < 0.2
        proposed_log_density = float(np.log(rng.random())) if feasible else float("-inf") if j % 50 == 0 else -5.0
        yield (
            "/sim/evaluation",
            {
                "iteration": j,
                "feasible": bool(feasible),
                "reason": "ok" if feasible else "no_contact",
                "epsilon": rng.random() if feasible else 0.0,
                "mu_prime": None if feasible else 0.004,
                "rim_distance": None if feasible else rng.random(),
                "rim_angle": None if feasible else rng.random(),
                "log_density": proposed_log_density,
                "joint_angles": rng.normal(size=7),
                "sim_steps": 640,
                "hold_displacement": rng.random() if feasible else None,
                "hold_rotation": None,
                "eval_seconds": 0.012,
            },
        )
        log_alpha = min(0.0, proposed_log_density - log_density)
        u = rng.random()
        accepted = bool(np.log(u) < log_alpha)
        if accepted:
            current, log_density = proposed, proposed_log_density
        yield (
            "/sampler/acceptance",
            {
                "iteration": j,
                "log_alpha": log_alpha,
                "u": u,
                "accepted": accepted,
                "current": current,
                "log_density": log_density,
            },
        )
        yield "/sampler/temperature", {"iteration": j, "temperature": max(0.05, 0.05 ** (j / iterations))}


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def cpu_timed(fn) -> float:
    start = time.process_time()
    fn()
    return time.process_time() - start


def instrumented(sink_class):
    """``sink_class`` that measures itself inside a run.

    It notes the process CPU time from its construction to the end of ``finish`` (the run loop builds
    its sink right before the loop and finishes it right after, so this is the loop plus everything
    the recorder does) and the wall time spent inside its ``write`` and ``finish`` calls, which is the
    recorder's own cost in the live run, caches as the simulation leaves them (the wrapper's own
    cost is what it measures around ``NullSink``).
    """

    class Instrumented(sink_class):
        made: ClassVar[list] = []  # every instance, shared on purpose

        def __init__(self, *args, **kwargs) -> None:
            self.cpu_start = time.process_time()
            self.worker_cpu = 0.0  # CPU of the chunks compressed and written on the writer's worker thread
            start, thread = time.perf_counter(), time.thread_time()
            super().__init__(*args, **kwargs)
            self.inside = time.perf_counter() - start
            self.inside_cpu = time.thread_time() - thread
            Instrumented.made.append(self)

        def write(self, topic, payload, **kwargs) -> None:
            start, thread = time.perf_counter(), time.thread_time()
            super().write(topic, payload, **kwargs)
            self.inside += time.perf_counter() - start
            self.inside_cpu += time.thread_time() - thread

        def write_many(self, messages, **kwargs) -> None:
            start, thread = time.perf_counter(), time.thread_time()
            super().write_many(messages, **kwargs)
            self.inside += time.perf_counter() - start
            self.inside_cpu += time.thread_time() - thread

        def _write_chunk_and_flush(self, *args) -> None:
            thread = time.thread_time()
            super()._write_chunk_and_flush(*args)  # type: ignore[misc]
            self.worker_cpu += time.thread_time() - thread

        def finish(self) -> None:
            start, thread = time.perf_counter(), time.thread_time()
            super().finish()
            self.inside += time.perf_counter() - start
            self.inside_cpu += time.thread_time() - thread
            self.cpu_seconds = time.process_time() - self.cpu_start

    return Instrumented


def real_run(iterations: int, repeats: int, folder: Path) -> None:
    """The recorder's cost on a real default run: its message stream alone, and the run end to end."""
    config = RunConfig(iterations=iterations, burn_in=min(1000, iterations // 5), rng_seed=0)
    null_sink, writer_class = runner.NullSink, runner.Writer
    sink = CaptureSink()
    runner.NullSink = lambda: sink  # run(..., sink="null") builds its discarding sink by this name
    result = runner.run(config, None, sink="null")
    runner.NullSink = null_sink
    # The run writes /run/config just before its loop and /run/summary right after it.
    cpu = sink.cpu["/run/summary"] - sink.cpu["/run/config"]
    stream = sink.captured
    print(
        f"real run: plate, Kameleon [{config.burn_in}, np], {iterations} "
        f"iterations: loop {result.wall_seconds:.2f} s wall, "
        f"{cpu:.2f} s CPU; {len(stream)} messages ({len(stream) / iterations:.2f} per iteration), "
        f"{sum(len(encode(p)) for _, p, _ in stream) / 1e6:.1f} MB "
        f"of JSON, feasible proposals {result.feasible_proposals}"
    )

    def write_stream(factory) -> None:
        with factory() as writer:
            for topic, payload, sequence in stream:
                writer.write(topic, payload, sequence=sequence)

    topics = [t for t in load_schemas() if t != "/seed/history"]
    paths = iter(range(10**6))
    seconds: dict[str, list[float]] = {"before: mcap library path": [], "after: kamlog write path": []}
    for _ in range(repeats):  # alternate, so that load on the machine hits both alike
        seconds["before: mcap library path"].append(
            cpu_timed(lambda: write_stream(lambda: LibraryWriter(folder / f"lib{next(paths)}.mcap", topics=topics)))
        )
        seconds["after: kamlog write path"].append(
            cpu_timed(lambda: write_stream(lambda: Writer(folder / f"new{next(paths)}.mcap", topics=topics)))
        )
    print("  its message stream written alone (CPU time, constructor to finish):")
    for label, values in seconds.items():
        values.sort()
        median = statistics.median(values)
        print(
            f"    {label:<28} {median:6.3f} s per run [{values[0]:.3f}–{values[-1]:.3f}] "
            f"= {100 * median / cpu:5.2f} % of the loop's CPU time"
            f"  ({len(stream) / median / 1e3:.0f} k msg/s, {1e6 * median / len(stream):.1f} µs/msg)  (goal ≤ 3 %)"
        )

    # End to end: the same run through each sink in turn, CPU time from sink construction to finish.
    sinks = {
        "NullSink (discards)": ("null", instrumented(NullSink)),
        "before: mcap library path": ("mcap", instrumented(LibraryWriter)),
        "after: kamlog write path": ("mcap", instrumented(Writer)),
    }
    cpu_runs: dict[str, list[float]] = {label: [] for label in sinks}
    wall_runs: dict[str, list[float]] = {label: [] for label in sinks}
    inside_runs: dict[str, list[float]] = {label: [] for label in sinks}
    own_cpu: dict[str, list[float]] = {label: [] for label in sinks}  # the sink's CPU on both threads / loop CPU
    try:
        for _ in range(repeats):
            for label, (kind, cls) in sinks.items():
                runner.NullSink, runner.Writer = (cls, writer_class) if kind == "null" else (null_sink, cls)
                done = runner.run(config, folder / f"run{next(paths)}.mcap", sink=kind, force=True)
                cpu_runs[label].append(cls.made[-1].cpu_seconds)
                wall_runs[label].append(done.wall_seconds)
                made = cls.made[-1]
                inside_runs[label].append(made.inside / done.wall_seconds)
                own_cpu[label].append((made.inside_cpu + made.worker_cpu) / made.cpu_seconds)
    finally:
        runner.NullSink, runner.Writer = null_sink, writer_class
    wrapper = statistics.median(inside_runs["NullSink (discards)"])
    print(
        "  inside the sink during each live run (wall time in its constructor, write and finish, less the same wrapper"
    )
    print(
        f"  around NullSink ({100 * wrapper:.2f} % of the loop), as "
        "a share of that run's loop wall time; median [min–max]):"
    )
    for label in list(sinks)[1:]:
        shares = sorted(100 * (v - wrapper) for v in inside_runs[label])
        print(f"    {label:<28} {statistics.median(shares):5.2f} % [{shares[0]:.2f}–{shares[-1]:.2f}]  (goal ≤ 3 %)")
    print("  the sink's own CPU time on both threads (the run's calls and the worker's chunks), as a share of the")
    print("  CPU from its construction to its finish (thread CPU clocks: what the recorder itself costs):")
    for label in sinks:
        shares = sorted(100 * v for v in own_cpu[label])
        print(f"    {label:<28} {statistics.median(shares):5.2f} % [{shares[0]:.2f}–{shares[-1]:.2f}]")
    print(
        f"  end to end, {repeats} runs per sink in turn in this process "
        "(CPU from sink construction to finish, wall of the loop;"
    )
    print("  overhead vs NullSink of the medians and of the minima — load on the machine only ever adds time):")
    for label in sinks:
        row = []
        for name, runs in (("CPU", cpu_runs), ("wall", wall_runs)):
            med, low = statistics.median(runs[label]), min(runs[label])
            null_med, null_low = statistics.median(runs["NullSink (discards)"]), min(runs["NullSink (discards)"])
            row.append(
                f"{name} {med:5.2f} s median ({100 * (med / null_med - 1):+5.1f} %), "
                f"{low:5.2f} s min ({100 * (low / null_low - 1):+5.1f} %)"
                f" [{', '.join(f'{v:.2f}' for v in runs[label])}]"
            )
        print(f"    {label:<28} " + "   ".join(row))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--run-iterations", type=int, default=5000, help="iterations of the real run (0: skip it)")
    args = parser.parse_args()
    messages = list(iteration_payloads(np.random.default_rng(0), args.iterations, args.iterations // 5))
    n = len(messages)
    print(
        f"7-D run, {args.iterations} iterations, {n} messages (4 per iteration), "
        f"{args.repeats} repeats; median [min–max]"
    )

    def rate(label: str, seconds: list[float], count: int = n) -> None:
        rates = sorted(count / s for s in seconds)
        print(
            f"  {label:<52} {statistics.median(rates) / 1e3:8.1f} k msg/s  [{rates[0] / 1e3:.1f}–{rates[-1] / 1e3:.1f}]"
        )

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)

        def write_all(sink) -> None:
            with sink:
                for j, (topic, payload) in enumerate(messages):
                    sink.write(topic, payload, sequence=j >> 2)

        def build_and_write(sink) -> None:
            with sink:
                for j, (topic, payload) in enumerate(
                    iteration_payloads(np.random.default_rng(0), args.iterations, args.iterations // 5)
                ):
                    sink.write(topic, payload, sequence=j >> 2)

        print("write (payloads prebuilt):")
        paths = [folder / f"w{r}.mcap" for r in range(args.repeats)]
        before, after = [], []
        for r in range(args.repeats):  # alternating
            before.append(timed(lambda r=r: write_all(LibraryWriter(folder / f"l{r}.mcap"))))
            after.append(timed(lambda r=r: write_all(Writer(paths[r]))))
        rate("before: mcap library path (flush_interval=1 s)", before)
        rate("Writer -> MCAP (zstd, flush_interval=1 s)", after)
        rate(
            "Writer -> MCAP, flush_interval=0.05 s",
            [
                timed(lambda r=r: write_all(Writer(folder / f"f{r}.mcap", flush_interval=0.05)))
                for r in range(args.repeats)
            ],
        )
        rate("MemorySink (encode + decode)", [timed(lambda: write_all(MemorySink())) for _ in range(args.repeats)])
        rate("NullSink", [timed(lambda: write_all(NullSink())) for _ in range(args.repeats)])
        print("build payloads and write (what the run loop pays):")
        null = [timed(lambda: build_and_write(NullSink())) for _ in range(args.repeats)]
        rate("building only (NullSink)", null)
        rate(
            "building + Writer",
            [timed(lambda r=r: build_and_write(Writer(folder / f"b{r}.mcap"))) for r in range(args.repeats)],
        )

        size = paths[0].stat().st_size
        print(
            f"file size: {size / 1e6:.2f} MB for {args.iterations} iterations = "
            f"{size / (args.iterations / 1000) / 1e3:.1f} kB per 1000 iterations "
            f"({size / n:.1f} B per message)"
        )
        print("read back:")
        rate(
            "kamlog.read -> polars frames (seeking reader)",
            [timed(lambda: read(paths[0])) for _ in range(args.repeats)],
        )
        rate(
            "iter_messages -> dicts",
            [timed(lambda: sum(1 for _ in iter_messages(paths[0]))) for _ in range(args.repeats)],
        )
        cut = folder / "cut.mcap"
        cut.write_bytes(paths[0].read_bytes()[:-100])
        rate(
            "kamlog.read on a footerless file (linear reader)", [timed(lambda: read(cut)) for _ in range(args.repeats)]
        )
        before_size = (folder / "l0.mcap").stat().st_size
        print(f"file size before (zstd 3): {before_size / 1e6:.2f} MB, after (zstd 1): {size / 1e6:.2f} MB")
        if args.run_iterations:
            real_run(args.run_iterations, args.repeats, folder)


if __name__ == "__main__":
    main()

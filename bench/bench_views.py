"""Benchmark of the views: the live Rerun view's overhead on a run, and the replay and Foxglove export times.

Usage:
    python bench/bench_views.py               # the default run (plate, Kameleon [1000, np], 5000 it.), 6 pairs
    python bench/bench_views.py --pairs 10

1. Live view overhead: ``--pairs`` rounds of the default run without a view, with the live view
   ``view="rerun+http://…/proxy"`` in its own process (the default), and with it in a thread of the
   run's process, all connected to a headless receiver (``rerun --serve-grpc`` in its own process: it
   takes what a viewer would), in one warmed-up subprocess, the order inside a round alternating.
   The whole ``run()`` call, opening and closing the view included, is timed as wall time, this
   process's CPU time (a view process's CPU is not in it) and the CPU time of the run's thread (what the
   chain itself spends). The overhead is the median and the mean of the per-round ratios to the run
   without a view (mean ± 2 standard errors).
   The same for ``view="foxglove:PORT"`` (a WebSocket server with no client, then the per-message
   serialisation is skipped by foxglove-sdk; with a client it is paid) when foxglove-sdk is installed.
2. Replay of one 5000-iteration recording to ``.rrd``, and its export to Foxglove (``--to foxglove``),
   median of 3 each.

Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from bench_run import child, ratio_summary  # the same pairs-in-a-child machinery

PAIRS = r"""
import gc, json, sys, time
from kamlog.config import RunConfig
from kamlog.runner import run
from kamlog.views.live import open_view
args = json.loads(sys.argv[1])
config = RunConfig(**args["config"])
kinds = args["kinds"]  # "none", "process" (the default: the view in its own process), "thread"
def view(kind):
    return None if kind == "none" else open_view(args["view"], process=kind == "process")
for kind in kinds:  # warm-up: imports, object build, caches, the view's imports
    run(config, args["out"], force=True, view=view(kind))
rows = []
for i in range(args["pairs"]):
    row = {}
    for kind in (kinds if i % 2 == 0 else kinds[::-1]):
        gc.collect()
        wall, cpu, main = time.perf_counter(), time.process_time(), time.thread_time()
        run(config, args["out"], force=True, view=view(kind))
        row[kind] = {"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu, "main": time.thread_time() - main}
    rows.append(row)
print(json.dumps(rows))
"""

OFFLINE = r"""
import json, statistics, sys, time
from pathlib import Path
from kamlog.config import RunConfig
from kamlog.runner import run
from kamlog.analysis.replay import replay
args = json.loads(sys.argv[1])
path = Path(args["out"])
run(RunConfig(**args["config"]), path, force=True)
result = {}
times = []
for _ in range(3):
    t = time.perf_counter(); replay(path, path.with_suffix(".rrd"), force=True); times.append(time.perf_counter() - t)
result["replay"] = times
try:
    from kamlog.views.foxglove_view import export
    times = []
    for _ in range(3):
        t = time.perf_counter(); target, counts = export(path, path.with_suffix(".fox.mcap"), force=True); times.append(time.perf_counter() - t)
    result["export"] = times
    result["export_messages"] = sum(counts.values())
    result["export_bytes"] = target.stat().st_size
except Exception as exc:
    result["export_error"] = str(exc)
print(json.dumps(result))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def receiver(port: int) -> subprocess.Popen:
    import rerun_cli

    proc = subprocess.Popen(
        [
            str(Path(rerun_cli.__file__).with_name("rerun")),
            "--serve-grpc",
            "--port",
            str(port),
            "--server-memory-limit",
            "2GiB",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 20
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return proc
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit("rerun --serve-grpc did not start") from None
            time.sleep(0.1)


def report(label: str, rows: list[dict], kind: str) -> None:
    print(f"{label}, {len(rows)} rounds in one process:")
    for key, name in (
        ("wall", "wall time"),
        ("cpu", "CPU time of this process"),
        ("main", "CPU time, the run's thread"),
    ):
        view = [r[kind][key] for r in rows]
        none = [r["none"][key] for r in rows]
        print(
            f"    {name}: with view {statistics.median(view):.2f} s, without {statistics.median(none):.2f} s "
            f"(medians); "
            f"{ratio_summary([v / n for v, n in zip(view, none, strict=True)])}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="plate")
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--burn-in", type=int, default=1000)
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument("--rng-seed", type=int, default=0)
    parser.add_argument("--skip-foxglove", action="store_true")
    args = parser.parse_args()
    config = dict(object=args.object, iterations=args.iterations, burn_in=args.burn_in, rng_seed=args.rng_seed)
    print(f"config: {config}")
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "run.mcap")
        offline = child(OFFLINE, {"config": config, "out": out})
        print(f"replay to .rrd: {statistics.median(offline['replay']):.2f} s (median of 3; goal <= 10 s)")
        if "export" in offline:
            print(
                f"export to Foxglove: {statistics.median(offline['export']):.2f} s (median of 3; goal <= 5 s), "
                f"{offline['export_messages']} messages, {offline['export_bytes'] / 1e6:.1f} MB"
            )
        else:
            print(f"export to Foxglove: not measured ({offline['export_error']})")
        port = free_port()
        server = receiver(port)
        try:
            rows = child(
                PAIRS,
                {
                    "config": config,
                    "out": out,
                    "pairs": args.pairs,
                    "view": f"rerun+http://127.0.0.1:{port}/proxy",
                    "kinds": ["none", "process", "thread"],
                },
            )
        finally:
            server.kill()
            server.wait()
        receiver_note = "a headless rerun --serve-grpc receiver"
        report(
            f"live Rerun view in its own process (the default; {receiver_note}) against no view (goal <= 5 %)",
            rows,
            "process",
        )
        report(f"live Rerun view in a thread of the run's process ({receiver_note}) against no view", rows, "thread")
        if not args.skip_foxglove and "export" in offline:
            rows = child(
                PAIRS,
                {
                    "config": config,
                    "out": out,
                    "pairs": args.pairs,
                    "view": f"foxglove:{free_port()}",
                    "kinds": ["none", "process"],
                },
            )
            report("live Foxglove server in its own process (no client connected) against no view", rows, "process")


if __name__ == "__main__":
    main()

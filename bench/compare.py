"""Before/after in one invocation: sampler step, recorder throughput, grasp evaluation and default run.

    python bench/compare.py [--before REV] [--pairs 6] [--steps 2000] [--recorder-iterations 10000] [--poses 400]
                            [--only sampler recorder grasp run]

The "before" tree is ``git archive REV`` of this repository (default: the merge base of HEAD and
``main``) exported to a temporary folder; the "after" tree is this working tree as it is on disk
(uncommitted changes included). Every measurement runs in a fresh interpreter with ``PYTHONPATH`` set
to the tree under test (the child prints which ``kamlog`` it imported, and a child that imported the
wrong one stops the comparison), with the measuring code taken from this tree's ``bench/`` scripts so
that both trees are timed by the same harness:

- sampler step: ``bench_sampler.time_steps``, a Kameleon chain (n = 200, d = 7, 5000-state history,
  stub target) for ``--steps`` burn-in and ``--steps`` sampling steps; median thread-CPU µs per step of
  each phase (thread CPU rather than wall: other processes on the machine do not count);
- recorder: ``bench_recorder.iteration_payloads`` (the four per-iteration messages of a 7-D run,
  prebuilt) written through ``kamlog.recording.Writer`` to an MCAP file, constructor to ``finish``;
  k messages per wall second;
- grasp evaluation (the simulator's hot path): ``GraspEvaluator`` on plate, one thread, over
  ``bench_sim``'s mix of ``--poses`` poses (half uniform in the reach box, half near rims) and the
  designed feasible plate grasp (closing, ε, both hold tests); thread-CPU time per evaluation;
- default run: as ``bench_run.py``'s single run, ``run(RunConfig())`` with the MCAP sink at
  ``--rng-seed`` (plate, Kameleon [1000, np], 5000 iterations) in a fresh process; the chain loop's and
  the whole ``run()``'s wall time, and the process CPU time of ``run()`` (all threads: the ε hull's
  worker and the writer's), which load on the machine disturbs less than wall time.

Pairs alternate the order of the trees (before, after; after, before; ...) so that a drift of the
machine's load cancels rather than favouring one side. For each measure it prints both medians, the
ratio of the two sides' best figures (load on the machine only ever makes a figure worse), and the
after/before ratio of each pair: their median, range and mean ± 2 standard errors. It also counts the
files of ``kamlog/`` that differ under the sampler, recorder and simulator: a measure whose code did
not change shows the noise of the machine. Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench"

# Run as ``python -c`` in a fresh interpreter: sys.argv[1] is the harness folder (this tree's bench/),
# sys.argv[2] a JSON payload; PYTHONPATH names the tree under test. Prints one JSON line.
_SAMPLER = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import kamlog
from bench_sampler import time_steps
from kamlog.sampler import ChainSettings
steps = json.loads(sys.argv[2])["steps"]
history = np.random.default_rng(0).standard_normal((5000, 7))
settings = ChainSettings(
    method="kameleon", iterations=2 * steps, burn_in=steps, adapt_nu=True, gamma=0.1, nu=1.0, kernel_width=3.0
)
wall, cpu = time_steps(settings, history, 2 * steps)
print(json.dumps({
    "kamlog": kamlog.__file__,
    "burn_in_us": float(np.median(cpu[:steps])) / 1e3,
    "sampling_us": float(np.median(cpu[steps + 1:])) / 1e3,
}))
"""

_RECORDER = r"""
import json, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import numpy as np
import kamlog
from bench_recorder import iteration_payloads
from kamlog.recording import Writer
iterations = json.loads(sys.argv[2])["iterations"]
messages = list(iteration_payloads(np.random.default_rng(0), iterations, iterations // 5))
with tempfile.TemporaryDirectory() as folder:
    t = time.perf_counter()
    with Writer(Path(folder) / "w.mcap") as writer:
        for j, (topic, payload) in enumerate(messages):
            writer.write(topic, payload, sequence=j >> 2)
    seconds = time.perf_counter() - t
print(json.dumps({"kamlog": kamlog.__file__, "k_msg_per_s": len(messages) / seconds / 1e3}))
"""

_GRASP = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
import kamlog
from bench_sim import DESIGNED, near_rim_poses
from kamlog.sim.grasp import GraspEvaluator
from kamlog.sim.objects import load_object
from kamlog.sim.poses import random_poses
poses = json.loads(sys.argv[2])["poses"]
obj = load_object("plate")
ev = GraspEvaluator(obj, overlap_quality=False)  # one thread: its CPU time is all of the evaluation
rng = np.random.default_rng(0)
mix = np.concatenate([random_poses(rng, poses // 2, obj), near_rim_poses(rng, poses - poses // 2, obj.rim_points)])
for x in mix[:20]:
    ev.evaluate(x)  # warm: caches, lazy imports
clock = time.thread_time
t = clock()
for x in mix:
    ev.evaluate(x)
mix_us = (clock() - t) / len(mix) * 1e6
grasp, times = np.array(DESIGNED[("plate", "centric")]), []
for _ in range(15):
    t = clock()
    feasible = ev.evaluate(grasp).feasible
    times.append(clock() - t)
print(json.dumps({"kamlog": kamlog.__file__, "mix_us": mix_us, "feasible_ms": 1e3 * float(np.median(times)),
                  "designed_feasible": feasible}))
"""

# bench_run's SINGLE (one default run in a fresh process), with the process CPU time of run() beside its wall time.
_RUN = r"""
import json, sys, time
import kamlog
from kamlog.config import RunConfig
from kamlog.runner import run
args = json.loads(sys.argv[1])
wall, cpu = time.perf_counter(), time.process_time()
result = run(RunConfig(**args["config"]), args["out"], force=True)
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
print(json.dumps({
    "kamlog": kamlog.__file__, "wall": wall, "cpu": cpu, "loop": result.wall_seconds,
    "feasible": result.feasible_proposals, "accepted": result.accepted, "best_epsilon": result.best_epsilon,
}))
"""

MEASURES = (  # (key in the children's JSON, label, unit)
    ("burn_in_us", "Kameleon step, burn-in (z redrawn)", "µs CPU"),
    ("sampling_us", "Kameleon step, sampling (z frozen)", "µs CPU"),
    ("k_msg_per_s", "recorder, 7-D payloads through Writer", "k msg/s"),
    ("mix_us", "grasp evaluation, plate mix", "µs CPU"),
    ("feasible_ms", "grasp evaluation, one feasible (2 holds)", "ms CPU"),
    ("loop", "default run, chain loop", "s wall"),
    ("wall", "default run, whole run()", "s wall"),
    ("cpu", "default run, whole run() (all threads)", "s CPU"),
)
KINDS = ("sampler", "recorder", "grasp", "run")
"""The four children, in the order each pair runs them (``--only`` picks some)."""
THROUGHPUTS = {"k_msg_per_s"}
"""Measures where more is better; for the others (times) the best of a side is its minimum."""
AREAS = ("kamlog/sampler", "kamlog/recording", "kamlog/sim")
"""The code under the sampler, recorder and grasp measures: a measure of unchanged code shows the noise."""


def _git(*args: str) -> str:
    done = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"compare.py: git {' '.join(args)}: {done.stderr.strip() or 'failed'}")
    return done.stdout.strip()


def changed_files(rev: str) -> dict[str, int]:
    """Files of ``kamlog/`` that differ between ``rev`` and the working tree (new untracked ones too), per area."""
    names = _git("diff", "--name-only", rev, "--", "kamlog").splitlines()
    names += _git("ls-files", "--others", "--exclude-standard", "--", "kamlog").splitlines()
    counts = dict.fromkeys((*AREAS, "kamlog (other)"), 0)
    for name in names:
        area = next((a for a in AREAS if name.startswith(a + "/")), "kamlog (other)")
        counts[area] += 1
    return counts


def export(rev: str, folder: Path) -> None:
    """``git archive rev`` of this repository, unpacked into ``folder`` (made if missing; the repository
    is not touched)."""
    folder.mkdir(parents=True, exist_ok=True)
    archive = subprocess.Popen(["git", "-C", str(ROOT), "archive", "--format=tar", rev], stdout=subprocess.PIPE)
    unpack = subprocess.run(["tar", "-x", "-C", str(folder)], stdin=archive.stdout)
    assert archive.stdout is not None
    archive.stdout.close()
    if archive.wait() != 0 or unpack.returncode != 0:
        sys.exit(f"compare.py: cannot export {rev} with git archive")


def child(tree: Path, kind: str, payload: dict) -> dict:
    """One measurement in a fresh interpreter with ``PYTHONPATH=tree``; its JSON result."""
    script = {"sampler": _SAMPLER, "recorder": _RECORDER, "grasp": _GRASP, "run": _RUN}[kind]
    argv = [json.dumps(payload)] if kind == "run" else [str(BENCH), json.dumps(payload)]
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # both trees keep their .pyc, as a user's install does
    done = subprocess.run([sys.executable, "-c", script, *argv], env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        sys.exit(f"compare.py: the {kind} measurement failed in {tree}: {last}")
    result: dict = {}
    for line in done.stdout.splitlines():
        if line.startswith("{"):
            result.update(json.loads(line))
    if not Path(result["kamlog"]).resolve().is_relative_to(tree.resolve()):
        sys.exit(f"compare.py: the child for {tree} imported kamlog from {result['kamlog']}; PYTHONPATH did not take")
    return result


def measure_tree(tree: Path, args: argparse.Namespace, out: Path) -> dict:
    values = {}
    if "sampler" in args.only:
        values.update(child(tree, "sampler", {"steps": args.steps}))
    if "recorder" in args.only:
        values.update(child(tree, "recorder", {"iterations": args.recorder_iterations}))
    if "grasp" in args.only:
        values.update(child(tree, "grasp", {"poses": args.poses}))
    if "run" in args.only:
        run_config = {"config": {"rng_seed": args.rng_seed}, "out": str(out)}
        values.update(child(tree, "run", run_config))
    return values


def ratio_line(ratios: list[float]) -> str:
    ordered = sorted(ratios)
    mean = statistics.fmean(ratios)
    line = f"{statistics.median(ratios):.3f} [{ordered[0]:.3f}–{ordered[-1]:.3f}], mean {mean:.3f}"
    if len(ratios) > 1:
        line += f" ± {2 * statistics.stdev(ratios) / len(ratios) ** 0.5:.3f}"
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", help="the revision to compare against (default: merge base of HEAD and main)")
    parser.add_argument("--pairs", type=int, default=6, help="before/after pairs, the order alternating")
    parser.add_argument("--steps", type=int, default=2000, help="sampler steps per phase")
    parser.add_argument("--recorder-iterations", type=int, default=10_000, help="7-D iterations (4 messages each)")
    parser.add_argument("--poses", type=int, default=400, help="poses in the grasp-evaluation mix")
    parser.add_argument("--rng-seed", type=int, default=0, help="seed of the default run")
    parser.add_argument(
        "--only", nargs="+", choices=KINDS, default=list(KINDS), help="measure only these (default: all four)"
    )
    args = parser.parse_args()
    if min(args.pairs, args.steps, args.recorder_iterations, args.poses) < 2:
        parser.error("--pairs, --steps, --recorder-iterations and --poses must be at least 2")
    before = args.before or _git("merge-base", "HEAD", "main")
    before_id = _git("rev-parse", "--short", f"{before}^{{commit}}")
    head = _git("rev-parse", "--short", "HEAD")
    dirty = " with uncommitted changes" if _git("status", "--porcelain", "--untracked-files=no") else ""
    print(f"before: {before_id} ({_git('log', '-1', '--format=%s', before)[:70]})")
    print(f"after:  this working tree, HEAD {head}{dirty} ({ROOT})")
    changed = ", ".join(f"{area} {n}" for area, n in changed_files(before).items())
    print(f"files changed since {before_id}: {changed}")
    print(
        f"{args.pairs} pairs, order alternating; sampler {args.steps}+{args.steps} steps, recorder "
        f"{4 * args.recorder_iterations} messages, grasp mix {args.poses} poses, "
        f"default run --rng-seed {args.rng_seed}; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at the start",
        flush=True,
    )
    start = time.perf_counter()
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory(prefix="kamlog-compare-") as tmp:
        trees = {"before": Path(tmp) / "before", "after": ROOT}
        trees["before"].mkdir()
        export(before, trees["before"])
        for i in range(args.pairs):
            order = ("before", "after") if i % 2 == 0 else ("after", "before")
            for side in order:
                runs[side].append(measure_tree(trees[side], args, Path(tmp) / f"{side}.mcap"))
            print(f"  pair {i + 1}/{args.pairs} done ({time.perf_counter() - start:.0f} s)", file=sys.stderr)
    print(
        f"\n{'measure (medians)':<40} {'unit':<8} {'before':>8} {'after':>8}  best a/b"
        "  after/before per pair: median [range], mean ± 2 SE"
    )
    for key, label, unit in MEASURES:
        if key not in runs["before"][0]:
            continue
        b = [r[key] for r in runs["before"]]
        a = [r[key] for r in runs["after"]]
        ratios = [x / y for x, y in zip(a, b, strict=True)]
        best = max if key in THROUGHPUTS else min  # load on the machine only ever makes a figure worse
        print(
            f"{label:<40} {unit:<8} {statistics.median(b):8.2f} {statistics.median(a):8.2f}  "
            f"{best(a) / best(b):8.3f}  {ratio_line(ratios)}"
        )
    print("(times: a ratio below 1 is faster after; k msg/s: above 1 is faster after)")
    if "run" not in args.only:
        print(f"{time.perf_counter() - start:.0f} s in all; load average {os.getloadavg()[0]:.1f} at the end")
        return
    outcomes = {side: {(r["feasible"], r["accepted"], r["best_epsilon"]) for r in rows} for side, rows in runs.items()}
    same = outcomes["before"] == outcomes["after"] and len(outcomes["before"]) == 1
    feasible, accepted, best = next(iter(outcomes["after"]))
    print(
        f"default run outcome (feasible proposals, accepted, best ε): {feasible}, {accepted}, {best:.4f} after; "
        + ("the same before, in every run" if same else f"before: {sorted(outcomes['before'])}")
    )
    print(f"{time.perf_counter() - start:.0f} s in all; load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()

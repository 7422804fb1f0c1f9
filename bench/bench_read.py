"""Read speed of an intact 5000-iteration recording: ``kamlog.read``, a stats row and ``iter_messages``.

Writes one grasp-like recording (``tests/grasp_like.py``: every channel of a grasp run, random
numbers) and times reading it with this tree's code and, with ``--baseline DIR``, with another
tree's (e.g. ``git archive <rev> kamlog schemas | tar -x -C DIR``) in a subprocess on the same file,
so that both figures come from one invocation. Prints figures, asserts nothing.

    python bench/bench_read.py [--iterations 5000] [--repeats 5] [--rounds 3] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Run in a fresh interpreter with PYTHONPATH set to the tree under test: prints JSON timings.
_TIMER = r"""
import json, sys, time
import kamlog
from kamlog.analysis.run_rows import run_row
from kamlog.recording import iter_messages
path, repeats = sys.argv[1], int(sys.argv[2])
out = {"kamlog": kamlog.__file__}
for name, fn in (("read", lambda: kamlog.read(path)), ("run_row", lambda: run_row(path)),
                 ("iter_messages", lambda: sum(1 for _ in iter_messages(path)))):
    fn()  # warm: imports, schema cache
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter(); fn(); times.append(time.perf_counter() - t0)
    out[name] = times
print(json.dumps(out))
"""


def _time(tree: Path, path: Path, repeats: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run(
        [sys.executable, "-c", _TIMER, str(path), str(repeats)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tree,
    )
    return json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5, help="timings per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds, alternating between the trees")
    parser.add_argument(
        "--baseline", type=Path, help="another source tree (holding kamlog/ and schemas/) to compare with"
    )
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from grasp_like import write_grasp_like

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        write_grasp_like(path, iterations=args.iterations, burn_in=1000, seed=0, history=5000, n_subsample=200)
        print(f"recording: {args.iterations} iterations, {path.stat().st_size / 1e6:.1f} MB (grasp-like)")
        trees = [("this tree", ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
        # Rounds alternate between the trees, so that a load change on the machine hits both alike.
        results: dict[str, dict] = {}
        for _ in range(args.rounds):
            for label, tree in trees:
                for name, times in _time(tree, path, args.repeats).items():
                    if name != "kamlog":
                        results.setdefault(label, {}).setdefault(name, []).extend(times)
        for name in ("read", "run_row", "iter_messages"):
            medians = {label: statistics.median(r[name]) for label, r in results.items()}
            line = ", ".join(
                f"{label} {m * 1e3:.1f} ms (min {min(results[label][name]) * 1e3:.1f})" for label, m in medians.items()
            )
            ratio = f"; ratio {medians['this tree'] / medians['baseline']:.2f}x" if "baseline" in medians else ""
            print(f"{name}: median over {args.repeats * args.rounds}: {line}{ratio}")


if __name__ == "__main__":
    main()

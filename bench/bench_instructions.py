"""Instructions per Kameleon step, before and after, counted by callgrind: a figure the machine's load cannot move.

    python bench/bench_instructions.py [--before REV] [--steps 300]

The sampler step of ``bench/compare.py`` (n = 200, d = 7, 5000-state history, stub target, ``bench_sampler``'s
chain) is run under ``valgrind --tool=callgrind`` four times per tree, for a chain whose burn-in B is
``--steps`` + 20 long: with 10, 10 + ``--steps``, B + 10 and B + 10 + ``--steps`` steps. The differences of the
total instruction counts, divided by ``--steps``, are the instructions of a burn-in step (z redrawn) and of a
sampling step (z frozen); the 10 steps before each phase keep one-time costs (a lazy import in the first step,
the freeze) out of both.
Counts repeat to within a few parts in a million for the same binary and inputs (``PYTHONHASHSEED`` is fixed),
so one run per tree and phase is enough and the before/after ratio is not noise. Instructions are not time: a
cache miss costs no instructions. Read it beside ``compare.py``'s CPU figures. Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from compare import BENCH, _git, export

# sys.argv[1]: this tree's bench/ (the harness); sys.argv[2]: steps in the chain's burn-in; sys.argv[3]: steps run.
_CHILD = r"""
import sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import kamlog
from bench_sampler import time_steps
from kamlog.sampler import ChainSettings
burn_in, steps = int(sys.argv[2]), int(sys.argv[3])
history = np.random.default_rng(0).standard_normal((5000, 7))
settings = ChainSettings(
    method="kameleon", iterations=2 * burn_in, burn_in=burn_in, adapt_nu=True, gamma=0.1, nu=1.0, kernel_width=3.0
)
time_steps(settings, history, steps)
print(kamlog.__file__)
"""


def instructions(tree: Path, burn_in: int, steps: int) -> int:
    """The instructions callgrind counts for one child process running ``steps`` steps in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    with tempfile.TemporaryDirectory() as folder:
        command = [
            "valgrind", "--tool=callgrind", f"--callgrind-out-file={folder}/out",
            sys.executable, "-c", _CHILD, str(BENCH), str(burn_in), str(steps),
        ]  # fmt: skip
        done = subprocess.run(command, env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"bench_instructions.py: the child failed in {tree}: {done.stderr.strip().splitlines()[-1:]}")
    if not Path(done.stdout.strip()).resolve().is_relative_to(tree.resolve()):
        sys.exit(f"bench_instructions.py: the child for {tree} imported kamlog from {done.stdout.strip()}")
    found = re.search(r"Collected : (\d+)", done.stderr)
    if found is None:
        sys.exit("bench_instructions.py: callgrind printed no instruction count")
    return int(found.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", help="the revision to compare against (default: merge base of HEAD and main)")
    parser.add_argument("--steps", type=int, default=300, help="steps per phase")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error("--steps must be at least 1")
    before = args.before or _git("merge-base", "HEAD", "main")
    before_id = _git("rev-parse", "--short", f"{before}^{{commit}}")
    print(f"before: {before_id}; after: this working tree ({Path(__file__).resolve().parent.parent})")
    n = args.steps
    per_step: dict[str, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory(prefix="kamlog-instructions-") as tmp:
        trees = {"before": Path(tmp) / "before", "after": BENCH.parent}
        export(before, trees["before"])
        for side, tree in trees.items():
            subprocess.run([sys.executable, "-c", "import kamlog.sampler"], env=dict(os.environ, PYTHONPATH=str(tree)))
            burn_in = n + 20
            counts = [instructions(tree, burn_in, k) for k in (10, 10 + n, burn_in + 10, burn_in + 10 + n)]
            per_step[side] = ((counts[1] - counts[0]) / n, (counts[3] - counts[2]) / n)
            print(f"  {side}: {counts[0]:,} instructions for set-up and 10 steps", file=sys.stderr)
    print(f"\n{'instructions per step':<36} {'before':>10} {'after':>10}  after/before")
    for i, label in enumerate(("Kameleon step, burn-in (z redrawn)", "Kameleon step, sampling (z frozen)")):
        b, a = per_step["before"][i], per_step["after"][i]
        print(f"{label:<36} {b:10,.0f} {a:10,.0f}  {a / b:.3f}")


if __name__ == "__main__":
    main()

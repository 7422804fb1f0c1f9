"""Instructions per Kameleon step, before and after, counted by callgrind: a figure the machine's load cannot move.

    python bench/bench_instructions.py [--before REV] [--steps 300]

The sampler step of ``bench/compare.py`` (n = 200, d = 7, 5000-state history, stub target, the chain of
``bench_sampler``) runs under ``valgrind --tool=callgrind`` in one child per tree: 10 steps, then ``--steps``
burn-in steps counted, then the rest of the burn-in, the freeze and 10 more steps, then ``--steps`` sampling
steps counted. The counting is cut to exactly those loops by callgrind's client requests (``ZERO_STATS`` and
``DUMP_STATS``, from a 10-line C helper compiled with the machine's ``cc`` against valgrind's
``callgrind.h``), so imports and set-up are left out. The counts repeat to within about 0.1 % for the
same tree (``PYTHONHASHSEED`` fixed), so one child per tree is enough and the before/after ratio is not the
machine's noise. Instructions are not time (a cache miss costs none): read them beside ``compare.py``'s CPU
figures. Needs valgrind and its headers (Debian's ``valgrind`` package). Prints figures, asserts nothing.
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

_HELPER = r"""
#include <valgrind/callgrind.h>
void zero(void) { CALLGRIND_ZERO_STATS; }
void dump(const char *name) { CALLGRIND_DUMP_STATS_AT(name); }
"""

# sys.argv[1]: this tree's bench/ (the harness); sys.argv[2]: the helper library; sys.argv[3]: steps per phase.
_CHILD = r"""
import ctypes, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import kamlog
from bench_sampler import StubTarget
from kamlog.sampler import ChainSettings, init, make_rngs, step
count = ctypes.CDLL(sys.argv[2])
n = int(sys.argv[3])
burn_in = n + 20
history = np.random.default_rng(0).standard_normal((5000, 7))
settings = ChainSettings(
    method="kameleon", iterations=2 * burn_in, burn_in=burn_in, adapt_nu=True, gamma=0.1, nu=1.0, kernel_width=3.0
)
target = StubTarget(7)
rngs = make_rngs(np.random.SeedSequence(0))
state = init(target, history, settings, rngs)
for phase, before in (("burn_in", 10), ("sampling", 20)):
    for _ in range(before):
        state, _ = step(state, target, rngs)
    count.zero()
    for _ in range(n):
        state, _ = step(state, target, rngs)
    count.dump(phase.encode())
print(kamlog.__file__)
"""


def helper(folder: Path) -> Path:
    """The client-request library, compiled into ``folder``."""
    source, library = folder / "count.c", folder / "count.so"
    source.write_text(_HELPER)
    done = subprocess.run(
        ["cc", "-shared", "-fPIC", "-O1", "-o", str(library), str(source)], capture_output=True, text=True
    )
    if done.returncode != 0:
        sys.exit(
            f"bench_instructions.py: cannot compile the callgrind helper (valgrind's headers?): {done.stderr.strip()}"
        )
    return library


def instructions(tree: Path, library: Path, steps: int) -> dict[str, int]:
    """``{phase: instructions}`` callgrind counts over the ``steps`` steps of each phase, in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    with tempfile.TemporaryDirectory() as folder:
        command = [
            "valgrind", "--tool=callgrind", f"--callgrind-out-file={folder}/out",
            sys.executable, "-c", _CHILD, str(BENCH), str(library), str(steps),
        ]  # fmt: skip
        done = subprocess.run(command, env=env, cwd=folder, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"bench_instructions.py: the child failed in {tree}: {done.stderr.strip().splitlines()[-1:]}")
        if not Path(done.stdout.strip()).resolve().is_relative_to(tree.resolve()):
            sys.exit(f"bench_instructions.py: the child for {tree} imported kamlog from {done.stdout.strip()}")
        counts = {}
        for dump in Path(folder).glob("out.*"):
            text = dump.read_text(errors="replace")
            phase, total = (
                re.search(r"^desc: Trigger: Client Request: (\S+)", text, re.M),
                re.search(r"^totals: (\d+)", text, re.M),
            )
            if phase and total:
                counts[phase.group(1)] = int(total.group(1))
    if set(counts) != {"burn_in", "sampling"}:
        sys.exit(f"bench_instructions.py: callgrind wrote no count for a phase in {tree} (found {sorted(counts)})")
    return counts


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
    per_step: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="kamlog-instructions-") as tmp:
        trees = {"before": Path(tmp) / "before", "after": BENCH.parent}
        export(before, trees["before"])
        library = helper(Path(tmp))
        for side, tree in trees.items():
            subprocess.run([sys.executable, "-c", "import kamlog.sampler"], env=dict(os.environ, PYTHONPATH=str(tree)))
            per_step[side] = {phase: count / n for phase, count in instructions(tree, library, n).items()}
    print(f"\n{'instructions per step':<36} {'before':>10} {'after':>10}  after/before")
    for phase, label in (
        ("burn_in", "Kameleon step, burn-in (z redrawn)"),
        ("sampling", "Kameleon step, sampling (z frozen)"),
    ):
        b, a = per_step["before"][phase], per_step["after"][phase]
        print(f"{label:<36} {b:10,.0f} {a:10,.0f}  {a / b:.3f}")


if __name__ == "__main__":
    main()

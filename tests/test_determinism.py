"""One seed, one run: payloads are identical under every OpenBLAS kernel, thread count and SIMD level.

Each variant runs in its own process, which, like a notebook, has loaded numpy and used BLAS before it
imports kamlog: a short Kameleon grasp run from Python (pitcher, whose handle capsule exercises the
object model's own arithmetic) and a two-chain banana run from the CLI. Every recording must equal the
plain process's, timing fields aside (:func:`kamlog.verify.first_difference`). The kernels are those
this CPU can run (``/proc/cpuinfo``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from kamlog.verify import first_difference

SCRIPT = r"""
import json, sys
import numpy as np
a = np.random.default_rng(0).standard_normal((200, 200))
(a @ a).sum()  # BLAS loaded and used before kamlog, as in a notebook
from threadpoolctl import threadpool_info
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.runner import run
out = sys.argv[1]
run(RunConfig(object="pitcher", iterations=240, burn_in=120, rng_seed=397756122), out + "/grasp.mcap")
try:
    app(["run", "--target", "banana", "--iterations", "800", "--burn-in", "300", "--rng-seed", "5",
         "--chains", "2", "-o", out + "/banana", "-q"])
except SystemExit as stop:
    assert stop.code in (0, None), stop.code
kernels = {str(i.get("architecture")) for i in threadpool_info() if i.get("internal_api") == "openblas"}
print(json.dumps(sorted(kernels)))
"""


REPORTED_AS = {"Prescott": ("katmai",)}
"""Kernels that threadpoolctl reports under another OpenBLAS core name."""


def _kernels() -> list[str]:
    """The OpenBLAS kernels this CPU can run, widest first."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        return []
    kernels = [("SkylakeX", "avx512f"), ("Haswell", "avx2"), ("Sandybridge", "avx"), ("Prescott", "sse3")]
    return [name for name, flag in kernels if flag in flags or (flag == "sse3" and "pni" in flags)]


def _variants() -> dict[str, dict[str, str]]:
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS")}
    variants = {"default": dict(base)}
    for kernel in _kernels():
        variants[kernel] = {**base, "OPENBLAS_CORETYPE": kernel}
    variants["one thread"] = {**base, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    variants["numpy SIMD narrowed"] = {**base, "NPY_DISABLE_CPU_FEATURES": "AVX2 FMA3 AVX512F AVX512_SKX"}
    return variants


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the guarantee is stated for x86-64 Linux")
def test_one_seed_gives_one_recording_under_every_blas_kernel_thread_count_and_simd_level(tmp_path):
    variants = _variants()

    def execute(name: str) -> tuple[str, Path, str]:
        folder = tmp_path / name.replace(" ", "_")
        folder.mkdir()
        proc = subprocess.run(
            [sys.executable, "-c", SCRIPT, str(folder)], env=variants[name], capture_output=True, text=True
        )
        assert proc.returncode == 0, f"{name}: {proc.stderr[-2000:]}"
        return name, folder, proc.stdout.strip().splitlines()[-1]

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(execute, variants))
    kernels = {name: json.loads(line) for name, _, line in results}
    for kernel in _kernels():  # the variable really chose the kernel, after numpy had loaded BLAS
        names = {kernel.lower(), *REPORTED_AS.get(kernel, ())}
        assert names & {k.lower() for k in kernels[kernel]}, (kernel, kernels[kernel])
    reference = results[0][1]
    files = sorted(p.relative_to(reference) for p in reference.rglob("*.mcap"))
    assert len(files) == 3, files  # the grasp run and two banana chains
    problems = []
    for name, folder, _ in results[1:]:
        for file in files:
            difference = first_difference(folder / file, reference / file)
            if difference is not None:
                problems.append(f"{name}: {file}: {difference.describe(name, 'default')}")
    assert not problems, problems

"""Sampler step cost, excluding the target (prints figures; no assertions).

    /work/venv/bin/python bench/bench_sampler.py [--steps 5000]

Goal (issue 2): a Kameleon step at n = 200, d = 7 costs ≤ 100 µs (median), target excluded.
The target here is a stub whose ``evaluate`` returns a preallocated Evaluation from a fixed list
of log densities (≈ 0.3 µs), so the timings are the sampler's own work: subsample draw (burn-in),
proposal build(s), sampling, log q both ways, the MH decision, bookkeeping.

Also times the pieces: one Kameleon proposal build, and one vMF draw on S³ with
``scipy.stats.vonmises_fisher`` versus the numpy Wood (1994) sampler in ``kamlog.sampler.vmf``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import vonmises_fisher

from kamlog.evaluation import Evaluation
from kamlog.sampler import ChainSettings, init, make_rngs, step, vmf
from kamlog.sampler.kameleon import build_proposal


class StubTarget:
    """Returns log densities from a fixed N(0, 1) list: mixed accept/reject at ~no cost."""

    def __init__(self, dim: int, seed: int = 0) -> None:
        self.dim = dim
        values = np.random.default_rng(seed).standard_normal(4096)
        self._evaluations = [Evaluation(log_density=float(v)) for v in values]
        self._i = 0

    def evaluate(self, x: np.ndarray) -> Evaluation:
        self._i = (self._i + 1) & 4095
        return self._evaluations[self._i]


def summarize(label: str, wall_ns, cpu_ns=None) -> None:
    """Median and p90 of wall-clock time (and of this thread's CPU time, immune to other processes)."""
    wall = np.asarray(wall_ns, dtype=float) / 1e3
    line = f"{label:<54} wall median {np.median(wall):6.1f} µs  p90 {np.percentile(wall, 90):6.1f} µs"
    if cpu_ns is not None:
        cpu = np.asarray(cpu_ns, dtype=float) / 1e3
        line += f" | cpu median {np.median(cpu):6.1f} µs  p90 {np.percentile(cpu, 90):6.1f} µs"
    print(line + f"  (n={wall.size})")


def time_steps(settings: ChainSettings, history: np.ndarray, steps: int, seed: int = 0):
    """Per-step wall and thread-CPU times (ns) of ``steps`` consecutive steps."""
    target = StubTarget(history.shape[1])
    rngs = make_rngs(np.random.SeedSequence(seed))
    state = init(target, history, settings, rngs)
    wall = np.empty(steps, dtype=np.int64)
    cpu = np.empty(steps, dtype=np.int64)
    clock, thread_clock = time.perf_counter_ns, time.thread_time_ns
    for j in range(steps):
        t, c = clock(), thread_clock()
        state, _ = step(state, target, rngs)
        cpu[j] = thread_clock() - c
        wall[j] = clock() - t
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="timed steps per configuration")
    args = parser.parse_args()
    steps = args.steps
    d, n = 7, 200
    rng = np.random.default_rng(0)
    history = rng.standard_normal((5000, d))  # the paper's random initial history size

    print(f"Kameleon d={d}, n={n}, initial history 5000 states, stub target")
    settings = ChainSettings(
        method="kameleon", iterations=2 * steps, burn_in=steps, adapt_nu=True, gamma=0.1, nu=1.0, kernel_width=3.0
    )
    wall, cpu = time_steps(settings, history, 2 * steps)
    summarize("kameleon step, burn-in (z redrawn, 2 builds)", wall[:steps], cpu[:steps])
    summarize("kameleon step, sampling (z frozen, cached q(.|x))", wall[steps + 1 :], cpu[steps + 1 :])
    # Table I's literal γ = 1e-4, ν = 2.38/√6 with the median-heuristic width (the grasp run's default).
    paper = ChainSettings(method="kameleon", iterations=2 * steps, burn_in=steps)
    wall, cpu = time_steps(paper, history, 2 * steps)
    summarize("  same, Table I γ, ν and median σ: burn-in", wall[:steps], cpu[:steps])
    summarize("  same, Table I γ, ν and median σ: sampling", wall[steps + 1 :], cpu[steps + 1 :])

    pieces_rng = np.random.default_rng(1)
    z = history[:n]
    y = pieces_rng.standard_normal(d)
    build_wall, build_cpu = [], []
    for _ in range(steps):
        t, c = time.perf_counter_ns(), time.thread_time_ns()
        build_proposal(y, z, 3.0, 0.1, 1.0)
        build_cpu.append(time.thread_time_ns() - c)
        build_wall.append(time.perf_counter_ns() - t)
    summarize("  one proposal build (kernel, M_c^T M_c, Cholesky)", build_wall, build_cpu)

    print("Random walk, stub target")
    summarize("gaussian RW step, d=7", *time_steps(ChainSettings(method="rw", iterations=steps), history, steps))
    poses = np.concatenate([rng.standard_normal((10, 3)) * 0.1, np.tile([1.0, 0, 0, 0], (10, 1))], axis=1)
    summarize(
        "pose RW step (N(pos, 0.01 I3) x vMF(q, 5)), d=7",
        *time_steps(ChainSettings(method="rw", pose=True, iterations=steps), poses, steps),
    )

    print("von Mises-Fisher draw on S^3, kappa = 5")
    mu = np.array([0.5, 0.5, 0.5, 0.5])
    scipy_ns, wood_ns = [], []
    for _ in range(min(steps, 2000)):
        t = time.perf_counter_ns()
        vonmises_fisher(mu, 5.0).rvs(random_state=rng)
        scipy_ns.append(time.perf_counter_ns() - t)
        t = time.perf_counter_ns()
        vmf.sample(mu, 5.0, rng)
        wood_ns.append(time.perf_counter_ns() - t)
    summarize("  scipy.stats.vonmises_fisher(mu, 5).rvs()", scipy_ns)
    summarize("  kamlog.sampler.vmf.sample (Wood 1994, numpy)", wood_ns)


if __name__ == "__main__":
    main()

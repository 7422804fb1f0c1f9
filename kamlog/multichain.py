"""K independent chains of one configuration, one process each (``kamlog run --chains K``).

Chain k's seed is derived from the command's seed (:func:`chain_seeds`) and recorded in its own file,
so chain k's recording has the payloads of ``kamlog run --rng-seed <its seed>``. Processes, not threads:
the chain loop is mostly Python (the sampler, the evaluation's checks), which holds the GIL between the
MuJoCo calls; ``bench/bench_chains.py`` measures both. Each process runs without the ε/hold-test overlap
thread, since the chains already use every core. SIGINT or SIGTERM stops every chain at its next
iteration and each file is finished (status ``interrupted``); chains not yet started are not started.
A chain that fails is one line and the others go on.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import secrets
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from kamlog.config import RunConfig
from kamlog.errors import KamlogError

# How often a chain reports its progress to the parent (s).
REPORT_SECONDS = 0.2


def chain_seeds(seed: int, chains: int) -> list[int]:
    """The rng seed of each chain: ``SeedSequence(seed).spawn(chains)``, each cut to [0, 2**63)."""
    return [
        int(child.generate_state(1, np.uint64)[0] >> np.uint64(1))
        for child in np.random.SeedSequence(seed).spawn(chains)
    ]


def chain_outputs(out: str | os.PathLike | None, chains: int) -> list[str | None]:
    """Where each chain writes: default names (they carry the seed), a folder's default names, or
    ``STEM_chain<k>.mcap`` beside an explicit file name."""
    if out is None or str(out).endswith(("/", os.sep)) or Path(out).is_dir():
        return [None if out is None else str(out)] * chains
    path = Path(out)
    return [str(path.with_name(f"{path.stem}_chain{k}{path.suffix or '.mcap'}")) for k in range(chains)]


def with_seed(config: RunConfig) -> RunConfig:
    """``config`` with a fresh command seed drawn if it has none (as a single run draws one)."""
    return config if config.rng_seed is not None else config.replace(rng_seed=secrets.randbelow(2**31))


@dataclass
class ChainOutcome:
    """One chain's end: its seed and path, and the run's figures or its error line."""

    index: int
    seed: int
    path: str | None = None
    status: str = "not started"
    iterations: int = 0
    feasible: int = 0
    accepted: int = 0
    best_epsilon: float = 0.0
    error: str | None = None


def _chain_main(index: int, config: RunConfig, out, force: bool, reports) -> None:
    """A chain process: run the chain and send progress and the outcome to the parent."""
    from kamlog.runner import run

    last = [0.0]

    def progress(done, tally, temperature):
        now = time.monotonic()
        if now - last[0] >= REPORT_SECONDS or done == config.iterations:
            last[0] = now
            reports.put(("progress", index, done, tally.feasible, tally.accepted))

    try:
        result = run(config, out=out, force=force, progress=progress, overlap_quality=False)
    except KamlogError as exc:
        reports.put(("failed", index, str(exc)))
        return
    except Exception as exc:  # a bug in one chain must not take the others with it
        reports.put(("failed", index, f"internal error: {type(exc).__name__}: {exc}"))
        return
    reports.put(
        (
            "done",
            index,
            str(result.path) if result.path else None,
            result.status,
            result.iterations_completed,
            result.feasible_proposals,
            result.accepted,
            result.best_epsilon,
        )
    )


def run_chains(
    config: RunConfig,
    chains: int,
    *,
    out: str | os.PathLike | None = None,
    force: bool = False,
    workers: int | None = None,
    on_progress: Callable[[dict[int, int], dict[int, int]], None] | None = None,
    on_failure: Callable[[ChainOutcome], None] | None = None,
) -> list[ChainOutcome]:
    """Run ``chains`` independent chains of ``config``, at most ``workers`` at a time (default: the
    cores this process may use).

    ``config.rng_seed`` is the command's seed (see :func:`with_seed`). ``on_progress``
    gets the iterations done and the feasible proposals so far, by chain; ``on_failure`` a chain that
    failed, as it fails.
    """
    if chains < 1:
        raise KamlogError(f"--chains must be at least 1 (got {chains})")
    seed = with_seed(config).rng_seed
    assert seed is not None
    seeds = chain_seeds(seed, chains)
    outs = chain_outputs(out, chains)
    outcomes = [ChainOutcome(index=k, seed=s) for k, s in enumerate(seeds)]
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = max(1, min(workers, chains))
    # fork: a chain process starts with kamlog already imported; spawn re-imports it in every chain
    # (the start-up times: docs/benchmarks.md).
    context = multiprocessing.get_context("fork")
    reports = context.Queue()
    pending = list(range(chains))
    running: dict[int, multiprocessing.process.BaseProcess] = {}
    done_iterations = dict.fromkeys(range(chains), 0)
    feasible = dict.fromkeys(range(chains), 0)
    stopping = [False]

    def stop(signum, frame):
        stopping[0] = True
        for process in running.values():  # a terminal's Ctrl-C reaches them too; a kill -TERM does not
            if process.pid is not None and signum == signal.SIGTERM:
                os.kill(process.pid, signal.SIGTERM)

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        while pending or running:
            while pending and len(running) < workers and not stopping[0]:
                k = pending.pop(0)
                chain_config = replace(config, rng_seed=seeds[k])
                process = context.Process(target=_chain_main, args=(k, chain_config, outs[k], force, reports))
                process.start()
                running[k] = process
            if stopping[0]:
                pending.clear()
            try:
                message = reports.get(timeout=0.1)
            except queue.Empty:
                message = None
            except InterruptedError:  # pragma: no cover - a signal during the wait
                continue
            if message is not None:
                k = _record(message, outcomes, on_failure)
                if message[0] == "progress":
                    done_iterations[k], feasible[k] = message[2], message[3]
                else:
                    done_iterations[k], feasible[k] = outcomes[k].iterations, outcomes[k].feasible
                if on_progress is not None:
                    on_progress(done_iterations, feasible)
            for k, process in list(running.items()):
                if process.exitcode is None:
                    continue
                process.join()
                del running[k]
                if outcomes[k].status == "not started":  # died without a word: killed, or out of memory
                    _drain(reports, outcomes, on_failure)
                    if outcomes[k].status == "not started":
                        outcomes[k].status = "failed"
                        outcomes[k].error = f"chain process ended with exit code {process.exitcode}"
                        if on_failure is not None:
                            on_failure(outcomes[k])
        _drain(reports, outcomes, on_failure)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return outcomes


def _record(message: tuple, outcomes: list[ChainOutcome], on_failure) -> int:
    """A chain's final message ("done" or "failed") into its outcome, once; returns the chain's index."""
    kind, k = message[0], message[1]
    o = outcomes[k]
    if kind == "done" and o.status == "not started":
        o.path, o.status, o.iterations, o.feasible, o.accepted, o.best_epsilon = message[2:]
    elif kind == "failed" and o.status == "not started":
        o.status, o.error = "failed", message[2]
        if on_failure is not None:
            on_failure(o)
    return k


def _drain(reports, outcomes: list[ChainOutcome], on_failure) -> None:
    """Outcomes still in the queue after their process ended."""
    while True:
        try:
            message = reports.get(timeout=0.05)
        except queue.Empty:
            return
        _record(message, outcomes, on_failure)

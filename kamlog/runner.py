"""One recorded run: resolve the inputs, run the chain, write every step to an MCAP file.

:func:`run` takes a :class:`~kamlog.config.RunConfig` (what ``kamlog run``, a notebook and an experiment grid
pass alike) and returns a :class:`RunResult`. It resolves everything that can fail on user input before it
creates the recording (bad input raises ``KamlogError`` and writes nothing), then writes ``/run/config``,
``/object/model`` and ``/chain/initial``, one set of messages per iteration, and in ``finally``
``/run/summary`` (``completed``, ``interrupted`` on SIGINT/SIGTERM, or ``failed``) and the footer; the
metadata records hold the config and where the run ran (:mod:`kamlog.environment`), no payload does.
Determinism: one ``SeedSequence(rng_seed)`` per run, spawned per consumer; a missing seed is drawn and
recorded. The order of work in detail: docs/architecture.md ("One run, step by step").
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import secrets
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kamlog import channels, environment
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.outputs import check_not_input, check_output, output_path
from kamlog.recording import MemorySink, NullSink, Sink, Writer
from kamlog.sampler import chain
from kamlog.seeds import InitialHistory, resolve_prior

if TYPE_CHECKING:
    from kamlog.sim.objects import ObjectModel

DEFAULT_FOLDER = Path("recordings")
ANALYTIC_DIM = 7
"""Dimension of the analytic targets of ``kamlog run --target gaussian|banana`` (that of a grasp pose)."""
ANALYTIC_BOX = 10.0
"""Random initial histories for analytic targets are uniform in [−10, 10]^d."""


@dataclass(frozen=True)
class RunResult:
    """What a run did (the same figures as its ``/run/summary`` message).

    Attributes:
        path: the recording (None when the sink was not a file).
        config: the resolved configuration (with the seed that was used).
        status: ``completed``, ``interrupted`` or ``failed``.
        iterations_completed: iterations run.
        feasible_proposals: proposals whose evaluation was feasible (whole run).
        feasible_sampling: the same, after burn-in.
        accepted: accepted proposals.
        best_epsilon: the best ε of a feasible proposal (0 if none).
        wall_seconds: wall time of the chain loop and recording.
        sink: the MemorySink of a ``sink="memory"`` run (None otherwise).
    """

    path: Path | None
    config: RunConfig
    status: str
    iterations_completed: int
    feasible_proposals: int
    feasible_sampling: int
    accepted: int
    best_epsilon: float
    wall_seconds: float
    sink: Any = None

    @property
    def acceptance_rate(self) -> float:
        return self.accepted / self.iterations_completed if self.iterations_completed else 0.0


class _Interrupted(BaseException):
    """A second SIGINT/SIGTERM while the run is winding down."""


class _StopFlag:
    """Set by SIGINT/SIGTERM; the chain loop stops at the next iteration boundary.

    Stopping between iterations (rather than raising wherever the signal lands) keeps every
    iteration's messages complete. A second signal raises at once, in case an evaluation hangs.
    """

    def __init__(self) -> None:
        self.raised = False

    def __call__(self, signum, frame) -> None:
        if self.raised:
            raise _Interrupted()
        self.raised = True


@contextmanager
def _stop_on_signals() -> Iterator[_StopFlag]:
    flag = _StopFlag()
    previous = {}
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, flag)
    except ValueError:  # not the main thread (e.g. a worker thread): leave signals alone
        pass
    try:
        yield flag
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def default_name(config: RunConfig, prior: InitialHistory) -> str:
    """A descriptive file name: object, sampler, burn-in, prior kind, iterations, the method options that
    differ from their defaults (:func:`kamlog.method_options.name_text`) and seed."""
    from kamlog.method_options import differences, name_text

    what = Path(config.object).stem if config.target == "grasp" else config.target
    parts = [what, config.sampler]
    shown = ["sampler", "iterations"]
    if config.sampler == "kameleon":
        parts += [f"b{config.burn_in}", prior.row_kind]
        shown.append("burn_in")
    parts.append(f"n{config.iterations}")
    reference = {"burn_in": 0} if config.sampler == "rw" else {}  # an RW run's burn-in is 0 unless set
    parts += [name_text(differences(config.to_dict(), reference, skip=shown)), f"seed{config.rng_seed}"]
    return "_".join(p for p in parts if p) + ".mcap"


def resolve_output(out: str | os.PathLike | None, config: RunConfig, prior: InitialHistory, *, force: bool) -> Path:
    """The recording's path: ``out`` (a file, or a folder to put the default name in) or ``recordings/``.

    Raises:
        KamlogError: the path breaks the output policy (:func:`kamlog.outputs.check_output`; the prior and
            the object's mesh are the run's inputs).
    """
    path = output_path(out, default_name(config, prior)) or DEFAULT_FOLDER / default_name(config, prior)
    if config.prior != "random":
        check_not_input(path, [config.prior], "initial history")
    mesh = [config.object] if config.target == "grasp" and Path(config.object).suffix else []
    return check_output(path, force=force, inputs=mesh, what="object mesh", in_place=True) or path


def spare_core() -> bool:
    """Whether this process may use at least two cores (then a run overlaps ε with the hold test)."""
    try:
        return len(os.sched_getaffinity(0)) >= 2
    except AttributeError:  # pragma: no cover - no sched_getaffinity (macOS)
        return (os.cpu_count() or 1) >= 2


def make_target(config: RunConfig, *, overlap_quality: bool | None = None):
    """The target of a run and the object model (None for analytic targets).

    ``overlap_quality`` (default: :func:`spare_core`) computes a feasible grasp's ε hull on a
    second thread during its hold test: the same evaluations, less wall time per grasp.
    """
    if config.target == "grasp":
        from kamlog.sim.approach import ApproachSettings
        from kamlog.sim.grasp import GraspEvaluator
        from kamlog.sim.objects import load_object

        obj = load_object(config.object)
        if config.mass_scale != 1.0:  # a lighter or heavier object of the same shape and material layout
            k = config.mass_scale
            obj = dataclasses.replace(
                obj,
                mass=obj.mass * k,
                inertia=None if obj.inertia is None else np.asarray(obj.inertia) * k,
                densities={part: rho * k for part, rho in obj.densities.items()},
            )
        evaluator = GraspEvaluator(
            obj,
            **config.arguments("evaluator"),
            approach=ApproachSettings(
                config.approach, config.approach_max_travel, config.approach_step, config.approach_standoff
            ),
            overlap_quality=spare_core() if overlap_quality is None else overlap_quality,
        )
        return evaluator, obj
    from kamlog.sampler.targets import analytic_target

    return analytic_target(config.target, ANALYTIC_DIM), None


def _random_history(config: RunConfig, obj, rng: np.random.Generator, size: int) -> np.ndarray:
    if obj is not None:
        from kamlog.sim.poses import random_poses, random_walk_poses

        if config.np_history == "walk":
            return random_walk_poses(
                rng, size, obj, position_variance=config.rw_position_variance, kappa=config.rw_kappa
            )
        return random_poses(rng, size, obj)
    return rng.uniform(-ANALYTIC_BOX, ANALYTIC_BOX, size=(size, ANALYTIC_DIM))


def chain_settings(config: RunConfig, *, freeze_from_start: bool) -> chain.ChainSettings:
    """The chain's settings: the options declared for the chain, and two the run derives."""
    return chain.ChainSettings(
        **config.arguments("chain"),
        freeze_from_start=freeze_from_start,
        pose=config.sampler == "rw" and config.target == "grasp",
    )


class _Tally:
    """Running counts for the summary and the progress display."""

    def __init__(self, burn_in: int) -> None:
        self.burn_in = burn_in
        self.iterations = 0
        self.feasible = 0
        self.feasible_sampling = 0
        self.accepted = 0
        self.best_epsilon = 0.0

    def counts(self) -> dict[str, Any]:
        """The figures ``/run/summary`` and ``RunResult`` share."""
        return {
            "iterations_completed": self.iterations,
            "feasible_proposals": self.feasible,
            "feasible_sampling": self.feasible_sampling,
            "accepted": self.accepted,
            "best_epsilon": self.best_epsilon,
        }

    def add(self, info: chain.Info) -> None:
        self.iterations += 1
        self.accepted += bool(info.accepted)
        if info.evaluation.feasible and info.evaluation.reason != "analytic":
            self.feasible += 1
            self.feasible_sampling += info.iteration >= self.burn_in
            self.best_epsilon = max(self.best_epsilon, float(info.evaluation.epsilon))


class _IterationBuffer:
    """Hands the sink a few iterations' messages at a time, each iteration in one ``write_many``.

    Encoding 32 iterations back to back keeps the encoder in the CPU caches; encoding each right
    after its physics step paid for cache misses (``bench/bench_run.py`` measures the time inside the
    Writer; the figures are in docs/benchmarks.md). An iteration waits here at most ``BATCH_SECONDS``,
    and every iteration is handed over before the run's summary, also after a signal or an error; a
    SIGKILL loses these as it loses the writer's open chunk. The payloads are
    fresh objects per iteration, so holding them changes nothing (a test compares batch sizes 1 and
    32 payload by payload).
    """

    BATCH_ITERATIONS = 32
    BATCH_SECONDS = 0.1

    def __init__(self, sink) -> None:
        self.sink = sink
        self.pending: collections.deque = collections.deque()
        self.due = 0.0

    def add(self, messages: list, sequence: int) -> None:
        if not self.pending:
            self.due = time.monotonic() + self.BATCH_SECONDS
        self.pending.append((messages, sequence, time.time_ns()))
        if len(self.pending) >= self.BATCH_ITERATIONS or time.monotonic() >= self.due:
            self.drain()

    def drain(self) -> None:
        pending, write = self.pending, self.sink.write_many
        while pending:
            messages, sequence, log_time_ns = pending[0]
            write(messages, sequence=sequence, log_time_ns=log_time_ns)
            pending.popleft()


@dataclass(frozen=True)
class Prepared:
    """A run's inputs, resolved and checked; nothing is written yet.

    Attributes:
        config: the configuration, with the seed that will be used.
        target: what the chain samples (a ``GraspEvaluator`` or an analytic target).
        obj: the object model (None for analytic targets).
        prior: the initial history.
        path: the recording's path (None when the sink is not a file).
        rngs: the chain's generators (proposal, acceptance, subsample).
        state: the chain's initial state.
        start_index: the row of the initial history the chain starts at (None: its own start).
        start: the start state.
    """

    config: RunConfig
    target: Any
    obj: ObjectModel | None
    prior: InitialHistory
    path: Path | None
    rngs: chain.Rngs
    state: chain.State
    start_index: int | None
    start: np.ndarray


def prepare(
    config: RunConfig, out=None, *, force: bool = False, sink: str = "mcap", overlap_quality: bool | None = None
) -> Prepared:
    """Resolve a run's inputs and the chain's initial state without writing anything (bad input fails here).

    Raises:
        KamlogError: bad input: the object, the prior, the output path, or an initial history the
            sampler refuses (e.g. one that gives no kernel width).
    """
    if config.rng_seed is None:
        config = config.replace(rng_seed=secrets.randbelow(2**31))
    root = np.random.SeedSequence(config.rng_seed)
    chain_seq, history_seq, start_seq = root.spawn(3)  # the simulator is deterministic: it draws nothing
    target, obj = make_target(config, overlap_quality=overlap_quality)
    history_rng = np.random.default_rng(history_seq)
    prior = resolve_prior(
        config,
        object_name=obj.name if obj is not None else config.target,
        dim=target.dim,
        random_history=lambda n: _random_history(config, obj, history_rng, n),
    )
    path = resolve_output(out, config, prior, force=force) if sink == "mcap" else None
    settings = chain_settings(config, freeze_from_start=prior.freeze)
    if prior.kernel_width is not None and config.kernel_width is None:
        settings = dataclasses.replace(settings, kernel_width=prior.kernel_width)
    if prior.nu2 is not None:
        settings = dataclasses.replace(settings, nu=math.sqrt(prior.nu2))
    rngs = chain.make_rngs(chain_seq)
    start_index = prior.start_index(np.random.default_rng(start_seq), config.start)
    start = prior.states[start_index] if start_index is not None else prior.start
    # Before the writer opens: an initial history that gives no kernel width (or any other refusal of
    # the sampler's) is bad input and must leave no file, nor replace one under --force.
    try:
        state = chain.init(target, prior.states, settings, rngs, start=start)
    except KamlogError as exc:
        raise KamlogError(f"initial history ({prior.source}): {exc}") from None
    return Prepared(config, target, obj, prior, path, rngs, state, start_index, start)


def _open_sink(prepared: Prepared, sink: str, *, force: bool, view) -> tuple[Sink, Sink]:
    """The recorder (an MCAP file, created here: a run's first write; memory; or nothing), and what the
    run writes to: the recorder, its calls teed to the live view if there is one.
    """
    live = None
    if view is not None:  # opened before the recording: a view that cannot start leaves no file
        from kamlog.views.live import ObservedSink, open_view

        live = open_view(view) if isinstance(view, str) else view
    metadata = channels.run_metadata(prepared.config)
    if sink != "null":  # where the run ran: metadata, never a payload (payloads compare across machines)
        metadata[environment.RECORD] = environment.environment()
    recorder: Sink
    if sink == "mcap":
        assert prepared.path is not None  # prepare resolves it for a file sink
        recorder = Writer(prepared.path, metadata=metadata, overwrite=force, parents=True, topics=channels.RUN_TOPICS)
    elif sink == "memory":
        recorder = MemorySink(metadata=metadata)
    else:
        recorder = NullSink()
    # The live view sees the recorder's calls; the recording is unchanged.
    return recorder, recorder if live is None else ObservedSink(recorder, live)


def _loop(
    prepared: Prepared,
    writer: Sink,
    tally: _Tally,
    progress: Callable[[int, _Tally, float], None] | None,
    stop_after: int | None = None,
) -> str:
    """The static messages, then the chain's iterations until done, signalled or ``stop_after``; the run's status."""
    p = prepared
    iterations = _IterationBuffer(writer)
    todo = p.config.iterations if stop_after is None else min(stop_after, p.config.iterations)
    try:
        with _stop_on_signals() as stop:
            writer.write(channels.RUN_CONFIG.topic, channels.RUN_CONFIG.build(p.config, p.obj, p.prior))
            if p.obj is not None:
                writer.write(channels.OBJECT_MODEL.topic, channels.OBJECT_MODEL.build(p.obj))
            writer.write(channels.CHAIN_INITIAL.topic, channels.CHAIN_INITIAL.build(p.prior, p.start_index, p.start))
            state, target, rngs = p.state, p.target, p.rngs
            for _ in range(todo):
                if stop.raised:
                    break
                t0 = time.perf_counter()
                state, info = chain.step(state, target, rngs)
                seconds = time.perf_counter() - t0
                # One iteration's messages share a log time (the iteration's instant).
                iterations.add(channels.iteration_messages(info, seconds), info.iteration)
                tally.add(info)
                if progress is not None:
                    progress(tally.iterations, tally, info.temperature)
    finally:
        iterations.drain()  # every iteration is handed over before the summary, also after a signal
    return "interrupted" if tally.iterations < p.config.iterations else "completed"


def run(
    config: RunConfig,
    out: str | os.PathLike | None = None,
    *,
    force: bool = False,
    sink: str = "mcap",
    progress: Callable[[int, _Tally, float], None] | None = None,
    overlap_quality: bool | None = None,
    view=None,
    stop_after: int | None = None,
) -> RunResult:
    """Run one chain and record it.

    Args:
        config: the run configuration.
        out: the recording's path or folder (default ``recordings/<descriptive name>.mcap``).
        force: overwrite an existing recording.
        sink: ``"mcap"`` (a file), ``"memory"`` or ``"null"`` (discard: for overhead benchmarks).
        progress: called after every iteration with (iterations done, running tally, temperature).
        overlap_quality: compute ε on a second thread during the hold test (same recording, less
            wall time per feasible grasp); default: when the process may use two cores. Parallel
            grid workers pass False: there every core is busy.
        view: a live view (``kamlog.views.live``): a spec such as ``"rerun"`` or ``"foxglove"``, or a
            ``LiveView``; it is handed what the recorder is handed and never stops the run.
        stop_after: stop after this many iterations, as a signal would (status ``interrupted``): how
            ``kamlog verify`` re-executes an interrupted run to the iteration it reached.

    Returns:
        The run's result; ``status`` is ``interrupted`` after SIGINT/SIGTERM (the file is finished).

    Raises:
        KamlogError: bad input (nothing is written then).
    """
    prepared = prepare(config, out, force=force, sink=sink, overlap_quality=overlap_quality)
    recorder, writer = _open_sink(prepared, sink, force=force, view=view)
    tally = _Tally(prepared.config.burn_in)
    status, error = "failed", None
    t_start = time.perf_counter()
    try:
        status = _loop(prepared, writer, tally, progress, stop_after)
    except (KeyboardInterrupt, _Interrupted):
        status = "interrupted"
    except KamlogError as exc:
        error = str(exc)
        raise
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        wall = time.perf_counter() - t_start
        try:
            writer.write(channels.RUN_SUMMARY.topic, channels.RUN_SUMMARY.build(status, tally.counts(), wall, error))
        finally:
            writer.finish()
    return RunResult(
        path=prepared.path,
        config=prepared.config,
        status=status,
        **tally.counts(),
        wall_seconds=wall,
        sink=recorder if sink == "memory" else None,
    )

"""One recorded run: resolve the inputs, run the chain, write every step to an MCAP file.

``run(config)`` is what ``kamlog run`` calls and what a notebook or an experiment grid calls the same
way. Order of work, so that bad input leaves nothing behind (DESIGN.md, "Errors"):

1. resolve everything that can fail on user input — the object, the prior, the output path, the
   chain's initial state (a history may give no kernel width) — and only then create the recording;
2. write ``/run/config`` (also as MCAP metadata), ``/object/model`` and ``/chain/initial``;
3. step the chain (``kamlog.sampler.chain``), writing per iteration one ``/sampler/proposal``,
   ``/sim/evaluation``, ``/sampler/acceptance`` and ``/sampler/temperature`` message, a
   ``/sim/contacts`` message for every simulated evaluation, and ``/sampler/subsample`` messages
   during burn-in (indices) and when z freezes (poses);
4. in ``finally``, ``/run/summary`` with status ``completed``, ``interrupted`` (SIGINT/SIGTERM) or
   ``failed``, and the MCAP footer.

Randomness: one ``SeedSequence(rng_seed)`` per run, spawned into the chain's generators (proposal,
acceptance, subsample), the initial-history draw, the start-point draw and the simulator. A run without
``rng_seed`` draws one and records it in the config, so every recording can be reproduced.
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
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from kamlog import __version__
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.evaluation import Evaluation
from kamlog.recording import MemorySink, NullSink, Sink, Writer, load_schemas
from kamlog.sampler import chain
from kamlog.seeds import SEED_TOPIC, InitialHistory, resolve_prior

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
    """A descriptive file name: object, sampler, burn-in, prior kind, iterations and seed."""
    what = Path(config.object).stem if config.target == "grasp" else config.target
    parts = [what, config.sampler]
    if config.sampler == "kameleon":
        parts += [f"b{config.burn_in}", prior.row_kind]
    parts += [f"n{config.iterations}", f"seed{config.rng_seed}"]
    return "_".join(parts) + ".mcap"


def resolve_output(out: str | os.PathLike | None, config: RunConfig, prior: InitialHistory, *, force: bool) -> Path:
    """The recording's path: ``out`` (a file, or a folder to put the default name in) or ``recordings/``.

    Raises:
        KamlogError: the file exists without ``force``, or the folder cannot be used.
    """
    if out is None:
        path = DEFAULT_FOLDER / default_name(config, prior)
    else:
        path = Path(out)
        if path.is_dir() or str(out).endswith(os.sep):
            path = path / default_name(config, prior)
    if path.exists() and not force:
        raise KamlogError(f"{path}: already exists; refusing to overwrite it (use --force)")
    if path.exists() and path.is_dir():
        raise KamlogError(f"{path}: is a folder, not a recording file")
    folder = path.parent
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise KamlogError(f"{path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise KamlogError(f"{path}: folder {existing} is not writable")
    return path


def spare_core() -> bool:
    """Whether this process may use at least two cores (then a run overlaps ε with the hold test)."""
    try:
        return len(os.sched_getaffinity(0)) >= 2
    except AttributeError:  # pragma: no cover - no sched_getaffinity (macOS)
        return (os.cpu_count() or 1) >= 2


def make_target(config: RunConfig, seeds: np.random.SeedSequence, *, overlap_quality: bool | None = None):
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
            preshape=config.preshape,
            hold_test=config.hold_test,
            hold_profile=config.hold_profile,
            feasible_outcomes=config.feasible_outcomes,
            rim_angle=config.rim_angle,
            contact_model=config.contact_model,
            grasp_contacts=config.grasp_contacts,
            mu=config.mu,
            approach=ApproachSettings(
                config.approach, config.approach_max_travel, config.approach_step, config.approach_standoff
            ),
            rng=np.random.default_rng(seeds),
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
    return chain.ChainSettings(
        method=config.sampler,
        iterations=config.iterations,
        burn_in=config.burn_in,
        t0=config.t0,
        tn=config.tn,
        annealing=config.annealing,
        gamma=config.gamma,
        nu=config.nu,
        n_subsample=config.n_subsample,
        kernel_width=config.kernel_width,
        adapt_nu=config.adapt_nu,
        freeze_from_start=freeze_from_start,
        pose=config.sampler == "rw" and config.target == "grasp",
        rw_position_variance=config.rw_position_variance,
        rw_kappa=config.rw_kappa,
        local_moves=config.local_moves,
    )


def _list(x: np.ndarray | None) -> list | None:
    return None if x is None else np.asarray(x, dtype=float).tolist()


def object_payload(obj) -> dict[str, Any]:
    low, high = obj.reach_box
    return {
        "name": obj.name,
        "vertices": np.asarray(obj.vertices, float),
        "faces": np.asarray(obj.faces, np.int64),
        "pieces": [{"n_vertices": len(p), "centroid": np.asarray(p, float).mean(axis=0).tolist()} for p in obj.pieces]
        + [{"primitive": g.get("type", "?")} for g in obj.extra_geoms],
        "rim_points": np.asarray(obj.rim_points, float).reshape(-1, 3),
        "rim_zeta": float(obj.rim_zeta),
        "rim_radius": float(obj.rim_radius),
        "com": np.asarray(obj.com, float),
        "max_radius": float(obj.max_radius),
        "mass": float(obj.mass),
        "reach_box": {"low": np.asarray(low, float), "high": np.asarray(high, float)},
    }


def evaluation_payload(j: int, ev: Evaluation, seconds: float) -> dict[str, Any]:
    return {
        "iteration": j,
        "feasible": bool(ev.feasible),
        "reason": ev.reason,
        "epsilon": float(ev.epsilon),
        "mu_prime": ev.mu_prime,
        "rim_distance": ev.rim_distance,
        "rim_angle": ev.rim_angle,
        "log_density": float(ev.log_density),
        "joint_angles": list(ev.joint_angles),
        "sim_steps": int(ev.sim_steps),
        "hold_displacement": ev.hold_displacement,
        "hold_rotation": ev.hold_rotation,
        "lift_outcome": ev.lift_outcome,
        "lift_slip": ev.lift_slip,
        "lift_rotation": ev.lift_rotation,
        "strict_outcome": ev.strict_outcome,
        "executed_pose": None if ev.executed_pose is None else list(ev.executed_pose),
        "approach_travel": float(ev.approach_travel),
        "eval_seconds": seconds,
    }


def contacts_payload(j: int, ev: Evaluation) -> dict[str, Any]:
    return {
        "iteration": j,
        "contacts": [
            {
                "finger": c.finger,
                "link": c.link,
                "position": list(c.position),
                "normal": list(c.normal),
                "normal_force": float(c.normal_force),
                "friction_force": float(c.friction_force),
                "depth": float(c.depth),
            }
            for c in ev.contacts
        ],
    }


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
    after its physics step paid for cache misses: the time inside the Writer fell from 68–90 ms
    (3.0–4.3 % of a default run, seeds 0–4) to 54–63 ms (1.7–3.2 %) in ``bench/bench_run.py``. An
    iteration waits here at most
    ``BATCH_SECONDS``, and every iteration is handed over before the run's summary, also after a
    signal or an error; a SIGKILL loses these as it loses the writer's open chunk. The payloads are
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


def _write_iteration(buffer: _IterationBuffer, info: chain.Info, seconds: float) -> None:
    """One iteration's messages, to be written in one call: they share a log time (the iteration's instant)."""
    j = info.iteration
    ev = info.evaluation
    messages = [
        (
            "/sampler/proposal",
            {
                "iteration": j,
                "phase": info.phase,
                "current": info.current,
                "proposed": info.proposed,
                "proposed_pose": None if ev.pose is None else list(ev.pose),
                "log_q_forward": info.log_q_forward,
                "log_q_backward": info.log_q_backward,
                "kernel_width": info.kernel_width,
                "nu2": info.nu2,
                "move": info.move,
            },
        ),
        ("/sim/evaluation", evaluation_payload(j, ev, seconds)),
    ]
    if ev.simulated:
        messages.append(("/sim/contacts", contacts_payload(j, ev)))
    messages.append(
        (
            "/sampler/acceptance",
            {
                "iteration": j,
                "log_alpha": info.log_alpha,
                "u": info.u,
                "accepted": bool(info.accepted),
                "current": info.position,
                "log_density": info.log_density,
            },
        )
    )
    messages.append(("/sampler/temperature", {"iteration": j, "temperature": info.temperature}))
    if info.subsample_indices is not None:
        messages.append(
            (
                "/sampler/subsample",
                {
                    "iteration": j,
                    "kind": "indices",
                    "indices": np.asarray(info.subsample_indices, np.int64),
                    "states": None,
                    "kernel_width": info.kernel_width,
                    "nu2": info.nu2,
                },
            )
        )
    if info.subsample_frozen_now:
        messages.append(
            (
                "/sampler/subsample",
                {
                    "iteration": j,
                    "kind": "final",
                    "indices": None,
                    "states": np.asarray(info.subsample_states, float),
                    "kernel_width": info.kernel_width,
                    "nu2": info.nu2,
                },
            )
        )
    buffer.add(messages, j)


def prepare(
    config: RunConfig, out=None, *, force: bool = False, sink: str = "mcap", overlap_quality: bool | None = None
):
    """Resolve a run's inputs without writing anything (bad input fails here).

    Returns:
        ``(config, target, obj, prior, path, seeds)``; ``config`` carries the seed that will be used.
    """
    if config.rng_seed is None:
        config = config.replace(rng_seed=secrets.randbelow(2**31))
    root = np.random.SeedSequence(config.rng_seed)
    chain_seq, history_seq, start_seq, sim_seq = root.spawn(4)
    target, obj = make_target(config, sim_seq, overlap_quality=overlap_quality)
    history_rng = np.random.default_rng(history_seq)
    prior = resolve_prior(
        config,
        object_name=obj.name if obj is not None else config.target,
        dim=target.dim,
        random_history=lambda n: _random_history(config, obj, history_rng, n),
    )
    path = resolve_output(out, config, prior, force=force) if sink == "mcap" else None
    return config, target, obj, prior, path, (chain_seq, start_seq)


def run(
    config: RunConfig,
    out: str | os.PathLike | None = None,
    *,
    force: bool = False,
    sink: str = "mcap",
    progress: Callable[[int, _Tally, float], None] | None = None,
    overlap_quality: bool | None = None,
    view=None,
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

    Returns:
        The run's result; ``status`` is ``interrupted`` after SIGINT/SIGTERM (the file is finished).

    Raises:
        KamlogError: bad input (nothing is written then).
    """
    config, target, obj, prior, path, (chain_seq, start_seq) = prepare(
        config, out, force=force, sink=sink, overlap_quality=overlap_quality
    )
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

    config_payload = {
        "kamlog_version": __version__,
        "config": config.to_dict(),
        "seed_entropy": str(config.rng_seed),
        "object": None if obj is None else {"name": obj.name, "source": obj.source, "mesh_sha256": obj.mesh_sha256},
        "prior": prior.provenance,
        "started_at": datetime.now(UTC).isoformat(),
    }
    metadata = {
        "kamlog.config": {k: "" if v is None else str(v) for k, v in config.to_dict().items()},
        "kamlog.run": {"kamlog_version": __version__, "seed_entropy": str(config.rng_seed)},
    }
    live = None
    if view is not None:  # opened before the recording: a view that cannot start leaves no file
        from kamlog.views.live import ObservedSink, open_view

        live = open_view(view) if isinstance(view, str) else view
    writer: Sink
    if sink == "mcap":
        topics = [topic for topic in load_schemas() if topic != SEED_TOPIC]
        writer = Writer(path, metadata=metadata, overwrite=force, parents=True, topics=topics)
    elif sink == "memory":
        writer = MemorySink(metadata=metadata)
    else:
        writer = NullSink()
    recorder = writer
    if live is not None:  # the live view sees the recorder's calls; the recording is unchanged
        writer = ObservedSink(writer, live)

    tally = _Tally(config.burn_in)
    iterations = _IterationBuffer(writer)
    status, error = "failed", None
    t_start = time.perf_counter()
    try:
        with _stop_on_signals() as stop:
            writer.write("/run/config", config_payload)
            if obj is not None:
                writer.write("/object/model", object_payload(obj))
            writer.write(
                "/chain/initial",
                {
                    "kind": prior.kind,
                    "source": prior.source,
                    "states": prior.states,
                    "start_index": start_index,
                    "start": np.asarray(start, float),
                },
            )
            for _ in range(config.iterations):
                if stop.raised:
                    break
                t0 = time.perf_counter()
                state, info = chain.step(state, target, rngs)
                seconds = time.perf_counter() - t0
                _write_iteration(iterations, info, seconds)
                tally.add(info)
                if progress is not None:
                    progress(tally.iterations, tally, info.temperature)
            status = "interrupted" if tally.iterations < config.iterations else "completed"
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
            try:
                iterations.drain()
            finally:
                writer.write(
                    "/run/summary",
                    {"status": status, **tally.counts(), "wall_seconds": wall, "error": error},
                )
        finally:
            writer.finish()
    return RunResult(
        path=path,
        config=config,
        status=status,
        **tally.counts(),
        wall_seconds=wall,
        sink=recorder if sink == "memory" else None,
    )

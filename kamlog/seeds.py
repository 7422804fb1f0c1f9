"""Initial chain histories: random ones, the chain of an earlier run, and seed files for transfer.

:func:`resolve_prior` turns ``config.prior`` (``random``, a run recording or a seed file) into an
:class:`InitialHistory` for the paper's rows ``np``, ``p``, ``c`` and ``z``, with its provenance.
:func:`extract_seed` / :func:`seed_from` take a run's ``chain`` (its states after each iteration, repeats
included) or its ``subsample`` z at the last burn-in iteration as a :class:`Seed`; :func:`write_seed` and
:func:`read_seed` store it as a small MCAP file with one ``/seed/history`` message. A missing, unusable or
damaged source (without ``allow_damaged``) is a ``KamlogError``. The rows and the seed file:
docs/cli.md ("Priors and seed files").
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from kamlog.channels import ACCEPTANCE, PROPOSAL, RUN_CONFIG, RUN_SUMMARY, SEED_HISTORY, SUBSAMPLE
from kamlog.config import RunConfig
from kamlog.errors import KamlogError, RecordingError
from kamlog.outputs import check_output
from kamlog.recording import Writer
from kamlog.recording.guard import guarded

SEED_KINDS = ("chain", "subsample")

_local_copies: contextvars.ContextVar[Mapping[str, Path]] = contextvars.ContextVar(
    "kamlog_local_copies",
    default=MappingProxyType({}),  # read-only: a shared default must not be mutated
)


@contextlib.contextmanager
def local_copies(copies: Mapping[str, Path]) -> Iterator[None]:
    """Read these input recordings (priors, seed sources) from local copies, keyed by the path as given.

    A grid task on a cluster node that does not see the driver's files receives its inputs as bytes
    (``kamlog.analysis.executors``); the recordings it writes still name the original paths, so they
    hold what the same run on the driver would record.
    """
    token = _local_copies.set({str(Path(k)): Path(v) for k, v in copies.items()})
    try:
        yield
    finally:
        _local_copies.reset(token)


def _where(path: str | os.PathLike) -> Path:
    """The file to open for the input ``path``: its local copy, if there is one."""
    return _local_copies.get().get(str(Path(path)), Path(path))


@dataclass(frozen=True)
class Seed:
    """A chain history or a frozen subsample z with its provenance (one ``/seed/history`` message).

    Attributes:
        kind: ``"chain"`` or ``"subsample"``.
        states: (m, d) states.
        source_path: the recording it was extracted from.
        source_run: the source run's name (file stem).
        source_config: the source run's resolved config.
        object: the object (or analytic target) of the source run.
        sampler, burn_in, iterations: of the source run.
        kernel_width: the source run's kernel width σ (None for RW).
        nu2: the source run's ν² when z froze (None unless ``kind == "subsample"``).
        status: the source run's status; ``truncated`` for a crashed recording.
    """

    kind: str
    states: np.ndarray
    source_path: str
    source_run: str
    source_config: dict
    object: str
    sampler: str
    burn_in: int
    iterations: int
    kernel_width: float | None
    nu2: float | None
    status: str

    def payload(self) -> dict[str, Any]:
        """The ``/seed/history`` message of this seed."""
        return SEED_HISTORY.build(self)


def _json(value: str | None) -> Any:
    return None if value is None else json.loads(value)


def _run_config(recording, path) -> tuple[dict, dict]:
    frame = recording.get(RUN_CONFIG.topic) if RUN_CONFIG.topic in recording else None
    if frame is None or len(frame) == 0:
        if SEED_HISTORY.topic in recording and len(recording[SEED_HISTORY.topic]):
            raise RecordingError(f"{path}: a kamlog seed file, not a run recording")
        if recording.truncated:
            raise RecordingError(
                f"{path}: a recording truncated before its first complete chunk (no {RUN_CONFIG.topic}): nothing to use"
            )
        raise RecordingError(f"{path}: a kamlog recording without {RUN_CONFIG.topic} (not a run recording)")
    row = frame.row(0, named=True)
    return _json(row["config"]), _json(row["object"]) or {}


def _run_status(recording) -> str:
    if recording.damaged:
        return "damaged"
    if recording.truncated:
        return "truncated"
    frame = recording.get(RUN_SUMMARY.topic) if RUN_SUMMARY.topic in recording else None
    return frame["status"][-1] if frame is not None and len(frame) else "truncated"


def chain_of(recording, path) -> np.ndarray:
    """The chain states of a run recording (the state after each iteration), shape (iterations, d)."""
    frame = recording.get(ACCEPTANCE.topic)
    if frame is None or len(frame) == 0:
        raise KamlogError(f"{path}: the recording holds no iterations (no {ACCEPTANCE.topic} messages)")
    return np.asarray(frame["current"].to_list(), dtype=float)


def extract_seed(path: str | os.PathLike, kind: str, *, allow_damaged: bool = False) -> Seed:
    """Extract a seed from a run recording.

    Args:
        path: a kamlog run recording (a truncated one is used up to its last complete chunk).
        kind: ``"chain"`` (the run's chain) or ``"subsample"`` (its z at the last burn-in iteration).
        allow_damaged: use the intact chunks of a damaged recording (refused otherwise).

    Raises:
        KamlogError: not a run recording, no iterations, or no final z (an RW run, a run without
            burn-in, or one stopped before its burn-in ended).
    """
    if kind not in SEED_KINDS:
        raise KamlogError(f"--kind: must be chain or subsample (got {kind!r})")
    path = Path(path)
    with guarded(path, "extract a seed from it"):
        return _extract_seed(path, kind, allow_damaged)


def _extract_seed(path: Path, kind: str, allow_damaged: bool) -> Seed:
    from kamlog.recording import read  # the reader (and polars) load where a file is read: a run only writes

    recording = read(_where(path))
    recording.check_usable("seed-from", allow_damaged=allow_damaged)
    config, obj = _run_config(recording, path)
    object_name = obj.get("name") if obj else config.get("target", "?")
    kernel_width = nu2 = None
    if kind == "chain":
        states = chain_of(recording, path)
        acceptance = recording[PROPOSAL.topic]
        widths = acceptance["kernel_width"].drop_nulls()
        kernel_width = float(widths[-1]) if len(widths) else None
    else:
        if config.get("sampler") != "kameleon":
            raise KamlogError(f"{path}: a {config.get('sampler')} run has no subsample z (only Kameleon runs do)")
        if int(config.get("burn_in", 0)) == 0:
            raise KamlogError(f"{path}: the run has no burn-in, so it has no z from a last burn-in iteration")
        sub = recording.get(SUBSAMPLE.topic)
        final = None if sub is None else sub.filter(sub["kind"] == "final")
        if final is None or len(final) == 0:
            if recording.truncated:
                raise KamlogError(
                    f"{path}: the recording is truncated before its burn-in "
                    f"({config.get('burn_in')} iterations) ended, so it holds no final z"
                )
            raise KamlogError(f"{path}: the run stopped before its burn-in ended, so it has no final z")
        row = final.row(-1, named=True)
        states = np.asarray(row["states"], dtype=float)
        kernel_width, nu2 = row["kernel_width"], row["nu2"]
    return Seed(
        kind=kind,
        states=states,
        source_path=str(path),
        source_run=path.stem,
        source_config=config,
        object=str(object_name),
        sampler=str(config.get("sampler")),
        burn_in=int(config.get("burn_in", 0)),
        iterations=int(config.get("iterations", len(states))),
        kernel_width=kernel_width,
        nu2=nu2,
        status=_run_status(recording),
    )


def write_seed(seed: Seed, out: str | os.PathLike, *, force: bool = False) -> Path:
    """Write a seed file (MCAP with one ``/seed/history`` message). Refuses to overwrite without ``force``."""
    out = Path(out)
    with Writer(out, topics=[SEED_HISTORY.topic], overwrite=force, parents=True) as writer:
        writer.write(SEED_HISTORY.topic, SEED_HISTORY.build(seed))
    return out


def default_seed_path(run: str | os.PathLike, kind: str) -> Path:
    """``<run>_<kind>.seed.mcap`` next to the run recording."""
    run = Path(run)
    return run.with_name(f"{run.stem}_{kind}.seed.mcap")


def seed_from(
    run: str | os.PathLike,
    kind: str,
    out: str | os.PathLike | None = None,
    *,
    force: bool = False,
    allow_damaged: bool = False,
) -> tuple[Seed, Path]:
    """Extract a seed from a run recording and write it (``kamlog seed-from``).

    Args:
        run: the source run recording.
        kind: ``"chain"`` or ``"subsample"``.
        out: the seed file (default :func:`default_seed_path`).
        force: overwrite an existing ``out``.
        allow_damaged: use the intact chunks of a damaged recording.

    Returns:
        ``(seed, path written)``.

    Raises:
        KamlogError: ``out`` breaks :func:`kamlog.outputs.check_output` (the source is an input), or
            :func:`extract_seed` refuses.
    """
    if kind not in SEED_KINDS:
        raise KamlogError(f"--kind: must be chain or subsample (got {kind!r})")
    out = Path(out) if out is not None else default_seed_path(run, kind)
    check_output(out, force=force, inputs=[run], what="source recording", in_place=True)  # before the (slow) extraction
    seed = extract_seed(run, kind, allow_damaged=allow_damaged)
    return seed, write_seed(seed, out, force=force)


def describe_seed(seed: Seed, path: str | os.PathLike) -> str:
    """What ``kamlog seed-from`` prints about a seed it wrote."""
    m, d = seed.states.shape
    lines = [
        f"wrote {path}: {seed.kind} seed, {m} states of dimension {d}",
        f"  source {seed.source_path} (run {seed.source_run}): object {seed.object}, {seed.sampler}, "
        f"burn-in {seed.burn_in}, {seed.iterations} iterations, status {seed.status}",
    ]
    if seed.kind == "subsample":
        width = "?" if seed.kernel_width is None else f"{seed.kernel_width:.4g}"
        nu2 = "?" if seed.nu2 is None else f"{seed.nu2:.4g}"
        lines.append(
            f"  z of the last burn-in iteration; kernel width {width}, nu^2 {nu2}; use it with --burn-in 0 (row [0, z])"
        )
    if seed.status == "damaged":
        lines.append(f"  note: the source recording is damaged; the seed holds the {m} states of its intact chunks")
    if seed.status == "truncated":
        lines.append(f"  note: the source recording is truncated; the seed holds its {m} recorded states")
    return "\n".join(lines)


def require_seed_file(path: str | os.PathLike, config: RunConfig | None = None) -> None:
    """Refuse a ``--seed-file`` that is not a seed file (a run recording goes to ``--prior``), or a subsample
    seed that ``config`` cannot run (a frozen z needs Kameleon and no burn-in).

    Raises:
        KamlogError: the file is missing, not a kamlog recording, a run recording, or a subsample seed for a
            run with burn-in or RW.
    """
    path = Path(path)
    if not _where(path).is_file():
        raise KamlogError(f"--seed-file {path}: no such file")
    from kamlog.recording.reader import scan  # see _extract_seed

    with guarded(path, "read it as a seed file"):
        found = scan(_where(path), {SEED_HISTORY.topic})
    topics = {channel.topic for channel in found.channels.values()}
    if RUN_CONFIG.topic in topics or SEED_HISTORY.topic not in topics:
        raise KamlogError(
            f"--seed-file {path}: a run recording, not a seed file (use --prior {path} for its chain, "
            f"or make a seed file with 'kamlog seed-from')"
        )
    if config is not None and (config.burn_in != 0 or config.sampler != "kameleon"):
        _check_subsample(read_seed(path).kind, config, f"--seed-file {path}")


def _check_subsample(kind: str, config: RunConfig, given: str) -> None:
    """Refuse a subsample seed (a frozen z, row [0, z]) for a run with burn-in or another sampler than Kameleon."""
    if kind == "subsample" and config.burn_in != 0:
        raise KamlogError(
            f"{given}: a subsample seed is a frozen z (row [0, z]); run it with --burn-in 0 (got {config.burn_in})"
        )
    if kind == "subsample" and config.sampler != "kameleon":
        raise KamlogError(f"{given}: a subsample seed needs --sampler kameleon")


def read_seed(path: str | os.PathLike) -> Seed:
    """Read a seed file written by :func:`write_seed`."""
    with guarded(path, "read it as a seed file"):
        return _read_seed(path)


def _read_seed(path: str | os.PathLike) -> Seed:
    from kamlog.recording import read  # see _extract_seed

    recording = read(_where(path))
    recording.check_usable("a seed file")
    frame = recording.get(SEED_HISTORY.topic) if SEED_HISTORY.topic in recording else None
    if frame is None or len(frame) == 0:
        raise RecordingError(f"{path}: not a kamlog seed file (no {SEED_HISTORY.topic} message)")
    row = frame.row(0, named=True)
    return Seed(
        kind=row["kind"],
        states=np.asarray(row["states"], dtype=float),
        source_path=row["source_path"],
        source_run=row["source_run"],
        source_config=_json(row["source_config"]) or {},
        object=row["object"],
        sampler=row["sampler"],
        burn_in=row["burn_in"],
        iterations=row["iterations"],
        kernel_width=row["kernel_width"],
        nu2=row["nu2"],
        status=row["status"],
    )


@dataclass(frozen=True)
class InitialHistory:
    """A run's initial chain history, resolved from ``config.prior``.

    Attributes:
        kind: ``"random"``, ``"chain"`` or ``"subsample"`` (the ``/chain/initial`` kind).
        row_kind: the paper's row label: ``np``, ``p``, ``c`` or ``z`` (``rw`` for an RW run).
        source: ``"random"`` or the prior's path.
        states: (m, d) initial history (for an RW run with a random prior, just the start).
        freeze: z is the whole history, frozen from the first iteration (row [0, z]).
        provenance: what ``/run/config.prior`` records (kind, path, source run, object, warnings).
        kernel_width, nu2: for a subsample seed, the σ and ν² the source run had when z froze. A
            [0, z] run has no burn-in to learn them in, and z, σ and ν² together are the frozen
            proposal the source learned (the paper's "precast covariance operator"), so the run
            uses them (an explicit ``kernel_width`` in the config still wins).
    """

    kind: str
    row_kind: str
    source: str
    states: np.ndarray
    freeze: bool = False
    provenance: dict = field(default_factory=dict)
    kernel_width: float | None = None
    nu2: float | None = None

    @property
    def start(self) -> np.ndarray:
        return self.states[-1]

    def start_index(self, rng: np.random.Generator, mode: str) -> int:
        """The index of the start state: random (``c``, ``np``, ``p`` rows) or the last (``z`` rows)."""
        if mode == "auto":
            mode = "last" if self.kind == "subsample" else "random"
        if mode == "last":
            return len(self.states) - 1
        return int(rng.integers(len(self.states)))


def _warn(message: str) -> None:
    print(f"kamlog: warning: {message}", file=sys.stderr)


def resolve_prior(
    config: RunConfig, *, object_name: str, dim: int, random_history: Callable[[int], np.ndarray]
) -> InitialHistory:
    """Resolve ``config.prior`` into the run's initial history (the kinds: docs/cli.md).

    Args:
        config: the run's config.
        object_name: the object (or analytic target) of this run, to check the prior against.
        dim: the target's dimension.
        random_history: draws n random states (reach-box poses, or a box for analytic targets).

    Raises:
        KamlogError: the prior is missing, not MCAP, not kamlog's, of the wrong dimension, or a
            subsample seed with burn-in > 0.
    """
    if config.prior == "random":
        size = 1 if config.sampler == "rw" else config.initial_history_size
        return InitialHistory(
            kind="random",
            row_kind="rw" if config.sampler == "rw" else "np",
            source="random",
            states=random_history(size),
            provenance={"kind": "random", "size": size},
        )
    path = Path(config.prior)
    if not _where(path).exists():
        raise KamlogError(f"--prior {path}: no such file")
    if _where(path).is_dir():
        raise KamlogError(f"--prior {path}: is a folder, not a recording or seed file")
    from kamlog.recording import read  # see _extract_seed

    with guarded(path, "use it as --prior"):
        recording = read(_where(path))  # RecordingError for non-MCAP or foreign files
        recording.check_usable("--prior")
        warnings: list[str] = []
        seed_kernel_width = seed_nu2 = None
        if SEED_HISTORY.topic in recording and len(recording[SEED_HISTORY.topic]):
            seed = read_seed(path)
            kind, states, source_object = seed.kind, seed.states, seed.object
            seed_kernel_width, seed_nu2 = seed.kernel_width, seed.nu2
            provenance = {
                "kind": f"seed-{seed.kind}",
                "path": str(path),
                "source_run": seed.source_run,
                "source_path": seed.source_path,
                "source_object": seed.object,
                "source_sampler": seed.sampler,
                "source_burn_in": seed.burn_in,
                "source_status": seed.status,
                "source_kernel_width": seed.kernel_width,
                "source_nu2": seed.nu2,
            }
        else:
            source_config, source_obj = _run_config(recording, path)
            states = chain_of(recording, path)
            kind = "chain"
            source_object = source_obj.get("name") if source_obj else source_config.get("target", "?")
            provenance = {
                "kind": "chain",
                "path": str(path),
                "source_run": path.stem,
                "source_object": source_object,
                "source_sampler": source_config.get("sampler"),
                "source_burn_in": source_config.get("burn_in"),
                "source_status": _run_status(recording),
            }
            if recording.truncated:
                warnings.append(f"{path} is truncated; using its {len(states)} recorded iterations")
    if states.ndim != 2 or states.shape[1] != dim or len(states) == 0:
        raise KamlogError(f"--prior {path}: its states have shape {states.shape}, this run needs (m, {dim})")
    _check_subsample(kind, config, f"--prior {path}")
    if source_object != object_name and provenance["kind"] == "chain":  # a seed file is made to move objects
        warnings.append(f"prior {path} was recorded on {source_object!r}, this run samples {object_name!r}")
    for w in warnings:
        _warn(w)
    provenance["warnings"] = warnings
    if kind == "subsample":
        row_kind = "z"
    elif source_object != object_name:
        row_kind = "c"
    else:
        row_kind = "p"
    return InitialHistory(
        kind=kind,
        row_kind=row_kind,
        source=str(path),
        states=states,
        freeze=kind == "subsample",
        provenance=provenance,
        kernel_width=seed_kernel_width,
        nu2=seed_nu2,
    )

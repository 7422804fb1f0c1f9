"""kamlog's channels: each one's topic, schema file and payload builder, in one place.

The runner writes through these builders, and the readers (replay, stats, seeds, the views) name
topics through these constants, so a channel is renamed or added here and nowhere else. The JSON
Schemas in ``schemas/`` stay the source of each payload's shape; a channel names its file, and a
test checks that the file's ``x-kamlog-topic`` is the channel's topic. The Foxglove export's own
topics (Foxglove's schemas, built in :mod:`kamlog.views.foxglove_view`) are listed at the end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, Generic, ParamSpec

import numpy as np

if TYPE_CHECKING:
    from kamlog.config import RunConfig
    from kamlog.evaluation import Evaluation
    from kamlog.sampler.chain import Info
    from kamlog.sim.objects import ObjectModel

P = ParamSpec("P")
Payload = dict[str, Any]
Message = tuple[str, Payload]
# kamlog.seeds' InitialHistory and Seed, by name only: seeds reads its topics from this module.
InitialHistory = Any
Seed = Any


@dataclass(frozen=True)
class Channel(Generic[P]):
    """One MCAP channel of a kamlog recording.

    Attributes:
        topic: the MCAP topic.
        schema_file: its JSON Schema, a file name in ``schemas/``.
        build: makes one message's payload (a dict the recording's encoder writes as JSON).
    """

    topic: str
    schema_file: str
    build: Callable[P, Payload]

    def schema(self) -> dict[str, Any]:
        """The channel's JSON Schema (a copy)."""
        from kamlog.recording import load_schemas

        return load_schemas()[self.topic]

    @property
    def namespace(self) -> str:
        """The topic's first level (``/sampler`` of ``/sampler/proposal``): a Rerun query over a group."""
        return "/" + self.topic.split("/")[1]

    def path(self, *parts: str) -> str:
        """A name under this channel's topic: a Rerun entity that mirrors it (``/sim/evaluation/hand``)."""
        return "/".join((self.topic, *parts))


# Builders, one per channel -------------------------------------------------------------------------


def _run_config(config: RunConfig, obj: ObjectModel | None, prior: InitialHistory) -> Payload:
    from kamlog import __version__

    return {
        "kamlog_version": __version__,
        "config": config.to_dict(),
        "seed_entropy": str(config.rng_seed),
        "object": None if obj is None else {"name": obj.name, "source": obj.source, "mesh_sha256": obj.mesh_sha256},
        "prior": prior.provenance,
        "started_at": datetime.now(UTC).isoformat(),
    }


def run_metadata(config: RunConfig) -> dict[str, dict[str, str]]:
    """The MCAP metadata records of a run: its config as strings, kamlog's version and the seed."""
    from kamlog import __version__

    return {
        "kamlog.config": {k: "" if v is None else str(v) for k, v in config.to_dict().items()},
        "kamlog.run": {"kamlog_version": __version__, "seed_entropy": str(config.rng_seed)},
    }


def _object_model(obj: ObjectModel) -> Payload:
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


def _chain_initial(prior: InitialHistory, start_index: int | None, start: np.ndarray) -> Payload:
    return {
        "kind": prior.kind,
        "source": prior.source,
        "states": prior.states,
        "start_index": start_index,
        "start": np.asarray(start, float),
    }


def _proposal(info: Info) -> Payload:
    pose = info.evaluation.pose
    return {
        "iteration": info.iteration,
        "phase": info.phase,
        "current": info.current,
        "proposed": info.proposed,
        "proposed_pose": None if pose is None else list(pose),
        "log_q_forward": info.log_q_forward,
        "log_q_backward": info.log_q_backward,
        "kernel_width": info.kernel_width,
        "nu2": info.nu2,
        "move": info.move,
    }


def _evaluation(j: int, ev: Evaluation, seconds: float) -> Payload:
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


def _contacts(j: int, ev: Evaluation) -> Payload:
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


def _acceptance(info: Info) -> Payload:
    return {
        "iteration": info.iteration,
        "log_alpha": info.log_alpha,
        "u": info.u,
        "accepted": bool(info.accepted),
        "current": info.position,
        "log_density": info.log_density,
    }


def _temperature(info: Info) -> Payload:
    return {"iteration": info.iteration, "temperature": info.temperature}


def _subsample(info: Info, kind: str) -> Payload:
    """``kind="indices"``: the rows drawn as z this burn-in iteration; ``"final"``: z's states as it freezes."""
    final = kind == "final"
    return {
        "iteration": info.iteration,
        "kind": kind,
        "indices": None if final else np.asarray(info.subsample_indices, np.int64),
        "states": np.asarray(info.subsample_states, float) if final else None,
        "kernel_width": info.kernel_width,
        "nu2": info.nu2,
    }


def _run_summary(status: str, counts: dict[str, Any], wall_seconds: float, error: str | None) -> Payload:
    return {"status": status, **counts, "wall_seconds": wall_seconds, "error": error}


def _seed_history(seed: Seed) -> Payload:
    return {
        "kind": seed.kind,
        "states": np.asarray(seed.states, float),
        "source_path": seed.source_path,
        "source_run": seed.source_run,
        "source_config": seed.source_config,
        "object": seed.object,
        "sampler": seed.sampler,
        "burn_in": int(seed.burn_in),
        "iterations": int(seed.iterations),
        "kernel_width": seed.kernel_width,
        "nu2": seed.nu2,
        "status": seed.status,
    }


# The channels --------------------------------------------------------------------------------------

RUN_CONFIG = Channel("/run/config", "run_config.json", _run_config)
"""Once, first: the resolved config, the seed, the object's identity and the prior's provenance."""
OBJECT_MODEL = Channel("/object/model", "object_model.json", _object_model)
"""Once, for grasp targets: the object's mesh, rims, mass and reach box."""
CHAIN_INITIAL = Channel("/chain/initial", "chain_initial.json", _chain_initial)
"""Once: the initial history and the start state."""
PROPOSAL = Channel("/sampler/proposal", "sampler_proposal.json", _proposal)
"""Every iteration: x, x*, the pose evaluated, log q both ways, σ, ν² and the move."""
EVALUATION = Channel("/sim/evaluation", "sim_evaluation.json", _evaluation)
"""Every iteration: the target's evaluation of x* (feasibility, ε, hold and lift outcomes)."""
CONTACTS = Channel("/sim/contacts", "sim_contacts.json", _contacts)
"""Every simulated evaluation: the hand's contacts."""
ACCEPTANCE = Channel("/sampler/acceptance", "sampler_acceptance.json", _acceptance)
"""Every iteration: log α, u, the decision and the state after the step (the chain)."""
TEMPERATURE = Channel("/sampler/temperature", "sampler_temperature.json", _temperature)
"""Every iteration: T_j."""
SUBSAMPLE = Channel("/sampler/subsample", "sampler_subsample.json", _subsample)
"""Burn-in iterations (the indices drawn as z) and the iteration where z freezes (its states)."""
RUN_SUMMARY = Channel("/run/summary", "run_summary.json", _run_summary)
"""Once, last (also after a signal or an error): status, counts and wall time."""
SEED_HISTORY = Channel("/seed/history", "seed_history.json", _seed_history)
"""The one message of a seed file (``kamlog seed-from``): states and their provenance."""

ALL: tuple[Channel, ...] = tuple(
    sorted(
        (
            RUN_CONFIG,
            OBJECT_MODEL,
            CHAIN_INITIAL,
            PROPOSAL,
            EVALUATION,
            CONTACTS,
            ACCEPTANCE,
            TEMPERATURE,
            SUBSAMPLE,
            RUN_SUMMARY,
            SEED_HISTORY,
        ),
        key=lambda channel: channel.schema_file,  # the order the schemas load in (channel ids in a file)
    )
)
"""Every channel of kamlog's recordings, in schema-file order."""
RUN_TOPICS: tuple[str, ...] = tuple(channel.topic for channel in ALL if channel is not SEED_HISTORY)
"""The channels a run registers (a seed file has only :data:`SEED_HISTORY`)."""
STATIC_TOPICS: tuple[str, ...] = (RUN_CONFIG.topic, OBJECT_MODEL.topic, CHAIN_INITIAL.topic)
"""The messages a run writes once, before its first iteration."""


def iteration_messages(info: Info, seconds: float) -> list[Message]:
    """One iteration's messages, in the order they are recorded.

    Args:
        info: the chain's record of the iteration.
        seconds: the wall time of the step (``/sim/evaluation.eval_seconds``).
    """
    j, ev = info.iteration, info.evaluation
    messages = [(PROPOSAL.topic, PROPOSAL.build(info)), (EVALUATION.topic, EVALUATION.build(j, ev, seconds))]
    if ev.simulated:
        messages.append((CONTACTS.topic, CONTACTS.build(j, ev)))
    messages.append((ACCEPTANCE.topic, ACCEPTANCE.build(info)))
    messages.append((TEMPERATURE.topic, TEMPERATURE.build(info)))
    if info.subsample_indices is not None:
        messages.append((SUBSAMPLE.topic, SUBSAMPLE.build(info, "indices")))
    if info.subsample_frozen_now:
        messages.append((SUBSAMPLE.topic, SUBSAMPLE.build(info, "final")))
    return messages


# The Foxglove export's own channels (Foxglove's message types) ----------------------------------

SCENE_OBJECT = "/scene/object"
SCENE_HAND = "/scene/hand"
SCENE_PROPOSALS = "/scene/proposals"
SCENE_CHAIN = "/scene/chain"
SCENE_CONTACTS = "/scene/contacts"
TRANSFORMS = "/tf"
POSES_PROPOSAL = "/poses/proposal"
POSES_CHAIN = "/poses/chain"
POSES_SUBSAMPLE = "/poses/subsample"
SERIES = "/series"
FOXGLOVE_TOPICS = (
    SCENE_OBJECT,
    SCENE_HAND,
    SCENE_PROPOSALS,
    SCENE_CHAIN,
    SCENE_CONTACTS,
    TRANSFORMS,
    POSES_PROPOSAL,
    POSES_CHAIN,
    POSES_SUBSAMPLE,
    SERIES,
)
"""Topics of a ``replay --to foxglove`` export and the live Foxglove view besides the recording's."""

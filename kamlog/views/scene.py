"""What a view of a run draws, described once as arrays; every viewer adapter turns them into its own messages.

:func:`scene_from_recording` maps a :class:`~kamlog.recording.Recording` to a :class:`RunScene` (drawn once:
object mesh, rim points, palm box, camera, run text) and one :class:`IterationBatch` (one row per iteration:
proposal by outcome, chain segments and state, the hand and its fingers at the evaluated pose, the proposed
hand where an approach moved it, contacts and force arrows, the series). :class:`SceneBuilder` builds the same
batches from the messages a live run hands its recorder, keeping running counts, so a live view's batches
concatenate to the replay's one. Invariant: all scales are fixed (``kamlog.views.style``), never relative to
the run. The scene in detail: docs/views.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kamlog import channels
from kamlog.evaluation import MIN_GWS
from kamlog.views.hand import HandModel, palm_transforms
from kamlog.views.style import (
    ACCEPTED_COLOUR,
    DIVERGED_COLOUR,
    FEASIBLE_RADIUS,
    FINGER_COLOUR,
    FINGER_COLOURS,
    FINGER_FEASIBLE_COLOUR,
    FORCE_ARROW_M_PER_N,
    FORCE_ARROW_RANGE,
    INFEASIBLE_COLOUR,
    PROPOSAL_RADIUS,
    epsilon_colours,
)

TIMELINE = "iteration"
RECENT_ITERATIONS = 200
"""The 3D views show the proposals and chain moves of this many recent iterations by default."""

# --------------------------------------------------------------------------------------------------
# Arrays from payloads
# --------------------------------------------------------------------------------------------------


def matrix(rows: Sequence, width: int | None = None) -> np.ndarray:
    """Rows of equal-length sequences as a float (n, width) array; None and short rows → NaN."""
    rows = list(rows)
    lengths = [0 if r is None else len(r) for r in rows]
    width = width or max(lengths, default=0)
    full = [i for i, k in enumerate(lengths) if k >= width]
    if len(full) == len(rows) and all(k == width for k in lengths):  # the common case, at C speed
        return np.array(rows, float).reshape(len(rows), width)
    out = np.full((len(rows), width), np.nan)
    if full and width:
        out[full] = np.array([np.asarray(rows[i], float).ravel()[:width] for i in full])
    for i, k in enumerate(lengths):
        if 0 < k < width:
            out[i, :k] = np.asarray(rows[i], float).ravel()
    return out


def xyz(states: np.ndarray) -> np.ndarray:
    """The first three coordinates of states (zero-padded for targets of dimension < 3)."""
    out = np.zeros((len(states), 3))
    k = min(3, states.shape[1]) if states.ndim == 2 else 0
    out[:, :k] = states[:, :k]
    return out


def _float(values: Iterable, missing: float) -> np.ndarray:
    return np.array([missing if v is None else float(v) for v in values], float)


COLUMNS = (
    "iteration",
    "current",
    "proposed",
    "proposed_pose",
    "feasible",
    "reason",
    "epsilon",
    "proposal_log_density",
    "joint_angles",
    "executed_pose",
    "accepted",
    "state",
    "log_density",
    "temperature",
)
"""The per-iteration fields a batch is built from (proposal, evaluation, acceptance, temperature)."""


def columns_from_messages(iterations: Iterable[Sequence[tuple[str, Mapping[str, Any]]]]):
    """The per-iteration columns, contacts and frozen-z events of iterations as the run hands them over.

    Args:
        iterations: for each iteration, its ``(topic, payload)`` messages (one ``write_many`` call).

    Returns:
        ``(columns, contacts, finals)`` as :meth:`SceneBuilder.batch` takes them.
    """
    columns: dict[str, list] = {name: [] for name in COLUMNS}
    contacts: dict[int, list] = {}
    finals: list[Mapping[str, Any]] = []
    append = {name: column.append for name, column in columns.items()}
    for messages in iterations:
        by_topic = dict(messages)
        proposal = by_topic.get(channels.PROPOSAL.topic)
        if proposal is None:
            continue
        if channels.SUBSAMPLE.topic in by_topic:  # indices and the freeze may share an iteration
            finals += [
                payload
                for topic, payload in messages
                if topic == channels.SUBSAMPLE.topic and payload.get("kind") == "final"
            ]
        evaluation = by_topic.get(channels.EVALUATION.topic, {})
        acceptance = by_topic.get(channels.ACCEPTANCE.topic, {})
        j = int(proposal["iteration"])
        append["iteration"](j)
        append["current"](proposal.get("current"))
        append["proposed"](proposal.get("proposed"))
        append["proposed_pose"](proposal.get("proposed_pose"))
        append["feasible"](evaluation.get("feasible"))
        append["reason"](evaluation.get("reason"))
        append["epsilon"](evaluation.get("epsilon"))
        append["joint_angles"](evaluation.get("joint_angles"))
        append["executed_pose"](evaluation.get("executed_pose"))
        append["proposal_log_density"](evaluation.get("log_density"))
        append["accepted"](acceptance.get("accepted"))
        append["state"](acceptance.get("current"))
        append["log_density"](acceptance.get("log_density"))
        append["temperature"](by_topic.get(channels.TEMPERATURE.topic, {}).get("temperature"))
        if channels.CONTACTS.topic in by_topic:
            contacts[j] = by_topic[channels.CONTACTS.topic].get("contacts") or []
    return columns, contacts, finals


def columns_from_recording(recording) -> tuple[dict[str, list], dict[int, list], list[dict]]:
    """The same columns for a whole recording read with :func:`kamlog.recording.read`."""
    import polars as pl

    proposal = recording[channels.PROPOSAL.topic].select("iteration", "current", "proposed", "proposed_pose")
    table = recording[channels.EVALUATION.topic]
    if "executed_pose" not in table.columns:  # recorded before the approach stage: executed at the proposal
        table = table.with_columns(pl.lit(None).alias("executed_pose"))
    evaluation = table.select(
        "executed_pose",
        "iteration",
        "feasible",
        "reason",
        "epsilon",
        pl.col("log_density").alias("proposal_log_density"),
        "joint_angles",
    )
    acceptance = recording[channels.ACCEPTANCE.topic].select(
        "iteration", "accepted", pl.col("current").alias("state"), "log_density"
    )
    temperature = recording[channels.TEMPERATURE.topic].select("iteration", "temperature")
    frame = proposal.join(evaluation, on="iteration", how="left")
    frame = (
        frame.join(acceptance, on="iteration", how="left")
        .join(temperature, on="iteration", how="left")
        .sort("iteration")
    )
    columns = {name: frame[name].to_list() for name in COLUMNS}
    contacts: dict[int, list] = {}
    if channels.CONTACTS.topic in recording and not recording[channels.CONTACTS.topic].is_empty():
        table = recording[channels.CONTACTS.topic]
        contacts = dict(zip(table["iteration"].to_list(), table["contacts"].to_list(), strict=False))
    finals: list[dict] = []
    if channels.SUBSAMPLE.topic in recording and not recording[channels.SUBSAMPLE.topic].is_empty():
        finals = recording[channels.SUBSAMPLE.topic].filter(pl.col("kind") == "final").to_dicts()
    return columns, contacts, finals


# --------------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------------


@dataclass
class RunScene:
    """What is drawn once.

    Attributes:
        grasp: a grasp run (object and hand) rather than an analytic target.
        name: the run's name (the recording's stem).
        text: a Markdown description of the run (object, sampler, prior, annealing, seed, config).
        config, summary: the ``/run/config`` and (when known) ``/run/summary`` payloads as recorded.
        vertices, faces, normals: the object mesh (object frame, m); None for analytic runs.
        rim_points: (k, 3) rim points.
        hand: the :class:`HandModel` (None for analytic runs).
        look_target, eye_position: a camera framing the object and a hand around it (grasp runs).
        scale: multiplier of the sizes (1 for grasp runs; the states' spread for analytic ones).
        log_density_bounds: the range log π can take in a grasp run, known before the run (for a live
            view's axis; see :func:`grasp_log_density_bounds`); None for analytic runs.
    """

    grasp: bool
    name: str
    text: str
    config: dict
    summary: dict | None = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    normals: np.ndarray | None = None
    rim_points: np.ndarray | None = None
    hand: HandModel | None = None
    look_target: np.ndarray | None = None
    eye_position: np.ndarray | None = None
    scale: float = 1.0
    log_density_bounds: tuple[float, float] | None = None


def _parse(value) -> dict:
    return json.loads(value) if isinstance(value, str) else dict(value or {})


def describe(name: str, config_payload: Mapping[str, Any], status: str) -> str:
    """A Markdown description of a run from its ``/run/config`` payload."""
    config, obj, prior = (_parse(config_payload.get(k)) for k in ("config", "object", "prior"))
    source = f" from {prior.get('source_run')} ({prior.get('source_object')})" if prior.get("source_run") else ""
    lines = [
        f"# {name}",
        "",
        f"- status: **{status}**",
        f"- object: **{obj.get('name', config.get('target'))}** (target {config.get('target')})",
        f"- sampler: {config.get('sampler')}, burn-in {config.get('burn_in')}, {config.get('iterations')} iterations",
        f"- prior: {prior.get('kind', 'random')}{source}",
        f"- annealing: {config.get('annealing')}, T0 {config.get('t0')}, TN {config.get('tn')}",
        f"- seed: {config.get('rng_seed')}",
        "",
        "```json",
        json.dumps(config, indent=2),
        "```",
    ]
    return "\n".join(lines)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (so the mesh is shaded smoothly)."""
    normals = np.zeros_like(vertices, dtype=np.float64)
    if len(faces):
        tri = vertices[faces].astype(np.float64)
        face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        for k in range(3):
            np.add.at(normals, faces[:, k], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(length > 0, length, 1.0)).astype(np.float32)


def run_scene(
    name: str,
    config_payload: Mapping[str, Any],
    model: Mapping[str, Any] | None,
    *,
    status: str = "running",
    summary: Mapping[str, Any] | None = None,
    hand: bool = True,
    initial_states: np.ndarray | None = None,
) -> RunScene:
    """The static scene of a run from its ``/run/config`` and ``/object/model`` payloads.

    Args:
        name: the run's name.
        config_payload: the ``/run/config`` payload.
        model: the ``/object/model`` payload (None for analytic targets).
        status: the run's status, for the description.
        summary: the ``/run/summary`` payload, when the run has ended.
        hand: load the SDH model for drawing the hand (grasp runs).
        initial_states: an analytic run's initial history, to size points by its spread.
    """
    config = _parse(config_payload.get("config"))
    grasp = config.get("target", "grasp") == "grasp"
    scene = RunScene(
        grasp=grasp,
        name=name,
        text=describe(name, config_payload, status),
        config=dict(config_payload),
        summary=None if summary is None else dict(summary),
    )
    if grasp and model:
        vertices = np.asarray(model["vertices"], np.float32).reshape(-1, 3)
        faces = np.asarray(model["faces"], np.uint32).reshape(-1, 3)
        scene.vertices, scene.faces, scene.normals = vertices, faces, vertex_normals(vertices, faces)
        scene.rim_points = np.asarray(model["rim_points"], np.float32).reshape(-1, 3)
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        centre = (low + high) / 2
        # The object plus the hand's length (palm and fingers, ~0.25 m) around it, seen from above the
        # -y side at 35°: that frame holds the object, the hand at a grasp and the near proposals.
        reach = float(np.linalg.norm(high - low)) / 2 + 0.2
        direction = np.array([0.55, -0.75, 0.65])
        scene.look_target = centre.astype(float)
        if "reach_box" in model:
            box = model["reach_box"]
            scene.log_density_bounds = grasp_log_density_bounds(np.asarray(box["low"]), np.asarray(box["high"]))
        scene.eye_position = centre + direction / np.linalg.norm(direction) * 1.5 * reach
    if grasp and hand:
        try:
            scene.hand = HandModel(config.get("preshape", "centric"))
        except ImportError:  # pragma: no cover - mujoco is a dependency; the scene module may be missing
            scene.hand = None
    if not grasp and initial_states is not None and len(initial_states) > 1:
        scene.scale = max(float(np.nanmax(np.ptp(xyz(np.asarray(initial_states, float)), axis=0))), 1e-9)
    return scene


def scene_from_recording(recording) -> tuple[RunScene, IterationBatch]:
    """The whole scene of a recording: its static part and one batch of all its iterations."""
    from pathlib import Path

    from kamlog.errors import KamlogError

    frame = recording.get(channels.RUN_CONFIG.topic) if channels.RUN_CONFIG.topic in recording else None
    if frame is None or frame.is_empty():
        if channels.SEED_HISTORY.topic in recording:
            raise KamlogError(f"{recording.path}: a kamlog seed file, not a run recording")
        if recording.truncated:
            raise KamlogError(
                f"{recording.path}: a recording truncated before its first complete chunk "
                f"(no {channels.RUN_CONFIG.topic}): nothing to replay"
            )
        raise KamlogError(
            f"{recording.path}: a kamlog recording without {channels.RUN_CONFIG.topic} (not a run recording)"
        )
    if channels.PROPOSAL.topic not in recording or recording[channels.PROPOSAL.topic].is_empty():
        raise KamlogError(
            f"{recording.path}: the recording holds no iterations (no {channels.PROPOSAL.topic} messages)"
        )
    config_payload = frame.row(0, named=True)
    summary_frame = recording.get(channels.RUN_SUMMARY.topic)
    summary = None if summary_frame is None or summary_frame.is_empty() else summary_frame.row(-1, named=True)
    status = "truncated" if recording.truncated or summary is None else summary["status"]
    model_frame = recording.get(channels.OBJECT_MODEL.topic)
    model = None if model_frame is None or model_frame.is_empty() else model_frame.row(0, named=True)
    initial = recording.get(channels.CHAIN_INITIAL.topic)
    states = None
    if initial is not None and not initial.is_empty() and initial["states"][0] is not None:
        states = np.asarray(initial["states"][0].to_list(), float)
    name = Path(str(recording.path)).stem if recording.path else "run"
    scene = run_scene(name, config_payload, model, status=status, summary=summary, initial_states=states)
    columns, contacts, finals = columns_from_recording(recording)
    return scene, SceneBuilder(scene).batch(columns, contacts, finals)


@dataclass
class FrozenZ:
    """The subsample z at its freeze: iteration, its states' positions, and a one-line description."""

    iteration: int
    positions: np.ndarray
    text: str


@dataclass
class IterationBatch:
    """One row per iteration of a run of consecutive iterations (see docs/views.md).

    Per iteration (n rows): ``iterations``; proposal ``positions`` (n, 3), ``poses`` (n, 7, NaN where
    the proposal was no pose), ``feasible``, ``diverged``, ``epsilon``, ``colours`` (n, 4 RGBA) and
    ``radii``; ``accepted`` and ``states`` (n, 3: the chain's state after the iteration); ``series``
    ``{name: (n,)}`` (−inf as NaN); the hand's ``palm_translation`` (n, 3), ``palm_quaternion``
    (n, 4, xyzw), ``hand_visible`` and ``fingers`` (n, 3, 4, 3, palm frame), ``finger_colours``
    (n, 4), all at the executed pose; ``moved`` (n,: the approach moved the hand),
    ``proposed_palm_translation`` and ``proposed_palm_quaternion`` (n, 3 and n, 4: the palm at the
    proposal) and ``approach_strips`` (k, 2, 3: proposed → executed grasp frame, one per moved row).
    Per accepted move: ``segments`` (k, 2, 3). Per contact (m rows, grouped by iteration
    with ``contact_counts`` (n,)): ``contact_positions``, ``contact_normals``, ``contact_forces``,
    ``contact_vectors`` (the drawn arrows), ``contact_colours``, ``contact_fingers``. Then ``frozen``:
    the z freezes inside the batch.
    """

    iterations: np.ndarray
    positions: np.ndarray
    poses: np.ndarray
    feasible: np.ndarray
    diverged: np.ndarray
    epsilon: np.ndarray
    colours: np.ndarray
    radii: np.ndarray
    accepted: np.ndarray
    before: np.ndarray
    states: np.ndarray
    state_poses: np.ndarray
    series: dict[str, np.ndarray]
    palm_translation: np.ndarray | None = None
    palm_quaternion: np.ndarray | None = None
    hand_visible: np.ndarray | None = None
    moved: np.ndarray | None = None
    proposed_palm_translation: np.ndarray | None = None
    proposed_palm_quaternion: np.ndarray | None = None
    approach_strips: np.ndarray | None = None
    fingers: np.ndarray | None = None
    finger_colours: np.ndarray | None = None
    contact_counts: np.ndarray | None = None
    contact_positions: np.ndarray | None = None
    contact_normals: np.ndarray | None = None
    contact_forces: np.ndarray | None = None
    contact_vectors: np.ndarray | None = None
    contact_colours: np.ndarray | None = None
    contact_fingers: list[str] = field(default_factory=list)
    frozen: list[FrozenZ] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.iterations)

    @property
    def segments(self) -> np.ndarray:
        """(k, 2, 3): previous state → new state for each accepted move."""
        return np.stack([self.before[self.accepted], self.states[self.accepted]], axis=1)


class SceneBuilder:
    """Builds :class:`IterationBatch` es for a run, keeping the running counts across batches."""

    def __init__(self, scene: RunScene) -> None:
        self.scene = scene
        self.done = 0
        self.accepted = 0
        self.feasible = 0

    def batch(
        self,
        columns: Mapping[str, Sequence],
        contacts: Mapping[int, list] | None = None,
        finals: Sequence[Mapping[str, Any]] = (),
    ) -> IterationBatch:
        """One batch from per-iteration columns (:data:`COLUMNS`), contacts by iteration and frozen-z payloads."""
        grasp, scale = self.scene.grasp, self.scene.scale
        iterations = np.asarray(columns["iteration"], np.int64)
        n = len(iterations)
        proposed = matrix(columns["proposed"])
        poses = matrix(columns["proposed_pose"], 7) if grasp else np.full((n, 7), np.nan)
        positions = xyz(proposed) if proposed.size else np.zeros((n, 3))
        valid = np.isfinite(poses).all(axis=1)
        positions[valid] = poses[valid, :3]
        positions = np.nan_to_num(positions)
        reason = list(columns["reason"])
        feasible = np.array(
            [bool(f) and r != "analytic" for f, r in zip(columns["feasible"], reason, strict=False)], bool
        )
        epsilon = _float(columns["epsilon"], 0.0)
        proposal_log_density = _float(columns["proposal_log_density"], -math.inf)
        accepted = np.array([bool(a) for a in columns["accepted"]], bool)
        diverged = np.isneginf(proposal_log_density) & ~feasible

        colours = np.tile(np.array(INFEASIBLE_COLOUR, np.uint8), (n, 1))
        radii = np.full(n, PROPOSAL_RADIUS * scale)
        if grasp:
            colours[diverged] = DIVERGED_COLOUR
            colours[feasible, :3] = epsilon_colours(epsilon[feasible])
            colours[feasible, 3] = 255
            radii[feasible] = FEASIBLE_RADIUS
        else:
            colours[accepted] = ACCEPTED_COLOUR

        current = matrix(columns["current"])
        state = matrix(columns["state"])
        before = np.nan_to_num(xyz(current)) if current.size else np.zeros((n, 3))
        after = np.nan_to_num(xyz(state)) if state.size else np.zeros((n, 3))
        chain_log_density = _float(columns["log_density"], -math.inf)
        accepted_total = self.accepted + np.cumsum(accepted)
        done = self.done + np.arange(1, n + 1)
        feasible_total = self.feasible + np.cumsum(feasible)
        series = {
            "temperature": _float(columns["temperature"], math.nan),
            "chain_log_density": np.where(np.isfinite(chain_log_density), chain_log_density, np.nan),
            "proposal_log_density": np.where(np.isfinite(proposal_log_density), proposal_log_density, np.nan),
            "acceptance_rate": accepted_total / done,
        }
        if grasp:
            series["feasible_count"] = feasible_total.astype(float)
        out = IterationBatch(
            iterations=iterations,
            positions=positions,
            poses=poses,
            feasible=feasible,
            diverged=diverged,
            epsilon=epsilon,
            colours=colours,
            radii=radii,
            accepted=accepted,
            before=before,
            states=after,
            state_poses=state if grasp else np.full((n, 7), np.nan),
            series=series,
        )
        if grasp and self.scene.hand is not None:
            self._hand(out, columns)
        if grasp:
            self._contacts(out, contacts or {})
        for row in finals:
            states = row.get("states")
            z = np.asarray(states if states is not None else [], float)
            z = z.reshape(len(z), -1) if z.size else np.zeros((0, 3))
            text = (
                f"z frozen at iteration {row['iteration']}: {len(z)} states, kernel width "
                f"{row['kernel_width']:.4g}, ν² {row['nu2']:.4g}"
            )
            out.frozen.append(FrozenZ(int(row["iteration"]), xyz(z), text))
        self.done += n
        self.accepted += int(accepted.sum())
        self.feasible += int(feasible.sum())
        return out

    def _hand(self, out: IterationBatch, columns: Mapping[str, Sequence]) -> None:
        hand = self.scene.hand
        assert hand is not None  # batch() calls _hand only when the scene has a hand
        valid = np.isfinite(out.poses).all(axis=1)
        safe = np.where(valid[:, None], out.poses, [0, 0, 0, 1, 0, 0, 0])
        executed = matrix(columns.get("executed_pose", [None] * len(out)), 7)
        known = valid & np.isfinite(executed).all(axis=1)
        moved = known & (np.abs(executed - safe).max(axis=1) > 1e-9)
        at = np.where(moved[:, None], executed, safe)  # the hand, its fingers and contacts: where executed
        out.palm_translation, out.palm_quaternion = palm_transforms(at, hand.grasp_offset)
        out.proposed_palm_translation, out.proposed_palm_quaternion = palm_transforms(safe, hand.grasp_offset)
        out.moved = moved
        out.approach_strips = np.stack([safe[moved, :3], executed[moved, :3]], axis=1).reshape(-1, 2, 3)
        out.hand_visible = valid
        angles = matrix(columns["joint_angles"], 8)
        angles[~np.isfinite(angles).all(axis=1)] = hand.open_angles
        out.fingers = hand.finger_points(angles)
        out.finger_colours = np.where(out.feasible[:, None], FINGER_FEASIBLE_COLOUR, FINGER_COLOUR).astype(np.uint8)

    @staticmethod
    def _contacts(out: IterationBatch, contacts: Mapping[int, list]) -> None:
        counts = np.zeros(len(out), np.int64)
        positions, normals, forces, fingers = [], [], [], []
        for i, j in enumerate(out.iterations.tolist()):
            for c in contacts.get(j) or ():
                positions.append(c["position"])
                normals.append(c["normal"])
                forces.append(c["normal_force"])
                fingers.append(c["finger"])
                counts[i] += 1
        out.contact_counts = counts
        out.contact_positions = np.asarray(positions, float).reshape(-1, 3)
        out.contact_normals = np.asarray(normals, float).reshape(-1, 3)
        out.contact_forces = np.asarray(forces, float)
        length = np.clip(out.contact_forces * FORCE_ARROW_M_PER_N, *FORCE_ARROW_RANGE)
        out.contact_vectors = out.contact_normals * length[:, None]
        out.contact_colours = np.array([FINGER_COLOURS.get(f, (200, 200, 200)) for f in fingers], np.uint8).reshape(
            -1, 3
        )
        out.contact_fingers = fingers


def grasp_log_density_bounds(low: np.ndarray, high: np.ndarray) -> tuple[float, float]:
    """The log π axis of a grasp run, from the paper's bounds alone (a live view knows no quantile).

    A feasible grasp has π = ε with min_GWS ≤ ε, and ε of unit contact forces stays below 1; an
    infeasible one inside the reach box has μ' = min_GWS / (1 + d·(π − θ)) with d at most the box's
    diagonal, so μ' ≥ min_GWS / (1 + diagonal·π). Outside the box π = 0 (not drawn). The chain's radial
    factor on ‖q‖ lowers a value by a fraction of a nat near ‖q‖ = 1; the margin covers it.
    """
    diagonal = float(np.linalg.norm(np.asarray(high, float) - np.asarray(low, float)))
    return math.log(MIN_GWS / (1.0 + diagonal * math.pi)) - 0.5, 0.25


def log_density_range(series: Mapping[str, np.ndarray], quantile: float = 0.02) -> tuple[float, float] | None:
    """A log π axis for a whole run: from the ``quantile`` of the chain's and proposals' finite values to the top.

    The chain starts far from the object, where log π is tens of nats lower; scaled to those values
    the curves of the run's remainder are flat lines.
    """
    values = np.concatenate([series["chain_log_density"], series["proposal_log_density"]])
    values = values[np.isfinite(values)]
    if not len(values):
        return None
    low, high = float(np.quantile(values, quantile)), float(values.max())
    margin = max(0.05 * (high - low), 0.1)
    return low - margin, high + margin

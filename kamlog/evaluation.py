"""What one evaluation of the target returns, shared by the simulator, analytic targets and the recorder.

The sampler only reads ``Evaluation.log_density``; the recorder writes the rest to ``/sim/evaluation``
and ``/sim/contacts`` (see ``schemas/``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

REASONS = (
    "invalid_pose",
    "outside_reach_box",
    "out_of_reach",
    "collision",
    "no_contact",
    "non_fingertip_contact",
    "too_few_fingers",
    "low_quality",
    "dropped",
    "slipped",
    "diverged",
    "feasible",
    "analytic",
)
"""Every ``Evaluation.reason``, in the order the simulator's checks reach them (:mod:`kamlog.sim.grasp`)."""

MIN_GWS = 0.01
"""The paper's min_GWS: the least ε of a feasible grasp, and the largest value of the rim heuristic μ'."""


@dataclass(frozen=True, slots=True)
class Contact:
    """One hand–object contact after closing.

    Attributes:
        finger: ``"thumb"``, ``"finger_1"`` or ``"finger_2"`` (``"palm"`` for the palm).
        link: ``"knuckle"``, ``"proximal"``, ``"distal"`` or ``"palm"``.
        position: contact point in the object frame (m), shape (3,).
        normal: unit normal in the object frame pointing from the hand into the object, shape (3,).
        normal_force: normal force (N).
        friction_force: magnitude of the tangential force (N).
        depth: penetration depth (m, ≥ 0 when penetrating).
    """

    finger: str
    link: str
    position: tuple[float, float, float]
    normal: tuple[float, float, float]
    normal_force: float
    friction_force: float
    depth: float


@dataclass(frozen=True, slots=True)
class Evaluation:
    """The outcome of scoring one chain state.

    Attributes:
        log_density: log π(x) as the sampler sees it (−inf allowed).
        feasible: whether the grasp is feasible (analytic targets: always True).
        reason: a reason code: ``"feasible"``, ``"analytic"`` or why the grasp failed
            (``"invalid_pose"``, ``"outside_reach_box"``, ``"out_of_reach"``, ``"collision"``,
            ``"no_contact"``, ``"non_fingertip_contact"``, ``"too_few_fingers"``, ``"low_quality"``,
            ``"dropped"``, ``"slipped"``, ``"diverged"``; see :mod:`kamlog.sim.grasp`).
        epsilon: Ferrari–Canny L1 ε (0 when not computed or no force closure).
        mu_prime: μ' of the rim heuristic for infeasible grasps, else None.
        rim_distance: d, distance from the grasp-frame origin to the nearest rim point (m), or None.
        rim_angle: θ in [0, π] between the approach direction and p − r (or r − p, by the run's
            ``rim_angle`` reading), or None.
        pose: the normalised proposal (x, y, z, qw, qx, qy, qz) with qw ≥ 0, or None.
        executed_pose: the pose the grasp was executed at, the proposal moved by the approach stage
            (:mod:`kamlog.sim.approach`; equal to ``pose`` when not moved), or None.
        approach_travel: the approach's signed move along the approach axis (m; + forward, − retreat).
        joint_angles: final hinge angles of the hand (rad), empty for analytic targets.
        sim_steps: number of physics steps taken.
        simulated: whether physics ran far enough to produce a contact set (→ a /sim/contacts message).
        contacts: the contact set after closing.
        hold_displacement: object displacement in the hand during the strict hold test (m), or None.
        hold_rotation: object rotation in the hand during the strict hold test (rad), or None.
        lift_outcome: RobWork's lift outcome, ``"success"``, ``"slipped"`` or ``"dropped"``, or None
            when the grasp was not lifted.
        lift_slip: slip of the hand in the object frame during the lift (m), or None.
        lift_rotation: rotation of the object relative to the hand during the lift (rad), or None.
        strict_outcome: ``"held"`` or ``"dropped"`` under the strict push test, or None when it did
            not run.
    """

    log_density: float
    feasible: bool = True
    reason: str = "analytic"
    epsilon: float = 0.0
    mu_prime: float | None = None
    rim_distance: float | None = None
    rim_angle: float | None = None
    pose: tuple[float, ...] | None = None
    executed_pose: tuple[float, ...] | None = None
    approach_travel: float = 0.0
    joint_angles: tuple[float, ...] = ()
    sim_steps: int = 0
    simulated: bool = False
    contacts: tuple[Contact, ...] = field(default_factory=tuple)
    hold_displacement: float | None = None
    hold_rotation: float | None = None
    lift_outcome: str | None = None
    lift_slip: float | None = None
    lift_rotation: float | None = None
    strict_outcome: str | None = None


class Target(Protocol):
    """Anything that scores a chain state: the MuJoCo grasp evaluator or an analytic density."""

    dim: int

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """Score one state ``x`` of shape (dim,)."""
        ...

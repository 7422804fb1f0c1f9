"""The stages of one grasp evaluation, in the order :meth:`GraspEvaluator.evaluate` runs them.

A stage is a function ``stage(ev, a) -> str | None`` of the evaluator and the :class:`Attempt` of
the pose being scored: it reads what earlier stages left in ``a``, adds its own results there, and
returns None to go on or the reason code the evaluation stops with (:data:`kamlog.evaluation.REASONS`).
:data:`STAGES` lists them; :func:`stage_list` gives an evaluator's list from its settings, and
:func:`evaluation` builds the :class:`~kamlog.evaluation.Evaluation` from the attempt and the reason.
:class:`~kamlog.sim.hold.Diverged` may leave any stage that steps; ``evaluate`` records ``diverged``.
The stages read the evaluator's private state and drive its hand; their reasons: docs/simulation.md.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from kamlog import fixed
from kamlog.evaluation import MIN_GWS, Contact, Evaluation
from kamlog.sim import quality
from kamlog.sim.approach import approach_travel
from kamlog.sim.hold import Diverged, Holds
from kamlog.sim.poses import normalise_pose, quat_to_matrix
from kamlog.sim.scene import GRASP_FRAME_OFFSET

GraspEvaluator = Any
"""The evaluator a stage reads (a :class:`kamlog.sim.grasp.GraspEvaluator`), named without importing it:
grasp imports this module, and the import goes one way."""

REACH_MARGIN = 0.01
"""Slack (m) of the out-of-reach pre-check for the spacing of the object's surface cloud."""
QUAT_NORM_SD = 0.1
"""Scale of the radial factor h(‖q‖) that keeps the chain's quaternion near unit length."""


class Attempt:
    """What the stages know about the pose being scored; each stage adds its own results.

    The recorded fields start at what an evaluation that stops before their stage records; the
    working fields (``pos`` … ``normals``, no defaults) exist once their stage has run.

    Attributes:
        x: the chain's state, as given to ``evaluate``.
        pose: the normalised proposal (x, y, z, qw, qx, qy, qz), from ``pose``.
        executed: the pose the grasp is executed at (the proposal moved by ``approach``).
        travel: the approach's signed move along the approach axis (m).
        mu_prime: μ' of the proposal (from ``reach``), None before: the evaluation then has π = 0.
        rim_distance, rim_angle: d and θ of μ'.
        log_radial: log h(‖q‖) of the state.
        joints: the hand's hinge angles after closing.
        simulated: whether physics ran far enough to produce a contact set.
        contacts: the contact set after closing.
        epsilon: ε of the contact set (0 until computed).
        holds: the hold tests' results, None until they ran.
    """

    __slots__ = (
        "anchor",
        "axis",
        "contacts",
        "epsilon",
        "executed",
        "holds",
        "joints",
        "log_radial",
        "mu_prime",
        "normals",
        "palm_pos",
        "pos",
        "pose",
        "positions",
        "quat",
        "reach_gap",
        "rim_angle",
        "rim_distance",
        "rot",
        "simulated",
        "travel",
        "x",
    )
    pos: np.ndarray
    quat: np.ndarray
    rot: np.ndarray
    axis: np.ndarray
    palm_pos: np.ndarray
    reach_gap: float
    rim_distance: float
    rim_angle: float
    log_radial: float
    anchor: int
    positions: np.ndarray
    normals: np.ndarray

    def __init__(self, x: np.ndarray) -> None:
        self.x = x
        self.pose: tuple[float, ...] | None = None
        self.executed: tuple[float, ...] | None = None
        self.travel = 0.0
        self.mu_prime: float | None = None
        self.joints: tuple[float, ...] = ()
        self.simulated = False
        self.contacts: tuple[Contact, ...] = ()
        self.epsilon = 0.0
        self.holds: Holds | None = None


Stage = Callable[[GraspEvaluator, Attempt], "str | None"]
"""One stage: None to go on, or the reason the evaluation stops with."""


def pose(ev: GraspEvaluator, a: Attempt) -> str | None:
    """``invalid_pose``: a (near) zero or non-finite quaternion has no rotation."""
    normalised = normalise_pose(a.x)
    if normalised is None:
        return "invalid_pose"
    a.pos, a.quat = normalised
    a.pose = a.executed = tuple(np.concatenate([a.pos, a.quat]).tolist())
    return None


def reach_box(ev: GraspEvaluator, a: Attempt) -> str | None:
    """``outside_reach_box``: the grasp-frame origin is outside the target's support."""
    if (a.pos < ev._box_low).any() or (a.pos > ev._box_high).any():
        return "outside_reach_box"
    return None


def _surface_distance(ev: GraspEvaluator, palm_pos: np.ndarray, rot: np.ndarray) -> float:
    """Distance from the centre of the hand's reach sphere, palm at ``palm_pos``, to the object's
    surface cloud."""
    return ev._surface.query(palm_pos + fixed.matmul(rot, ev._reach_centre))[0]


def reach(ev: GraspEvaluator, a: Attempt) -> str | None:
    """μ' of the proposal, then ``out_of_reach``: the object is beyond the hand's reach sphere, even
    after the approach's longest move."""
    a.rot = rot = quat_to_matrix(a.quat)
    # μ' and d stay those of the proposal g (the chain's state), also after an approach: the paper
    # motivates μ' by where g points, and the approach executes g along exactly that direction.
    a.mu_prime, a.rim_distance, a.rim_angle = ev.rim_heuristic(a.pos, rot)
    a.log_radial = -0.5 * ((fixed.norm(a.x[3:]) - 1.0) / QUAT_NORM_SD) ** 2
    a.axis = rot[:, 2]
    a.palm_pos = a.pos - GRASP_FRAME_OFFSET * a.axis
    # with an approach, a hand that cannot touch the object even after its longest move is out of reach
    slack = ev.approach.max_travel if ev.approach.kind != "none" else 0.0
    a.reach_gap = _surface_distance(ev, a.palm_pos, rot) - ev.reach_radius - REACH_MARGIN
    return "out_of_reach" if a.reach_gap > slack else None


def approach(ev: GraspEvaluator, a: Attempt) -> str | None:
    """The open hand at the proposal, then moved along its approach axis (:mod:`kamlog.sim.approach`);
    ``out_of_reach`` again at the executed pose, or at the proposal when the hand did not move."""
    ev._place_open(a.quat)
    if ev.approach.kind == "none":
        return None
    palm_pos, axis = a.palm_pos, a.axis
    a.travel = travel = approach_travel(ev.approach, lambda s: ev._open_collides(palm_pos + s * axis))
    if travel == 0.0:
        return "out_of_reach" if a.reach_gap > 0.0 else None
    a.palm_pos = palm_pos + travel * axis
    a.executed = tuple(np.concatenate([a.pos + travel * axis, a.quat]).tolist())
    if _surface_distance(ev, a.palm_pos, a.rot) > ev.reach_radius + REACH_MARGIN:
        return "out_of_reach"
    return None


def open_hand_collision(ev: GraspEvaluator, a: Attempt) -> str | None:
    """``collision``: the open preshape penetrates the object at the executed pose."""
    return "collision" if ev._open_collides(a.palm_pos) else None


def close(ev: GraspEvaluator, a: Attempt) -> str | None:
    """Close the fingers and settle; ``no_contact`` when no finger ever touched (the hand closed on
    air, mostly found by the kinematic sweep, without steps)."""
    touched = ev._close()
    if touched:
        ev._settle()
    a.joints = ev._joint_angles()
    a.simulated = touched or ev._steps > 0
    return None if touched else "no_contact"


def contact_set(ev: GraspEvaluator, a: Attempt) -> str | None:
    """The contact set (:mod:`kamlog.sim.contacts`); ``no_contact``, ``non_fingertip_contact`` and
    ``too_few_fingers`` by the evaluator's ``grasp_contacts``."""
    # fingers with distal contacts; anchor: the hand body the lift measures slip at
    contacts, fingers, non_tip, a.anchor = ev._contacts.contact_set()
    a.contacts = contacts
    if not contacts:
        return "no_contact"
    if ev.fingertips_only and non_tip:
        return "non_fingertip_contact"
    if not ev.fingertips_only:  # any link counts: the fingers touching anywhere
        fingers = len({c.finger for c in contacts} - {"palm"})
    if fingers < 2:
        return "too_few_fingers"
    a.positions = np.array([c.position for c in contacts])
    a.normals = np.array([c.normal for c in contacts])
    return None


def epsilon(ev: GraspEvaluator, a: Attempt) -> str | None:
    """``low_quality``: ε of the contact set (:mod:`kamlog.sim.quality`) is below min_GWS."""
    a.epsilon = float(quality.epsilon_l1(a.positions, a.normals, ev._com, ev._max_radius, ev.mu, torsion=ev.torsion))
    return None if a.epsilon >= MIN_GWS else "low_quality"


def hold(ev: GraspEvaluator, a: Attempt) -> str | None:
    """The hold profile's test (and with ``record_both`` the other one) from the post-closing state."""
    # None only for a stopped test, and this one has no stop
    a.holds = ev._hold.run(ev.hold_profile, a.anchor, record_both=ev.record_both) or Holds()
    return None


def epsilon_during_hold(ev: GraspEvaluator, a: Attempt) -> str | None:
    """The ``epsilon`` and ``hold`` stages at once (``overlap_quality``): ε's 6-D hull on a worker
    thread while the hold test runs speculatively.

    Qhull and ``mj_step`` both release the GIL, so on a second core the hull costs no wall time next
    to the hold test. When ε turns out below min_GWS the hold test is stopped at its next block and
    forgotten (its steps are not counted), so the evaluation is the sequential one bit for bit; a
    divergence of the hold test counts only once ε has passed, as it would have sequentially.
    """
    wrenches = quality.closure_candidate(a.positions, a.normals, ev._com, ev._max_radius, ev.mu, torsion=ev.torsion)
    if wrenches is None:
        return "low_quality"  # no force closure: ε = 0, and no hold test
    future = hull_worker().submit(quality.epsilon_from_wrenches, wrenches)
    steps = ev._steps
    try:
        holds = ev._hold.run(
            ev.hold_profile,
            a.anchor,
            record_both=ev.record_both,
            stop=lambda: future.done() and not future.result() >= MIN_GWS,
        )
        diverged = False
    except Diverged:
        holds, diverged = None, True
    a.epsilon = float(future.result())
    if not a.epsilon >= MIN_GWS:
        ev._steps = steps
        return "low_quality"
    if diverged:
        raise Diverged
    assert holds is not None  # stopped only once ε < min_GWS, which returned above
    a.holds = holds
    return None


def outcome(ev: GraspEvaluator, a: Attempt) -> str | None:
    """The hold profile's verdict (its own test always ran, HOLD_PROFILES): an infeasible lift
    outcome (``slipped``, ``dropped``) or a failed push test (``dropped``)."""
    assert a.holds is not None
    if ev.hold_profile == "lift":
        lift = a.holds.lift
        assert lift is not None
        return None if lift.outcome in ev.feasible_outcomes else lift.outcome
    strict = a.holds.strict
    assert strict is not None
    return None if strict.held else "dropped"


STAGES: tuple[Stage, ...] = (
    pose,
    reach_box,
    reach,
    approach,
    open_hand_collision,
    close,
    contact_set,
    epsilon,
    hold,
    outcome,
)
"""Every stage, in order (docs/simulation.md lists them under these names)."""


def stage_list(*, hold_test: bool, overlap_quality: bool) -> tuple[Stage, ...]:
    """The stages of an evaluator with these settings: :data:`STAGES` without ``hold`` and
    ``outcome`` when there is no hold test, with ``epsilon`` and ``hold`` run as one
    (:func:`epsilon_during_hold`) under ``overlap_quality``."""
    if not hold_test:
        return tuple(s for s in STAGES if s not in (hold, outcome))
    if overlap_quality:
        return tuple(epsilon_during_hold if s is epsilon else s for s in STAGES if s is not hold)
    return STAGES


def evaluation(a: Attempt, reason: str | None, sim_steps: int) -> Evaluation:
    """The evaluation of an attempt that stopped with ``reason`` (None: every stage passed).

    log π = log ε for a feasible grasp, log μ' for an infeasible one, and −inf (π = 0) when the
    evaluation stopped before μ' was known (``invalid_pose``, ``outside_reach_box``) or diverged.
    """
    if reason is not None and (reason == "diverged" or a.mu_prime is None):
        return Evaluation(
            log_density=-math.inf,
            feasible=False,
            reason=reason,
            pose=a.pose,
            executed_pose=a.executed,
            approach_travel=a.travel,
            sim_steps=sim_steps,
        )
    assert a.mu_prime is not None  # a feasible grasp passed the reach stage
    feasible = reason is None
    holds = a.holds if a.holds is not None else Holds()
    lift, strict = holds.lift, holds.strict
    return Evaluation(
        log_density=math.log(a.epsilon if feasible else a.mu_prime) + a.log_radial,
        feasible=feasible,
        reason=reason or "feasible",
        epsilon=a.epsilon,
        mu_prime=None if feasible else a.mu_prime,
        rim_distance=None if feasible else a.rim_distance,
        rim_angle=None if feasible else a.rim_angle,
        pose=a.pose,
        executed_pose=a.executed,
        approach_travel=a.travel,
        joint_angles=a.joints,
        sim_steps=sim_steps,
        simulated=a.simulated,
        contacts=a.contacts,
        hold_displacement=None if strict is None else strict.slip,
        hold_rotation=None if strict is None else strict.rotation,
        lift_outcome=None if lift is None else lift.outcome,
        lift_slip=None if lift is None else lift.slip,
        lift_rotation=None if lift is None else lift.rotation,
        strict_outcome=None if strict is None else ("held" if strict.held else "dropped"),
    )


_HULL_WORKERS: dict[int, ThreadPoolExecutor] = {}


def hull_worker() -> ThreadPoolExecutor:
    """One worker thread per process for the ε hulls of ``overlap_quality`` (a fork gets its own)."""
    pid = os.getpid()
    if pid not in _HULL_WORKERS:
        _HULL_WORKERS[pid] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kamlog-epsilon")
    return _HULL_WORKERS[pid]

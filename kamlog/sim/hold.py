"""The hold stage of a grasp evaluation: RobWork's lift and kamlog's strict push test.

:class:`HoldStage` runs on the post-closing state of an evaluator's one MjData, either profile and (with
``record_both``) the other from the same state. ``lift``: the hand rises ``LIFT_HEIGHT`` on RobWork's
ramp with the object under gravity; outcome ``success`` (slip < ``LIFT_SUCCESS_SLIP``), ``slipped`` or
``dropped``; :data:`FEASIBLE_OUTCOMES` says which are feasible. ``strict``: the weight, then
``DISTURBANCE_WEIGHTS`` × the weight along ±x, ±y, ±z; held while the slip stays below
``HOLD_MAX_DISPLACEMENT`` (m) and the rotation below ``HOLD_MAX_ROTATION`` (rad). A MuJoCo
divergence raises :class:`Diverged` (the evaluator turns it into reason ``diverged``). Why: docs/simulation.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from kamlog import fixed
from kamlog.sim.scene import Scene

HOLD_MAX_DISPLACEMENT = 0.02
HOLD_MAX_ROTATION = math.radians(15.0)
HOLD_STEPS = (10, 75)
"""(least, most) steps of the gravity phase of the hold test: 0.04–0.3 s at dt = 0.004."""
DISTURBANCE_WEIGHTS = 0.5
"""Disturbance force in units of the object's weight, applied on top of gravity."""
DISTURBANCE_STEPS = (5, 25)
"""(least, most) steps of each of the 6 disturbance phases: 0.02–0.1 s."""
HOLD_BLOCK_STEPS = 5
REST_SPEED = 0.002
"""Object speed (m/s) below which it rests in the hand (a 2 cm slip would take 10 s)."""
REST_SPIN = 0.02
"""Object angular speed (rad/s) below which it rests in the hand."""
GRAVITY = 9.81

HOLD_PROFILES = ("lift", "strict")
"""Hold stages: RobWork's lift (the paper's simulator) and kamlog's strict push test."""
FEASIBLE_OUTCOMES = {"success": ("success",), "success+slipped": ("success", "slipped")}
"""Which lift outcomes count as feasible: RobWork's ``Success`` alone, or with ``ObjectSlipped``
(RobWork's documentation counts both as successes)."""
LIFT_HEIGHT = 0.10
LIFT_SPEED = 0.5
LIFT_ACCELERATION = 1.0
"""RobWork's retract for the SDH (+10 cm along world z) on its default base ramp (0.5 m/s, 1 m/s²)."""
LIFT_SETTLE_STEPS = 6
"""Steps after the lift before the outcome is read: RobWork's 5 steps of 0.005 s."""
LIFT_SUCCESS_SLIP = 0.01
"""RobWork's ``(0.02 − slippage)·50 > 0.5``: success below 1 cm of slip."""
LIFT_LOST_SLIP = 0.05
"""Slip (m) past which a lift that has lost every contact ends early as dropped."""


class LiftResult(NamedTuple):
    """What a lift did.

    Attributes:
        outcome: ``"success"``, ``"slipped"`` or ``"dropped"``.
        slip: how far the anchor hand link moved in the object frame (m).
        rotation: the object's rotation relative to the hand (rad).
    """

    outcome: str
    slip: float
    rotation: float


class StrictResult(NamedTuple):
    """What the strict push test did.

    Attributes:
        held: whether the object stayed within ``HOLD_MAX_DISPLACEMENT`` and ``HOLD_MAX_ROTATION``.
        slip: the largest slip of the grasp point in the hand (m).
        rotation: the largest rotation of the object relative to the hand (rad).
    """

    held: bool
    slip: float
    rotation: float


@dataclass(frozen=True, slots=True)
class Holds:
    """The hold tests run on one grasp (None: not run, or the second test diverged).

    Attributes:
        lift: the lift's result.
        strict: the strict push test's result.
    """

    lift: LiftResult | None = None
    strict: StrictResult | None = None


Stop = Callable[[], bool]
"""Asked after every block of steps whether to abandon a test (the speculative hold, see grasp.py)."""


class Diverged(Exception):
    """Raised inside a physics phase when MuJoCo warned or the state is not finite."""


def norm(v: np.ndarray) -> float:
    """‖v‖ of a 1-D vector in fixed-order arithmetic (``kamlog.fixed``: not BLAS, so the hold test's
    verdicts are the same on every machine). The hold test and the settling take three per block."""
    return fixed.norm(v)


def rotation_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """The angle (rad) of the rotation between two unit quaternions."""
    return 2.0 * math.acos(min(1.0, abs(fixed.dot(q1, q2))))


def lift_ramp(weight: float, dt: float) -> list[tuple[float, int]]:
    """The lift as ``(force along world z on the object, steps)`` phases, at time step ``dt``.

    RobWork's base ramp: accelerate at ``LIFT_ACCELERATION`` up to ``LIFT_SPEED``, cruise,
    decelerate, over ``LIFT_HEIGHT``; then ``LIFT_SETTLE_STEPS`` at rest. The hand only translates,
    so in its frame the lift is the object's apparent weight m (g + a(t)), applied as a force.
    """
    t_acc = min(LIFT_SPEED / LIFT_ACCELERATION, math.sqrt(LIFT_HEIGHT / LIFT_ACCELERATION))
    t_cruise = max(0.0, (LIFT_HEIGHT - LIFT_ACCELERATION * t_acc**2) / LIFT_SPEED)
    n_acc, n_cruise = round(t_acc / dt), round(t_cruise / dt)
    mass = weight / GRAVITY
    return [
        (-(weight + mass * LIFT_ACCELERATION), n_acc),
        (-weight, n_cruise),
        (-(weight - mass * LIFT_ACCELERATION), n_acc),
        (-weight, LIFT_SETTLE_STEPS),
    ]


def strict_loads(weight: float) -> list[tuple[np.ndarray, tuple[int, int]]]:
    """The strict test's loads as ``(force on the object, (least, most) steps)`` phases: the weight
    along −z, then the weight plus ``DISTURBANCE_WEIGHTS`` × the weight along +x, −x, +y, −y, +z, −z."""
    gravity = np.array([0.0, 0.0, -weight])
    phases = [(gravity, HOLD_STEPS)]
    for axis in range(3):
        for sign in (1.0, -1.0):
            push = gravity.copy()
            push[axis] += sign * DISTURBANCE_WEIGHTS * weight
            phases.append((push, DISTURBANCE_STEPS))
    return phases


class HoldStage:
    """The hold tests on one compiled scene, run from the post-closing state of its MjData.

    Args:
        scene: the evaluator's scene (its one MjData is stepped in place).
        step: the evaluator's step function: ``step(n)`` runs n physics steps, counts them and raises
            :class:`Diverged`.
        hand_object_pairs: the evaluator's contact scan; its first array (the hand–object contact
            indices) is empty when the hand has lost the object.
    """

    def __init__(
        self,
        scene: Scene,
        step: Callable[[int], None],
        hand_object_pairs: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]],
    ) -> None:
        self.scene = scene
        self.model, self.data = scene.model, scene.data
        self._step = step
        self._hand_object_pairs = hand_object_pairs
        weight = scene.object_mass * GRAVITY
        self._lift_phases = lift_ramp(weight, self.model.opt.timestep)
        self._strict_phases = strict_loads(weight)
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION | mujoco.mjtState.mjSTATE_WARMSTART
        self._saved = np.empty(mujoco.mj_stateSize(self.model, self._state_spec))

    def run(self, profile: str, anchor_body: int, *, record_both: bool, stop: Stop | None = None) -> Holds | None:
        """The ``profile``'s hold test, then (``record_both``) the other one from the same post-closing
        state.

        ``anchor_body`` is the hand body whose slip the lift measures. ``stop`` as in :meth:`strict`;
        None when it abandoned a test. A divergence of the first test raises :class:`Diverged`; one of
        the second only leaves its entry out (the first decided the evaluation already).
        """
        m, d = self.model, self.data
        if record_both:
            mujoco.mj_getState(m, d, self._saved, self._state_spec)
        # Positions (xpos, site_xpos) lag the state by one step after mj_step; both tests start from
        # positions computed from the state itself, so that either gives the same result run first.
        mujoco.mj_forward(m, d)
        second = "strict" if profile == "lift" else "lift"
        result = self._test(profile, anchor_body, stop)
        if result is None:
            return None
        results = {profile: result}
        if record_both:
            mujoco.mj_setState(m, d, self._saved, self._state_spec)
            mujoco.mj_forward(m, d)
            try:
                other = self._test(second, anchor_body, stop)
            except Diverged:
                other = None
            if other is None and stop is not None and stop():
                return None
            if other is not None:
                results[second] = other
        return Holds(**results)  # type: ignore[arg-type]  # keys are HOLD_PROFILES, values their results

    def _test(self, profile: str, anchor_body: int, stop: Stop | None) -> LiftResult | StrictResult | None:
        return self.lift(anchor_body, stop) if profile == "lift" else self.strict(stop)

    def _object_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, b = self.data, self.scene.object_body
        return d.xpos[b].copy(), d.xquat[b].copy(), d.xmat[b].reshape(3, 3).copy()

    def lift(self, anchor_body: int, stop: Stop | None = None) -> LiftResult | None:
        """RobWork's lift (``GraspTaskSimulator``'s LIFTING stage): ``(outcome, slip, rotation)``.

        The hand base rises ``LIFT_HEIGHT`` along world z on RobWork's ramp (:func:`lift_ramp`), the
        object under gravity, then ``LIFT_SETTLE_STEPS`` more steps. The hand only translates, so in
        the hand's frame the lift is exactly a change of the object's apparent weight, m (g + a(t)):
        kamlog applies that force and keeps the mocap still, which steps in blocks without moving a
        kinematic body every step (the fingers' own inertial load, ≤ 0.17 kg × 1 m/s², is left out:
        they are servo-held and gravity-free in this model). Outcome as RobWork: no hand–object
        contact at the end → ``dropped``; otherwise slip — how far ``anchor_body`` (the hand link of
        the strongest contact) moved in the object frame — below ``LIFT_SUCCESS_SLIP`` → ``success``,
        else ``slipped``. Rotation (of the object relative to the hand) is recorded; RobWork sets no
        limit on it. A lift that has lost every contact with a slip past ``LIFT_LOST_SLIP`` ends early
        as dropped (the object falls freely; nothing can catch it again).
        """
        d = self.data
        b = self.scene.object_body
        pos0, quat0, rot0 = self._object_pose()
        link = d.xpos[anchor_body].copy()
        anchor = fixed.matmul(link - pos0, rot0)  # rot0ᵀ(link − pos0)
        # live views into the one MjData, taken once: each step updates them in place
        pos, quat, rot = d.xpos[b], d.xquat[b], d.xmat[b].reshape(3, 3)
        anchor_now = d.xpos[anchor_body]
        step, pairs = self._step, self._hand_object_pairs
        slip = 0.0
        for force, steps in self._lift_phases:
            d.xfrc_applied[b, :3] = (0.0, 0.0, force)
            done = 0
            while done < steps:
                n = min(HOLD_BLOCK_STEPS, steps - done)
                step(n)
                done += n
                slip = norm(fixed.matmul(anchor_now - pos, rot) - anchor)
                if slip > LIFT_LOST_SLIP and not pairs()[0].size:
                    return LiftResult("dropped", slip, rotation_angle(quat, quat0))
                if stop is not None and stop():
                    return None
        turn = rotation_angle(quat, quat0)
        if not pairs()[0].size:
            return LiftResult("dropped", slip, turn)
        return LiftResult("success" if slip < LIFT_SUCCESS_SLIP else "slipped", slip, turn)

    def strict(self, stop: Stop | None = None) -> StrictResult | None:
        """Weight, then the 6-direction disturbance (:func:`strict_loads`); (held, max slip, max rotation).

        Each load phase runs in blocks of ``HOLD_BLOCK_STEPS`` and ends early once the object rests
        in the hand (speed below ``REST_SPEED`` and ``REST_SPIN`` after its least number of steps):
        under a constant load a grasp at static equilibrium stays there, so stepping on would repeat
        the same state. A slipping object keeps moving and runs the phase to its full length.
        ``stop``, when given, is asked after every block whether to abandon the test (returns None).
        """
        d, sc = self.data, self.scene
        b, dof = sc.object_body, sc.object_dof
        pos0, quat0, rot0 = self._object_pose()
        # Slip is measured at the object point that sat at the grasp frame origin after closing: a
        # small pivot of a long object moves its base-centre origin far without any slip.
        grasp = d.site_xpos[sc.grasp_site].copy()
        anchor = fixed.matmul(grasp - pos0, rot0)  # rot0ᵀ(grasp − pos0)
        # live views into the one MjData, taken once: each step updates them in place
        pos, quat, rot = d.xpos[b], d.xquat[b], d.xmat[b].reshape(3, 3)
        speed, spin = d.qvel[dof : dof + 3], d.qvel[dof + 3 : dof + 6]
        step = self._step
        worst_slip = worst_turn = 0.0
        for force, (least, most) in self._strict_phases:
            d.xfrc_applied[b, :3] = force
            done = 0
            while done < most:
                n = min(HOLD_BLOCK_STEPS, most - done)
                step(n)
                done += n
                worst_slip = max(worst_slip, norm(pos + fixed.matmul(rot, anchor) - grasp))
                worst_turn = max(worst_turn, rotation_angle(quat, quat0))
                if worst_slip >= HOLD_MAX_DISPLACEMENT or worst_turn >= HOLD_MAX_ROTATION:
                    return StrictResult(False, worst_slip, worst_turn)
                if stop is not None and stop():
                    return None
                if done >= least and norm(speed) < REST_SPEED and norm(spin) < REST_SPIN:
                    break
        return StrictResult(True, worst_slip, worst_turn)

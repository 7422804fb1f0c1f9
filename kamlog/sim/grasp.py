"""The paper's target π(g) on the MuJoCo SDH: :class:`GraspEvaluator` executes and scores one grasp pose.

``evaluate(g)`` takes g = (x, y, z, qw, qx, qy, qz), the grasp frame in the object frame (m; any ‖q‖),
and returns an :class:`~kamlog.evaluation.Evaluation`: feasible with log π = log ε (:mod:`.quality`),
else a reason code with log π = log μ' = log(MIN_GWS / (1 + d·(π − θ))) (d in m, θ in rad), or −inf
for ``invalid_pose``, ``outside_reach_box`` and ``diverged``; ``log_density`` adds log h(‖q‖), the
radial factor (``QUAT_NORM_SD``). A MuJoCo divergence is returned as ``diverged``, never raised; bad
settings raise :class:`~kamlog.errors.KamlogError` when the evaluator is built. The same pose always
gives the same evaluation (one compiled model, its one MjData reset). The checks, in order, are the
stages of :mod:`kamlog.sim.stages`; the reasons for each: docs/simulation.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from kamlog import fixed
from kamlog.errors import KamlogError
from kamlog.evaluation import Evaluation
from kamlog.sim import stages
from kamlog.sim.approach import ApproachSettings
from kamlog.sim.contacts import ContactScan
from kamlog.sim.hold import (
    FEASIBLE_OUTCOMES,
    HOLD_BLOCK_STEPS,
    HOLD_PROFILES,
    REST_SPEED,
    REST_SPIN,
    Diverged,
    HoldStage,
    norm,
)
from kamlog.sim.scene import FINGERS, Scene, build_scene
from kamlog.sim.stages import QUAT_NORM_SD as QUAT_NORM_SD  # re-exported: the evaluator's constants
from kamlog.sim.stages import REACH_MARGIN as REACH_MARGIN

if TYPE_CHECKING:
    from kamlog.sim.objects import ObjectModel

MIN_GWS = 0.01
"""min_GWS of the paper: the lowest tolerable ε, and the scale of the rim heuristic μ'."""

CLOSE_SECONDS = 0.32
"""Duration of a full closing ramp from the open to the closed preshape."""
BLOCK_STEPS = 4
"""Physics steps between two contact checks while closing."""
OVERSHOOT = np.array([[0.1, 0.05], [0.05, 0.025], [0.05, 0.025]])
"""Target overshoot (rad) past the contact angles, (thumb, finger_1, finger_2) × (proximal, distal).
With kp = 40 N·m/rad the thumb presses at its 2.1 N·m limit and each opposing finger with about half."""
SWEEP_PROBES = 12
"""Kinematic probes of the closing ramp before any stepping (see ``GraspEvaluator._free_progress``)."""
SETTLE_STEPS = (5, 20)
"""(least, most) steps of settling after closing; settling ends when hand and object rest."""
REST_JOINT_SPEED = 0.05
"""Hinge speed (rad/s) below which the hand rests."""

RIM_ANGLES = ("from_rim", "to_rim")
"""The two readings of θ in μ' (the paper's Fig. 2): the angle between the approach direction and
p − r (``from_rim``) or r − p (``to_rim``)."""
GRASP_CONTACTS = ("fingertip", "any")
"""Which hand links may touch a feasible grasp: the distal links only (precision grasps, kamlog's
reading of the paper's "we only focus on precision grasps"), or any link with at least two fingers
touching (RobWork's GraspTaskSimulator does not look at which links touch)."""
CONTACT_MODELS = ("point", "soft")
"""ε's contact model: point contacts, or soft fingers that also resist torsion (``TORSION``)."""
TORSION = 0.005
"""Torsional friction (m) of a soft-finger contact: the fingertip geoms' own (``assets/sdh.xml``)."""


@dataclass(frozen=True)
class Preshape:
    """A hand preshape and its closing motion.

    Attributes:
        name: ``"centric"``, ``"parallel"`` or ``"cylindrical"``.
        knuckle: knuckle angle (rad), held during the whole grasp.
        open: (proximal, distal) angles of every finger in the open preshape.
        closed: (proximal, distal) angles at the end of the closing ramp.
    """

    name: str
    knuckle: float
    open: tuple[float, float]
    closed: tuple[float, float]


PRESHAPES = {
    # Schunk's grasp types as the SDH controller of the paper's lab (IIS Innsbruck, kukadu's
    # RosSchunk) drives them: "centrical" (knuckle 60°) and "parallel" (knuckle 0°, the two coupled
    # fingers side by side opposing the thumb) are fingertip grasps that keep the distal links
    # parallel to the palm axis (distal = −proximal) while closing; "cylindrical" (knuckle 0°) wraps
    # both joints. The open angle here is ±45° (kukadu opens to ±75°, a 0.22 m aperture); closing
    # ends where the pads would pass each other.
    "centric": Preshape("centric", math.pi / 3, (-math.pi / 4, math.pi / 4), (0.35, -0.35)),
    "parallel": Preshape("parallel", 0.0, (-math.pi / 4, math.pi / 4), (0.35, -0.35)),
    "cylindrical": Preshape("cylindrical", 0.0, (-math.pi / 6, math.pi / 6), (0.6, 1.2)),
}


_ACTUATOR_ROWS = np.array([2, 0, 1])
"""Row of each finger (:data:`FINGERS` order) in the (3, 2) blocks of finger actuators and finger joints,
which ACTUATORS and HINGES list as finger_1, finger_2, thumb."""


class GraspEvaluator:
    """Scores grasp poses of the SDH on one object (implements :class:`kamlog.evaluation.Target`).

    Args:
        object_model: the object (see :mod:`kamlog.sim.objects`).
        preshape: ``"centric"`` (default), ``"parallel"`` or ``"cylindrical"`` (:data:`PRESHAPES`).
        hold_test: run the hold stage for otherwise feasible grasps.
        hold_profile: ``"lift"`` (RobWork's lift, :meth:`kamlog.sim.hold.HoldStage.lift`) or ``"strict"``
            (gravity and a 6-direction push, :meth:`~kamlog.sim.hold.HoldStage.strict`): which one
            decides feasibility.
        feasible_outcomes: the lift outcomes that count as feasible (:data:`FEASIBLE_OUTCOMES`).
        record_both: also run the other profile's test from the same post-closing state, so that
            one recording can be counted under either rule (it never changes π).
        rim_angle: the reading of θ in μ' (:data:`RIM_ANGLES`).
        contact_model: ``"point"`` or ``"soft"`` contacts in ε (:data:`CONTACT_MODELS`).
        grasp_contacts: ``"fingertip"`` or ``"any"`` (:data:`GRASP_CONTACTS`).
        mu: friction coefficient of hand–object contacts, in the simulation and in ε.
        approach: the approach stage (:mod:`kamlog.sim.approach`); None is ``none``, execution at g.
        overlap_quality: compute the 6-D ε hull on a worker thread while the hold test runs
            speculatively (:func:`kamlog.sim.stages.epsilon_during_hold`): the same evaluations,
            less wall time when a second core is free; off by default, since with every core busy
            (parallel chains) it only adds the abandoned hold steps of low-quality grasps.

    Attributes:
        dim: 7, the dimension of a chain state.
        scene: the compiled scene (one MjModel for the evaluator's lifetime).
        reach_radius: radius (m) of the hand's reach sphere used by the out-of-reach check.
    """

    dim = 7

    def __init__(
        self,
        object_model: ObjectModel,
        *,
        preshape: str = "centric",
        hold_test: bool = True,
        hold_profile: str = "lift",
        feasible_outcomes: str = "success+slipped",
        record_both: bool = True,
        rim_angle: str = "from_rim",
        contact_model: str = "point",
        grasp_contacts: str = "any",
        mu: float = 1.0,
        approach: ApproachSettings | None = None,
        overlap_quality: bool = False,
    ) -> None:
        if preshape not in PRESHAPES:
            raise KamlogError(f"preshape: unknown preshape {preshape!r}; known: {', '.join(PRESHAPES)}")
        if not (isinstance(mu, (int, float)) and mu > 0 and math.isfinite(mu)):
            raise KamlogError(f"mu: friction must be a positive number (got {mu!r})")
        for name, value, known in (
            ("hold_profile", hold_profile, HOLD_PROFILES),
            ("feasible_outcomes", feasible_outcomes, tuple(FEASIBLE_OUTCOMES)),
            ("rim_angle", rim_angle, RIM_ANGLES),
            ("contact_model", contact_model, CONTACT_MODELS),
            ("grasp_contacts", grasp_contacts, GRASP_CONTACTS),
        ):
            if value not in known:
                raise KamlogError(f"{name}: unknown value {value!r}; known: {', '.join(known)}")
        self.hold_profile = hold_profile
        self.feasible_outcomes = FEASIBLE_OUTCOMES[feasible_outcomes]
        self.record_both = bool(record_both)
        self._theta_sign = 1.0 if rim_angle == "from_rim" else -1.0
        self.torsion = TORSION if contact_model == "soft" else 0.0
        self.fingertips_only = grasp_contacts == "fingertip"
        self.object = object_model
        self.preshape = PRESHAPES[preshape]
        self.hold_test = bool(hold_test)
        self.overlap_quality = bool(overlap_quality)
        self.mu = float(mu)
        self.approach = approach if approach is not None else ApproachSettings()
        self.scene: Scene = build_scene(object_model, mu=self.mu)
        self.model = self.scene.model
        self.data = self.scene.data
        self._surface = cKDTree(np.asarray(object_model.points, float))
        rim = np.asarray(object_model.rim_points, float).reshape(-1, 3)
        # Without rim points the heuristic falls back on the nearest surface point.
        self._rim = cKDTree(rim) if len(rim) else self._surface
        self._com = np.asarray(object_model.com, float)
        self._max_radius = float(object_model.max_radius)
        self._close_blocks = max(1, round(CLOSE_SECONDS / (BLOCK_STEPS * self.model.opt.timestep)))
        self._open = np.array(self.preshape.open)
        self._span = np.array(self.preshape.closed) - self._open
        self._steps = 0
        sc = self.scene
        # (3, 2) ctrl and qpos addresses of each finger's (proximal, distal) joints, FINGERS order
        self._finger_ctrl = sc.actuator[1:].reshape(3, 2)[_ACTUATOR_ROWS]
        self._finger_joints = sc.hinge_qpos[2:].reshape(3, 2)[_ACTUATOR_ROWS]
        self._knuckle_qpos = sc.hinge_qpos[:2]
        self._knuckle_ctrl = sc.actuator[0]
        # the sweep's probes: ramp progress and the (proximal, distal) angles there
        self._probes = np.linspace(0.0, 1.0, SWEEP_PROBES + 1)[1:]
        self._probe_angles = [self._ramp(s) for s in self._probes]
        self._reach_centre, self.reach_radius = self._reach_sphere()
        self._box_low, self._box_high = (np.asarray(b, float) for b in object_model.reach_box)
        self._contacts = ContactScan(sc)
        self._pair_hand = self._contacts.pair_hand  # the open-hand collision check reads it directly
        self._hold = HoldStage(sc, self._step, self._contacts.hand_object_pairs)
        self._stages = stages.stage_list(hold_test=self.hold_test, overlap_quality=self.overlap_quality)
        # live views into the one MjData (its arrays never move)
        self._qpos, self._warnings = self.data.qpos, self.data.warning.number
        # qpos and ctrl of the open preshape after a reset, written whole in every evaluation
        mujoco.mj_resetData(self.model, self.data)
        self._qpos[sc.object_qpos + 3] = 1.0  # object at the identity: world frame = object frame
        self._set_knuckle()
        self._set_hand(self._ramp(0.0), qpos=True)
        self._open_qpos, self._open_ctrl = self.data.qpos.copy(), self.data.ctrl.copy()
        mujoco.mj_resetData(self.model, self.data)

    # ------------------------------------------------------------------ hand state

    def _ramp(self, progress: float) -> np.ndarray:
        """(proximal, distal) targets of a finger at closing-ramp progress ∈ [0, 1]; every finger of
        a preshape follows the same ramp."""
        return self._open + progress * self._span

    def _set_hand(self, targets: np.ndarray, *, qpos: bool) -> None:
        """Write the (proximal, distal) targets of every finger — (3, 2) in :data:`FINGERS` order, or
        one (2,) pair for all — to ctrl (and to the joints when ``qpos``); the knuckle is set once
        per evaluation (:meth:`_set_knuckle`)."""
        self.data.ctrl[self._finger_ctrl] = targets
        if qpos:
            self.data.qpos[self._finger_joints] = targets

    def _set_knuckle(self) -> None:
        """Knuckle target and both coupled knuckle joints at the preshape's angle."""
        self.data.ctrl[self._knuckle_ctrl] = self.preshape.knuckle
        self.data.qpos[self._knuckle_qpos] = self.preshape.knuckle

    def closing_postures(self, samples: int = 41) -> Iterator[float]:
        """Put the hand (kinematics only) at ``samples`` evenly spaced points of the closing motion,
        yielding the ramp progress of each; the data is reset afterwards."""
        m, d = self.model, self.data
        for s in np.linspace(0.0, 1.0, samples):
            mujoco.mj_resetData(m, d)
            self._set_knuckle()
            self._set_hand(self._ramp(s), qpos=True)
            mujoco.mj_kinematics(m, d)
            yield float(s)
        mujoco.mj_resetData(m, d)

    def _reach_sphere(self) -> tuple[np.ndarray, float]:
        """A sphere in the palm frame that contains every hand geom along the whole closing motion."""
        m, d, g = self.model, self.data, self.scene.hand_geoms
        centre = np.array([0.0, 0.0, 0.12])
        radius = 0.0
        for _ in self.closing_postures():
            reach = np.linalg.norm(d.geom_xpos[g] - centre, axis=1) + m.geom_rbound[g]
            radius = max(radius, float(reach.max()))
        return centre, radius

    # ------------------------------------------------------------------ the rim heuristic

    def rim_heuristic(self, pos: np.ndarray, rot: np.ndarray) -> tuple[float, float, float]:
        """μ', d and θ for the grasp frame at ``pos`` with rotation matrix ``rot`` (object frame).

        θ is the angle between the approach direction and p − r (``rim_angle="from_rim"``) or r − p
        (``"to_rim"``). ``from_rim`` makes μ' = min_GWS on the whole ray in front of a rim point
        (the hand aims at it from any distance); ``to_rim`` on the ray behind it (the rim point lies
        between the grasp frame and the palm, i.e. between the fingers when d < 0.15 m).
        """
        d, i = self._rim.query(pos)
        offset = self._theta_sign * (pos - self._rim.data[i])
        if d < 1e-12:
            theta = math.pi  # on the rim point: as good as pointing at it
        else:
            theta = math.acos(max(-1.0, min(1.0, fixed.dot(rot[:, 2], offset) / d)))
        return MIN_GWS / (1.0 + d * (math.pi - theta)), float(d), theta

    # ------------------------------------------------------------------ evaluation

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """Execute the grasp at pose ``x`` (object frame) and score it (see the module docstring): run
        the evaluator's stages (:mod:`kamlog.sim.stages`) until one gives a reason to stop."""
        a = stages.Attempt(x)
        self._steps = 0
        reason = None
        try:
            for stage in self._stages:
                reason = stage(self, a)
                if reason is not None:
                    break
        except Diverged:
            reason = "diverged"
        return stages.evaluation(a, reason, self._steps)

    def _place_open(self, quat: np.ndarray) -> None:
        """Reset the data to the open preshape (object at the identity, see ``__init__``), the palm
        turned to ``quat``; the palm's position is set by :meth:`_open_collides`."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.mocap_quat[self.scene.mocap] = quat
        self._qpos[:] = self._open_qpos
        self.data.ctrl[:] = self._open_ctrl

    def _joint_angles(self) -> tuple[float, ...]:
        """The hand's hinge angles now (rad)."""
        return tuple(self._qpos[self.scene.hinge_qpos].tolist())

    def _open_collides(self, palm_pos: np.ndarray) -> bool:
        """Whether the open preshape with its palm at ``palm_pos`` penetrates the object (kinematics
        and collision detection only); the palm's orientation, qpos and ctrl are set by the caller."""
        m, d = self.model, self.data
        d.mocap_pos[self.scene.mocap] = palm_pos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        return bool(d.ncon and (self._pair_hand[d.contact.geom[:, 0], d.contact.geom[:, 1]] >= 0).any())

    # ------------------------------------------------------------------ physics phases

    def _step(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)
        self._steps += n
        # count_nonzero: the cheapest "any warning" test (a third of ndarray.any), run every block
        if np.count_nonzero(self._warnings) or not np.isfinite(self._qpos).all():
            raise Diverged

    def _free_progress(self) -> float | None:
        """Kinematic sweep of the closing ramp against the resting object.

        Until the first finger touches, nothing moves the object (it is weightless) and the fingers
        follow the ramp in step, so the dynamics can start at the last probe before any contact. The
        probes are 1/``SWEEP_PROBES`` of the ramp apart (≤ 15 mm at the fingertip), less than the
        26 mm thickness of a finger link, so consecutive probe volumes overlap and no surface between
        them is missed. Returns that progress, or None when no probe touches the object.
        """
        m, d, qpos, joints = self.model, self.data, self._qpos, self._finger_joints
        touching = self._contacts.touching
        free = 0.0
        for s, angles in zip(self._probes, self._probe_angles, strict=True):
            qpos[joints] = angles
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            if d.ncon and touching():
                return free
            free = s
        return None

    def _close(self) -> bool:
        """Ramp the fingers closed, each stopping at its first contact; whether any finger touched."""
        start = self._free_progress()
        if start is None:
            return False
        d, fingers_touching = self.data, self._contacts.touching
        # Start the ramp at the block just before the last contact-free probe, hand at rest there.
        first = int(start * self._close_blocks)
        progress = first / self._close_blocks
        self._set_hand(self._ramp(progress), qpos=True)
        d.qvel[:] = 0.0
        # All fingers start together and advance by the same step, so the fingers still closing share
        # one progress and one target pair; a stopped finger's held target stays in ctrl untouched.
        closing = list(range(len(FINGERS)))
        closing_ctrl = self._finger_ctrl
        step = 1.0 / self._close_blocks
        for _ in range(first, self._close_blocks):
            progress = min(1.0, progress + step)
            d.ctrl[closing_ctrl] = self._ramp(progress)
            self._step(BLOCK_STEPS)
            touching = fingers_touching()
            newly = [f for f in closing if f in touching]
            if newly:  # hold them OVERSHOOT past their contact angles
                d.ctrl[self._finger_ctrl[newly]] = d.qpos[self._finger_joints[newly]] + OVERSHOOT[newly]
                closing = [f for f in closing if f not in touching]
                if not closing:
                    break
                closing_ctrl = self._finger_ctrl[closing]
        return len(closing) < len(FINGERS)

    def _settle(self) -> None:
        """Step until hand and object rest (between ``SETTLE_STEPS`` bounds)."""
        least, most = SETTLE_STEPS
        done = 0
        v, dof, hinges = self.data.qvel, self.scene.object_dof, self.scene.hinge_dof
        speed, spin = v[dof : dof + 3], v[dof + 3 : dof + 6]  # live views of the object's velocity
        while done < most:
            self._step(HOLD_BLOCK_STEPS)
            done += HOLD_BLOCK_STEPS
            if (
                done >= least
                and np.abs(v[hinges]).max() < REST_JOINT_SPEED
                and norm(speed) < REST_SPEED
                and norm(spin) < REST_SPIN
            ):
                break

"""Grasp execution and the target π(g) of the paper on the MuJoCo SDH.

Zech, Xiong, Piater, "Active and Transfer Learning of Grasps by Kernel Adaptive MCMC", Sec. IV:
a grasp g = (x, y, z, qw, qx, qy, qz) is the pose of the hand's grasp frame in the object frame; its
target is π(g) = μ_GWS = ε (Ferrari–Canny L1) when g is a feasible grasp, and otherwise the rim
heuristic π(g) = μ' = min_GWS / (1 + d·(π − θ)), min_GWS = 0.01, where d is the distance from the
grasp-frame origin p to the nearest rim point r and θ ∈ [0, π] the angle between the approach
direction a (the grasp frame's z axis) and p − r. Pointing at the nearest rim point (a ∝ r − p) gives
θ = π and the largest μ' = min_GWS.

One evaluation (DESIGN.md, "The method"), cheapest checks first, each failure with a reason code:

1. ``invalid_pose``: the quaternion has zero length or an entry is not finite (log π = −inf).
2. ``out_of_reach``: no part of the hand can touch the object along the whole closing motion —
   the object's nearest surface point lies outside the hand's reach sphere (no physics).
3. ``collision``: the open preshape penetrates the object (collision detection only, no stepping).
4. Closing (gravity-free object, palm held by the mocap): the position targets of each finger ramp
   from the open to the closed preshape; a finger's ramp stops at its first contact with the object
   and its targets are then held a small overshoot past the contact angles, so that the thumb does
   not lose to the two opposing fingers and push the object away (reference/sim-measurements.md).
   The force-limited servos then stall on the object. Settle.
5. The contact set: hand–object contacts whose normal force is at least ``FORCE_THRESHOLD`` (weaker
   ones are seam artefacts between convex pieces), positions and normals (hand → object) in the
   object frame. ``no_contact``: none; ``non_fingertip_contact``: any contact on a palm, knuckle
   or proximal link; ``too_few_fingers``: distal contacts from fewer than 2 fingers.
6. ε (:func:`kamlog.sim.quality.epsilon_l1`) over every contact of the set as a unit-normal-force
   point contact with an 8-edge friction cone of the simulation's μ; ``low_quality``: ε < min_GWS.
7. Hold test (unless disabled): the object's weight acts on it (gravity along the object's −z) for
   ``HOLD_SECONDS``, then a disturbance of ``DISTURBANCE_WEIGHTS`` × its weight pushes it along ±x,
   ±y, ±z in turn for ``DISTURBANCE_SECONDS`` each; ``dropped`` when at any check the object has
   moved ≥ 2 cm or rotated ≥ 15° relative to the hand since the end of closing.
   DexGraspBench pushes with 10× the weight and fails every precision pinch that way (a 4 mm rim held
   by three fingertips cannot take 3 kg-force); 1× the weight moved the best prototype pinch 15 mm,
   near the 2 cm limit. kamlog uses 0.5× the weight: a real disturbance on top of gravity, sized for
   fingertip grasps.
8. ``diverged``: MuJoCo raised a warning (e.g. bad qacc) or the state became non-finite; the
   evaluation is returned with log π = −inf and ``feasible=False`` (the chain rejects it), so the
   divergence is recorded with the rest of the evaluation instead of being raised.

Every infeasible evaluation except ``invalid_pose`` and ``diverged`` carries μ' with its d and θ.
The model is compiled once per evaluator; each evaluation resets the one MjData, so the same pose
gives the same evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from kamlog.errors import KamlogError
from kamlog.evaluation import Contact, Evaluation
from kamlog.sim import quality
from kamlog.sim.poses import normalise_pose, quat_to_matrix
from kamlog.sim.scene import FINGERS, GRASP_FRAME_OFFSET, LINKS, Scene, build_scene

if TYPE_CHECKING:
    from kamlog.sim.objects import ObjectModel

MIN_GWS = 0.01
"""min_GWS of the paper: the lowest tolerable ε, and the scale of the rim heuristic μ'."""
FORCE_THRESHOLD = 0.05
"""Contacts with a smaller normal force (N) are not part of the contact set."""
HOLD_MAX_DISPLACEMENT = 0.02
HOLD_MAX_ROTATION = math.radians(15.0)
HOLD_STEPS = (10, 75)
"""(least, most) steps of the gravity phase: 0.04–0.3 s at dt = 0.004."""
DISTURBANCE_WEIGHTS = 0.5
DISTURBANCE_STEPS = (5, 25)
"""(least, most) steps of each of the 6 disturbance phases: 0.02–0.1 s."""
HOLD_BLOCK_STEPS = 5
REST_SPEED = 0.002
"""Object speed (m/s) below which it rests in the hand (2 cm would take 10 s)."""
REST_SPIN = 0.02
"""Object angular speed (rad/s) below which it rests in the hand."""
GRAVITY = 9.81

CLOSE_SECONDS = 0.32
"""Duration of a full closing ramp from the open to the closed preshape."""
BLOCK_STEPS = 4
"""Physics steps between two contact checks while closing."""
SETTLE_STEPS = 15
OVERSHOOT = np.array([[0.1, 0.05], [0.05, 0.025], [0.05, 0.025]])
"""Target overshoot (rad) past the contact angles, per finger (thumb, finger_1, finger_2) × (proximal, distal)."""
MERGE_RADIUS = 0.005
"""Contacts of one link closer than this (m) are one contact (see ``GraspEvaluator._contact_set``)."""
REACH_MARGIN = 0.01
"""Slack (m) of the out-of-reach pre-check for the spacing of the object's surface cloud."""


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
    # Schunk's grasp types as the SDH controller of the paper's lab (IIS Innsbruck, kukadu) drives
    # them: centrical and parallel are fingertip grasps that keep the distal links parallel to the
    # palm axis (distal = −proximal) while closing; cylindrical wraps both joints.
    "centric": Preshape("centric", math.pi / 3, (-math.pi / 4, math.pi / 4), (0.35, -0.35)),
    "parallel": Preshape("parallel", 0.0, (-math.pi / 4, math.pi / 4), (0.35, -0.35)),
    "cylindrical": Preshape("cylindrical", 0.0, (-math.pi / 6, math.pi / 6), (0.6, 1.2)),
}


def _merge_groups(key: np.ndarray, pos: np.ndarray, force: np.ndarray) -> list[np.ndarray]:
    """Greedy clusters of contacts with the same ``key`` within ``MERGE_RADIUS`` of the strongest one.

    Deterministic: strongest contacts seed clusters first; ties keep MuJoCo's contact order.
    """
    order = np.lexsort((np.arange(len(force)), -force))
    free = np.ones(len(force), dtype=bool)
    groups = []
    for i in order:
        if not free[i]:
            continue
        near = free & (key == key[i]) & (np.linalg.norm(pos - pos[i], axis=1) <= MERGE_RADIUS)
        free &= ~near
        groups.append(np.flatnonzero(near))
    return groups


def _rotation_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


class GraspEvaluator:
    """Scores grasp poses of the SDH on one object (implements :class:`kamlog.evaluation.Target`).

    Args:
        object_model: the object (see :mod:`kamlog.sim.objects`).
        preshape: ``"centric"`` (default), ``"parallel"`` or ``"cylindrical"`` (:data:`PRESHAPES`).
        hold_test: run the gravity-and-disturbance hold test for otherwise feasible grasps.
        mu: friction coefficient of hand–object contacts, in the simulation and in ε.
        rng: reserved for simulator noise; the evaluation itself is deterministic and draws nothing.
    """

    dim = 7

    def __init__(
        self,
        object_model: "ObjectModel",
        *,
        preshape: str = "centric",
        hold_test: bool = True,
        mu: float = 1.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if preshape not in PRESHAPES:
            raise KamlogError(f"preshape: unknown preshape {preshape!r}; known: {', '.join(PRESHAPES)}")
        if not (mu > 0 and math.isfinite(mu)):
            raise KamlogError(f"mu: friction must be a positive number (got {mu})")
        self.object = object_model
        self.preshape = PRESHAPES[preshape]
        self.hold_test = hold_test
        self.mu = float(mu)
        self.rng = rng
        self.scene: Scene = build_scene(object_model, mu=self.mu)
        self.model = self.scene.model
        self.data = self.scene.data
        self._surface = cKDTree(np.asarray(object_model.points, float))
        rim = np.asarray(object_model.rim_points, float).reshape(-1, 3)
        # Without rim points the heuristic falls back on the nearest surface point.
        self._rim = cKDTree(rim) if len(rim) else self._surface
        self._com = np.asarray(object_model.com, float)
        self._weight = self.scene.object_mass * GRAVITY
        self._close_blocks = max(1, round(CLOSE_SECONDS / (BLOCK_STEPS * self.model.opt.timestep)))
        self._reach_centre, self._reach_radius = self._reach_sphere()

    # ------------------------------------------------------------------ set-up helpers

    def _finger_targets(self, s: np.ndarray) -> np.ndarray:
        """(3, 2) proximal/distal targets at ramp progress ``s`` (3,) per finger."""
        start, stop = np.array(self.preshape.open), np.array(self.preshape.closed)
        return start + s[:, None] * (stop - start)

    def _set_hand(self, targets: np.ndarray, *, qpos: bool) -> None:
        """Write finger targets (3, 2) and the knuckle to ctrl (and qpos when ``qpos``)."""
        ctrl = np.empty(7)
        ctrl[0] = self.preshape.knuckle
        # actuator order: knuckle, finger_12, finger_13, finger_22, finger_23, thumb_2, thumb_3
        ctrl[1:3], ctrl[3:5], ctrl[5:7] = targets[1], targets[2], targets[0]
        self.data.ctrl[self.scene.actuator] = ctrl
        if qpos:
            q = self.data.qpos
            h = self.scene.hinge_qpos
            q[h[0]] = q[h[1]] = self.preshape.knuckle
            q[h[2:4]], q[h[4:6]], q[h[6:8]] = targets[1], targets[2], targets[0]

    def _finger_angles(self) -> np.ndarray:
        """(3, 2) current proximal/distal angles, fingers in :data:`FINGERS` order."""
        q = self.data.qpos[self.scene.hinge_qpos]
        return np.array([q[6:8], q[2:4], q[4:6]])

    def _reach_sphere(self) -> tuple[np.ndarray, float]:
        """A sphere in the palm frame that contains every hand geom along the whole closing motion."""
        m, d = self.model, self.data
        centre = np.array([0.0, 0.0, 0.12])
        radius = 0.0
        for s in np.linspace(0.0, 1.0, 21):
            mujoco.mj_resetData(m, d)
            self._set_hand(self._finger_targets(np.full(3, s)), qpos=True)
            mujoco.mj_kinematics(m, d)
            g = self.scene.hand_geoms
            reach = np.linalg.norm(d.geom_xpos[g] - centre, axis=1) + m.geom_rbound[g]
            radius = max(radius, float(reach.max()))
        mujoco.mj_resetData(m, d)
        return centre, radius

    # ------------------------------------------------------------------ the heuristic

    def rim_heuristic(self, pos: np.ndarray, rot: np.ndarray) -> tuple[float, float, float]:
        """μ', d and θ for the grasp frame at ``pos`` with rotation matrix ``rot``."""
        d, i = self._rim.query(pos)
        r = self._rim.data[i]
        approach = rot[:, 2]
        offset = pos - r
        if d < 1e-12:
            theta = math.pi  # at the rim point: treat as pointing at it
        else:
            theta = math.acos(max(-1.0, min(1.0, float(np.dot(approach, offset)) / d)))
        return MIN_GWS / (1.0 + d * (math.pi - theta)), float(d), theta

    # ------------------------------------------------------------------ evaluation

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """Execute the grasp at pose ``x`` and score it (see the module docstring)."""
        pose = normalise_pose(x)
        if pose is None:
            return Evaluation(log_density=-math.inf, feasible=False, reason="invalid_pose")
        pos, quat = pose
        rot = quat_to_matrix(quat)
        mu_prime, rim_d, theta = self.rim_heuristic(pos, rot)
        pose_tuple = tuple(float(v) for v in np.concatenate([pos, quat]))

        def infeasible(reason: str, **fields) -> Evaluation:
            return Evaluation(
                log_density=math.log(mu_prime), feasible=False, reason=reason, mu_prime=mu_prime,
                rim_distance=rim_d, rim_angle=theta, pose=pose_tuple, **fields,
            )

        palm_pos = pos - GRASP_FRAME_OFFSET * rot[:, 2]
        centre = palm_pos + rot @ self._reach_centre
        if self._surface.query(centre)[0] > self._reach_radius + REACH_MARGIN:
            return infeasible("out_of_reach")

        m, d, sc = self.model, self.data, self.scene
        mujoco.mj_resetData(m, d)
        d.mocap_pos[sc.mocap] = palm_pos
        d.mocap_quat[sc.mocap] = quat
        d.qpos[sc.object_qpos + 3] = 1.0
        progress = np.zeros(3)
        self._set_hand(self._finger_targets(progress), qpos=True)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if self._touching_fingers(any_depth=True).size or self._palm_touching():
            return infeasible("collision")

        steps = self._close(progress)
        if steps < 0:
            return self._diverged(pose_tuple, -steps)
        joints = tuple(float(v) for v in d.qpos[sc.hinge_qpos])
        contacts, fingers_with_distal, non_tip = self._contact_set()
        common = dict(joint_angles=joints, sim_steps=steps, simulated=True, contacts=contacts)
        if not contacts:
            return infeasible("no_contact", **common)
        if non_tip:
            return infeasible("non_fingertip_contact", **common)
        if fingers_with_distal < 2:
            return infeasible("too_few_fingers", **common)
        epsilon = quality.epsilon_l1(
            np.array([c.position for c in contacts]), np.array([c.normal for c in contacts]),
            self._com, float(self.object.max_radius), self.mu,
        )
        if not epsilon >= MIN_GWS:
            return infeasible("low_quality", epsilon=float(epsilon), **common)
        displacement = rotation = None
        if self.hold_test:
            held, displacement, rotation, hold_steps = self._hold()
            common["sim_steps"] = steps = steps + abs(hold_steps)
            if hold_steps < 0:
                return self._diverged(pose_tuple, steps)
            if not held:
                return infeasible("dropped", epsilon=float(epsilon), hold_displacement=displacement,
                                  hold_rotation=rotation, **common)
        return Evaluation(
            log_density=math.log(epsilon), feasible=True, reason="feasible", epsilon=float(epsilon),
            pose=pose_tuple, hold_displacement=displacement, hold_rotation=rotation, **common,
        )

    # ------------------------------------------------------------------ physics phases

    def _diverged(self, pose: tuple[float, ...], steps: int) -> Evaluation:
        return Evaluation(log_density=-math.inf, feasible=False, reason="diverged", pose=pose,
                          sim_steps=steps, simulated=False)

    def _unstable(self) -> bool:
        d = self.data
        return bool(d.warning.number.any()) or not np.all(np.isfinite(d.qpos))

    def _hand_object_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices of hand–object contacts, their hand geom and whether geom[0] is the hand."""
        d, sc = self.data, self.scene
        if d.ncon == 0:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0, dtype=bool)
        geom = d.contact.geom
        f0, f1 = sc.geom_finger[geom[:, 0]], sc.geom_finger[geom[:, 1]]
        first = (f0 >= -1) & (f1 == -2)
        second = (f1 >= -1) & (f0 == -2)
        idx = np.flatnonzero(first | second)
        hand_geom = np.where(first[idx], geom[idx, 0], geom[idx, 1])
        return idx, hand_geom, first[idx]

    def _touching_fingers(self, *, any_depth: bool = False) -> np.ndarray:
        """Finger ids (0..2) with at least one penetrating contact on the object."""
        idx, hand_geom, _ = self._hand_object_pairs()
        if not any_depth and idx.size:
            hand_geom = hand_geom[self.data.contact.dist[idx] < 0]
        finger = self.scene.geom_finger[hand_geom]
        return np.unique(finger[finger >= 0])

    def _palm_touching(self) -> bool:
        _, hand_geom, _ = self._hand_object_pairs()
        return bool(np.any(self.scene.geom_finger[hand_geom] == -1))

    def _close(self, progress: np.ndarray) -> int:
        """Ramp the fingers closed, stopping each at its first contact; returns steps (−steps if unstable)."""
        m, d = self.model, self.data
        ds = 1.0 / self._close_blocks
        self._held_targets = np.zeros((3, 2))
        closing = np.ones(3, dtype=bool)
        steps = 0
        for _ in range(self._close_blocks):
            progress[closing] = np.minimum(1.0, progress[closing] + ds)
            targets = self._finger_targets(progress)
            held = ~closing
            if held.any():
                targets[held] = self._held_targets[held]
            self._set_hand(targets, qpos=False)
            mujoco.mj_step(m, d, nstep=BLOCK_STEPS)
            steps += BLOCK_STEPS
            touched = self._touching_fingers()
            newly = np.zeros(3, dtype=bool)
            newly[touched] = True
            newly &= closing
            if newly.any():
                self._held_targets[newly] = self._finger_angles()[newly] + OVERSHOOT[newly]
                closing &= ~newly
            if not closing.any():
                break
        targets = self._finger_targets(progress)
        if (~closing).any():
            targets[~closing] = self._held_targets[~closing]
        self._set_hand(targets, qpos=False)
        mujoco.mj_step(m, d, nstep=SETTLE_STEPS)
        steps += SETTLE_STEPS
        return -steps if self._unstable() else steps

    def _contact_set(self) -> tuple[tuple[Contact, ...], int, bool]:
        """The contact set in the object frame, the number of fingers with distal contacts, and
        whether any contact is off the distal links.

        MuJoCo contacts of one hand link within ``MERGE_RADIUS`` of each other are one physical
        contact split over neighbouring convex pieces or multi-point (multiccd) duplicates; they are
        merged into one contact at their force-weighted mean position with the force-weighted mean
        normal, the sum of the forces and the largest depth. Contacts farther apart on one link
        (the two ends of a pad lying along a wall) stay separate.
        """
        m, d, sc = self.model, self.data, self.scene
        idx, hand_geom, hand_first = self._hand_object_pairs()
        if idx.size == 0:
            return (), 0, False
        force = np.zeros((idx.size, 6))
        for k, i in enumerate(idx):
            mujoco.mj_contactForce(m, d, int(i), force[k])
        keep = force[:, 0] >= FORCE_THRESHOLD
        if not keep.any():
            return (), 0, False
        idx, hand_geom, hand_first, force = idx[keep], hand_geom[keep], hand_first[keep], force[keep]
        rot = d.xmat[sc.object_body].reshape(3, 3)
        pos = (d.contact.pos[idx] - d.xpos[sc.object_body]) @ rot
        normal = (d.contact.frame[idx, :3] * np.where(hand_first, 1.0, -1.0)[:, None]) @ rot
        depth = -d.contact.dist[idx]
        normal_force = force[:, 0]
        friction = np.linalg.norm(force[:, 1:3], axis=1)
        finger = sc.geom_finger[hand_geom]
        link = sc.geom_link[hand_geom]
        contacts = []
        for group in _merge_groups(finger * len(LINKS) + link, pos, normal_force):
            w = normal_force[group] / normal_force[group].sum()
            n = w @ normal[group]
            f, k = finger[group[0]], link[group[0]]
            contacts.append(Contact(
                finger="palm" if f < 0 else FINGERS[f],
                link=LINKS[k],
                position=tuple(float(v) for v in w @ pos[group]),
                normal=tuple(float(v) for v in n / np.linalg.norm(n)),
                normal_force=float(normal_force[group].sum()),
                friction_force=float(friction[group].sum()),
                depth=float(depth[group].max()),
            ))
        distal = link == LINKS.index("distal")
        return tuple(contacts), int(np.unique(finger[distal]).size), bool((~distal).any())

    def _object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d, b = self.data, self.scene.object_body
        return d.xpos[b].copy(), d.xquat[b].copy()

    def _hold(self) -> tuple[bool, float, float, int]:
        """Weight, then a 6-direction disturbance; returns (held, max displacement, max rotation, steps).

        Each load phase runs in blocks of ``HOLD_BLOCK_STEPS`` and ends early once the object rests
        in the hand (speed below ``REST_SPEED`` and ``REST_SPIN`` after ``min`` steps): under a
        constant load a grasp at static equilibrium stays there, so stepping on would only repeat
        the same state. A slipping object keeps moving and runs the phase to its full length.
        Steps are returned negative when the simulation became unstable.
        """
        m, d, sc = self.model, self.data, self.scene
        b, dof = sc.object_body, sc.object_dof
        pos0, quat0 = self._object_pose()
        # Slip is measured at the object point that sat at the grasp frame origin after closing: a
        # small pivot of a long object would move its base-centre origin far without any slip.
        grasp = d.site_xpos[sc.grasp_site].copy()
        anchor = (grasp - pos0) @ d.xmat[b].reshape(3, 3)
        weight = np.array([0.0, 0.0, -self._weight])
        push = DISTURBANCE_WEIGHTS * self._weight
        phases = [(weight, HOLD_STEPS)]
        for axis in range(3):
            for sign in (1.0, -1.0):
                f = weight.copy()
                f[axis] += sign * push
                phases.append((f, DISTURBANCE_STEPS))
        steps = 0
        worst_d = worst_r = 0.0
        for force, (least, most) in phases:
            d.xfrc_applied[b, :3] = force
            done = 0
            while done < most:
                n = min(HOLD_BLOCK_STEPS, most - done)
                mujoco.mj_step(m, d, nstep=n)
                done += n
                if self._unstable():
                    return False, worst_d, worst_r, -(steps + done)
                pos, quat = self._object_pose()
                moved = pos + d.xmat[b].reshape(3, 3) @ anchor - grasp
                worst_d = max(worst_d, float(np.linalg.norm(moved)))
                worst_r = max(worst_r, _rotation_angle(quat, quat0))
                if worst_d >= HOLD_MAX_DISPLACEMENT or worst_r >= HOLD_MAX_ROTATION:
                    return False, worst_d, worst_r, steps + done
                v = d.qvel[dof:dof + 6]
                if done >= least and np.linalg.norm(v[:3]) < REST_SPEED and np.linalg.norm(v[3:]) < REST_SPIN:
                    break
            steps += done
        return True, worst_d, worst_r, steps

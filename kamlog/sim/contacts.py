"""Hand–object contacts of the one MjData of a grasp evaluator, and the contact set ε is computed on.

:class:`ContactScan` builds its lookup tables once per scene and reads three views after a block of
steps or a kinematic probe: :meth:`~ContactScan.touching` (which fingers penetrate the object),
:meth:`~ContactScan.hand_object_pairs` (the hand–object contacts and their hand geoms) and
:meth:`~ContactScan.contact_set` (contacts with a normal force ≥ ``FORCE_THRESHOLD`` (N), those of one
hand link within ``MERGE_RADIUS`` (m) merged, positions and hand → object normals in the object frame).
It raises nothing. Why these thresholds: docs/simulation.md.
"""

from __future__ import annotations

import mujoco
import numpy as np

from kamlog import fixed
from kamlog.evaluation import Contact
from kamlog.sim.scene import FINGERS, LINKS, Scene

FORCE_THRESHOLD = 0.05
"""Contacts with a smaller normal force (N) are not part of the contact set."""
MERGE_RADIUS = 0.005
"""Contacts of one hand link closer than this (m) to a stronger one are merged into it."""


def merge_groups(key: np.ndarray, pos: np.ndarray, force: np.ndarray) -> list[np.ndarray]:
    """Greedy clusters: each unclaimed contact, strongest first, claims the unclaimed contacts with
    the same ``key`` within ``MERGE_RADIUS`` of it. Deterministic (ties keep MuJoCo's order)."""
    order = np.argsort(-force, kind="stable")
    free = np.ones(len(force), dtype=bool)
    groups = []
    for i in order:
        if not free[i]:
            continue
        near = free & (key == key[i]) & (np.linalg.norm(pos - pos[i], axis=1) <= MERGE_RADIUS)
        free &= ~near
        groups.append(np.flatnonzero(near))
    return groups


class ContactScan:
    """Reads the hand–object contacts of ``scene.data`` (its current contact list).

    Attributes:
        pair_hand: per geom pair (i, j), the hand geom of a hand–object pair, else −1. One table
            lookup per contact instead of a chain of masks: the contact scan runs after every block
            of steps and every sweep probe.
        pair_finger: per geom pair, the finger (index into :data:`FINGERS`) of a hand–object pair's
            hand geom, else −1 (also for the palm).
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.model, self.data = scene.model, scene.data
        finger = scene.geom_finger
        hand, obj = finger >= -1, finger == -2
        ng = len(finger)
        self.pair_hand = np.full((ng, ng), -1, dtype=np.int64)
        hg, og = np.meshgrid(np.flatnonzero(hand), np.flatnonzero(obj), indexing="ij")
        self.pair_hand[hg, og] = hg
        self.pair_hand[og, hg] = hg
        self.pair_finger = np.where(self.pair_hand >= 0, finger[self.pair_hand], -1)

    def hand_object_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices of the hand–object contacts, their hand geom, and whether geom[0] is the hand."""
        d = self.data
        if d.ncon == 0:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0, dtype=bool)
        geom = d.contact.geom
        hand = self.pair_hand[geom[:, 0], geom[:, 1]]
        idx = np.flatnonzero(hand >= 0)
        hand = hand[idx]
        return idx, hand, geom[idx, 0] == hand

    def touching(self) -> set[int]:
        """The fingers (indices into :data:`FINGERS`) that penetrate the object."""
        d = self.data
        if d.ncon == 0:
            return set()
        contact = d.contact
        geom = contact.geom[contact.dist < 0]
        touching = set(self.pair_finger[geom[:, 0], geom[:, 1]].tolist())
        touching.discard(-1)  # palm contacts and pairs that are not hand–object
        return touching

    def contact_set(self) -> tuple[tuple[Contact, ...], int, bool, int]:
        """The contact set in the object frame, the number of fingers with distal contacts, whether
        any contact is off the distal links, and the body of the hand link that presses hardest.

        MuJoCo contacts of one hand link within ``MERGE_RADIUS`` of a stronger one are one physical
        contact split over neighbouring convex pieces, or multi-point (multiccd) duplicates: they are
        merged into one contact at the force-weighted mean position with the force-weighted mean
        normal, the summed forces and the largest depth. Contacts farther apart on one link (the two
        ends of a pad lying along a wall) stay separate. This is the rule ε is computed with.

        The last value is the object's body when the set is empty; the lift measures slip at the
        pressing link (RobWork: a contacting link).
        """
        m, d, sc = self.model, self.data, self.scene
        idx, hand_geom, hand_first = self.hand_object_pairs()
        force = np.zeros((idx.size, 6))
        for k, i in enumerate(idx.tolist()):
            mujoco.mj_contactForce(m, d, i, force[k])
        keep = force[:, 0] >= FORCE_THRESHOLD
        if not keep.any():
            return (), 0, False, sc.object_body
        idx, hand_geom, hand_first, force = idx[keep], hand_geom[keep], hand_first[keep], force[keep]
        rot = d.xmat[sc.object_body].reshape(3, 3)
        # fixed-order products, not BLAS: the contact set is recorded (kamlog.fixed)
        pos = fixed.matmul(d.contact.pos[idx] - d.xpos[sc.object_body], rot)
        normal = fixed.matmul(d.contact.frame[idx, :3] * np.where(hand_first, 1.0, -1.0)[:, None], rot)
        depth = -d.contact.dist[idx]
        normal_force, friction = force[:, 0], np.linalg.norm(force[:, 1:3], axis=1)
        finger, link = sc.geom_finger[hand_geom], sc.geom_link[hand_geom]
        anchor_body = int(m.geom_bodyid[hand_geom[int(np.argmax(normal_force))]])
        contacts = []
        for group in merge_groups(finger * len(LINKS) + link, pos, normal_force):
            w = normal_force[group] / normal_force[group].sum()
            n = fixed.matmul(w, normal[group])
            f = finger[group[0]]
            contacts.append(
                Contact(
                    finger="palm" if f < 0 else FINGERS[f],
                    link=LINKS[link[group[0]]],
                    position=tuple(fixed.matmul(w, pos[group]).tolist()),
                    normal=tuple((n / fixed.norm(n)).tolist()),
                    normal_force=float(normal_force[group].sum()),
                    friction_force=float(friction[group].sum()),
                    depth=float(depth[group].max()),
                )
            )
        distal = link == LINKS.index("distal")
        return tuple(contacts), len(set(finger[distal].tolist())), bool((~distal).any()), anchor_body

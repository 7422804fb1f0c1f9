"""The approach stage: where along its approach axis (the grasp frame's +z) a proposed grasp is executed.

:func:`approach_travel` returns the signed travel (m; + forward, − retreat) for :class:`ApproachSettings`
(``none``: 0; ``forward``: to ``standoff`` short of the first collision within ``max_travel``, found
in ``step`` increments and bisected to :data:`TOLERANCE`; ``contact``: also out of a collision at g
backwards), 0 when nothing is hit or no free position is found. It needs only a collision predicate
(no physics), so the result is a deterministic function of g and the compiled model. Invalid
settings raise :class:`~kamlog.errors.KamlogError`. The reading and its sources: docs/simulation.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kamlog.errors import KamlogError

APPROACHES = ("none", "forward", "contact")
"""The readings of the approach stage (see the module docstring)."""
TOLERANCE = 0.0005
"""Bisection tolerance (m) of the contact distance along the approach axis."""


@dataclass(frozen=True)
class ApproachSettings:
    """The approach reading and its parameters (all recorded in ``/run/config``).

    Attributes:
        kind: one of :data:`APPROACHES`.
        max_travel: longest move (m) forward, and longest retreat for ``contact``.
        step: increment (m) of the search for the first contact (or the first free position).
        standoff: distance (m) the hand stops short of the first contact.
    """

    kind: str = "none"
    max_travel: float = 0.3
    step: float = 0.005
    standoff: float = 0.002

    def __post_init__(self) -> None:
        if self.kind not in APPROACHES:
            raise KamlogError(f"approach: unknown value {self.kind!r}; known: {', '.join(APPROACHES)}")
        for name in ("max_travel", "step"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise KamlogError(f"approach_{name}: must be a positive number (got {value!r})")
        if not (self.standoff >= 0 and math.isfinite(self.standoff)):
            raise KamlogError(f"approach_standoff: must be a number ≥ 0 (got {self.standoff!r})")


def approach_travel(settings: ApproachSettings, collides: Callable[[float], bool]) -> float:
    """Signed travel (m) along the approach axis at which the grasp is executed.

    Args:
        settings: the reading.
        collides: whether the open preshape, moved by a signed travel s along the approach axis
            (+ forward), penetrates the object.

    Returns:
        The travel; 0.0 when the hand is not moved: reading ``none``, nothing hit within
        ``max_travel``, or a preshape colliding at g that the reading does not (or cannot) free, which
        the evaluator's own collision check at g then rejects.
    """
    if settings.kind == "none":
        return 0.0
    if not collides(0.0):
        direction = 1.0  # forward: free at the last step, colliding at the next
    elif settings.kind == "contact":
        direction = -1.0  # retreat: colliding at the last step, free at the next
    else:
        return 0.0
    steps = math.ceil(settings.max_travel / settings.step - 1e-9)
    previous = 0.0
    for k in range(1, steps + 1):
        s = direction * min(k * settings.step, settings.max_travel)
        if collides(s) != (direction < 0):
            free, hit = (previous, s) if direction > 0 else (s, previous)
            break
        previous = s
    else:
        return 0.0  # nothing in the way, or never free: not moved
    while abs(hit - free) > TOLERANCE:
        mid = 0.5 * (free + hit)
        if collides(mid):
            hit = mid
        else:
            free = mid
    # contact lies between free and hit, ahead of free along +z in both directions
    return free - settings.standoff


@dataclass(frozen=True)
class ContactBound:
    """Where along the approach a contact can first occur, from bounding spheres alone.

    Every travel below :meth:`first_contact` is collision-free for certain, so the search need not
    check it: MuJoCo discards a geom pair whose centres are farther apart than their bounding radii
    plus the contact margin (the bounding-sphere filter of ``mj_collideGeoms``), so no contact can
    exist there. The hand moves rigidly (open preshape), the object rests at the identity.

    Attributes:
        hand: (H, 3) the hand's geom centres in the palm frame.
        obstacles: (3, O) the object's geom centres, transposed.
        obstacle_sq: (O,) their squared norms.
        reach_sq: (H, O) per pair, the squared distance below which it may touch (both bounding radii
            plus the margin, with a rounding slack larger than the expanded products' error).
    """

    hand: np.ndarray
    obstacles: np.ndarray
    obstacle_sq: np.ndarray
    reach_sq: np.ndarray

    @classmethod
    def of(cls, hand: np.ndarray, obstacles: np.ndarray, reach: np.ndarray) -> ContactBound:
        """From the geom centres ((H, 3) palm frame, (O, 3) object frame) and the pairs' (H, O) reach."""
        return cls(hand, np.ascontiguousarray(obstacles.T), np.einsum("ij,ij->i", obstacles, obstacles), reach * reach)

    def first_contact(self, palm_pos: np.ndarray, rot: np.ndarray) -> float:
        """The least travel s ≥ 0 along the approach axis (``rot``'s z) at which a pair may touch;
        0.0 when one may already at s = 0, ``inf`` when none can on the whole ray."""
        axis = rot[:, 2]
        hand = palm_pos + self.hand @ rot.T
        # pair (i, j) at travel s: |h_i + s·a − o_j|² = s² + 2bs + |h_i − o_j|², in (H, O) products
        b = (hand @ axis)[:, None] - (axis @ self.obstacles)[None, :]
        c = hand @ self.obstacles
        c *= -2.0
        c += np.einsum("ij,ij->i", hand, hand)[:, None]
        c += self.obstacle_sq
        c -= self.reach_sq
        if (c <= 0.0).any():
            return 0.0
        disc = b * b - c
        ahead = (disc >= 0.0) & (b < 0.0)  # the ray enters the pair's reach at some s > 0
        if not ahead.any():
            return math.inf
        return float((-b[ahead] - np.sqrt(disc[ahead])).min())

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

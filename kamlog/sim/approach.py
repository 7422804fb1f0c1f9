"""The approach stage: where along its approach axis a proposed grasp is executed.

The paper's rim heuristic μ' (Zech, Xiong, Piater, Sec. IV) rewards a proposal g* that "points into
a direction where a feasible grasp could be found": it is maximal on the whole ray that aims the
grasp frame's z axis at a rim point, from any distance. Executed where the hand stands, such a
proposal mostly collides or closes on air a hand's length from the rim. Grasp simulators approach
along that axis before closing: GraspIt!'s ``Hand::approachToContact`` moves the palm along the
approach direction until the first contact, OpenRAVE's grasper moves straight until a hit, RobWork's
``GraspTaskSimulator`` moves the hand from ``target · inverse(approach)`` to the target (an identity
approach by default, which is ``none`` here). The paper does not say which its simulator used, so
this is a named reading (``RunConfig.approach``):

- ``none``: the grasp is executed at g (kamlog's execution before this stage).
- ``forward``: from g, the open preshape moves along +z (the approach direction) in ``step``
  increments up to ``max_travel`` until it first collides with the object; the contact distance is
  then bisected to :data:`TOLERANCE` and the hand stops ``standoff`` short of it. A preshape that
  already collides at g is not moved (the grasp fails with reason ``collision`` as before). When
  nothing is hit within ``max_travel`` the grasp is executed at g.
- ``contact``: ``forward``, and a preshape colliding at g first retreats along −z (same step, same
  bound) to the first free position, bisected and backed off by ``standoff`` in the same way; one
  that is still in collision after ``max_travel`` is not moved (``collision``).

Only collision checks (kinematics and collision detection of the open preshape against the resting
object), no physics. The result depends on g and the compiled model alone, so π(g) — the quality
of the grasp executed from g — is a deterministic function of the chain's state, and every g on one
ray before the first contact executes at the same pose. The chain's state stays g.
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

"""The hold stage's loads as pure functions: RobWork's lift ramp and the strict test's pushes.

The physics of both tests is checked on designed grasps in ``test_grasp_lift.py`` and ``test_grasp.py``;
here the phases they step through are checked against their definitions, without MuJoCo.
"""

from __future__ import annotations

import numpy as np
import pytest

from kamlog.sim.hold import (
    DISTURBANCE_STEPS,
    DISTURBANCE_WEIGHTS,
    GRAVITY,
    HOLD_STEPS,
    LIFT_ACCELERATION,
    LIFT_HEIGHT,
    LIFT_SETTLE_STEPS,
    LIFT_SPEED,
    lift_ramp,
    strict_loads,
)


@pytest.mark.parametrize("dt", [0.004, 0.001])
def test_the_lift_ramp_rises_the_lift_height_and_ends_at_rest(dt):
    """The force on the object is its apparent weight m (g + a): integrating the hand's a(t) gives the
    lift's height and speed, which must be RobWork's 10 cm, at most 0.5 m/s and 1 m/s², ending at rest."""
    mass = 0.7
    weight = mass * GRAVITY
    phases = lift_ramp(weight, dt)
    assert phases[-1] == (-weight, LIFT_SETTLE_STEPS)
    z = v = top = 0.0
    for force, steps in phases:
        a = (-force - weight) / mass
        assert abs(a) <= LIFT_ACCELERATION + 1e-12
        for _ in range(steps):
            v += a * dt
            z += v * dt
            top = max(top, v)
    assert abs(v) < 1e-9  # as fast down as up: the hand stops
    assert top <= LIFT_SPEED + 1e-12
    assert z == pytest.approx(LIFT_HEIGHT, abs=top * dt)  # within one step of travel


def test_the_strict_loads_are_the_weight_then_six_pushes_of_half_of_it():
    weight = 3.0
    phases = strict_loads(weight)
    gravity = np.array([0.0, 0.0, -weight])
    assert np.array_equal(phases[0][0], gravity) and phases[0][1] == HOLD_STEPS
    pushes = [force - gravity for force, _ in phases[1:]]
    assert [steps for _, steps in phases[1:]] == [DISTURBANCE_STEPS] * 6
    expected = [sign * DISTURBANCE_WEIGHTS * weight * np.eye(3)[axis] for axis in range(3) for sign in (1.0, -1.0)]
    assert np.allclose(pushes, expected, rtol=0, atol=1e-15)

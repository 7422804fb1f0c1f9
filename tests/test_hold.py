"""The hold stage's loads as pure functions: RobWork's lift ramp and the strict test's pushes.

The physics of both tests is checked on designed grasps in ``test_grasp_lift.py`` and ``test_grasp.py``;
here the phases they step through are checked against their definitions, without MuJoCo (and the
lift's early end on a free-falling box, the one MuJoCo model here). RobWork's
numbers are written here as the literals they are (``GraspTaskSimulator``: a 10 cm retract on a base
ramp of 0.5 m/s and 1 m/s²; kamlog's strict pushes of half the weight), not read from the module, so
that a changed constant fails here instead of moving the expectation with it.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from kamlog.sim.hold import DISTURBANCE_STEPS, HOLD_STEPS, LIFT_SETTLE_STEPS, HoldStage, lift_ramp, strict_loads

ROBWORK_LIFT_HEIGHT = 0.10  # m
ROBWORK_LIFT_SPEED = 0.5  # m/s
ROBWORK_LIFT_ACCELERATION = 1.0  # m/s²
STRICT_PUSH_WEIGHTS = 0.5  # each push, in units of the object's weight
G = 9.81  # m/s²
LOST_SLIP = 0.05  # m: kamlog's slip past which a lift without any contact ends as dropped


@pytest.mark.parametrize("dt", [0.004, 0.001])
def test_the_lift_ramp_rises_the_lift_height_and_ends_at_rest(dt):
    """The force on the object is its apparent weight m (g + a): integrating the hand's a(t) gives the
    lift's height and speed, which must be RobWork's 10 cm, at most 0.5 m/s and 1 m/s², ending at rest."""
    mass = 0.7
    weight = mass * G
    phases = lift_ramp(weight, dt)
    assert phases[-1] == (-weight, LIFT_SETTLE_STEPS)
    z = v = top = 0.0
    for force, steps in phases:
        a = (-force - weight) / mass
        assert abs(a) == pytest.approx(ROBWORK_LIFT_ACCELERATION, abs=1e-12) or a == 0
        for _ in range(steps):
            v += a * dt
            z += v * dt
            top = max(top, v)
    assert abs(v) < 1e-9  # as fast down as up: the hand stops
    assert top <= ROBWORK_LIFT_SPEED + 1e-12
    # 10 cm at 1 m/s² is too short to reach 0.5 m/s: the ramp peaks at √(0.10 · 1) m/s half way
    assert top == pytest.approx(math.sqrt(ROBWORK_LIFT_HEIGHT * ROBWORK_LIFT_ACCELERATION), abs=2 * dt)
    assert z == pytest.approx(ROBWORK_LIFT_HEIGHT, abs=top * dt)  # within one step of travel


def test_the_lift_ramp_phases_by_hand():
    """Reaching 0.5 m/s at 1 m/s² takes 0.5 s and 0.125 m up plus as much down, more than 0.10 m: the
    ramp never cruises, it accelerates √(0.10 / 1) = 0.316 s and decelerates as long; at dt = 0.004
    that is 79 steps each."""
    weight, dt = 2.0, 0.004
    mass = weight / G
    phases = lift_ramp(weight, dt)
    assert [steps for _, steps in phases] == [79, 0, 79, LIFT_SETTLE_STEPS]
    assert [force for force, _ in phases] == pytest.approx([-(weight + mass), -weight, -(weight - mass), -weight])


def test_the_strict_loads_are_the_weight_then_six_pushes_of_half_of_it():
    weight = 3.0
    phases = strict_loads(weight)
    gravity = np.array([0.0, 0.0, -weight])
    assert np.array_equal(phases[0][0], gravity) and phases[0][1] == HOLD_STEPS
    pushes = [force - gravity for force, _ in phases[1:]]
    assert [steps for _, steps in phases[1:]] == [DISTURBANCE_STEPS] * 6
    expected = [sign * STRICT_PUSH_WEIGHTS * weight * np.eye(3)[axis] for axis in range(3) for sign in (1.0, -1.0)]
    assert np.allclose(pushes, expected, rtol=0, atol=1e-15)
    assert np.allclose(pushes[0], [1.5, 0.0, 0.0]) and np.allclose(phases[-1][0], [0.0, 0.0, -4.5])  # by hand


# A box on a free joint, touching nothing, and a static body for the hand link; gravity off, as in
# kamlog's scenes (the hold stage applies the weight as a force).
_FREE_BOX = """
<mujoco>
  <option timestep="0.004" gravity="0 0 0"/>
  <worldbody>
    <body name="hand" pos="0 0 0.1"/>
    <body name="box"><freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.4" contype="0" conaffinity="0"/></body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("touching", [False, True])
def test_a_lift_without_contact_ends_as_dropped_in_the_first_block_past_5_cm_of_slip(touching):
    """Without any hand-object contact the box falls freely under the lift's apparent weight; the lift
    ends as dropped right after the first block of steps whose slip passes 5 cm (the block before was
    within it). A box still reported touching is not ended early: it runs the whole ramp and slipped."""
    model = mujoco.MjModel.from_xml_string(_FREE_BOX)
    data = mujoco.MjData(model)
    box, hand = model.body("box").id, model.body("hand").id
    scene = SimpleNamespace(model=model, data=data, object_body=box, object_mass=float(model.body_subtreemass[box]))
    mujoco.mj_forward(model, data)
    start = data.xpos[box].copy()
    slips, steps = [], [0]

    def step(n: int) -> None:
        mujoco.mj_step(model, data, nstep=n)
        steps[0] += n
        slips.append(float(np.linalg.norm(data.xpos[box] - start)))  # the box only translates

    contacts = np.arange(1 if touching else 0)
    stage = HoldStage(scene, step, lambda: (contacts, contacts, contacts))  # type: ignore[arg-type]
    result = stage.lift(hand)
    assert result is not None
    ramp = sum(n for _, n in lift_ramp(scene.object_mass * G, model.opt.timestep))
    if touching:
        assert result.outcome == "slipped" and steps[0] == ramp and result.slip == pytest.approx(slips[-1])
        return
    assert result.outcome == "dropped" and steps[0] < ramp
    assert result.slip == pytest.approx(slips[-1], abs=1e-12)
    assert slips[-1] > LOST_SLIP >= slips[-2], slips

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

from kamlog.sim.hold import (
    DISTURBANCE_STEPS,
    HOLD_STEPS,
    LIFT_SETTLE_STEPS,
    HoldStage,
    lift_ramp,
    rotation_angle,
    strict_loads,
)

ROBWORK_LIFT_HEIGHT = 0.10  # m
ROBWORK_LIFT_SPEED = 0.5  # m/s
ROBWORK_LIFT_ACCELERATION = 1.0  # m/s²
STRICT_PUSH_WEIGHTS = 0.5  # each push, in units of the object's weight
G = 9.81  # m/s²
LOST_SLIP = 0.05  # m: kamlog's slip past which a lift without any contact ends as dropped
ROBWORK_SETTLE_SECONDS = 5 * 0.005  # RobWork reads the outcome 5 steps of 5 ms after the lift
REST_SPEED, REST_SPIN = 0.002, 0.02  # m/s, rad/s: kamlog's rest in the hand (a 2 cm slip in 10 s)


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


def test_the_lift_settles_robworks_25_ms_at_kamlogs_time_step():
    dt = 0.004
    assert abs(LIFT_SETTLE_STEPS * dt - ROBWORK_SETTLE_SECONDS) <= dt / 2
    assert lift_ramp(1.0, dt)[-1][1] == 6  # 25 ms in 4 ms steps, by hand


def test_rotation_angle_is_the_angle_between_two_orientations():
    half = math.radians(15.0)
    turned = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])  # 30° about z
    assert rotation_angle(np.array([1.0, 0.0, 0.0, 0.0]), turned) == pytest.approx(math.radians(30.0))
    assert rotation_angle(turned, -turned) == pytest.approx(0.0, abs=1e-7)  # one orientation
    # A unit quaternion whose dot product with itself rounds above 1: no rotation, not a domain error.
    q = np.array([0.1, 0.2, 0.3, 0.4]) / math.sqrt(0.3)
    assert float(np.dot(q, q)) > 1.0
    assert rotation_angle(q, q) == 0.0


# The box on a frictionless floor, and the grasp site where its centre starts: the strict test's phases
# with the box resting (it slides away at the first sideways push).
_BOX_ON_ICE = """
<mujoco>
  <option timestep="0.004" gravity="0 0 0"/>
  <worldbody>
    <geom type="plane" size="1 1 0.1" condim="1"/>
    <site name="grasp" pos="0 0 0.02"/>
    <body name="box" pos="0 0 0.02"><freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.4" condim="1"/></body>
  </worldbody>
</mujoco>
"""


def _box_stage(xml: str):
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    box = model.body("box").id
    scene = SimpleNamespace(
        model=model,
        data=data,
        object_body=box,
        object_dof=int(model.jnt_dofadr[model.body_jntadr[box]]),
        grasp_site=model.site("grasp").id if model.nsite else -1,
        object_mass=float(model.body_subtreemass[box]),
    )
    applied: list[tuple[np.ndarray, int]] = []

    def step(n: int) -> None:
        applied.append((data.xfrc_applied[box, :3].copy(), n))
        mujoco.mj_step(model, data, nstep=n)

    no_contact = np.zeros(0, np.int64)
    stage = HoldStage(scene, step, lambda: (no_contact, no_contact, no_contact))  # type: ignore[arg-type]
    return stage, scene, applied


@pytest.mark.parametrize(
    ("speed", "spin", "rests"),
    [
        (0.0, 0.0, True),
        (0.5 * REST_SPEED, 0.0, True),
        (1.5 * REST_SPEED, 0.0, False),
        (0.0, 0.5 * REST_SPIN, True),
        (0.0, 1.5 * REST_SPIN, False),
    ],
)
def test_a_strict_phase_ends_early_once_the_object_rests_below_2_mm_per_s_and_0_02_rad_per_s(speed, spin, rests):
    """Under its weight the box sits on the floor; given a slide along x or a spin about z (neither
    slowed: the floor has no friction), the weight phase ends after its least steps when both are below
    the rest speeds, and runs its full length otherwise."""
    stage, scene, applied = _box_stage(_BOX_ON_ICE)
    model, data, box, dof = scene.model, scene.data, scene.object_body, scene.object_dof
    weight = scene.object_mass * G
    data.xfrc_applied[box, 2] = -weight
    mujoco.mj_step(model, data, nstep=500)  # settled on the floor
    assert np.abs(data.qvel[dof : dof + 6]).max() < 1e-9
    data.qvel[dof], data.qvel[dof + 5] = speed, spin
    mujoco.mj_forward(model, data)
    result = stage.strict()
    assert result is not None and not result.held  # it slides away at the first push (no friction)
    weight_steps = sum(n for force, n in applied if np.array_equal(force, [0.0, 0.0, -weight]))
    assert weight_steps == (HOLD_STEPS[0] if rests else HOLD_STEPS[1])


def test_a_stop_during_the_second_hold_test_abandons_the_grasp():
    """``run`` with ``record_both``: the lift (the free box drops), then the strict test from the same
    state; a ``stop`` that asks to abandon once the strict test runs makes ``run`` return None, and one
    that never does gives both results."""
    stage, scene, _ = _box_stage(_FREE_BOX.replace('<body name="hand"', '<site name="grasp"/><body name="hand"'))
    hand = scene.model.body("hand").id
    weight = scene.object_mass * G
    strict_runs = lambda: np.array_equal(scene.data.xfrc_applied[scene.object_body, :3], [0.0, 0.0, -weight])  # noqa: E731
    holds = stage.run("lift", hand, record_both=True, stop=lambda: False)
    assert holds is not None and holds.lift is not None and holds.lift.outcome == "dropped"
    assert holds.strict is not None and not holds.strict.held
    mujoco.mj_resetData(scene.model, scene.data)  # from the same start again
    assert stage.run("lift", hand, record_both=True, stop=strict_runs) is None


# A weightless cube drifting free (no contacts, its weight set to 0 in the scene), after a hinged body
# whose one dof comes first in qvel, as the hand's come before the object's.
_DRIFTING_CUBE = """
<mujoco>
  <option timestep="0.004" gravity="0 0 0"/>
  <worldbody>
    <body name="hand"><joint type="hinge"/><geom type="sphere" size="0.01" contype="0" conaffinity="0"/></body>
    <site name="grasp" pos="0 0 0.3"/>
    <body name="box" pos="0 0 0.3">
      <freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.4" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("axis", range(6))
@pytest.mark.parametrize("factor", [0.5, 1.5])
def test_the_rest_check_reads_all_three_speed_and_spin_components(axis, factor):
    """A drift along x, y or z at 0.5 or 1.5 times the rest speed, or a spin about x, y or z at that
    much of the rest spin: below, every phase ends after its least steps; above, every phase runs to
    its most. It never slips 2 cm or turns 15° in the 0.9 s, so it holds."""
    stage, scene, applied = _box_stage(_DRIFTING_CUBE)
    scene.object_mass = 0.0
    stage = HoldStage(scene, stage._step, stage._hand_object_pairs)  # no loads at all
    assert scene.object_dof == 1
    scene.data.qvel[scene.object_dof + axis] = factor * (REST_SPEED if axis < 3 else REST_SPIN)
    mujoco.mj_forward(scene.model, scene.data)
    result = stage.strict()
    assert result is not None and result.held
    at = 1 if factor > 1 else 0
    assert sum(n for _, n in applied) == HOLD_STEPS[at] + 6 * DISTURBANCE_STEPS[at]


def test_the_strict_phases_last_their_documented_times():
    """At kamlog's 4 ms step: the weight phase 0.04–0.3 s, each push 0.02–0.1 s."""
    dt = 0.004
    assert [n * dt for n in HOLD_STEPS] == pytest.approx([0.04, 0.3])
    assert [n * dt for n in DISTURBANCE_STEPS] == pytest.approx([0.02, 0.1])


ROBWORK_SUCCESS_SLIP = 0.01  # m: RobWork's (0.02 − slippage)·50 > 0.5


# A box on a vertical slide that stops after a given drop (a joint limit): a grasp that slips that far
# during the lift and then holds.
_STOPPING_BOX = """
<mujoco>
  <option timestep="0.004" gravity="0 0 0"/>
  <worldbody>
    <body name="hand" pos="0 0 0.1"/>
    <body name="box">
      <joint type="slide" axis="0 0 1" limited="true" range="-{drop} 0"/>
      <geom type="box" size="0.02 0.02 0.02" mass="0.4" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize(
    ("drop", "outcome"), [(0.5 * ROBWORK_SUCCESS_SLIP, "success"), (1.5 * ROBWORK_SUCCESS_SLIP, "slipped")]
)
def test_a_lift_that_slips_less_than_1_cm_is_a_success_and_more_is_slipped(drop, outcome):
    model = mujoco.MjModel.from_xml_string(_STOPPING_BOX.format(drop=drop))
    data = mujoco.MjData(model)
    box = model.body("box").id
    scene = SimpleNamespace(model=model, data=data, object_body=box, object_mass=float(model.body_subtreemass[box]))
    touching = np.arange(1)
    stage = HoldStage(scene, lambda n: mujoco.mj_step(model, data, nstep=n), lambda: (touching, touching, touching))  # type: ignore[arg-type]
    mujoco.mj_forward(model, data)
    result = stage.lift(model.body("hand").id)
    assert result is not None and result.outcome == outcome
    assert result.slip == pytest.approx(drop, abs=0.002)  # it stopped at the limit (a soft one)


STRICT_MAX_ROTATION = math.radians(15.0)  # kamlog's strict test: an object turned 15° in the hand is lost
STRICT_MAX_SLIP = 0.02  # m

# A box on a damped hinge through its centre (the grasp point), spun about z: it turns without its
# grasp point moving, and the damping stops it near ω₀ I / c ≈ 22°: between the limit and twice it.
_SPINNING_BOX = """
<mujoco>
  <option timestep="0.004" gravity="0 0 0"/>
  <worldbody>
    <site name="grasp" pos="0 0 0"/>
    <body name="box">
      <joint type="hinge" axis="0 0 1" damping="0.001"/>
      <geom type="box" size="0.02 0.02 0.02" mass="0.4"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_the_strict_test_drops_an_object_that_turns_past_15_degrees_without_slipping():
    stage, scene, _ = _box_stage(_SPINNING_BOX)
    model, data = scene.model, scene.data
    inertia = float(model.body_inertia[scene.object_body][2])
    data.qvel[0] = math.radians(22.0) * 0.001 / inertia  # ω₀ for a total turn of 22°
    mujoco.mj_forward(model, data)
    result = stage.strict()
    assert result is not None and not result.held
    assert result.slip < 1e-9 < STRICT_MAX_SLIP  # the grasp point stays where it was
    assert STRICT_MAX_ROTATION <= result.rotation < STRICT_MAX_ROTATION + math.radians(1.0)

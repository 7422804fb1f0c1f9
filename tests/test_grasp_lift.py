"""The paper's grasp execution (RobWork's lift) and the readings of θ, on designed grasps and
hand-computed poses.

The lift classes (``kamlog.sim.hold.HoldStage.lift``) are checked on the designed precision
grasps of ``test_grasp``: each holds at the catalogue mass (``success``); the pan-handle pinch, made
3× heavier, turns in the pinch by centimetres while the pads keep touching it (``slipped``); made 8×
heavier it falls out of the hand (``dropped``). The masses were chosen by the physics of the pinch
(a scan of 1–40× the mass, /work notes in the commit), far from the class boundaries: the slip at 3×
is 7.8 cm (boundary 1 cm), and at 8× every contact is gone.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_grasp import DESIGNED, PAN_HANDLE, PLATE_LIP_CENTRIC

from kamlog.errors import KamlogError
from kamlog.sim.grasp import MIN_GWS, GraspEvaluator
from kamlog.sim.hold import LIFT_SUCCESS_SLIP
from kamlog.sim.objects import load_object


def heavier(name: str, factor: float):
    obj = load_object(name)
    return dataclasses.replace(
        obj, mass=obj.mass * factor, inertia=None if obj.inertia is None else np.asarray(obj.inertia) * factor
    )


@pytest.mark.parametrize(("name", "preshape", "pose"), DESIGNED)
def test_designed_grasps_lift_with_success(name, preshape, pose):
    result = GraspEvaluator(load_object(name), preshape=preshape, hold_profile="lift").evaluate(np.array(pose))
    assert result.feasible and result.reason == "feasible"
    assert result.lift_outcome == "success" and result.lift_slip < LIFT_SUCCESS_SLIP
    assert result.strict_outcome == "held"  # recorded beside it (record_both)


def test_a_heavier_pan_slips_in_the_handle_pinch():
    ev = GraspEvaluator(heavier("pan", 3.0), preshape="parallel", hold_profile="lift")
    result = ev.evaluate(np.array(PAN_HANDLE))
    assert result.lift_outcome == "slipped" and result.lift_slip > 3 * LIFT_SUCCESS_SLIP
    assert result.feasible  # success+slipped is the default rule (RobWork's documentation)
    strict_rule = GraspEvaluator(
        heavier("pan", 3.0), preshape="parallel", hold_profile="lift", feasible_outcomes="success"
    ).evaluate(np.array(PAN_HANDLE))
    assert not strict_rule.feasible and strict_rule.reason == "slipped"
    assert strict_rule.log_density == pytest.approx(math.log(strict_rule.mu_prime))
    assert result.strict_outcome == "dropped"  # the push test is harder than the lift


def test_the_strict_profile_rejects_the_heavier_pan_that_the_lift_keeps():
    """The pinch that slips 7.8 cm in the lift (feasible under success+slipped) fails the push test;
    with ``hold_profile="strict"`` that decides the evaluation: infeasible, reason ``dropped``."""
    pose = np.array(PAN_HANDLE)
    strict = GraspEvaluator(heavier("pan", 3.0), preshape="parallel", hold_profile="strict").evaluate(pose)
    assert strict.epsilon >= MIN_GWS  # a candidate until the hold stage
    assert strict.strict_outcome == "dropped" and not strict.feasible and strict.reason == "dropped"
    assert strict.lift_outcome == "slipped"  # recorded beside it: the lift alone would have kept it
    assert strict.log_density == pytest.approx(math.log(strict.mu_prime))
    alone = GraspEvaluator(heavier("pan", 3.0), preshape="parallel", hold_profile="strict", record_both=False)
    result = alone.evaluate(pose)
    assert not result.feasible and result.reason == "dropped" and result.lift_outcome is None


def test_a_much_heavier_pan_is_dropped():
    result = GraspEvaluator(heavier("pan", 8.0), preshape="parallel", hold_profile="lift").evaluate(
        np.array(PAN_HANDLE)
    )
    assert result.lift_outcome == "dropped" and not result.feasible and result.reason == "dropped"
    assert result.epsilon >= MIN_GWS  # it was a candidate: closing and ε passed


def test_the_second_hold_test_starts_from_the_same_state_as_it_would_alone():
    plate = load_object("plate")
    pose = np.array(PLATE_LIP_CENTRIC)
    both = GraspEvaluator(plate, hold_profile="lift").evaluate(pose)
    strict_alone = GraspEvaluator(plate, hold_profile="strict", record_both=False).evaluate(pose)
    lift_alone = GraspEvaluator(plate, hold_profile="lift", record_both=False).evaluate(pose)
    assert both.hold_displacement == strict_alone.hold_displacement
    assert both.hold_rotation == strict_alone.hold_rotation
    assert both.lift_slip == lift_alone.lift_slip and both.lift_rotation == lift_alone.lift_rotation
    assert lift_alone.strict_outcome is None and strict_alone.lift_outcome is None
    # the strict profile decides by the push test and records the lift beside it
    strict_first = GraspEvaluator(plate, hold_profile="strict").evaluate(pose)
    assert strict_first.lift_slip == lift_alone.lift_slip and strict_first.feasible


def test_overlapped_quality_gives_the_same_lift_evaluations():
    plate = load_object("plate")
    seq = GraspEvaluator(plate, overlap_quality=False)
    ovl = GraspEvaluator(plate, overlap_quality=True)
    rng = np.random.default_rng(7)
    rim = plate.rim_points
    poses = [np.array(PLATE_LIP_CENTRIC)]
    for _ in range(60):
        q = rng.normal(size=4)
        poses.append(np.concatenate([rim[rng.integers(len(rim))] + rng.normal(0, 0.01, 3), q / np.linalg.norm(q)]))
    for x in poses:
        assert seq.evaluate(x) == ovl.evaluate(x)


def _looking(direction):
    return Rotation.align_vectors([direction], [[0.0, 0.0, 1.0]])[0].as_quat(scalar_first=True)


@pytest.mark.parametrize("reading", ["from_rim", "to_rim"])
def test_theta_readings_on_hand_computed_poses(reading):
    plate = load_object("plate")
    ev = GraspEvaluator(plate, rim_angle=reading)
    rim = plate.rim_points[np.argmax(plate.rim_points[:, 0])]
    out = np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)
    p = rim + 0.2 * out  # 20 cm out along the diagonal, inside the reach box
    nearest = plate.rim_points[np.argmin(np.linalg.norm(plate.rim_points - p, axis=1))]
    u = (p - nearest) / np.linalg.norm(p - nearest)  # unit p − r
    d = float(np.linalg.norm(p - nearest))
    side = np.cross(u, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    for approach, theta_from in (
        (-u, math.pi),
        (u, 0.0),
        (side, math.pi / 2),
        (math.cos(0.4) * -u + math.sin(0.4) * side, math.pi - 0.4),
    ):
        r = ev.evaluate(np.concatenate([p, _looking(approach)]))
        assert not r.feasible and r.rim_distance == pytest.approx(d)
        theta = theta_from if reading == "from_rim" else math.pi - theta_from
        assert r.rim_angle == pytest.approx(theta, abs=1e-6)
        assert r.mu_prime == pytest.approx(MIN_GWS / (1.0 + d * (math.pi - theta)))
    # pointing at the rim point is best under from_rim, pointing away from it under to_rim
    at = ev.evaluate(np.concatenate([p, _looking(-u)])).mu_prime
    away = ev.evaluate(np.concatenate([p, _looking(u)])).mu_prime
    assert (at > away) == (reading == "from_rim")
    assert max(at, away) == pytest.approx(MIN_GWS)


@pytest.mark.parametrize(
    "kwargs",
    [dict(hold_profile="push"), dict(rim_angle="away"), dict(contact_model="hard"), dict(feasible_outcomes="slipped")],
)
def test_unknown_readings_are_refused(kwargs):
    with pytest.raises(KamlogError, match=next(iter(kwargs))):
        GraspEvaluator(load_object("plate"), **kwargs)

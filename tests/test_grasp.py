"""Grasp evaluation on the catalogue objects: designed precision grasps are feasible and hold, bad
poses fail for the right reason, the rim heuristic behaves as the paper defines it, and evaluations
are deterministic on one compiled model.

How the designed grasps were found (the poses are kept as constants so that the test is exact): a
pinch across a thin wall puts the wall between the thumb pad and the two finger pads with the pads
lying flat on it. For a wall point c with unit wall normal n (pointing to the fingers' side) and an
approach direction a tangent to the wall, the grasp frame is at c − x_mid·n − s·a with palm axes
(x, y, z) = (n, a × n, a): the parallel preshape's pads meet at palm x = x_mid = −9.5 mm, and s (the
depth of the wall point beyond the grasp frame) was scanned over 30–65 mm. Such poses were generated
along the plate's lip, the pitcher's top rim and the pan's handle (there with the handle along the
palm y axis, so that the two fingers straddle it along its length, the thumb on the other side; for
the centric tripod, with the palm axis along the handle), evaluated, and the feasible ones were ranked
by how many of 10 random perturbations (1 mm, 1°) stayed feasible. The poses below were feasible under
all of them and, rounded to 0.1 mm, stay feasible under every ±0.5 mm / ±0.5° single-axis perturbation
(checked below).
"""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kamlog.sim.grasp as grasp_module
from kamlog.errors import KamlogError
from kamlog.evaluation import REASONS as EVALUATION_REASONS
from kamlog.sim.contacts import FORCE_THRESHOLD
from kamlog.sim.grasp import MIN_GWS, GraspEvaluator
from kamlog.sim.objects import load_object
from kamlog.sim.poses import normalise_pose, random_poses

# Plate, centric preshape: across the lip at the −x side (wall point on the upper face at r = 0.110 m,
# approach down the slope towards the centre, fingers under the plate, thumb on top, s = 50 mm).
PLATE_LIP_CENTRIC = (-0.1644, -0.0016, 0.0276, 0.576, -0.0051, 0.8174, -0.0072)
# Plate, parallel preshape: the same construction at the +y side.
PLATE_LIP_PARALLEL = (-0.0001, 0.1654, 0.0279, 0.4022, 0.5744, 0.5815, -0.4124)
# Pitcher, parallel preshape: across the wall 25 mm below the top rim at 135°, approach straight
# down, fingers outside, thumb inside, s = 30 mm.
PITCHER_RIM = (-0.0547, 0.0547, 0.245, 0.0, 0.3827, 0.9239, 0.0)
# Pan, parallel preshape: on the handle 10 % of its length out from the wall, pinched vertically
# (fingers under the handle, thumb on top), the hand coming from +y with the handle along the palm
# y axis, s = 45 mm.
PAN_HANDLE = (0.1462, 0.045, 0.0284, 0.5417, 0.5417, 0.4545, -0.4545)
# Pan, centric preshape: a tripod around the middle of the handle, approaching along the handle from
# its free end (palm axis = handle axis), so that all three pads lie along the handle, s = 20 mm.
PAN_HANDLE_TRIPOD = (0.2279, 0.0, 0.0525, 0.0, 0.766, 0.0, -0.6428)

DESIGNED = [
    ("plate", "centric", PLATE_LIP_CENTRIC),
    ("plate", "parallel", PLATE_LIP_PARALLEL),
    ("pitcher", "parallel", PITCHER_RIM),
    ("pan", "parallel", PAN_HANDLE),
    ("pan", "centric", PAN_HANDLE_TRIPOD),
]
REASONS = set(EVALUATION_REASONS) - {"analytic"}  # what a grasp evaluation may give

_EVALUATORS: dict[tuple[str, str], GraspEvaluator] = {}


def evaluator(name: str, preshape: str = "centric") -> GraspEvaluator:
    """One evaluator per (object, preshape) for the whole module: compiling is the expensive part."""
    key = (name, preshape)
    if key not in _EVALUATORS:
        _EVALUATORS[key] = GraspEvaluator(load_object(name), preshape=preshape)
    return _EVALUATORS[key]


@pytest.mark.parametrize(("name", "preshape", "pose"), DESIGNED)
def test_designed_precision_grasp_is_feasible_and_holds(name, preshape, pose):
    ev = evaluator(name, preshape)
    result = ev.evaluate(np.array(pose))
    assert result.reason == "feasible" and result.feasible
    assert result.epsilon >= MIN_GWS
    assert result.log_density == pytest.approx(math.log(result.epsilon))
    assert result.mu_prime is None
    assert result.hold_displacement < 0.02 and result.hold_rotation < math.radians(15)
    assert result.simulated and result.sim_steps > 0 and len(result.joint_angles) == 8
    assert {c.link for c in result.contacts} == {"distal"}
    assert len({c.finger for c in result.contacts}) >= 2
    for c in result.contacts:
        assert np.linalg.norm(c.normal) == pytest.approx(1.0)
        assert c.normal_force >= FORCE_THRESHOLD
    assert np.linalg.norm(result.pose[3:]) == pytest.approx(1.0) and result.pose[3] >= 0


@pytest.mark.parametrize(("name", "preshape", "pose"), DESIGNED)
def test_designed_grasps_are_not_knife_edges(name, preshape, pose):
    ev = evaluator(name, preshape)
    x = np.array(pose)
    for axis in range(3):
        for sign in (1.0, -1.0):
            shifted = x.copy()
            shifted[axis] += sign * 0.0005
            assert ev.evaluate(shifted).feasible, ("shift", axis, sign)
            turn = np.zeros(3)
            turn[axis] = sign * math.radians(0.5)
            q = (Rotation.from_rotvec(turn) * Rotation.from_quat(x[3:], scalar_first=True)).as_quat(scalar_first=True)
            assert ev.evaluate(np.concatenate([x[:3], q])).feasible, ("turn", axis, sign)


def test_hold_test_can_be_disabled():
    ev = GraspEvaluator(load_object("plate"), preshape="centric", hold_test=False)
    result = ev.evaluate(np.array(PLATE_LIP_CENTRIC))
    assert result.feasible and result.hold_displacement is None and result.hold_rotation is None
    held = evaluator("plate", "centric").evaluate(np.array(PLATE_LIP_CENTRIC))
    assert result.epsilon == held.epsilon and result.contacts == held.contacts
    assert result.sim_steps < held.sim_steps


@pytest.mark.parametrize("name", ["plate", "pan", "pitcher"])
def test_far_pose_is_out_of_reach_with_a_small_positive_mu_prime(name):
    ev = evaluator(name)
    # Just inside the far corner of the reach box, approaching along +x, away from the object.
    corner = np.asarray(load_object(name).reach_box[1]) - 0.005
    result = ev.evaluate(np.concatenate([corner, [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]]))
    assert result.reason == "out_of_reach" and not result.feasible
    assert 0.0 < result.mu_prime < MIN_GWS
    assert result.log_density == pytest.approx(math.log(result.mu_prime))
    assert result.rim_distance > 0.2 and 0.0 <= result.rim_angle <= math.pi
    assert result.sim_steps == 0 and not result.simulated


@pytest.mark.parametrize("name", ["plate", "pitcher"])
def test_outside_the_reach_box_the_target_is_zero(name):
    ev = evaluator(name)
    low, high = (np.asarray(b) for b in load_object(name).reach_box)
    for position in (high + 0.001, low - 0.001, [0.0, 0.0, high[2] + 0.5]):
        result = ev.evaluate(np.concatenate([position, [1.0, 0.0, 0.0, 0.0]]))
        assert result.reason == "outside_reach_box" and result.log_density == -math.inf
        assert not result.feasible and result.mu_prime is None and result.sim_steps == 0


@pytest.mark.parametrize("preshape", ["centric", "parallel", "cylindrical"])
def test_reach_box_margin_covers_every_fingertip_position(preshape):
    """No fingertip (distal link) point gets farther from the grasp frame than REACH while closing,
    so a grasp frame outside the reach box cannot make a fingertip contact: the box loses no
    feasible grasp. The margin is also not much larger than needed (it is the target's support)."""
    from kamlog.sim.objects import REACH

    ev = evaluator("plate", preshape)
    m, d = ev.model, ev.data
    distal = [
        i for i in ev.scene.hand_geoms if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[i]).endswith("3")
    ]
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "grasp_frame")
    reach = 0.0
    for _ in ev.closing_postures():
        reach = max(
            reach,
            float(np.max(np.linalg.norm(d.geom_xpos[distal] - d.site_xpos[site], axis=1) + m.geom_rbound[distal])),
        )
    assert len(distal) >= 3
    assert reach <= REACH < reach + 0.03


@pytest.mark.parametrize("name", ["plate", "pan", "pitcher"])
def test_pose_through_the_object_collides(name):
    obj = load_object(name)
    ev = evaluator(name)
    # grasp frame at the centre of mass, approaching straight down: the open fingers reach 7 cm past
    # the grasp frame and spread wider than the pitcher, so they cut through floor or wall.
    result = ev.evaluate(np.concatenate([obj.com, [0.0, 1.0, 0.0, 0.0]]))
    assert result.reason == "collision" and not result.feasible
    assert result.sim_steps == 0 and 0.0 < result.mu_prime <= MIN_GWS


def test_mu_prime_grows_as_the_hand_approaches_a_rim_pointing_at_it():
    obj = load_object("plate")
    ev = evaluator("plate")
    rim = obj.rim_points[np.argmax(obj.rim_points[:, 0])]  # outer lip at +x
    out = np.array([1.0, 0.0, 0.5]) / math.sqrt(1.25)
    off_axis = 0.3  # rad between the approach and the line to the rim point
    approach = Rotation.from_rotvec([0.0, off_axis, 0.0]).apply(-out)
    quat = Rotation.align_vectors([approach], [[0.0, 0.0, 1.0]])[0].as_quat(scalar_first=True)
    results = [ev.evaluate(np.concatenate([rim + s * out, quat])) for s in (0.15, 0.12, 0.09, 0.06)]
    assert all(not r.feasible for r in results)
    mu = [r.mu_prime for r in results]
    assert all(a < b for a, b in itertools.pairwise(mu)), mu
    assert all(a > b for a, b in itertools.pairwise(r.rim_distance for r in results))
    for r, s in zip(results, (0.15, 0.12, 0.09, 0.06), strict=True):
        assert r.rim_distance == pytest.approx(s, abs=1e-3)
        assert r.rim_angle == pytest.approx(math.pi - off_axis, abs=0.03)  # the cloud's nearest rim point
        assert r.mu_prime == pytest.approx(MIN_GWS / (1 + r.rim_distance * (math.pi - r.rim_angle)))
    # pointing straight at the rim point is the best an infeasible pose can score; pointing away the worst
    p = rim + 0.14 * out
    nearest = obj.rim_points[np.argmin(np.linalg.norm(obj.rim_points - p, axis=1))]
    towards = (nearest - p) / np.linalg.norm(nearest - p)
    at = Rotation.align_vectors([towards], [[0.0, 0.0, 1.0]])[0].as_quat(scalar_first=True)
    away = Rotation.align_vectors([-towards], [[0.0, 0.0, 1.0]])[0].as_quat(scalar_first=True)
    pointing = ev.evaluate(np.concatenate([p, at]))
    turned = ev.evaluate(np.concatenate([p, away]))
    assert pointing.mu_prime == pytest.approx(MIN_GWS) and pointing.rim_angle == pytest.approx(math.pi)
    assert turned.rim_angle == pytest.approx(0.0, abs=1e-6)
    assert turned.mu_prime == pytest.approx(MIN_GWS / (1 + turned.rim_distance * math.pi))


def test_same_pose_twice_gives_identical_evaluations():
    ev = evaluator("plate", "centric")
    first = ev.evaluate(np.array(PLATE_LIP_CENTRIC))
    ev.evaluate(np.array(PLATE_LIP_PARALLEL))  # a different grasp in between must leave no trace
    again = ev.evaluate(np.array(PLATE_LIP_CENTRIC))
    fresh = GraspEvaluator(load_object("plate"), preshape="centric").evaluate(np.array(PLATE_LIP_CENTRIC))
    assert first == again == fresh


def test_model_is_compiled_once_per_evaluator(monkeypatch):
    calls = []
    real = grasp_module.build_scene
    monkeypatch.setattr(grasp_module, "build_scene", lambda *a, **k: calls.append(1) or real(*a, **k))
    obj = load_object("plate")
    ev = GraspEvaluator(obj)
    model = ev.model
    poses = random_poses(np.random.default_rng(3), 40, obj)
    reasons = {ev.evaluate(x).reason for x in poses} | {ev.evaluate(np.array(PLATE_LIP_CENTRIC)).reason}
    assert len(calls) == 1 and ev.model is model and ev.scene.model is model
    assert reasons <= REASONS


def test_random_poses_in_the_reach_box_give_known_reasons_and_valid_mu_prime():
    obj = load_object("pitcher")
    ev = evaluator("pitcher")
    for x in random_poses(np.random.default_rng(11), 60, obj):
        r = ev.evaluate(x)
        assert r.reason in REASONS
        if not r.feasible:
            assert 0.0 < r.mu_prime <= MIN_GWS and r.log_density == pytest.approx(math.log(r.mu_prime))


@pytest.mark.parametrize(
    "x",
    [
        [0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.3, 1e-14, 0.0, 0.0, 0.0],
        [np.nan, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.3, np.inf, 0.0, 0.0, 0.0],
    ],
)
def test_invalid_pose_has_minus_infinite_log_density(x):
    r = evaluator("plate").evaluate(np.array(x))
    assert r.reason == "invalid_pose" and not r.feasible and r.log_density == -math.inf
    assert r.mu_prime is None and r.sim_steps == 0


def test_divergence_is_returned_as_a_reason(monkeypatch):
    ev = GraspEvaluator(load_object("plate"), preshape="centric")
    real = mujoco.mj_step

    def poisoned(m, d, nstep=1):
        real(m, d, nstep=nstep)
        d.qvel[:] = np.nan

    monkeypatch.setattr(grasp_module.mujoco, "mj_step", poisoned)
    r = ev.evaluate(np.array(PLATE_LIP_CENTRIC))
    assert r.reason == "diverged" and not r.feasible and r.log_density == -math.inf
    assert r.sim_steps > 0
    monkeypatch.undo()
    assert ev.evaluate(np.array(PLATE_LIP_CENTRIC)).feasible  # the next evaluation starts clean


def test_bad_arguments_are_user_errors():
    obj = load_object("plate")
    with pytest.raises(KamlogError, match="preshape"):
        GraspEvaluator(obj, preshape="spherical")
    with pytest.raises(KamlogError, match="mu"):
        GraspEvaluator(obj, mu=0.0)


def test_normalise_pose_gives_unit_quaternion_with_non_negative_w():
    pos, quat = normalise_pose(np.array([0.1, 0.2, 0.3, -2.0, 0.0, 2.0, 0.0]))
    assert np.allclose(pos, [0.1, 0.2, 0.3])
    assert np.allclose(quat, [1.0, 0.0, -1.0, 0.0] / np.sqrt(2.0))
    assert normalise_pose(np.zeros(7)) is None
    assert normalise_pose(np.zeros(6)) is None


def test_random_poses_are_uniform_in_the_reach_box_and_reproducible():
    obj = load_object("plate")
    poses = random_poses(np.random.default_rng(5), 4000, obj)
    low, high = obj.reach_box
    assert poses.shape == (4000, 7)
    assert np.all(poses[:, :3] >= low) and np.all(poses[:, :3] <= high)
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0) and np.all(poses[:, 3] >= 0)
    # uniform on SO(3): E[w²] = E[x²] = 1/4 for a uniform unit quaternion (sd of the mean ≈ 0.003)
    assert np.allclose((poses[:, 3:] ** 2).mean(axis=0), 0.25, atol=0.015)
    # uniform positions: each coordinate's mean is the box centre (sd of the mean = width/√(12·n))
    width = high - low
    assert np.all(np.abs(poses[:, :3].mean(axis=0) - (low + high) / 2) < 4 * width / math.sqrt(12 * 4000))
    assert np.array_equal(poses, random_poses(np.random.default_rng(5), 4000, obj))


def test_closing_on_air_is_decided_without_stepping_and_agrees_with_full_dynamics(monkeypatch):
    """The kinematic sweep calls no_contact only where closing from the open preshape touches nothing."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from bench_sim import near_rim_poses

    obj = load_object("plate")
    ev = evaluator("plate")
    poses = near_rim_poses(np.random.default_rng(2), 200, obj.rim_points)
    swept = [ev.evaluate(x) for x in poses]
    on_air = [x for x, r in zip(poses, swept, strict=True) if r.reason == "no_contact" and r.sim_steps == 0]
    assert len(on_air) >= 5
    assert all(not r.simulated and not r.contacts for r in swept if r.reason == "no_contact" and r.sim_steps == 0)
    full = GraspEvaluator(obj, preshape="centric")
    monkeypatch.setattr(full, "_free_progress", lambda: 0.0)  # dynamics from the open preshape
    for x in on_air:
        r = full.evaluate(x)
        assert r.reason == "no_contact" and r.sim_steps > 0


def test_quaternion_length_changes_only_the_radial_factor():
    """The pose is (x, q/‖q‖); the chain's log density adds log h(‖q‖), h peaked at ‖q‖ = 1, so a
    Gaussian-proposal chain cannot drift along ‖q‖ (where π is flat) while the pose marginal stays π."""
    from kamlog.sim.grasp import QUAT_NORM_SD

    ev = evaluator("plate", "centric")
    unit = np.array(PLATE_LIP_CENTRIC)
    unit[3:] /= np.linalg.norm(unit[3:])
    base = ev.evaluate(unit)
    for scale in (0.8, 1.3, -1.0):
        x = unit.copy()
        x[3:] *= scale
        r = ev.evaluate(x)
        # (normalising q·s differs from q in the last bits, which the contact dynamics may amplify a little)
        assert r.reason == base.reason and r.pose == pytest.approx(base.pose, abs=1e-12)
        assert r.epsilon == pytest.approx(base.epsilon, rel=1e-3)
        radial = -0.5 * ((abs(scale) - 1.0) / QUAT_NORM_SD) ** 2
        assert r.log_density - math.log(r.epsilon) == pytest.approx(radial, abs=1e-9)
    far = unit.copy()
    far[:3] = np.asarray(load_object("plate").reach_box[1]) - 0.005
    assert ev.evaluate(far).log_density == pytest.approx(math.log(ev.evaluate(far).mu_prime))


def test_overlapped_quality_gives_the_sequential_evaluations():
    """overlap_quality moves the ε hull to a thread and runs the hold test speculatively; every field
    of every evaluation must stay the sequential one, including low-quality grasps whose
    speculative hold test is abandoned."""
    rng = np.random.default_rng(11)
    base = np.array(PLATE_LIP_CENTRIC)
    poses = [base]
    for _ in range(30):
        x = base.copy()
        x[:3] += rng.normal(0.0, 0.003, 3)
        x[3:] = (
            Rotation.from_rotvec(rng.normal(0.0, 0.05, 3)) * Rotation.from_quat(base[3:], scalar_first=True)
        ).as_quat(scalar_first=True)
        poses.append(x)
    sequential = evaluator("plate")
    overlapped = GraspEvaluator(load_object("plate"), overlap_quality=True)
    expected = [sequential.evaluate(x) for x in poses]
    assert {"feasible", "low_quality"} <= {e.reason for e in expected}
    assert [overlapped.evaluate(x) for x in poses] == expected

"""The approach stage (kamlog/sim/approach.py): the search on a synthetic wall, designed plate poses,
determinism, and the recorded fields and config keys."""

import json
import math

import numpy as np
import pytest

from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import read
from kamlog.runner import run
from kamlog.sim.approach import TOLERANCE, ApproachSettings, approach_travel
from kamlog.sim.grasp import GraspEvaluator
from kamlog.sim.objects import load_object
from kamlog.sim.poses import quat_to_matrix

# Plate, centric preshape: 5 cm short of where the open hand first touches the plate, the grasp frame
# 12 mm from a rim point and aimed at it (θ ≈ 2.77 rad). Executed where it stands the hand closes on
# air; moved 5 cm forward it pinches the plate (ε ≈ 0.032). From a 5000-iteration forward-approach run.
SHORT_OF_PLATE = np.array([-0.0531, -0.13024, 0.02821, 0.06843, -0.19062, -0.71688, -0.66713])
STANDOFF = ApproachSettings().standoff

_EVALUATORS: dict[str, GraspEvaluator] = {}


def evaluator(kind: str) -> GraspEvaluator:
    if kind not in _EVALUATORS:
        _EVALUATORS[kind] = GraspEvaluator(load_object("plate"), approach=ApproachSettings(kind))
    return _EVALUATORS[kind]


def moved(x: np.ndarray, s: float) -> np.ndarray:
    """``x`` moved by ``s`` along its approach axis."""
    y = x.copy()
    y[:3] += s * quat_to_matrix(x[3:] / np.linalg.norm(x[3:]))[:, 2]
    return y


def wall(start: float, end: float = math.inf, calls: list | None = None):
    """A synthetic object occupying travels [start, end] along the approach axis."""

    def collides(s: float) -> bool:
        if calls is not None:
            calls.append(s)
        return start <= s <= end

    return collides


# ------------------------------------------------------------------ the search alone


def test_forward_stops_standoff_short_of_the_first_contact():
    settings = ApproachSettings("forward", max_travel=0.3, step=0.005, standoff=0.002)
    assert approach_travel(settings, wall(0.0513)) == pytest.approx(0.0513 - 0.002, abs=TOLERANCE)


def test_contact_retreats_to_standoff_behind_the_free_side():
    settings = ApproachSettings("contact", standoff=0.002)
    # colliding at g, free again 37 mm behind it
    assert approach_travel(settings, wall(-0.037, 0.2)) == pytest.approx(-0.037 - 0.002, abs=TOLERANCE)


def test_forward_does_not_move_a_colliding_pose_and_none_never_checks():
    assert approach_travel(ApproachSettings("forward"), wall(-0.1, 0.1)) == 0.0
    calls: list = []
    assert approach_travel(ApproachSettings("none"), wall(0.01, calls=calls)) == 0.0
    assert calls == []


def test_nothing_within_the_travel_or_never_free_leaves_the_pose():
    settings = ApproachSettings("contact", max_travel=0.1)
    assert approach_travel(settings, wall(0.1001)) == 0.0  # the wall lies beyond the longest move
    assert approach_travel(settings, wall(-0.1001, 1.0)) == 0.0  # still colliding after the longest retreat
    calls: list = []
    approach_travel(ApproachSettings("forward", max_travel=0.1, step=0.03), wall(1.0, calls=calls))
    assert calls[-1] == pytest.approx(0.1)  # the last step is clipped to max_travel (not 0.12)


@pytest.mark.parametrize(
    "changes", [dict(kind="sideways"), dict(step=0.0), dict(max_travel=-1.0), dict(standoff=math.nan)]
)
def test_bad_settings_are_user_errors(changes):
    with pytest.raises(KamlogError):
        ApproachSettings(**changes)


# ------------------------------------------------------------------ on the plate


@pytest.mark.parametrize("kind", ["forward", "contact"])
def test_hand_short_of_a_rim_moves_until_it_touches_and_grasps(kind):
    ev = evaluator(kind)
    assert evaluator("none").evaluate(SHORT_OF_PLATE).reason == "no_contact"
    _, d, theta = ev.rim_heuristic(
        SHORT_OF_PLATE[:3], quat_to_matrix(SHORT_OF_PLATE[3:] / np.linalg.norm(SHORT_OF_PLATE[3:]))
    )
    assert d < 0.02 and theta > 2.7  # aimed at a rim point
    r = ev.evaluate(SHORT_OF_PLATE)
    assert r.reason == "feasible" and r.epsilon > 0.02
    assert 0.045 < r.approach_travel < 0.055
    executed = np.array(r.executed_pose)
    np.testing.assert_allclose(executed, moved(np.array(r.pose), r.approach_travel), atol=1e-12)
    # the executed open hand is free and within the stand-off (+ the bisection's tolerance) of touching
    none = evaluator("none")
    assert none.evaluate(executed).reason != "collision"
    assert none.evaluate(moved(executed, STANDOFF + 2 * TOLERANCE)).reason == "collision"
    # π(g) is the executed grasp's quality; the chain's state, and μ' if it had failed, stay g's
    assert r.pose == tuple(SHORT_OF_PLATE[:3].tolist()) + r.pose[3:]


def test_pose_in_collision_retreats_under_contact_and_is_rejected_under_forward():
    inside = moved(SHORT_OF_PLATE, 0.07)  # 2 cm past the first touch
    rejected = evaluator("forward").evaluate(inside)
    assert rejected.reason == "collision" and rejected.approach_travel == 0.0
    assert rejected.executed_pose == rejected.pose and rejected.mu_prime is not None
    r = evaluator("contact").evaluate(inside)
    assert -0.025 < r.approach_travel < -0.015
    assert r.reason == "feasible"
    assert evaluator("none").evaluate(np.array(r.executed_pose)).reason != "collision"


@pytest.mark.parametrize("kind", ["forward", "contact"])
def test_same_pose_always_gives_the_same_evaluation(kind):
    ev = evaluator(kind)
    rng = np.random.default_rng(3)
    poses = [SHORT_OF_PLATE, moved(SHORT_OF_PLATE, 0.07)] + [
        moved(SHORT_OF_PLATE, s) + np.r_[rng.normal(0, 0.01, 3), rng.normal(0, 0.05, 4)] for s in (-0.1, 0.0, 0.1)
    ]
    first = [ev.evaluate(x) for x in poses]
    again = [ev.evaluate(x) for x in reversed(poses)][::-1]
    assert first == again
    assert any(r.approach_travel > 0 for r in first)
    assert any(r.approach_travel < 0 for r in first) == (kind == "contact")


# ------------------------------------------------------------------ recorded


def test_none_records_the_proposal_as_executed_and_the_config_records_the_reading(tmp_path):
    config = RunConfig(iterations=40, burn_in=10, rng_seed=5, initial_history_size=300, approach="none")
    rec = read(run(config, tmp_path / "none.mcap").path)
    evaluations = rec["/sim/evaluation"]
    proposals = rec["/sampler/proposal"]["proposed_pose"].to_list()
    assert evaluations["approach_travel"].to_list() == [0.0] * 40
    for executed, proposed in zip(evaluations["executed_pose"].to_list(), proposals, strict=True):
        assert executed is None or executed == pytest.approx(proposed, abs=1e-12)
    stored = json.loads(rec["/run/config"]["config"][0])
    assert stored["approach"] == "none" and stored["approach_step"] == 0.005
    moved_run = read(run(config.replace(approach="contact"), tmp_path / "contact.mcap").path)
    assert json.loads(moved_run["/run/config"]["config"][0])["approach"] == "contact"


@pytest.mark.parametrize(
    "changes", [dict(approach="sideways"), dict(approach_step=0.0), dict(approach_standoff=-0.001)]
)
def test_bad_approach_config_is_a_user_error(changes):
    with pytest.raises(KamlogError):
        RunConfig(**changes)


def test_replay_draws_the_hand_where_executed_and_the_proposed_hand_where_proposed(tmp_path):
    from test_replay import Rrd

    from kamlog.analysis import replay
    from kamlog.views.hand import palm_transforms

    config = RunConfig(
        sampler="rw", iterations=150, burn_in=0, rng_seed=4, initial_history_size=300, approach="forward"
    )
    path = run(config, tmp_path / "forward.mcap").path
    rec = read(path)
    evaluations = rec["/sim/evaluation"]
    moved_rows = [i for i, t in enumerate(evaluations["approach_travel"].to_list()) if t != 0.0]
    assert moved_rows
    rrd = Rrd(replay(path))
    hand = rrd.temporal("/sim/evaluation/hand").column("Transform3D:translation").to_pylist()
    proposed = rrd.temporal("/sim/evaluation/proposed_hand").column("Transform3D:translation").to_pylist()
    strips = rrd.temporal("/sim/evaluation/approach").column("LineStrips3D:strips").to_pylist()
    executed = np.array(evaluations["executed_pose"].to_list()[moved_rows[0]])
    proposal = np.array(rec["/sampler/proposal"]["proposed_pose"].to_list()[moved_rows[0]])
    i = moved_rows[0]
    np.testing.assert_allclose(hand[i][0], palm_transforms(executed[None], 0.15)[0][0], atol=1e-6)
    np.testing.assert_allclose(proposed[i][0], palm_transforms(proposal[None], 0.15)[0][0], atol=1e-6)
    assert len(strips[i]) == 1 and all(len(strips[j] or []) == 0 for j in range(150) if j not in moved_rows)

"""The grasp evaluation as a list of stages: the list is the one docs/simulation.md names, in order,
and the stage that stops an evaluation gives it its reason, with what the stages before it found."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from kamlog.sim import stages
from kamlog.sim.grasp import GraspEvaluator
from kamlog.sim.objects import load_object

DOC = Path(__file__).resolve().parents[1] / "docs" / "simulation.md"
# The designed plate grasp of tests/test_grasp.py (centric preshape, across the lip): feasible, so
# every stage runs on it.
PLATE_LIP_CENTRIC = (-0.1644, -0.0016, 0.0276, 0.576, -0.0051, 0.8174, -0.0072)
NAMES = [s.__name__ for s in stages.STAGES]


def documented_stages() -> list[str]:
    """The stage names of the numbered list under "One evaluation" in docs/simulation.md."""
    text = DOC.read_text(encoding="utf-8")
    section = text.split("### One evaluation", 1)[1].split("\n### ", 1)[0]
    return re.findall(r"^\d+\. \*\*`(\w+)`\*\*", section, flags=re.MULTILINE)


@pytest.fixture(scope="module")
def plate() -> GraspEvaluator:
    return GraspEvaluator(load_object("plate"))


def watch(ev: GraspEvaluator, monkeypatch, stop_at: str | None = None, reason: str = "test_stop") -> list[str]:
    """Wrap the evaluator's stages so that the returned list names every stage that ran; the stage
    ``stop_at`` does its work and then stops the evaluation with ``reason``."""
    ran: list[str] = []

    def wrap(stage):
        def wrapped(e, a):
            ran.append(stage.__name__)
            stopped = stage(e, a)
            return reason if stopped is None and stage.__name__ == stop_at else stopped

        return wrapped

    monkeypatch.setattr(ev, "_stages", tuple(wrap(s) for s in ev._stages))
    return ran


def test_the_stages_are_the_documented_ones_in_order():
    assert documented_stages() == NAMES
    assert NAMES == [
        "pose",
        "reach_box",
        "reach",
        "approach",
        "open_hand_collision",
        "close",
        "contact_set",
        "epsilon",
        "hold",
        "outcome",
    ]


def test_the_settings_choose_the_list():
    assert stages.stage_list(hold_test=True, overlap_quality=False) == stages.STAGES
    assert stages.stage_list(hold_test=False, overlap_quality=True) == stages.STAGES[:8]
    overlapped = [s.__name__ for s in stages.stage_list(hold_test=True, overlap_quality=True)]
    assert overlapped == [*NAMES[:7], "epsilon_during_hold", "outcome"]


@pytest.mark.parametrize(
    ("x", "stage", "reason"),
    [
        ([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0], "pose", "invalid_pose"),
        ([0.0, 0.0, 5.0, 1.0, 0.0, 0.0, 0.0], "reach_box", "outside_reach_box"),
        # just inside the far corner of the reach box, approaching along +x, away from the plate
        ("far corner", "reach", "out_of_reach"),
        # at the centre of mass, approaching straight down: the open fingers cut through the plate
        ("centre of mass", "open_hand_collision", "collision"),
        (list(PLATE_LIP_CENTRIC), None, "feasible"),
    ],
)
def test_the_stage_that_stops_gives_the_reason(plate, monkeypatch, x, stage, reason):
    obj = load_object("plate")
    if x == "far corner":
        x = [*(np.asarray(obj.reach_box[1]) - 0.005), math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]
    elif x == "centre of mass":
        x = [*obj.com, 0.0, 1.0, 0.0, 0.0]
    ran = watch(plate, monkeypatch)
    result = plate.evaluate(np.array(x, float))
    assert result.reason == reason
    assert ran == (NAMES if stage is None else NAMES[: NAMES.index(stage) + 1])


@pytest.mark.parametrize("stage", NAMES)
def test_a_stop_at_any_stage_is_the_evaluation_s_reason_with_what_was_found(plate, monkeypatch, stage):
    ran = watch(plate, monkeypatch, stop_at=stage)
    result = plate.evaluate(np.array(PLATE_LIP_CENTRIC))
    assert ran == NAMES[: NAMES.index(stage) + 1]
    assert result.reason == "test_stop" and not result.feasible
    assert result.pose is not None  # the pose stage ran
    if stage in ("pose", "reach_box"):  # before μ' is known: π = 0
        assert result.log_density == -math.inf and result.mu_prime is None
        return
    assert result.mu_prime is not None and result.log_density == pytest.approx(math.log(result.mu_prime))
    found = NAMES.index(stage)
    assert bool(result.joint_angles) == (found >= NAMES.index("close"))
    assert bool(result.contacts) == (found >= NAMES.index("contact_set"))
    assert (result.epsilon > 0.0) == (found >= NAMES.index("epsilon"))
    assert (result.lift_outcome is not None) == (found >= NAMES.index("hold"))

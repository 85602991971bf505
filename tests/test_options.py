"""PlanOptions: validated once, replace(), unknown names, the robot's preset, and plan()'s overrides."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

import torchsgfp
from torchsgfp import InvalidInputError, OccupancyGrid, PlanOptions, RobbinsMonro, load_robot
from torchsgfp.options import ARM_PRESET, P_SAFE
from torchsgfp.robots import DiscRobot

ROBOTS = Path(__file__).resolve().parents[1] / "robots"


@pytest.fixture(scope="module")
def walled():
    """A 4 x 6 m grid (0.1 m cells) with a wall that leaves a gap at the top."""
    g = torch.zeros(40, 60, dtype=torch.float64)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = 1.0
    g[:25, 25:28] = 1.0
    return OccupancyGrid(g, 0.1)


@pytest.fixture(scope="module")
def planar():
    return load_robot(ROBOTS / "planar_3link.yaml").double()


@pytest.mark.parametrize("field, value", [
    ("p_safe", 1.0), ("p_safe", "0.4"), ("clearance", -0.1), ("num_features", 0), ("num_features", 2.5),
    ("lengthscale", 0.0), ("samples_per_iteration", 0), ("lr", -1e-3), ("smoothness", float("nan")),
    ("max_iterations", 0), ("check_every", True), ("tolerance", 0.0), ("grid_cell", 0.0), ("route_clearance", -1.0),
    ("feature_reach", 0.0), ("step_smoothing", -1.0), ("min_waypoints", 1), ("unknown", "maybe"),
    ("features", "wavelets"), ("offset", "zigzag"), ("offset", 3), ("metric_inverse", [[1.0]]),
    ("progress", "yes"), ("record_samples", 1), ("compile", None), ("check_offset", "yes"),
])
def test_a_bad_value_raises_one_error_naming_the_field(field, value):
    with pytest.raises(InvalidInputError, match=field):
        PlanOptions(**{field: value})
    with pytest.raises(InvalidInputError, match=field):
        PlanOptions().replace(**{field: value})


def test_replace_gives_a_validated_copy_and_leaves_the_original():
    base = PlanOptions()
    changed = base.replace(p_safe=0.4, max_iterations=50)
    assert (changed.p_safe, changed.max_iterations) == (0.4, 50)
    assert (base.p_safe, base.max_iterations) == (P_SAFE, 500)
    assert changed.replace(p_safe=P_SAFE, max_iterations=500) == base
    with pytest.raises(dataclasses.FrozenInstanceError):
        base.p_safe = 0.3
    assert PlanOptions(lr=0.02).lr == RobbinsMonro(0.02)  # a first step becomes the schedule plan() runs


def test_an_unknown_name_raises_naming_it(walled):
    with pytest.raises(InvalidInputError, match="lenghtscale"):
        PlanOptions().replace(lenghtscale=0.1)
    with pytest.raises(InvalidInputError, match="max_iteration\\b"):
        torchsgfp.plan(walled, [1.0, 1.0], [5.0, 1.0], max_iteration=10)
    with pytest.raises(InvalidInputError, match="PlanOptions"):
        torchsgfp.plan(walled, [1.0, 1.0], [5.0, 1.0], options={"p_safe": 0.4})


def test_for_robot_gives_a_base_the_defaults_and_an_arm_its_preset(planar):
    assert PlanOptions.for_robot(None) == PlanOptions.for_robot(DiscRobot(0.2)) == PlanOptions()
    arm = PlanOptions.for_robot(planar)
    assert arm == PlanOptions(**ARM_PRESET) != PlanOptions()
    assert (arm.lr, arm.lengthscale, arm.check_offset, arm.min_waypoints) == (
        RobbinsMonro(2e-4), 0.2, True, 32)
    assert arm.p_safe == P_SAFE and arm.offset == "auto"  # "auto": via_offset's route for an arm


def same_plan(a, b):
    for field in ("waypoints", "success", "status", "iterations", "samples", "max_occupancy"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field
    assert torch.equal(a.path.weight, b.path.weight) and a.reason == b.reason


def test_overrides_and_an_equal_options_object_give_the_same_plan_bit_for_bit(walled):
    start, goal = torch.tensor([[1.0, 1.0], [1.0, 3.0]]), torch.tensor([[5.0, 1.0], [5.0, 3.5]])
    by_keywords = torchsgfp.plan(walled, start, goal, seed=3, p_safe=0.4, max_iterations=60, lr=0.02)
    options = PlanOptions(p_safe=0.4, max_iterations=60, lr=RobbinsMonro(0.02))
    same_plan(by_keywords, torchsgfp.plan(walled, start, goal, None, options, seed=3))
    same_plan(by_keywords, torchsgfp.plan(walled, start, goal, options=PlanOptions(), seed=3, p_safe=0.4,
                                          max_iterations=60, lr=0.02))
    assert bool(by_keywords.success.all()), by_keywords.reason


def test_an_arm_planned_with_no_options_gets_its_preset_and_the_via_route(planar):
    from test_arm_planning import PLANAR_GOAL, PLANAR_START, SceneMap, planar_scene

    occupancy_map = SceneMap(planar_scene())
    start, goal = torch.tensor(PLANAR_START, dtype=torch.float64), torch.tensor(PLANAR_GOAL, dtype=torch.float64)
    default = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0)
    same_plan(default, torchsgfp.plan(occupancy_map, start, goal, planar, PlanOptions.for_robot(planar), seed=0))
    assert bool(default.success[0]), default.reason[0]  # the straight line stalls against the block; via does not
    line = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, offset="line")
    assert not bool(line.success[0])
    with pytest.raises(InvalidInputError, match="via"):
        torchsgfp.plan(OccupancyGrid(torch.zeros(20, 20), 0.1), [0.5, 0.5], [1.5, 1.5], offset="via")

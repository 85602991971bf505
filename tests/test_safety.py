"""ValidityChecker: the one rule, and the abilities maps and robots declare as properties."""
from pathlib import Path

import torch

import torchsgfp
from torchsgfp import OccupancyGrid, PlanStatus
from torchsgfp.maps import VerdictMap
from torchsgfp.robots import DiscRobot, Robot, load_robot
from torchsgfp.safety import ValidityChecker

F64 = torch.float64
ROBOTS = Path(__file__).resolve().parents[1] / "robots"


def block_grid() -> OccupancyGrid:
    """20 x 20 cells of 0.1 m, a 3 x 3 block covering [0.8, 1.1]^2 m."""
    g = torch.zeros(20, 20, dtype=F64)
    g[8:11, 8:11] = 1.0
    return OccupancyGrid(g, 0.1)


class Blank(torchsgfp.OccupancyMap):
    """Free everywhere in the unit square, and no occupancy bound."""

    dim = 2

    def occupancy(self, points):
        return points.new_zeros(points.shape[:-1])

    def bounds(self):
        return torch.tensor([[0.0, 0.0], [2.0, 2.0]], dtype=F64)


class Dots(Robot):
    """A robot of two body points and no footprint balls."""

    dof, workspace_dim = 2, 2

    def forward(self, q):
        return torch.stack([q, q + 0.05], -2)


def test_abilities_are_properties_that_wrappers_pass_on():
    grid, blank = block_grid(), Blank()
    assert grid.has_bound and not blank.has_bound
    assert not VerdictMap(blank, grid).has_bound  # the verdict reads both: both need a bound
    assert VerdictMap(blank, grid, combine="verdict").has_bound  # the grid alone decides
    assert DiscRobot(0.1).has_footprint and DiscRobot(0.1).inflated(0.05).has_footprint
    assert not Dots().has_footprint and not Dots().inflated(0.05).has_footprint
    assert ValidityChecker(grid, DiscRobot(0.1), 0.45).certifiable
    assert not ValidityChecker(grid, Dots(), 0.45).certifiable
    assert not ValidityChecker(blank, DiscRobot(0.1), 0.45).certifiable


def test_a_map_without_a_bound_gets_no_path_through_and_no_stretch_to_drive():
    checker = ValidityChecker(Blank(), DiscRobot(0.1), 0.45)
    start, goal = torch.tensor([[0.3, 0.3]], dtype=F64), torch.tensor([[1.7, 1.7]], dtype=F64)
    line = start.unsqueeze(1) + torch.linspace(0, 1, 50, dtype=F64).view(1, -1, 1) * (goal - start).unsqueeze(1)
    verdict = checker.path_verdict(line, start, goal)
    assert not bool(verdict.success[0]) and int(verdict.status[0]) == PlanStatus.UNCERTIFIED
    assert verdict.problems[0] == ["footprint not certified: Blank has no occupancy_bound(centres, radius): its plans "
                                   "cannot be certified safe for the robot's whole footprint; implement one (an upper "
                                   "bound of the occupancy over a ball)"]
    assert float(verdict.max_occupancy[0]) == 0.0  # every sampled body point reads free: only the bound is missing
    assert checker.safe_prefix(line[0], 1.0).shape[0] == 1  # nothing certified: the robot stays put


def test_path_verdict_names_the_first_failed_check():
    checker = ValidityChecker(block_grid(), DiscRobot(0.1), 0.45)
    start, goal = torch.tensor([[0.3, 0.95], [0.3, 0.3]], dtype=F64), torch.tensor([[1.7, 0.95], [1.7, 0.3]], dtype=F64)
    line = start.unsqueeze(1) + torch.linspace(0, 1, 60, dtype=F64).view(1, -1, 1) * (goal - start).unsqueeze(1)
    verdict = checker.path_verdict(line, start, goal)
    assert verdict.success.tolist() == [False, True]  # through the block; below it with 0.2 m to spare
    assert verdict.status.tolist() == [PlanStatus.UNSAFE, PlanStatus.SUCCESS]
    assert verdict.problems[0][0].startswith("dense check: max occupancy 1.000 > p_safe 0.45")
    assert verdict.problems[1] == []
    moved = line.clone()
    moved[1, -1] += 0.01  # no longer ends at its goal
    assert int(checker.path_verdict(moved, start, goal).status[1]) == PlanStatus.DIVERGED
    unplanned = checker.path_verdict(line, start, goal, planned=torch.tensor([False, False]))
    assert not bool(unplanned.success.any()) and unplanned.problems == [[], []]


def test_configuration_problems_say_why_and_which_status():
    checker = ValidityChecker(block_grid(), DiscRobot(0.1), 0.45)
    q = torch.tensor([[0.3, 0.3], [0.95, 0.95], [2.5, 0.3], [0.7169, 0.7656]], dtype=F64)
    verdict = checker.configuration_problems(q)
    assert verdict.valid.tolist() == [True, False, False, False]
    assert verdict.status(PlanStatus.INVALID_GOAL).tolist() == [0] + [PlanStatus.INVALID_GOAL] * 3
    why = verdict.reasons("goal")
    assert why[0] == "" and "is not safe: occupancy 1.000" in why[1] and "lies outside the map" in why[2]
    # the block's corner 9 cm from the centre, between two rim points: they miss it, the whole disc does not
    assert "not safe for the robot's whole footprint" in why[3], why[3]


def test_configuration_problems_check_the_joint_limits_first():
    arm = load_robot(str(ROBOTS / "planar_3link.yaml")).to(F64)
    grid = OccupancyGrid(torch.zeros(60, 60, dtype=F64), 0.1, origin=torch.tensor([-3.0, -3.0], dtype=F64))
    lo, hi = arm.joint_limits
    q = torch.stack([0.5 * (lo + hi), 0.5 * (lo + hi)])
    q[1, 1] = hi[1] + 0.1
    verdict = ValidityChecker(grid, arm, 0.45).configuration_problems(q)
    assert verdict.valid.tolist() == [True, False] and verdict.outside_limits.tolist() == [False, True]
    assert verdict.status(PlanStatus.INVALID_START).tolist() == [0, PlanStatus.OUTSIDE_LIMITS]
    assert verdict.reasons("start")[1].startswith("start[1] violates the joint limits of joint 1")

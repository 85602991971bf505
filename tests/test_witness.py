"""Witnesses: points the footprint certificate refused, fed back to the optimiser as a push."""
import pytest
import torch

import torchsgfp
from torchsgfp.maps import read_ros_map
from torchsgfp.robots import DiscRobot, SE2Robot
from torchsgfp.safety.witness import CLEARANCE_M, GAIN, Witnesses
from conftest import data_file

F64 = torch.float64


def test_a_witness_pushes_the_footprint_away_and_no_witness_pushes_nothing():
    robot = DiscRobot(0.2).double()
    witnesses = Witnesses(2, 2, torch.zeros(1, dtype=F64))
    witnesses.record(torch.tensor([0]), torch.tensor([[0.15, 0.0]], dtype=F64))  # inside path 0's disc
    q = torch.zeros(2, 1, 2, dtype=F64, requires_grad=True)  # both paths' one configuration at the origin
    penalty = witnesses.penalty(robot, q, torch.tensor([0, 1]))
    assert float(penalty.detach()) == pytest.approx(GAIN * (0.2 + CLEARANCE_M - 0.15))
    (grad,) = torch.autograd.grad(penalty, q)
    assert grad[0, 0, 0] > 0 and grad[0, 0, 1] == 0  # descending moves the disc away from the witness (-x)
    assert torch.equal(grad[1], torch.zeros_like(grad[1]))  # path 1 has none: exactly nothing


def test_witnesses_keep_the_latest_per_path_and_reach_through_a_rotating_body():
    witnesses = Witnesses(1, 2, torch.zeros(1, dtype=F64))
    for k in range(6):
        witnesses.record(torch.tensor([0]), torch.tensor([[float(k), 0.0]], dtype=F64))
    assert sorted(witnesses.points[0, :, 0].tolist()) == [2.0, 3.0, 4.0, 5.0]
    robot = SE2Robot.rectangle(0.6, 0.2).double()
    witnesses = Witnesses(1, 2, torch.zeros(1, dtype=F64))
    witnesses.record(torch.tensor([0]), torch.tensor([[0.3, 0.1]], dtype=F64))  # at the front left corner
    q = torch.zeros(1, 1, 3, dtype=F64, requires_grad=True)
    (grad,) = torch.autograd.grad(witnesses.penalty(robot, q, torch.tensor([0])), q)
    assert grad[0, 0, 2] != 0  # turning the body is one way out


def test_an_isolated_unknown_cell_between_rim_points_no_longer_leaves_a_query_stuck():
    """Willow Garage: the start lies 0.2 m from a lone unknown cell, which the disc's eight rim points
    (0.15 m apart) never read while the footprint certificate refuses every path past it; without the
    witnesses this query stopped stuck after 171 iterations (3 attempts).

    With cells read as whole squares that start's own disc overlaps the unknown cell (row 122, column
    303: [30.3, 30.4] x [12.2, 12.3] m) by 5.5 cm, and the goal's overlaps unknown cells too, so the
    query is refused; with the start 9 cm lower (its disc 2.7 cm clear of that cell) and the goal
    10 cm higher (over 6 cm clear of any), the query past the cell must plan."""
    willow = read_ros_map(data_file("ros_maps", "willow-2010-02-18-0.10.yaml"))
    start = torch.tensor([30.47469353874528, 12.075688593525264], dtype=F64)
    goal = torch.tensor([24.293836560053503, 52.07221832961961], dtype=F64)
    with pytest.raises(torchsgfp.InvalidQueryError, match="start .* is not safe"):
        torchsgfp.plan(willow, start, goal, seed=0)
    start, goal = start - torch.tensor([0.0, 0.09], dtype=F64), goal + torch.tensor([0.0, 0.1], dtype=F64)
    result = torchsgfp.plan(willow, start, goal, seed=0)
    assert bool(result.success[0]), result.reason[0]
    assert float(result.max_occupancy[0]) <= 0.45

"""VerdictMap: the planner's smooth reading and the verdict's map kept apart."""
import pytest
import torch

from torchsgfp import InvalidInputError
from torchsgfp.maps import OccupancyGrid, VerdictMap


def _grids():
    reading = OccupancyGrid(torch.full((4, 4), 0.1, dtype=torch.float64), 1.0)
    blocked = torch.zeros(4, 4, dtype=torch.float64)
    blocked[1, 2] = 1.0  # the cell x in [2, 3], y in [1, 2]
    return reading, OccupancyGrid(blocked, 1.0)


def test_verdict_reads_the_verdict_map_and_the_planner_the_reading():
    reading, verdict = _grids()
    m = VerdictMap(reading, verdict, combine="verdict")
    p = torch.tensor([[2.5, 1.5], [0.5, 3.5]], dtype=torch.float64)
    assert torch.allclose(m.occupancy(p), torch.tensor([0.1, 0.1], dtype=torch.float64))
    v = m.verdict_occupancy(p)
    assert v[0] > 0.9 and v[1] < 0.05
    assert float(m.occupancy_bound(p[:1], 0.1)) > 0.9


def test_max_keeps_the_larger_reading():
    reading, verdict = _grids()
    m = VerdictMap(reading, verdict, combine="max")
    far = torch.tensor([[0.5, 3.5]], dtype=torch.float64)
    assert float(m.verdict_occupancy(far)) == pytest.approx(0.1)  # the reading's 0.1 over the verdict's 0
    assert float(m.occupancy_bound(far, 0.1)) >= 0.1


def test_gradients_reach_the_reading_only():
    reading = OccupancyGrid(torch.rand(4, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0)), 1.0)
    reading.grid.requires_grad_(True)
    m = VerdictMap(reading, _grids()[1])
    p = torch.tensor([[1.2, 1.7]], dtype=torch.float64, requires_grad=True)
    m.occupancy(p).sum().backward()
    assert p.grad is not None and p.grad.abs().sum() > 0
    assert reading.grid.grad is not None


def test_bad_arguments_name_themselves():
    reading, verdict = _grids()
    with pytest.raises(InvalidInputError, match="combine"):
        VerdictMap(reading, verdict, combine="min")
    with pytest.raises(InvalidInputError, match="3D"):
        VerdictMap(reading, OccupancyGrid(torch.zeros(2, 2, 2), 1.0))

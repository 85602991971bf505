"""A grid's cells are squares (cubes): the verdict reads them whole, and its ball bound is exact."""
import math

import pytest
import torch

from torchsgfp import OccupancyGrid

F64 = torch.float64


def block_grid() -> OccupancyGrid:
    """20 x 20 cells of 0.1 m, a 3 x 3 block covering [0.8, 1.1]^2 m."""
    g = torch.zeros(20, 20, dtype=F64)
    g[8:11, 8:11] = 1.0
    return OccupancyGrid(g, 0.1)


def test_verdict_reads_whole_squares_and_their_boundaries():
    m = block_grid()
    points = torch.tensor([[0.85, 0.85],  # inside the block
                           [0.8, 0.8],  # the block's convex corner: bilinear reads 0.25 here
                           [0.799, 0.85],  # 1 mm left of its face
                           [0.8, 0.5],  # on a boundary between two free cells
                           [1.1, 0.95],  # on the block's right face
                           [0.0, 0.5],  # on the grid's edge: touches the unknown outside
                           [-0.3, 0.5]], dtype=F64)
    assert m.verdict_occupancy(points).tolist() == [1.0, 1.0, 0.0, 0.0, 1.0, 0.5, 0.5]
    assert float(m.occupancy(points[1:2])) == pytest.approx(0.25)  # the smooth reading is not the verdict


def test_verdict_of_a_yawed_grid_follows_its_cells():
    g = torch.zeros(4, 4, dtype=F64)
    g[1, 2] = 1.0  # row 1 (y in [1, 2]), column 2 (x in [2, 3]) in the grid's frame
    yaw = 0.5
    m = OccupancyGrid(g, 1.0, origin=[3.0, -1.0], yaw=yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    frame = torch.tensor([[2.05, 1.05], [1.95, 1.5], [2.95, 1.95], [3.05, 1.5]], dtype=F64)
    world = torch.stack([c * frame[:, 0] - s * frame[:, 1], s * frame[:, 0] + c * frame[:, 1]], -1) + torch.tensor([3.0, -1.0], dtype=F64)
    assert m.verdict_occupancy(world).tolist() == [1.0, 0.0, 1.0, 0.0]


def exact_ball_max(grid: torch.Tensor, resolution: float, u: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """An independent judge: the largest value of every cell whose square (cube) lies within ``r`` of
    ``u`` (both in the grid's frame, metres), 0.5 where the ball leaves the grid; by enumeration."""
    d = grid.ndim
    shape = grid.shape[::-1]  # cells along x, y(, z)
    index = torch.stack(torch.meshgrid(*[torch.arange(n, dtype=F64) for n in shape], indexing="ij"), -1).view(-1, d)
    value = grid.permute(*reversed(range(d))).reshape(-1)
    x, radius = u / resolution, r / resolution
    gap = ((index[None] - x[:, None]).clamp(min=0) + (x[:, None] - index[None] - 1).clamp(min=0)).norm(dim=-1)
    best = torch.where(gap <= radius[:, None], value[None], torch.full_like(gap, -1.0)).amax(-1)
    leaves = ((x - radius[:, None] < 0) | (x + radius[:, None] > torch.tensor(shape, dtype=F64))).any(-1)
    return torch.where(leaves, best.clamp(min=0.5), best)


@pytest.mark.parametrize("d, yaw", [(2, 0.0), (2, 0.3), (3, 0.0)])
def test_ball_bound_is_the_exact_maximum_over_the_cells_it_meets(d, yaw):
    gen = torch.Generator().manual_seed(d)
    shape = (30, 40) if d == 2 else (9, 12, 14)
    g = (torch.rand(shape, generator=gen, dtype=F64) < 0.2) * torch.rand(shape, generator=gen, dtype=F64)
    origin = torch.tensor([0.3, -0.2, 0.1][:d], dtype=F64)
    m = OccupancyGrid(g, 0.1, origin=origin, yaw=yaw)
    u = torch.rand(3000, d, generator=gen, dtype=F64) * torch.tensor(shape[::-1], dtype=F64) * 0.12 - 0.2
    r = torch.rand(3000, generator=gen, dtype=F64) ** 2 * (1.5 if d == 2 else 0.45)  # 3D boxes up to 10^3 cells
    c, s = math.cos(yaw), math.sin(yaw)
    world = u.clone()
    world[:, 0], world[:, 1] = c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]
    bound = m.occupancy_bound(world + origin, r)
    assert torch.allclose(bound, exact_ball_max(g, 0.1, u, r), rtol=0, atol=1e-12)


def test_ball_bound_of_a_disc_at_a_convex_corner():
    """A 0.2 m disc on the diagonal off the block's corner: overlapping by 1 mm reads the block, 1 mm
    clear reads free (the bilinear reading gave 0.448 to a 1.5 cm overlap)."""
    m = block_grid()
    for gap, expected in [(-0.015, 1.0), (-0.001, 1.0), (0.001, 0.0), (0.015, 0.0)]:
        centre = torch.full((1, 2), 0.8 - (0.2 + gap) / math.sqrt(2), dtype=F64)
        assert float(m.occupancy_bound(centre, 0.2)) == expected, gap

"""A grid's cells are squares (cubes): the verdict reads them whole, and its ball bound is exact."""
import math
import os

import pytest
import torch

import torchsgfp
from torchsgfp import OccupancyGrid
from torchsgfp.safety.certificate import certify_path, footprint_verdict
from torchsgfp.safety.dense import dense_check
from torchsgfp.maps.movingai import cell_centres, read_movingai_map
from torchsgfp.robots import DiscRobot, PointRobot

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
    assert float(m.occupancy(points[1:2])) == pytest.approx(0.25)  # the smooth (bilinear) reading is not the verdict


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
    u = torch.rand(1000, d, generator=gen, dtype=F64) * torch.tensor(shape[::-1], dtype=F64) * 0.12 - 0.2
    r = torch.rand(1000, generator=gen, dtype=F64) ** 2 * (1.5 if d == 2 else 0.45)  # 3D boxes up to 10^3 cells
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


# ----------------------------------------------------------------------------- certificates and plans
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def judge(grid: OccupancyGrid, waypoints: torch.Tensor, radius: float, p_safe: float = 0.45) -> float:
    """An independent judge: the least distance (metres) from a path ``(K, 2)`` densified to 1 mm to
    the squares of the cells above ``p_safe`` (an unrotated grid at the origin), less ``radius``
    (negative: the disc overlaps a blocked square; inf: no blocked cell)."""
    seg = waypoints[1:] - waypoints[:-1]
    steps = (seg.norm(dim=-1) / 1e-3).ceil().long().clamp(min=1)
    points = torch.cat([waypoints[i] + torch.linspace(0, 1, int(n) + 1, dtype=F64)[:, None] * seg[i]
                        for i, n in enumerate(steps)])
    cells = torch.nonzero(grid.grid > p_safe).flip(-1).to(F64) * grid.resolution  # (C, 2) lower corners, x, y
    if len(cells) == 0:
        return math.inf
    least = math.inf
    for part in points.split(4096):
        gap = ((cells[None] - part[:, None]).clamp(min=0) + (part[:, None] - cells[None] - grid.resolution).clamp(min=0))
        least = min(least, float(gap.norm(dim=-1).min()))
    return least - radius


def stationary(point) -> torch.Tensor:
    return torch.tensor([[point, point]], dtype=F64)


def test_certificate_refutes_a_corner_overlap_and_certifies_a_millimetre_of_clearance():
    """The issue's grid: the bilinear bound certified a 0.2 m disc overlapping the block's corner by
    1.5 cm (bound 0.448)."""
    m = block_grid()
    disc = DiscRobot(0.2).double()
    far = 0.8 - (0.2 - 0.015) / math.sqrt(2)  # the disc's centre on the corner's diagonal, 1.5 cm in
    cert = certify_path(m, disc, stationary([far, far]), 0.45)
    assert not bool(cert.certified[0]) and bool(cert.refuted[0])
    clear = 0.8 - 0.201 / math.sqrt(2)  # 1 mm clear of the corner
    assert bool(certify_path(m, disc, stationary([clear, clear]), 0.45).certified[0])
    face = torch.tensor([[[0.599, 0.95], [0.599, 0.95]]], dtype=F64)  # 1 mm clear of the block's left face
    assert bool(certify_path(m, disc, face, 0.45).certified[0])
    assert not bool(certify_path(m, disc, face + torch.tensor([0.002, 0.0], dtype=F64), 0.45).certified[0])


def test_a_disc_entering_a_blocked_cell_is_not_reported_safe():
    """The Berlin finding on a hand-made grid: a path whose 0.2 m disc enters a blocked cell by
    1.5 cm, given as the offset, is refused; a plan from it is safe by the independent judge."""
    g = torch.zeros(40, 40, dtype=F64)
    g[20, 20] = 1.0  # one blocked cell, [2.0, 2.1] x [2.0, 2.1]
    m = OccupancyGrid(g, 0.1)
    disc = DiscRobot(0.2).double()
    graze = torch.tensor([[1.0, 1.815], [3.0, 1.815]], dtype=F64)  # 1.5 cm into the cell's lower face
    assert judge(m, graze, 0.2) == pytest.approx(-0.015)
    check = dense_check(m, disc, graze[None])
    certified, _ = footprint_verdict(m, disc, graze[None], 0.45, torch.ones(1, dtype=torch.bool))
    assert float(check.max_occupancy[0]) > 0.45 or not bool(certified[0])
    result = torchsgfp.plan(m, graze[:1], graze[1:], disc, offset=graze, seed=0)
    assert bool(result.success[0]) and judge(m, result.waypoints[0], 0.2) > 0  # pushed clear, or not safe


def aisle_grid() -> OccupancyGrid:
    """3 x 2 m at 0.1 m: a wall along x = 1.5 m, one cell thick, with a single free cell (a 0.1 m door)
    at y in [1.0, 1.1]."""
    g = torch.zeros(20, 30, dtype=F64)
    g[:, 15] = 1.0
    g[10, 15] = 0.0
    return OccupancyGrid(g, 0.1)


def test_a_point_robot_plans_through_a_one_cell_door():
    m = aisle_grid()
    start, goal = torch.tensor([[0.5, 0.3]], dtype=F64), torch.tensor([[2.5, 1.8]], dtype=F64)
    result = torchsgfp.plan(m, start, goal, PointRobot(2).double(), seed=0)
    assert bool(result.success[0]), result.reason[0]
    assert judge(m, result.waypoints[0], 0.0) > 0
    crossing = result.waypoints[0][(result.waypoints[0][:, 0] - 1.55).abs() < 0.05]
    assert bool(((crossing[:, 1] > 1.0) & (crossing[:, 1] < 1.1)).all())  # through the door


def test_route_grid_keeps_a_one_cell_aisle_open_for_a_point_and_closes_it_for_a_disc():
    from torchsgfp.offset import coarse_grid, free_region

    m = aisle_grid()
    sides = torch.tensor([[0.5, 0.3], [2.5, 1.8]], dtype=F64)
    point = coarse_grid(m, 0.0, 0.45)
    assert torch.equal(point.blocked, m.grid.bool())  # the cells themselves, aligned with the map's
    assert free_region(point, sides).unique().numel() == 1
    disc = coarse_grid(m, 0.04, 0.45)  # a 0.08 m disc fits the 0.1 m door ...
    assert free_region(disc, sides).unique().numel() == 1
    wide = coarse_grid(m, 0.06, 0.45)  # ... a 0.12 m one does not: routed round (here: cut off)
    assert free_region(wide, sides).unique().numel() == 2


def test_a_room_pair_through_a_one_cell_door():
    """room-64-64-8 (MovingAI): rooms of 7 x 7 cells joined by one-cell doors."""
    m = read_movingai_map(os.path.join(REPO, "data", "movingai", "room-64-64-8.map"))
    start, goal = cell_centres(torch.tensor([[[1, 1], [12, 3]]]))[0].unbind(0)  # two rooms side by side
    assert bool((m.grid[[1, 3], [1, 12]] == 0).all())
    result = torchsgfp.plan(m, start[None], goal[None], PointRobot(2).double(), seed=0)
    assert bool(result.success[0]), result.reason[0]
    assert judge(m, result.waypoints[0], 0.0) > 0

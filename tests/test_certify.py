"""Certified footprints: sound ball bounds for every map, and plans whose whole body is safe."""
import copy
import math

import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import torchsgfp
from torchsgfp.maps.costmap import CostMap
from torchsgfp.safety.certificate import certify_path
from torchsgfp.safety.dense import dense_check
from torchsgfp.maps import HilbertMap, OccupancyGrid, read_carmen, read_octomap, read_ros_map, training_points
from torchsgfp.maps.datasets import intel_log
from torchsgfp.robots import DiscRobot, PointRobot, Robot, SE2Robot, SphereRobot, load_robot

from conftest import data_file

F64 = torch.float64
P_SAFE = 0.45
SETTINGS = dict(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


class Body(Robot):
    """A rigid body that translates only: body points are ``q`` plus fixed ``offsets (U, d)``."""

    mobile_base = True

    def __init__(self, offsets: torch.Tensor):
        super().__init__()
        self.dof = self.workspace_dim = offsets.shape[-1]
        self.register_buffer("offsets", offsets)

    def forward(self, q):
        return q.unsqueeze(-2) + self.offsets.to(q)


def rim_disc(radius: float, count: int) -> Body:
    angle = torch.arange(count, dtype=F64) * (2 * math.pi / count)
    return Body(torch.cat([torch.zeros(1, 2, dtype=F64), radius * torch.stack([angle.cos(), angle.sin()], -1)]))


def icosphere(radius: float) -> Body:
    """The centre and the 162 vertices of a twice-subdivided icosphere of ``radius``."""
    vertices = torch.as_tensor(trimesh.creation.icosphere(subdivisions=2, radius=radius).vertices, dtype=F64)
    assert vertices.shape == (162, 3)
    return Body(torch.cat([torch.zeros(1, 3, dtype=F64), vertices]))


def ball_samples(centre: torch.Tensor, radius: float, generator: torch.Generator, count: int = 4000) -> torch.Tensor:
    """``count`` points filling a closed ball (uniform inside, a quarter exactly on its surface)."""
    d = centre.shape[-1]
    direction = torch.randn(count, d, generator=generator, dtype=F64)
    direction = direction / direction.norm(dim=-1, keepdim=True)
    scale = torch.rand(count, 1, generator=generator, dtype=F64) ** (1 / d)
    scale[: count // 4] = 1.0
    return (centre + radius * scale * direction).to(centre.dtype)


def assert_sound(occupancy_map, centre: torch.Tensor, radius: float, seed: int) -> None:
    """The bound holds over the ball for what the verdict reads (a grid's squares; the smooth reading
    of a grid may exceed it a cell from a blocked square, and the verdict does not read that)."""
    bound = occupancy_map.occupancy_bound(centre[None], radius)[0]
    with torch.no_grad():
        inside = occupancy_map.verdict_occupancy(ball_samples(centre, radius, torch.Generator().manual_seed(seed)))
    assert float(inside.max()) <= float(bound) + 1e-6, (centre.tolist(), radius)


# ----------------------------------------------------------------------------- the maps
@pytest.fixture(scope="module")
def intel_hits():
    """End points of the Intel log's beams (near walls, where the bounds matter), ``(H, 2)``."""
    return read_carmen(intel_log()).endpoints()


@pytest.fixture(scope="module")
def dense_maps(intel_hits):
    """Fourier and Nystroem Hilbert maps of a 12 x 12 m part of the Intel log (small, quick)."""
    points, labels = training_points(read_carmen(intel_log()), 0.4, generator=torch.Generator().manual_seed(0))
    near = ((points - torch.tensor([2.0, -4.0])).abs() < 6).all(-1)
    points, labels = points[near][::4], labels[near][::4]
    return {kind: HilbertMap(features=kind, num_features=300, lengthscale=0.3, epochs=2).fit(
        points, labels, generator=torch.Generator().manual_seed(0)) for kind in ("fourier", "nystroem")}


def near_data(hits: torch.Tensor, index: int, dx: float, dy: float) -> torch.Tensor:
    return hits[index % len(hits)] + torch.tensor([dx, dy], dtype=hits.dtype)


offsets = st.floats(-0.4, 0.4)
radii = st.floats(0.0, 0.35)


@settings(**SETTINGS)
@given(index=st.integers(0, 10**6), dx=offsets, dy=offsets, radius=radii)
def test_sparse_hilbert_bound_holds_over_every_ball(intel_map, intel_hits, index, dx, dy, radius):
    assert_sound(intel_map, near_data(intel_hits, index, dx, dy).float(), radius, index)


@settings(**SETTINGS)
@given(index=st.integers(0, 10**6), dx=offsets, dy=offsets, radius=radii, kind=st.sampled_from(["fourier", "nystroem"]))
def test_dense_hilbert_bounds_hold_over_every_ball(dense_maps, intel_hits, index, dx, dy, radius, kind):
    hits = intel_hits[((intel_hits - torch.tensor([2.0, -4.0])).abs() < 6).all(-1)]
    assert_sound(dense_maps[kind], near_data(hits, index, dx, dy).float(), radius, index)


def test_hilbert_bound_outside_the_data_extent(intel_map):
    """The envelope fades the logit out beyond the data: the bound must follow it on both sides."""
    hi = intel_map.bounds()[1]
    for step in (0.0, 0.1, 0.3, 1.0):
        assert_sound(intel_map, (hi + step).float(), 0.3, 0)


@pytest.fixture(scope="module")
def willow():
    return read_ros_map(data_file("ros_maps", "willow-2010-02-18-0.10.yaml"))


@settings(**SETTINGS)
@given(u=st.floats(-0.05, 1.05), v=st.floats(-0.05, 1.05), radius=st.floats(0.0, 0.6), yaw=st.sampled_from([0.0, 0.7]))
def test_grid_bound_holds_over_every_ball(willow, u, v, radius, yaw):
    grid = OccupancyGrid(willow.grid, willow.resolution, origin=willow.origin, yaw=yaw)
    lo, hi = grid.bounds()
    assert_sound(grid, lo + torch.tensor([u, v], dtype=lo.dtype) * (hi - lo), radius, int(1e6 * u))


@pytest.fixture(scope="module")
def geb079_grid():
    return OccupancyGrid.from_octomap(read_octomap(data_file("octomap", "geb079.bt")), dtype=F64)


@settings(**SETTINGS)
@given(u=st.floats(0, 1), v=st.floats(0, 1), w=st.floats(0, 1), radius=st.floats(0.0, 0.4))
def test_3d_grid_bound_holds_over_every_ball(geb079_grid, u, v, w, radius):
    lo, hi = geb079_grid.bounds()
    assert_sound(geb079_grid, lo + torch.tensor([u, v, w], dtype=F64) * (hi - lo), radius, int(1e6 * v))


@settings(**SETTINGS)
@given(u=st.floats(0, 1), v=st.floats(0, 1), radius=st.floats(0.0, 0.6), analytic=st.booleans())
def test_cost_map_bound_holds_over_every_ball(willow, u, v, radius, analytic):
    occupied = (willow.grid > 0.65).T[:200, :200]  # indexed along x, y
    m = CostMap.from_grid(occupied, willow.resolution)
    if analytic:  # an exact distance function: one disc
        m = CostMap.from_signed_distance(lambda x: (x - 10.0).norm(dim=-1) - 3.0, m.bounds())
    lo, hi = m.bounds()
    assert_sound(m, lo + torch.tensor([u, v], dtype=F64) * (hi - lo), radius, int(1e6 * u))


def test_maps_without_a_bound_refuse_to_certify():
    class Blank(torchsgfp.OccupancyMap):
        dim = 2

        def occupancy(self, points):
            return points.new_zeros(points.shape[:-1])

        def bounds(self):
            return torch.tensor([[0.0, 0.0], [1.0, 1.0]])

    with pytest.raises(NotImplementedError, match="Blank has no occupancy_bound"):
        certify_path(Blank(), DiscRobot(0.1), torch.full((1, 2, 2), 0.5), P_SAFE)


# ----------------------------------------------------------------------------- the robots
@settings(**SETTINGS)
@given(x=st.floats(-5, 5), y=st.floats(-5, 5), yaw=st.floats(-7, 7))
def test_footprint_balls_hold_every_body_point(x, y, yaw):
    q2, q3 = torch.tensor([[x, y]], dtype=F64), torch.tensor([[x, y, yaw]], dtype=F64)
    rectangle = SE2Robot.rectangle(0.45, 0.35, offset=(-0.05, 0.0))
    inside = torch.linspace(-1, 1, 21, dtype=F64)
    grid = torch.stack(torch.meshgrid(0.225 * inside, 0.175 * inside, indexing="ij"), -1).reshape(-1, 2)
    filled = SE2Robot(grid + torch.tensor([-0.05, 0.0], dtype=F64))  # points filling the whole rectangle
    for robot, q, points in [(DiscRobot(0.2), q2, rim_disc(0.2, 256)(q2)), (PointRobot(2), q2, q2[:, None]),
                             (rectangle, q3, filled(q3)), (SE2Robot.disc(0.3), q3, rim_disc(0.3, 256)(q2)),
                             (SE2Robot([[0.1, 0.0], [0.0, 0.2]]), q3, SE2Robot([[0.1, 0.0], [0.0, 0.2]])(q3))]:
        centres, radii = robot.footprint_balls(q)
        gap = (points[:, :, None] - centres[:, None]).norm(dim=-1) - radii  # (1, U, S)
        assert float(gap.amin(-1).max()) <= 1e-9, type(robot).__name__


def test_urdf_footprint_balls_are_the_body_spheres():
    panda = load_robot("robots/panda.yaml").double()
    q = torch.zeros(4, panda.dof, dtype=F64)
    centres, radii = panda.footprint_balls(q)
    points = panda(q).reshape(4, panda.num_spheres, -1, 3)
    assert centres.shape == (4, panda.num_spheres, 3) and radii.shape == (panda.num_spheres,)
    torch.testing.assert_close((points - centres[:, :, None]).norm(dim=-1).amax(-1), radii.expand(4, -1))


# ----------------------------------------------------------------------------- certification
def spike_grid():
    """A free 2 x 1 m grid at 1 cm with a 2 x 2 cm obstacle 6.5 cm beside a path along y = 0.5."""
    g = torch.zeros(100, 200, dtype=F64)
    g[55:57, 100:102] = 1.0  # y in [0.55, 0.57], x in [1.00, 1.02]
    return OccupancyGrid(g, 0.01)


def test_an_obstacle_between_the_rim_points_passes_the_dense_check_and_fails_certification():
    grid, disc = spike_grid(), DiscRobot(0.2)  # rim points at y offsets 0, +-0.141, +-0.2 from the path
    waypoints = torch.tensor([[[0.4, 0.5], [1.6, 0.5]]], dtype=F64)
    assert float(dense_check(grid, disc, waypoints).max_occupancy[0]) <= P_SAFE
    cert = certify_path(grid, disc, waypoints, P_SAFE)
    assert not bool(cert.certified[0]) and bool(cert.refuted[0]) and float(cert.bound[0]) > P_SAFE
    assert 0.99 <= float(cert.where[0, 0]) <= 1.03 and 0.54 <= float(cert.where[0, 1]) <= 0.58
    fine = dense_check(grid, rim_disc(0.2, 256), waypoints)  # many more samples see it as well
    assert float(fine.max_occupancy[0]) > P_SAFE


def test_a_path_clear_of_the_obstacle_is_certified_and_the_sweep_counts():
    grid, disc = spike_grid(), DiscRobot(0.2)
    clear = torch.tensor([[[0.4, 0.3], [1.6, 0.3]]], dtype=F64)  # 25 cm from the obstacle
    cert = certify_path(grid, disc, clear, P_SAFE)
    assert bool(cert.certified[0]) and float(cert.bound[0]) <= P_SAFE
    # a robot standing at two configurations either side of the obstacle sweeps through it
    jump = torch.tensor([[[0.7, 0.56], [1.3, 0.56]]], dtype=F64)
    assert not bool(certify_path(grid, PointRobot(2), jump, P_SAFE).certified[0])


def test_certification_is_batched_chunked_and_dtype_agnostic(intel_map, intel_poses):
    gen = torch.Generator().manual_seed(3)
    pick = torch.randperm(len(intel_poses) - 1, generator=gen)[:6]
    ends = torch.cat([intel_poses[pick[:3] + 1], intel_poses[pick[3:].flip(0)]])  # neighbours, then far away
    waypoints = torch.stack([intel_poses[pick], ends], 1)  # short hops certify, long lines cross walls
    whole = certify_path(intel_map, DiscRobot(0.2), waypoints, P_SAFE)
    alone = [certify_path(intel_map, DiscRobot(0.2), waypoints[i : i + 1], P_SAFE, chunk=64) for i in range(6)]
    assert whole.certified.tolist() == [bool(a.certified[0]) for a in alone]
    assert 0 < int(whole.certified.sum()) < 6  # some straight lines cross walls, some do not
    wide = certify_path(copy.deepcopy(intel_map).double(), DiscRobot(0.2).double(), waypoints.double(), P_SAFE)
    assert wide.bound.dtype == F64 and wide.certified.tolist() == whole.certified.tolist()


def recheck(occupancy_map, result, body: Robot) -> torch.Tensor:
    """Max occupancy of each successful path re-checked with ``body``'s points at <= 1 cm steps."""
    ok = result.success.nonzero().flatten()
    return dense_check(occupancy_map, body.to(result.waypoints), result.waypoints[ok]).max_occupancy


def intel_batch(intel_map, intel_poses, count: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    pick = torch.randperm(len(intel_poses), generator=gen)[: 2 * count]
    return torchsgfp.plan(intel_map, intel_poses[pick[:count]], intel_poses[pick[count:]], seed=seed)


def test_random_intel_successes_are_safe_for_256_rim_points(intel_map, intel_poses):
    result = intel_batch(intel_map, intel_poses, 8, seed=5)
    assert int(result.success.sum()) >= 6
    assert float(recheck(intel_map, result, rim_disc(0.2, 256)).max()) <= P_SAFE


@pytest.mark.slow
def test_256_random_intel_successes_are_safe_for_256_rim_points(intel_map, intel_poses):
    result = intel_batch(intel_map, intel_poses, 256, seed=11)
    assert int(result.success.sum()) >= 200
    assert float(recheck(intel_map, result, rim_disc(0.2, 256)).max()) <= P_SAFE
    failed = [r for r, s in zip(result.reason, result.success.tolist()) if not s]
    print(f"{int(result.success.sum())}/256 certified; reasons of the rest: {failed[:5]}")


def test_sphere_successes_in_3d_are_safe_for_162_surface_points(geb079_grid):
    sphere = SphereRobot(0.2).double()
    lo, hi = geb079_grid.bounds()
    gen = torch.Generator().manual_seed(0)
    candidates = lo + torch.rand(4000, 3, generator=gen, dtype=F64) * (hi - lo)
    standing = torch.stack([candidates, candidates], 1)
    free = candidates[certify_path(geb079_grid, sphere, standing, 0.3).certified]
    assert len(free) >= 40
    start = free[:20]
    goal = free[20:40]
    near = (goal - start).norm(dim=-1) < 4.0
    result = torchsgfp.plan(geb079_grid, start[near], goal[near], sphere, seed=0)
    assert int(result.success.sum()) >= 1
    assert float(recheck(geb079_grid, result, icosphere(0.2)).max()) <= P_SAFE


def test_starts_and_goals_are_refused_when_the_whole_footprint_is_not_safe():
    """A one-cell obstacle between a disc's sampled rim points: the sampled points pass, the whole
    disc does not. plan() refuses such a start at once (a single query raises, a batch's query
    fails with the reason and the others are planned), and sample_queries never draws one."""
    from torchsgfp.errors import InvalidQueryError

    occ = torch.full((100, 100), 0.05, dtype=F64)  # 5 cm cells, rows are y
    occ[51, 52] = 0.95  # inside the disc centred at (2.5, 2.5), between its sampled body points
    grid = OccupancyGrid(occ, 0.05)
    robot = DiscRobot(0.2)
    bad, good, goal = (torch.tensor(p, dtype=F64) for p in ([2.5, 2.5], [1.0, 1.0], [4.0, 4.0]))
    assert float(grid.occupancy(robot(bad[None])).max()) <= P_SAFE
    with pytest.raises(InvalidQueryError, match=r"start \[2.5, 2.5\] is not safe for the robot's whole footprint"):
        torchsgfp.plan(grid, bad, goal, robot)
    r = torchsgfp.plan(grid, torch.stack([bad, good]), goal, robot, seed=0)
    assert r.success.tolist() == [False, True] and "whole footprint" in r.reason[0] and r.reason[1] == ""
    s, g = torchsgfp.sample_queries(grid, 64, robot, generator=torch.Generator().manual_seed(0))
    ends = torch.cat([s, g])
    stands = ends.unsqueeze(1).expand(-1, 2, -1).contiguous()
    assert bool(certify_path(grid, robot, stands, P_SAFE).certified.all())
    assert bool(((ends - torch.tensor([2.625, 2.575], dtype=F64)).norm(dim=-1) > 0.2).all())  # none covers the cell


def test_coarse_grid_blocks_a_gap_between_unknown_cells_that_the_disc_cannot_pass():
    """A wall of unknown cells (0.5, above p_safe only right at their centres) with a 0.3 m gap: the
    raster's points, 2.5 cm off the centres, read 0.375, so the gap looked free; the disc (0.4 m
    across) touches both sides' peaks anywhere in it. The grid now bounds the disc at each free
    cell's centre: the gap is blocked and the query fails at once, cut off. A point robot passes."""
    from torchsgfp.offset import coarse_grid
    from torchsgfp.robots import PointRobot

    occ = torch.zeros((40, 40), dtype=F64)  # 0.1 m cells, rows are y
    occ[:, 20] = 0.5  # the wall at x in [2.0, 2.1]
    occ[20:23, 20] = 0.0  # its gap: y in [2.0, 2.3]
    grid = OccupancyGrid(occ, 0.1)
    coarse = coarse_grid(grid, 0.2, P_SAFE, 0.1, 0.3)
    assert not bool(coarse.free(torch.tensor([[2.05, 2.15]], dtype=F64))[0])
    start, goal = torch.tensor([1.0, 2.15], dtype=F64), torch.tensor([3.2, 2.15], dtype=F64)
    r = torchsgfp.plan(grid, start, goal, DiscRobot(0.2), seed=0)
    assert not bool(r.success[0]) and r.reason[0].startswith("no route on the coarse grid") and int(r.iterations[0]) == 0
    assert bool(torchsgfp.plan(grid, start, goal, PointRobot(2), seed=0).success[0])

"""Observed space: a map from scans is judged only where its beams reached; clearance margins."""
import math
import subprocess
import sys

import pytest
import torch

import torchsgfp
from torchsgfp import DiscRobot, HilbertMap, InvalidInputError, InvalidQueryError, plan, sample_queries
from torchsgfp.maps import ObservedMap, OccupancyGrid, load_map, observed_space, read_carmen
from torchsgfp.maps.observed import observed_cells
from torchsgfp.problem import finish, prepare_query

# th = pi/2: the 4 beams point along 0, 45, 90 and 135 degrees; 81.9 recurs, so it is the no-return code
FLASER = "FLASER 4 1.0 81.9 2.0 81.9 {x} {y} 1.5707963267948966 0 0 0 1.0 host 1.0\n"
ORIGIN = (0.512, 0.337)


def _log(tmp_path, lines: int = 20) -> str:
    path = tmp_path / "tiny.log"
    path.write_text(FLASER.format(x=ORIGIN[0], y=ORIGIN[1]) * lines)
    return str(path)


def _observed_at(grid: OccupancyGrid, points: torch.Tensor) -> torch.Tensor:
    """Whether the cell holding each point ``(N, 2)`` is observed, read at that cell's centre (the same
    for a bilinear or a cell-exact reading): 0 observed, 0.5 not."""
    ij = torch.floor((points - grid.origin) / grid.resolution)
    value = grid.verdict_occupancy(grid.origin + (ij + 0.5) * grid.resolution)
    assert ((value < 1e-6) | (value > 0.5 - 1e-6)).all()
    return value < 0.25


def _along(angle: float, distances) -> torch.Tensor:
    d = torch.tensor(distances, dtype=torch.float64)[:, None]
    return torch.tensor(ORIGIN, dtype=torch.float64) + d * torch.tensor([math.cos(angle), math.sin(angle)],
                                                                         dtype=torch.float64)


def test_observed_space_of_a_tiny_log(tmp_path):
    scans = read_carmen(_log(tmp_path))
    assert scans.usable_range == pytest.approx(2.0)  # the farthest return: no-returns count up to it
    grid = observed_space(scans, cell=0.05)
    grid = OccupancyGrid(grid.grid.double(), grid.resolution, origin=grid.origin.double())
    # the 1 m return along 0 degrees: its cells up to and including the end observed, none behind it
    assert _observed_at(grid, _along(0.0, [0.03, 0.3, 0.6, 0.97, 1.0])).all()
    assert not _observed_at(grid, _along(0.0, [1.08, 1.3, 1.8])).any()
    # the no-return along 45 degrees: free up to the usable range (2 m), no end point, nothing beyond
    assert _observed_at(grid, _along(math.pi / 4, [0.5, 1.2, 1.95])).all()
    assert not _observed_at(grid, _along(math.pi / 4, [2.1, 3.0, 10.0])).any()
    # between the beams nothing was seen
    assert not _observed_at(grid, _along(math.pi / 8, [0.5, 0.9])).any()
    # a shorter trusted range for no-returns
    short = observed_space(scans, cell=0.05, no_return_range=1.0)
    assert bool(_observed_at(short, _along(math.pi / 4, [0.9]).to(short.grid)))
    assert not bool(_observed_at(short, _along(math.pi / 4, [1.5]).to(short.grid)))


def test_observed_cells_lie_on_the_world_lattice(tmp_path):
    # ORIGIN (0.512, 0.337) is 0.012 m and 0.037 m into its 5 cm cell: the grid's corner is a whole number of cells
    grid = observed_space(read_carmen(_log(tmp_path)), cell=0.05)
    cells = grid.origin.double() / 0.05
    assert torch.allclose(cells, cells.round(), atol=1e-9)
    # one cell below the lowest observed cell: the 135-degree no-return ends at x -0.902 (cell -19), y from 0.337 (cell 6)
    assert grid.origin.tolist() == pytest.approx([-1.0, 0.25])


def test_a_negative_reading_observes_nothing_behind_the_sensor(tmp_path):
    path = tmp_path / "negative.log"
    path.write_text(FLASER.format(x=ORIGIN[0], y=ORIGIN[1]).replace(" 2.0 ", " -1.0 ") * 20)  # the 90-degree beam
    grid = observed_space(read_carmen(str(path)), cell=0.05)
    assert not _observed_at(grid.double(), _along(-math.pi / 2, [0.3, 0.6, 0.9])).any()
    assert _observed_at(grid.double(), _along(0.0, [0.5])).all()


def test_observed_cells_are_every_cell_a_segment_crosses():
    lower = torch.zeros(2, dtype=torch.float64)
    origin = torch.tensor([[0.5, 0.5]], dtype=torch.float64)  # cell (0, 0) of 1 m cells
    end = torch.tensor([[3.5, 1.7]], dtype=torch.float64)  # a shallow segment to cell (3, 1)
    seen = observed_cells(origin, end, lower, 1.0, (5, 3))
    # the segment y = 0.5 + 0.4 (x - 0.5) crosses y = 1 at x = 1.75: cells (0..1, 0) then (1..3, 1)
    expected = {(0, 0), (1, 0), (1, 1), (2, 1), (3, 1)}
    assert {tuple(c) for c in torch.nonzero(seen).tolist()} == expected


def _room(unobserved_strip: bool = True) -> ObservedMap:
    """A 4 m x 3 m free room (a Hilbert map fitted to free points inside, walls around), observed
    everywhere but a 0.6 m strip across it at x in [1.7, 2.3] when ``unobserved_strip``."""
    gen = torch.Generator().manual_seed(0)
    free = torch.rand(4000, 2, generator=gen, dtype=torch.float64) * torch.tensor([3.6, 2.6], dtype=torch.float64) + 0.2
    t = torch.rand(1500, generator=gen, dtype=torch.float64)
    walls = torch.cat([torch.stack([4 * t, 0 * t], -1), torch.stack([4 * t, 0 * t + 3], -1),
                       torch.stack([0 * t, 3 * t], -1), torch.stack([0 * t + 4, 3 * t], -1)])
    hilbert = HilbertMap(resolution=0.1, dtype=torch.float64, epochs=20, batch_size=1024).fit(
        torch.cat([free, walls]), torch.cat([torch.zeros(len(free)), torch.ones(len(walls))]).double(), generator=gen)
    observed = torch.zeros(60, 80, dtype=torch.float64)  # 0.05 m cells over [0, 4] x [0, 3]
    if unobserved_strip:
        observed[:, 34:46] = 0.5
    return ObservedMap(hilbert, OccupancyGrid(observed, 0.05))


def test_a_path_through_unobserved_space_is_not_safe_unless_unknown_is_free():
    m = _room()
    start, goal = [1.0, 1.5], [3.0, 1.5]
    assert float(m.hilbert.occupancy(torch.tensor([[2.0, 1.5]], dtype=torch.float64))) < 0.2  # the map reads free
    blocked = plan(m, start, goal, max_iterations=30)
    assert not bool(blocked.success[0])
    free = plan(m, start, goal, unknown="free", max_iterations=200)
    assert bool(free.success[0]), free.reason
    assert bool(plan(_room(unobserved_strip=False), start, goal, max_iterations=200).success[0])
    with pytest.raises(InvalidInputError, match="unknown"):
        plan(m, start, goal, unknown="maybe")


def test_start_in_unobserved_space_is_refused():
    with pytest.raises(InvalidQueryError, match="start"):
        plan(_room(), [2.0, 1.5], [3.0, 1.5])


def test_sample_queries_draws_no_end_in_unobserved_space(intel_map):
    assert isinstance(intel_map, ObservedMap)
    grid = intel_map.observed
    robot = DiscRobot(0.2)
    start, goal = sample_queries(intel_map, 16, robot, generator=torch.Generator().manual_seed(3), connected=False)
    ends = torch.cat([start, goal]).double()
    # every cell whose centre lies under the disc was observed (read from the grid itself)
    k = torch.arange(-5, 6, dtype=torch.float64)
    offsets = torch.stack(torch.meshgrid(k, k, indexing="ij"), -1).reshape(-1, 2) * grid.resolution
    cells = torch.floor((ends[:, None] - grid.origin.double()) / grid.resolution) + offsets / grid.resolution
    centres = grid.origin.double() + (cells + 0.5) * grid.resolution
    under = (centres - ends[:, None]).norm(dim=-1) <= 0.2
    col, row = cells.long().unbind(-1)
    values = grid.grid[row.clamp(0, grid.grid.shape[0] - 1), col.clamp(0, grid.grid.shape[1] - 1)]
    assert (values[under] == 0).all()
    # the Hilbert map alone reads free in unobserved space: the same draw there puts ends in it
    s2, g2 = sample_queries(intel_map.hilbert, 64, robot, generator=torch.Generator().manual_seed(3), connected=False)
    ends2 = torch.cat([s2, g2])
    assert bool((intel_map.observed.verdict_occupancy(ends2) > 0.45).any())


def test_saved_map_keeps_its_observed_space(tmp_path):
    m = _room()
    path = str(tmp_path / "room.pt")
    m.save(path)
    again = load_map(path)
    assert isinstance(again, ObservedMap)
    assert torch.equal(again.observed.grid, m.observed.grid) and torch.equal(again.hilbert.weight, m.hilbert.weight)
    bare = HilbertMap.load(path)  # the Hilbert map alone
    assert torch.equal(bare.weight, m.hilbert.weight)
    with pytest.raises(torchsgfp.MapFormatError, match="without observed space"):
        m.hilbert.save(path)
        ObservedMap.load(path)


def test_the_disk_cache_and_the_map_command_keep_the_observed_space(tmp_path, monkeypatch):
    from torchsgfp.cli import main
    from torchsgfp.maps import observed

    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path / "cache"))
    log = _log(tmp_path)
    first = load_map(log)
    assert isinstance(first, ObservedMap)
    monkeypatch.setattr(observed, "observed_space", lambda *a, **k: pytest.fail("cast the beams again"))
    again = load_map(log)  # read from the cache entry
    assert isinstance(again, ObservedMap) and torch.equal(again.observed.grid, first.observed.grid)
    monkeypatch.undo()
    assert main(["map", log, "--out", str(tmp_path / "m.pt"), "--quiet"]) == 0
    saved = load_map(str(tmp_path / "m.pt"))
    assert isinstance(saved, ObservedMap) and torch.equal(saved.observed.grid, first.observed.grid)


def _door(width: float) -> OccupancyGrid:
    """A 6 m x 3 m room of 0.05 m cells split by a wall at x in [2.5, 3.5] with a door ``width`` wide
    about y = 1.5."""
    grid = torch.zeros(60, 120, dtype=torch.float64)
    grid[[0, -1], :] = 1.0
    grid[:, [0, -1]] = 1.0
    cells = round(width / 0.05)
    wall = torch.ones(60, dtype=torch.bool)
    wall[30 - cells // 2:30 + cells // 2] = False
    grid[wall, 50:70] = 1.0
    return OccupancyGrid(grid, 0.05)


def _wall_distance(m: OccupancyGrid, points: torch.Tensor) -> torch.Tensor:
    """Exact distance (m) from ``points (N, 2)`` to the nearest blocked cell taken as a square."""
    rows, cols = torch.nonzero(m.grid > 0.45, as_tuple=True)
    lo = torch.stack([cols, rows], -1).double() * m.resolution
    gap = torch.maximum(lo[None] - points[:, None], points[:, None] - (lo[None] + m.resolution)).clamp(min=0)
    return gap.norm(dim=-1).amin(-1)


def _judged(m: OccupancyGrid, waypoints, clearance: float) -> bool:
    """Whether ``finish`` (where plan() decides success) calls the disc's path along ``waypoints`` safe."""
    w = torch.tensor(waypoints, dtype=torch.float64)
    query = prepare_query(m, w[0], w[-1], None, 0.45, clearance)
    zero = torch.zeros(1, dtype=torch.long)
    return bool(finish(m, query, w[None], samples=zero, iterations=zero, map_queries=0).success[0])


def test_clearance_refuses_a_path_5_cm_from_a_wall_and_accepts_one_15_cm_clear():
    m = _door(0.7)  # the dividing wall's face is at x = 2.5 below y = 1.15
    near = [[1.9, 0.4], [2.25, 0.7], [1.9, 1.0]]  # the 0.2 m disc comes within 5 cm of the wall
    clear = [[1.9, 0.4], [2.15, 0.7], [1.9, 1.0]]  # ... 15 cm
    assert _judged(m, near, 0.0)
    assert not _judged(m, near, 0.1)
    assert _judged(m, clear, 0.1)


def test_clearance_plans_keep_their_margin():
    start, goal = [1.0, 1.5], [5.0, 1.5]
    assert not bool(plan(_door(0.6), start, goal, clearance=0.1, max_iterations=60).success[0])  # 10 cm a side
    wide = _door(0.8)  # 20 cm each side of the 0.2 m disc (the route grid's 0.1 m cells close narrower doors)
    ok = plan(wide, start, goal, clearance=0.1, max_iterations=300)
    assert bool(ok.success[0]), ok.reason
    dense = torchsgfp.safety.dense.densify(ok.waypoints[:1].double(), DiscRobot(0.2), 0.005)[0]
    assert float(_wall_distance(wide, dense).min()) >= 0.3 - 1e-6  # the disc's 0.2 m and the 0.1 m margin
    with pytest.raises(InvalidQueryError, match="start"):
        plan(wide, [2.25, 0.8], goal, clearance=0.1)  # the disc is 0.25 m from the wall's face: the margin is not
    with pytest.raises(InvalidInputError, match="clearance"):
        plan(wide, start, goal, clearance=-0.1)


def test_cli_unknown_and_clearance_flags(tmp_path):
    base = [sys.executable, "-m", "torchsgfp.cli", "plan", "--out-dir", str(tmp_path), "--quiet"]
    bad = subprocess.run(base + ["--clearance", "-1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--clearance" in bad.stderr and bad.stderr.count("\n") == 1
    bad = subprocess.run(base + ["--unknown", "maybe"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--unknown" in bad.stderr


def test_inflated_robots_grow_their_footprint_and_keep_their_configurations():
    disc = DiscRobot(0.2).inflated(0.1)
    assert isinstance(disc, DiscRobot) and disc.radius == pytest.approx(0.3)
    assert DiscRobot(0.2).inflated(0.0).radius == 0.2
    base = torchsgfp.SE2Robot.rectangle(0.6, 0.4)
    grown = base.inflated(0.1)
    q = torch.tensor([[1.0, 2.0, 0.3]], dtype=torch.float64)
    (c0, r0), (c1, r1) = base.footprint_balls(q), grown.footprint_balls(q)
    assert torch.equal(c0, c1) and torch.allclose(r1, r0 + 0.1)
    body, points = base(q)[0], grown(q)[0]
    assert points.shape[0] == 17 * body.shape[0] and torch.equal(points[: len(body)], body)
    rim = points[len(body):].view(len(body), 16, 2)  # 16 directions round each body point, 0.1 m out
    assert torch.allclose((rim - body[:, None]).norm(dim=-1), torch.full((len(body), 16), 0.1, dtype=torch.float64))
    assert grown.mobile_base and grown.dof == 3 and grown.joint_limits is None
    with pytest.raises(InvalidInputError, match="radius"):
        DiscRobot(0.2).inflated(-0.1)

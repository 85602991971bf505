import re

import pytest
import torch

from conftest import data_file
from torchsgfp import InvalidInputError, MapFormatError, OccupancyGrid, load_map
from torchsgfp.maps.movingai import cell_centres, read_movingai_map, read_scenarios


def test_arena_cells_in_movingai_coordinates():
    m = read_movingai_map(data_file("movingai", "arena.map"), resolution=1)
    assert isinstance(m, OccupancyGrid) and tuple(m.grid.shape) == (49, 49) and m.resolution == 1.0
    # line 0 is all trees; line 1 is "TTT............TTTT.TTT..." (cells x = 0..2 trees, 3..14 free)
    assert (m.grid[0] == 1).all()
    assert m.grid[1, :3].tolist() == [1, 1, 1] and (m.grid[1, 3:15] == 0).all() and m.grid[1, 15] == 1
    centre = cell_centres(torch.tensor([[3, 1], [2, 1], [24, 7]]), 1)  # free, tree, tree ("T......TT" on line 7)
    assert m(centre).tolist() == pytest.approx([0.0, 1.0, 1.0])
    assert m.bounds().flatten().tolist() == [0.0, 0.0, 49.0, 49.0]


def test_default_resolution_is_metric_and_scales_positions_and_lengths():
    m = read_movingai_map(data_file("movingai", "arena.map"))
    assert m.resolution == 0.1 and m.bounds().flatten().tolist() == pytest.approx([0.0, 0.0, 4.9, 4.9])
    # the same cells as above, now 0.1 m apart: cell (3, 1) is free, (2, 1) a tree
    assert m(torch.tensor([[0.35, 0.15], [0.25, 0.15]])).tolist() == pytest.approx([0.0, 1.0], abs=1e-5)
    s = read_scenarios(data_file("movingai", "arena.map.scen"), resolution=0.25)
    assert s.resolution == 0.25 and s.start[0].tolist() == pytest.approx([0.375, 2.875])
    assert s.optimal[2].item() == pytest.approx(3.41421 * 0.25)
    for reader in (read_movingai_map, read_scenarios):
        with pytest.raises(InvalidInputError, match="resolution"):
            reader(data_file("movingai", "arena.map.scen"), resolution=0)


def test_scenarios_of_the_real_files():
    s = read_scenarios(data_file("movingai", "arena.map.scen"), resolution=1)
    assert len(s) == 160 and s.size == (49, 49) and s.map_name[0] == "maps/dao/arena.map"
    # first line: bucket 0, start (1, 11), goal (1, 12), optimal 1
    assert s.bucket[0] == 0 and s.start[0].tolist() == [1.5, 11.5] and s.goal[0].tolist() == [1.5, 12.5]
    assert s.optimal[2].item() == pytest.approx(3.41421)
    grid = read_movingai_map(data_file("movingai", "arena.map"), resolution=1)
    assert (grid(s.start) < 1e-9).all() and (grid(s.goal) < 1e-9).all()  # every scenario joins free cells
    maze = read_scenarios(data_file("movingai", "maze512-32-9.map.scen"))
    assert len(maze) == 8010 and maze.size == (512, 512) and int(maze.bucket.max()) == 800
    # octile lengths are at least the straight line between the cell centres (both in metres)
    assert ((maze.goal - maze.start).norm(dim=-1) <= maze.optimal + 1e-5).all()
    assert maze.optimal.max().item() == pytest.approx(320.370180205, abs=1e-6)  # 3203.70180205 cells


def test_load_map_reads_map_files_by_suffix():
    m = load_map(data_file("movingai", "maze512-32-9.map"))
    assert tuple(m.grid.shape) == (512, 512) and 0 < float(m.grid.mean()) < 0.1 and m.resolution == 0.1


MAP_CASES = [
    ("type octile\nheight 2\nwidth 3\n...\n...\n", "no 'map' line"),
    ("type tile\nheight 2\nwidth 3\nmap\n...\n...\n", "expected 'type octile'"),
    ("type octile\nheight x\nwidth 3\nmap\n...\n...\n", "integer 'height' and 'width'"),
    ("type octile\nheight 3\nwidth 3\nmap\n...\n...\n", "header says 3 lines of cells, found 2"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n..\n", "line 1 of the map has 2 cells"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n.X.\n", "unknown terrain 'X'"),
]
SCENARIO_CASES = [
    ("0\tm.map\t4\t4\t0\t0\t1\t1\t1.4\n", "first line must be 'version 1'"),
    ("version 2\n", "unsupported scenario version '2'"),
    ("version 1\n", "no scenarios"),
    ("version 1\n0\tm.map\t4\t4\t0\t0\t1\n", "line 2: expected 9 fields"),
    ("version 1\n0\tm.map\t4\t4\t0\t0\t1\t1\tlong\n", "line 2: bucket, sizes"),
    ("version 1\n0\tm.map\t4\t4\t0\t0\t9\t1\t1.4\n", "line 2: start or goal outside the 4 x 4 map"),
    ("version 1\n0\tm.map\t4\t4\t0\t0\t1\t1\tnan\n", "line 2: optimal length must be"),
    ("version 1\n0\tm.map\t4\t4\t0\t0\t1\t1\t1.4\n0\tm.map\t5\t4\t0\t0\t1\t1\t1.4\n", "scenarios name maps of 2 different sizes"),
]


@pytest.mark.parametrize("name,reader,text,message", [("bad.map", read_movingai_map, *c) for c in MAP_CASES]
                         + [("bad.scen", read_scenarios, *c) for c in SCENARIO_CASES])
def test_bad_files_are_named(tmp_path, name, reader, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MapFormatError, match=rf"{re.escape(name)}: .*{message}"):
        reader(path)


def test_route_clearance_zero_gives_the_octile_shortest_route():
    """The coarse search with no clearance band finds the scenario file's optimal octile routes; a
    band keeps routes off the walls at a price in length; a negative band is refused."""
    from torchsgfp.safety.dense import path_length
    from torchsgfp.problem import offset_waypoints, prepare_query
    from torchsgfp.robots import PointRobot

    grid = read_movingai_map(data_file("movingai", "arena.map"))
    s = read_scenarios(data_file("movingai", "arena.map.scen"))
    query = prepare_query(grid, s.start[-40:], s.goal[-40:], PointRobot(2), 0.45)  # the 40 longest
    shortest = path_length(offset_waypoints(grid, query, "search", route_clearance=0)[0]) / s.optimal[-40:]
    assert shortest.tolist() == pytest.approx([1.0] * 40, abs=1e-3)
    banded = path_length(offset_waypoints(grid, query, "search", route_clearance=0.15)[0]) / s.optimal[-40:]
    assert (banded >= 1 - 1e-3).all() and banded.max() > 1.02
    with pytest.raises(InvalidInputError, match="route_clearance"):
        offset_waypoints(grid, query, "search", route_clearance=-1)


def test_route_graph_is_symmetric_so_a_directed_search_is_exact():
    """grid_route runs Dijkstra as directed (SciPy would symmetrise an undirected graph on every
    call): that is exact only while every edge weighs the same both ways, with a clearance band."""
    from torchsgfp.offset import coarse_grid, grid_route

    grid = coarse_grid(read_movingai_map(data_file("movingai", "arena.map")), 0.2, 0.45, 0.1, 0.3)
    grid_route(grid, torch.tensor([[1.0, 1.0]]), torch.tensor([[3.0, 3.0]]))  # builds the graph
    matrix = grid.graph[2]
    assert matrix.nnz > 1000 and grid.penalty.max() > 0
    assert abs(matrix - matrix.T).max() == 0


def test_long_maze_routes_round_thin_wall_ends_safely():
    """Three maze scenarios of 280 to 304 m whose routes turn back round the end of a thin wall: the
    time features fitted them through the wall, where every sample is rejected, and they ran all
    500 iterations unsafe. Their routes are now widened where the fit cuts (planner.fit_route):
    searched again with a wider penalty band and pushed further off the walls."""
    import torchsgfp
    from torchsgfp.robots import PointRobot

    grid = read_movingai_map(data_file("movingai", "maze512-32-9.map"))
    s = read_scenarios(data_file("movingai", "maze512-32-9.map.scen"))
    rows = torch.tensor([7007, 7200, 7603])
    r = torchsgfp.plan(grid, s.start[rows], s.goal[rows], PointRobot(2), seed=0)
    assert r.success.all() and (r.max_occupancy <= 0.45).all()
    assert (r.iterations < 100).all()
    ratio = r.length / s.optimal[rows]
    assert (ratio >= 0.98).all() and (ratio <= 1.06).all()


@pytest.mark.parametrize("name", ["room-64-64-8", "warehouse-10-20-10-2-1"])
def test_a_point_robot_passes_one_cell_doors_and_aisles(name):
    """Random connected pairs through one-cell doors (room) and aisles (warehouse) with plan()'s
    defaults: every one safe, within 5% (median) of the octile shortest route (the coarse search
    with no clearance band). The route push used to zigzag a route across a one-cell aisle, whose
    fit then left it for the walls."""
    import torchsgfp
    from torchsgfp.safety.dense import path_length
    from torchsgfp.problem import offset_waypoints, prepare_query
    from torchsgfp.robots import PointRobot

    grid = read_movingai_map(data_file("movingai", f"{name}.map"))
    robot = PointRobot(2)
    start, goal = torchsgfp.sample_queries(grid, 12, robot, generator=torch.Generator().manual_seed(5), connected=True)
    start, goal = ((torch.floor(p / 0.1) + 0.5) * 0.1 for p in (start, goal))  # cell centres, as the benchmark's
    r = torchsgfp.plan(grid, start, goal, robot, seed=0)
    assert r.success.all() and (r.max_occupancy <= 0.45).all()
    shortest = path_length(offset_waypoints(grid, prepare_query(grid, start, goal, robot, 0.45), "search",
                                            route_clearance=0)[0])
    assert float((r.length / shortest).median()) <= 1.05

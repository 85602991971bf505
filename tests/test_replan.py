"""Ground-truth ray casting, the optimistic view, warm replanning and a short exploration run."""
import math

import pytest
import torch
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

import torchsgfp
from torchsgfp.safety.dense import dense_check
from torchsgfp.errors import InvalidInputError, InvalidQueryError
from torchsgfp.exploration import SimulatedLaser, explore, partly_observed, retreat
from torchsgfp.maps import OccupancyGrid, intel_log, read_carmen
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.maps.bayesian import BayesianHilbertMap
from torchsgfp.maps.raycast import LogOddsGrid, traverse
from torchsgfp.optim import RobbinsMonro
from torchsgfp.result import PlanStatus
from torchsgfp.maps.optimistic import OptimisticMap
from torchsgfp.path import resample_by_arc_length
from torchsgfp.replan import Replanner, reanchor, safe_prefix


@pytest.fixture(scope="module")
def intel_start():
    """The first 150 scans of the Intel log, their ground-truth grid and the robot poses."""
    scans = read_carmen(intel_log()).select(torch.arange(150))
    world = LogOddsGrid.from_scans(scans)
    first = torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1
    return scans, world, scans.origin[first]


@settings(max_examples=40, deadline=None)
@given(ox=st.floats(0.3, 2.7), oy=st.floats(0.3, 2.7), angle=st.floats(-math.pi, math.pi), length=st.floats(0.01, 2.5))
def test_traverse_finds_exactly_the_cells_a_ray_crosses(ox, oy, angle, length):
    cell, shape = 0.1, (30, 30)
    origin = torch.tensor([[ox, oy]], dtype=torch.float64)
    d = torch.tensor([[math.cos(angle), math.sin(angle)]], dtype=torch.float64)
    _, index, enter, last = traverse(origin, d, torch.tensor([length], dtype=torch.float64),
                                     torch.zeros(2, dtype=torch.float64), cell, shape)
    t = torch.linspace(0, length, 20001, dtype=torch.float64)
    p = origin + t[:, None] * d
    ij = torch.floor(p / cell).long()
    edge = ((p / cell - torch.round(p / cell)).abs() < 1e-6).any(-1)  # samples on a grid line: ambiguous
    ok = ((ij >= 0) & (ij < 30)).all(-1) & ~edge
    sampled = set((ij[ok, 0] * 30 + ij[ok, 1]).tolist())
    found = index.tolist()
    assert len(found) == len(set(found))  # no cell twice
    assert sampled <= set(found)
    assert all(math.isclose(a, b) or a < b for a, b in zip(enter.tolist(), enter.tolist()[1:]))
    if ok[-1]:
        assert int(index[last][0]) == int(ij[-1, 0] * 30 + ij[-1, 1])


def test_cast_meets_a_wall_at_its_distance():
    grid = LogOddsGrid(torch.full((40, 40), -1.0), torch.zeros(40, 40, dtype=torch.long),
                       torch.ones(40, 40, dtype=torch.long), torch.zeros(2, dtype=torch.float64), 0.1)
    grid.log_odds[30, :] = 2.0  # a wall of cells 3.0 <= x < 3.1
    origin = torch.tensor([0.55, 2.0], dtype=torch.float64)
    angles = torch.linspace(-0.6, 0.6, 13, dtype=torch.float64)
    ranges = grid.cast(origin, angles, 10.0, solid=grid.occupied)
    assert torch.allclose(ranges, (3.0 - 0.55) / angles.cos(), atol=1e-9)
    away = grid.cast(origin, torch.tensor([math.pi], dtype=torch.float64), 10.0, solid=grid.occupied)
    assert float(away) == 10.0  # leaves the grid without meeting anything


def test_truth_grid_of_real_scans(intel_start):
    scans, world, poses = intel_start
    ij, inside = world.cells_of(scans.endpoints())
    assert bool(inside.all())
    assert float(world.occupied[ij[:, 0], ij[:, 1]].double().mean()) > 0.7  # most hit cells stay occupied (grazing beams clear some)
    ij, _ = world.cells_of(poses)
    assert not bool(world.occupied[ij[:, 0], ij[:, 1]].any())  # where the robot stood is free
    walls = world.wall_distance()
    solid = torch.nonzero(world.solid()).double()
    centres = world.lower + (solid + 0.5) * world.cell
    probe = poses[::7]
    exact, _ = cKDTree(centres.numpy()).query(probe.numpy())
    # the distance to the nearest solid square lies between centre distance less half a diagonal and it
    assert torch.allclose(walls(probe), torch.from_numpy(exact) - world.cell * math.sqrt(0.5), atol=1e-9)
    inside = centres[:5]
    assert bool((walls(inside) == 0).all())


def test_resample_and_reanchor():
    wp = torch.tensor([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    out = resample_by_arc_length(wp[None], 8)[0]
    assert torch.equal(out[0], wp[0]) and torch.equal(out[-1], wp[-1])
    steps = (out[1:] - out[:-1]).norm(dim=-1)
    assert torch.allclose(steps, torch.full_like(steps, 1.0), atol=1e-5)
    q = torch.tensor([2.9, 0.2])
    tail = reanchor(out, q)
    assert torch.equal(tail[0], q) and torch.equal(tail[-1], wp[-1]) and len(tail) < len(out)


def test_safe_prefix_stops_before_a_wall():
    p = torch.full((60, 60), 0.05, dtype=torch.float64)
    p[:, 30:] = 0.95  # a wall from x = 3 m
    grid = OccupancyGrid(p, 0.1)
    robot = torchsgfp.DiscRobot(0.2).to(dtype=torch.float64)
    wp = torch.tensor([[1.0, 3.0], [5.0, 3.0]], dtype=torch.float64)
    prefix = safe_prefix(grid, robot, wp, 10.0, 0.45)
    reach = float(prefix[-1, 0])
    assert 2.2 < reach < 2.8
    assert float(dense_check(grid, robot, prefix.unsqueeze(0)).max_occupancy[0]) <= 0.45
    short = safe_prefix(grid, robot, wp, 0.5, 0.45)
    assert float((short[-1] - wp[0]).norm()) <= 0.5 + 1e-9
    blocked = safe_prefix(grid, robot, torch.tensor([[3.5, 3.0], [5.0, 3.0]], dtype=torch.float64), 1.0, 0.45)
    assert len(blocked) == 1


def streamed_map(scans, count):
    m = BayesianHilbertMap()
    gen = torch.Generator().manual_seed(0)
    for s in range(count):
        keep = scans.scan == s
        m.update_scan(scans.origin[keep][0], scans.angle[keep], scans.range[keep], scans.max_range, gen)
    return m


def test_optimistic_view_reads_unknown_space_as_p_unknown(intel_start):
    scans, _, poses = intel_start
    m = streamed_map(scans, 40)
    lo, hi = m.bounds()
    region = torch.stack([lo - 10, hi + 10])
    view = OptimisticMap(m, region, p_unknown=0.3)
    far = (hi + 5).unsqueeze(0)
    assert float(view.occupancy(far)) == pytest.approx(0.3)
    seen = scans.endpoints()[:200].float()
    assert torch.allclose(view.occupancy(seen), m.occupancy(seen), atol=0.05)
    assert bool((view.occupancy_bound(seen, 0.1) >= view.occupancy(seen) - 1e-6).all())
    # the mean view's raster (lattice sums) against point queries, the quantile view's is point queries
    lower, counts = lo.double() - 1.0, [int(float(hi[0] - lo[0]) / 0.1) + 20, int(float(hi[1] - lo[1]) / 0.1) + 20]
    lattice = view.raster(lower, 0.1, counts)
    points = OccupancyMap.raster(view, lower, 0.1, counts)
    assert lattice.shape == points.shape == (counts[1], counts[0]) and lattice.dtype == points.dtype
    assert float((lattice - points).abs().max()) < 1e-4 and float(lattice.amax()) > 0.9  # walls, not only free space
    upper = OptimisticMap(m, region, k=1.645)
    assert torch.equal(upper.raster(lower, 0.1, counts), OccupancyMap.raster(upper, lower, 0.1, counts))
    with pytest.raises(InvalidInputError, match="p_unknown"):
        OptimisticMap(m, region, p_unknown=1.5)
    with pytest.raises(InvalidInputError, match="region"):
        OptimisticMap(m, region.flip(0))


def test_replanner_keeps_repairs_and_replans(intel_start):
    scans, _, poses = intel_start
    m = streamed_map(scans, 150)
    robot = torchsgfp.DiscRobot(0.2)
    safe = m.occupancy(robot(poses.float())).amax(-1) < 0.2
    start, goal = poses[safe][0].float(), poses[safe][-1].float()
    rp = Replanner(m, goal, robot, seed=0, fresh_budget_s=10.0)  # a fresh plan in one call, however loaded the machine
    first = rp.replan(start)
    assert first.kind == "fresh" and first.success, first.reason
    along = first.waypoints[len(first.waypoints) // 4]
    second = rp.replan(along)
    assert second.kind == "kept" and torch.equal(second.waypoints[0], along)
    # a wall appears across the rest of the path: the kept path no longer passes
    mid = second.waypoints[len(second.waypoints) // 2]
    tangent = second.waypoints[len(second.waypoints) // 2 + 5] - mid
    normal = torch.stack([-tangent[1], tangent[0]]) / tangent.norm()
    wall = mid + torch.linspace(-0.5, 0.5, 40)[:, None] * normal
    for _ in range(5):
        m.update(wall.double(), torch.ones(40, dtype=torch.float64))
    third = rp.replan(along)
    assert third.kind in ("warm", "fresh") and third.success, third.reason
    assert float(dense_check(m, robot, third.waypoints.unsqueeze(0)).max_occupancy[0]) <= 0.45
    assert rp.calls == 3


def test_short_exploration_reaches_without_collision(intel_start):
    scans, world, poses = intel_start
    walls = world.wall_distance()
    clear = poses[walls(poses) > 0.45]
    start = clear[0]
    gap = (clear - start).norm(dim=-1)
    goal = clear[torch.nonzero((gap > 2.5) & (gap < 4.0)).flatten()[0]]
    occ = torch.nonzero(world.occupied).double()
    region = torch.stack([world.lower + occ.amin(0) * world.cell, world.lower + (occ.amax(0) + 1) * world.cell])
    ep = explore(world, walls, SimulatedLaser(world, noise=0.02), start, goal, region, time_limit=20.0, seed=0)
    assert ep.reached and ep.collisions == 0 and ep.status == PlanStatus.SUCCESS and ep.reason == ""
    assert ep.driven >= float((goal - start).norm()) - 1e-3
    # independent clearance: every driven disc against the solid cells' squares
    solid = torch.nonzero(world.solid()).double()
    centres = world.lower + (solid + 0.5) * world.cell
    dist, _ = cKDTree(centres.numpy()).query(ep.trajectory.double().numpy())
    assert float(dist.min()) - world.cell * math.sqrt(0.5) >= 0.2
    assert sum(ep.replans.values()) == ep.steps and len(ep.latency) == ep.steps


def test_retreat_backs_up_the_way_it_came_and_never_past_the_start():
    t = torch.linspace(0, 1, 101, dtype=torch.float64)
    trail = torch.stack([t, t.square()], -1)  # an L-ish curve, points about 1-2 cm apart
    moved, left = retreat(trail, 0.1)
    assert torch.equal(moved[0], trail[-1]) and torch.equal(moved[-1], left[-1])
    assert torch.equal(moved, trail.flip(0)[: len(moved)])  # exactly the driven configurations, backwards
    steps = (moved[1:] - moved[:-1]).norm(dim=-1)
    assert 0.1 - float(steps.max()) < float(steps.sum()) <= 0.1
    assert torch.equal(left, trail[: len(trail) - len(moved) + 1])
    moved, left = retreat(trail[:3], 10.0)  # asked for more than the way back: stops at the start
    assert torch.equal(moved, trail[:3].flip(0)) and torch.equal(left, trail[:1])
    moved, left = retreat(trail[:1], 1.0)  # at the start: nowhere to go
    assert len(moved) == 1 and torch.equal(left, trail[:1])


def test_fresh_plan_falls_back_to_a_finer_grid_that_keeps_a_doorway_open():
    cell = 0.05
    occ = torch.full((120, 200), 0.05, dtype=torch.float64)  # 6 m x 10 m, rows are y
    occ[:, 98:102] = 0.95  # a wall at x = 5 m ...
    occ[53:67, 98:102] = 0.05  # ... with a 0.7 m doorway
    grid = OccupancyGrid(occ, cell)
    start, goal = torch.tensor([2.0, 1.0], dtype=torch.float64), torch.tensor([8.0, 5.0], dtype=torch.float64)
    coarse = Replanner(grid, goal, grid_cell=0.6, seed=0).replan(start)
    assert not coarse.success and "coarse grid" in coarse.reason  # 0.6 m cells close the doorway
    fine = Replanner(grid, goal, grid_cell=0.6, fine_grid_cell=0.1, seed=0, fresh_budget_s=10.0).replan(start)
    assert fine.kind == "fresh" and fine.success, fine.reason
    assert float(dense_check(grid, torchsgfp.DiscRobot(0.2), fine.waypoints.unsqueeze(0)).max_occupancy[0]) <= 0.45
    with pytest.raises(InvalidInputError, match="fine_grid_cell"):
        Replanner(grid, goal, fine_grid_cell=0.0)


def test_a_fresh_plan_out_of_budget_goes_on_at_the_next_call():
    cell = 0.05
    occ = torch.full((120, 200), 0.05, dtype=torch.float64)
    occ[:, 98:102] = 0.95
    occ[53:67, 98:102] = 0.05  # the 0.7 m doorway of the test above: 0.6 m cells close it
    grid = OccupancyGrid(occ, cell)
    start, goal = torch.tensor([2.0, 1.0], dtype=torch.float64), torch.tensor([8.0, 5.0], dtype=torch.float64)
    rp = Replanner(grid, goal, grid_cell=0.6, fine_grid_cell=0.1, seed=0, fresh_budget_s=1e-9)  # one stage a call
    answers = [rp.replan(start)]
    while answers[-1].kind == "partial" and len(answers) < 12:
        assert not answers[-1].success and answers[-1].waypoints is None and rp.waypoints is None
        answers.append(rp.replan(start))
    assert answers[0].kind == "partial" and "stage" in answers[0].reason  # the 0.6 m search failed: on to 0.1 m
    assert answers[-1].kind == "fresh" and answers[-1].success and answers[-1].certified, [a.kind for a in answers]
    assert rp.fresh_plans == 1  # one fresh plan, over several calls
    assert float(dense_check(grid, torchsgfp.DiscRobot(0.2), answers[-1].waypoints.unsqueeze(0)).max_occupancy[0]) <= 0.45
    assert rp.replan(start).kind == "kept"
    with pytest.raises(InvalidInputError, match="fresh_budget_s"):
        Replanner(grid, goal, fresh_budget_s=0.0)


def test_a_full_plan_over_several_calls_goes_on_with_its_step_sizes():
    grid = OccupancyGrid(torch.full((40, 40), 0.05, dtype=torch.float64), 0.05)
    goal = torch.tensor([1.5, 1.5], dtype=torch.float64)
    schedule = Replanner(grid, goal)._schedule(30)
    default = RobbinsMonro(0.01, tau=50.0, kappa=0.6)  # plan()'s
    assert [schedule(n) for n in (0, 1, 70)] == pytest.approx([default(30), default(31), default(100)], rel=1e-12)
    own = Replanner(grid, goal, lr=RobbinsMonro(0.02, tau=10.0, kappa=0.8))._schedule(5)
    assert own(3) == pytest.approx(RobbinsMonro(0.02, tau=10.0, kappa=0.8)(8), rel=1e-12)


def test_a_start_whose_footprint_is_not_certified_is_held_without_planning():
    occ = torch.full((100, 100), 0.05, dtype=torch.float64)  # 5 cm cells, rows are y
    occ[51, 52] = 0.95  # one occupied cell inside the disc at (2.5, 2.5), between its sampled body points
    grid = OccupancyGrid(occ, 0.05)
    start, goal = torch.tensor([2.5, 2.5], dtype=torch.float64), torch.tensor([4.0, 4.0], dtype=torch.float64)
    robot = torchsgfp.DiscRobot(0.2)
    assert float(grid.occupancy(robot(start[None])).max()) <= 0.45  # the sampled points pass...
    with pytest.raises(InvalidQueryError, match="whole footprint: occupancy bound 0.950"):  # ... the footprint not
        torchsgfp.plan(grid, start, goal, robot, max_iterations=10)
    rp = Replanner(grid, goal, robot, seed=0, fresh_budget_s=10.0)
    held = rp.replan(start)
    assert held.kind == "held" and not held.success and "not certified" in held.reason
    assert rp.fresh_plans == 0 and rp.waypoints is None  # nothing planned
    occ[51, 52] = 0.05  # a spot whose sampled points fail is plan()'s to refuse, as before
    occ[51:53, 50:56] = 0.95
    with pytest.raises(InvalidQueryError):
        Replanner(OccupancyGrid(occ, 0.05), goal, robot).replan(start)
    assert rp.replan(torch.tensor([1.0, 1.0], dtype=torch.float64)).success  # a clear start plans


def boxed_goal_grid():
    """A 5 m square floor, its goal (3.75, 3.75) walled in by a closed box: no route reaches it."""
    occ = torch.full((100, 100), 0.05, dtype=torch.float64)  # rows are y, 5 cm cells
    occ[60:91, 60:64] = occ[60:91, 87:91] = occ[60:64, 60:91] = occ[87:91, 60:91] = 0.95
    return OccupancyGrid(occ, 0.05), torch.tensor([3.75, 3.75], dtype=torch.float64)


def test_replanner_waits_longer_after_each_failed_fresh_plan_then_gives_up_on_a_cut_off_goal():
    grid, goal = boxed_goal_grid()
    start = torch.tensor([1.0, 1.0], dtype=torch.float64)
    rp = Replanner(grid, goal, grid_cell=0.2, max_wait=2, give_up=3, seed=0)
    answers = [rp.replan(start) for _ in range(7)]
    assert [a.kind for a in answers] == ["fresh", "held", "fresh", "held", "held", "fresh", "unreachable"]
    assert not any(a.success for a in answers)
    assert answers[0].reason.startswith("no route on the coarse grid") and answers[0].status == PlanStatus.CUT_OFF
    assert answers[-1].status == PlanStatus.CUT_OFF and answers[1].status is None  # held while waiting: undecided
    assert "given up after 3 fresh plans" in answers[-1].reason and "no route on the coarse grid" in answers[-1].reason
    assert rp.fresh_plans == 3
    for bad in ({"max_wait": -1}, {"give_up": 0}, {"quick_iterations": (0,)}, {"quick_iterations": 6}):
        with pytest.raises(InvalidInputError, match=next(iter(bad))):
            Replanner(grid, goal, **bad)


def test_a_rejected_kept_path_is_optimised_not_kept():
    occ = torch.full((100, 100), 0.05, dtype=torch.float64)
    grid = OccupancyGrid(occ, 0.05)
    start, goal = torch.tensor([1.0, 1.0], dtype=torch.float64), torch.tensor([4.0, 3.0], dtype=torch.float64)
    rp = Replanner(grid, goal, seed=0, fresh_budget_s=10.0)
    first = rp.replan(start)
    assert first.kind == "fresh" and first.success and first.certified and first.status == PlanStatus.SUCCESS
    kept = rp.replan(start)
    assert kept.kind == "kept" and kept.success and not kept.certified
    rp.reject()
    again = rp.replan(start)
    assert again.kind == "warm" and again.success and again.certified
    assert rp.replan(start).kind == "kept"  # the warm path replaced the rejected one


def test_a_rejected_kept_path_does_not_cut_short_the_fresh_plan_under_way():
    occ = torch.full((120, 200), 0.05, dtype=torch.float64)  # the doorway of the tests above: 0.6 m cells close it
    occ[:, 98:102] = 0.95
    occ[53:67, 98:102] = 0.05
    occ[41, 63] = 0.95  # a cell 4-11 cm beside the kept path's first leg: between the disc's sampled points
    grid = OccupancyGrid(occ, 0.05)
    start, goal = torch.tensor([2.0, 1.0], dtype=torch.float64), torch.tensor([8.0, 5.0], dtype=torch.float64)
    rp = Replanner(grid, goal, grid_cell=0.6, fine_grid_cell=0.1, seed=0, budget_s=1e-9, min_iterations=1,
                   fresh_budget_s=1e-9)  # one stage a call
    rp.waypoints = torch.tensor([[2.0, 1.0], [4.4, 3.0], [5.6, 3.0], [8.0, 5.0]], dtype=torch.float64)
    assert rp.replan(start).kind == "kept"  # its dense check passes
    rp.reject()  # e.g. the robot could not drive along it
    answers = [rp.replan(start)]
    assert answers[0].kind == "partial", (answers[0].kind, answers[0].reason)  # the warm repair failed: a fresh plan began
    while answers[-1].kind == "partial" and len(answers) < 20:
        answers.append(rp.replan(start))
    assert answers[-1].kind == "fresh" and answers[-1].success, [a.kind for a in answers]  # never "kept" in between
    assert rp.fresh_plans == 1 and len(answers) >= 2
    assert rp.replan(start).kind == "kept"  # the fresh path replaced the rejected one


def test_partly_observed_surroundings_are_free_space_the_map_has_not_seen():
    n = 100  # a 5 m square world, all free and known
    world = LogOddsGrid(torch.full((n, n), -1.0), torch.zeros(n, n, dtype=torch.long),
                        torch.ones(n, n, dtype=torch.long), torch.zeros(2, dtype=torch.float64), 0.05)
    g = torch.arange(0.0, 2.55, 0.05, dtype=torch.float64)
    seen = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)  # free points over [0, 2.5]^2
    m = BayesianHilbertMap().update(seen, torch.zeros(len(seen), dtype=torch.float64))
    q = torch.tensor([[1.25, 1.25], [2.3, 1.25]])
    assert partly_observed(m, world, q, 0.2).tolist() == [False, True]  # the second's rings reach x = 3 m
    world.log_odds[50:, :] = 2.0  # beyond x = 2.5 m is wall: unseen wall is not unobserved free space
    assert partly_observed(m, world, q, 0.2).tolist() == [False, False]

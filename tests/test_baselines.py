"""Tests of torchsgfp.baselines: GP, STOMP, RKHS, RRT* (OMPL) planners and the CHOMP cost map."""
from __future__ import annotations

import builtins
import math

import numpy as np
import pytest
import torch

from torchsgfp.baselines import (
    CostMap,
    chomp_cost,
    plan_gp,
    plan_rkhs,
    plan_rrtstar,
    plan_stomp,
    time_gp_update,
)
from torchsgfp.baselines.kernels import BridgedRBF
from torchsgfp.clearance import map_walls
from torchsgfp.maps.costmap import _min_plus, grid_signed_distance
from torchsgfp.baselines.gp import IncrementalGP
from torchsgfp.errors import InvalidInputError, InvalidQueryError, ScheduleError
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.robots import DiscRobot, PointRobot

F64 = torch.float64
CENTRE, RADIUS = (5.0, 5.3), 1.5  # the disc sits 0.3 m off the start-goal line: no exact symmetry


class DiscMap(OccupancyMap):
    """Analytic occupancy of one disc in a 10 m square: ``sigmoid(-sdf / width)``."""

    dim = 2

    def __init__(self, width: float = 0.1):
        super().__init__()
        self.width = width
        self.register_buffer("centre", torch.tensor(CENTRE, dtype=F64))

    def signed_distance(self, x):
        return (x - self.centre.to(x)).norm(dim=-1) - RADIUS

    def occupancy(self, x):
        return torch.sigmoid(-self.signed_distance(x) / self.width)

    def occupancy_bound(self, x, radius):  # the distance changes by at most the radius over a ball
        return torch.sigmoid(-(self.signed_distance(x) - torch.as_tensor(radius).to(x)) / self.width)

    def bounds(self):
        return torch.tensor([[0.0, 0.0], [10.0, 10.0]], dtype=F64)


START = torch.tensor([1.0, 5.0], dtype=F64)
GOAL = torch.tensor([9.0, 5.0], dtype=F64)


@pytest.fixture(scope="module")
def occ_map():
    return DiscMap()


@pytest.fixture(scope="module")
def cost_map(occ_map):
    return CostMap.from_signed_distance(occ_map.signed_distance, occ_map.bounds(), epsilon=0.5)


def clearance(waypoints: torch.Tensor) -> torch.Tensor:
    """Smallest signed distance of a path ``(B, K, 2)`` to the disc, densely interpolated -> ``(B,)``."""
    f = torch.linspace(0, 1, 21, dtype=waypoints.dtype).view(1, 1, -1, 1)
    a, b = waypoints[:, :-1].unsqueeze(2), waypoints[:, 1:].unsqueeze(2)
    pts = a + f * (b - a)
    return ((pts - torch.tensor(CENTRE, dtype=pts.dtype)).norm(dim=-1) - RADIUS).flatten(1).amin(1)


def assert_solved(result, margin=0.0):
    assert bool(result.success.all()), result.reason
    assert (result.max_occupancy <= result.p_safe).all()
    assert all(r == "" for r in result.reason)
    assert (clearance(result.waypoints) > margin).all()
    assert torch.equal(result.waypoints[:, 0], START.expand_as(result.waypoints[:, 0]))
    assert torch.equal(result.waypoints[:, -1], GOAL.expand_as(result.waypoints[:, -1]))


# ----------------------------------------------------------------------------------- cost map


def test_chomp_cost_pieces_and_smoothness():
    eps = 0.5
    d = torch.tensor([-1.0, 0.0, 0.25, 0.5, 2.0], dtype=F64)
    expected = torch.tensor([1.0 + eps / 2, eps / 2, 0.25**2 / (2 * eps), 0.0, 0.0], dtype=F64)
    assert torch.allclose(chomp_cost(d, eps), expected)
    # value and slope continuous at d = 0 and d = eps
    for at in (0.0, eps):
        x = torch.tensor([at - 1e-7, at + 1e-7], dtype=F64, requires_grad=True)
        c = chomp_cost(x, eps)
        (g,) = torch.autograd.grad(c.sum(), x)
        c = c.detach()
        assert abs(float(c[0] - c[1])) < 1e-6 and abs(float(g[0] - g[1])) < 1e-5


def test_costmap_occupancy_is_half_on_surfaces_and_monotone(cost_map):
    surface = torch.tensor([[CENTRE[0] + RADIUS, CENTRE[1]]], dtype=F64)
    assert torch.allclose(cost_map(surface), torch.tensor([0.5], dtype=F64))
    r = torch.linspace(0.0, 3.0, 61, dtype=F64)
    line = torch.stack([CENTRE[0] + r, torch.full_like(r, CENTRE[1])], -1)
    occ = cost_map(line)
    assert (occ[1:] <= occ[:-1] + 1e-12).all() and occ[-1] == 0 and occ[0] > 0.9
    # the clearance rule: p_safe_for_clearance(d0) is the occupancy at distance d0
    p = cost_map.p_safe_for_clearance(0.2)
    at = torch.tensor([[CENTRE[0] + RADIUS + 0.2, CENTRE[1]]], dtype=F64)
    assert math.isclose(float(cost_map(at)), p, rel_tol=1e-9)
    with pytest.raises(InvalidInputError):
        cost_map.p_safe_for_clearance(0.6)


def test_separable_edt_matches_brute_force():
    gen = torch.Generator().manual_seed(0)
    for shape in ((13, 9), (6, 7, 5)):
        mask = torch.rand(shape, generator=gen) < 0.1
        mask.view(-1)[0] = True
        f = torch.where(mask, 0.0, float("inf")).double()
        for axis in range(mask.ndim):
            f = _min_plus(f, axis)
        cells = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1).reshape(-1, len(shape))
        targets = cells[mask.numpy().reshape(-1)]
        brute = np.sqrt(((cells[:, None] - targets[None]) ** 2).sum(-1).min(1)).reshape(shape)
        assert np.allclose(f.sqrt().numpy(), brute)


def test_costmap_from_grid_matches_the_geometry(occ_map):
    res = 0.05
    centres = (torch.arange(200, dtype=F64) + 0.5) * res
    X, Y = torch.meshgrid(centres, centres, indexing="ij")  # occupied[ix, iy]
    occupied = occ_map.signed_distance(torch.stack([X, Y], -1)) <= 0
    grid_map = CostMap.from_grid(occupied, res, (0.0, 0.0), epsilon=0.5)
    assert torch.allclose(grid_map.bounds(), occ_map.bounds())
    pts = torch.rand(500, 2, generator=torch.Generator().manual_seed(1), dtype=F64) * 10
    err = (grid_map.signed_distance(pts) - occ_map.signed_distance(pts)).abs().max()
    assert err < res  # cell-centre sampling of the boundary: within one cell
    # an isolated occupied cell: +-res/2 at the shared edge's neighbours
    one = torch.zeros(5, 5, dtype=torch.bool)
    one[2, 2] = True
    sdf = grid_signed_distance(one, 0.1)
    assert math.isclose(float(sdf[2, 2]), -0.05) and math.isclose(float(sdf[3, 2]), 0.05)
    pts.requires_grad_(True)
    grid_map(pts).sum().backward()
    assert torch.isfinite(pts.grad).all() and pts.grad.abs().sum() > 0
    # 3D: a 4x4x4-cell block at 0.1 m; inside negative, outside positive, axes not swapped
    block = torch.zeros(10, 12, 8, dtype=torch.bool)
    block[2:6, 4:8, 2:6] = True  # x in [0.2, 0.6], y in [0.4, 0.8], z in [0.2, 0.6]
    cube = CostMap.from_grid(block, 0.1, (0.0, 0.0, 0.0))
    q = torch.tensor([[0.4, 0.6, 0.4], [0.4, 1.05, 0.4], [0.95, 0.6, 0.4], [0.4, 0.6, 0.75]], dtype=F64)
    assert torch.allclose(cube.signed_distance(q), torch.tensor([-0.15, 0.25, 0.35, 0.15], dtype=F64), atol=1e-9)


# ----------------------------------------------------------------------------------- GP planner


def test_gp_posterior_matches_a_dense_solve(occ_map):
    result = plan_gp(occ_map, START, GOAL, seed=3, max_iterations=8, samples_per_iteration=10, lengthscale=0.1,
                     noise=1e-2)
    gp = result.path.gps[0]
    assert gp.n > 20
    # the joint GP: plain RBF kernel, start and goal as noise-free observations, samples with noise
    kernel = BridgedRBF(0.1)
    T = torch.cat([torch.tensor([0.0, 1.0], dtype=F64), gp.times]).numpy()
    mean = lambda t: (1 - t[:, None]) * START.numpy() + t[:, None] * GOAL.numpy()
    Y = np.concatenate([np.stack([START.numpy(), GOAL.numpy()]), gp.targets.numpy() + mean(gp.times.numpy())])
    K = kernel.plain(torch.from_numpy(T), torch.from_numpy(T)).numpy()
    K[2:, 2:] += 1e-2 * np.eye(gp.n)
    tq = np.linspace(0, 1, 37)
    Kq = kernel.plain(torch.from_numpy(tq), torch.from_numpy(T)).numpy()
    dense = mean(tq) + Kq @ np.linalg.solve(K, Y - mean(T))
    ours = result.path(torch.from_numpy(tq))[0].numpy()
    assert np.abs(ours - dense).max() < 1e-8
    # exact boundary conditions
    ends = result.path(torch.tensor([0.0, 1.0], dtype=F64))[0]
    assert torch.equal(ends[0], START) and torch.equal(ends[1], GOAL)


def test_gp_append_and_refactor_solvers_agree():
    gen = torch.Generator().manual_seed(0)
    t, y = torch.rand(60, generator=gen, dtype=F64), torch.randn(60, 2, generator=gen, dtype=F64)
    gps = {s: IncrementalGP(BridgedRBF(0.08), 1e-3, 2, F64, torch.device("cpu"), s) for s in ("append", "refactor")}
    for i in range(0, 60, 7):
        for gp in gps.values():
            gp.add(t[i : i + 7], y[i : i + 7])
    tq = torch.linspace(0, 1, 50, dtype=F64)
    a, r = gps["append"], gps["refactor"]
    assert torch.allclose(a.factor, r.factor, atol=1e-10)
    assert torch.allclose(a.residual(tq), r.residual(tq), atol=1e-9)
    assert torch.allclose(a.residual_d2(tq), r.residual_d2(tq), rtol=1e-7, atol=1e-6)
    # the analytic second derivative against finite differences
    h, tm = 1e-4, torch.tensor([0.3, 0.61], dtype=F64)
    fd = (a.residual(tm + h) - 2 * a.residual(tm) + a.residual(tm - h)) / h**2
    assert torch.allclose(fd, a.residual_d2(tm), rtol=1e-4, atol=1e-2)


def test_gp_planner_avoids_the_disc_and_is_deterministic(occ_map):
    result = plan_gp(occ_map, START, GOAL, seed=0, samples_per_iteration=10)
    assert_solved(result, margin=0.15)  # the default robot is plan()'s: a disc of radius 0.2 m
    assert result.samples[0] == result.iterations[0] * 10
    assert result.path.num_observations[0] <= int(result.samples[0])
    # accepted samples are at or under p_safe, rejected ones above it (samples inside the disc exist)
    assert (occ_map.occupancy(result.accepted[0]) <= result.p_safe).all()
    assert result.rejected[0].shape[0] > 0 and (occ_map.occupancy(result.rejected[0]) > result.p_safe).all()
    assert result.history.shape[1] == 1 and float(result.history[0, 0]) > 0.9
    again = plan_gp(occ_map, START, GOAL, seed=0, max_iterations=20, samples_per_iteration=10)
    same = plan_gp(occ_map, START, GOAL, seed=0, max_iterations=20, samples_per_iteration=10)
    other = plan_gp(occ_map, START, GOAL, seed=1, max_iterations=20, samples_per_iteration=10)
    assert torch.equal(again.waypoints, same.waypoints)
    assert not torch.allclose(again.waypoints, other.waypoints)


def test_gp_update_timer_runs():
    for solver in ("append", "refactor"):
        seconds = time_gp_update(300, 20, solver=solver, repeats=2)
        assert 0 < seconds < 5


def test_gp_rejects_bad_schedules_and_solvers(occ_map):
    with pytest.raises(ScheduleError):
        plan_gp(occ_map, START, GOAL, lr=-0.1)
    with pytest.raises(InvalidInputError):
        plan_gp(occ_map, START, GOAL, solver="qr")


def test_gp_from_the_grid_route_solves_a_query_through_the_centre(occ_map):
    # the diagonal passes 0.2 m from the disc's centre: from the straight line the stochastic updates
    # see the wall only at its edges; from plan()'s coarse-grid route it is solved at once
    s, g, point = torch.tensor([1.0, 1.0], dtype=F64), torch.tensor([9.0, 9.0], dtype=F64), PointRobot(2)
    result = plan_gp(occ_map, s, g, robot=point, offset="search", samples_per_iteration=10)
    assert bool(result.success[0]), result.reason
    assert float(clearance(result.waypoints)[0]) > 0
    line = plan_gp(occ_map, s, g, robot=point, offset="line", samples_per_iteration=10, max_iterations=20)
    assert not bool(line.success[0]) and line.reason[0].startswith("dense check")


def test_offset_waypoints_are_resampled_by_arc_length(occ_map):
    from torchsgfp.baselines._common import prepare_query, resolve_offset

    query = prepare_query(occ_map, START, GOAL, None, 0.45)
    corner = torch.tensor([[1.0, 5.0], [1.0, 8.0], [9.0, 8.0], [9.0, 5.0]], dtype=F64)  # 14 m long
    w, notes, status = resolve_offset(occ_map, query, corner, 15)
    steps = (w[0, 1:] - w[0, :-1]).norm(dim=-1)
    assert w.shape == (1, 15, 2) and notes == [""] and status.tolist() == [0]
    assert torch.allclose(steps, torch.full_like(steps, 1.0)) and torch.equal(w[0, -1], GOAL)
    with pytest.raises(InvalidInputError):
        resolve_offset(occ_map, query, corner[:-1], 15)  # does not end at the goal
    with pytest.raises(InvalidInputError):
        resolve_offset(occ_map, query, "spline", 15)


# ----------------------------------------------------------------------------------- STOMP, RKHS


def test_stomp_solves_the_cost_map_batched_and_deterministically(cost_map):
    starts = torch.stack([START, START])
    goals = torch.stack([GOAL, GOAL])
    result = plan_stomp(cost_map, starts, goals, seed=0)
    assert result.waypoints.shape == (2, 50, 2)
    assert_solved(result, margin=0.15)
    assert not torch.equal(result.waypoints[0], result.waypoints[1])  # each query draws its own noise
    same = plan_stomp(cost_map, starts, goals, seed=0)
    assert torch.equal(result.waypoints, same.waypoints)


def test_stomp_with_a_disc_robot_keeps_its_radius_clear(cost_map):
    result = plan_stomp(cost_map, START, GOAL, robot=DiscRobot(0.3), seed=2)
    assert bool(result.success[0]), result.reason
    assert float(clearance(result.waypoints)[0]) > 0.25  # the rim, 0.3 m out, stays outside


def test_rkhs_solves_the_cost_map(cost_map):
    result = plan_rkhs(cost_map, START, GOAL)
    assert_solved(result, margin=0.15)
    assert torch.equal(result.waypoints, plan_rkhs(cost_map, START, GOAL, seed=5).waypoints)  # deterministic
    assert int(result.samples[0]) == int(result.iterations[0]) * 40


def test_rkhs_fails_on_a_saturated_occupancy_map_and_says_so():
    hard = DiscMap(width=0.02)  # occupancy ~1 with ~0 gradient inside: no usable gradient at the support
    result = plan_rkhs(hard, START, GOAL, max_iterations=60)
    assert not bool(result.success[0])
    assert result.reason[0].startswith("dense check: max occupancy") and float(result.max_occupancy[0]) > 0.99


def test_an_unsafe_plan_is_never_a_success(occ_map):
    result = plan_stomp(occ_map, START, GOAL, max_iterations=0)  # the straight line through the disc
    assert not bool(result.success[0])
    assert float(result.max_occupancy[0]) > 0.99 and "p_safe" in result.reason[0]


def test_queries_in_collision_or_outside_are_refused(occ_map):
    with pytest.raises(InvalidQueryError):
        plan_stomp(occ_map, torch.tensor(CENTRE, dtype=F64), GOAL)
    with pytest.raises(InvalidQueryError):
        plan_gp(occ_map, torch.tensor([-1.0, 5.0], dtype=F64), GOAL)
    with pytest.raises(InvalidInputError):
        plan_rkhs(occ_map, START, torch.tensor([9.0, 5.0, 0.0], dtype=F64))


# ----------------------------------------------------------------------------------- RRT* (OMPL)


def test_rrtstar_states_are_valid_and_the_seed_reproduces_the_plan(occ_map):
    pytest.importorskip("ompl")
    robot = DiscRobot(0.2)
    result = plan_rrtstar(occ_map, START, GOAL, robot=robot, seed=0, max_iterations=400)
    # RRT* checks body points at states; its path grazes p_safe (0.450 on this query), so the footprint
    # certificate may refuse it by a hair: that, and only that, may stop it from being a success
    assert bool(result.success[0]) or result.reason[0].startswith("footprint not certified"), result.reason
    states = result.waypoints[0]
    assert (occ_map.occupancy(robot(states)) <= 0.5).all()  # every state passes the validity check
    assert float(clearance(result.waypoints)[0]) > 0.15
    assert int(result.samples[0]) > 400 and int(result.iterations[0]) == 400
    same = plan_rrtstar(occ_map, START, GOAL, robot=robot, seed=0, max_iterations=400)
    other = plan_rrtstar(occ_map, START, GOAL, robot=robot, seed=1, max_iterations=400)
    assert torch.equal(result.waypoints, same.waypoints)
    assert not torch.equal(result.waypoints, other.waypoints)


def test_rrtstar_without_ompl_names_the_extra(monkeypatch, occ_map):
    real_import = builtins.__import__

    def no_ompl(name, *args, **kwargs):
        if name == "ompl" or name.startswith("ompl."):
            raise ImportError("No module named 'ompl'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ompl)
    with pytest.raises(ImportError, match=r"pip install torchsgfp\[ompl\]"):
        plan_rrtstar(occ_map, START, GOAL)


def test_rrtstar_coarse_edge_resolution_checks_fewer_configurations_and_is_still_dense_checked(occ_map):
    pytest.importorskip("ompl")
    fine = plan_rrtstar(occ_map, START, GOAL, seed=0, max_iterations=300)
    coarse = plan_rrtstar(occ_map, START, GOAL, seed=0, max_iterations=300, edge_resolution=0.2)
    assert int(coarse.samples[0]) * 5 < int(fine.samples[0])  # 20x coarser edge checks
    assert bool(coarse.success[0]) == bool(coarse.max_occupancy[0] <= coarse.p_safe)
    # an edge check far coarser than the disc crosses it between two checks: steered straight at
    # the goal, the tree's one edge start -> goal goes through the disc; that path fails the dense
    # check and is not reported as a success
    huge = plan_rrtstar(occ_map, START, GOAL, seed=0, max_iterations=5, edge_resolution=20.0,
                        range_m=10.0, goal_bias=1.0)
    assert not bool(huge.success[0]) and "dense check" in huge.reason[0]
    with pytest.raises(InvalidInputError, match="edge_resolution"):
        plan_rrtstar(occ_map, START, GOAL, edge_resolution=0.0)


# ----------------------------------------------------------------------------------- torchsgfp.clearance


def test_clearance_to_raster_wall_points_matches_the_geometry(occ_map):
    cell, threshold = 0.025, 0.65
    walls = map_walls(occ_map, threshold=threshold, cell=cell)
    wall_radius = RADIUS + 0.1 * math.log((1 - threshold) / threshold)  # sigmoid(-sdf / 0.1) = threshold
    err = cell / math.sqrt(2) + 1e-9
    assert walls.info["wall_points"] == len(walls.points) > 0
    assert (np.linalg.norm(walls.points - np.array(CENTRE), axis=1) <= wall_radius + err).all()
    x = torch.linspace(1.0, 9.0, 5, dtype=F64)
    above = torch.stack([x, torch.full_like(x, 8.0)], -1)  # 2.7 m from the centre at x = 5
    through = torch.stack([x, torch.full_like(x, 5.0)], -1)  # through the disc
    waypoints = torch.stack([above, through])
    point = walls.clearance(PointRobot(2), waypoints)
    assert point.shape == (2,)
    assert abs(float(point[0]) - (2.7 - wall_radius)) <= err
    assert float(point[1]) <= err
    disc = walls.clearance(DiscRobot(0.2), above)  # a rim point faces the disc: 0.2 m nearer
    assert abs(float(disc[0]) - (2.7 - 0.2 - wall_radius)) <= err
    # the check interpolates between waypoints: two waypoints either side of the disc pass through it
    ends = torch.tensor([[[1.0, 5.3], [9.0, 5.3]]], dtype=F64)
    assert float(walls.clearance(PointRobot(2), ends)[0]) <= err


def test_no_wall_points_is_named(occ_map):
    with pytest.raises(InvalidInputError, match="no wall points"):
        map_walls(occ_map, threshold=1.0, cell=0.1)  # a sigmoid never exceeds 1

"""The offset route's smoothing (torchsgfp.offset.safe_smooth_route), the coarse grid's free-cell
lookup, and the step's smoothing metric (KernelPath.roughness, optim.smoothing_metric_inverse)."""
import math

import pytest
import torch

import torchsgfp
from torchsgfp import InvalidInputError, KernelPath
from torchsgfp.maps import OccupancyGrid
from torchsgfp.offset import CoarseGrid, safe_smooth_route
from torchsgfp.optim import smoothing_metric_inverse
from torchsgfp.path import time_features
from torchsgfp.smoothness import total_turning


def staircase(n=40, step=0.1):
    """A grid route's 45-degree staircase from (0, 0) to (n step, n step): (1, 2n + 1, 2)."""
    points = [(0.0, 0.0)]
    for k in range(n):
        points += [((k + 1) * step, k * step), ((k + 1) * step, (k + 1) * step)]
    return torch.tensor(points, dtype=torch.float64).unsqueeze(0)


def everywhere(q):
    return torch.ones(q.shape[:-1], dtype=torch.bool)


def test_a_staircase_in_the_open_becomes_a_line_with_its_ends_kept():
    route = staircase()
    smooth = safe_smooth_route(route, everywhere, widest=3.0, num=512)
    assert smooth.shape == (1, 512, 2)
    assert torch.equal(smooth[0, 0], route[0, 0]) and torch.equal(smooth[0, -1], route[0, -1])
    # on the staircase's centre line (x - y = 0.05 along it) and nearly straight (it turns 90 degrees 80 times)
    assert float((smooth[0, :, 0] - smooth[0, :, 1]).abs().max()) < 0.06
    assert total_turning(smooth[0]) < 0.05 < total_turning(route[0]) / 100


def test_the_window_closes_where_the_smoothed_route_would_leave_the_free_space():
    # an L-shaped corridor: x in [0, 4] along y in [-0.3, 0.3], then y in [0, 4] along x in [3.7, 4.3]
    def corridor(q):
        x, y = q[..., 0], q[..., 1]
        return ((x >= 0) & (x <= 4.3) & (y.abs() <= 0.3)) | ((x >= 3.7) & (x <= 4.3) & (y >= -0.3) & (y <= 4))
    corner = torch.tensor([[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]]], dtype=torch.float64)
    smooth = safe_smooth_route(corner, corridor, widest=3.0, num=512)
    assert bool(corridor(smooth).all())  # a 3 m window everywhere would cut the corner by about 1 m
    cut = safe_smooth_route(corner, everywhere, widest=3.0, num=512)
    assert not bool(corridor(cut).all())
    # the window narrows gradually: no kink, the corner is turned in one sweep of 90 degrees
    assert total_turning(smooth[0]) == pytest.approx(math.pi / 2, rel=0.05)


def test_each_route_is_smoothed_on_its_own():
    a, b = staircase(40), staircase(10, 0.3)
    padded = torch.cat([a, torch.cat([b, b[:, -1:].expand(-1, a.shape[1] - b.shape[1], -1)], 1)])
    together = safe_smooth_route(padded, everywhere, num=256)
    assert torch.allclose(together[1:], safe_smooth_route(b, everywhere, num=256), atol=1e-9)
    assert torch.allclose(together[:1], safe_smooth_route(a, everywhere, num=256), atol=1e-9)


def test_the_coarse_grid_says_which_cells_are_free():
    blocked = torch.zeros(4, 6, dtype=torch.bool)  # (H, W): rows are y
    blocked[1, 4] = True  # the cell x in [4, 5), y in [1, 2) of a 1 m grid at the origin (-1, -1)
    grid = CoarseGrid(torch.tensor([-1.0, -1.0]), 1.0, blocked, torch.zeros(4, 6))
    q = torch.tensor([[3.5, 0.5], [3.5, -0.5], [-1.5, 0.0], [4.9, 2.9], [5.1, 0.0]])
    assert grid.free(q).tolist() == [False, True, False, True, False]  # off the grid is not free


def test_roughness_measures_bending_and_ignores_the_padding():
    path = KernelPath(torch.zeros(2, 1, dtype=torch.float64), torch.ones(2, 1, dtype=torch.float64),
                      [time_features("nystroem", 16, 0.1, dtype=torch.float64),
                       time_features("nystroem", 32, 0.05, dtype=torch.float64)], torch.tensor([0, 1]))
    R = path.roughness()
    M0, M = path.feature_maps[0].num_features, path.num_features
    assert R.shape == (2, M, M)
    assert float(R[0, M0:].abs().max()) == 0 and float(R[0, :, M0:].abs().max()) == 0
    assert float(R[0].diagonal()[:M0].mean()) == pytest.approx(1.0)
    t = torch.linspace(0, 1, 200, dtype=torch.float64)
    phi = path.basis(t, rows=torch.tensor([1]))[0]  # (200, M) of the finer scale
    broad = torch.linalg.lstsq(phi, torch.sin(math.pi * t).unsqueeze(-1)).solution[:, 0]
    sharp = torch.linalg.lstsq(phi, torch.sin(8 * math.pi * t).unsqueeze(-1)).solution[:, 0]
    ratio = (sharp @ R[1] @ sharp) / (broad @ R[1] @ broad) * (broad @ broad) / (sharp @ sharp)
    assert ratio > 100  # per unit of weight, a 4-period wiggle bends far more than a half period


def test_the_smoothing_metric_damps_bending_moves_and_keeps_broad_ones():
    path = KernelPath(torch.zeros(1, 1, dtype=torch.float64), torch.ones(1, 1, dtype=torch.float64),
                      time_features("nystroem", 32, 0.05, dtype=torch.float64))
    R = path.roughness()[0]
    assert torch.allclose(smoothing_metric_inverse(R, 0.0), torch.eye(R.shape[0], dtype=torch.float64))
    metric = smoothing_metric_inverse(R, 10.0)
    eigenvalues, vectors = torch.linalg.eigh(R)
    flat, bent = vectors[:, 0], vectors[:, -1]  # the least and the most bending directions
    assert float(flat @ metric @ flat) > 0.9
    assert float(bent @ metric @ bent) < 1 / (1 + 10 * float(eigenvalues[-1])) * 1.01


def test_step_smoothing_is_validated_and_zero_is_the_plain_step():
    grid = OccupancyGrid(torch.zeros(40, 40), resolution=0.25, origin=(0.0, 0.0))
    with pytest.raises(InvalidInputError, match="step_smoothing"):
        torchsgfp.plan(grid, [1.0, 1.0], [8.0, 8.0], step_smoothing=-1)
    identity = torch.eye(64)
    plain = torchsgfp.plan(grid, [1.0, 1.0], [8.0, 8.0], step_smoothing=0, offset="line", max_iterations=6)
    given = torchsgfp.plan(grid, [1.0, 1.0], [8.0, 8.0], metric_inverse=identity[:plain.path.num_features, :plain.path.num_features],
                           offset="line", max_iterations=6)
    assert torch.allclose(plain.waypoints, given.waypoints)


def test_the_window_mean_averages_the_route_continued_by_its_reflections():
    from torchsgfp.offset import _window_mean
    gen = torch.Generator().manual_seed(0)
    B, n = 2, 30
    x = torch.randn(B, n, 2, generator=gen, dtype=torch.float64)
    half = torch.rand(B, n, generator=gen, dtype=torch.float64) * 40  # some windows reach past both ends
    extended = torch.cat([2 * x[:, :1] - x[:, 1:].flip(1), x, 2 * x[:, -1:] - x[:, :-1].flip(1)], 1)

    def by_hand(h):  # the plain mean of the extended route's 2h + 1 points around each point
        return torch.stack([torch.stack([extended[b, i - k + n - 1:i + k + n].mean(0)
                                         for i, k in enumerate(h[b].clamp(max=n - 1).long().tolist())])
                            for b in range(B)])
    whole = half.floor()
    frac = (half - whole).unsqueeze(-1)
    expected = (1 - frac) * by_hand(whole) + frac * by_hand(whole + 1)
    assert torch.allclose(_window_mean(x, half), expected, atol=1e-12)


def test_the_grid_clearance_is_the_distance_to_the_nearest_blocked_cell():
    blocked = torch.zeros(5, 7, dtype=torch.bool)  # (H, W) of 1 m cells, origin (0, 0): centres at (i + 0.5, j + 0.5)
    blocked[1, 5] = True  # centre (5.5, 1.5)
    grid = CoarseGrid(torch.tensor([0.0, 0.0], dtype=torch.float64), 1.0, blocked, torch.zeros(5, 7))
    centres = torch.tensor([[1.5, 4.5], [5.5, 4.5], [5.5, 1.5], [2.5, 1.5]], dtype=torch.float64)
    value, grad = grid.clearance(centres)
    assert value.tolist() == pytest.approx([5.0, 3.0, 0.0, 3.0])  # 3-4-5 and straight distances, centre to centre
    assert value.dtype == torch.float64 and grad.shape == (4, 2)
    # between centres it interpolates, and its gradient points away from the blocked cell
    mid, g = grid.clearance(torch.tensor([[3.0, 1.5]], dtype=torch.float64))
    assert float(mid[0]) == pytest.approx(2.5)
    assert float(g[0, 0]) == pytest.approx(-1.0)  # along the row: distance falls 1 m per metre towards it
    # off the grid it reads as blocked
    assert grid.clearance(torch.tensor([[-3.0, 2.0], [20.0, 2.0]]))[0].tolist() == [0.0, 0.0]


def test_a_route_grazing_an_obstacle_is_pushed_out_to_the_margin_in_one_broad_sweep():
    # 5 cm cells over 6 x 3 m, one blocked block whose edge the straight route y = 1 passes 5 cm from
    cell = 0.05
    blocked = torch.zeros(60, 120, dtype=torch.bool)
    blocked[2:19, 55:65] = True  # y in [0.1, 0.95), x in [2.75, 3.25)
    grid = CoarseGrid(torch.tensor([0.0, 0.0], dtype=torch.float64), cell, blocked, torch.zeros(60, 120))
    line = torch.tensor([[[0.5, 1.0], [5.5, 1.0]]], dtype=torch.float64)
    plain = safe_smooth_route(line, grid.free, widest=3.0, num=512)
    assert float(grid.clearance(plain)[0].min()) < 0.1
    pushed = safe_smooth_route(line, grid.free, widest=3.0, num=512, clearance=grid.clearance, margin=0.3)
    assert float(grid.clearance(pushed)[0].min()) > 0.28
    assert torch.equal(pushed[0, 0], line[0, 0]) and torch.equal(pushed[0, -1], line[0, -1])
    assert bool(grid.free(pushed).all())
    # it bends away and back once: the lateral offset rises and falls without wiggling
    dy = (pushed[0, 1:, 1] - pushed[0, :-1, 1])
    signs = torch.sign(dy[dy.abs() > 1e-6])
    assert int((signs[1:] != signs[:-1]).sum()) == 1


def test_a_hairpin_fitted_through_a_thin_wall_is_widened_until_its_fit_clears_it():
    # 5 cm cells over 8 x 6 m, a wall 10 cm thick from x = 3 m to the east edge at y = 3 m; the route
    # turns back round its western end, 0.25 m off it, and the 8 time features are coarse for the route
    from torchsgfp.planner import fit_route

    cell = 0.05
    blocked = torch.zeros(120, 160, dtype=torch.bool)
    blocked[59:61, 60:] = True
    grid = CoarseGrid(torch.tensor([0.0, 0.0], dtype=torch.float64), cell, blocked, torch.zeros(120, 160))
    route = torch.tensor([[[7.5, 2.75], [2.75, 2.75], [2.75, 3.25], [7.5, 3.25]]], dtype=torch.float64)
    keep = torch.zeros(1, 1, 1, dtype=torch.bool)
    times = torch.linspace(0, 1, 2048, dtype=torch.float64)

    def fitted(widen):
        path = KernelPath(route[:, 0], route[:, -1], time_features("nystroem", 8, 0.2, dtype=torch.float64))
        fit_route(path, route, grid.free, grid, keep, widen=widen)
        with torch.no_grad():
            return path(times)

    assert not bool(grid.free(fitted(0)).all())  # the fit cuts the wall's end
    widened = fitted(2)
    assert bool(grid.free(widened).all())
    assert torch.allclose(widened[0, 0], route[0, 0]) and torch.allclose(widened[0, -1], route[0, -1])


def test_the_step_metric_and_offset_fit_survive_a_thread_count_change():
    # torch 2.13's CPU build: once set_num_threads has lowered and raised the thread count (the RRT*
    # baseline does, around OMPL), a batched LU of five 442 x 442 systems fails; these use Cholesky
    from torchsgfp.planner import scaled_time_features

    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        torch.set_num_threads(max(2, threads))
        maps = list(scaled_time_features("nystroem", 64, 0.05, 5, torch.float64, torch.device("cpu")))
        zero = torch.zeros(1, 1, dtype=torch.float64)
        roughness = KernelPath(zero, zero, maps).roughness()  # (5, M, M)
        metric = smoothing_metric_inverse(roughness, 8.0)
        eye = torch.eye(roughness.shape[-1], dtype=torch.float64)
        assert torch.allclose(metric @ (eye + 8.0 * roughness), eye.expand_as(metric), atol=1e-6)
        start, goal = torch.zeros(5, 2, dtype=torch.float64), torch.ones(5, 2, dtype=torch.float64)
        path = KernelPath(start, goal, maps, torch.arange(5))
        bend = torch.stack([start, torch.tensor([[0.8, 0.2]], dtype=torch.float64).expand(5, 2), goal], 1)
        path.fit_offset(bend)
        with torch.no_grad():
            assert torch.isfinite(path(torch.linspace(0, 1, 64, dtype=torch.float64))).all()
    finally:
        torch.set_num_threads(threads)


def test_a_push_along_a_one_cell_aisle_keeps_the_route_on_its_centre_line():
    # 10 cm cells, an L-shaped aisle one cell wide (a point robot's coarse grid is the map's cells):
    # its centre line is the clearance's ridge, where the interpolated gradient flips side to side,
    # and a push that followed it zigzagged the route across the aisle
    cell = 0.1
    blocked = torch.ones(40, 40, dtype=torch.bool)
    blocked[5, 5:35] = False  # along y = 0.55 from x = 0.5 to 3.5
    blocked[5:35, 34] = False  # up x = 3.45 to y = 3.5
    grid = CoarseGrid(torch.tensor([0.0, 0.0], dtype=torch.float64), cell, blocked, torch.zeros(40, 40))
    route = torch.tensor([[[0.55, 0.55], [3.45, 0.55], [3.45, 3.45]]], dtype=torch.float64)
    pushed = safe_smooth_route(route, grid.free, widest=3.0, num=1024, clearance=grid.clearance)
    assert bool(grid.free(pushed).all())
    off = torch.minimum((pushed[0, :, 1] - 0.55).abs(), (pushed[0, :, 0] - 3.45).abs())  # from the centre line
    assert float(off.max()) < 0.005
    length = (pushed[0, 1:] - pushed[0, :-1]).norm(dim=-1).sum()
    assert float(length) <= 5.8 * 1.005


def test_a_route_whose_fit_cuts_a_one_cell_corner_gets_finer_features():
    # the L-shaped one-cell aisle again, 5.8 m of route, far under feature_reach: 16 time features of
    # lengthscale 0.05 fit its corner through the walls; the next scale (32, half the lengthscale) does not
    from torchsgfp.planner import fitted_scales, scaled_time_features
    from torchsgfp.problem import prepare_query
    from torchsgfp.robots import PointRobot

    blocked = torch.ones(40, 40, dtype=torch.bool)
    blocked[5, 5:35] = False
    blocked[5:35, 34] = False
    grid = CoarseGrid(torch.tensor([0.0, 0.0], dtype=torch.float64), 0.1, blocked, torch.zeros(40, 40))
    route = torch.tensor([[[0.55, 0.55], [3.45, 0.55], [3.45, 3.45]]], dtype=torch.float64)
    query = prepare_query(OccupancyGrid(blocked.double(), 0.1), route[:, 0], route[:, -1], PointRobot(2), 0.45)
    smooth = safe_smooth_route(route, grid.free, widest=3.0, clearance=grid.clearance)
    kind = ("nystroem", 16, 0.05, torch.float64, torch.device("cpu"))
    maps = list(scaled_time_features(kind[0], kind[1], kind[2], 2, *kind[3:]))
    times = torch.linspace(0, 1, 4097, dtype=torch.float64)

    def stays(scale):
        path = KernelPath(route[:, 0], route[:, -1], maps, torch.tensor([scale]))
        path.fit_offset(smooth)
        with torch.no_grad():
            return bool(grid.free(path(times)).all())

    assert bool(grid.free(smooth).all()) and not stays(0) and stays(1)
    scale = fitted_scales(query, smooth, grid.free, 0.1, torch.zeros(1, dtype=torch.long),
                          torch.zeros(1, dtype=torch.bool), kind)
    assert scale.tolist() == [1]
    unplanned = fitted_scales(query, smooth, grid.free, 0.1, torch.zeros(1, dtype=torch.long),
                              torch.ones(1, dtype=torch.bool), kind)
    assert unplanned.tolist() == [0]  # an invalid or cut-off query keeps its scale

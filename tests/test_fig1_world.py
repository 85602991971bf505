"""The library pieces the Fig. 1 / Fig. 2 experiments stand on: the Fig. 1 world and its maps,
obstacle outlines, the scene's cost map, ground-truth path clearance, and plan()'s determinism
per seed (snapshots at iteration n are a prefix of one longer run)."""
from __future__ import annotations

import math

import pytest
import torch

import torchsgfp
from torchsgfp.baselines import CostMap, chomp_cost
from torchsgfp.errors import InvalidInputError
from torchsgfp.maps.datasets import train_scene
from torchsgfp.robots import DiscRobot, PointRobot
from torchsgfp.worlds import (
    FIG1_GOAL,
    FIG1_START,
    FIG1_VIEWPOINTS,
    Box,
    Circle,
    Rectangle,
    Scene,
    example_scene_files,
    fig1_scene,
)

F64 = torch.float64


def t(values, dtype=F64) -> torch.Tensor:
    return torch.tensor(values, dtype=dtype)


def straight_line(num: int = 801) -> torch.Tensor:
    """Centres along the straight line from start to goal, ``(num, 2)``."""
    s = torch.linspace(0, 1, num, dtype=F64)[:, None]
    return t(FIG1_START) + s * (t(FIG1_GOAL) - t(FIG1_START))


@pytest.fixture(scope="module")
def fig1_hilbert():
    return train_scene(example_scene_files()["fig1"], seed=0)


# ------------------------------------------------------------------------------ the Fig. 1 world
def test_fig1_line_crosses_the_rectangle_and_the_disc_off_centre():
    scene = fig1_scene()
    line = straight_line().requires_grad_(True)
    per_primitive = torch.stack([p.signed_distance(line) for p in scene.primitives])  # (P, N)
    crossed = (per_primitive < 0).any(-1)
    assert crossed.tolist() == [True, True, False, False]  # the rectangle and the disc, not the bounds
    robot = DiscRobot(0.2)
    for q in (t(FIG1_START), t(FIG1_GOAL), *t(FIG1_VIEWPOINTS)):
        assert float(scene.signed_distance(robot(q)).min()) > 0.3  # well clear, as planners need
    # Off-centre: inside each crossed obstacle the exact gradient points across the line (y) for
    # most of the crossing, so a cost-map gradient can push a straight line out. Through an
    # obstacle's medial axis (the first version of this world) it points along the line instead.
    for k in (0, 1):
        d = scene.primitives[k].signed_distance(line)
        (grad,) = torch.autograd.grad(d.sum(), line)
        inside = d.detach() < 0
        across = grad[inside, 1].abs() > 0.7
        assert float(across.double().mean()) > 0.5, scene.primitives[k]


def test_fig1_hilbert_map_is_calibrated_and_keeps_the_occluded_parts_unknown(fig1_hilbert):
    with torch.no_grad():
        occ = fig1_hilbert(torch.tensor([
            [6.5, 4.5], [5.0, 9.3], [3.5, 6.5],  # disc centre; behind the top wall; rectangle inside
            [2.0, 5.0], [1.5, 3.0], [8.0, 7.0],  # observed free space
            [2.92, 5.9], [5.5, 4.5], [3.5, 4.9],  # observed faces: rectangle left, disc left, rectangle bottom
        ]))
    assert torch.allclose(occ[:3], torch.full((3,), 0.5), atol=0.02)
    assert (occ[3:6] < 0.05).all()  # the Intel-sized default schedule (4 Adam steps) leaves ~0.3 here
    assert (occ[6:] > 0.9).all()


# ------------------------------------------------------------------------------ outlines
def test_outlines_lie_on_the_borders_and_close():
    scene = Scene([Rectangle((1.0, 2.0), (2.0, 4.0)), Circle((5.0, 5.0), 1.5)], [[-1, -1], [10, 10]])
    rect, ring = scene.outlines(num=40)
    assert rect.shape == (5, 2) and ring.shape == (41, 2)
    torch.testing.assert_close(rect, t([[0, 0], [2, 0], [2, 4], [0, 4], [0, 0]]))
    assert torch.equal(ring[0], ring[-1])
    for poly, prim in ((rect, scene.primitives[0]), (ring, scene.primitives[1])):
        assert float(prim.signed_distance(poly).abs().max()) < 1e-12
        # mid-points of the circle's chords fall just inside; of the rectangle's edges, on it
        mid = 0.5 * (poly[1:] + poly[:-1])
        assert float(prim.signed_distance(mid).max()) <= 1e-12
    with pytest.raises(InvalidInputError):
        Circle((0, 0), 1).outline(2)
    with pytest.raises(InvalidInputError):
        Scene([Box((0, 0, 0), (1, 1, 1))], [[-2] * 3, [2] * 3]).outlines()


# ------------------------------------------------------------------------------ cost map of a scene
def test_scene_cost_map_is_the_chomp_cost_of_the_signed_distance():
    scene = fig1_scene()
    cmap = scene.cost_map(epsilon=0.5)
    assert isinstance(cmap, CostMap) and cmap.dim == 2
    torch.testing.assert_close(cmap.bounds(), scene.bounds())
    surface = torch.cat(scene.outlines(num=64))
    torch.testing.assert_close(cmap.occupancy(surface), torch.full((len(surface),), 0.5, dtype=F64), atol=1e-9, rtol=0)
    points = torch.rand(500, 2, generator=torch.Generator().manual_seed(0), dtype=F64) * 10
    d = scene.signed_distance(points)
    torch.testing.assert_close(cmap.cost(points), chomp_cost(d, 0.5))
    occ = cmap.occupancy(points)
    assert torch.equal(occ > 0.5, d < 0)  # p_safe = 0.5 on the cost map means "outside every obstacle"
    assert (occ[d > 0.5] == 0).all()


# ------------------------------------------------------------------------------ ground truth
def test_path_clearance_of_known_paths():
    scene = fig1_scene()
    robot = DiscRobot(0.2)
    # Two waypoints only: both ends are free, the segment between them is not; densification finds it.
    line = torch.stack([t(FIG1_START), t(FIG1_GOAL)])
    hit = scene.path_clearance(robot, line)
    assert hit.collides.tolist() == [True] and float(hit.distance[0]) < -0.5
    assert float(scene.signed_distance(hit.worst_point[0])) == pytest.approx(float(hit.distance[0]))
    assert hit.configurations >= 800  # 8 m at 1 cm
    # Over the top: between the rectangle's top (y 6.9) and the top wall (y 8.0), the rim 0.3 m below the wall.
    around = t([[1.0, 5.0], [1.0, 7.5], [9.0, 7.5], [9.0, 5.0]])
    clear = scene.path_clearance(robot, torch.stack([around, around + t([0.0, 0.1])]).float())
    assert clear.collides.tolist() == [False, False]
    assert clear.distance.dtype == torch.float32
    torch.testing.assert_close(clear.distance.double(), t([0.3, 0.2]), atol=1e-5, rtol=0)
    # A point robot reports the centre's clearance: the disc's footprint clearance plus its radius.
    centre = scene.path_clearance(PointRobot(2), around)
    assert float(centre.distance[0]) == pytest.approx(0.5)


def test_path_clearance_rejects_bad_input():
    scene = fig1_scene()
    with pytest.raises(InvalidInputError):
        scene.path_clearance(PointRobot(3), t([[1.0, 5.0, 0.0], [2.0, 5.0, 0.0]]))
    with pytest.raises(InvalidInputError):
        scene.path_clearance(DiscRobot(0.2), t([1.0, 5.0]))
    with pytest.raises(InvalidInputError):
        scene.path_clearance(DiscRobot(0.2), t([[1.0, 5.0], [math.nan, 5.0]]))
    with pytest.raises(InvalidInputError):
        scene.path_clearance(DiscRobot(0.2), t([[1.0, 5.0], [2.0, 5.0]]), step=0.0)


# ------------------------------------------------------------------------------ snapshots of plan()
def test_plan_stopped_early_repeats_the_first_iterations_of_a_longer_run(fig1_hilbert):
    """Fig. 2 takes snapshot n as plan(max_iterations=n) with the same seed: it must be the prefix."""
    kwargs = {"seed": 3, "offset": "line", "check_every": 5, "record_samples": True}
    long = torchsgfp.plan(fig1_hilbert, FIG1_START, FIG1_GOAL, max_iterations=14, **kwargs)
    assert int(long.iterations[0]) == 14 and long.history.shape == (3, 1)  # tests after 5, 10 and 14
    for n in (1, 7, 10):
        short = torchsgfp.plan(fig1_hilbert, FIG1_START, FIG1_GOAL, max_iterations=n, **kwargs)
        assert int(short.iterations[0]) == n and int(short.samples[0]) == 20 * n
        whole = n // 5  # convergence tests of whole cycles: the same in both runs
        assert torch.equal(short.history[:whole], long.history[:whole])
        for mine, theirs in ((short.accepted[0], long.accepted[0]), (short.rejected[0], long.rejected[0])):
            assert torch.equal(mine, theirs[: len(mine)])  # samples are stored iteration by iteration
        assert len(short.accepted[0]) + len(short.rejected[0]) == 20 * n
    other = torchsgfp.plan(fig1_hilbert, FIG1_START, FIG1_GOAL, max_iterations=10, **{**kwargs, "seed": 4})
    assert not torch.equal(other.history, long.history[:2])  # the seed is what makes it repeat


def test_initial_kernel_path_is_the_straight_line():
    """Fig. 2's n = 0 is a KernelPath with zero weights: exactly the line that offset='line' starts from."""
    path = torchsgfp.KernelPath(t([FIG1_START]), t([FIG1_GOAL]))
    s = torch.linspace(0, 1, 11, dtype=F64)
    torch.testing.assert_close(path(s)[0], t(FIG1_START) + s[:, None] * (t(FIG1_GOAL) - t(FIG1_START)))
    torch.testing.assert_close(path.velocity(s)[0], (t(FIG1_GOAL) - t(FIG1_START)).expand(11, 2))

"""CulledDistance: the scene's exact signed distance within reach of obstacles, a lower bound past it."""
import math

import pytest
import torch

from torchsgfp.maps.costmap import CostMap
from torchsgfp.errors import InvalidInputError
from torchsgfp.worlds import Box, CulledDistance, Cylinder, Scene

SCENE = Scene([Box((0.0, 0.0, -0.05), (2.0, 2.0, 0.1)), Box((0.4, 0.1, 0.5), (0.3, 0.4, 0.2)),
               Cylinder((-0.3, -0.2, 0.4), 0.05, 0.8)], [[-1.0, -1.0, 0.0], [1.0, 1.0, 1.0]])
BOUNDS = torch.tensor([[-1.2, -1.2, -0.2], [1.2, 1.2, 1.2]], dtype=torch.float64)


def points(count, seed=0, lower=-1.5, upper=1.5):
    g = torch.Generator().manual_seed(seed)
    return lower + (upper - lower) * torch.rand(count, 3, generator=g, dtype=torch.float64)  # some off the grid


def test_exact_within_reach_a_lower_bound_beyond():
    culled = CulledDistance(SCENE, BOUNDS, reach=0.1, cell=0.05)
    x = points(20000)
    exact, value = SCENE.distance(x), culled(x)
    near = exact < 0.1
    assert near.sum() > 1000 and (~near).sum() > 1000
    torch.testing.assert_close(value[near], exact[near], rtol=0, atol=0)
    assert (value <= exact + 1e-12).all()  # never more than the true distance
    assert (value[~near] >= 0.1).all()  # and at least the reach where the truth is
    on_grid = ((x > BOUNDS[0]) & (x < BOUNDS[1])).all(-1)
    assert (value[~near & on_grid] < exact[~near & on_grid] - 1e-3).float().mean() > 0.5  # far ones culled
    torch.testing.assert_close(value[~on_grid], exact[~on_grid], rtol=0, atol=0)  # off the grid: exact


def test_the_cost_map_and_its_gradient_are_the_exact_ones():
    eps = 0.1
    exact = CostMap.from_signed_distance(SCENE.distance, BOUNDS, eps)
    culled = CostMap.from_signed_distance(CulledDistance(SCENE, BOUNDS, reach=eps), BOUNDS, eps)
    x = points(5000, seed=1, lower=-1.1, upper=1.1).float().requires_grad_()
    y = x.detach().clone().requires_grad_()
    a, b = exact.occupancy(x), culled.occupancy(y)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    a.sum().backward()
    b.sum().backward()
    torch.testing.assert_close(x.grad, y.grad, rtol=0, atol=0)
    centres, radius = points(2000, seed=2, lower=-1.0, upper=1.0), 0.08
    bound_exact, bound_culled = exact.occupancy_bound(centres, radius), culled.occupancy_bound(centres, radius)
    assert (bound_culled >= bound_exact).all()  # a looser bound, never a smaller one


@pytest.mark.parametrize("kwargs, match", [(dict(reach=0.0), "reach"), (dict(reach=0.1, cell=math.inf), "cell"),
                                           (dict(reach=0.1, bounds=torch.zeros(2, 3)), "bounds"),
                                           (dict(reach=0.1, cell=0.005), "2\\^24")])
def test_bad_arguments_are_refused(kwargs, match):
    args = {"bounds": BOUNDS, **kwargs}
    with pytest.raises(InvalidInputError, match=match):
        CulledDistance(SCENE, **args)
